r"""The Dual Trajectory Transformer (Dual-TT) encoder of MetaTra.

Section 3.2 of the paper fuses two paths over a scene graph (the layout of
:mod:`metatra_pyg.data.scene`):

* **interacted-temporal (IT)**: each step is embedded by a linear layer, a
  :class:`~metatra_pyg.nn.RelationAttention` runs on the time-expanded graph
  of every observed frame's relations (node :obj:`(i, t)` is
  :obj:`i * T + t`, see :func:`~metatra_pyg.data.time_expanded_edge_index`;
  without per-frame relations, the last frame's graph at every frame, see
  :func:`~metatra_pyg.data.static_time_edge_index`), and a
  :class:`~metatra_pyg.nn.TemporalMining` then encodes each agent's
  sequence of per-frame interaction features;
* **temporal-interacted (TI)**: a :class:`~metatra_pyg.nn.TemporalMining`
  encodes each agent's observed steps, and a
  :class:`~metatra_pyg.nn.RelationAttention` mixes the pooled features over
  the relations of the last observed frame (:obj:`edge_index`);

and concatenates them: :obj:`[h_IT || h_TI]`, shape :obj:`[N, 2H]` per node
type.

Choices where the paper is silent:

* All node types share the step embedding and the two temporal encoders
  (so they share one input size); node-type specific weights live in the
  relation attention layers (one projection per node type, one attention
  vector per relation).
* The semantic attention of the IT path is pooled per scene with the scene
  of agent :obj:`i` repeated for its :obj:`T` agent-frame nodes, so it is
  shared by the frames of a scene.
* Every agent is observed at every step (the windows of
  :func:`~metatra_pyg.data.sliding_windows`), so no step mask is taken;
  :class:`~metatra_pyg.nn.TemporalMining` itself supports one.
* The optional per-step output is :obj:`[IT steps || TI steps]`,
  :obj:`[N, T, 2H]`: the IT temporal encoder's steps (interaction-aware) and
  the TI temporal encoder's steps (before its last-frame interaction).
"""
from typing import Dict, Optional, Tuple, Union

import torch
from torch import Tensor, nn
from torch_geometric.data import HeteroData
from torch_geometric.nn.dense import Linear
from torch_geometric.typing import Adj, EdgeType, Metadata, NodeType

from metatra_pyg.data.scene import (static_time_edge_index,
                                    time_edge_index_dict)
from metatra_pyg.nn.relation_attention import (RelationAttention,
                                               coo_edge_index)
from metatra_pyg.nn.inputs import check_graph_inputs
from metatra_pyg.nn.temporal_mining import TemporalMining

TensorDict = Dict[NodeType, Tensor]
EdgeTensorDict = Dict[EdgeType, Tensor]


