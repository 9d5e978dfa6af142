r"""Temporal mining: a transformer encoder over each agent's observed steps.

The "Temporal Mining" block of MetaTra's Dual Trajectory Transformer
(Section 3.2): a fully connected input projection, a sinusoidal positional
encoding, and a stack of classic transformer encoder layers (multi-head
self-attention over the steps of one agent, then a feed-forward network).

Choices where the paper is silent:

* **Encoder layer.** Post-norm, as in the original transformer
  (:obj:`x = LayerNorm(x + Dropout(SelfAttention(x)))`, then
  :obj:`x = LayerNorm(x + Dropout(FFN(x)))`), with a ReLU feed-forward
  network of :obj:`ffn_channels` (default :obj:`4 * hidden_channels`)
  channels. Attention is written out with plain matrix products (no fused
  kernels), so the block is twice differentiable and works under
  :func:`torch.func.functional_call`.
* **Positions.** Step :obj:`t` of the window gets the sinusoid of :obj:`t`,
  whether or not earlier steps are valid, so steps of different agents that
  share a frame share a position code. The code is added to the projected
  input without rescaling.
* **Masking.** With a :obj:`mask` (:obj:`True` = valid step), padded steps
  are zeroed on input, never attended to as keys, and their per-step outputs
  are zero; so outputs at valid steps do not depend on padded values at all.
  Every agent needs at least one valid step.
* **Pooling.** :obj:`pool='last'` (default) takes each agent's last valid
  step: the step that sees the current frame, which the decoder extrapolates
  from. :obj:`pool='mean'` averages the valid steps.

Agents are independent, so the encoder layers run on :obj:`AGENT_CHUNK`
agents at a time: the intermediate tensors of a whole batch (e.g.
:obj:`[N, T, 4H]` in the feed-forward network) would not fit in cache, and
on CPU the layers then run several times slower.
"""
import math
from typing import Optional, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn.dense import Linear

POOLS = ('last', 'mean')

#: Agents whose sequences go through the encoder layers at once.
AGENT_CHUNK = 512


