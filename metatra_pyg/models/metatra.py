r"""MetaTra's predictor: Dual-TT encoder, CVAE or mode decoder.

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

With :obj:`decoder="modes"` the CVAE and the residual decoders are replaced
by a :class:`~metatra_pyg.nn.ModeDecoder`: :obj:`K` learned mode queries give
:obj:`K` scored hypotheses per agent in one pass, trained with a
winner-takes-all loss (:func:`~metatra_pyg.nn.mode_loss`); its :obj:`K`
futures are deterministic hypotheses, not independent samples, and the
model has no latent space (no future encoder, no posterior; MetaMix mixes
its input features instead, :mod:`metatra_pyg.meta.feature_mix`). With
:obj:`decoder="flow"` a :class:`~metatra_pyg.nn.FlowDecoder` samples the
:obj:`K` futures by conditional flow matching (K independent noises carried
to futures by a few Euler steps; no latent space either).

Training loss of the CVAE: :math:`L = \|\hat{Y}-Y\| + \zeta KL(q\|p) +
\eta \|\hat{X}-X\|` with :math:`Z \sim q`. With :obj:`variety_k > 0` a
best-of-:obj:`variety_k` error of futures decoded from *prior* samples is
added (the "variety loss" of Social-GAN); it trains the prior to spread its
samples over the plausible futures and is off by default. At test time the
:obj:`K` futures come from :obj:`K` independent prior samples.

All node types share the CVAE and the decoder (they are concatenated into
one agent axis); node-type specific weights live in the Dual-TT relation
attention. Inputs are divided by :obj:`scale` (e.g. 1 for meters, 50 for
pixels) and outputs multiplied back.

Input frame (:obj:`input_frame`, see :mod:`metatra_pyg.data.frames`): the
encoders see each agent's positions relative to the scene origin
(:obj:`"scene"`, the paper's and the first recipe's), relative to its own
last observed position (:obj:`"agent"`), also rotated so that its heading
points along :obj:`+x` (:obj:`"heading"`; the heading is the last
displacement, or with :obj:`heading="last_moving"` the last displacement
that is not a standstill), and also divided by
its mean observed step length (:obj:`"heading_speed"`). In the heading
frames the decoder works in the agent's frame too and its outputs are mapped
back exactly, so a rotated or translated scene gives rotated or translated
predictions for the same latent samples (and, in the speed frame, a scene
scaled by :obj:`c` gives predictions scaled by :obj:`c` while every agent
walks faster than the frame's minimum step). With :obj:`edge_features` the
relation attention also reads the relative position and displacement of
every neighbour at every frame, in the frame of the receiving agent (its
rotation; translations cancel).
"""
from typing import Dict, Optional, Sequence, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.data.frames import (HEADINGS, INPUT_FRAMES, agent_frames,
                                     from_frame, rotate, to_frame)
from metatra_pyg.data.scene import (NUM_FEATURES, step_features,
                                    time_edge_index_dict)
from metatra_pyg.models.latent import LatentTrajectoryModel
from metatra_pyg.nn.cvae import CVAE, LatentStats
from metatra_pyg.nn.losses import best_of_k, cvae_loss, displacement_errors
from metatra_pyg.nn.dual_tt import DualTT
from metatra_pyg.nn.flow_decoder import FlowDecoder, flow_loss
from metatra_pyg.nn.mode_decoder import (ModeDecoder, ModeOutput, mode_loss,
                                         ranked_modes)
from metatra_pyg.nn.residual_decoder import DecodedTrajectory, ResidualDecoder
from metatra_pyg.nn.temporal_mining import TemporalMining


#: Smallest step length the :obj:`"heading_speed"` frame divides by, in the
#: model's coordinates (the unit divided by :obj:`scale`; for meters at
#: 0.4 s per step, 0.5 m/s).
MIN_STEP = 0.2

#: The decoder heads of :class:`MetaTra`.
DECODERS = ('cvae', 'modes', 'flow')

