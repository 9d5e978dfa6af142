r"""Mode decoder: :obj:`K` trajectory hypotheses and their scores in one pass.

A multimodal decoder in the family of learned mode queries with a
winner-takes-all loss (as in MTR, QCNet or TUTR), written for the fused
per-agent features of :class:`~metatra_pyg.nn.DualTT`:

1. **Context.** An MLP reads the agent's fused past features and its
   observed track relative to the last observed position (both in the
   decoder's frame), giving a context vector :obj:`[N, C]`.
2. **Mode tokens.** Each of :obj:`K` learnable mode queries :obj:`[K, C]` is
   added to the context, giving :obj:`K` tokens per agent; one transformer
   encoder layer over the :obj:`K` tokens of each agent
   (:class:`~metatra_pyg.nn.TemporalEncoderLayer`, without positions) lets
   the hypotheses of an agent see each other and spread out.
3. **Endpoint, then path.** Per token a linear head gives the endpoint as a
   correction of the constant-velocity endpoint (the last observed
   displacement repeated); a second head gives per-step path corrections
   that are zero at the endpoint, and the constant-velocity path is bent
   linearly in time onto the corrected endpoint. So a zero output of the
   heads is the constant-velocity guess, and the endpoint of a hypothesis is
   set by its endpoint head alone.
4. **Scores.** A linear head gives one logit per token: the mode's
   confidence, which ranks the hypotheses (:func:`ranked_modes`).

Training (:func:`mode_loss`): the hypothesis closest to the truth (least
ADE + FDE, picked without gradients) is the winner of each agent; the loss
is the winner's mean Euclidean step error plus its endpoint error, plus the
cross-entropy of the scores with the winner as label. Only the winner's path
gets a regression gradient.

Unlike the CVAE's :obj:`K` independent prior samples, the :obj:`K`
hypotheses are deterministic: the same input gives the same :obj:`K`
futures. Agents are decoded :obj:`AGENT_CHUNK` at a time (the
:obj:`[N, K, C]` activations of a whole batch would not fit in cache).
"""
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.nn import MLP, Linear

from metatra_pyg.nn.inputs import check_decoder_inputs
from metatra_pyg.nn.temporal_mining import TemporalEncoderLayer

#: Agents whose :obj:`K` tokens are decoded at once.
AGENT_CHUNK = 256


class ModeOutput(NamedTuple):
    r"""Outputs of :class:`ModeDecoder`, in the frame of the observed track.

    Args:
        future (Tensor): Hypotheses, shape :obj:`[K, N, T_pred, 2]`.
        logits (Tensor): Mode scores, shape :obj:`[N, K]`.
    """
    future: Tensor
    logits: Tensor


