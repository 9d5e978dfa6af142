"""Relation typing rules: which agents interact, and through which relation.

A rule looks at a window's observed positions and returns, for each observed
frame, the directed pairs (source row 0, target row 1, as global agent indices
of the window) that it relates. :class:`~metatra_pyg.data.SceneBuilder` turns
these into one PyG edge type :obj:`(type(src), rule.name, type(dst))` per pair
of node types.
"""
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import networkx as nx
import torch
from torch import Tensor


Pair = Tuple[str, str]
#: torch.cdist without the matrix-product shortcut, whose rounding could
#: move a pair across the radius (and would differ between chunks).
_EXACT = 'donot_use_mm_for_euclid_dist'
#: Agents related at once by the distance-based rules: memory is
#: :obj:`O(CHUNK_SIZE * N * T_obs)`, never :obj:`O(N^2 T_obs)`.
CHUNK_SIZE = 256
#: The default cap of the distance-based rules (:class:`NeighborRelation`,
#: :class:`GroupRelation`, :class:`TeamRelation`): an agent receives at
#: most this many edges of one relation per frame, from its nearest
#: agents (fewer in scenes of thousands, :data:`MAX_EDGES`), so that a
#: dense crowd stays linear in memory. It binds on no window of the
#: benchmarks: the densest ETH-UCY window has 27 neighbours
#: within 3 m and a group of 36 agents; NBA and Metrica scenes have 11 and
#: 23 agents.
MAX_NEIGHBORS = 64
#: In a scene of :obj:`N` agents, the cap is at most :obj:`MAX_EDGES // N`
#: (and at least 1): a relation has at most 131,072 edges per frame, so
#: that 10,000 agents walking together (13 edges each) predict in under
#: 2 GB. The benchmarks' largest scenes (57 agents) are far below it.
MAX_EDGES = 2**17


def _check_cap(max_neighbors: int) -> int:
    if isinstance(max_neighbors, bool) or not isinstance(
            max_neighbors, int) or max_neighbors < 1:
        raise ValueError(f'max_neighbors must be an integer >= 1 (got '
                         f'{max_neighbors!r})')
    return max_neighbors


