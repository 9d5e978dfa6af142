import numpy as np
import pytest
import torch

from metatra_pyg.checkpoint import load_checkpoint
from metatra_pyg.data import NeighborRelation, SceneSchema, Tracks
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.train import TrainConfig, train


class Lines(TrajectoryDataset):
    # Straight walkers with noise, as a tiny in-memory dataset.
    FOLDS = ('a', )

    def __init__(self, root, split='train', obs_len=4, pred_len=3):
        super().__init__(root, split, obs_len, pred_len)

    raw_file_names = []
    checksums = {}
    schema = SceneSchema(('pedestrian', ), (NeighborRelation(1.0), ))

    def download(self):
        pass

    def read_tracks(self):
        rng = np.random.default_rng(len(self.split))
        rows = [(f, a, 0.3 * f + rng.normal(0, 0.02), a)
                for a in range(3) for f in range(30)]
        r = np.array(rows, dtype=float)
        return [('a', Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'l'))]


class TinyModel(torch.nn.Module):
    def __init__(self, obs_len=4, pred_len=3):
        super().__init__()
        self.config = dict(obs_len=obs_len, pred_len=pred_len)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(obs_len * 4, 16), torch.nn.Dropout(0.2),
            torch.nn.ReLU(), torch.nn.Linear(16, pred_len * 2))
        self.calls = 0
        self.fail_at = None

    def forward(self, x):
        return self.net(x.flatten(1)).view(x.size(0), -1, 2)

    def loss(self, batch):
        self.calls += 1
        if self.fail_at == self.calls:
            raise KeyboardInterrupt  # a killed job
        s = batch['pedestrian']
        return (self(s.x) - s.y).norm(dim=-1).mean()

    def sample(self, batch, k, generator=None):
        s = batch['pedestrian']
        return {'pedestrian': self(s.x).unsqueeze(0).expand(k, -1, -1, -1)}


def test_train_selects_on_val_and_resumes_exactly(tmp_path):
    data = Lines(str(tmp_path / 'd'))
    val = Lines(str(tmp_path / 'd'), 'val')
    config = TrainConfig(epochs=4, batch_size=8, lr=1e-2, val_k=1,
                         progress=False, threads=1)
    torch.manual_seed(123)
    full = TinyModel()
    history = train(full, data, val, config, str(tmp_path / 'full'))
    assert len(history['epochs']) == 4
    assert history['epochs'][-1]['train_loss'] < \
        history['epochs'][0]['train_loss']
    best = load_checkpoint(str(tmp_path / 'full' / 'best.pt'))
    assert best['epoch'] + 1 == history['best_epoch']

    torch.manual_seed(123)  # the same initial weights as `full`
    killed = TinyModel()
    killed.fail_at = 2 * len(data) // 8 + 2 + 1  # inside epoch 3
    with pytest.raises(KeyboardInterrupt):
        train(killed, data, val, config, str(tmp_path / 'resumed'))
    resumed = TinyModel()  # a new process would start from new weights
    history2 = train(resumed, data, val, config, str(tmp_path / 'resumed'))
    for a, b in zip(full.state_dict().values(),
                    resumed.state_dict().values()):
        assert torch.equal(a, b)
    assert history2['best_epoch'] == history['best_epoch']

    with pytest.raises(ValueError, match='another training config'):
        train(TinyModel(), data, val, TrainConfig(epochs=5, progress=False),
              str(tmp_path / 'resumed'))


def test_a_cpu_budget_ends_the_epoch_early_and_validates(tmp_path):
    train_set, val_set = Lines(str(tmp_path)), Lines(str(tmp_path), 'val')
    model = TinyModel()
    config = TrainConfig(epochs=20, batch_size=2, max_seconds=1e-9,
                         progress=False, threads=1)
    history = train(model, train_set, val_set, config, str(tmp_path / 'r'))
    [record] = history['epochs']
    assert model.calls == 1  # one batch, then the budget was spent
    assert record['train_cpu_seconds'] > 0 and 'val_minADE' in record
    again = TinyModel()  # rerunning a finished budgeted run trains no more
    assert train(again, train_set, val_set, config,
                 str(tmp_path / 'r'))['epochs'] == history['epochs']
    assert again.calls == 0


def test_cosine_schedule_warms_up_then_decays_to_zero():
    from metatra_pyg.train import lr_scheduler
    param = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.Adam([param], lr=1.0)
    sched = lr_scheduler(opt, TrainConfig(epochs=10, lr_schedule='cosine',
                                          warmup_epochs=2))
    rates = []
    for _ in range(10):
        rates.append(opt.param_groups[0]['lr'])
        opt.step()
        sched.step()
    assert rates[0] < rates[1] < rates[2] == 1.0
    assert all(a > b for a, b in zip(rates[2:], rates[3:]))
    assert opt.param_groups[0]['lr'] == pytest.approx(0.0, abs=1e-12)
    assert lr_scheduler(opt, TrainConfig(lr_step=0)) is None
    with pytest.raises(ValueError, match='lr_schedule'):
        TrainConfig(lr_schedule='linear')
