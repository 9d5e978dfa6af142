import math

import numpy as np
import pytest
import torch
from torch_geometric.data import Batch, HeteroData
from torch_geometric.loader import DataLoader

from metatra_pyg.data import (GroupRelation, NeighborRelation, SceneBuilder,
                              SceneSchema, TeamRelation, Tracks, absolute,
                              empty_scene, radius_edges, scenes_from_tracks,
                              step_features, time_expanded_edge_index)

SCHEMA = SceneSchema(('pedestrian', 'cyclist'),
                     (NeighborRelation(2.0), GroupRelation(1.0, 0.3)))


def toy_tracks(types, team=None):
    # Agents walk in +x side by side 0.5 apart; agent 3 far away.
    rows = []
    for a in range(len(types)):
        y0 = 0.5 * a if a < 3 else 50.0
        for f in range(20):
            rows.append((f, a, f * 0.4, y0))
    r = np.array(rows, dtype=float)
    return Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'toy.txt',
                  agent_type=dict(enumerate(types)), team=team or {})


def test_layout_and_coordinates():
    tracks = toy_tracks(['pedestrian', 'pedestrian', 'cyclist', 'pedestrian'])
    (scene, ) = scenes_from_tracks(tracks, SceneBuilder(SCHEMA, 8, 12), 'd')
    ped = scene['pedestrian']
    assert ped.x.shape == (3, 8, 4) and ped.y.shape == (3, 12, 2)
    assert scene['cyclist'].x.shape == (1, 8, 4)
    assert ped.agent_id.tolist() == [0, 1, 3]
    # Origin: mean of all last observed positions.
    last = np.array([[2.8, 0.0], [2.8, 0.5], [2.8, 1.0], [2.8, 50.0]])
    assert scene.origin.dtype == torch.float64  # kept to the millimetre
    assert torch.allclose(scene.origin, torch.tensor(last.mean(0)).view(1, 2))
    # y + origin restores the raw future.
    future = absolute(ped.y, scene.origin, torch.zeros(3, dtype=torch.long))
    assert torch.allclose(future[0, :, 0],
                          torch.arange(8, 20, dtype=torch.float64) * 0.4)
    assert torch.allclose(ped.x[:, :, 2], torch.full((3, 8), 0.4))
    assert scene.domain == 'd' and scene.source == 'toy.txt'
    assert scene.start_frame.tolist() == [0.0]


def test_relations_typed_by_class_pair():
    tracks = toy_tracks(['pedestrian', 'pedestrian', 'cyclist', 'pedestrian'])
    (scene, ) = scenes_from_tracks(tracks, SceneBuilder(SCHEMA, 8, 12), 'd')
    assert set(scene.edge_types) == set(SCHEMA.edge_types)
    pp = scene['pedestrian', 'neighbor', 'pedestrian']
    assert sorted(map(tuple, pp.edge_index.t().tolist())) == [(0, 1), (1, 0)]
    pc = scene['pedestrian', 'neighbor', 'cyclist']
    # Ped 0 is 1.0 from the cyclist, ped 1 0.5 away: both within 2 m.
    assert sorted(map(tuple, pc.edge_index.t().tolist())) == [(0, 0), (1, 0)]
    assert pp.frame_edge_index.size(1) == 8 * 2
    assert pp.frame_edge_time.tolist() == sorted(list(range(8)) * 2)
    group = scene['pedestrian', 'group', 'cyclist']
    assert group.edge_index.size(1) == 2
    expanded = time_expanded_edge_index(pp.frame_edge_index,
                                        pp.frame_edge_time, 8)
    assert expanded.max() < 3 * 8


def test_batching_keeps_types_absent_in_first_scene():
    builder = SceneBuilder(SCHEMA, 8, 12)
    only_peds = scenes_from_tracks(toy_tracks(['pedestrian'] * 2), builder,
                                   'a')
    mixed = scenes_from_tracks(toy_tracks(['cyclist', 'pedestrian',
                                           'cyclist']), builder, 'b')
    batch = next(iter(DataLoader(only_peds + mixed, batch_size=2)))
    assert batch['cyclist'].x.shape == (2, 8, 4)
    assert batch['cyclist'].batch.tolist() == [1, 1]
    pc = batch['cyclist', 'neighbor', 'pedestrian']
    # Offsets: the second scene's pedestrian 0 is batch pedestrian 2.
    assert pc.edge_index[1].tolist() == [2, 2]
    assert pc.frame_edge_index.size(1) == 16
    assert batch.origin.shape == (2, 2)
    assert batch.domain == ['a', 'b']


