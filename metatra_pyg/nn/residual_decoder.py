r"""Residual decoders: stacked GRU-MLP encoder-decoder stages.

After GroupNet's residual decoder and the paper's "two GRU-MLP
encoder-decoder modules" (Sec. 3.2). Every stage encodes the part of the
observed trajectory that is still unexplained with a GRU, concatenates the
code with the fused past features and the latent :math:`Z`, and an MLP
decodes

* future per-step displacements :obj:`[N, T_pred, 2]` and
* a reconstruction of the observed trajectory :obj:`[N, T_obs, 2]`.

Stage 1 sees the observed trajectory itself; stage :math:`s > 1` sees the
residual :math:`X - \hat{X}_{<s}` (past minus the reconstruction so far) and
adds its outputs as corrections to both the future and the reconstruction.

Coordinates: the trajectory is handled in the frame of its last observed
position. The future is predicted as per-step displacements and cumulated
from the last observed position, which keeps outputs small and lets
corrections act on velocities. A zero output of the stages means an
extrapolation (:obj:`extrapolation`): the agent stays at its last position
(:obj:`"position"`), or every predicted step repeats its last observed
displacement (:obj:`"velocity"`, the constant-velocity guess, which the
stages then correct). The returned future and reconstruction are positions
in the frame of the input :obj:`past` (e.g. relative to the scene origin, so
:func:`metatra_pyg.data.absolute` restores absolute coordinates).

The encoder is a :class:`torch.nn.GRUCell` unrolled over the observed steps
rather than :class:`torch.nn.GRU`: cuDNN's fused RNN kernel has no double
backward, and the second-order meta-learner differentiates through gradients.

Agents are decoded independently, :obj:`DECODE_ROWS // K` agents (all their
:obj:`K` samples) at a time: the GRU and MLP activations of all :obj:`K * N`
rows of a batch would not fit in cache, and on CPU decoding then runs
several times slower.
"""
from typing import NamedTuple

import torch
from torch import Tensor
from torch_geometric.nn import MLP, Linear
from torch_geometric.nn.resolver import activation_resolver

#: Sample rows (samples times agents) decoded at once.
DECODE_ROWS = 4096

#: What the decoder predicts for a zero output of its stages.
EXTRAPOLATIONS = ('position', 'velocity')


class DecodedTrajectory(NamedTuple):
    r"""Decoder outputs, in the frame of the observed trajectory.

    Args:
        future (Tensor): Predicted positions, shape :obj:`[K, N, T_pred, 2]`
            (:obj:`[N, T_pred, 2]` for a single unbatched :obj:`Z`).
        past (Tensor): Reconstructed observed positions, shape
            :obj:`[K, N, T_obs, 2]` (:obj:`[N, T_obs, 2]` likewise).
    """
    future: Tensor
    past: Tensor


