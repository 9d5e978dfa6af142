r"""A backbone whose training can be "killed" at a chosen loss call, for the
resume tests of ERM (tests/test_train.py) and MGTP (tests/meta/)."""
from metatra_pyg.models.lstm_cvae import LSTMCVAE


class Killable(LSTMCVAE):
    r"""An :class:`LSTMCVAE` that raises :class:`KeyboardInterrupt` (a
    killed job) at its :obj:`fail_at`-th call of :meth:`loss`."""
    calls, fail_at = 0, None

    def loss(self, batch):
        self.calls += 1
        if self.calls == self.fail_at:
            raise KeyboardInterrupt  # a killed job
        return super().loss(batch)