def sinusoidal_encoding(max_len: int, channels: int) -> Tensor:
    r"""The positional encoding of "Attention Is All You Need".

    Args:
        max_len (int): Number of positions.
        channels (int): Encoding size.

    Returns:
        Tensor: Shape :obj:`[max_len, channels]`; even channels hold sines,
        odd channels cosines.
    """
    pos = torch.arange(max_len, dtype=torch.float).unsqueeze(1)
    freq = torch.exp(torch.arange(0, channels, 2, dtype=torch.float) *
                     (-math.log(10000.0) / channels))
    out = torch.zeros(max_len, channels)
    out[:, 0::2] = torch.sin(pos * freq)
    out[:, 1::2] = torch.cos(pos * freq)[:, :channels // 2]
    return out


class TemporalEncoderLayer(nn.Module):
    r"""One post-norm transformer encoder layer over the steps of each agent.

    Args:
        channels (int): Feature size :obj:`H`.
        heads (int): Attention heads; must divide :obj:`channels`.
        ffn_channels (int): Hidden size of the feed-forward network.
        dropout (float): Dropout on attention weights and residual branches.
    """
    def __init__(self, channels: int, heads: int, ffn_channels: int,
                 dropout: float = 0.0):
        super().__init__()
        self.channels = channels
        self.heads = heads
        self.dropout = dropout
        self.qkv = Linear(channels, 3 * channels)
        self.out = Linear(channels, channels)
        self.norm1 = nn.LayerNorm(channels)
        self.ffn1 = Linear(channels, ffn_channels)
        self.ffn2 = Linear(ffn_channels, channels)
        self.norm2 = nn.LayerNorm(channels)

    def reset_parameters(self) -> None:
        for module in (self.qkv, self.out, self.norm1, self.ffn1, self.ffn2,
                       self.norm2):
            module.reset_parameters()

    def forward(self, h: Tensor, mask: Optional[Tensor] = None) -> Tensor:
        r"""
        Args:
            h (Tensor): Step features, shape :obj:`[N, T, H]`.
            mask (Tensor, optional): Valid steps, bool :obj:`[N, T]`.

        Returns:
            Tensor: Shape :obj:`[N, T, H]`.
        """
        n, t, c = h.shape
        d = c // self.heads
        q, k, v = self.qkv(h).view(n, t, 3, self.heads, d).permute(
            2, 0, 3, 1, 4)  # Each [N, heads, T, d].
        # Scores with keys along dim -2, [N, heads, T_key, T_query]: a
        # softmax over a short strided dim is several times faster on CPU.
        score = k @ q.transpose(-1, -2) / math.sqrt(d)
        if mask is not None:
            score = score.masked_fill(~mask.view(n, 1, t, 1),
                                      torch.finfo(score.dtype).min)
        attn = F.dropout(score.softmax(dim=-2), self.dropout, self.training)
        att = (attn.transpose(-1, -2) @ v).transpose(1, 2).reshape(n, t, c)
        h = self.norm1(h + F.dropout(self.out(att), self.dropout,
                                     self.training))
        ffn = self.ffn2(F.dropout(F.relu(self.ffn1(h)), self.dropout,
                                  self.training))
        return self.norm2(h + F.dropout(ffn, self.dropout, self.training))


class TemporalMining(nn.Module):
    r"""Transformer encoder of each agent's observed trajectory.

    Args:
        in_channels (int): Input features per step :obj:`F`.
        hidden_channels (int): Output features :obj:`H`.
        heads (int): Attention heads; must divide :obj:`hidden_channels`.
            (default: :obj:`4`)
        num_layers (int): Encoder layers. (default: :obj:`2`)
        dropout (float): Dropout probability. (default: :obj:`0.0`)
        max_len (int): Longest sequence the positional encoding covers.
            (default: :obj:`64`)
        pool (str): :obj:`"last"` (last valid step) or :obj:`"mean"` (mean
            of the valid steps). (default: :obj:`"last"`)
        ffn_channels (int, optional): Feed-forward size; :obj:`None` gives
            :obj:`4 * hidden_channels`.
    """
    def __init__(self, in_channels: int, hidden_channels: int, heads: int = 4,
                 num_layers: int = 2, dropout: float = 0.0, max_len: int = 64,
                 pool: str = 'last', ffn_channels: Optional[int] = None):
        super().__init__()
        if hidden_channels % heads != 0:
            raise ValueError(f'hidden_channels ({hidden_channels}) must be '
                             f'divisible by heads ({heads})')
        if pool not in POOLS:
            raise ValueError(f'pool must be one of {POOLS} (got {pool!r})')
        self.in_channels = in_channels
        self.hidden_channels = hidden_channels
        self.heads = heads
        self.num_layers = num_layers
        self.max_len = max_len
        self.pool = pool
        self.lin = Linear(in_channels, hidden_channels)
        self.register_buffer('pos_encoding',
                             sinusoidal_encoding(max_len, hidden_channels),
                             persistent=False)
        self.layers = nn.ModuleList([
            TemporalEncoderLayer(hidden_channels, heads,
                                 ffn_channels or 4 * hidden_channels, dropout)
            for _ in range(num_layers)
        ])

    def reset_parameters(self) -> None:
        self.lin.reset_parameters()
        for layer in self.layers:
            layer.reset_parameters()

    def forward(self, x: Tensor,
                mask: Optional[Tensor] = None) -> Tuple[Tensor, Tensor]:
        r"""
        Args:
            x (Tensor): Step features, shape :obj:`[N, T, F]`.
            mask (Tensor, optional): Valid steps, bool :obj:`[N, T]`
                (:obj:`True` = valid); all steps are valid if :obj:`None`.

        Returns:
            Tuple[Tensor, Tensor]: Per-step features :obj:`[N, T, H]` (zero at
            padded steps) and pooled features :obj:`[N, H]`.
        """
        if x.dim() != 3:
            raise ValueError(f'x must have shape [N, T, F] (got '
                             f'{list(x.shape)})')
        n, t, _ = x.shape
        if t > self.max_len:
            raise ValueError(f'{t} steps exceed max_len={self.max_len}')
        if mask is not None:
            if mask.shape != (n, t) or mask.dtype != torch.bool:
                raise ValueError(f'mask must be a bool tensor of shape '
                                 f'{[n, t]} (got {mask.dtype} '
                                 f'{list(mask.shape)})')
            empty = (~mask.any(dim=1)).nonzero().view(-1)
            if empty.numel() > 0:
                raise ValueError(f'agents {empty.tolist()} have no valid '
                                 f'step in mask')
            x = x.masked_fill(~mask.unsqueeze(-1), 0.0)

        x_parts = x.split(AGENT_CHUNK)
        mask_parts = ([None] * len(x_parts) if mask is None else
                      mask.split(AGENT_CHUNK))
        h = torch.cat([self._encode(x_part, mask_part)
                       for x_part, mask_part in zip(x_parts, mask_parts)])
        if mask is None:
            pooled = h[:, -1] if self.pool == 'last' else h.mean(dim=1)
            return h, pooled

        h = h.masked_fill(~mask.unsqueeze(-1), 0.0)
        if self.pool == 'last':
            steps = torch.arange(t, device=x.device).expand(n, t)
            last = torch.where(mask, steps, -1).amax(dim=1)
            pooled = h[torch.arange(n, device=x.device), last]
        else:
            pooled = h.sum(dim=1) / mask.sum(dim=1, keepdim=True).to(h.dtype)
        return h, pooled

    def _encode(self, x: Tensor, mask: Optional[Tensor]) -> Tensor:
        # Projection, positions and encoder layers: [n, T, F] -> [n, T, H].
        h = self.lin(x) + self.pos_encoding[:x.size(1)].to(x.dtype)
        for layer in self.layers:
            h = layer(h, mask)
        return h

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.in_channels}, '
                f'{self.hidden_channels}, heads={self.heads}, '
                f'num_layers={self.num_layers}, pool={self.pool!r})')
