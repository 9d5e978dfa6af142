import numpy as np
import pytest

from metatra_pyg.data import Tracks
from metatra_pyg.datasets.splits import (
    check_target, hold_out_by_frame_range, hold_out_by_time,
    leave_one_out_tables, protocol_domains, rank_split, split_bounds,
    split_by_time)


def frames(n, start=0.0):
    return Tracks(np.arange(start, start + n), np.zeros(n), np.zeros((n, 2)),
                  0.4, 'm', 'a.txt')


def test_hold_out_by_time():
    tracks = frames(10)
    train, val = hold_out_by_time(tracks, 0.2)
    assert train.frame.tolist() == list(range(8))
    assert val.frame.tolist() == [8, 9]
    with pytest.raises(ValueError, match='val_fraction'):
        hold_out_by_time(tracks, 1.0)
    tables = [('a', tracks), ('b', tracks.subset([0, 1]))]
    # 'b' has two frames: one for training, and one for validation.
    assert [len(t) for _, t in split_by_time(tables, 'val', 0.2)] == [2, 1]
    with pytest.raises(ValueError, match='split must be'):
        split_by_time(tables, 'test', 0.2)


def test_leave_one_out_tables():
    tracks = frames(10)
    tables = [('a', tracks), ('b', tracks)]
    test = leave_one_out_tables(tables, 'a', 'test', 0.2)
    assert [(d, len(t)) for d, t in test] == [('a', 10)]
    train = leave_one_out_tables(tables, 'a', 'train', 0.2)
    assert [(d, len(t)) for d, t in train] == [('b', 8)]
    with pytest.raises(ValueError, match="unknown target domain 'c'"):
        check_target('c', ['a', 'b'])


def test_protocol_domains():
    domains = ['b', 'a', 'c']
    assert protocol_domains(domains, None, 'train') == ('b', 'a', 'c')
    assert protocol_domains(domains, 'a', 'test') == ('a', )
    assert protocol_domains(domains, 'a', 'val') == ('b', 'c')
    with pytest.raises(ValueError, match="unknown target domain 'd'"):
        protocol_domains(domains, 'd', 'test')


def test_split_bounds_and_frame_range():
    assert split_bounds((0.7, 0.1, 0.2)) == (0.7, 0.7 + 0.1)
    with pytest.raises(ValueError, match='summing to 1'):
        split_bounds((0.7, 0.1, 0.1))
    # Two periods of one recording, frames 0-59 and 60-99: the frame range
    # [0, 100) is cut at 70 and 80, across the periods.
    halves = [frames(60), frames(40, start=60.0)]
    cuts = split_bounds((0.7, 0.1, 0.2))
    parts = {split: [len(t) for t in hold_out_by_frame_range(halves, split,
                                                             cuts)]
             for split in ('train', 'val', 'test', None)}
    assert parts == {'train': [60, 10], 'val': [0, 10], 'test': [0, 20],
                     None: [60, 40]}


def test_rank_split_keeps_groups_whole_and_is_deterministic():
    domain_of = {f'g{k}': 'ab'[k % 2] for k in range(20)}
    split_of = rank_split(domain_of, (0.7, 0.8))
    assert split_of == rank_split(dict(reversed(domain_of.items())),
                                  (0.7, 0.8))
    for domain in 'ab':
        counts = [sum(1 for g, s in split_of.items()
                      if domain_of[g] == domain and s == split)
                  for split in ('train', 'val', 'test')]
        assert counts == [7, 1, 2]
