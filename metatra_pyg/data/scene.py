"""Scene graphs: one observed window as a PyG :class:`HeteroData`.

Layout of a scene built by :class:`SceneBuilder` (``T = obs_len``,
``P = pred_len``, ``F = 4``):

* per node type ``nt`` of the schema (declared even when empty):

  * ``data[nt].x``: ``[N_nt, T, F]``, positions relative to the scene origin
    (columns 0-1) and per-step displacements (columns 2-3; the first step
    repeats the second),
  * ``data[nt].y``: ``[N_nt, P, 2]``, future positions relative to the origin,
  * ``data[nt].agent_id``: ``[N_nt]``, the agent ids of the source table,
  * ``data[nt].team``: ``[N_nt]``, team labels (``-1`` if unknown);

* per edge type ``(src, relation, dst)`` of the schema (declared even when
  empty), messages flow from row 0 (source) to row 1 (target):

  * ``edge_index``: ``[2, E]``, the relation at the last observed frame (the
    temporal-interacted path),
  * ``frame_edge_index``: ``[2, E']`` and ``frame_edge_time``: ``[E']``, the
    relation at every observed frame, as agent pairs plus the frame index
    (the interacted-temporal path; see :func:`time_expanded_edge_index`);

* graph level: ``origin`` ``[1, 2]`` (the mean of all agents' last observed
  positions, in the source unit; float64, so that projected coordinates
  of 10^6 m keep their millimetres in the absolute predictions),
  ``start_frame`` ``[1]`` and ``dt`` ``[1]`` (seconds per step; float64, so
  0.4 stays 0.4), and the strings ``domain``, ``source`` and ``unit``.

Both index attributes contain ``index`` and are therefore offset per graph
when PyG batches scenes; ``frame_edge_time`` is not.

Scenes are :class:`SceneGraph` objects, a :class:`HeteroData` that also
batches the optional ``time_edge_index`` (``[2, E']``, the per-frame relation
on agent-frame nodes, :func:`time_expanded_edge_index`; written once by
:class:`~metatra_pyg.data.transforms.TimeExpand`) right: it is offset by the
number of agent-frame nodes ``N * T`` of each scene, not by ``N``.
"""
import functools
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData
from torch_geometric.data.storage import EdgeStorage, NodeStorage

from metatra_pyg.data.relations import RelationRule, relation_from_dict
from metatra_pyg.data.tracks import Tracks
from metatra_pyg.data.windowing import Window, sliding_windows

EdgeType = Tuple[str, str, str]
NUM_FEATURES = 4
#: Edge attribute of the time-expanded per-frame relation.
TIME_EDGE_INDEX = 'time_edge_index'


def num_frame_nodes(store: NodeStorage) -> int:
    r"""Agent-frame nodes :obj:`N * T` of a node type with :obj:`x` of
    shape :obj:`[N, T, F]`."""
    return store.x.size(0) * store.x.size(1)


@functools.lru_cache(maxsize=4096)
def _offsets(num_src: int, num_dst: int) -> Tensor:
    # The [2, 1] index offset of an edge type (shared: collation only reads
    # it).
    return torch.tensor([[num_src], [num_dst]])


class SceneGraph(HeteroData):
    r"""A scene graph (the layout of the module docstring). PyG offsets the
    optional :obj:`time_edge_index` of an edge type by the agent-frame node
    counts :obj:`N_src * T` and :obj:`N_dst * T` when it batches scenes, so
    that a batch's time-expanded graph numbers node :obj:`(i, t)` as
    :obj:`i * T + t` with :obj:`i` the batch's agent index."""
    def __inc__(self, key: str, value: Any,
                store: Optional[Any] = None, *args, **kwargs) -> Any:
        if isinstance(store, EdgeStorage) and 'index' in key:
            # PyG's rule (offset by the node counts), with the counts read
            # off x: PyG infers them anew for every key, which made this
            # the most expensive part of collating a batch.
            src, _, dst = store._key
            src, dst = self.get_node_store(src), self.get_node_store(dst)
            if key == TIME_EDGE_INDEX:
                return _offsets(num_frame_nodes(src), num_frame_nodes(dst))
            return _offsets(src.x.size(0), dst.x.size(0))
        return super().__inc__(key, value, store, *args, **kwargs)


