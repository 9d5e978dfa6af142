import os
import os.path as osp
import shutil

import numpy as np
import pytest

from metatra_pyg.data import SceneBuilder, TrackFormatError
from metatra_pyg.data import scenes_from_tracks
from metatra_pyg.datasets import metrica
from metatra_pyg.datasets import registry
from metatra_pyg.datasets.metrica import (GAMES, STAGED_SHA256, Metrica,
                                          MetricaExcerpt)
from metatra_pyg.data.resample import resample_tracks
from metatra_pyg.datasets.sports import SPORTS_SCHEMA
from metatra_pyg.io.epts import read_epts_metadata, read_metrica_epts
from metatra_pyg.io.integrity import verify_checksums
from metatra_pyg.io.metrica_csv import PITCH_SIZE, read_metrica_csv


@pytest.fixture(scope='module')
def excerpts(data_root):
    return osp.join(data_root, 'metrica', 'kloppy_test_excerpts')


@pytest.fixture(scope='module')
def csv_periods(excerpts):
    return read_metrica_csv(osp.join(excerpts, 'metrica_home.csv'),
                            osp.join(excerpts, 'metrica_away.csv'))


@pytest.fixture(scope='module')
def epts_periods(excerpts):
    return read_metrica_epts(osp.join(excerpts, 'epts_metrica_tracking.txt'),
                             osp.join(excerpts, 'epts_metrica_metadata.xml'))


def rows_at(tracks, frame):
    return {int(a): xy for a, xy in zip(tracks.agent[tracks.frame == frame],
                                        tracks.xy[tracks.frame == frame])}


def test_staged_files_match_checksums(data_root):
    verify_checksums(osp.join(data_root, 'metrica'), STAGED_SHA256)


def test_csv_pair(csv_periods, excerpts):
    first, second = csv_periods
    assert [np.unique(t.frame).tolist() for t in csv_periods] == [
        [1, 2, 3], [145004, 145005, 145006]]
    assert first.dt == 0.04 and first.unit == 'm'
    # 14 home (1-14) and 14 away (15-28) players; 11 + 11 on the pitch.
    assert first.team == {**{p: 0 for p in range(1, 15)},
                          **{p: 1 for p in range(15, 29)}}
    at1 = rows_at(first, 1)
    assert len(at1) == 23 and first.type_of(-1) == 'ball'
    assert np.allclose(at1[11], [0.00082 * 105, 0.48238 * 68])
    # The ball is read from the home file; the away file agrees here, and
    # away Player19 takes the kick-off at the ball (Game 1's first event).
    assert np.allclose(at1[-1], [0.45472 * 105, 0.38709 * 68])
    assert np.allclose(at1[19], at1[-1])
    # NaN = not on the pitch (home Player1, and the ball, in period 2).
    at145004 = rows_at(second, 145004)
    assert 1 not in at145004 and -1 not in at145004 and 11 in at145004
    assert second.line[0] == 7  # the frame's line in the home file


def test_epts(epts_periods, excerpts):
    meta = read_epts_metadata(osp.join(excerpts,
                                       'epts_metrica_metadata.xml'))
    assert meta.frame_rate == 25 and meta.pitch_size == PITCH_SIZE
    assert meta.period_starts == [450, 650]
    assert len(meta.layouts) == 1 and len(meta.layouts[0].slots) == 22
    assert meta.team == {**{a: 0 for a in range(1, 12)},
                         **{a: 1 for a in range(12, 23)}}
    first, second = epts_periods
    assert np.unique(first.frame).tolist() == list(range(450, 500))
    assert np.unique(second.frame).tolist() == list(range(650, 700))
    at450 = rows_at(first, 450)
    # Slots 9, 11 and 22 are NaN at frame 450: those players are absent.
    assert sorted(at450) == [-1] + [a for a in range(1, 23)
                                    if a not in (9, 11, 22)]
    assert np.allclose(at450[1], [0.30602 * 105, 0.97029 * 68])
    assert np.allclose(at450[-1], [0.52867 * 105, 0.70690 * 68])
    assert first.dt == 0.04 and first.line[0] == 1


def test_epts_resamples_to_the_nba_step(epts_periods):
    coarse = resample_tracks(epts_periods[0], 0.4)
    assert len(coarse) == 1
    assert np.unique(coarse[0].frame).tolist() == [450, 460, 470, 480, 490]
    assert coarse[0].dt == 0.4


