import numpy as np
import pytest

from metatra_pyg.data import TrackFormatError, Tracks


def table(rows, **kwargs):
    r = np.asarray(rows, dtype=float)
    return Tracks(r[:, 0], r[:, 1], r[:, 2:4], dt=0.4, unit='m',
                  source='t.txt', **kwargs)


def test_sorted_by_frame_keeping_lines():
    t = table([[20, 1, 0, 0], [10, 1, 1, 1]])
    assert t.frame.tolist() == [10, 20]
    assert t.line.tolist() == [2, 1]


def test_non_finite_names_line():
    t = table([[10, 1, 0, 0], [10, 2, np.nan, 0]])
    with pytest.raises(TrackFormatError, match=r't\.txt:2: non-finite'):
        t.validate()


def test_duplicate_names_both_lines():
    t = table([[10, 1, 0, 0], [10, 2, 0, 0], [10, 1, 5, 5]])
    with pytest.raises(TrackFormatError,
                       match=r't\.txt:3: duplicate .*agent 1 .*line 1'):
        t.validate()


def test_length_mismatch():
    with pytest.raises(TrackFormatError, match='differ in length'):
        Tracks([1, 2], [1], [[0, 0]], 0.4, 'm', 'x')


def test_types_and_teams_default():
    t = table([[10, 1, 0, 0]], agent_type={1: 'ball'}, team={1: 0})
    assert t.type_of(1) == 'ball' and t.type_of(2) == 'pedestrian'
    assert t.team_of(1) == 0 and t.team_of(2) == -1
    assert 'rows=1' in repr(t)