def edge_cap(max_neighbors: int, num_agents: int) -> int:
    r"""The most edges of one relation an agent receives per frame in a
    scene of :obj:`num_agents` agents: :obj:`max_neighbors`, or fewer in a
    scene so large that :data:`MAX_EDGES` binds (at least 1)."""
    return max(1, min(max_neighbors, MAX_EDGES // max(num_agents, 1)))


def _cap_params(max_neighbors: int) -> Dict[str, Any]:
    # max_neighbors among the params only when not the default, so that
    # the rules of before (and the caches and checkpoints that store them)
    # keep their dicts.
    return {} if max_neighbors == MAX_NEIGHBORS else {
        'max_neighbors': max_neighbors}


def nearest(dist: Tensor, close: Tensor, k: int) -> Tensor:
    r""":obj:`close` with, along the last dimension, only the :obj:`k`
    entries of smallest :obj:`dist` kept; unchanged where at most :obj:`k`
    are set.

    Args:
        dist (Tensor): Distances, shape :obj:`[..., N]`.
        close (Tensor): Candidates (bool), the shape of :obj:`dist`.
        k (int): The most entries kept per row.
    """
    if close.size(-1) <= k or not bool((close.sum(-1) > k).any()):
        return close
    d = dist.masked_fill(~close, math.inf)
    keep = torch.zeros_like(close).scatter_(
        -1, d.topk(k, dim=-1, largest=False).indices, True)
    return close & keep


def _chunks(num_agents: int, chunk_size: int) -> List[Tuple[int, int]]:
    # The (lo, hi) row ranges of the chunks of num_agents agents.
    if chunk_size < 1:
        raise ValueError(f'chunk_size must be >= 1 (got {chunk_size})')
    return [(lo, min(lo + chunk_size, num_agents))
            for lo in range(0, num_agents, chunk_size)]


class RelationRule:
    r"""Base class of relation rules.

    Args:
        name (str): The relation name, the middle of the PyG edge type.
        pairs (Sequence[Tuple[str, str]], optional): The (source type, target
            type) pairs this relation connects; all pairs if :obj:`None`.
    """
    def __init__(self, name: str, pairs: Optional[Sequence[Pair]] = None):
        self.name = name
        self.pairs = None if pairs is None else tuple(map(tuple, pairs))

    def params(self) -> Dict[str, Any]:
        r"""The constructor arguments (JSON-able) that rebuild this rule."""
        return {'name': self.name, 'pairs': None if self.pairs is None
                else [list(p) for p in self.pairs]}

    def to_dict(self) -> Dict[str, Any]:
        r"""The rule as a JSON-able dict (see :func:`relation_from_dict`)."""
        return {'class': type(self).__name__, **self.params()}

    def edge_types(self, node_types: Sequence[str]
                   ) -> List[Tuple[str, str, str]]:
        r"""The PyG edge types this rule can produce."""
        pairs = self.pairs or [(s, d) for s in node_types for d in node_types]
        return [(s, self.name, d) for s, d in pairs]

    def __call__(self, obs_pos: Tensor, node_type: Sequence[str],
                 team: Tensor, dt: float,
                 chunk_size: int = CHUNK_SIZE) -> List[Tensor]:
        r"""Relates the agents of one window.

        Args:
            obs_pos (Tensor): Observed positions, shape :obj:`[N, T_obs, 2]`.
            node_type (Sequence[str]): Node type of each agent, length N.
            team (Tensor): Team of each agent (:obj:`-1` unknown), :obj:`[N]`.
            dt (float): Seconds per step.
            chunk_size (int): Agents compared with all others at once by
                the distance-based rules (memory :obj:`O(chunk_size * N *
                T_obs)`); the edges do not depend on it.

        Returns:
            List[Tensor]: For each observed frame, an :obj:`edge_index` of
            shape :obj:`[2, E_t]` (no self-loops).
        """
        raise NotImplementedError

    def _keep_pairs(self, edge_index: Tensor,
                    node_type: Sequence[str]) -> Tensor:
        if self.pairs is None or edge_index.numel() == 0:
            return edge_index
        names = sorted(set(node_type))
        code = torch.tensor([names.index(nt) for nt in node_type])
        allowed = torch.zeros(len(names), len(names), dtype=torch.bool)
        for s, d in self.pairs:
            if s in names and d in names:
                allowed[names.index(s), names.index(d)] = True
        return edge_index[:, allowed[code[edge_index[0]],
                                     code[edge_index[1]]]]

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}({self.name!r})'


class NeighborRelation(RelationRule):
    r"""Agents within :obj:`radius` of each other at each frame.

    Args:
        radius (float): Distance threshold in the data's unit
            (:obj:`math.inf` relates everyone, e.g. on a court).
        name (str): Relation name.
        pairs: See :class:`RelationRule`.
        max_neighbors (int): The most sources of a target per frame, the
            nearest ones (see :data:`MAX_NEIGHBORS`).
    """
    def __init__(self, radius: float, name: str = 'neighbor',
                 pairs: Optional[Sequence[Pair]] = None,
                 max_neighbors: int = MAX_NEIGHBORS):
        super().__init__(name, pairs)
        self.radius = radius
        self.max_neighbors = _check_cap(max_neighbors)

    def params(self) -> Dict[str, Any]:
        return {**super().params(), 'radius': self.radius,
                **_cap_params(self.max_neighbors)}

    def __call__(self, obs_pos, node_type, team, dt,
                 chunk_size: int = CHUNK_SIZE):
        n, t = obs_pos.shape[:2]
        cap = edge_cap(self.max_neighbors, n)
        if math.isinf(self.radius) and n - 1 <= cap:
            full = torch.ones(n, n, dtype=torch.bool)
            full.fill_diagonal_(False)
            dst, src = full.nonzero(as_tuple=True)
            # The same pairs at every frame (one tensor, filtered once).
            return [self._keep_pairs(torch.stack([src, dst]), node_type)] * t
        # The exact Euclidean distances within each frame, chunk_size
        # targets at a time ([T, chunk, N]): pairs sorted by target, then
        # source, as radius_edges sorts them.
        frames = obs_pos.transpose(0, 1).contiguous()
        per_frame: List[List[Tensor]] = [[] for _ in range(t)]
        for lo, hi in _chunks(n, chunk_size):
            dist = torch.cdist(frames[:, lo:hi], frames, compute_mode=_EXACT)
            close = dist <= self.radius
            rows = torch.arange(lo, hi)
            close[:, rows - lo, rows] = False
            close = nearest(dist, close, cap)
            when, dst, src = close.nonzero(as_tuple=True)
            counts = torch.bincount(when, minlength=t).tolist()
            for parts, e in zip(per_frame, torch.stack(
                    [src, dst + lo]).split(counts, dim=1)):
                parts.append(e)
        return [self._keep_pairs(torch.cat(parts, dim=1) if parts else
                                 torch.empty(2, 0, dtype=torch.long),
                                 node_type) for parts in per_frame]

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.name!r}, '
                f'radius={self.radius})')


