r"""Compact caches (issue 31): the scenes a cache gives back are those built
from the raw data, every tensor bit for bit and of the same dtype, and the
cache is a few times the raw data at most."""
import os.path as osp

import numpy as np
import pytest
import torch

from metatra_pyg.data import scenes_from_tracks
from metatra_pyg.datasets import ETHUCY, NBA, TrackFiles
from metatra_pyg.datasets.cache_format import decode_scenes, encode_scenes

NEIGHBOR = ('pedestrian', 'neighbor', 'pedestrian')
GROUP = ('pedestrian', 'group', 'pedestrian')


def assert_same(a, b, where=()):
    # Equal trees: the same keys in the same order, tensors of the same
    # dtype and shape with the same bits.
    if isinstance(a, dict):
        assert list(a) == list(b), where
        for key in a:
            assert_same(a[key], b[key], where + (key, ))
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, where + (i, ))
    elif torch.is_tensor(a):
        assert torch.is_tensor(b) and a.dtype == b.dtype, where
        assert a.shape == b.shape and torch.equal(a, b), where
    else:
        assert a == b, where


def built_from_raw(dataset):
    r"""The scenes of :obj:`dataset` built from its raw files, without a
    cache, as its :meth:`process` builds them."""
    return [scene for domain, tracks in dataset.read_tracks()
            for scene in scenes_from_tracks(tracks, dataset.builder, domain,
                                            dataset.min_agents,
                                            even_spacing=dataset.even_spacing)]


def assert_loads_as_built(dataset, scenes):
    data, slices = dataset.collate(scenes)
    assert_same(data.to_dict(), dataset._data.to_dict())
    assert_same(slices, dataset.slices)
    for i in (0, len(dataset) // 2, len(dataset) - 1):
        assert_same(scenes[i].to_dict(), dataset[i].to_dict())


def write_walkers(root, frames=40, agents=7, seed=0):
    # Random walkers 0.4 s apart, some entering late and leaving early.
    rng = np.random.default_rng(seed)
    steps = rng.normal(0, 0.4, (frames, agents, 2)).cumsum(0)
    steps += rng.uniform(0, 4, (1, agents, 2))
    enter = rng.integers(0, frames // 4, agents)
    rows = [f'{10 * f}\t{a}\t{steps[f, a, 0]:.3f}\t{steps[f, a, 1]:.3f}'
            for f in range(frames) for a in range(agents)
            if enter[a] <= f < frames - enter[a]]
    (root / 'walk.txt').write_text('\n'.join(rows) + '\n')


def walkers(root, **kwargs):
    return TrackFiles(str(root), files=['walk.txt'], **kwargs)


def payload(dataset):
    return torch.load(dataset.processed_paths[0], weights_only=True)['data']


def test_compact_cache_loads_the_scenes_built_from_the_raw_data(tmp_path):
    write_walkers(tmp_path)
    built = walkers(tmp_path)
    stored = payload(built)
    # Positions as rows of the tables, the changing neighbours as a mask,
    # the groups (the same at every frame) at the last frame only.
    assert stored['positions']['points'].dtype == torch.float64
    assert stored['scenes']['pedestrian']['x'] is None
    assert stored['edges'][NEIGHBOR]['mask'] is not None
    assert not stored['edges'][NEIGHBOR]['static']
    assert stored['edges'][GROUP]['static']
    scenes = built_from_raw(built)
    assert_loads_as_built(built, scenes)
    assert_loads_as_built(walkers(tmp_path), scenes)  # read from the cache


def shifted(scene):
    scene['pedestrian'].x = scene['pedestrian'].x + 1
    return scene


def test_tensors_a_pre_transform_changed_are_stored_as_they_are(tmp_path):
    write_walkers(tmp_path)
    dataset = walkers(tmp_path, pre_transform=shifted)
    assert payload(dataset)['positions'] is None
    scenes = [shifted(s) for s in built_from_raw(dataset)]
    assert_loads_as_built(walkers(tmp_path, pre_transform=shifted), scenes)


def test_edges_in_another_order_are_stored_as_lists():
    # One scene of 3 agents and one of 2, T = 2: per-frame edges not sorted
    # by target, and last-frame edges that are not those of the last frame.
    index = torch.tensor([[1, 0, 2, 0], [0, 1, 0, 1]])
    tree = {'a': {'x': torch.zeros(5, 2, 4)},
            ('a', 'r', 'a'): {'edge_index': torch.tensor([[0], [1]]),
                              'frame_edge_index': index,
                              'frame_edge_time': torch.tensor([1, 1, 1, 0])}}
    slices = {'a': {'x': torch.tensor([0, 3, 5])},
              ('a', 'r', 'a'): {'edge_index': torch.tensor([0, 1, 1]),
                                'frame_edge_index': torch.tensor([0, 3, 4]),
                                'frame_edge_time': torch.tensor([0, 3, 4])}}
    original = {k: dict(v) for k, v in tree.items()}
    encoded = encode_scenes(tree, slices)
    assert encoded['edges'] == {} and encoded['positions'] is None
    assert_same(decode_scenes(encoded), (original, slices))


def test_malformed_compact_cache_is_rebuilt(tmp_path, capfd):
    write_walkers(tmp_path)
    first = walkers(tmp_path)
    path = first.processed_paths[0]
    whole = torch.load(path, weights_only=True)
    mask = whole['data']['edges'][NEIGHBOR]['mask']
    whole['data']['edges'][NEIGHBOR]['mask'] = mask[:len(mask) // 2]
    torch.save(whole, path)
    capfd.readouterr()
    again = walkers(tmp_path)
    assert 'its scenes are malformed' in capfd.readouterr().err
    assert_loads_as_built(again, built_from_raw(again))


@pytest.mark.slow
def test_eth_ucy_cache_is_the_raw_scenes_and_small(data_root):
    # The univ fold's test split: the largest scenes of ETH-UCY.
    root = osp.join(data_root, 'eth_ucy')
    dataset = ETHUCY(root, 'test', target='univ')
    raw = sum(osp.getsize(p) for p in dataset.raw_paths)
    assert osp.getsize(dataset.processed_paths[0]) < raw
    scenes = built_from_raw(dataset)
    assert_loads_as_built(dataset, scenes)
    assert_loads_as_built(ETHUCY(root, 'test', target='univ'), scenes)


@pytest.mark.slow
def test_nba_cache_is_the_raw_scenes(data_root):
    root = osp.join(data_root, 'nba')
    dataset = NBA(root, 'val', target='GSW')
    stored = payload(dataset)
    assert all(r['static'] and r['mask'] is not None
               for r in stored['edges'].values())
    assert set(stored['positions']['first']) == {'player', 'ball'}
    scenes = built_from_raw(dataset)
    assert_loads_as_built(dataset, scenes)
    assert_loads_as_built(NBA(root, 'val', target='GSW'), scenes)
