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
* **Missing relations.** As in :class:`~torch_geometric.nn.HANConv`, an
  edge type of :obj:`metadata` that is not in :obj:`edge_index_dict` (or
  whose node types are not in :obj:`x_dict`) is skipped: the semantic
  attention of its destination runs over the relations that are present,
  and a node type with none gets zeros. Node types absent from
  :obj:`x_dict` get no output.

The layer is a :class:`~torch_geometric.nn.conv.MessagePassing` (sum
aggregation, :obj:`node_dim=0`) and runs one propagation per relation: the
logits and their softmax over each node's incoming edges are computed in
:meth:`edge_update` (as :class:`~torch_geometric.nn.GATConv` does), the
weighted messages :obj:`beta_ij (h_j + W_r e_ij)` in :meth:`message`.
Connectivity is any :obj:`Adj`: an :obj:`edge_index` :obj:`[2, E]` (row 0
source, row 1 target), or a :class:`torch_sparse.SparseTensor` /
:obj:`torch.sparse` *transposed* adjacency :obj:`[N_dst, N_src]` as PyG's
convolutions take it (converted to :obj:`edge_index` first; edge features
then follow its coalesced order). Input sizes may be lazy (:obj:`-1`, per
node type in a dict).

Only COO scatter operations are used (:func:`torch_geometric.utils.softmax`
with an index, scatter sums and means), so the layer is twice differentiable
and works under :func:`torch.func.functional_call`. With :obj:`edge_chunk`
the attention weights are computed over all edges at once and the messages
are propagated :obj:`edge_chunk` edges at a time, which bounds the memory of
the :obj:`[E, C]` messages of very large time-expanded graphs (millions of
edges); the result is the same up to the order of the sums.
"""
from typing import Dict, List, Optional, Tuple, Union

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn.conv import MessagePassing
from torch_geometric.nn.dense import Linear
from torch_geometric.nn.inits import glorot
from torch_geometric.typing import Adj, EdgeType, Metadata, NodeType
from torch_geometric.utils import (add_self_loops, is_sparse,
                                   remove_self_loops, scatter, softmax,
                                   to_edge_index)

from metatra_pyg.nn.inputs import check_graph_inputs

SEMANTIC_POOLINGS = ('graph', 'batch')


class RelationAttention(MessagePassing):
    r"""Node-level attention per relation, then semantic attention across
    relations (see the module docstring for the equations).

    Args:
        in_channels (int or Dict[str, int]): Input size, for all node types
            or per node type; :obj:`-1` infers it on the first call.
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
        edge_chunk (int, optional): Propagate the messages this many edges
            at a time; :obj:`None` for all at once. (default: :obj:`None`)
        **kwargs (optional): Of
            :class:`~torch_geometric.nn.conv.MessagePassing`.
    """
    def __init__(self, in_channels: Union[int, Dict[NodeType, int]],
                 out_channels: int, metadata: Metadata, heads: int = 4,
                 dropout: float = 0.0, negative_slope: float = 0.2,
                 semantic_pooling: str = 'graph', add_self_loops: bool = True,
                 edge_dim: Optional[int] = None,
                 edge_chunk: Optional[int] = None, **kwargs):
        kwargs.setdefault('aggr', 'add')
        super().__init__(node_dim=0, **kwargs)
        if out_channels % heads != 0:
            raise ValueError(f'out_channels ({out_channels}) must be '
                             f'divisible by heads ({heads})')
        if semantic_pooling not in SEMANTIC_POOLINGS:
            raise ValueError(f'semantic_pooling must be one of '
                             f'{SEMANTIC_POOLINGS} (got {semantic_pooling!r})')
        if edge_chunk is not None and edge_chunk < 1:
            raise ValueError(f'edge_chunk must be >= 1 or None (got '
                             f'{edge_chunk})')
        node_types, edge_types = metadata
        if not isinstance(in_channels, dict):
            in_channels = {nt: in_channels for nt in node_types}
        self.in_channels = {nt: in_channels.get(nt, -1) for nt in node_types}
        self.out_channels = out_channels
        self.node_types: List[NodeType] = list(node_types)
        self.edge_types: List[EdgeType] = [tuple(et) for et in edge_types]
        self.heads = heads
        self.dropout = dropout
        self.negative_slope = negative_slope
        self.semantic_pooling = semantic_pooling
        self.add_self_loops = add_self_loops
        self.edge_dim = edge_dim
        self.edge_chunk = edge_chunk

        self.proj = nn.ModuleDict({
            nt: Linear(self.in_channels[nt], out_channels)
            for nt in node_types})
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
        super().reset_parameters()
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
        columns of its semantic attention weights (those present in a
        call)."""
        return [et for et in self.edge_types if et[2] == node_type]

    def forward(
        self,
        x_dict: Dict[NodeType, Tensor],
        edge_index_dict: Dict[EdgeType, Adj],
        batch_dict: Optional[Dict[NodeType, Tensor]] = None,
        edge_attr_dict: Optional[Dict[EdgeType, Tensor]] = None,
        return_semantic_attention_weights: bool = False,
        return_attention_weights: bool = False,
    ) -> Union[Dict[NodeType, Tensor], Tuple]:
        r"""
        Args:
            x_dict (Dict[str, Tensor]): Node features per node type,
                shape :obj:`[N_nt, F_nt]`.
            edge_index_dict (Dict[Tuple[str, str, str], Adj]): Connectivity
                per edge type: :obj:`edge_index` :obj:`[2, E_r]` (row 0
                source, row 1 target) or a sparse transposed adjacency
                :obj:`[N_dst, N_src]`; absent edge types are skipped.
            batch_dict (Dict[str, Tensor], optional): Graph of each node per
                node type, shape :obj:`[N_nt]`; one graph if :obj:`None`.
                Unused with :obj:`semantic_pooling="batch"`.
            edge_attr_dict (Dict[Tuple[str, str, str], Tensor], optional):
                Edge features per edge type, shape :obj:`[E_r, edge_dim]`;
                required when the layer has an :obj:`edge_dim`.
            return_semantic_attention_weights (bool): Also return
                :obj:`gamma` per node type, shape :obj:`[B, R_nt]` (graphs
                by the present relations of :meth:`relations_into`;
                :obj:`B = 1` with :obj:`semantic_pooling="batch"`).
                (default: :obj:`False`)
            return_attention_weights (bool): Also return the node-level
                weights per edge type as :obj:`(edge_index, beta)`, shapes
                :obj:`[2, E'_r]` (with the added self-loops) and
                :obj:`[E'_r, K]`. (default: :obj:`False`)

        Returns:
            The output per node type of :obj:`x_dict`, shape
            :obj:`[N_nt, C]`, followed by the node-level weights if
            :obj:`return_attention_weights` and the semantic weights if
            :obj:`return_semantic_attention_weights`.
        """
        check_graph_inputs(x_dict, edge_index_dict, self.node_types,
                           self.in_channels)
        if (self.edge_dim is None) != (edge_attr_dict is None):
            raise ValueError(f'edge_attr_dict must be given exactly when '
                             f'edge_dim is set (edge_dim={self.edge_dim})')
        heads, dim = self.heads, self.out_channels // self.heads
        h_dict = {nt: self.proj[nt](x_dict[nt]).view(-1, heads, dim)
                  for nt in self.node_types if nt in x_dict}

        rel_dict: Dict[EdgeType, Tensor] = {}
        alpha_dict: Dict[EdgeType, Tuple[Tensor, Tensor]] = {}
        for et in self.edge_types:
            src, _, dst = et
            if (et not in edge_index_dict or src not in h_dict
                    or dst not in h_dict):
                continue
            key = '__'.join(et)
            h_src, h_dst = h_dict[src], h_dict[dst]
            edge_index = coo_edge_index(edge_index_dict[et])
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
            edge_weight = edge_logit = None
            if edge_attr is not None:
                # W_r split into heads, [K, D, edge_dim]: the logit term
                # b_r^T W_r e_ij and the message term W_r e_ij are linear in
                # e_ij, so no [E, C] projection of the edges is formed.
                edge_weight = self.lin_edge[key].weight.view(heads, dim, -1)
                edge_logit = edge_attr @ (
                    edge_weight * self.att_edge[key].view(heads, dim, 1)
                ).sum(dim=1).t()
            size = (h_src.size(0), h_dst.size(0))
            beta = self.edge_updater(edge_index, alpha=(alpha_src, alpha_dst),
                                     edge_logit=edge_logit, size=size)
            weight = F.dropout(beta, p=self.dropout, training=self.training)
            out, out_edge = self._propagate(edge_index, (h_src, h_dst),
                                            weight, edge_attr, size)
            if out_edge is not None:
                # sum_j beta_ij W_r e_ij = W_r sum_j beta_ij e_ij per head.
                out = out + torch.einsum('nkf,kdf->nkd', out_edge,
                                         edge_weight)
            rel_dict[et] = F.relu(out.view(-1, self.out_channels))
            alpha_dict[et] = (edge_index, beta)

        num_graphs = self._num_graphs(x_dict, batch_dict)
        out_dict, gamma_dict = {}, {}
        for nt, x in x_dict.items():
            if nt not in h_dict:
                continue
            relations = [et for et in self.relations_into(nt)
                         if et in rel_dict]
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

    def edge_update(self, alpha_j: Tensor, alpha_i: Tensor,
                    edge_logit: Optional[Tensor], index: Tensor,
                    ptr: Optional[Tensor], size_i: Optional[int]) -> Tensor:
        # Node-level attention of one relation (Eq. 1): alpha_* [E, K],
        # edge_logit [E, K] or None; returns beta [E, K], a softmax over
        # the incoming edges of every target.
        logit = alpha_j + alpha_i
        if edge_logit is not None:  # b_r^T W_r e_ij
            logit = logit + edge_logit
        logit = F.leaky_relu(logit, self.negative_slope)
        return softmax(logit, index, ptr, size_i)

    def message(self, x_j: Tensor, weight: Tensor) -> Tensor:
        # Eq. 2 before the sum: beta_ij h_j, [E, K, D].
        return x_j * weight.unsqueeze(-1)

    def _propagate(self, edge_index: Tensor, x: Tuple[Tensor, Tensor],
                   weight: Tensor, edge_attr: Optional[Tensor],
                   size: Tuple[int, int]) -> Tuple[Tensor, Optional[Tensor]]:
        # sum_j beta_ij h_j [N_dst, K, D] and sum_j beta_ij e_ij [N_dst, K,
        # edge_dim] (None without edge features), in edge chunks.
        num_edges = edge_index.size(1)
        chunk = self.edge_chunk or max(num_edges, 1)
        out = out_edge = None
        for lo in range(0, max(num_edges, 1), chunk):
            part = slice(lo, lo + chunk)
            msg = self.propagate(edge_index[:, part], x=x,
                                 weight=weight[part], size=size)
            out = msg if out is None else out + msg
            if edge_attr is not None:
                msg = self.aggregate(
                    edge_attr[part].unsqueeze(1) * weight[part].unsqueeze(-1),
                    edge_index[1, part], dim_size=size[1])
                out_edge = msg if out_edge is None else out_edge + msg
        return out, out_edge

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
        sizes = [int(batch_dict[nt].max()) + 1 for nt, x in x_dict.items()
                 if nt in batch_dict and x.size(0) > 0]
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

    def __repr__(self) -> str:
        edge = '' if self.edge_dim is None else f', edge_dim={self.edge_dim}'
        return (f'{self.__class__.__name__}({self.out_channels}, '
                f'heads={self.heads}, relations={len(self.edge_types)}, '
                f'semantic_pooling={self.semantic_pooling!r}{edge})')


def coo_edge_index(adj: Adj) -> Tensor:
    r"""The :obj:`edge_index` :obj:`[2, E]` (row 0 source, row 1 target) of
    an :obj:`edge_index` or of a sparse transposed adjacency
    :obj:`[N_dst, N_src]` (:class:`torch_sparse.SparseTensor` or
    :obj:`torch.sparse`)."""
    if is_sparse(adj):
        return to_edge_index(adj)[0].flip(0)
    return adj