class GroupRelation(RelationRule):
    r"""Agents walking together during the observed window.

    Two agents are linked when their mean distance over the observed frames
    is at most :obj:`radius` and their mean velocities differ by at most
    :obj:`velocity_tolerance` (unit per second); a group is a connected
    component of these links (found with :obj:`networkx`), and every ordered
    pair of members is related at every observed frame; in a group of more
    than :obj:`max_neighbors + 1`, a member receives edges from its
    :obj:`max_neighbors` nearest members only (by mean distance), so that
    a crowd walking together stays linear in memory.

    Args:
        radius (float): Largest mean distance of linked agents.
        velocity_tolerance (float): Largest difference of mean velocities.
        name (str): Relation name.
        pairs: See :class:`RelationRule`.
        max_neighbors (int): The most members a member is related to (see
            :data:`MAX_NEIGHBORS`).
    """
    def __init__(self, radius: float = 2.0, velocity_tolerance: float = 0.5,
                 name: str = 'group', pairs: Optional[Sequence[Pair]] = None,
                 max_neighbors: int = MAX_NEIGHBORS):
        super().__init__(name, pairs)
        self.radius = radius
        self.velocity_tolerance = velocity_tolerance
        self.max_neighbors = _check_cap(max_neighbors)

    def params(self) -> Dict[str, Any]:
        return {**super().params(), 'radius': self.radius,
                'velocity_tolerance': self.velocity_tolerance,
                **_cap_params(self.max_neighbors)}

    def groups(self, obs_pos: Tensor, dt: float,
               chunk_size: int = CHUNK_SIZE) -> List[List[int]]:
        r"""The groups (of size at least 2) as lists of agent indices.

        Args:
            obs_pos (Tensor): Observed positions, shape :obj:`[N, T_obs, 2]`.
            dt (float): Seconds per step.
            chunk_size (int): Agents compared with all others at once
                (memory :obj:`O(chunk_size * N * T_obs)`; the groups do
                not depend on it).
        """
        n, t = obs_pos.shape[:2]
        vel = (obs_pos[:, -1] - obs_pos[:, 0]) / (max(t - 1, 1) * dt)
        # The mean distance over the frames is at least the distance of
        # the mean positions (triangle inequality): pairs farther apart
        # than that (with a margin for float rounding) are never linked,
        # and the mean distance is computed for the other pairs only.
        centre = obs_pos.mean(1)
        margin = 1e-5 * (float(obs_pos.abs().max()) + self.radius) \
            if n else 0.0
        links = []
        for lo, hi in _chunks(n, chunk_size):
            # Candidates among the agents lo..hi x all: [chunk, N].
            near = torch.cdist(centre[lo:hi], centre, compute_mode=_EXACT) \
                <= self.radius + margin
            near &= torch.cdist(vel[lo:hi], vel, compute_mode=_EXACT) <= \
                self.velocity_tolerance
            i, j = near.nonzero(as_tuple=True)
            i = i + lo
            i, j = i[i < j], j[i < j]
            dist = (obs_pos[i] - obs_pos[j]).norm(dim=-1).mean(-1)
            keep = dist <= self.radius
            links.append(torch.stack([i[keep], j[keep]], dim=1))
        graph = nx.Graph()
        graph.add_nodes_from(range(n))
        if links:
            graph.add_edges_from(torch.cat(links).tolist())
        return [sorted(c) for c in nx.connected_components(graph)
                if len(c) > 1]

    def _nearest_members(self, obs_pos: Tensor, group: List[int], cap: int,
                         chunk_size: int) -> Tensor:
        # The edges of a group larger than cap + 1: each member from its
        # cap nearest members (mean distance), sorted by source, then
        # target.
        members = torch.tensor(group)
        pos = obs_pos[members]
        parts = []
        for lo, hi in _chunks(len(group), chunk_size):
            dist = (pos[lo:hi, None] - pos[None]).norm(dim=-1).mean(-1)
            rows = torch.arange(hi - lo)
            dist[rows, rows + lo] = math.inf
            src = dist.topk(cap, dim=-1, largest=False).indices
            dst = (rows + lo).view(-1, 1).expand_as(src)
            parts.append(torch.stack([members[src.flatten()],
                                      members[dst.flatten()]]))
        e = torch.cat(parts, dim=1)
        return e[:, torch.argsort(e[0] * obs_pos.size(0) + e[1])]

    def __call__(self, obs_pos, node_type, team, dt,
                 chunk_size: int = CHUNK_SIZE):
        parts = []
        cap = edge_cap(self.max_neighbors, obs_pos.size(0))
        for g in self.groups(obs_pos, dt, chunk_size):
            if len(g) - 1 > cap:
                parts.append(self._nearest_members(obs_pos, g, cap,
                                                   chunk_size))
            else:
                parts.append(torch.tensor([(s, d) for s in g for d in g
                                           if s != d], dtype=torch.long).t())
        edge_index = (torch.cat(parts, dim=1) if parts else
                      torch.empty(2, 0, dtype=torch.long))
        edge_index = self._keep_pairs(edge_index, node_type)
        return [edge_index] * obs_pos.size(1)

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.name!r}, '
                f'radius={self.radius}, '
                f'velocity_tolerance={self.velocity_tolerance})')