def test_batch_offsets_follow_pyg_rule():
    # SceneGraph reads the node counts off x when it offsets the edge
    # indices (faster than PyG's inference); the batch equals the one PyG
    # builds from plain HeteroData copies, with a node type empty in some
    # scenes.
    builder = SceneBuilder(SCHEMA, 8, 12)
    scenes = (scenes_from_tracks(toy_tracks(['pedestrian'] * 2), builder, 'a')
              + scenes_from_tracks(toy_tracks(['pedestrian', 'pedestrian',
                                               'cyclist']), builder, 'b'))
    ours = Batch.from_data_list(scenes)
    pyg = Batch.from_data_list([HeteroData.from_dict(s.to_dict())
                                for s in scenes])
    for et in SCHEMA.edge_types:
        for key in ('edge_index', 'frame_edge_index'):
            assert torch.equal(ours[et][key], pyg[et][key]), (et, key)
    assert ours['pedestrian', 'neighbor', 'pedestrian'].edge_index.max() > 1


def test_team_relation():
    schema = SceneSchema(('player', ), (
        TeamRelation('teammate', True), TeamRelation('opponent', False)))
    tracks = toy_tracks(['player'] * 4, team={0: 0, 1: 0, 2: 1, 3: -1})
    (scene, ) = scenes_from_tracks(tracks, SceneBuilder(schema, 8, 12), 'd')
    mates = scene['player', 'teammate', 'player'].edge_index.t().tolist()
    opps = scene['player', 'opponent', 'player'].edge_index.t().tolist()
    assert sorted(map(tuple, mates)) == [(0, 1), (1, 0)]
    assert sorted(map(tuple, opps)) == [(0, 2), (1, 2), (2, 0), (2, 1)]


def test_infinite_radius_relates_everyone():
    rel = NeighborRelation(math.inf)
    edges = rel(torch.rand(3, 2, 2) * 100, ['pedestrian'] * 3,
                torch.full((3, ), -1), 0.4)
    assert all(e.size(1) == 6 for e in edges)


def test_neighbor_relation_per_frame_matches_radius_edges():
    # The pairs within the radius at each frame, sorted by target then
    # source: what radius_edges gives for each frame, with pair filtering.
    gen = torch.Generator().manual_seed(0)
    obs = torch.rand(23, 5, 2, generator=gen) * 6
    types = ['a' if i % 3 else 'b' for i in range(23)]
    team = torch.full((23, ), -1)
    for pairs in (None, [('a', 'b')]):
        rel = NeighborRelation(1.5, pairs=pairs)
        edges = rel(obs, types, team, 0.4)
        assert len(edges) == 5
        for t, e in enumerate(edges):
            expected = rel._keep_pairs(radius_edges(obs[:, t], 1.5), types)
            assert torch.equal(e, expected)
    assert sum(e.size(1) for e in edges) > 0
    none = NeighborRelation(1.5)(torch.empty(0, 3, 2), [], team[:0], 0.4)
    assert [e.shape for e in none] == [(2, 0)] * 3


def test_bad_schema_and_types():
    with pytest.raises(ValueError, match='unique'):
        SceneSchema(('a', ), (NeighborRelation(1.0), NeighborRelation(2.0)))
    tracks = toy_tracks(['pedestrian', 'car'])
    with pytest.raises(ValueError, match="toy.txt: agent types \\['car'\\]"):
        scenes_from_tracks(tracks, SceneBuilder(SCHEMA, 8, 12), 'd')


def test_empty_scene_and_features():
    scene = empty_scene(SCHEMA, 8, 12)
    assert scene['cyclist'].x.shape == (0, 8, 4)
    assert len(scene.edge_types) == 8
    feats = step_features(torch.tensor([[[0., 0.], [1., 0.], [3., 0.]]]))
    assert feats[0, :, 2].tolist() == [1., 1., 2.]


def test_schema_round_trips_through_a_dict():
    schema = SceneSchema(('player', 'ball'), (
        TeamRelation('teammate', True, pairs=[('player', 'player')]),
        NeighborRelation(math.inf, 'ball', [('player', 'ball'),
                                            ('ball', 'player')]),
        GroupRelation(1.5, 0.2)))
    again = SceneSchema.from_dict(schema.to_dict())
    assert again.to_dict() == schema.to_dict()
    assert again.edge_types == schema.edge_types
    tracks = toy_tracks(['player', 'player', 'ball', 'player'],
                        team={0: 0, 1: 0, 3: 1})
    a, = scenes_from_tracks(tracks, SceneBuilder(schema, 8, 12), 'd')
    b, = scenes_from_tracks(tracks, SceneBuilder(again, 8, 12), 'd')
    for et in schema.edge_types:
        assert torch.equal(a[et].frame_edge_index, b[et].frame_edge_index)
    with pytest.raises(ValueError, match='unknown relation rule'):
        SceneSchema.from_dict({'node_types': ['a'], 'relations': [
            {'class': 'Magic', 'name': 'x'}]})
