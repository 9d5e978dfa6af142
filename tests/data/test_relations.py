import networkx as nx
import pytest
import torch

from metatra_pyg.data import (GroupRelation, MergedRelation,
                              NeighborRelation, SceneSchema, relation_rules)
from metatra_pyg.data.relations import TeamRelation, relation_from_dict

EXACT = 'donot_use_mm_for_euclid_dist'


def scene(n, t=6, seed=0):
    # Positions on a 0.5 m grid: many distances equal the radii exactly
    # (chunk boundaries meet pairs on the boundary of the radius).
    gen = torch.Generator().manual_seed(seed)
    start = torch.randint(0, 12, (n, 1, 2), generator=gen).float() * 0.5
    step = torch.randint(-1, 2, (n, 1, 2), generator=gen).float() * 0.25
    return start + step * torch.arange(t).view(1, t, 1)


def unchunked_neighbors(pos, radius):
    # The [T, N, N] distances of before the chunking.
    n, t = pos.shape[:2]
    frames = pos.transpose(0, 1).contiguous()
    close = torch.cdist(frames, frames, compute_mode=EXACT) <= radius
    close[:, torch.arange(n), torch.arange(n)] = False
    when, dst, src = close.nonzero(as_tuple=True)
    counts = torch.bincount(when, minlength=t).tolist()
    return list(torch.stack([src, dst]).split(counts, dim=1))


def unchunked_groups(pos, dt, radius, tolerance):
    # The N x N x T x 2 computation of before the chunking.
    n, t = pos.shape[:2]
    dist = (pos[:, None] - pos[None]).norm(dim=-1).mean(-1)
    vel = (pos[:, -1] - pos[:, 0]) / ((t - 1) * dt)
    link = (dist <= radius) & (torch.cdist(vel, vel, compute_mode=EXACT)
                               <= tolerance)
    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    pairs = link.nonzero()
    graph.add_edges_from(pairs[pairs[:, 0] < pairs[:, 1]].tolist())
    return [sorted(c) for c in nx.connected_components(graph) if len(c) > 1]


@pytest.mark.parametrize('chunk_size', [1, 7, 16, 37, 38, 1000])
def test_neighbors_chunked_equal_unchunked(chunk_size):
    pos = scene(37)
    rule = NeighborRelation(1.0)
    want = unchunked_neighbors(pos, 1.0)
    got = rule(pos, ['pedestrian'] * 37, torch.full((37, ), -1), 0.4,
               chunk_size=chunk_size)
    assert len(got) == len(want) == pos.size(1)
    assert sum(e.size(1) for e in want) > 0
    for g, w in zip(got, want):
        assert torch.equal(g, w)


@pytest.mark.parametrize('chunk_size', [1, 5, 16, 37, 1000])
def test_groups_chunked_equal_unchunked(chunk_size):
    pos = scene(37, seed=3)
    rule = GroupRelation(1.0, 0.7)
    want = unchunked_groups(pos, 0.4, 1.0, 0.7)
    assert want and any(len(g) > 2 for g in want)
    assert rule.groups(pos, 0.4, chunk_size) == want
    edges = rule(pos, ['pedestrian'] * 37, torch.full((37, ), -1), 0.4,
                 chunk_size=chunk_size)
    assert torch.equal(edges[0], rule(pos, ['pedestrian'] * 37,
                                      torch.full((37, ), -1), 0.4)[0])


def test_team_relation_passes_the_chunk_size():
    pos = scene(20, seed=5)
    team = torch.arange(20) % 2
    rule = TeamRelation('teammate', True, radius=1.5)
    a = rule(pos, ['player'] * 20, team, 0.4, chunk_size=3)
    b = rule(pos, ['player'] * 20, team, 0.4, chunk_size=20)
    assert all(torch.equal(x, y) for x, y in zip(a, b))


def test_bad_chunk_size_and_empty_window():
    with pytest.raises(ValueError, match='chunk_size'):
        GroupRelation().groups(scene(4), 0.4, chunk_size=0)
    empty = torch.empty(0, 8, 2)
    assert GroupRelation().groups(empty, 0.4) == []
    assert [e.shape for e in NeighborRelation(1.0)(empty, [], empty[:, 0, 0],
                                                   0.4)] == [(2, 0)] * 8