class TeamRelation(RelationRule):
    r"""Agents of the same team (:obj:`same=True`) or of opposing teams,
    within :obj:`radius`; agents of unknown team (:obj:`-1`) are never
    related.

    Args:
        name (str): Relation name, e.g. :obj:`"teammate"`, :obj:`"opponent"`.
        same (bool): Relate teammates (:obj:`True`) or opponents.
        radius (float): Distance threshold (:obj:`math.inf` for all).
        pairs: See :class:`RelationRule`.
        max_neighbors (int): The most agents (the nearest, of either team)
            a target is compared with per frame (see :data:`MAX_NEIGHBORS`).
    """
    def __init__(self, name: str, same: bool, radius: float = math.inf,
                 pairs: Optional[Sequence[Pair]] = None,
                 max_neighbors: int = MAX_NEIGHBORS):
        super().__init__(name, pairs)
        self.same = same
        self.near = NeighborRelation(radius, name,
                                     max_neighbors=max_neighbors)

    def params(self) -> Dict[str, Any]:
        return {**super().params(), 'same': self.same,
                'radius': self.near.radius,
                **_cap_params(self.near.max_neighbors)}

    def __call__(self, obs_pos, node_type, team, dt,
                 chunk_size: int = CHUNK_SIZE):
        out: List[Tensor] = []
        done: Dict[int, Tensor] = {}  # frames sharing pairs share the result
        for edge_index in self.near(obs_pos, node_type, team, dt,
                                    chunk_size):
            if id(edge_index) not in done:
                src, dst = team[edge_index[0]], team[edge_index[1]]
                keep = (src >= 0) & (dst >= 0) & ((src == dst) == self.same)
                done[id(edge_index)] = self._keep_pairs(edge_index[:, keep],
                                                        node_type)
            out.append(done[id(edge_index)])
        return out