@dataclass(frozen=True)
class SceneSchema:
    r"""The node and relation types every scene of a dataset declares.

    Args:
        node_types (Sequence[str]): Agent classes, e.g. :obj:`("pedestrian",)`.
        relations (Sequence[RelationRule]): The relation typing rules.
    """
    node_types: Tuple[str, ...]
    relations: Tuple[RelationRule, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'node_types', tuple(self.node_types))
        object.__setattr__(self, 'relations', tuple(self.relations))
        names = [r.name for r in self.relations]
        if len(set(names)) != len(names):
            raise ValueError(f'relation names must be unique (got {names})')
        for s, _, d in self.edge_types:
            if s not in self.node_types or d not in self.node_types:
                raise ValueError(f'edge type {(s, _, d)} names a node type '
                                 f'outside {self.node_types}')

    @property
    def edge_types(self) -> List[EdgeType]:
        return [et for r in self.relations for et in r.edge_types(
            self.node_types)]

    def metadata(self) -> Tuple[List[str], List[EdgeType]]:
        r"""The :obj:`(node_types, edge_types)` pair PyG layers take."""
        return list(self.node_types), self.edge_types

    def to_dict(self) -> Dict[str, Any]:
        r"""The schema as a JSON-able dict, e.g. for a checkpoint, so that
        new tracks can be turned into the scenes a model was trained on."""
        return {'node_types': list(self.node_types),
                'relations': [r.to_dict() for r in self.relations]}

    @classmethod
    def from_dict(cls, entry: Dict[str, Any]) -> 'SceneSchema':
        r"""Rebuilds a schema from :meth:`to_dict`."""
        return cls(entry['node_types'],
                   [relation_from_dict(r) for r in entry['relations']])


def empty_scene(schema: SceneSchema, obs_len: int,
                pred_len: int) -> HeteroData:
    r"""A scene with every type of :obj:`schema` declared and no agents."""
    data = SceneGraph()
    for nt in schema.node_types:
        data[nt].x = torch.empty(0, obs_len, NUM_FEATURES)
        data[nt].y = torch.empty(0, pred_len, 2)
        data[nt].agent_id = torch.empty(0, dtype=torch.long)
        data[nt].team = torch.empty(0, dtype=torch.long)
    for et in schema.edge_types:
        data[et].edge_index = torch.empty(2, 0, dtype=torch.long)
        data[et].frame_edge_index = torch.empty(2, 0, dtype=torch.long)
        data[et].frame_edge_time = torch.empty(0, dtype=torch.long)
    return data


def step_features(rel_pos: Tensor) -> Tensor:
    r"""Positions and per-step displacements.

    Args:
        rel_pos (Tensor): Positions, shape :obj:`[N, T, 2]` with :obj:`T>=2`.

    Returns:
        Tensor: Shape :obj:`[N, T, 4]`; the first displacement repeats the
        second.
    """
    vel = rel_pos[:, 1:] - rel_pos[:, :-1]
    vel = torch.cat([vel[:, :1], vel], dim=1)
    return torch.cat([rel_pos, vel], dim=-1)


