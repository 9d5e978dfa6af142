r"""Checks of the inputs of the layers, run at the top of their
:meth:`forward`: a wrong input is one :class:`ValueError` naming it and the
expected shape, instead of torch's errors from deep inside (``mat1 and mat2
shapes cannot be multiplied``, an index out of range, a :class:`KeyError`
of an unknown node type)."""
from typing import Dict, Mapping, Optional, Sequence, Tuple, Union

import torch
from torch import Tensor
from torch_geometric.utils import is_sparse

EdgeType = Tuple[str, str, str]


def check_features(name: str, x: Tensor, shape: Sequence[Optional[int]]
                   ) -> None:
    r"""Raises :class:`ValueError` unless :obj:`x` is a floating-point
    tensor of :obj:`shape` (:obj:`None`, or a negative size, matches any
    size), e.g. :obj:`check_features('past', past, [None, 64])`."""
    expected = '[' + ', '.join('*' if s is None or s < 0 else str(s)
                               for s in shape) + ']'
    if not isinstance(x, Tensor) or not x.is_floating_point():
        what = (f'a {x.dtype} tensor' if isinstance(x, Tensor) else
                type(x).__name__)
        raise ValueError(f'{name} must be a floating-point tensor of shape '
                         f'{expected} (got {what})')
    if x.dim() != len(shape) or any(
            s is not None and s >= 0 and s != got
            for s, got in zip(shape, x.shape)):
        raise ValueError(f'{name} must have shape {expected} (got '
                         f'{list(x.shape)})')


def check_decoder_inputs(h: Tensor, past: Tensor, in_channels: int,
                         obs_len: int) -> None:
    r"""The inputs of a decoder: fused features :obj:`h [N, in_channels]`
    and observed positions :obj:`past [N, obs_len, 2]`."""
    check_features('features', h, [None, in_channels])
    check_features('observed trajectory', past, [h.size(0), obs_len, 2])


def check_node_features(name: str, x_dict: Mapping[str, Tensor],
                        node_types: Sequence[str],
                        shape: Mapping[str, Sequence[Optional[int]]]
                        ) -> None:
    r"""Checks a dict of node features: every key is one of
    :obj:`node_types` and every value has the :func:`check_features`
    :obj:`shape[node_type]`."""
    for nt, x in x_dict.items():
        if nt not in node_types:
            raise ValueError(f'{name} has node type {nt!r}, which the layer '
                             f'does not know (it knows '
                             f'{", ".join(map(repr, node_types))})')
        check_features(f'{name}[{nt!r}]', x, shape[nt])


def check_edge_index(name: str, edge_index: Tensor, num_src: int,
                     num_dst: int) -> None:
    r"""Raises :class:`ValueError` unless :obj:`edge_index` is an integer
    tensor of shape :obj:`[2, E]` whose sources are below :obj:`num_src`
    and targets below :obj:`num_dst` (and not negative); a sparse
    adjacency must have shape :obj:`[num_dst, num_src]`."""
    if is_sparse(edge_index):
        size = (edge_index.size(0), edge_index.size(1))
        if size != (num_dst, num_src):
            raise ValueError(f'{name} must be a sparse adjacency of shape '
                             f'[{num_dst}, {num_src}] (got {list(size)})')
        return
    if not isinstance(edge_index, Tensor) or edge_index.dtype not in (
            torch.long, torch.int):
        raise ValueError(f'{name} must be an integer tensor of shape [2, E] '
                         f'(got {getattr(edge_index, "dtype", edge_index)})')
    if edge_index.dim() != 2 or edge_index.size(0) != 2:
        raise ValueError(f'{name} must have shape [2, E] (got '
                         f'{list(edge_index.shape)})')
    if edge_index.numel() == 0:
        return
    for row, limit, what in ((0, num_src, 'source'),
                             (1, num_dst, 'target')):
        low, high = int(edge_index[row].min()), int(edge_index[row].max())
        if low < 0 or high >= limit:
            bad = low if low < 0 else high
            raise ValueError(f'{name} has {what} index {bad}, outside the '
                             f'{limit} {what} nodes')


def check_edge_indices(name: str, edge_index_dict: Mapping[EdgeType, Tensor],
                       num_nodes: Dict[str, int], per_node: int = 1) -> None:
    r"""Checks every :obj:`edge_index` of a dict whose edge type's node
    types are in :obj:`num_nodes` (:func:`check_edge_index`), on
    :obj:`per_node` nodes per agent (e.g. :obj:`T` agent-frame nodes)."""
    for et, edge_index in edge_index_dict.items():
        src, _, dst = et
        if src in num_nodes and dst in num_nodes:
            check_edge_index(f'{name}[{et!r}]', edge_index,
                             num_nodes[src] * per_node,
                             num_nodes[dst] * per_node)


def check_graph_inputs(x_dict: Mapping[str, Tensor],
                       edge_index_dict: Mapping[EdgeType, Tensor],
                       node_types: Sequence[str],
                       channels: Union[int, Mapping[str, int]],
                       frame_edge_index_dict: Optional[
                           Mapping[EdgeType, Tensor]] = None,
                       steps: bool = False) -> None:
    r"""The checks of a heterogeneous layer's inputs: :obj:`x_dict` of
    known node types with :obj:`channels` features (per node type, -1:
    any), of shape :obj:`[N, C]`, or :obj:`[N, T, C]` with :obj:`steps`;
    :obj:`edge_index_dict` within the agents, and
    :obj:`frame_edge_index_dict` within the agent-frame nodes
    :obj:`N * T`."""
    sizes = channels if isinstance(channels, Mapping) else {
        nt: channels for nt in node_types}
    shape = {nt: [None, None, sizes[nt]] if steps else [None, sizes[nt]]
             for nt in node_types}
    check_node_features('x_dict', x_dict, node_types, shape)
    num_nodes = {nt: x.size(0) for nt, x in x_dict.items()}
    check_edge_indices('edge_index_dict', edge_index_dict, num_nodes)
    if frame_edge_index_dict is not None and x_dict:
        steps_of = next(iter(x_dict.values())).size(1)
        check_edge_indices('frame_edge_index_dict', frame_edge_index_dict,
                           num_nodes, steps_of)
