r"""Relation attention: HAN-style interacted mining over typed relations.

The "Interacted Mining" block of MetaTra's Dual Trajectory Transformer
(Section 3.2, Eqs. 1-4), on a PyG heterogeneous graph whose edge types
:obj:`(src, relation, dst)` are the relations:

1. every node type's features are projected, :obj:`h = W_nt x + b_nt`, and
   split into :obj:`K` heads;
2. per edge type :obj:`r`, GAT-style node-level attention over the incoming
   neighbours, :obj:`beta_ij^r = softmax_j(LeakyReLU(a_r^T [h_i || h_j]))`
   (per head; the LeakyReLU is GAT's and
   :class:`~torch_geometric.nn.HANConv`'s; the paper's Eq. 1 omits it), then
   :obj:`h_i^r = ReLU(sum_j beta_ij^r h_j)` with the heads concatenated;
3. per destination node type, semantic attention over its incoming relations,
   :obj:`gamma^r = softmax_r(mean_i q^T tanh(W h_i^r + b))`, and the fusion
   :obj:`h_i = sum_r gamma^r h_i^r`.

Choices where the paper is silent:

* **Semantic pooling.** The paper's mean in Eq. 3 runs over "all nodes".
  With :obj:`semantic_pooling='graph'` (default) the mean is taken per graph
  of a mini-batch (given by :obj:`batch_dict`), so each scene gets its own
  :obj:`gamma` and its output does not depend on the other scenes batched
  with it. :obj:`semantic_pooling='batch'` averages over every node of the
  input, exactly as :class:`~torch_geometric.nn.HANConv` does (with
  :obj:`add_self_loops=False` the layer then equals :obj:`HANConv`).
* **Nodes without neighbours.** A node with no incoming edge of relation
  :obj:`r` gets a zero message, so :obj:`h_i^r = 0` (well defined, no NaN).
  With :obj:`add_self_loops=True` (default, as in
  :class:`~torch_geometric.nn.GATConv`) every relation between nodes of the
  same type also lets each node attend to itself, so an agent that is alone
  still keeps its own features; relations between different node types get
  no self-loops. A node type that no relation points to gets zeros.
* **Edge features.** With :obj:`edge_dim` set, every relation :obj:`r` also
  projects an edge feature :obj:`e_ij` (e.g. the relative position and
  velocity of :obj:`j` seen from :obj:`i`) to :obj:`W_r e_ij`, split into
  heads like the nodes; it enters the logits,
  :obj:`a_r^T [h_i || h_j] + b_r^T W_r e_ij`, and the message,
  :obj:`beta_ij^r (h_j + W_r e_ij)` (as
  :class:`~torch_geometric.nn.TransformerConv` does), so a neighbour's
  message says where it is. Added self-loops get zero edge features.
* **Missing relations.** Every edge type of :obj:`metadata` must be in
  :obj:`edge_index_dict` (an empty :obj:`[2, 0]` tensor when no pair is
  related); scene graphs of :mod:`metatra_pyg.data.scene` always declare
  them. This keeps the order of the semantic weights fixed.

Only COO scatter operations are used (:func:`torch_geometric.utils.softmax`
with an index, index-add and scatter mean), so the layer is twice
differentiable and works under :func:`torch.func.functional_call`. Relations
are looped over in Python; graphs of a mini-batch are not. The weighted
messages :obj:`beta_ij^r h_j` are gathered and summed
:obj:`EDGE_CHUNK` edges at a time: materialising all :obj:`[E, C]` messages
of a time-expanded scene batch (millions of edges) costs several times more
on CPU than the arithmetic, in fresh memory and cache misses.
"""
from typing import Dict, List, Optional, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn.dense import Linear
from torch_geometric.nn.inits import glorot
from torch_geometric.typing import EdgeType, Metadata, NodeType
from torch_geometric.utils import add_self_loops, remove_self_loops, softmax
from torch_geometric.utils import scatter

SEMANTIC_POOLINGS = ('graph', 'batch')

#: Edges whose messages are gathered and summed at once (a few MB of
#: messages, which stay in cache).
EDGE_CHUNK = 8192


