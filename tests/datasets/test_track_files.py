import gzip
import os.path as osp

import numpy as np
import pytest
import torch

from metatra_pyg.data import NeighborRelation, TrackFormatError
from metatra_pyg.datasets.track_files import TrackFiles
from metatra_pyg.io.track_files import TrackFileFormat

CLASSES = {'person': 'pedestrian', 'bike': 'cyclist'}


def write_plaza(path):
    # The README's worked example: 10 Hz, frames numbered 0..99, two people
    # walking side by side at 1 m/s and a bike crossing at 4 m/s.
    rows = ['frame,agent,x,y,class']
    for f in range(100):
        t = f / 10
        rows += [f'{f},1,{t:.2f},0.00,person', f'{f},2,{t:.2f},0.80,person',
                 f'{f},7,{20 - 4 * t:.2f},3.00,bike']
    path.write_text('\n'.join(rows) + '\n')


def plaza(root, **kwargs):
    options = dict(files=['plaza.csv'],
                   columns=('frame', 'agent', 'x', 'y', 'class'),
                   delimiter=',', header=True, classes=CLASSES,
                   source_dt=0.1)
    options.update(kwargs)
    return TrackFiles(str(root), **options)


def test_worked_example(tmp_path):
    write_plaza(tmp_path / 'plaza.csv')
    ds = plaza(tmp_path)
    # 25 frames at 0.4 s (frames 0, 4, ..., 96) give 6 windows of 20.
    assert len(ds) == 6 and ds.domains == ['plaza']
    assert ds.num_agents() == 18
    data = ds[0]
    assert data.node_types == ['cyclist', 'pedestrian']
    assert data['pedestrian'].agent_id.tolist() == [1, 2]
    assert float(data.start_frame) == 0 and data.dt == pytest.approx(0.4)
    # Positions are the recorded ones, every 4th frame.
    pos = data['pedestrian'].x[:, :, :2] + data.origin
    steps = torch.arange(8, dtype=torch.float32) * 0.4
    torch.testing.assert_close(pos[0, :, 0].float(), steps)
    torch.testing.assert_close(data['cyclist'].x[0, :, 2],
                               torch.full((8,), -1.6), atol=1e-5, rtol=0)
    group = data['pedestrian', 'group', 'pedestrian'].edge_index
    assert sorted(group.t().tolist()) == [[0, 1], [1, 0]]
    assert [float(d.start_frame) for d in ds] == [0, 4, 8, 12, 16, 20]


def test_without_resampling(tmp_path):
    path = tmp_path / 'hall.txt'
    path.write_text('\n'.join(f'{10 * f} 3 {0.5 * f} 1.0' for f in range(25)))
    ds = TrackFiles(str(tmp_path), files=['hall.txt'],
                    min_agents=1)
    assert len(ds) == 6 and ds.domains == ['hall']
    assert ds[0].node_types == ['pedestrian']


def write_walk(path, frames=60, agents=2):
    rows = [f'{10 * f} {a} {0.3 * f} {a:.1f}' for f in range(frames)
            for a in range(agents)]
    text = '\n'.join(rows) + '\n'
    if str(path).endswith('.gz'):
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)


def test_domains_splits_and_leave_one_out(tmp_path):
    write_walk(tmp_path / 'north.txt.gz')
    write_walk(tmp_path / 'south.txt')
    files = ['north.txt.gz', 'south.txt']
    ds = TrackFiles(str(tmp_path), files=files)
    assert ds.domains == ['north', 'south'] and len(ds) == 2 * 41
    renamed = TrackFiles(str(tmp_path), files=files,
                         domain_of={'north.txt.gz': 'a', 'south.txt': 'b'})
    assert renamed.domains == ['a', 'b']
    one = TrackFiles(str(tmp_path), files=files,
                     domain_of=lambda f: 'campus')
    assert one.domains == ['campus']
    # 60 frames: the first 48 for training (29 windows), the last 12 for
    # validation (none of 20 frames).
    train = TrackFiles(str(tmp_path), files=files, split='train')
    assert len(train) == 2 * 29
    source_train, source_val, target_test = TrackFiles.leave_one_domain_out(
        'north', str(tmp_path), files=files,
        val_fraction=0.5)
    assert target_test.domains == ['north'] and len(target_test) == 41
    assert source_train.domains == source_val.domains == ['south']
    assert len(source_train) == len(source_val) == 11
    assert osp.basename(target_test.processed_paths[0]).startswith(
        'loo-north_test_')
    with pytest.raises(ValueError, match='unknown target'):
        TrackFiles(str(tmp_path), files=files, target='west')