def test_large_window_groups():
    # 1,200 agents: the unchunked group relation would hold a
    # 1200 x 1200 x 8 x 2 float tensor (92 MB); chunked, each step holds
    # CHUNK_SIZE x 1200 x 8 x 2 (20 MB). Pairs of agents 0.5 m apart, 3 m
    # from every other pair, are the groups.
    n = 1200
    cell = torch.arange(n) // 2
    pos = torch.stack([cell % 40 * 3.0, cell // 40 * 3.0], dim=-1)
    pos[1::2, 1] += 0.5
    pos = pos[:, None].repeat(1, 8, 1)
    groups = GroupRelation(1.0, 0.5).groups(pos, 0.4)
    assert groups == [[i, i + 1] for i in range(0, n, 2)]


def test_merged_relation_is_the_union_of_its_rules():
    pos = scene(30, seed=3)
    team = torch.arange(30) % 3 - 1  # -1 (unknown), 0, 1
    types = ['player'] * 25 + ['ball'] * 5
    rules = [TeamRelation('teammate', True, radius=2.0,
                          pairs=[('player', 'player')]),
             TeamRelation('opponent', False, radius=1.0,
                          pairs=[('player', 'player')]),
             NeighborRelation(1.5, 'ball', pairs=[('player', 'ball'),
                                                  ('ball', 'player')])]
    merged = MergedRelation(rules)
    assert merged.pairs == (('player', 'player'), ('player', 'ball'),
                            ('ball', 'player'))
    parts = [rule(pos, types, team, 0.4) for rule in rules]
    out = merged(pos, types, team, 0.4, chunk_size=7)
    assert len(out) == pos.size(1)
    for t, edges in enumerate(out):
        union = {tuple(e) for p in parts for e in p[t].t().tolist()}
        assert {tuple(e) for e in edges.t().tolist()} == union
        assert edges.size(1) == len(union)  # no duplicate edge
        # sorted by target, then source
        key = edges[1] * 30 + edges[0]
        assert torch.equal(key, key.sort().values)
    # Overlapping rules (neighbours include the groups' pairs): one edge.
    near = NeighborRelation(3.0)
    both = MergedRelation([near, GroupRelation(2.0, 0.5)])
    assert both.pairs is None
    for a, b in zip(both(pos, types, team, 0.4), near(pos, types, team, 0.4)):
        assert {tuple(e) for e in a.t().tolist()} >= \
            {tuple(e) for e in b.t().tolist()}


def test_merged_relation_round_trips_and_builds_one_relation():
    rules = (NeighborRelation(3.0), GroupRelation(2.0, 0.5))
    merged = relation_rules('merged', rules)
    assert len(merged) == 1 and merged[0].name == 'interacts'
    again = relation_from_dict(merged[0].to_dict())
    assert again.to_dict() == merged[0].to_dict()
    assert [r.to_dict() for r in relation_rules(
        [r.to_dict() for r in rules], ())] == [r.to_dict() for r in rules]
    assert relation_rules(None, rules) == rules
    schema = SceneSchema(('pedestrian', ), merged)
    assert schema.edge_types == [('pedestrian', 'interacts', 'pedestrian')]
    assert SceneSchema.from_dict(schema.to_dict()).to_dict() == \
        schema.to_dict()
    with pytest.raises(ValueError, match='merged'):
        relation_rules('collapsed', rules)
    with pytest.raises(ValueError, match='at least one'):
        MergedRelation([])


# -- the cap on edges per agent (issue 31) ----------------------------------
def walking_together(n, spacing=0.5, frames=8):
    # n agents on a grid, all at the same velocity: one group, all close.
    side = int(n ** 0.5) + 1
    grid = torch.stack([torch.arange(n) % side, torch.arange(n) // side],
                       dim=1).float() * spacing
    steps = torch.arange(frames).float().view(1, -1, 1) * torch.tensor(
        [0.4, 0.0])
    return grid.view(n, 1, 2) + steps


def test_the_cap_keeps_the_nearest_neighbours_and_group_members():
    pos = torch.tensor([[[x, 0.0]] * 2 for x in (0.0, 1.0, 1.5, 3.0, 0.2)])
    near = NeighborRelation(10.0, max_neighbors=2)
    e = near(pos, ['p'] * 5, torch.full((5, ), -1), 0.4)[0]
    assert sorted(e[0, e[1] == 0].tolist()) == [1, 4]  # 0.2 and 1.0 away
    assert (torch.bincount(e[1], minlength=5) == 2).all()
    group = GroupRelation(10.0, 1.0, max_neighbors=2)
    e = group(pos, ['p'] * 5, torch.full((5, ), -1), 0.4)[0]
    assert sorted(e[0, e[1] == 3].tolist()) == [1, 2]  # 1.5 and 2.0 away
    assert (torch.bincount(e[1], minlength=5) == 2).all()
    key = e[0] * 5 + e[1]
    assert torch.equal(key, key.sort().values)  # by source, then target


def test_the_default_cap_changes_no_edge_below_it():
    torch.manual_seed(0)
    pos = torch.randn(60, 8, 2).cumsum(1) * 0.3
    for cls in (lambda k: NeighborRelation(3.0, max_neighbors=k),
                lambda k: GroupRelation(2.0, 0.5, max_neighbors=k)):
        capped, free = cls(64), cls(10**6)
        for a, b in zip(capped(pos, ['p'] * 60, torch.full((60, ), -1), 0.4),
                        free(pos, ['p'] * 60, torch.full((60, ), -1), 0.4)):
            assert torch.equal(a, b)
    # The default is not stored (the rules of before keep their dicts).
    assert 'max_neighbors' not in NeighborRelation(3.0).to_dict()
    rule = relation_from_dict(GroupRelation(max_neighbors=5).to_dict())
    assert rule.max_neighbors == 5
    with pytest.raises(ValueError, match='max_neighbors must be an integer'):
        NeighborRelation(3.0, max_neighbors=0)


def test_a_crowd_walking_together_stays_linear():
    # 3,000 agents in one group and all within 3 m of dozens: at most
    # MAX_EDGES edges per relation and frame, the nearest of each agent.
    from metatra_pyg.data.relations import MAX_EDGES, edge_cap
    n = 3000
    pos = walking_together(n)
    cap = edge_cap(64, n)
    assert cap == MAX_EDGES // n < 64
    for rule in (NeighborRelation(3.0), GroupRelation(2.0, 0.5)):
        per_frame = rule(pos, ['p'] * n, torch.full((n, ), -1), 0.4)
        for e in per_frame:
            assert e.size(1) <= MAX_EDGES
            assert int(torch.bincount(e[1], minlength=n).max()) == cap