class DualTT(nn.Module):
    r"""Dual Trajectory Transformer: interacted-temporal and
    temporal-interacted paths, fused by concatenation.

    The arguments come in PyG's order, :obj:`in_channels, hidden_channels,
    metadata` (as :class:`~metatra_pyg.nn.RelationAttention`); the order of
    earlier releases, metadata first, is refused with a one-line error.

    Args:
        in_channels (int or Dict[str, int]): Step features :obj:`F` (4 for
            scene graphs), one size for all node types (a dict must give
            them all the same size); :obj:`-1` infers it on the first call.
        hidden_channels (int): Size :obj:`H` of each path's output (the
            fused output has :obj:`2 H` channels).
        metadata (Tuple[List[str], List[Tuple[str, str, str]]]): Node and
            edge types, e.g. :meth:`~metatra_pyg.data.SceneSchema.metadata`.
        heads (int): Attention heads of all layers; must divide :obj:`H`.
            (default: :obj:`4`)
        num_layers (int): Encoder layers of each temporal encoder.
            (default: :obj:`2`)
        dropout (float): Dropout probability. (default: :obj:`0.0`)
        max_len (int): Longest observed sequence. (default: :obj:`64`)
        pool (str): Temporal pooling, :obj:`"last"` or :obj:`"mean"` (see
            :class:`~metatra_pyg.nn.TemporalMining`). (default: :obj:`"last"`)
        semantic_pooling (str): :obj:`"graph"` or :obj:`"batch"` (see
            :class:`~metatra_pyg.nn.RelationAttention`).
            (default: :obj:`"graph"`)
        add_self_loops (bool): Self-loops in same-type relations.
            (default: :obj:`True`)
        edge_dim (int, optional): Size of the edge features of both relation
            attention layers (e.g. relative positions and velocities, see
            :class:`~metatra_pyg.nn.RelationAttention`); :obj:`None` for
            none. (default: :obj:`None`)
    """
    def __init__(self, in_channels: Union[int, Dict[NodeType, int]],
                 hidden_channels: int, metadata: Metadata, heads: int = 4,
                 num_layers: int = 2,
                 dropout: float = 0.0, max_len: int = 64, pool: str = 'last',
                 semantic_pooling: str = 'graph',
                 add_self_loops: bool = True,
                 edge_dim: Optional[int] = None):
        super().__init__()
        if isinstance(in_channels, (tuple, list)):
            raise TypeError('DualTT takes (in_channels, hidden_channels, '
                            'metadata), in PyG\'s order; the metadata came '
                            'first')
        if isinstance(in_channels, dict):
            sizes = set(in_channels.values())
            if len(sizes) != 1:
                raise ValueError(f'DualTT shares its step embedding across '
                                 f'node types, so in_channels must give one '
                                 f'size (got {in_channels})')
            (in_channels, ) = sizes
        self.in_channels = in_channels
        self.edge_dim = edge_dim
        self.hidden_channels = hidden_channels
        self.node_types = list(metadata[0])
        self.edge_types = [tuple(et) for et in metadata[1]]

        def temporal(channels: int) -> TemporalMining:
            return TemporalMining(channels, hidden_channels, heads,
                                  num_layers, dropout, max_len, pool)

        def relational() -> RelationAttention:
            return RelationAttention(hidden_channels, hidden_channels,
                                     metadata, heads, dropout,
                                     semantic_pooling=semantic_pooling,
                                     add_self_loops=add_self_loops,
                                     edge_dim=edge_dim)

        self.step_embed = Linear(in_channels, hidden_channels)
        self.it_relation = relational()
        self.it_temporal = temporal(hidden_channels)
        self.ti_temporal = temporal(in_channels)
        self.ti_relation = relational()

    def reset_parameters(self) -> None:
        for module in (self.step_embed, self.it_relation, self.it_temporal,
                       self.ti_temporal, self.ti_relation):
            module.reset_parameters()

    @staticmethod
    def scene_inputs(data: HeteroData) -> Tuple:
        r"""The tensor dicts :meth:`forward` takes, from a scene graph or a
        :class:`~torch_geometric.data.Batch` of them: :obj:`(x_dict,
        edge_index_dict, frame_edge_index_dict, batch_dict)`, with the
        time-expanded per-frame relations of
        :func:`~metatra_pyg.data.time_edge_index_dict` (:obj:`batch_dict`
        is :obj:`None` for a single scene). Use as
        :obj:`model(*DualTT.scene_inputs(batch))`."""
        batch_dict = data.collect('batch', allow_empty=True) or None
        return (data.x_dict, data.edge_index_dict,
                time_edge_index_dict(data), batch_dict)

    def forward(
        self,
        x_dict: TensorDict,
        edge_index_dict: Dict[EdgeType, Adj],
        frame_edge_index_dict: Optional[EdgeTensorDict] = None,
        batch_dict: Optional[TensorDict] = None,
        edge_attr_dict: Optional[EdgeTensorDict] = None,
        frame_edge_attr_dict: Optional[EdgeTensorDict] = None,
        return_step_features: bool = False,
    ) -> Union[TensorDict, Tuple[TensorDict, TensorDict]]:
        r"""
        Args:
            x_dict (Dict[str, Tensor]): Step features per node type,
                shape :obj:`[N_nt, T, F]`.
            edge_index_dict (Dict[Tuple[str, str, str], Adj]): Relations at
                the last observed frame, :obj:`[2, E_r]` or a sparse
                transposed adjacency (see
                :class:`~metatra_pyg.nn.RelationAttention`).
            frame_edge_index_dict (Dict[EdgeType, Tensor], optional):
                Relations at every observed frame on agent-frame nodes
                (node :obj:`(i, t)` is :obj:`i * T + t`), shape
                :obj:`[2, E'_r]` (e.g. a scene's :obj:`time_edge_index`, see
                :class:`~metatra_pyg.data.transforms.TimeExpand`). If
                :obj:`None`, the last frame's relations hold at every frame.
            batch_dict (Dict[str, Tensor], optional): Scene of each agent,
                shape :obj:`[N_nt]`; one scene if :obj:`None`.
            edge_attr_dict (Dict[Tuple[str, str, str], Tensor], optional):
                Features of the last-frame edges, shape
                :obj:`[E_r, edge_dim]`; required with :obj:`edge_dim`.
            frame_edge_attr_dict (Dict[EdgeType, Tensor], optional):
                Features of the per-frame edges, shape
                :obj:`[E'_r, edge_dim]`; required with :obj:`edge_dim` and
                :obj:`frame_edge_index_dict` (without the latter the
                last-frame features repeat at every frame).
            return_step_features (bool): Also return per-step features
                :obj:`[N_nt, T, 2H]`. (default: :obj:`False`)

        Returns:
            Fused agent features per node type, shape :obj:`[N_nt, 2H]`, and
            the per-step features if :obj:`return_step_features`.
        """
        check_graph_inputs(x_dict, edge_index_dict, self.node_types,
                           self.in_channels, frame_edge_index_dict, True)
        num_steps = {x.size(1) for x in x_dict.values()}
        if len(num_steps) != 1:
            raise ValueError(f'node types have different numbers of observed '
                             f'steps {sorted(num_steps)}')
        (t, ) = num_steps
        if frame_edge_index_dict is None:
            frame_edge_index_dict = {
                et: static_time_edge_index(coo_edge_index(adj), t)
                for et, adj in edge_index_dict.items()}
            if edge_attr_dict is not None:
                frame_edge_attr_dict = {et: attr.repeat(t, 1)
                                        for et, attr in edge_attr_dict.items()}

        # Interacted-temporal path: relations at every frame, then time.
        step_dict = {nt: self.step_embed(x).reshape(-1, self.hidden_channels)
                     for nt, x in x_dict.items()}
        step_batch = None if batch_dict is None else {
            nt: b.repeat_interleave(t) for nt, b in batch_dict.items()}
        inter_dict = self.it_relation(step_dict, frame_edge_index_dict,
                                      step_batch, frame_edge_attr_dict)

        it_dict, ti_dict, steps_dict = {}, {}, {}
        for nt, x in x_dict.items():
            it_steps, it_dict[nt] = self.it_temporal(
                inter_dict[nt].view(x.size(0), t, self.hidden_channels))
            ti_steps, ti_dict[nt] = self.ti_temporal(x)
            steps_dict[nt] = torch.cat([it_steps, ti_steps], dim=-1)

        # Temporal-interacted path: time, then relations at the last frame.
        ti_dict = self.ti_relation(ti_dict, edge_index_dict, batch_dict,
                                   edge_attr_dict)
        out_dict = {nt: torch.cat([it_dict[nt], ti_dict[nt]], dim=-1)
                    for nt in x_dict}
        if return_step_features:
            return out_dict, steps_dict
        return out_dict

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.in_channels}, '
                f'{self.hidden_channels}, node_types={len(self.node_types)}, '
                f'relations={len(self.edge_types)})')