def test_changed_file_is_reprocessed(tmp_path):
    write_walk(tmp_path / 'hall.txt', frames=20)
    assert len(TrackFiles(str(tmp_path), files=['hall.txt'])) == 1
    write_walk(tmp_path / 'hall.txt', frames=21)
    assert len(TrackFiles(str(tmp_path), files=['hall.txt'])) == 2


@pytest.mark.parametrize('row, message', [
    ('40,1,1.0,0.0', 'expected 5 fields'),
    ('40,1,1.0,north,person', "y 'north' is not a number"),
    ('40,1.5,1.0,0.0,person', 'agent id 1.5 is not an integer'),
    ('40,1,1.0,0.0,horse', "class 'horse' is not in classes"),
    ('40,1,1.0,0.0,bike', "agent 1 changes class from 'person' to 'bike'"),
    ('39,1,3.9,0.0,person', 'duplicate row for frame 39, agent 1'),
    ('40,1,nan,0.0,person', 'non-finite value'),
])
def test_bad_rows_name_file_and_line(tmp_path, row, message):
    write_plaza(tmp_path / 'plaza.csv')
    path = tmp_path / 'plaza.csv'
    lines = path.read_text().splitlines()
    lines[121] = row  # line 122 of the file
    path.write_text('\n'.join(lines))
    with pytest.raises(TrackFormatError, match=message) as e:
        plaza(tmp_path)
    assert (e.value.path, e.value.line) == (str(path), 122)