class ResidualStage(torch.nn.Module):
    r"""One GRU-MLP encoder-decoder stage of :class:`ResidualDecoder`.

    Args:
        in_channels (int): Size :obj:`H` of the fused past features.
        latent_dim (int): Latent size :obj:`d`.
        hidden_channels (int): MLP hidden size.
        obs_len (int): Observed steps :obj:`T_obs`.
        pred_len (int): Predicted steps :obj:`T_pred`.
        encoder_channels (int): GRU state size.
        act (str, optional): MLP hidden activation. (default: :obj:`"relu"`)
    """
    def __init__(self, in_channels: int, latent_dim: int,
                 hidden_channels: int, obs_len: int, pred_len: int,
                 encoder_channels: int, act: str = 'relu'):
        super().__init__()
        self.obs_len = obs_len
        self.pred_len = pred_len
        self.encoder = torch.nn.GRUCell(2, encoder_channels)
        # The first MLP layer on [h || z || code], split so that the part of
        # h, shared by all K samples, is computed once per agent.
        self.context = Linear(in_channels, hidden_channels)
        self.sample = Linear(latent_dim + encoder_channels, hidden_channels,
                             bias=False)
        self.act = activation_resolver(act)
        self.decoder = MLP(
            [hidden_channels, hidden_channels, (pred_len + obs_len) * 2],
            act=act, norm=None)

    def reset_parameters(self) -> None:
        self.encoder.reset_parameters()
        self.context.reset_parameters()
        self.sample.reset_parameters()
        self.decoder.reset_parameters()

    def encode(self, seq: Tensor) -> Tensor:
        r"""Runs the GRU over :obj:`seq` of shape :obj:`[M, T_obs, 2]`;
        returns the last state, shape :obj:`[M, encoder_channels]`."""
        state = seq.new_zeros(seq.size(0), self.encoder.hidden_size)
        for t in range(seq.size(1)):
            state = self.encoder(seq[:, t], state)
        return state

    def forward(self, h: Tensor, z: Tensor,
                residual: Tensor) -> DecodedTrajectory:
        r"""Decodes displacements and a reconstruction.

        Args:
            h (Tensor): Fused past features, shape :obj:`[N, H]`.
            z (Tensor): Latent codes, shape :obj:`[K, N, d]`.
            residual (Tensor): The unexplained observed trajectory, shape
                :obj:`[N, T_obs, 2]` (shared by all samples, encoded once) or
                :obj:`[K, N, T_obs, 2]`.

        Returns:
            DecodedTrajectory: Future per-step *displacements*
            :obj:`[K, N, T_pred, 2]` and the reconstruction
            :obj:`[K, N, T_obs, 2]` of :obj:`residual`.
        """
        (K, N), T = z.shape[:2], self.obs_len
        code = self.encode(residual.reshape(-1, T, 2))
        code = code.view(residual.shape[:-2] + (-1, )).expand(K, N, -1)
        hidden = self.sample(torch.cat([z, code], dim=-1)) + self.context(h)
        hidden = self.act(hidden).view(K * N, -1)
        out = self.decoder(hidden).view(K, N, -1, 2)
        return DecodedTrajectory(out[:, :, :self.pred_len],
                                 out[:, :, self.pred_len:])


