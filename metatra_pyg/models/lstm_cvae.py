r"""A compact LSTM-CVAE predictor: per-agent recurrent encoders, no graph.

A structurally different backbone from :class:`~metatra_pyg.models.MetaTra`
for showing that MGTP is a plug-in (:mod:`metatra_pyg.meta`):

* **past encoder**: an LSTM over each agent's observed step features
  (positions relative to the scene origin and displacements), final hidden
  state :obj:`[N, H]`; agents do not see each other;
* **future encoder** (training only): an LSTM of its own over the future
  step features, :obj:`[N, H]`;
* **CVAE**: :class:`~metatra_pyg.nn.CVAE` with prior :math:`p(Z|X)` and
  posterior :math:`q(Z|X,Y)`;
* **decoder**: a GRU whose initial state is a linear map of the past
  features and :math:`Z`; at every step it reads the previous displacement
  and emits the next one, cumulated from the last observed position.

Loss: :math:`\|\hat{Y}-Y\| + \zeta KL(q\|p)` with :math:`Z \sim q` (no past
reconstruction). Both recurrences are unrolled
:class:`torch.nn.LSTMCell` / :class:`torch.nn.GRUCell` loops rather than
:class:`torch.nn.LSTM`: cuDNN's fused RNN kernels have no double backward,
which second-order MGTP needs. Like MetaTra, all node types share the
weights (they are concatenated into one agent axis), inputs are divided by
:obj:`scale` and outputs multiplied back.
"""
from typing import Sequence, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData
from torch_geometric.nn import Linear

from metatra_pyg.data.scene import NUM_FEATURES, step_features
from metatra_pyg.models.latent import LatentTrajectoryModel
from metatra_pyg.nn.cvae import CVAE, LatentStats
from metatra_pyg.nn.losses import trajectory_error


def _unrolled_lstm(cell: torch.nn.LSTMCell, seq: Tensor) -> Tensor:
    # Final hidden state [N, H] of `cell` over `seq` [N, T, F].
    h = seq.new_zeros(seq.size(0), cell.hidden_size)
    c = torch.zeros_like(h)
    for t in range(seq.size(1)):
        h, c = cell(seq[:, t], (h, c))
    return h


class LSTMCVAE(LatentTrajectoryModel):
    r"""Per-agent LSTM encoder + CVAE + GRU decoder.

    Args:
        node_types (Sequence[str]): Node types of the scenes.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        hidden_channels (int): LSTM and GRU state size :obj:`H`.
        latent_dim (int): Latent size :obj:`d`.
        zeta (float): KL weight.
        scale (float): Coordinates are divided by it on input.
    """
    training_only = ('future_encoder', 'cvae.posterior')

    def __init__(self, node_types: Sequence[str], obs_len: int = 8,
                 pred_len: int = 12, hidden_channels: int = 64,
                 latent_dim: int = 16, zeta: float = 1.0,
                 scale: float = 1.0) -> None:
        super().__init__()
        node_types = [str(nt) for nt in node_types]
        self.config = dict(node_types=node_types, obs_len=obs_len,
                           pred_len=pred_len,
                           hidden_channels=hidden_channels,
                           latent_dim=latent_dim, zeta=zeta, scale=scale)
        self.node_types = node_types
        self.obs_len, self.pred_len = obs_len, pred_len
        self.zeta, self.scale = zeta, scale
        self.past_encoder = torch.nn.LSTMCell(NUM_FEATURES, hidden_channels)
        self.future_encoder = torch.nn.LSTMCell(NUM_FEATURES,
                                                hidden_channels)
        self.cvae = CVAE(hidden_channels, hidden_channels, latent_dim,
                         hidden_channels)
        self.decoder_init = Linear(hidden_channels + latent_dim,
                                   hidden_channels)
        self.decoder = torch.nn.GRUCell(2, hidden_channels)
        self.readout = Linear(hidden_channels, 2)

    def reset_parameters(self) -> None:
        for module in (self.past_encoder, self.future_encoder, self.cvae,
                       self.decoder_init, self.decoder, self.readout):
            module.reset_parameters()

    # -- the latent hooks of metatra_pyg.meta.protocols.LatentModel -----------
    def encode(self, batch: HeteroData) -> Tuple[Tensor, Tensor]:
        r"""Past features :obj:`[N, H]` and observed positions
        :obj:`[N, T_obs, 2]` (scaled), node types concatenated in
        :obj:`node_types` order."""
        x = self.agents(batch, 'x') / self.scale
        return _unrolled_lstm(self.past_encoder, x), x[..., :2]

    def posterior(self, batch: HeteroData) -> Tuple[Tensor, Tensor,
                                                    LatentStats]:
        r"""Past features, observed positions and the posterior latent
        statistics (one sample)."""
        h, past = self.encode(batch)
        future = step_features(torch.cat([past[:, -1:],
                                          self.targets(batch)], 1))[:, 1:]
        return h, past, self.cvae(h, _unrolled_lstm(self.future_encoder,
                                                    future))

    def decode(self, h: Tensor, z: Tensor, past: Tensor) -> Tensor:
        r"""Decodes latents :obj:`z [K, N, d]` into futures
        :obj:`[K, N, T_pred, 2]` (scaled, frame of :obj:`past`)."""
        num_samples, num_agents, _ = z.shape
        h = h.unsqueeze(0).expand(num_samples, -1, -1)
        state = torch.tanh(self.decoder_init(torch.cat([h, z], -1)))
        state = state.reshape(num_samples * num_agents, -1)
        step = (past[:, -1] - past[:, -2]).repeat(num_samples, 1)
        steps = []
        for _ in range(self.pred_len):
            state = self.decoder(step, state)
            step = self.readout(state)
            steps.append(step)
        disp = torch.stack(steps, 1).view(num_samples, num_agents,
                                          self.pred_len, 2)
        return past[:, -1:] + disp.cumsum(2)

    def cvae_objective(self, decoded: Tensor, past: Tensor,
                       target: Tensor, kl: Tensor) -> Tensor:
        r"""Future error of :obj:`decoded` :obj:`[K, N, T_pred, 2]` against
        :obj:`target` :obj:`[N, T_pred, 2]` plus :math:`\zeta` times the KL
        term :obj:`kl [N]` (averaged over samples and agents; :obj:`past` is
        unused, the model reconstructs no past)."""
        if kl.shape != target.shape[:1]:
            raise ValueError(f'kl must have shape [{target.size(0)}] (one '
                             f'value per agent, got {list(kl.shape)})')
        return trajectory_error(decoded, target) + self.zeta * kl.mean()

    # -- the predictor protocol ---------------------------------------------
    def loss(self, batch: HeteroData) -> Tensor:
        r"""Training loss of a batch (see the module docstring)."""
        h, past, stats = self.posterior(batch)
        return self.cvae_objective(self.decode(h, stats.z, past), past,
                                   self.targets(batch), stats.kl())

    def decoded_future(self, h: Tensor, z: Tensor, past: Tensor) -> Tensor:
        return self.decode(h, z, past)

    def __repr__(self) -> str:
        c = self.config
        return (f'{self.__class__.__name__}(hidden={c["hidden_channels"]}, '
                f'latent={c["latent_dim"]})')
