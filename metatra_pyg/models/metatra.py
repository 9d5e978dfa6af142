r"""MetaTra's predictor: Dual-TT encoder, CVAE and residual decoders.

Section 3.2 of the paper, assembled from the layers of :mod:`metatra_pyg.nn`:

* **past encoder**: :class:`~metatra_pyg.nn.DualTT` over the scene graph,
  fused agent features :obj:`[N, 2H]`;
* **future encoder** (training only): the paper encodes the future "with the
  Dual-TT module" too, but a scene has no relations over future frames, so
  the future is encoded by a :class:`~metatra_pyg.nn.TemporalMining` over its
  step features (positions relative to the origin and displacements), pooled
  to :obj:`[N, H]`;
* **CVAE**: prior :math:`p(Z|X)` from the past features, posterior
  :math:`q(Z|X,Y)` from past and future features (Gaussian
  reparameterisation, see :mod:`metatra_pyg.nn.cvae`);
* **residual decoders**: two GRU-MLP stages that predict the future and
  reconstruct the past (:mod:`metatra_pyg.nn.residual_decoder`).

Training loss: :math:`L = \|\hat{Y}-Y\| + \zeta KL(q\|p) + \eta
\|\hat{X}-X\|` with :math:`Z \sim q`. With :obj:`variety_k > 0` a
best-of-:obj:`variety_k` error of futures decoded from *prior* samples is
added (the "variety loss" of Social-GAN); it trains the prior to spread its
samples over the plausible futures and is off by default. At test time the
:obj:`K` futures come from :obj:`K` independent prior samples.

All node types share the CVAE and the decoder (they are concatenated into
one agent axis); node-type specific weights live in the Dual-TT relation
attention. Inputs are divided by :obj:`scale` (e.g. 1 for meters, 50 for
pixels) and outputs multiplied back.
"""
from typing import Sequence, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.data.scene import NUM_FEATURES, step_features
from metatra_pyg.models.latent import LatentTrajectoryModel
from metatra_pyg.nn.cvae import CVAE, LatentStats, cvae_loss
from metatra_pyg.nn.dual_tt import DualTT
from metatra_pyg.nn.residual_decoder import DecodedTrajectory, ResidualDecoder
from metatra_pyg.nn.temporal_mining import TemporalMining