def test_missing_and_truncated_files(tmp_path):
    with pytest.raises(TrackFormatError, match='file is missing') as e:
        TrackFiles(str(tmp_path), files=['gone.txt'])
    assert e.value.path == str(tmp_path / 'gone.txt')
    write_walk(tmp_path / 'walk.txt.gz', frames=2000)
    raw = (tmp_path / 'walk.txt.gz').read_bytes()
    (tmp_path / 'walk.txt.gz').write_bytes(raw[:len(raw) // 2])
    with pytest.raises(TrackFormatError, match='truncated') as e:
        TrackFiles(str(tmp_path), files=['walk.txt.gz'])
    assert e.value.path == str(tmp_path / 'walk.txt.gz')
    assert e.value.line > 100


def test_bad_options(tmp_path):
    with pytest.raises(ValueError, match="name 'y' exactly once"):
        TrackFiles(str(tmp_path), files=['a.txt'],
                   columns=('frame', 'agent', 'x'))
    with pytest.raises(ValueError, match='unknown column'):
        TrackFiles(str(tmp_path), files=['a.txt'],
                   columns=('frame', 'agent', 'x', 'y', 'speed'))
    with pytest.raises(ValueError, match='needs classes'):
        TrackFiles(str(tmp_path), files=['a.txt'],
                   columns=('frame', 'agent', 'x', 'y', 'class'))
    with pytest.raises(ValueError, match='give relations'):
        TrackFiles(str(tmp_path), files=['a.txt'], dt=0.4, unit='px')
    write_walk(tmp_path / 'a.txt', frames=20)
    ds = TrackFiles(str(tmp_path), files=['a.txt'], dt=0.4, unit='px',
                    relations=[NeighborRelation(50.0)])
    assert ds[0].unit == 'px'


def test_domain_tables_of_every_file(tmp_path):
    write_walk(tmp_path / 'north.txt.gz', frames=30)
    write_walk(tmp_path / 'south.txt', frames=20)
    (tmp_path / 'notes.md').write_text('not a track file')
    tables = TrackFiles.domain_tables(str(tmp_path), dt=0.4, unit='m')
    assert [(d, len(t)) for d, t in tables] == [('north', 60),
                                                ('south', 40)]
    plaza_root = tmp_path / 'plaza'
    plaza_root.mkdir()
    write_plaza(plaza_root / 'plaza.csv')
    (table, ) = TrackFiles.domain_tables(
        str(plaza_root), ['plaza.csv'], domain_of=lambda f: 'square',
        dt=0.4, unit='m', columns=('frame', 'agent', 'x', 'y', 'class'),
        delimiter=',', header=True, classes=CLASSES, source_dt=0.1)
    assert table[0] == 'square' and table[1].dt == 0.4
    assert np.unique(table[1].frame).tolist() == list(range(0, 100, 4))
    (tmp_path / 'empty').mkdir()
    with pytest.raises(TrackFormatError, match='no track files'):
        TrackFiles.domain_tables(str(tmp_path / 'empty'), dt=0.4, unit='m')


def test_resampling_cuts_at_gaps_and_drops_uneven_windows(tmp_path):
    # 10 Hz, frames 0..99 and 150..249: the half-second gap is not bridged,
    # and no window spans it.
    frames = list(range(100)) + list(range(150, 250))
    rows = [f'{f} 1 {0.1 * f:.2f} 0.0' for f in frames]
    (tmp_path / 'gap.txt').write_text('\n'.join(rows) + '\n')
    fmt = TrackFileFormat(0.4, 'm', source_dt=0.1)
    raw = fmt.read(str(tmp_path / 'gap.txt'))
    assert raw.dt == pytest.approx(0.1)
    parts = fmt.to_protocol(raw)
    assert [p.frame[[0, -1]].tolist() for p in parts] == [[0, 96],
                                                          [150, 246]]
    ds = TrackFiles(str(tmp_path), files=['gap.txt'], source_dt=0.1,
                    min_agents=1)
    assert len(ds) == 2 * (25 - 20 + 1)
    # Without resampling, consecutive annotated frames pair up, and only
    # even_spacing keeps windows from spanning the gap.
    (tmp_path / 'every4.txt').write_text('\n'.join(
        r for r, f in zip(rows, frames) if f % 4 == 2) + '\n')
    even = TrackFiles(str(tmp_path), files=['every4.txt'], min_agents=1)
    plain = TrackFiles(str(tmp_path), files=['every4.txt'],
                       even_spacing=False, min_agents=1)
    assert len(plain) - len(even) == 19 and len(even) == 2 * 6


def test_format_options_are_checked():
    with pytest.raises(ValueError, match='must be positive'):
        TrackFileFormat(0.4, 'm', source_dt=0.0)


def walk_rows(frames, spacing=10, agents=(1, 2), speed=0.5):
    # (frame, agent, x, y): agents side by side, speed units per frame.
    return [(spacing * f, a, speed * f, float(a)) for f in range(frames)
            for a in agents]


@pytest.mark.parametrize('text, columns', [
    # CSV with a header (any order, any case, quotes), UTF-8 BOM.
    ('\ufeff"Agent",X,y,FRAME\n' + ''.join(
        f'{a},{x},{y},{f}\n' for f, a, x, y in walk_rows(25)), 'csv-bom'),
    # Whitespace (tabs and spaces) without a header.
    (''.join(f'{f}\t{a}  {x} {y}\n' for f, a, x, y in walk_rows(25)),
     'whitespace'),
    # CSV without a header.
    (''.join(f'{f},{a},{x},{y}\n' for f, a, x, y in walk_rows(25)),
     'csv-no-header'),
    # Whitespace with a header.
    ('frame agent x y\n' + ''.join(
        f'{f} {a} {x} {y}\n' for f, a, x, y in walk_rows(25)),
     'whitespace-header'),
])
def test_layout_is_found_from_the_first_line(tmp_path, text, columns):
    (tmp_path / 'walk.csv').write_text(text, encoding='utf-8')
    tracks = TrackFileFormat(0.4, 'm').read(str(tmp_path / 'walk.csv'))
    want = np.array(walk_rows(25), dtype=float)
    order = np.lexsort((want[:, 1], want[:, 0]))
    np.testing.assert_array_equal(tracks.frame, want[order, 0])
    np.testing.assert_array_equal(tracks.agent, want[order, 1])
    np.testing.assert_array_equal(tracks.xy, want[order, 2:])
    assert tracks.dt == 0.4 and tracks.frame_seconds is None


def test_class_column_with_and_without_header(tmp_path):
    rows = ''.join(f'{f} {a} {x} {y} {"bike" if a == 2 else "person"}\n'
                   for f, a, x, y in walk_rows(25))
    (tmp_path / 'a.txt').write_text(rows)
    (tmp_path / 'b.csv').write_text('frame,agent,x,y,class\n' + rows.replace(
        ' ', ','))
    for name in ('a.txt', 'b.csv'):
        tracks = TrackFileFormat(0.4, 'm', classes=CLASSES).read(
            str(tmp_path / name))
        assert tracks.type_of(1) == 'pedestrian'
        assert tracks.type_of(2) == 'cyclist'
        with pytest.raises(TrackFormatError, match='has a class column'):
            TrackFileFormat(0.4, 'm').read(str(tmp_path / name))
    ds = TrackFiles(str(tmp_path), files=['a.txt'], classes=CLASSES)
    assert ds[0].node_types == ['cyclist', 'pedestrian']


@pytest.mark.parametrize('text, match, line', [
    ('frame,agent,x,speed\n0,1,0,0\n', "unknown column 'speed'", 1),
    ('frame,time,agent,x,y\n0,0,1,0,0\n', 'exactly one of "frame" or "time"',
     1),
    ('0 1 2\n', '3 fields and no header', 1),
    (''.join(f'{f} 1 {x} 0\n' for f, _, x, _ in walk_rows(25, 1)),
     'frames are 1 apart: give the seconds per frame', None),
    ('0.5 1 0 0\n1.0 1 0 0\n', 'frame 0.5 is not an integer frame id', 1),
    ('\ufeff\n', 'file is empty', None),
])
def test_bad_layouts(tmp_path, text, match, line):
    path = tmp_path / 'bad.csv'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(TrackFormatError, match=match) as e:
        TrackFileFormat(0.4, 'm').read(str(path))
    assert (e.value.path, e.value.line) == (str(path), line)


def test_time_column_and_source_dt_resample(tmp_path):
    # 10 Hz: a time column in seconds, or frames 1 apart with source_dt.
    rows = walk_rows(100, spacing=1, speed=0.1)
    (tmp_path / 'time.csv').write_text('time,agent,x,y\n' + ''.join(
        f'{f / 10:.1f},{a},{x:.2f},{y}\n' for f, a, x, y in rows))
    (tmp_path / 'frames.csv').write_text('frame,agent,x,y\n' + ''.join(
        f'{f},{a},{x:.2f},{y}\n' for f, a, x, y in rows))
    by_time = TrackFileFormat(0.4, 'm').read(str(tmp_path / 'time.csv'))
    assert by_time.frame_seconds == 1.0
    assert by_time.dt == pytest.approx(0.1)
    fmt = TrackFileFormat(0.4, 'm', source_dt=0.1)
    by_frame = fmt.read(str(tmp_path / 'frames.csv'))
    (a, ) = fmt.to_protocol(by_frame)
    (b, ) = TrackFileFormat(0.4, 'm').to_protocol(by_time)
    assert np.unique(a.frame).tolist() == list(range(0, 100, 4))
    np.testing.assert_allclose(np.unique(b.frame), np.arange(0, 10, 0.4),
                               atol=1e-9)
    np.testing.assert_allclose(a.xy, b.xy)
    # Aligned to the last frame (for predicting): frames 3, 7, ..., 99.
    (last, ) = fmt.to_protocol(by_frame, align_last=True)
    assert np.unique(last.frame).tolist() == list(range(3, 100, 4))
    np.testing.assert_allclose(last.xy[last.frame == 99],
                               [[9.9, 1.0], [9.9, 2.0]])
    ds = TrackFiles(str(tmp_path), files=['time.csv'])
    assert len(ds) == 25 - 20 + 1 and ds[0].dt == pytest.approx(0.4)


def test_root_with_one_file_and_files_that_are_not_tracks(tmp_path, capsys):
    write_walk(tmp_path / 'hall.txt', frames=25)
    (tmp_path / 'ids.tsv').write_text('1\tAlice\n2\tBob\n')
    (tmp_path / 'notes.md').write_text('not a track file')
    (tmp_path / 'blank.csv').write_text('\n\n')
    ds = TrackFiles(str(tmp_path))
    assert ds.files == ['hall.txt'] and ds.domains == ['hall']
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert 'skipped 3 file(s) that are not track files: blank.csv (empty); ' \
        'ids.tsv (2 fields and no header' in err and 'notes.md' in err
    # Selected explicitly, a file that is not a track file is an error.
    with pytest.raises(TrackFormatError, match='ids.tsv:1: 2 fields'):
        TrackFiles(str(tmp_path), files=['ids.tsv'])
    with pytest.raises(TrackFormatError, match='is a file, not a folder'):
        TrackFiles(str(tmp_path / 'hall.txt'))


def test_min_agents_defaults_to_the_social_gan_rule(tmp_path):
    write_walk(tmp_path / 'two.txt', frames=25, agents=2)
    write_walk(tmp_path / 'one.txt', frames=25, agents=1)
    assert TrackFiles(str(tmp_path), files=['two.txt']).min_agents == 2
    with pytest.raises(TrackFormatError, match='at least 2 agents'):
        TrackFiles(str(tmp_path), files=['one.txt'])
    assert len(TrackFiles(str(tmp_path), files=['one.txt'], min_agents=1)) == 6