def test_windows_with_a_short_protocol(epts_periods):
    builder = SceneBuilder(SPORTS_SCHEMA, obs_len=2, pred_len=2)
    scenes = [s for t in epts_periods for seg in resample_tracks(t, 0.04)
              for s in scenes_from_tracks(seg, builder, 'epts')]
    assert len(scenes) == 2 * (50 - 3)
    assert all(s['ball'].x.size(0) == 1 for s in scenes)
    coarse = [s for t in epts_periods for seg in resample_tracks(t, 0.4)
              for s in scenes_from_tracks(seg, builder, 'epts')]
    assert len(coarse) == 2 * 2 and coarse[0].dt == 0.4


def fake_download(excerpts, calls):
    sources = {'Home_Team.csv': 'metrica_home.csv',
               'Away_Team.csv': 'metrica_away.csv',
               'tracking.txt': 'epts_metrica_tracking.txt',
               'metadata.xml': 'epts_metrica_metadata.xml'}

    def download(url, folder):
        calls.append(url)
        os.makedirs(folder, exist_ok=True)  # as download_url does
        name = osp.basename(url)
        ending = next(k for k in sources if name.endswith(k))
        return shutil.copy(osp.join(excerpts, sources[ending]),
                           osp.join(folder, name))
    return download


def test_dataset_downloads_and_windows_a_game(tmp_path, excerpts,
                                              monkeypatch):
    calls = []
    monkeypatch.setattr(metrica, 'download_url',
                        fake_download(excerpts, calls))
    ds = Metrica(str(tmp_path), 'test', target='Sample_Game_1', obs_len=2,
                 pred_len=1, dt=0.04)
    assert calls == [f'{metrica.SAMPLE_DATA_URL}/{f}'
                     for f in GAMES['Sample_Game_1']]
    assert calls[0].startswith('https://raw.githubusercontent.com/'
                               'metrica-sports/sample-data/')
    assert len(ds) == 2 and ds.domains == ['Sample_Game_1']
    first, second = ds[0], ds[1]
    assert first['player'].x.size(0) == 22 and first['ball'].x.size(0) == 1
    assert second['ball'].x.size(0) == 0  # the ball is NaN in period 2
    assert first['player', 'opponent', 'player'].edge_index.size(1) == 242
    # The last 20% of the game's frames (period 2) are its test split.
    ds = Metrica(str(tmp_path), 'test', domains='Sample_Game_1', obs_len=2,
                 pred_len=1, dt=0.04)
    assert ds[0].start_frame.item() == 145004 and len(ds) == 1


def test_unknown_checksums_and_known_ones(tmp_path, excerpts, monkeypatch):
    # Game 3's metadata has a known sha256; the excerpt's is different.
    monkeypatch.setattr(metrica, 'download_url', fake_download(excerpts, []))
    with pytest.raises(TrackFormatError, match='sha256 mismatch') as info:
        Metrica(str(tmp_path), 'test', domains='Sample_Game_3', obs_len=2,
                pred_len=1, dt=0.04)
    assert info.value.path.endswith('Sample_Game_3_metadata.xml')
    with pytest.raises(ValueError, match='unknown target'):
        Metrica.leave_one_domain_out('Sample_Game_9', str(tmp_path))


def test_excerpt_as_a_transfer_target(data_root, tmp_path):
    # The staged EPTS excerpt, whole: 2 segments of 10 steps at 0.2 s, so
    # 3 windows of 3 + 5 steps each, 19 players and the ball on the pitch.
    root = osp.join(data_root, 'metrica')
    assert registry.folds('metrica_excerpt') == ['kloppy_epts_excerpt']
    ds = registry.protocol_test_split(
        'metrica_excerpt', root, 'loo', 'kloppy_epts_excerpt', dt=0.2,
        obs_len=3, pred_len=5, processed_dir=str(tmp_path))
    assert len(ds) == 6 and ds.num_agents() == 6 * 20
    assert ds.domains == ['kloppy_epts_excerpt']
    assert ds.schema == SPORTS_SCHEMA
    assert [int(ds[i].start_frame) for i in range(6)] == [
        450, 455, 460, 650, 655, 660]
    assert all(float(s.dt) == 0.2 for s in ds)
    # The NBA protocol (5 + 10 steps of 0.4 s) does not fit in 2 s.
    with pytest.raises(TrackFormatError, match='no window of 5\\+10'):
        MetricaExcerpt(root, 'test', target='kloppy_epts_excerpt',
                       processed_dir=str(tmp_path))