class ResidualDecoder(torch.nn.Module):
    r"""Predicts futures and reconstructs pasts from fused features and
    latent codes with :obj:`num_stages` residual stages (see the module
    docstring). All :obj:`K` samples are decoded at once, as :obj:`K * N`
    rows.

    Args:
        in_channels (int): Size :obj:`H` of the fused past features.
        latent_dim (int): Latent size :obj:`d`.
        hidden_channels (int): MLP hidden size.
        obs_len (int): Observed steps :obj:`T_obs`.
        pred_len (int): Predicted steps :obj:`T_pred`.
        num_stages (int, optional): Residual stages. (default: :obj:`2`)
        encoder_channels (int, optional): GRU state size; the GRU of every
            stage after the first runs on all :obj:`K * N` residuals and
            dominates the decoding time, and 32 numbers describe an
            observed trajectory of :obj:`T_obs * 2` values well.
            (default: :obj:`32`)
        act (str, optional): MLP hidden activation. (default: :obj:`"relu"`)
        extrapolation (str, optional): The future of a zero output,
            :obj:`"position"` (constant position) or :obj:`"velocity"`
            (constant velocity: every predicted step repeats the last
            observed displacement); see the module docstring.
            (default: :obj:`"position"`)
    """
    def __init__(self, in_channels: int, latent_dim: int,
                 hidden_channels: int, obs_len: int, pred_len: int,
                 num_stages: int = 2, encoder_channels: int = 32,
                 act: str = 'relu', extrapolation: str = 'position'):
        super().__init__()
        if num_stages < 1:
            raise ValueError(f'num_stages must be >= 1 (got {num_stages})')
        if extrapolation not in EXTRAPOLATIONS:
            raise ValueError(f'extrapolation must be one of {EXTRAPOLATIONS}'
                             f' (got {extrapolation!r})')
        if extrapolation == 'velocity' and obs_len < 2:
            raise ValueError('extrapolation="velocity" needs obs_len >= 2 '
                             f'(got {obs_len})')
        self.extrapolation = extrapolation
        self.in_channels = in_channels
        self.latent_dim = latent_dim
        self.hidden_channels = hidden_channels
        self.obs_len = obs_len
        self.pred_len = pred_len
        self.stages = torch.nn.ModuleList([
            ResidualStage(in_channels, latent_dim, hidden_channels, obs_len,
                          pred_len, encoder_channels, act)
            for _ in range(num_stages)
        ])

    def reset_parameters(self) -> None:
        for stage in self.stages:
            stage.reset_parameters()

    def forward(self, h: Tensor, z: Tensor,
                past: Tensor) -> DecodedTrajectory:
        r"""Decodes :obj:`K` futures per agent.

        Args:
            h (Tensor): Fused past features, shape :obj:`[N, H]`.
            z (Tensor): Latent codes, shape :obj:`[K, N, d]` or :obj:`[N, d]`.
            past (Tensor): Observed positions, shape :obj:`[N, T_obs, 2]`.

        Returns:
            DecodedTrajectory: Predicted positions :obj:`[K, N, T_pred, 2]`
            and reconstructed observed positions :obj:`[K, N, T_obs, 2]`, in
            the frame of :obj:`past`; without the :obj:`K` dimension if
            :obj:`z` has none.
        """
        self._check_shapes(h, z, past)
        single = z.dim() == 2
        if single:
            z = z.unsqueeze(0)

        chunk = max(1, DECODE_ROWS // z.size(0))
        parts = [self._decode(*args) for args in zip(
            h.split(chunk), z.split(chunk, dim=1), past.split(chunk))]
        decoded = DecodedTrajectory(torch.cat([p.future for p in parts], 1),
                                    torch.cat([p.past for p in parts], 1))
        if single:
            return DecodedTrajectory(decoded.future[0], decoded.past[0])
        return decoded

    def _decode(self, h: Tensor, z: Tensor,
                past: Tensor) -> DecodedTrajectory:
        # The stages on some agents: h [n, H], z [K, n, d], past [n, T, 2].
        last = past[:, -1:]
        local = past - last
        residual, recon = local, 0.
        steps = (last - past[:, -2:-1]).unsqueeze(0) \
            if self.extrapolation == 'velocity' else 0.
        for stage in self.stages:
            out = stage(h, z, residual)
            steps, recon = steps + out.future, recon + out.past
            residual = local - recon
        return DecodedTrajectory(last + torch.cumsum(steps, dim=-2),
                                 last + recon)

    def _check_shapes(self, h: Tensor, z: Tensor, past: Tensor) -> None:
        n = h.size(0)
        if h.dim() != 2 or h.size(1) != self.in_channels:
            raise ValueError(f'features must have shape [N, '
                             f'{self.in_channels}] (got {list(h.shape)})')
        if z.dim() not in (2, 3) or z.shape[-2:] != (n, self.latent_dim):
            raise ValueError(f'latent codes must have shape [K, {n}, '
                             f'{self.latent_dim}] or [{n}, {self.latent_dim}]'
                             f' (got {list(z.shape)})')
        if past.shape != (n, self.obs_len, 2):
            raise ValueError(f'observed trajectory must have shape [{n}, '
                             f'{self.obs_len}, 2] (got {list(past.shape)})')

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.in_channels}, '
                f'latent_dim={self.latent_dim}, '
                f'hidden_channels={self.hidden_channels}, '
                f'obs_len={self.obs_len}, pred_len={self.pred_len}, '
                f'num_stages={len(self.stages)}, '
                f'extrapolation={self.extrapolation!r})')