#: Constructor options added after the first checkpoints, with the values
#: those checkpoints were made with; a config stores them only where they
#: differ, so older checkpoints keep their config.
LATER_OPTIONS = {'decoder': 'cvae', 'heading': 'last', 'num_modes': 20,
                 'refine': False}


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
        input_frame (str): :obj:`"scene"`, :obj:`"agent"`, :obj:`"heading"`
            or :obj:`"heading_speed"` (see the module docstring).
        edge_features (bool): Relative positions and displacements as edge
            features of the relation attention.
        extrapolation (str): The decoder's future for a zero output,
            :obj:`"position"` or :obj:`"velocity"` (constant velocity in the
            decoder's frame; see :class:`~metatra_pyg.nn.ResidualDecoder`).
            The mode and flow decoders always extrapolate constant velocity.
        decoder (str): :obj:`"cvae"` (the paper's CVAE and residual
            decoders), :obj:`"modes"` (:class:`~metatra_pyg.nn.ModeDecoder`)
            or :obj:`"flow"` (:class:`~metatra_pyg.nn.FlowDecoder`).
        heading (str): The heading of the heading frames, :obj:`"last"` or
            :obj:`"last_moving"` (see :mod:`metatra_pyg.data.frames`).
        num_modes (int): Hypotheses of the mode decoder (the largest
            :obj:`K` it predicts).
        refine (bool): The mode decoder's refinement stage (see
            :class:`~metatra_pyg.nn.ModeDecoder`).
    """
    training_only = ('future_encoder', 'cvae.posterior')

    def __init__(self, node_types: Sequence[str],
                 edge_types: Sequence[Sequence[str]], obs_len: int = 8,
                 pred_len: int = 12, hidden_channels: int = 64,
                 latent_dim: int = 16, heads: int = 4, num_layers: int = 2,
                 dropout: float = 0.0, zeta: float = 1.0, eta: float = 1.0,
                 variety_k: int = 0, scale: float = 1.0,
                 input_frame: str = 'scene',
                 edge_features: bool = False,
                 extrapolation: str = 'position', decoder: str = 'cvae',
                 heading: str = 'last', num_modes: int = 20,
                 refine: bool = False) -> None:
        super().__init__()
        for name, value, allowed in (('input_frame', input_frame,
                                      INPUT_FRAMES),
                                     ('decoder', decoder, DECODERS),
                                     ('heading', heading, HEADINGS)):
            if value not in allowed:
                raise ValueError(f'{name} must be one of {allowed} (got '
                                 f'{value!r})')
        node_types = [str(nt) for nt in node_types]
        edge_types = [tuple(str(e) for e in et) for et in edge_types]
        self.config = dict(
            node_types=node_types, edge_types=[list(et) for et in edge_types],
            obs_len=obs_len, pred_len=pred_len,
            hidden_channels=hidden_channels, latent_dim=latent_dim,
            heads=heads, num_layers=num_layers, dropout=dropout, zeta=zeta,
            eta=eta, variety_k=variety_k, scale=scale,
            input_frame=input_frame, edge_features=edge_features,
            extrapolation=extrapolation)
        if refine and decoder != 'modes':
            raise ValueError(f'refine needs decoder="modes" (got '
                             f'decoder={decoder!r})')
        later = dict(decoder=decoder, heading=heading, num_modes=num_modes,
                     refine=refine)
        self.config.update({key: value for key, value in later.items()
                            if value != LATER_OPTIONS[key]})
        self.node_types = node_types
        self.obs_len, self.pred_len = obs_len, pred_len
        self.zeta, self.eta = zeta, eta
        self.variety_k = variety_k
        self.scale = scale
        self.input_frame = input_frame
        self.edge_features = edge_features
        self.decoder_type = decoder
        self.heading = heading
        self.num_modes = num_modes
        self.encoder = DualTT(NUM_FEATURES, hidden_channels,
                              (node_types, edge_types), heads=heads,
                              num_layers=num_layers, dropout=dropout,
                              max_len=max(obs_len, pred_len),
                              edge_dim=NUM_FEATURES if edge_features else None)
        if decoder == 'modes':
            self.decoder = ModeDecoder(2 * hidden_channels, hidden_channels,
                                       obs_len, pred_len, num_modes,
                                       heads=heads, refine=refine)
            return
        if decoder == 'flow':
            self.decoder = FlowDecoder(2 * hidden_channels, hidden_channels,
                                       obs_len, pred_len)
            return
        self.future_encoder = TemporalMining(NUM_FEATURES, hidden_channels,
                                             heads=heads,
                                             num_layers=num_layers,
                                             dropout=dropout,
                                             max_len=max(obs_len, pred_len))
        self.cvae = CVAE(2 * hidden_channels, hidden_channels, latent_dim,
                         hidden_channels)
        self.decoder = ResidualDecoder(2 * hidden_channels, latent_dim,
                                       2 * hidden_channels, obs_len,
                                       pred_len, extrapolation=extrapolation)

    def reset_parameters(self) -> None:
        for module in self.children():
            module.reset_parameters()

    def check_edge_types(self, batch: HeteroData) -> None:
        r"""Raises :class:`ValueError` if :obj:`batch` lacks an edge type of
        the model: scenes built with other relations (e.g. merged ones)
        would otherwise be read as scenes without interactions."""
        have = {tuple(et) for et in batch.edge_types}
        missing = [et for et in map(tuple, self.config['edge_types'])
                   if et not in have]
        if missing:
            raise ValueError(
                f'the scenes lack the relations {missing} of the model '
                f'(they have {sorted(have)}); build them with the relations '
                f'the model was trained with')

    # -- pieces the meta-learner reuses ------------------------------------
    def frames(self, past: Tensor) -> Tuple[Tensor, Tensor]:
        r"""Origins :obj:`[N, 2]` and rotations :obj:`[N, 2, 2]` of the
        agents' input frames, from their observed positions
        :obj:`[N, T_obs, 2]` (scaled, scene frame)."""
        return agent_frames(past, self.input_frame, min_step=MIN_STEP,
                            heading=self.heading)

    def encode(self, batch: HeteroData) -> Tuple[Tensor, Tensor]:
        r"""Fused past features :obj:`[N, 2H]` and observed positions
        :obj:`[N, T_obs, 2]` (scaled, scene frame), all node types
        concatenated in :obj:`node_types` order."""
        self.check_node_types(batch)
        self.check_edge_types(batch)
        scene_x = {nt: batch[nt].x / self.scale for nt in self.node_types}
        sizes = [scene_x[nt].size(0) for nt in self.node_types]
        past = torch.cat([scene_x[nt][..., :2] for nt in self.node_types])
        origin, rotation = self.frames(past)
        origin_dict = dict(zip(self.node_types, origin.split(sizes)))
        rotation_dict = dict(zip(self.node_types, rotation.split(sizes)))
        x_dict = scene_x
        if self.input_frame != 'scene':
            x_dict = {nt: torch.cat([
                to_frame(x[..., :2], origin_dict[nt], rotation_dict[nt]),
                rotate(x[..., 2:4], rotation_dict[nt])], dim=-1)
                for nt, x in scene_x.items()}
        edge_index_dict = batch.edge_index_dict
        frame_index_dict = time_edge_index_dict(batch)
        edge_attrs = {}
        if self.edge_features:
            t = self.obs_len
            edge_attrs = dict(
                edge_attr_dict={et: relative_features(
                    scene_x, rotation_dict, et, index,
                    torch.full_like(index[0], t - 1))
                    for et, index in edge_index_dict.items()},
                frame_edge_attr_dict={et: relative_features(
                    scene_x, rotation_dict, et, index // t, index[0] % t)
                    for et, index in frame_index_dict.items()})
        h_dict = self.encoder(
            x_dict, edge_index_dict, frame_index_dict,
            batch.collect('batch', allow_empty=True) or None, **edge_attrs)
        h = torch.cat([h_dict[nt] for nt in self.node_types])
        return h, past

    def future_features(self, batch: HeteroData) -> Tensor:
        r"""Encoded true futures :obj:`[N, H]` (scaled inputs, in the input
        frame)."""
        y = self.agents(batch, 'y') / self.scale
        past = self.agents(batch, 'x')[..., :2] / self.scale
        track = torch.cat([past[:, -1:], y], dim=1)
        if self.input_frame != 'scene':
            track = to_frame(track, *self.frames(past))
        return self.future_encoder(step_features(track)[:, 1:])[1]

    def posterior(self, batch: HeteroData) -> Tuple[Tensor, Tensor,
                                                    LatentStats]:
        r"""Past features, observed positions and the posterior latent
        statistics (one sample)."""
        self._need_latents('a latent posterior')
        h, past = self.encode(batch)
        return h, past, self.cvae(h, self.future_features(batch))

    def _need_latents(self, what: str) -> None:
        if self.decoder_type != 'cvae':
            raise ValueError(f'{what} needs decoder="cvae"; this model\'s '
                             f'{self.decoder_type!r} decoder has no latent '
                             f'space')

    def in_heading_frame(self) -> bool:
        r"""Whether the decoder works in each agent's heading frame."""
        return self.input_frame in ('heading', 'heading_speed')

    def decoder_frames(self, past: Tensor) -> Optional[Tuple[Tensor, Tensor]]:
        r"""The frames the decoder works in (:obj:`None`: the scene
        frame)."""
        return self.frames(past) if self.in_heading_frame() else None

    def modes(self, h: Tensor, past: Tensor) -> ModeOutput:
        r"""The mode decoder's hypotheses :obj:`[K, N, T_pred, 2]` (scaled,
        scene frame) and scores :obj:`[N, K]` of past features :obj:`h` and
        observed positions :obj:`past` (scaled, scene frame)."""
        frames = self.decoder_frames(past)
        if frames is None:
            return self.decoder(h, past)
        out = self.decoder(h, to_frame(past, *frames))
        proposal = out.proposal
        if proposal is not None:
            proposal = from_frame(proposal, *frames)
        return ModeOutput(from_frame(out.future, *frames), out.logits,
                          proposal)

    @property
    def metamix_space(self) -> Optional[str]:
        r"""Where MetaMix mixes (:func:`~metatra_pyg.meta.protocols.
        metamix_space`): the CVAE's latents, the mode decoder's input
        features (:mod:`metatra_pyg.meta.feature_mix`), or nothing for the
        flow decoder (its objective draws noise of its own, so the two
        halves of the meta-test loss would not share it)."""
        return {'cvae': 'latent', 'modes': 'features'}.get(self.decoder_type)

    def feature_objective(self, h: Tensor, past: Tensor,
                          target: Tensor) -> Tensor:
        r"""The mode decoder's loss of features :obj:`h [N, 2H]` (the
        feature hook of MetaMix; :meth:`loss` is it of :meth:`encode` and
        :meth:`targets`)."""
        if self.decoder_type != 'modes':
            raise ValueError(f'the feature objective needs decoder="modes" '
                             f'(got {self.decoder_type!r})')
        return mode_loss(self.modes(h, past), target)

    def flow_samples(self, h: Tensor, past: Tensor, k: int,
                     generator: Optional[torch.Generator] = None) -> Tensor:
        r"""The flow decoder's :obj:`k` futures :obj:`[k, N, T_pred, 2]`
        (scaled, scene frame)."""
        frames = self.decoder_frames(past)
        if frames is None:
            return self.decoder.sample(h, past, k, generator)
        future = self.decoder.sample(h, to_frame(past, *frames), k,
                                     generator)
        return from_frame(future, *frames)

    def flow_objective(self, h: Tensor, past: Tensor,
                       target: Tensor) -> Tensor:
        r"""The flow matching loss of :obj:`target [N, T_pred, 2]` (scaled,
        scene frame), in the decoder's frames."""
        frames = self.decoder_frames(past)
        if frames is not None:
            past, target = to_frame(past, *frames), to_frame(target, *frames)
        return flow_loss(self.decoder, h, past, target)

    def decode(self, h: Tensor, z: Tensor, past: Tensor) -> DecodedTrajectory:
        r"""Decodes latents :obj:`z [K, N, d]` (scaled outputs, scene frame;
        in the heading frame the decoder runs in each agent's frame and its
        outputs are rotated back)."""
        self._need_latents('decoding latents')
        if not self.in_heading_frame():
            return self.decoder(h, z, past)
        origin, rotation = self.frames(past)
        out = self.decoder(h, z, to_frame(past, origin, rotation))
        return DecodedTrajectory(from_frame(out.future, origin, rotation),
                                 from_frame(out.past, origin, rotation))

    def cvae_objective(self, decoded: DecodedTrajectory, past: Tensor,
                       target: Tensor, kl: Tensor) -> Tensor:
        r"""The CVAE objective of decoded trajectories."""
        return cvae_loss(decoded.future, target, decoded.past, past, kl,
                         self.zeta, self.eta)

    # -- the predictor protocol ---------------------------------------------
    def loss(self, batch: HeteroData) -> Tensor:
        r"""Training loss of a batch (see the module docstring)."""
        if self.decoder_type == 'modes':
            h, past = self.encode(batch)
            return self.feature_objective(h, past, self.targets(batch))
        if self.decoder_type == 'flow':
            h, past = self.encode(batch)
            return self.flow_objective(h, past, self.targets(batch))
        h, past, stats = self.posterior(batch)
        target = self.targets(batch)
        if self.variety_k == 0:
            return self.cvae_objective(self.decode(h, stats.z, past), past,
                                       target, stats.kl())
        prior = self.cvae(h, num_samples=self.variety_k)
        best = self.best_prior_sample(h, prior.z, past, target)
        # The posterior sample and the best prior sample in one decoding.
        decoded = self.decode(h, torch.cat([stats.z, best]), past)
        loss = self.cvae_objective(
            DecodedTrajectory(decoded.future[:1], decoded.past[:1]), past,
            target, stats.kl())
        return loss + displacement_errors(decoded.future[1], target).mean()

    def variety_loss(self, h: Tensor, past: Tensor,
                     target: Tensor) -> Tensor:
        r"""The best-of-:obj:`variety_k` term of :meth:`loss` on its own
        (MetaMix's meta-test hook, :func:`~metatra_pyg.meta.metamix.
        variety_loss`): :obj:`variety_k` prior samples decoded without
        autograd to pick each agent's best, and only the picks decoded with
        gradients; a scalar (zero when :obj:`variety_k` is 0)."""
        if self.variety_k == 0:
            return target.new_zeros(())
        prior = self.cvae(h, num_samples=self.variety_k)
        best = self.best_prior_sample(h, prior.z, past, target)
        future = self.decode(h, best, past).future[0]
        return displacement_errors(future, target).mean()

    def best_prior_sample(self, h: Tensor, z: Tensor, past: Tensor,
                          target: Tensor) -> Tensor:
        r"""The latent of each agent's best future among :obj:`z [K, N,
        d]` (least mean error to :obj:`target`), shape :obj:`[1, N, d]`,
        differentiable in :obj:`z`.

        The best-of-K term :obj:`min_k err_k` has the value and (first and
        higher) derivatives of its minimising sample's :obj:`err`, so the K
        futures are decoded without autograd to pick it; only the pick is
        decoded again with gradients (in :meth:`loss`)."""
        with torch.no_grad():
            pick = best_of_k(self.decode(h, z, past).future, target)
        return z.gather(0, pick.view(1, -1, 1).expand(1, -1, z.size(-1)))

    def decoded_future(self, h: Tensor, z: Tensor, past: Tensor) -> Tensor:
        return self.decode(h, z, past).future

    def sample(self, batch: HeteroData, k: int = 20,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        r"""K futures per agent, :obj:`{nt: [K, N, T_pred, 2]}` relative to
        the scene origin: K prior samples of the CVAE, K flow samples, or
        the K best-scored hypotheses of the mode decoder (best first;
        :obj:`generator` is not used, and :obj:`k` is at most
        :obj:`num_modes`)."""
        if self.decoder_type == 'cvae':
            return super().sample(batch, k, generator)
        h, past = self.encode(batch)
        if self.decoder_type == 'flow':
            future = self.flow_samples(h, past, k, generator) * self.scale
        else:
            future = ranked_modes(self.modes(h, past), k) * self.scale
        return self.per_type(batch, future)

    def __repr__(self) -> str:
        c = self.config
        latent = {'cvae': f'latent={c["latent_dim"]}',
                  'modes': f'modes={self.num_modes}',
                  'flow': 'flow'}[self.decoder_type]
        return (f'{self.__class__.__name__}(hidden={c["hidden_channels"]}, '
                f'{latent}, relations={len(c["edge_types"])})')


def relative_features(x_dict: Dict[str, Tensor], rotation_dict: Dict[str,
                      Tensor], edge_type: Tuple[str, str, str],
                      edge_index: Tensor, time: Tensor) -> Tensor:
    r"""Position and displacement of each edge's source relative to its
    target at frame :obj:`time`, rotated into the target's frame.

    Args:
        x_dict (Dict[str, Tensor]): Step features per node type (scene
            frame), shape :obj:`[N_nt, T, 4]`.
        rotation_dict (Dict[str, Tensor]): Rotations per node type, shape
            :obj:`[N_nt, 2, 2]`.
        edge_type (Tuple[str, str, str]): :obj:`(src, relation, dst)`.
        edge_index (Tensor): Agent pairs, shape :obj:`[2, E]`.
        time (Tensor): Frame of each pair, shape :obj:`[E]`.

    Returns:
        Tensor: Shape :obj:`[E, 4]`.
    """
    src, _, dst = edge_type
    diff = (x_dict[src][edge_index[0], time, :4] -
            x_dict[dst][edge_index[1], time, :4]).view(-1, 2, 2)
    return (diff @ rotation_dict[dst][edge_index[1]]).view(-1, 4)