class MergedRelation(RelationRule):
    r"""One relation type for the union of other rules' pairs: the same
    edges as :obj:`rules`, without telling them apart (the control of "do
    typed relations help?").

    The node-type pairs are the union of the rules' pairs (all pairs if any
    rule relates all). A pair that several rules relate at a frame is one
    edge.

    Args:
        rules (Sequence[RelationRule or Dict]): The rules merged (rules, or
            their :meth:`RelationRule.to_dict` forms).
        name (str): Relation name. (default: :obj:`"interacts"`)
    """
    def __init__(self, rules: Sequence[Any], name: str = 'interacts'):
        rules = tuple(map(as_rule, rules))
        if not rules:
            raise ValueError('MergedRelation needs at least one rule')
        pairs = None
        if all(r.pairs is not None for r in rules):
            pairs = list(dict.fromkeys(p for r in rules for p in r.pairs))
        super().__init__(name, pairs)
        self.rules = rules

    def params(self) -> Dict[str, Any]:
        return {'name': self.name,
                'rules': [r.to_dict() for r in self.rules]}

    def __call__(self, obs_pos, node_type, team, dt,
                 chunk_size: int = CHUNK_SIZE):
        n = obs_pos.size(0)
        per_rule = [rule(obs_pos, node_type, team, dt, chunk_size)
                    for rule in self.rules]
        out: List[Tensor] = []
        done: Dict[Tuple[int, ...], Tensor] = {}  # frames sharing pairs
        for edges in zip(*per_rule):
            ids = tuple(map(id, edges))
            if ids not in done:
                e = torch.cat(edges, dim=1)
                # Unique pairs, sorted by target, then source.
                key = torch.unique(e[1] * n + e[0])
                done[ids] = torch.stack([key % n, key // n])
            out.append(done[ids])
        return out

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.name!r}, '
                f'{", ".join(r.name for r in self.rules)})')


#: The rule classes :func:`relation_from_dict` can rebuild.
RULES = {cls.__name__: cls for cls in (NeighborRelation, GroupRelation,
                                       TeamRelation, MergedRelation)}


def relation_from_dict(entry: Dict[str, Any]) -> RelationRule:
    r"""Rebuilds a rule from :meth:`RelationRule.to_dict`."""
    entry = dict(entry)
    name = entry.pop('class')
    if name not in RULES:
        raise ValueError(f'unknown relation rule {name!r}; known: '
                         f'{sorted(RULES)}')
    return RULES[name](**entry)


def as_rule(entry: Any) -> RelationRule:
    r"""A rule, or the rule of its :meth:`RelationRule.to_dict` form."""
    return relation_from_dict(entry) if isinstance(entry, dict) else entry


def relation_rules(relations: Optional[Sequence[Any]],
                   default: Sequence[RelationRule]
                   ) -> Tuple[RelationRule, ...]:
    r"""The relation rules of a dataset: :obj:`default` when
    :obj:`relations` is :obj:`None`; otherwise :obj:`relations`, whose
    entries may be rules or their :meth:`RelationRule.to_dict` forms (as in
    JSON configs), or the string :obj:`"merged"`: one
    :class:`MergedRelation` of the :obj:`default` rules."""
    if relations is None:
        return tuple(default)
    if isinstance(relations, str):
        if relations != 'merged':
            raise ValueError(f'relations must be rules, their dicts or '
                             f'"merged" (got {relations!r})')
        return (MergedRelation(default), )
    return tuple(map(as_rule, relations))
