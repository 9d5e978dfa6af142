import math

import pytest
import torch

import numpy as np
from torch_geometric.transforms import BaseTransform, Compose

from metatra_pyg.data import (NeighborRelation, SceneBuilder, SceneSchema,
                              Tracks, scenes_from_tracks)
from metatra_pyg.data.transforms import (RandomFlip, RandomRotation,
                                         RandomScale, SceneMaps, augmentation)


def scene():
    rows = [(f, a, 0.3 * f + a, 0.1 * f * a) for a in range(3)
            for f in range(10)]
    r = np.array(rows, dtype=float)
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'toy.txt')
    schema = SceneSchema(('pedestrian', ), (NeighborRelation(5.0), ))
    return scenes_from_tracks(tracks, SceneBuilder(schema, 4, 6), 'toy')[0]


def norms(data):
    return data['pedestrian'].x[..., :2].norm(dim=-1), \
        data['pedestrian'].y.norm(dim=-1)


def test_rotation_and_flip_keep_distances_to_the_origin():
    data = scene()
    for t in (RandomRotation(generator=torch.Generator().manual_seed(0)),
              RandomFlip(p=1.0)):
        assert isinstance(t, BaseTransform)
        out = t(data)
        for a, b in zip(norms(out), norms(data)):
            assert torch.allclose(a, b, atol=1e-5)
        assert torch.equal(out.origin, data.origin)
    flipped = RandomFlip(p=1.0)(data)['pedestrian']
    assert torch.equal(flipped.y[..., 1], -data['pedestrian'].y[..., 1])
    assert torch.equal(RandomFlip(p=0.0)(data)['pedestrian'].y,
                       data['pedestrian'].y)


def test_scale_scales_positions_displacements_and_future():
    data = scene()
    out = RandomScale(2.0, 2.0)(data)
    for key in ('x', 'y'):
        assert torch.allclose(out['pedestrian'][key],
                              2 * data['pedestrian'][key], atol=1e-5)
    g = torch.Generator().manual_seed(0)
    t = RandomScale(0.5, 2.0, generator=g)
    for _ in range(20):
        ratio = (t(data)['pedestrian'].y.norm() /
                 data['pedestrian'].y.norm()).item()
        assert 0.5 - 1e-4 <= ratio <= 2.0 + 1e-4
    with pytest.raises(ValueError):
        RandomScale(0.0, 1.0)


def test_maps_leave_their_input_and_share_its_edges():
    # The maps replace x and y in a shallow copy: the input scene keeps its
    # tensors, and the edges are the same tensors, not copies.
    data = scene()
    before = {k: v.clone() for k, v in data['pedestrian'].items()}
    et = ('pedestrian', 'neighbor', 'pedestrian')
    for t in (RandomRotation(generator=torch.Generator().manual_seed(0)),
              RandomFlip(p=1.0), RandomScale(2.0, 2.0)):
        out = t(data)
        assert out is not data
        assert out[et].edge_index is data[et].edge_index
        assert not torch.equal(out['pedestrian'].y, data['pedestrian'].y)
        for key, value in before.items():
            assert torch.equal(data['pedestrian'][key], value), key


def test_rotation_angle_is_bounded():
    data = scene()
    out = RandomRotation(max_degrees=0.0)(data)
    assert torch.allclose(out['pedestrian'].y, data['pedestrian'].y)
    g = torch.Generator().manual_seed(1)
    t = RandomRotation(max_degrees=10.0, generator=g)
    y = data['pedestrian'].y
    for _ in range(20):
        turned = t(data)['pedestrian'].y
        cos = (turned * y).sum() / (turned.norm() * y.norm())
        assert cos >= math.cos(math.radians(10.0)) - 1e-5


def test_augmentation_from_config():
    assert augmentation({}) is None
    assert isinstance(augmentation({'rotate': True}), RandomRotation)
    composed = augmentation({'rotate': True, 'flip': True,
                             'scale': [0.7, 2.0]})
    assert isinstance(composed, SceneMaps)
    kinds = [type(t) for t in composed.transforms]
    assert kinds == [RandomScale, RandomFlip, RandomRotation]
    assert repr(composed).startswith('SceneMaps([RandomScale(0.7, 2.0), ')
    speeds = augmentation({'scale': 'source_speeds'}, speed_ratio=2.0)
    assert (speeds.low, speeds.high) == (0.5, 2.0)
    with pytest.raises(ValueError, match='speed_ratio'):
        augmentation({'scale': 'source_speeds'}, speed_ratio=0.5)
    with pytest.raises(ValueError, match='augment scale'):
        augmentation({'scale': 'fast'})


def test_scene_maps_equal_the_composed_transforms():
    # One copy of the scene instead of one per map, the same numbers: the
    # maps draw in turn from their generators and apply in order.
    def maps(seed):
        g = torch.Generator().manual_seed(seed)
        return [RandomScale(0.5, 2.0, generator=g),
                RandomFlip(generator=g), RandomRotation(generator=g)]
    data = scene()
    chained, composed = SceneMaps(maps(3)), Compose(maps(3))
    for _ in range(6):  # the flip is drawn both ways
        a, b = chained(data), composed(data)
        for key in ('x', 'y'):
            assert torch.equal(a['pedestrian'][key], b['pedestrian'][key])
    with pytest.raises(KeyError, match='unknown augment keys'):
        augmentation({'shear': True})
