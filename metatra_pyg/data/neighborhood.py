"""Radius neighbourhoods, batch-aware and chunked.

PyG 2.8's :func:`torch_geometric.nn.radius_graph` needs :obj:`pyg-lib`, which
is not available everywhere, so the library builds its own. Memory is
:obj:`O(chunk_size * N)` per call, never :obj:`O(N^2 T)`.
"""
from typing import Optional

import torch
from torch import Tensor


def radius_edges(pos: Tensor, radius: float, batch: Optional[Tensor] = None,
                 loop: bool = False, chunk_size: int = 1024) -> Tensor:
    r"""All pairs of points closer than :obj:`radius` (inclusive).

    Args:
        pos (Tensor): Points, shape :obj:`[N, D]`.
        radius (float): Distance threshold, in the unit of :obj:`pos`.
        batch (Tensor, optional): Graph of each point, shape :obj:`[N]`;
            points of different graphs are never paired.
        loop (bool): Whether to pair each point with itself.
        chunk_size (int): Number of target points handled at once.

    Returns:
        Tensor: :obj:`edge_index` of shape :obj:`[2, E]` with sources in row
        0 and targets in row 1, sorted by target, then source.
    """
    if pos.dim() != 2:
        raise ValueError(f'pos must have shape [N, D] (got {list(pos.shape)})')
    num_nodes = pos.size(0)
    if batch is not None and batch.numel() != num_nodes:
        raise ValueError(f'batch has {batch.numel()} entries for '
                         f'{num_nodes} points')
    out = []
    for lo in range(0, num_nodes, chunk_size):
        hi = min(lo + chunk_size, num_nodes)
        close = torch.cdist(pos[lo:hi], pos) <= radius
        if batch is not None:
            close &= batch[lo:hi, None] == batch[None, :]
        if not loop:
            close[torch.arange(hi - lo), torch.arange(lo, hi)] = False
        dst, src = close.nonzero(as_tuple=True)
        out.append(torch.stack([src, dst + lo]))
    if not out:
        return torch.empty(2, 0, dtype=torch.long, device=pos.device)
    return torch.cat(out, dim=1)