class SceneBuilder:
    r"""Turns :class:`~metatra_pyg.data.Window` objects into scene graphs.

    Args:
        schema (SceneSchema): Node and relation types.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
    """
    def __init__(self, schema: SceneSchema, obs_len: int, pred_len: int):
        if obs_len < 2 or pred_len < 1:
            raise ValueError(f'need obs_len >= 2 and pred_len >= 1 (got '
                             f'{obs_len}, {pred_len})')
        self.schema = schema
        self.obs_len = obs_len
        self.pred_len = pred_len

    def __call__(self, window: Window, domain: str) -> HeteroData:
        r"""Builds the scene of :obj:`window`, tagged with :obj:`domain`."""
        tracks = window.tracks
        if window.pos.shape[1] != self.obs_len + self.pred_len:
            raise ValueError(f'{tracks.source}: window of '
                             f'{window.pos.shape[1]} frames, expected '
                             f'{self.obs_len}+{self.pred_len}')
        node_type = [tracks.type_of(a) for a in window.agent]
        unknown = set(node_type) - set(self.schema.node_types)
        if unknown:
            raise ValueError(f'{tracks.source}: agent types {sorted(unknown)} '
                             f'are not in the schema {self.schema.node_types}')
        origin = window.pos[:, self.obs_len - 1].mean(axis=0)
        rel = torch.from_numpy(window.pos - origin).float()
        team = torch.tensor([tracks.team_of(a) for a in window.agent],
                            dtype=torch.long)
        agent_id = torch.from_numpy(window.agent)

        data = empty_scene(self.schema, self.obs_len, self.pred_len)
        local = torch.empty(len(node_type), dtype=torch.long)
        feats = step_features(rel[:, :self.obs_len])
        for nt in self.schema.node_types:
            mask = torch.tensor([t == nt for t in node_type],
                                dtype=torch.bool)
            local[mask] = torch.arange(int(mask.sum()))
            data[nt].x = feats[mask]
            data[nt].y = rel[mask, self.obs_len:]
            data[nt].agent_id = agent_id[mask]
            data[nt].team = team[mask]

        obs = rel[:, :self.obs_len]
        type_names = list(self.schema.node_types)
        type_code = torch.tensor([type_names.index(t) for t in node_type],
                                 dtype=torch.long)
        num_types = len(type_names)
        declared = set(self.schema.edge_types)
        for rule in self.schema.relations:
            per_frame = rule(obs, node_type, team, tracks.dt)
            pairs = torch.cat(per_frame, dim=1)
            when = torch.cat([torch.full((e.size(1), ), t, dtype=torch.long)
                              for t, e in enumerate(per_frame)])
            kind = type_code[pairs[0]] * num_types + type_code[pairs[1]]
            for code in kind.unique().tolist():
                et = (type_names[code // num_types], rule.name,
                      type_names[code % num_types])
                if et not in declared:
                    raise ValueError(f'{tracks.source}: relation {rule!r} '
                                     f'produced undeclared edge type {et}')
                mask = kind == code
                local_pairs = local[pairs[:, mask]]
                frame = when[mask]
                data[et].edge_index = local_pairs[:, frame ==
                                                  self.obs_len - 1]
                data[et].frame_edge_index = local_pairs
                data[et].frame_edge_time = frame

        data.origin = torch.from_numpy(origin).view(1, 2)  # float64
        data.start_frame = torch.tensor([window.start_frame],
                                        dtype=torch.float64)
        data.domain = domain
        data.source = tracks.source
        data.unit = tracks.unit
        data.dt = torch.tensor([tracks.dt], dtype=torch.float64)
        return data


def time_expanded_edge_index(frame_edge_index: Tensor,
                             frame_edge_time: Tensor,
                             num_steps: int) -> Tensor:
    r"""Maps per-frame agent pairs to a graph of agent-frame nodes.

    Node :obj:`(i, t)` of the time-expanded graph has index
    :obj:`i * num_steps + t`, matching :obj:`x.reshape(N * T, F)`.

    Args:
        frame_edge_index (Tensor): Agent pairs, shape :obj:`[2, E']`.
        frame_edge_time (Tensor): Frame of each pair, shape :obj:`[E']`.
        num_steps (int): Observed steps :obj:`T`.

    Returns:
        Tensor: :obj:`edge_index` of shape :obj:`[2, E']`.
    """
    return frame_edge_index * num_steps + frame_edge_time.view(1, -1)


def time_edge_index_dict(data: HeteroData) -> Dict[EdgeType, Tensor]:
    r"""The time-expanded per-frame relations of a scene or batch, per edge
    type that has them: the stored :obj:`time_edge_index` (see
    :class:`~metatra_pyg.data.transforms.TimeExpand`) or, without it,
    :func:`time_expanded_edge_index` of :obj:`frame_edge_index` and
    :obj:`frame_edge_time`."""
    out = {}
    for store in data.edge_stores:
        if TIME_EDGE_INDEX in store:
            out[store._key] = store[TIME_EDGE_INDEX]
        elif 'frame_edge_index' in store:
            out[store._key] = time_expanded_edge_index(
                store.frame_edge_index, store.frame_edge_time,
                data[store._key[0]].x.size(1))
    return out


def static_time_edge_index(edge_index: Tensor, num_steps: int) -> Tensor:
    r"""The time-expanded graph of a relation that holds at every frame:
    :obj:`edge_index` repeated for frames :obj:`0..num_steps - 1`, frame by
    frame (so edge features repeat as :obj:`edge_attr.repeat(num_steps,
    1)`).

    Args:
        edge_index (Tensor): Agent pairs, shape :obj:`[2, E]`.
        num_steps (int): Observed steps :obj:`T`.

    Returns:
        Tensor: :obj:`edge_index` of shape :obj:`[2, T * E]` on agent-frame
        nodes.
    """
    num_edges = edge_index.size(1)
    time = torch.arange(num_steps, device=edge_index.device)
    return time_expanded_edge_index(edge_index.repeat(1, num_steps),
                                    time.repeat_interleave(num_edges),
                                    num_steps)


def absolute(rel: Tensor, origin: Tensor, batch: Tensor) -> Tensor:
    r"""Restores absolute coordinates.

    Args:
        rel (Tensor): Relative positions, shape :obj:`[..., N, S, 2]`.
        origin (Tensor): Scene origins, shape :obj:`[B, 2]`.
        batch (Tensor): Scene of each agent, shape :obj:`[N]`.

    Returns:
        Tensor: :obj:`rel + origin[batch]`, same shape as :obj:`rel`.
    """
    return rel + origin[batch].unsqueeze(-2)


def scenes_from_tracks(tracks: Tracks, builder: SceneBuilder, domain: str,
                       min_agents: int = 2, stride: int = 1,
                       even_spacing: bool = False) -> List[HeteroData]:
    r"""Validates, windows (:func:`~metatra_pyg.data.sliding_windows`) and
    builds the scenes of one tracks table."""
    tracks.validate()
    seq_len = builder.obs_len + builder.pred_len
    return [builder(w, domain) for w in sliding_windows(
        tracks, seq_len, min_agents=min_agents, stride=stride,
        even_spacing=even_spacing)]
