import gzip
import hashlib
import os
import os.path as osp
import shutil

import numpy as np
import pytest
import torch

from metatra_pyg.data import TrackFormatError, sliding_windows
from metatra_pyg.datasets import sdd
from metatra_pyg.datasets.sdd import (LOCATIONS, RAW_DIR, RAW_VIDEO_SPLITS,
                                      SDD, SHA256, TRAJNET_PIXELS,
                                      SDDAllAgents, location_of)
from metatra_pyg.datasets.splits import split_by_time
from metatra_pyg.io import sdd_raw
from metatra_pyg.io.sdd_raw import (AGENT_CLASSES, gzip_like_gnu,
                                    read_estimated_scales,
                                    read_raw_annotations)
from metatra_pyg.io.trajnet import (TRAJNET_SCENES, read_pixel_ratios,
                                    read_trajnet_meters, read_trajnet_pixels,
                                    write_trajnet_pixels)

# Small subsets keep processing fast: 4 quad test scenes (12 windows), 3
# TrajNet train scenes long enough for a validation share, 1 little scene.
SCENES = ['quad_0', 'quad_1', 'quad_2', 'quad_3', 'gates_4', 'gates_5',
          'nexus_4', 'little_0']
VIDEOS = ['quad/video0', 'nexus/video5', 'hyang/video9']


@pytest.fixture(scope='module')
def sdd_root(data_root):
    return osp.join(data_root, 'sdd')


@pytest.fixture(scope='module')
def pixels(sdd_root):
    return read_trajnet_pixels(osp.join(sdd_root, TRAJNET_PIXELS))


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp('sdd_processed'))


def sha256(path):
    with open(path, 'rb') as f:
        return hashlib.sha256(f.read()).hexdigest()


def window_counts(tables):
    windows = [w for _, t in tables for w in sliding_windows(t, 20, 1)]
    return len(windows), sum(len(w.agent) for w in windows)


# -- format facts of the staged files ----------------------------------------
def test_sha256_table_is_the_staged_sha256sums(sdd_root):
    with open(osp.join(sdd_root, 'SHA256SUMS')) as f:
        staged = dict(reversed(line.split()) for line in f if line.strip())
    assert SHA256 == staged


def test_trajnet_scene_files_are_the_staged_ones(sdd_root):
    for split, scenes in TRAJNET_SCENES.items():
        files = sorted(os.listdir(osp.join(sdd_root, 'trajnet_m', split)))
        assert files == sorted(f'{s}.txt' for s in scenes)
    assert len(TRAJNET_SCENES['train']) == 30
    assert len(TRAJNET_SCENES['test']) == 17


def test_trajnet_meters_format(sdd_root):
    # Space-separated, CRLF, no line break after the last row; every track
    # has 20 rows 12 frames apart (read_trajnet_meters checks that).
    path = osp.join(sdd_root, 'trajnet_m', 'test', 'coupa_0.txt')
    with open(path, 'rb') as f:
        raw = f.read()
    assert raw.split(b'\r\n')[0] == b'0 28.0 43.099340123000005 16.181499572'
    assert not raw.endswith(b'\n') and b'\n' not in raw.replace(b'\r\n', b'')
    tracks = {split: sum(len(np.unique(read_trajnet_meters(osp.join(
        sdd_root, 'trajnet_m', split, f'{s}.txt')).agent)) for s in scenes)
        for split, scenes in TRAJNET_SCENES.items()}
    assert tracks == {'train': 8494, 'test': 2829}


def test_pixel_table_format_and_counts(sdd_root, pixels):
    with gzip.open(osp.join(sdd_root, TRAJNET_PIXELS), 'rt') as f:
        assert f.readline() == 'split,sceneId,frame,trackId,x,y\n'
        assert f.readline() == 'train,bookstore_0,0,100,757.00,918.50\n'
    assert list(pixels) == [(split, s) for split, scenes in
                            TRAJNET_SCENES.items() for s in sorted(scenes)]
    rows = {split: sum(len(t) for (sp, _), t in pixels.items() if sp == split)
            for split in TRAJNET_SCENES}
    assert rows == {'train': 169880, 'test': 56580}
    assert pixels['test', 'coupa_0'].source.endswith(
        f'{TRAJNET_PIXELS}#coupa_0')


