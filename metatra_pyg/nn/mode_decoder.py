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
4. **Refinement** (optional, :obj:`refine=True`, propose-then-refine as in
   QCNet). Each first-stage hypothesis (detached) is embedded by an MLP and
   added to its token; a second transformer layer over the :obj:`K` tokens
   and an MLP give per-step corrections of the hypothesis. The first-stage
   hypotheses are kept in :obj:`ModeOutput.proposal` and trained too.
5. **Scores.** A linear head gives one logit per token (after the
   refinement, if any): the mode's confidence, which ranks the hypotheses
   (:func:`ranked_modes`).

Training (:func:`mode_loss`): the hypothesis closest to the truth (least
ADE + FDE, picked without gradients) is the winner of each agent; the loss
is the winner's mean Euclidean step error plus its endpoint error, plus the
cross-entropy of the scores with the winner as label. Only the winner's path
gets a regression gradient. With a refinement stage the proposals get the
same regression term, with their own winner.

Unlike the CVAE's :obj:`K` independent prior samples, the :obj:`K`
hypotheses are deterministic: the same input gives the same :obj:`K`
futures. Agents are decoded :obj:`AGENT_CHUNK` at a time (the
:obj:`[N, K, C]` activations of a whole batch would not fit in cache).
"""
from typing import NamedTuple, Optional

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
        proposal (Tensor, optional): The first-stage hypotheses of a
            decoder with a refinement stage, shape :obj:`[K, N, T_pred, 2]`
            (:obj:`None` without one).
    """
    future: Tensor
    logits: Tensor
    proposal: Optional[Tensor] = None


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
        refine (bool, optional): A refinement stage (see the module
            docstring). (default: :obj:`False`)
    """
    def __init__(self, in_channels: int, hidden_channels: int, obs_len: int,
                 pred_len: int, num_modes: int = 20, heads: int = 4,
                 mixer: bool = True, refine: bool = False):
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
        self.refine = refine
        if refine:
            self.proposal_embedding = MLP(
                [2 * pred_len, hidden_channels, hidden_channels], act='relu',
                norm=None)
            self.refiner = TemporalEncoderLayer(hidden_channels, heads,
                                                2 * hidden_channels)
            self.correction = MLP([hidden_channels, hidden_channels,
                                   2 * pred_len], act='relu', norm=None)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.context.reset_parameters()
        torch.nn.init.normal_(self.queries)
        if self.mixer is not None:
            self.mixer.reset_parameters()
        self.endpoint.reset_parameters()
        self.path.reset_parameters()
        self.score.reset_parameters()
        if self.refine:
            self.proposal_embedding.reset_parameters()
            self.refiner.reset_parameters()
            self.correction.reset_parameters()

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
        return ModeOutput(
            torch.cat([p.future for p in parts], dim=1),
            torch.cat([p.logits for p in parts], dim=0),
            torch.cat([p.proposal for p in parts], dim=1) if self.refine
            else None)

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
        future = cv + bend + path  # [n, K, T, 2]
        if not self.refine:
            return ModeOutput(future.transpose(0, 1),
                              self.score(tokens).squeeze(-1))
        proposal = future
        shape = (n, -1, 2 * t_pred)
        tokens = self.refiner(tokens + self.proposal_embedding(
            (proposal.detach() - last.unsqueeze(1)).reshape(shape)))
        future = proposal + self.correction(tokens).view(n, -1, t_pred, 2)
        return ModeOutput(future.transpose(0, 1),
                          self.score(tokens).squeeze(-1),
                          proposal.transpose(0, 1))

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.in_channels}, '
                f'{self.hidden_channels}, num_modes={self.num_modes}, '
                f'mixer={self.mixer is not None}'
                f'{", refine=True" if self.refine else ""})')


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
    loss = (winner_error(out.future, target, pick) +
            score_weight * F.cross_entropy(out.logits, pick))
    if out.proposal is not None:
        loss = loss + winner_error(out.proposal, target,
                                   best_mode(out.proposal, target))
    return loss


def winner_error(future: Tensor, target: Tensor, pick: Tensor) -> Tensor:
    r"""Mean over agents of the picked hypothesis' ADE + FDE.

    Args:
        future (Tensor): Hypotheses, shape :obj:`[K, N, T, 2]`.
        target (Tensor): True futures, shape :obj:`[N, T, 2]`.
        pick (Tensor): Each agent's hypothesis, shape :obj:`[N]`.

    Returns:
        Tensor: A scalar, differentiable in the picked hypotheses only.
    """
    index = pick.view(1, -1, 1, 1).expand(1, -1, *future.shape[2:])
    err = (future.gather(0, index)[0] - target).norm(dim=-1)  # [N, T]
    return (err.mean(-1) + err[:, -1]).mean()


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