class MetaTra(LatentTrajectoryModel):
    r"""Dual-TT + CVAE trajectory predictor over scene graphs.

    Args:
        node_types (Sequence[str]): Node types of the scenes.
        edge_types (Sequence[Sequence[str]]): Edge types of the scenes
            (:meth:`~metatra_pyg.data.SceneSchema.metadata`).
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        hidden_channels (int): Size :obj:`H` of each Dual-TT path.
        latent_dim (int): Latent size :obj:`d`.
        heads (int): Attention heads.
        num_layers (int): Transformer layers of each temporal encoder.
        dropout (float): Dropout of the encoders.
        zeta (float): KL weight.
        eta (float): Past-reconstruction weight.
        variety_k (int): Prior samples of the optional best-of-K loss term
            (0: off).
        scale (float): Coordinates are divided by it on input.
    """
    def __init__(self, node_types: Sequence[str],
                 edge_types: Sequence[Sequence[str]], obs_len: int = 8,
                 pred_len: int = 12, hidden_channels: int = 64,
                 latent_dim: int = 16, heads: int = 4, num_layers: int = 2,
                 dropout: float = 0.0, zeta: float = 1.0, eta: float = 1.0,
                 variety_k: int = 0, scale: float = 1.0) -> None:
        super().__init__()
        node_types = [str(nt) for nt in node_types]
        edge_types = [tuple(str(e) for e in et) for et in edge_types]
        self.config = dict(
            node_types=node_types, edge_types=[list(et) for et in edge_types],
            obs_len=obs_len, pred_len=pred_len,
            hidden_channels=hidden_channels, latent_dim=latent_dim,
            heads=heads, num_layers=num_layers, dropout=dropout, zeta=zeta,
            eta=eta, variety_k=variety_k, scale=scale)
        self.node_types = node_types
        self.obs_len, self.pred_len = obs_len, pred_len
        self.zeta, self.eta = zeta, eta
        self.variety_k = variety_k
        self.scale = scale
        self.encoder = DualTT(NUM_FEATURES, hidden_channels,
                              (node_types, edge_types), heads=heads,
                              num_layers=num_layers, dropout=dropout,
                              max_len=max(obs_len, pred_len))
        self.future_encoder = TemporalMining(NUM_FEATURES, hidden_channels,
                                             heads=heads,
                                             num_layers=num_layers,
                                             dropout=dropout,
                                             max_len=max(obs_len, pred_len))
        self.cvae = CVAE(2 * hidden_channels, hidden_channels, latent_dim,
                         hidden_channels)
        self.decoder = ResidualDecoder(2 * hidden_channels, latent_dim,
                                       2 * hidden_channels, obs_len,
                                       pred_len)

    def reset_parameters(self) -> None:
        for module in (self.encoder, self.future_encoder, self.cvae,
                       self.decoder):
            module.reset_parameters()

    # -- pieces the meta-learner reuses ------------------------------------
    def _scaled(self, batch: HeteroData) -> Tuple:
        self.check_node_types(batch)
        x_dict = {nt: batch[nt].x / self.scale for nt in self.node_types}
        return (x_dict, batch.edge_index_dict,
                batch.collect('frame_edge_index'),
                batch.collect('frame_edge_time'),
                batch.collect('batch', allow_empty=True) or None)

    def encode(self, batch: HeteroData) -> Tuple[Tensor, Tensor]:
        r"""Fused past features :obj:`[N, 2H]` and observed positions
        :obj:`[N, T_obs, 2]` (scaled), all node types concatenated in
        :obj:`node_types` order."""
        x_dict, *rest = self._scaled(batch)
        h_dict = self.encoder(x_dict, *rest)
        h = torch.cat([h_dict[nt] for nt in self.node_types])
        past = torch.cat([x_dict[nt][..., :2] for nt in self.node_types])
        return h, past

    def future_features(self, batch: HeteroData) -> Tensor:
        r"""Encoded true futures :obj:`[N, H]` (scaled inputs)."""
        y = self.agents(batch, 'y')
        last = self.agents(batch, 'x')[:, -1:, :2]
        feats = step_features(torch.cat([last, y], dim=1))[:, 1:]
        return self.future_encoder(feats / self.scale)[1]

    def posterior(self, batch: HeteroData) -> Tuple[Tensor, Tensor,
                                                    LatentStats]:
        r"""Past features, observed positions and the posterior latent
        statistics (one sample)."""
        h, past = self.encode(batch)
        return h, past, self.cvae(h, self.future_features(batch))

    def decode(self, h: Tensor, z: Tensor, past: Tensor) -> DecodedTrajectory:
        r"""Decodes latents :obj:`z [K, N, d]` (scaled outputs)."""
        return self.decoder(h, z, past)

    def reconstruction_loss(self, decoded: DecodedTrajectory, past: Tensor,
                            target: Tensor, kl: Tensor) -> Tensor:
        r"""The CVAE objective of decoded trajectories."""
        return cvae_loss(decoded.future, target, decoded.past, past, kl,
                         self.zeta, self.eta)

    # -- the predictor protocol ---------------------------------------------
    def loss(self, batch: HeteroData) -> Tensor:
        r"""Training loss of a batch (see the module docstring)."""
        h, past, stats = self.posterior(batch)
        target = self.targets(batch)
        loss = self.reconstruction_loss(self.decode(h, stats.z, past), past,
                                        target, stats.kl())
        if self.variety_k > 0:
            prior = self.cvae(h, num_samples=self.variety_k)
            future = self.decode(h, prior.z, past).future
            err = (future - target).norm(dim=-1).mean(-1)  # [K, N]
            loss = loss + err.min(0).values.mean()
        return loss

    def decoded_future(self, h: Tensor, z: Tensor, past: Tensor) -> Tensor:
        return self.decode(h, z, past).future

    def __repr__(self) -> str:
        c = self.config
        return (f'{self.__class__.__name__}(hidden={c["hidden_channels"]}, '
                f'latent={c["latent_dim"]}, relations={len(c["edge_types"])})')