def test_pixels_are_meters_over_ratio_a(sdd_root, pixels):
    ratios = read_pixel_ratios(osp.join(sdd_root, 'H_SDD.txt'))
    assert len(ratios) == 54 and ratios['gates_0'] == 0.03976968
    for split, scene in [('test', 'coupa_0'), ('train', 'gates_4')]:
        meters = read_trajnet_meters(osp.join(sdd_root, 'trajnet_m', split,
                                              f'{scene}.txt'))
        px = pixels[split, scene]
        np.testing.assert_array_equal(px.frame, meters.frame)
        np.testing.assert_array_equal(px.agent, meters.agent)
        np.testing.assert_allclose(px.xy, meters.xy / ratios[scene],
                                   atol=0.005)


def test_write_trajnet_pixels_rebuilds_the_staged_file(sdd_root, tmp_path):
    out = tmp_path / TRAJNET_PIXELS
    write_trajnet_pixels(osp.join(sdd_root, 'trajnet_m'),
                         osp.join(sdd_root, 'H_SDD.txt'), str(out))
    assert sha256(out) == SHA256[TRAJNET_PIXELS]


def test_location_of():
    assert location_of('coupa_0') == 'coupa'
    assert location_of('deathCircle_4') == 'deathCircle'
    assert location_of('gates/video2') == 'gates'
    with pytest.raises(ValueError, match='not at an SDD location'):
        location_of('zara_1')


# -- TrajNet counts and scenes ------------------------------------------------
def test_trajnet_window_counts(pixels):
    tables = {split: [(location_of(s), pixels[split, s]) for s in scenes]
              for split, scenes in TRAJNET_SCENES.items()}
    assert window_counts(tables['test']) == (1999, 2829)
    assert window_counts(tables['train']) == (5401, 8494)
    # The time hold-out loses only the tracks crossing each scene's cut.
    assert window_counts(split_by_time(tables['train'], 'train', 0.2)) == (
        4280, 6882)
    assert window_counts(split_by_time(tables['train'], 'val', 0.2)) == (
        970, 1375)


def test_sdd_scenes(sdd_root, pixels, cache):
    test = SDD(sdd_root, 'test', recordings=SCENES, processed_dir=cache)
    expected = [(location_of(s), pixels['test', s])
                for s in TRAJNET_SCENES['test'] if s in SCENES]
    assert (len(test), test.num_agents()) == window_counts(expected) == (
        49, 124)
    assert test.domains == ['little', 'quad']
    data = test[0]
    assert data['pedestrian'].x.shape[1:] == (8, 4)
    assert data['pedestrian'].y.shape[1:] == (12, 2)
    assert data.dt == pytest.approx(0.4) and data.unit == 'px'
    assert set(data.edge_types) == {('pedestrian', 'neighbor', 'pedestrian'),
                                    ('pedestrian', 'group', 'pedestrian')}
    # Positions are the pixel table's, relative to the scene origin.
    window = sliding_windows(pixels['test', 'little_0'], 20, 1)[0]
    pos = data['pedestrian'].x[:, :, :2] + data.origin
    assert data.source.endswith('#little_0')
    torch.testing.assert_close(pos.double(), torch.from_numpy(
        window.pos[:, :8]), atol=1e-3, rtol=0)
    assert data['pedestrian'].agent_id.tolist() == window.agent.tolist()


@pytest.mark.slow
def test_sdd_train_val_are_cut_in_time(sdd_root, cache):
    train = SDD(sdd_root, 'train', recordings=SCENES, processed_dir=cache)
    val = SDD(sdd_root, 'val', recordings=SCENES, processed_dir=cache)
    # nexus_4 is too short for a validation window (20 of its 83 frames).
    assert train.domains == ['gates', 'nexus'] and val.domains == ['gates']
    for source in {d.source for d in val}:
        last_train = max(float(d.start_frame) + 19 * 12 for d in train
                         if d.source == source)
        first_val = min(float(d.start_frame) for d in val
                        if d.source == source)
        assert last_train < first_val
    assert len(train) > 3 * len(val) > 0


def test_sdd_meters_match_pixels(sdd_root, cache):
    px = SDD(sdd_root, 'test', recordings=['quad_1'], processed_dir=cache)
    m = SDD(sdd_root, 'test', unit='m', recordings=['quad_1'],
            processed_dir=cache)
    ratio = read_pixel_ratios(osp.join(sdd_root, 'H_SDD.txt'))['quad_1']
    assert m[0].unit == 'm' and len(m) == len(px) == 2
    torch.testing.assert_close(m[0]['pedestrian'].y,
                               px[0]['pedestrian'].y * ratio, atol=1e-3,
                               rtol=0)
    # Default neighbour radius: 3 m, or 75 px at the nominal 25 px/m.
    assert [r.radius for r in m.relations][:1] == [3.0]
    assert [r.radius for r in px.relations][:1] == [75.0]