def test_excerpt_downloads_from_kloppy(tmp_path, excerpts, monkeypatch):
    calls = []
    monkeypatch.setattr(metrica, 'download_url',
                        fake_download(excerpts, calls))
    ds = MetricaExcerpt(str(tmp_path), 'test', target='kloppy_epts_excerpt',
                        obs_len=3, pred_len=5, dt=0.2)
    assert calls == [f'{metrica.KLOPPY_FILES_URL}/{f}' for f in (
        'epts_metrica_tracking.txt', 'epts_metrica_metadata.xml')]
    assert calls[0].startswith('https://raw.githubusercontent.com/PySport/'
                               'kloppy/3.19.1/')
    assert len(ds) == 6
    # A file that is not the excerpt fails its sha256.
    with open(tmp_path / 'kloppy_test_excerpts' /
              'epts_metrica_tracking.txt', 'a') as f:
        f.write('\n')
    with pytest.raises(TrackFormatError, match='sha256 mismatch'):
        MetricaExcerpt(str(tmp_path), 'test', target='kloppy_epts_excerpt',
                       obs_len=3, pred_len=4, dt=0.2)


def copy_lines(src, dst, edit):
    with open(src) as f:
        lines = f.read().splitlines()
    edit(lines)
    with open(dst, 'w') as f:
        f.write('\n'.join(lines) + '\n')
    return str(dst)


def test_bad_epts_lines(tmp_path, excerpts):
    meta = osp.join(excerpts, 'epts_metrica_metadata.xml')
    src = osp.join(excerpts, 'epts_metrica_tracking.txt')

    def drop_player(lines):
        frame, players, ball = lines[4].split(':')
        lines[4] = ':'.join([frame, players.rsplit(';', 1)[0], ball])

    path = copy_lines(src, tmp_path / 'a.txt', drop_player)
    with pytest.raises(TrackFormatError, match='expected 22 players, got '
                       '21') as info:
        read_metrica_epts(path, meta)
    assert (info.value.path, info.value.line) == (path, 5)

    def bad_channels(lines):
        lines[2] = lines[2].replace(',5,', ',', 1)

    path = copy_lines(src, tmp_path / 'b.txt', bad_channels)
    with pytest.raises(TrackFormatError, match='expected 4 channels for '
                       'player 1, got 3') as info:
        read_metrica_epts(path, meta)
    assert info.value.line == 3

    def unknown_frame(lines):
        lines[7] = '9999' + lines[7][3:]

    path = copy_lines(src, tmp_path / 'c.txt', unknown_frame)
    with pytest.raises(TrackFormatError, match='outside every') as info:
        read_metrica_epts(path, meta)
    assert info.value.line == 8


def test_bad_csv_rows(tmp_path, excerpts):
    home = osp.join(excerpts, 'metrica_home.csv')
    away = osp.join(excerpts, 'metrica_away.csv')

    def short_row(lines):
        lines[5] = lines[5].rsplit(',', 1)[0]

    path = copy_lines(home, tmp_path / 'home.csv', short_row)
    with pytest.raises(TrackFormatError, match='expected 33 fields') as info:
        read_metrica_csv(path, away)
    assert (info.value.path, info.value.line) == (path, 6)

    def drop_frame(lines):
        del lines[4]

    path = copy_lines(away, tmp_path / 'away.csv', drop_frame)
    with pytest.raises(TrackFormatError, match='frames differ') as info:
        read_metrica_csv(home, path)
    assert (info.value.path, info.value.line) == (path, 5)

    with pytest.raises(TrackFormatError, match='expected the Home team') as \
            info:
        read_metrica_csv(away, home)
    assert info.value.line == 1

    def wrong_time(lines):
        lines[3] = lines[3].replace('1,1,0.04,', '1,1,0.4,', 1)

    path = copy_lines(home, tmp_path / 'home2.csv', wrong_time)
    with pytest.raises(TrackFormatError, match='is not Frame / 25') as info:
        read_metrica_csv(path, away)
    assert info.value.line == 4


def test_domain_tables_are_games(tmp_path, excerpts, monkeypatch):
    monkeypatch.setattr(metrica, 'download_url', fake_download(excerpts, []))
    Metrica(str(tmp_path), 'test', domains=['Sample_Game_1', 'Sample_Game_2'],
            obs_len=2, pred_len=1, dt=0.04)  # fetches the CSV pairs
    for name in GAMES['Sample_Game_3']:
        fake_download(excerpts, [])(name, osp.join(tmp_path,
                                                   osp.dirname(name)))
    tables = Metrica.domain_tables(str(tmp_path), dt=0.04)
    assert sorted({d for d, _ in tables}) == sorted(GAMES)
    assert {t.dt for _, t in tables} == {0.04}
    # Game 3 (EPTS) is read as read_metrica_epts reads it, per segment.
    game3 = [t for d, t in tables if d == 'Sample_Game_3']
    assert sum(len(t) for t in game3) == sum(
        len(t) for p in read_metrica_epts(
            osp.join(excerpts, 'epts_metrica_tracking.txt'),
            osp.join(excerpts, 'epts_metrica_metadata.xml'))
        for t in resample_tracks(p, 0.04))