class ModeDecoder(torch.nn.Module):
    r"""Decodes :obj:`K` scored trajectory hypotheses per agent from learned
    mode queries (see the module docstring).

    Args:
        in_channels (int): Size of the fused past features.
        hidden_channels (int): Size :obj:`C` of the mode tokens.
        obs_len (int): Observed steps :obj:`T_obs` (at least 2).
        pred_len (int): Predicted steps :obj:`T_pred`.
        num_modes (int, optional): Hypotheses :obj:`K`. (default: :obj:`20`)
        heads (int, optional): Attention heads of the mode mixer; must
            divide :obj:`hidden_channels`. (default: :obj:`4`)
        mixer (bool, optional): The transformer layer over the modes of an
            agent. (default: :obj:`True`)
    """
    def __init__(self, in_channels: int, hidden_channels: int, obs_len: int,
                 pred_len: int, num_modes: int = 20, heads: int = 4,
                 mixer: bool = True):
        super().__init__()
        if obs_len < 2:
            raise ValueError(f'obs_len must be >= 2 (got {obs_len})')
        if num_modes < 1:
            raise ValueError(f'num_modes must be >= 1 (got {num_modes})')
        if hidden_channels % heads:
            raise ValueError(f'heads ({heads}) must divide hidden_channels '
                             f'({hidden_channels})')
        self.in_channels = in_channels
        self.hidden_channels = hidden_channels
        self.obs_len, self.pred_len = obs_len, pred_len
        self.num_modes = num_modes
        self.context = MLP([in_channels + 2 * obs_len, hidden_channels,
                            hidden_channels], act='relu', norm=None)
        self.queries = torch.nn.Parameter(
            torch.empty(num_modes, hidden_channels))
        self.mixer = TemporalEncoderLayer(
            hidden_channels, heads, 2 * hidden_channels) if mixer else None
        self.endpoint = Linear(hidden_channels, 2)
        self.path = MLP([hidden_channels, hidden_channels, 2 * pred_len],
                        act='relu', norm=None)
        self.score = Linear(hidden_channels, 1)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.context.reset_parameters()
        torch.nn.init.normal_(self.queries)
        if self.mixer is not None:
            self.mixer.reset_parameters()
        self.endpoint.reset_parameters()
        self.path.reset_parameters()
        self.score.reset_parameters()

    def forward(self, h: Tensor, past: Tensor) -> ModeOutput:
        r"""Decodes the hypotheses of every agent.

        Args:
            h (Tensor): Fused past features, shape :obj:`[N, in_channels]`.
            past (Tensor): Observed positions, shape :obj:`[N, T_obs, 2]`.

        Returns:
            ModeOutput: Hypotheses :obj:`[K, N, T_pred, 2]` (positions in
            the frame of :obj:`past`) and scores :obj:`[N, K]`.
        """
        check_decoder_inputs(h, past, self.in_channels, self.obs_len)
        parts = [self._decode(*args)
                 for args in zip(h.split(AGENT_CHUNK),
                                 past.split(AGENT_CHUNK))]
        return ModeOutput(torch.cat([p.future for p in parts], dim=1),
                          torch.cat([p.logits for p in parts], dim=0))

    def _decode(self, h: Tensor, past: Tensor) -> ModeOutput:
        n, t_pred = h.size(0), self.pred_len
        last = past[:, -1:]  # [n, 1, 2]
        local = (past - last).reshape(n, -1)
        context = self.context(torch.cat([h, local], dim=-1))
        tokens = context.unsqueeze(1) + self.queries  # [n, K, C]
        if self.mixer is not None:
            tokens = self.mixer(tokens)
        # Constant velocity, then the endpoint correction spread linearly in
        # time, then path corrections that vanish at the endpoint.
        step = (last - past[:, -2:-1]).unsqueeze(1)  # [n, 1, 1, 2]
        time = torch.arange(1, t_pred + 1, dtype=h.dtype, device=h.device)
        ramp = (time / t_pred).view(1, 1, -1, 1)
        cv = last.unsqueeze(1) + step * time.view(1, 1, -1, 1)
        bend = self.endpoint(tokens).unsqueeze(2) * ramp
        path = self.path(tokens).view(n, -1, t_pred, 2)
        path = path - path[:, :, -1:] * ramp
        future = (cv + bend + path).transpose(0, 1)  # [K, n, T, 2]
        return ModeOutput(future, self.score(tokens).squeeze(-1))

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.in_channels}, '
                f'{self.hidden_channels}, num_modes={self.num_modes}, '
                f'mixer={self.mixer is not None})')


def best_mode(future: Tensor, target: Tensor) -> Tensor:
    r"""Each agent's hypothesis with the least ADE + FDE to the truth.

    Args:
        future (Tensor): Hypotheses, shape :obj:`[K, N, T, 2]`.
        target (Tensor): True futures, shape :obj:`[N, T, 2]`.

    Returns:
        Tensor: Mode indices, shape :obj:`[N]` (no gradient).
    """
    with torch.no_grad():
        err = (future - target).norm(dim=-1)  # [K, N, T]
        return (err.mean(-1) + err[..., -1]).argmin(0)


def mode_loss(out: ModeOutput, target: Tensor,
              score_weight: float = 1.0) -> Tensor:
    r"""The winner-takes-all loss of the module docstring.

    Args:
        out (ModeOutput): Hypotheses :obj:`[K, N, T, 2]` and scores
            :obj:`[N, K]`.
        target (Tensor): True futures, shape :obj:`[N, T, 2]`.
        score_weight (float, optional): Weight of the score cross-entropy.
            (default: :obj:`1.0`)

    Returns:
        Tensor: The loss averaged over agents, a scalar.
    """
    pick = best_mode(out.future, target)
    index = pick.view(1, -1, 1, 1).expand(1, -1, *out.future.shape[2:])
    err = (out.future.gather(0, index)[0] - target).norm(dim=-1)  # [N, T]
    regression = err.mean(-1) + err[:, -1]
    return (regression.mean() +
            score_weight * F.cross_entropy(out.logits, pick))


def ranked_modes(out: ModeOutput, k: int) -> Tensor:
    r"""The :obj:`k` best-scored hypotheses of every agent, best first.

    Args:
        out (ModeOutput): Hypotheses :obj:`[K, N, T, 2]` and scores
            :obj:`[N, K]`.
        k (int): How many, :obj:`1 <= k <= K`.

    Returns:
        Tensor: Shape :obj:`[k, N, T, 2]`.
    """
    num_modes = out.future.size(0)
    if not 1 <= k <= num_modes:
        raise ValueError(f'k must be between 1 and the decoder\'s '
                         f'{num_modes} modes (got {k})')
    order = out.logits.argsort(dim=-1, descending=True)[:, :k].t()  # [k, N]
    index = order.reshape(k, -1, 1, 1).expand(-1, -1,
                                              *out.future.shape[2:])
    return out.future.gather(0, index)