@pytest.mark.slow
def test_sdd_leave_one_location_out(sdd_root, cache):
    train, val, test = SDD.leave_one_domain_out('quad', sdd_root,
                                                recordings=SCENES,
                                                processed_dir=cache)
    assert test.domains == ['quad']
    assert (len(test), test.num_agents()) == (12, 72)
    assert 'quad' not in train.domains + val.domains
    assert set(train.domains) == {'gates', 'little', 'nexus'}
    assert osp.basename(test.processed_paths[0]).startswith('loo-quad_px_')
    with pytest.raises(ValueError, match='unknown target'):
        SDD(sdd_root, 'test', target='zara', processed_dir=cache)
    with pytest.raises(ValueError, match='unknown recordings'):
        SDD(sdd_root, 'test', recordings=['quad_9'], processed_dir=cache)


# -- bad input ----------------------------------------------------------------
def test_truncated_pixel_table_names_file_and_line(sdd_root, tmp_path):
    with open(osp.join(sdd_root, TRAJNET_PIXELS), 'rb') as f:
        raw = f.read()
    bad = tmp_path / TRAJNET_PIXELS
    bad.write_bytes(raw[:len(raw) // 10])
    with pytest.raises(TrackFormatError, match='truncated') as e:
        read_trajnet_pixels(str(bad))
    assert e.value.path == str(bad) and e.value.line > 1000


def test_malformed_trajnet_rows(tmp_path):
    rows = [f'{12 * k} 7 {0.1 * k} 1.0' for k in range(20)]
    path = tmp_path / 'quad_0.txt'
    path.write_text('\r\n'.join(rows[:5] + ['60 7 1.0'] + rows[6:]))
    with pytest.raises(TrackFormatError, match='expected 4 fields') as e:
        read_trajnet_meters(str(path))
    assert (e.value.path, e.value.line) == (str(path), 6)
    path.write_text('\n'.join(rows[:3] + ['36 7 x 1.0'] + rows[4:]))
    with pytest.raises(TrackFormatError, match="x 'x' is not a number"):
        read_trajnet_meters(str(path))
    path.write_text('\n'.join(rows[:19]))
    with pytest.raises(TrackFormatError, match='track 7 has 19 rows') as e:
        read_trajnet_meters(str(path))
    assert e.value.line == 1
    path.write_text('\n'.join(rows + [rows[4]]))
    with pytest.raises(TrackFormatError, match='duplicate row') as e:
        read_trajnet_meters(str(path))
    assert e.value.line == 21


def link_root(sdd_root, root):
    # A writable root whose files link to the staged ones.
    for name in SHA256:
        os.makedirs(osp.dirname(osp.join(root, name)), exist_ok=True)
        os.symlink(osp.join(sdd_root, name), osp.join(root, name))


def test_checksum_mismatch_names_the_file(sdd_root, tmp_path):
    link_root(sdd_root, str(tmp_path))
    path = tmp_path / 'trajnet_m' / 'test' / 'quad_0.txt'
    path.unlink()
    path.write_text('0 1 1.0 1.0')
    with pytest.raises(TrackFormatError, match='sha256 mismatch') as e:
        SDD(str(tmp_path), 'test', recordings=['quad_0'])
    assert e.value.path == str(path)


def test_missing_raw_file_names_it(sdd_root, tmp_path, monkeypatch):
    link_root(sdd_root, str(tmp_path))
    (tmp_path / RAW_DIR / 'quad' / 'video0' / 'annotations.txt.gz').unlink()
    monkeypatch.setattr(SDDAllAgents, 'download', lambda self: None)
    with pytest.raises(TrackFormatError, match='file is missing') as e:
        SDDAllAgents(str(tmp_path), 'test', recordings=['quad/video0'])
    assert e.value.path.endswith('quad/video0/annotations.txt.gz')


# -- download -----------------------------------------------------------------
def fake_download(sdd_root, urls):
    # Serves the staged files for the public URLs (OpenTraj's annotations
    # uncompressed, as they are there).
    def download_url(url, folder, log=True, filename=None):
        urls.append(url)
        if url.startswith(sdd.SOCIALVAE_URL):
            name = url[len(sdd.SOCIALVAE_URL) + 1:]
            name = name if name == 'H_SDD.txt' else f'trajnet_m/{name}'
        else:
            name = f'{RAW_DIR}/{url[len(sdd.OPENTRAJ_URL) + 1:]}'
        os.makedirs(folder, exist_ok=True)
        out = osp.join(folder, osp.basename(url))
        if name.endswith('annotations.txt'):
            with gzip.open(osp.join(sdd_root, f'{name}.gz'), 'rb') as f, \
                    open(out, 'wb') as g:
                g.write(f.read())
        else:
            shutil.copyfile(osp.join(sdd_root, name), out)
        return out
    return download_url


@pytest.mark.slow
def test_sdd_download(sdd_root, tmp_path, monkeypatch):
    urls = []
    monkeypatch.setattr(sdd, 'download_url', fake_download(sdd_root, urls))
    ds = SDD(str(tmp_path), 'test', recordings=['quad_0'])
    assert len(ds) == 2 and len(urls) == 48
    assert all(u.startswith('https://raw.githubusercontent.com/xupei0610/'
                            'SocialVAE/eb23cbae562bac2c2dcf0d81529e6ab2ac28'
                            '0962/data/sdd/') for u in urls)
    assert sha256(tmp_path / TRAJNET_PIXELS) == SHA256[TRAJNET_PIXELS]


@pytest.mark.slow
def test_sdd_all_agents_download(sdd_root, tmp_path, monkeypatch):
    urls = []
    monkeypatch.setattr(sdd, 'download_url', fake_download(sdd_root, urls))
    ds = SDDAllAgents(str(tmp_path), 'test', recordings=['quad/video3'])
    assert len(ds) == 24 and len(urls) == 24
    assert all(u.startswith('https://raw.githubusercontent.com/crowdbotp/'
                            'OpenTraj/97ec1d5e1b579f26febeaa9083705952deac33'
                            '8a/datasets/SDD/') for u in urls)
    assert not list(tmp_path.glob(f'{RAW_DIR}/*/*/annotations.txt'))


def test_gzip_like_gnu_reproduces_staged_files(sdd_root):
    for video in ['quad/video0', 'hyang/video8']:
        path = osp.join(sdd_root, RAW_DIR, video, 'annotations.txt.gz')
        with open(path, 'rb') as f:
            raw = f.read()
        assert gzip_like_gnu(gzip.decompress(raw)) == raw


# -- raw all-agent annotations ------------------------------------------------
def test_raw_annotation_format(sdd_root):
    path = osp.join(sdd_root, RAW_DIR, 'quad', 'video0', 'annotations.txt.gz')
    with gzip.open(path, 'rt') as f:
        first = f.readline().split()
    assert len(first) == 10 and first[9] == '"Pedestrian"'
    tracks = read_raw_annotations(path)
    # 430 rows have a frame that is a multiple of 12; 289 of them are not
    # lost (counted with awk).
    assert len(tracks) == 289 and tracks.unit == 'px'
    assert np.all(tracks.frame % 12 == 0)
    # Line 1: track 0, box 473 208 504 235, frame 0, not lost.
    row = np.flatnonzero(tracks.line == 1)
    assert tracks.agent[row].tolist() == [0] and tracks.frame[row] == 0
    np.testing.assert_array_equal(tracks.xy[row], [[488.5, 221.5]])
    assert set(tracks.agent_type.values()) == {'pedestrian', 'cyclist'}


def test_raw_tracks_are_cut_at_gaps(sdd_root):
    path = osp.join(sdd_root, RAW_DIR, 'gates', 'video6',
                    'annotations.txt.gz')
    tracks = read_raw_annotations(path)
    # 27 tracks, one of them lost at every 12th frame; two tracks have a
    # gap, so 26 tracks give 28 segments.
    track_ids = np.unique(tracks.agent // sdd_raw.SEGMENT_ID_BASE)
    assert len(track_ids) == 26 and len(np.unique(tracks.agent)) == 28
    for a in np.unique(tracks.agent):
        assert set(np.diff(np.sort(tracks.frame[tracks.agent == a]))) <= {12}


def test_estimated_scales(sdd_root):
    scales = read_estimated_scales(osp.join(sdd_root, RAW_DIR,
                                            'estimated_scales.yaml'))
    assert len(scales) == 60
    assert scales['bookstore/video0'] == 0.038392063
    videos = [v for part in RAW_VIDEO_SPLITS.values() for v in part]
    assert len(videos) == 23 and set(videos) <= set(scales)


def test_bad_raw_annotations(tmp_path):
    path = tmp_path / 'annotations.txt'
    rows = [f'3 0 0 10 10 {k} 0 0 0 "Biker"' for k in range(0, 48, 12)]
    path.write_text('\n'.join(rows[:2] + [rows[2].replace('Biker', 'Dog')]))
    with pytest.raises(TrackFormatError, match="unknown label 'Dog'") as e:
        read_raw_annotations(str(path))
    assert e.value.line == 3
    path.write_text('\n'.join(rows[:2] + [rows[2].replace('Biker', 'Car')]))
    with pytest.raises(TrackFormatError, match='changes label'):
        read_raw_annotations(str(path))
    scales = tmp_path / 'estimated_scales.yaml'
    scales.write_text('quad:\n   video0:\n      scale: big\n')
    with pytest.raises(TrackFormatError, match="scale 'big'") as e:
        read_estimated_scales(str(scales))
    assert e.value.line == 3


def test_all_agents_dataset(sdd_root, cache):
    test = SDDAllAgents(sdd_root, 'test', recordings=VIDEOS,
                        processed_dir=cache)
    assert test.domains == ['nexus', 'quad']
    assert (len(test), test.num_agents()) == (52, 804)
    assert len(test.schema.edge_types) == 12
    data = test[0]
    assert data.node_types == ['pedestrian', 'cyclist', 'vehicle']
    assert sorted(set(AGENT_CLASSES.values())) == sorted(data.node_types)
    assert ('pedestrian', 'neighbor', 'cyclist') in data.edge_types
    assert ('cyclist', 'group', 'pedestrian') not in data.edge_types
    # Typed relations between and within classes occur.
    edges = {et: sum(d[et].frame_edge_index.size(1) for d in test)
             for et in test.schema.edge_types}
    assert edges['pedestrian', 'neighbor', 'cyclist'] == edges[
        'cyclist', 'neighbor', 'pedestrian'] > 0
    assert edges['vehicle', 'group', 'vehicle'] > 0
    assert sum(len(d['vehicle'].agent_id) for d in test) == 544


def test_all_agents_meters_and_leave_one_out(sdd_root, cache):
    px = SDDAllAgents(sdd_root, 'test', recordings=['quad/video3'],
                      processed_dir=cache)
    m = SDDAllAgents(sdd_root, 'test', unit='m', recordings=['quad/video3'],
                     processed_dir=cache)
    scale = read_estimated_scales(osp.join(
        sdd_root, RAW_DIR, 'estimated_scales.yaml'))['quad/video3']
    torch.testing.assert_close(m[0].origin, px[0].origin * scale)
    train, val, test = SDDAllAgents.leave_one_domain_out(
        'quad', sdd_root, recordings=['quad/video0', 'quad/video3',
                                      'gates/video6'], processed_dir=cache)
    assert test.domains == ['quad'] and len(test) == 48
    assert train.domains == ['gates'] == val.domains
    last_train = max(float(d.start_frame) for d in train) + 19 * 12
    assert last_train < min(float(d.start_frame) for d in val)
    assert SDDAllAgents.FOLDS == ('deathCircle', 'gates', 'hyang', 'little',
                                  'nexus', 'quad')
    with pytest.raises(ValueError, match='unknown target'):
        SDDAllAgents(sdd_root, 'test', target='coupa', processed_dir=cache)


def test_domain_tables_per_location(sdd_root):
    tables = SDD.domain_tables(sdd_root)
    assert len(tables) == 47 and {t.unit for _, t in tables} == {'px'}
    assert sorted({d for d, _ in tables}) == sorted(LOCATIONS)
    meters = SDD.domain_tables(sdd_root, unit='m')
    assert [d for d, _ in meters] == [d for d, _ in tables]
    assert {t.unit for _, t in meters} == {'m'}
    with pytest.raises(ValueError, match='unit must be one of'):
        SDD.domain_tables(sdd_root, unit='ft')


@pytest.mark.slow
def test_all_agents_domain_tables_are_the_raw_videos(sdd_root):
    tables = SDDAllAgents.domain_tables(sdd_root)
    assert len(tables) == 23
    assert sorted({d for d, _ in tables}) == list(SDDAllAgents.FOLDS)
    assert tables[0][1].source.endswith(
        'deathCircle/video2/annotations.txt.gz')
