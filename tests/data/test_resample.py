import numpy as np
import pytest

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.data.resample import resample_tracks


def toy_tracks(source_dt=0.04):
    # Agent 1 is missing at frame 3 of 0..6; the frame gap 6 -> 10 has
    # nobody present.
    frame = np.array([0, 1, 2, 4, 5, 6, 10, 11, 0, 1, 2, 3, 4, 5, 6, 10, 11])
    agent = np.array([1] * 8 + [2] * 9)
    xy = np.stack([frame * 1.0, frame * 0.0], axis=1)
    return Tracks(frame, agent, xy, source_dt, 'm', 'toy')


def rows_at(tracks, frame):
    at = tracks.frame == frame
    return {int(a): xy for a, xy in zip(tracks.agent[at], tracks.xy[at])}


def test_resample_cuts_at_gaps_and_never_bridges_a_missing_row():
    parts = resample_tracks(toy_tracks(), 0.08)
    assert [np.unique(p.frame).tolist() for p in parts] == [[0, 2, 4, 6],
                                                            [10]]
    assert all(p.dt == 0.08 for p in parts)
    assert sorted(rows_at(parts[0], 4)) == [1, 2]
    half = resample_tracks(toy_tracks(), 0.06)[0]
    # 0.06 s = frame 1.5: agent 1 lacks frame 3, so it is absent at 3.0 and
    # at 1.5 (between 1 and 2 it has both rows: present).
    assert sorted(rows_at(half, 3.0)) == [2]
    assert sorted(rows_at(half, 1.5)) == [1, 2]
    np.testing.assert_allclose(rows_at(half, 4.5)[1], [4.5, 0])
    # Each row names the line of the earlier of its two source rows.
    assert int(half.line[(half.frame == 4.5) & (half.agent == 1)][0]) == 4


def test_resample_in_frame_units_and_off_grid_frames():
    tracks = toy_tracks(0.4)
    steps = Tracks(tracks.frame * 10, tracks.agent, tracks.xy, 0.4, 'm',
                   'toy', line=tracks.line)
    (same, _) = resample_tracks(steps, 0.4, frame_step=10)
    assert np.unique(same.frame).tolist() == [0, 10, 20, 30, 40, 50, 60]
    odd = Tracks([0, 10, 25], [0, 0, 0], np.zeros((3, 2)), 0.4, 'm', 'f.txt',
                 line=np.array([1, 2, 3]))
    with pytest.raises(TrackFormatError, match='f.txt:3: frame 25 is not a '
                       'multiple of 10'):
        resample_tracks(odd, 0.4, frame_step=10)
    with pytest.raises(ValueError, match='must be positive'):
        resample_tracks(odd, 0.0)
