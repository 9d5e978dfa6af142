r"""Flow decoder: futures sampled by conditional flow matching.

A generative decoder in the manner of conditional flow matching (Lipman et
al., 2023; MoFlow uses a flow of this kind for trajectories), written for the
fused per-agent features of :class:`~metatra_pyg.nn.DualTT`:

* **What flows.** The future of an agent relative to its constant-velocity
  continuation (the last observed displacement repeated), in the frame of
  the observed track, flattened to :obj:`2 * T_pred` numbers and divided by
  :obj:`scale`; so the zero residual is the constant-velocity guess.
* **Path and target.** For noise :math:`x_0 \sim \mathcal{N}(0, I)`, the
  true residual :math:`x_1` and :math:`t \sim U(0, 1)`, the point
  :math:`x_t = (1 - t) x_0 + t x_1` moves with velocity :math:`x_1 - x_0`.
* **Velocity field.** An MLP reads :math:`x_t`, a sinusoidal code of
  :math:`t` and a per-agent context (an MLP of the fused past features and
  the observed track relative to its last position) and predicts the
  velocity; :func:`flow_loss` is the mean squared error to
  :math:`x_1 - x_0`.
* **Sampling.** :obj:`K` independent noises per agent are carried from
  :math:`t = 0` to :math:`t = 1` by :obj:`steps` Euler steps of the field
  (:meth:`FlowDecoder.sample`): :obj:`K` i.i.d. samples, reproducible with a
  :class:`torch.Generator`.
"""
import math
from typing import Optional

import torch
from torch import Tensor
from torch_geometric.nn import MLP

from metatra_pyg.nn.inputs import check_decoder_inputs

#: Channels of the sinusoidal code of the flow time.
TIME_CHANNELS = 16


def time_code(t: Tensor) -> Tensor:
    r"""Sines and cosines of the flow time :obj:`t` (any shape) at
    :obj:`TIME_CHANNELS // 2` frequencies; shape :obj:`[..., TIME_CHANNELS]`.
    """
    freq = torch.exp(torch.arange(TIME_CHANNELS // 2, dtype=t.dtype,
                                  device=t.device) * math.log(1000.0)
                     / (TIME_CHANNELS // 2 - 1))
    angle = t.unsqueeze(-1) * freq
    return torch.cat([angle.sin(), angle.cos()], dim=-1)


class FlowDecoder(torch.nn.Module):
    r"""Samples futures by conditional flow matching (see the module
    docstring).

    Args:
        in_channels (int): Size of the fused past features.
        hidden_channels (int): Hidden size of the context and of the
            velocity field.
        obs_len (int): Observed steps :obj:`T_obs` (at least 2).
        pred_len (int): Predicted steps :obj:`T_pred`.
        steps (int, optional): Euler steps of a sample. (default: :obj:`10`)
        scale (float, optional): The residuals are divided by it (about
            their spread in the input unit). (default: :obj:`1.0`)
    """
    def __init__(self, in_channels: int, hidden_channels: int, obs_len: int,
                 pred_len: int, steps: int = 10, scale: float = 1.0):
        super().__init__()
        if obs_len < 2:
            raise ValueError(f'obs_len must be >= 2 (got {obs_len})')
        if steps < 1:
            raise ValueError(f'steps must be >= 1 (got {steps})')
        if not scale > 0:
            raise ValueError(f'scale must be > 0 (got {scale})')
        self.in_channels = in_channels
        self.hidden_channels = hidden_channels
        self.obs_len, self.pred_len = obs_len, pred_len
        self.steps, self.scale = steps, scale
        self.context = MLP([in_channels + 2 * obs_len, hidden_channels,
                            hidden_channels], act='relu', norm=None)
        self.field = MLP([2 * pred_len + TIME_CHANNELS + hidden_channels,
                          2 * hidden_channels, 2 * hidden_channels,
                          2 * pred_len], act='relu', norm=None)

    def reset_parameters(self) -> None:
        self.context.reset_parameters()
        self.field.reset_parameters()

    def _check(self, h: Tensor, past: Tensor) -> None:
        check_decoder_inputs(h, past, self.in_channels, self.obs_len)

    def encode(self, h: Tensor, past: Tensor) -> Tensor:
        r"""The per-agent context :obj:`[N, hidden_channels]`."""
        self._check(h, past)
        local = (past - past[:, -1:]).flatten(1)
        return self.context(torch.cat([h, local], dim=-1))

    def velocity(self, x: Tensor, t: Tensor, context: Tensor) -> Tensor:
        r"""The field at residuals :obj:`x [..., N, 2 T_pred]` and times
        :obj:`t [..., N]`, given contexts :obj:`[N, hidden_channels]`."""
        context = context.expand(*x.shape[:-1], -1)
        return self.field(torch.cat([x, time_code(t), context], dim=-1))

    def constant_velocity(self, past: Tensor) -> Tensor:
        r"""The constant-velocity future :obj:`[N, T_pred, 2]` of
        :obj:`past`."""
        step = past[:, -1:] - past[:, -2:-1]
        time = torch.arange(1, self.pred_len + 1, dtype=past.dtype,
                            device=past.device).view(1, -1, 1)
        return past[:, -1:] + step * time

    def residual(self, future: Tensor, past: Tensor) -> Tensor:
        r"""What flows: :obj:`future [N, T_pred, 2]` relative to constant
        velocity, scaled and flattened, :obj:`[N, 2 T_pred]`."""
        return ((future - self.constant_velocity(past)) / self.scale).flatten(
            -2)

    def sample(self, h: Tensor, past: Tensor, k: int,
               generator: Optional[torch.Generator] = None) -> Tensor:
        r""":obj:`k` futures per agent, shape :obj:`[k, N, T_pred, 2]`, in
        the frame of :obj:`past`."""
        if k < 1:
            raise ValueError(f'k must be >= 1 (got {k})')
        context = self.encode(h, past)
        n = h.size(0)
        x = torch.randn(k, n, 2 * self.pred_len, generator=generator,
                        dtype=h.dtype, device=h.device)
        dt = 1.0 / self.steps
        for i in range(self.steps):
            t = x.new_full((k, n), i * dt)
            x = x + dt * self.velocity(x, t, context)
        cv = self.constant_velocity(past)
        return cv + self.scale * x.view(k, n, self.pred_len, 2)

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.in_channels}, '
                f'{self.hidden_channels}, steps={self.steps})')


def flow_loss(decoder: FlowDecoder, h: Tensor, past: Tensor,
              target: Tensor) -> Tensor:
    r"""The conditional flow matching loss of one noise and one time per
    agent (drawn from the global generator).

    Args:
        decoder (FlowDecoder): The decoder.
        h (Tensor): Fused past features, shape :obj:`[N, in_channels]`.
        past (Tensor): Observed positions, shape :obj:`[N, T_obs, 2]`.
        target (Tensor): True futures, shape :obj:`[N, T_pred, 2]`, in the
            frame of :obj:`past`.

    Returns:
        Tensor: The mean squared velocity error, a scalar.
    """
    context = decoder.encode(h, past)
    x1 = decoder.residual(target, past)
    x0 = torch.randn_like(x1)
    t = torch.rand(x1.size(0), dtype=x1.dtype, device=x1.device)
    xt = (1 - t).unsqueeze(-1) * x0 + t.unsqueeze(-1) * x1
    return (decoder.velocity(xt, t, context) - (x1 - x0)).pow(2).mean()
