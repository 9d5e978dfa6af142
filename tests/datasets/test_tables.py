import gzip

import numpy as np
import pytest

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.datasets.tables import (LeaveOneDomainOut, hold_out_by_time,
                                         integer_ids, parse_table, read_lines,
                                         resample_tracks, split_by_time)


def test_read_lines_plain_gzip_crlf_and_blank(tmp_path):
    text = '1 2\r\n\r\n3 4\n'
    (tmp_path / 'a.txt').write_bytes(text.encode())
    (tmp_path / 'a.txt.gz').write_bytes(gzip.compress(text.encode()))
    for name in ('a.txt', 'a.txt.gz'):
        assert read_lines(str(tmp_path / name)) == [(1, '1 2'), (3, '3 4')]


def test_read_lines_names_where_a_truncated_gzip_stops(tmp_path):
    path = tmp_path / 'a.txt.gz'
    path.write_bytes(gzip.compress(
        ''.join(f'{i} {i}\n' for i in range(5000)).encode()))
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(TrackFormatError, match='truncated') as e:
        read_lines(str(path))
    assert e.value.path == str(path) and e.value.line > 1000
    with pytest.raises(TrackFormatError, match='file is missing'):
        read_lines(str(tmp_path / 'gone.txt'))


def test_parse_table_and_integer_ids():
    lines = [(1, '0 7 1.5 a'), (4, '10 8 2.5 "b"')]
    cols, line = parse_table(lines, 'f.txt', ('frame', 'agent', 'x', 'tag'),
                             text_columns=('tag', ))
    assert cols['x'].tolist() == [1.5, 2.5] and line.tolist() == [1, 4]
    assert cols['tag'].tolist() == ['a', 'b']
    assert integer_ids(cols['agent'], 'id', 'f.txt', line).tolist() == [7, 8]
    with pytest.raises(TrackFormatError, match='f.txt:4: id 8.5 is not an'):
        integer_ids(np.array([7.0, 8.5]), 'id', 'f.txt', line)
    with pytest.raises(TrackFormatError, match='f.txt:4: expected 4 fields'):
        parse_table(lines[:1] + [(4, '10 8 2.5')], 'f.txt',
                    ('frame', 'agent', 'x', 'tag'))
    with pytest.raises(TrackFormatError, match="f.txt:4: x 'y' is not a"):
        parse_table([(1, '0 1'), (4, '0 y')], 'f.txt', ('frame', 'x'))


def test_hold_out_by_time():
    tracks = Tracks(np.arange(10.0), np.zeros(10), np.zeros((10, 2)), 0.4,
                    'm', 'a.txt')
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
    tracks = Tracks(np.arange(10.0), np.zeros(10), np.zeros((10, 2)), 0.4,
                    'm', 'a.txt')
    tables = [('a', tracks), ('b', tracks)]
    test = LeaveOneDomainOut.leave_one_out_tables(tables, 'a', 'test', 0.2)
    assert [(d, len(t)) for d, t in test] == [('a', 10)]
    train = LeaveOneDomainOut.leave_one_out_tables(tables, 'a', 'train', 0.2)
    assert [(d, len(t)) for d, t in train] == [('b', 8)]
    with pytest.raises(ValueError, match="unknown target domain 'c'"):
        LeaveOneDomainOut.check_target('c', ['a', 'b'])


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