class RelationAttention(nn.Module):
    r"""Node-level attention per relation, then semantic attention across
    relations (see the module docstring for the equations).

    Args:
        in_channels (int or Dict[str, int]): Input size, for all node types
            or per node type.
        out_channels (int): Output size :obj:`C` (all heads together).
        metadata (Tuple[List[str], List[Tuple[str, str, str]]]): Node types
            and edge types (relations), as
            :meth:`~metatra_pyg.data.SceneSchema.metadata` gives them.
        heads (int): Attention heads :obj:`K`; must divide :obj:`C`.
            (default: :obj:`4`)
        dropout (float): Dropout on the node-level attention weights.
            (default: :obj:`0.0`)
        negative_slope (float): LeakyReLU slope of the attention logits.
            (default: :obj:`0.2`)
        semantic_pooling (str): :obj:`"graph"` (semantic mean per graph) or
            :obj:`"batch"` (over all nodes, like :obj:`HANConv`).
            (default: :obj:`"graph"`)
        add_self_loops (bool): Add self-loops to relations between nodes of
            one type. (default: :obj:`True`)
        edge_dim (int, optional): Size of the edge features of every
            relation; :obj:`None` for none. (default: :obj:`None`)
    """
    def __init__(self, in_channels: Union[int, Dict[NodeType, int]],
                 out_channels: int, metadata: Metadata, heads: int = 4,
                 dropout: float = 0.0, negative_slope: float = 0.2,
                 semantic_pooling: str = 'graph', add_self_loops: bool = True,
                 edge_dim: Optional[int] = None):
        super().__init__()
        if out_channels % heads != 0:
            raise ValueError(f'out_channels ({out_channels}) must be '
                             f'divisible by heads ({heads})')
        if semantic_pooling not in SEMANTIC_POOLINGS:
            raise ValueError(f'semantic_pooling must be one of '
                             f'{SEMANTIC_POOLINGS} (got {semantic_pooling!r})')
        node_types, edge_types = metadata
        if not isinstance(in_channels, dict):
            in_channels = {nt: in_channels for nt in node_types}
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.node_types: List[NodeType] = list(node_types)
        self.edge_types: List[EdgeType] = [tuple(et) for et in edge_types]
        self.heads = heads
        self.dropout = dropout
        self.negative_slope = negative_slope
        self.semantic_pooling = semantic_pooling
        self.add_self_loops = add_self_loops
        self.edge_dim = edge_dim

        self.proj = nn.ModuleDict(
            {nt: Linear(in_channels[nt], out_channels) for nt in node_types})
        dim = out_channels // heads
        self.lin_src = nn.ParameterDict()
        self.lin_dst = nn.ParameterDict()
        for et in self.edge_types:
            key = '__'.join(et)
            self.lin_src[key] = nn.Parameter(torch.empty(1, heads, dim))
            self.lin_dst[key] = nn.Parameter(torch.empty(1, heads, dim))
        self.lin_edge = nn.ModuleDict()
        self.att_edge = nn.ParameterDict()
        if edge_dim is not None:
            for et in self.edge_types:
                key = '__'.join(et)
                self.lin_edge[key] = Linear(edge_dim, out_channels,
                                            bias=False)
                self.att_edge[key] = nn.Parameter(torch.empty(1, heads, dim))
        self.k_lin = nn.Linear(out_channels, out_channels)
        self.q = nn.Parameter(torch.empty(1, out_channels))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for lin in self.proj.values():
            lin.reset_parameters()
        glorot(self.lin_src)
        glorot(self.lin_dst)
        for lin in self.lin_edge.values():
            lin.reset_parameters()
        glorot(self.att_edge)
        self.k_lin.reset_parameters()
        glorot(self.q)

    def relations_into(self, node_type: NodeType) -> List[EdgeType]:
        r"""The edge types pointing to :obj:`node_type`, in the order of the
        columns of its semantic attention weights."""
        return [et for et in self.edge_types if et[2] == node_type]

    def forward(
        self,
        x_dict: Dict[NodeType, Tensor],
        edge_index_dict: Dict[EdgeType, Tensor],
        batch_dict: Optional[Dict[NodeType, Tensor]] = None,
        edge_attr_dict: Optional[Dict[EdgeType, Tensor]] = None,
        return_semantic_attention_weights: bool = False,
        return_attention_weights: bool = False,
    ) -> Union[Dict[NodeType, Tensor], Tuple]:
        r"""
        Args:
            x_dict (Dict[str, Tensor]): Node features per node type,
                shape :obj:`[N_nt, F_nt]`.
            edge_index_dict (Dict[Tuple[str, str, str], Tensor]): COO
                connectivity per edge type, shape :obj:`[2, E_r]` (row 0
                source, row 1 target); every edge type of the metadata.
            batch_dict (Dict[str, Tensor], optional): Graph of each node per
                node type, shape :obj:`[N_nt]`; one graph if :obj:`None`.
                Unused with :obj:`semantic_pooling="batch"`.
            edge_attr_dict (Dict[Tuple[str, str, str], Tensor], optional):
                Edge features per edge type, shape :obj:`[E_r, edge_dim]`;
                required when the layer has an :obj:`edge_dim`.
            return_semantic_attention_weights (bool): Also return
                :obj:`gamma` per node type, shape :obj:`[B, R_nt]` (graphs
                by relations of :meth:`relations_into`; :obj:`B = 1` with
                :obj:`semantic_pooling="batch"`). (default: :obj:`False`)
            return_attention_weights (bool): Also return the node-level
                weights per edge type as :obj:`(edge_index, beta)`, shapes
                :obj:`[2, E'_r]` (with the added self-loops) and
                :obj:`[E'_r, K]`. (default: :obj:`False`)

        Returns:
            The output per node type, shape :obj:`[N_nt, C]`, followed by the
            node-level weights if :obj:`return_attention_weights` and the
            semantic weights if :obj:`return_semantic_attention_weights`.
        """
        missing = [et for et in self.edge_types if et not in edge_index_dict]
        if missing:
            raise KeyError(f'edge_index_dict lacks the edge types {missing}; '
                           f'declare them with empty [2, 0] tensors')
        if (self.edge_dim is None) != (edge_attr_dict is None):
            raise ValueError(f'edge_attr_dict must be given exactly when '
                             f'edge_dim is set (edge_dim={self.edge_dim})')
        heads, dim = self.heads, self.out_channels // self.heads
        h_dict = {nt: self.proj[nt](x_dict[nt]).view(-1, heads, dim)
                  for nt in self.node_types}

        rel_dict: Dict[EdgeType, Tensor] = {}
        alpha_dict: Dict[EdgeType, Tuple[Tensor, Tensor]] = {}
        for et in self.edge_types:
            src, _, dst = et
            key = '__'.join(et)
            h_src, h_dst = h_dict[src], h_dict[dst]
            edge_index = edge_index_dict[et]
            edge_attr = (None if edge_attr_dict is None else
                         self._edge_attr(et, edge_index, edge_attr_dict))
            if self.add_self_loops and src == dst:
                edge_index, edge_attr = remove_self_loops(edge_index,
                                                          edge_attr)
                edge_index, edge_attr = add_self_loops(
                    edge_index, edge_attr, fill_value=0.0,
                    num_nodes=h_dst.size(0))
            alpha_src = (h_src * self.lin_src[key]).sum(dim=-1)
            alpha_dst = (h_dst * self.lin_dst[key]).sum(dim=-1)
            h_edge = None if edge_attr is None else self.lin_edge[key](
                edge_attr).view(-1, heads, dim)
            out, beta = self._attend(h_src, h_dst.size(0), edge_index,
                                     alpha_src, alpha_dst, h_edge,
                                     None if h_edge is None else
                                     self.att_edge[key])
            rel_dict[et] = F.relu(out)
            alpha_dict[et] = (edge_index, beta)

        num_graphs = self._num_graphs(x_dict, batch_dict)
        out_dict, gamma_dict = {}, {}
        for nt in self.node_types:
            x = x_dict[nt]
            relations = self.relations_into(nt)
            if not relations:
                out_dict[nt] = x.new_zeros(x.size(0), self.out_channels)
                gamma_dict[nt] = x.new_zeros(num_graphs, 0)
                continue
            batch = self._batch_of(nt, x, batch_dict)
            out_dict[nt], gamma_dict[nt] = self._fuse(
                torch.stack([rel_dict[et] for et in relations]), batch,
                num_graphs)

        result: Tuple = (out_dict, )
        if return_attention_weights:
            result += (alpha_dict, )
        if return_semantic_attention_weights:
            result += (gamma_dict, )
        return result[0] if len(result) == 1 else result

    def _fuse(self, rel: Tensor, batch: Tensor,
              num_graphs: int) -> Tuple[Tensor, Tensor]:
        # rel: [R, N, C] relation embeddings; returns [N, C] and [B, R].
        key = torch.tanh(self.k_lin(rel))
        key = scatter(key, batch, dim=1, dim_size=num_graphs, reduce='mean')
        gamma = (self.q * key).sum(dim=-1).softmax(dim=0)  # [R, B]
        out = (gamma[:, batch].unsqueeze(-1) * rel).sum(dim=0)
        return out, gamma.t()

    def _num_graphs(self, x_dict: Dict[NodeType, Tensor],
                    batch_dict: Optional[Dict[NodeType, Tensor]]) -> int:
        if self.semantic_pooling == 'batch' or batch_dict is None:
            return 1
        sizes = [int(batch_dict[nt].max()) + 1 for nt in self.node_types
                 if x_dict[nt].size(0) > 0]
        return max(sizes, default=1)

    def _batch_of(self, node_type: NodeType, x: Tensor,
                  batch_dict: Optional[Dict[NodeType, Tensor]]) -> Tensor:
        if self.semantic_pooling == 'batch' or batch_dict is None:
            return x.new_zeros(x.size(0), dtype=torch.long)
        batch = batch_dict[node_type]
        if batch.shape != (x.size(0), ):
            raise ValueError(f'batch_dict[{node_type!r}] has shape '
                             f'{list(batch.shape)}, expected [{x.size(0)}]')
        return batch

    def _edge_attr(self, edge_type: EdgeType, edge_index: Tensor,
                   edge_attr_dict: Dict[EdgeType, Tensor]) -> Tensor:
        edge_attr = edge_attr_dict[edge_type]
        if edge_attr.shape != (edge_index.size(1), self.edge_dim):
            raise ValueError(f'edge_attr_dict[{edge_type}] has shape '
                             f'{list(edge_attr.shape)}, expected '
                             f'[{edge_index.size(1)}, {self.edge_dim}]')
        return edge_attr

    def _attend(self, h_src: Tensor, num_dst: int, edge_index: Tensor,
                alpha_src: Tensor, alpha_dst: Tensor,
                h_edge: Optional[Tensor] = None,
                att_edge: Optional[Tensor] = None) -> Tuple[Tensor, Tensor]:
        # Node-level attention of one relation (Eqs. 1-2 before the ReLU):
        # h_src [N_src, K, D], alpha_* [N_*, K], edge_index [2, E], h_edge
        # [E, K, D] or None; returns sum_j beta_ij (h_j + h_edge_ij)
        # [N_dst, K * D] and beta [E, K].
        src, dst = edge_index
        logit = alpha_src.index_select(0, src) + alpha_dst.index_select(0, dst)
        if h_edge is not None:
            logit = logit + (h_edge * att_edge).sum(dim=-1)
        beta = F.leaky_relu(logit, self.negative_slope)
        beta = softmax(beta, dst, num_nodes=num_dst)
        weight = F.dropout(beta, p=self.dropout, training=self.training)
        out = h_src.new_zeros((num_dst, ) + h_src.shape[1:])
        for lo in range(0, src.numel(), EDGE_CHUNK):
            part = slice(lo, lo + EDGE_CHUNK)
            message = h_src.index_select(0, src[part])
            if h_edge is not None:
                message = message + h_edge[part]
            out.index_add_(0, dst[part], message * weight[part].unsqueeze(-1))
        return out.view(num_dst, self.out_channels), beta

    def __repr__(self) -> str:
        edge = '' if self.edge_dim is None else f', edge_dim={self.edge_dim}'
        return (f'{self.__class__.__name__}({self.out_channels}, '
                f'heads={self.heads}, relations={len(self.edge_types)}, '
                f'semantic_pooling={self.semantic_pooling!r}{edge})')
