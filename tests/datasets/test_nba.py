import gzip
import json
import os.path as osp
import shutil
import zipfile
from collections import defaultdict

import numpy as np
import pytest

from metatra_pyg.data import TrackFormatError
from metatra_pyg.datasets import nba
from metatra_pyg.datasets.nba import (CLIP_TABLE_SHA256, HOME_TEAMS,
                                      STAGED_SHA256, NBA, NBAArrays)
from metatra_pyg.data.resample import resample_tracks
from metatra_pyg.datasets.splits import rank_split
from metatra_pyg.io import socialvae_nba
from metatra_pyg.io.integrity import sha256_of, verify_checksums
from metatra_pyg.io.socialvae_nba import (CLIP_HEADER, check_sides,
                                          read_socialvae_clips)
from metatra_pyg.io.sports import FEET_TO_METERS


@pytest.fixture(scope='module')
def nba_root(data_root):
    return osp.join(data_root, 'nba')


@pytest.fixture(scope='module')
def clips(nba_root):
    return {name: read_socialvae_clips(osp.join(nba_root, name))
            for name in CLIP_TABLE_SHA256}


def all_clips(clips):
    return [c for table in clips.values() for c in table]


def test_staged_files_match_checksums(nba_root):
    verify_checksums(nba_root, {**CLIP_TABLE_SHA256, **STAGED_SHA256})


def test_rows_are_ball_then_five_home_then_five_away(clips):
    # The reader enforces, per frame, the ball row first and the same 10
    # player ids in the same order; here we show that rows 2-6 are the home
    # team: a team's players fill rows 7-11 exactly when it plays away.
    every = all_clips(clips)
    assert len(every) == 1161
    check_sides(every)  # no player on both sides within a game
    home_rows, away_rows = defaultdict(set), defaultdict(set)
    for clip in every:
        for player, side in clip.tracks.team.items():
            (away_rows[clip.away] if side else home_rows[clip.home]).add(
                player)
    for team in HOME_TEAMS:
        assert away_rows[team], f'{team} never plays away at another domain'
        assert away_rows[team] <= home_rows[team]
        for other in set(HOME_TEAMS) - {team}:
            assert not away_rows[team] & home_rows[other]


def test_clip_names_match_games_json(clips, nba_root):
    with open(osp.join(nba_root, 'socialvae_clips_5home/games.json')) as f:
        games = {g['game_id']: g for g in json.load(f)['games']}
    counts = defaultdict(lambda: defaultdict(int))
    for table, table_clips in clips.items():
        scenario, split = osp.basename(table)[:-7].split('_')
        for clip in table_clips:
            assert (games[clip.game_id]['away'],
                    games[clip.game_id]['home']) == (clip.away, clip.home)
            counts[clip.game_id][f'{scenario}/{split}'] += 1
    assert {g: dict(c) for g, c in counts.items()} == {
        g: v['clips'] for g, v in games.items()}
    per_home = defaultdict(int)
    for g in games.values():
        per_home[g['home']] += 1
    assert dict(per_home) == {'CLE': 16, 'GSW': 19, 'SAS': 22, 'OKC': 25,
                              'NYK': 22}


def test_step_is_012_seconds_by_the_clip_clocks(clips):
    per_step = [(c.clock_start - c.clock_end) / (c.num_frames - 1)
                for c in all_clips(clips)]
    assert abs(np.median(per_step) - socialvae_nba.SOCIALVAE_DT) < 0.002


def test_positions_are_feet_converted_to_meters(clips, nba_root):
    with gzip.open(osp.join(nba_root, 'socialvae_clips_5home/'
                            'rebound_train.csv.gz'), 'rt') as f:
        first = f.read().splitlines()[1].split(',')
    clip = clips['socialvae_clips_5home/rebound_train.csv.gz'][0]
    assert clip.name == first[0] and clip.tracks.unit == 'm'
    assert np.allclose(clip.tracks.xy[0], np.array(first[3:5], dtype=float)
                       * FEET_TO_METERS)
    xy = np.concatenate([c.tracks.xy for c in all_clips(clips)])
    assert xy.min() > -2 and xy[:, 0].max() < 94 * FEET_TO_METERS + 2
    assert xy[:, 1].max() < 50 * FEET_TO_METERS + 2


def test_resampling_interpolates_on_the_dt_grid(clips):
    clip = clips['socialvae_clips_5home/score_test.csv.gz'][0]
    out, = resample_tracks(clip.tracks, 0.4,
                           socialvae_nba.SOCIALVAE_FRAME_STEP)
    span = (clip.num_frames - 1) * 0.12
    assert np.allclose(np.unique(out.frame),
                       40 * np.arange(int(span / 0.4 + 1e-6) + 1))
    src = clip.tracks
    ball = src.xy[src.agent == -1]
    # 0.4 s = frame 40, between frames 36 and 48 (weights 2/3, 1/3).
    assert np.allclose(out.xy[(out.agent == -1) & (out.frame == 40)],
                       ball[3] * 2 / 3 + ball[4] / 3)
    assert out.dt == 0.4 and out.team == src.team


def test_split_is_by_game_and_deterministic(clips):
    home_of = {c.game_id: c.home for c in all_clips(clips)}
    split_of = rank_split(home_of, (0.7, 0.8))
    assert split_of == rank_split(dict(reversed(home_of.items())),
                                  (0.7, 0.8))
    sizes = defaultdict(lambda: defaultdict(int))
    for game, split in split_of.items():
        sizes[home_of[game]][split] += 1
    assert dict(sizes['CLE']) == {'train': 11, 'val': 2, 'test': 3}
    assert dict(sizes['OKC']) == {'train': 18, 'val': 2, 'test': 5}


@pytest.mark.slow
def test_scenes_of_one_team(nba_root, clips):
    ds = NBA(nba_root, 'test', domains='NYK')
    assert ds.domains == ['NYK'] and len(ds) > 0
    home_of = {c.game_id: c.home for c in all_clips(clips)}
    split_of = rank_split(home_of, (0.7, 0.8))
    games = {socialvae_nba.parse_clip_name(s)[2] for s in ds._data.source}
    assert games and all(split_of[g] == 'test' for g in games)
    scene = ds[0]
    assert scene['player'].x.shape == (10, 5, 4)
    assert scene['player'].y.shape == (10, 10, 2)
    assert scene['ball'].agent_id.tolist() == [-1]
    assert scene['ball'].team.tolist() == [-1]
    assert sorted(scene['player'].team.tolist()) == [0] * 5 + [1] * 5
    assert scene.dt == 0.4 and scene.unit == 'm'
    assert scene['player', 'teammate', 'player'].edge_index.size(1) == 40
    assert scene['player', 'opponent', 'player'].edge_index.size(1) == 50
    assert scene['player', 'ball_link', 'ball'].edge_index.size(1) == 10
    assert scene['ball', 'ball_link', 'player'].edge_index.size(1) == 10
    team = scene['player'].team
    src, dst = scene['player', 'teammate', 'player'].edge_index
    assert (team[src] == team[dst]).all()


@pytest.mark.slow
def test_leave_one_domain_out(nba_root, clips):
    # A coarse protocol (2 + 1 steps of 4 s) keeps the test fast.
    kwargs = dict(obs_len=2, pred_len=1, dt=4.0)
    train, val, test = NBA.leave_one_domain_out('GSW', nba_root, **kwargs)
    assert test.domains == ['GSW']
    assert train.domains == ['CLE', 'NYK', 'OKC', 'SAS']
    assert val.domains and set(val.domains) <= set(train.domains)
    long_enough = {c.name for c in all_clips(clips)
                   if c.home == 'GSW' and (c.num_frames - 1) * 0.12 >= 8}
    assert set(test._data.source) == long_enough

    def game(ds):
        return {socialvae_nba.parse_clip_name(s)[2] for s in ds._data.source}

    assert not game(train) & game(val)
    with pytest.raises(ValueError, match='unknown target'):
        NBA.leave_one_domain_out('BOS', nba_root)
    with pytest.raises(ValueError, match='not both'):
        NBA(nba_root, 'test', domains='CLE', target='GSW')


def write_table(path, rows, header=CLIP_HEADER):
    with gzip.open(path, 'wt') as f:
        f.write('\n'.join([header] + rows) + '\n')


def frame_rows(clip, frame, players=range(1, 11)):
    rows = [f'{clip},{frame},-1,10.0,10.0,BALL']
    rows += [f'{clip},{frame},{p},{p}.0,5.0,PLAYER' for p in players]
    return rows


CLIP = 'ATL_CLE_0021500191_1_393.99_391.59'


@pytest.mark.parametrize('rows,line,message', [
    (frame_rows(CLIP, 0) + frame_rows(CLIP, 12, range(1, 10)), 13,
     'frame 12 has 10 rows, expected 11'),
    (frame_rows('ATL_0021500191_1_393.99_391.59', 0), 2,
     'is not AWAY_HOME_GAMEID'),
    (frame_rows(CLIP, 0) + frame_rows(CLIP, 24), 13,
     'frame 24 where frame 12 was expected'),
    (frame_rows(CLIP, 0) + frame_rows(CLIP, 12, [2, 1] + list(range(3, 11))),
     14, 'keep their row order'),
    (frame_rows(CLIP, 0)[1:] + frame_rows(CLIP, 0)[:1], 2, 'must be the ball'),
    (frame_rows(CLIP, 0)[:3] + [f'{CLIP},0,3,x3,5.0,PLAYER'], 5,
     "x 'x3' is not a number"),
    (frame_rows(CLIP, 0)[:2] + [f'{CLIP},0,2,2.0,PLAYER'], 4,
     'expected 6 comma-separated fields'),
])
def test_bad_tables_name_file_and_line(tmp_path, rows, line, message):
    path = str(tmp_path / 'bad.csv.gz')
    write_table(path, rows)
    with pytest.raises(TrackFormatError, match=message) as info:
        read_socialvae_clips(path)
    assert (info.value.path, info.value.line) == (path, line)


def test_bad_header_and_switched_sides(tmp_path):
    path = str(tmp_path / 'bad.csv.gz')
    write_table(path, frame_rows(CLIP, 0), header='clip,frame,x,y')
    with pytest.raises(TrackFormatError, match='header') as info:
        read_socialvae_clips(path)
    assert info.value.line == 1
    other = 'ATL_CLE_0021500191_1_300.00_298.00'
    write_table(path, frame_rows(CLIP, 0) + frame_rows(
        other, 0, list(range(6, 11)) + list(range(1, 6))))
    with pytest.raises(TrackFormatError, match='player 6 is home here but '
                       'away') as info:
        check_sides(read_socialvae_clips(path))
    assert (info.value.path, info.value.line) == (path, 13)


def test_download_rebuilds_the_staged_tables(tmp_path, nba_root,
                                             monkeypatch):
    # A stand-in for SocialVAE's archive: the staged rebound_test clips as
    # the source .txt files, plus a clip of a home team that is not staged.
    archive = tmp_path / 'socialvae.zip'
    with gzip.open(osp.join(nba_root, 'socialvae_clips_5home/'
                            'rebound_test.csv.gz'), 'rt') as f:
        lines = f.read().splitlines()[1:]
    sources = defaultdict(list)
    for line in lines:
        clip, rest = line.split(',', 1)
        sources[clip].append(rest.replace(',', ' '))
    prefix = f'SocialVAE-{nba.SOCIALVAE_COMMIT}/data/nba'
    with zipfile.ZipFile(archive, 'w') as zf:
        for clip, rows in sources.items():
            zf.writestr(f'{prefix}/rebound/test/{clip}.txt',
                        '\r\n'.join(rows))
        zf.writestr(f'{prefix}/score/train/ATL_BOS_0021500389_3_314.96_'
                    f'312.36.txt', '0 -1 1.0 2.0 BALL\n')

    def fake_download(url, folder):
        assert url == nba.SOCIALVAE_ARCHIVE_URL
        return shutil.copy(archive, osp.join(folder, 'archive.zip'))

    monkeypatch.setattr(nba, 'download_url', fake_download)
    root = tmp_path / 'nba'
    with pytest.raises(TrackFormatError, match='sha256 mismatch'):
        NBA(str(root), 'test', domains='CLE')
    assert sha256_of(str(root / 'socialvae_clips_5home/rebound_test.csv.gz')
                     ) == CLIP_TABLE_SHA256[
                         'socialvae_clips_5home/rebound_test.csv.gz']
    with gzip.open(root / 'socialvae_clips_5home/score_train.csv.gz',
                   'rt') as f:
        assert f.read() == CLIP_HEADER + '\n'
    assert not (root / 'archive.zip').exists()


def test_led_arrays(nba_root, clips):
    root = osp.join(nba_root, 'led_visualization_excerpt')
    past = np.load(osp.join(root, 'past.npy'))
    assert past.shape == (20, 11, 10, 2)
    assert np.load(osp.join(root, 'future.npy')).shape == (20, 11, 20, 2)
    ds = NBAArrays(root, 'test', fmt='led')
    assert len(ds) == 20 and ds.domains == ['nba']
    scene = ds[0]
    assert scene['player'].x.shape == (10, 10, 4)
    assert scene['player'].y.shape == (10, 20, 2)
    assert scene['ball'].x.shape == (1, 10, 4) and scene.dt == 0.2
    meters = 94 / 28 * FEET_TO_METERS
    assert np.allclose(scene['ball'].x[0, :, :2] + scene.origin,
                       past[0, 10] * meters, atol=1e-4)
    # Index 10 is the ball: it moves fastest. At 0.2 s per step the speeds
    # match the SportVU clips' (0.12 s per step), which fixes the time step.
    step = np.linalg.norm(np.diff(past, axis=2), axis=-1) * meters
    assert np.median(step[:, 10]) > np.median(step[:, :10], axis=(0, 2)).max()
    sportvu = np.median(np.concatenate([
        np.linalg.norm(np.diff(c.tracks.xy.reshape(-1, 11, 2)[:, 1:], axis=0),
                       axis=-1).ravel()
        for c in clips['socialvae_clips_5home/score_test.csv.gz']])) / 0.12
    assert abs(np.median(step[:, :10]) / 0.2 / sportvu - 1) < 0.15


def test_groupnet_arrays(tmp_path):
    feet = np.random.default_rng(0).uniform(0, 50, (3, 15, 11, 2))
    np.save(tmp_path / 'train.npy', feet.astype(np.float32))
    ds = NBAArrays(str(tmp_path), 'train', fmt='groupnet')
    assert len(ds) == 3
    scene = ds[1]
    assert scene['player'].x.shape == (10, 5, 4) and scene.dt == 0.4
    assert scene['player'].agent_id.tolist() == list(range(10))
    assert scene['player'].team.tolist() == [0] * 5 + [1] * 5
    absolute = scene['player'].y[3] + scene.origin
    assert np.allclose(absolute, feet[1, 5:, 3] * FEET_TO_METERS, atol=1e-4)
    np.save(tmp_path / 'test.npy', feet[:, :14].astype(np.float32))
    with pytest.raises(TrackFormatError, match=r'expected \[N, 15, 11, 2\]'):
        NBAArrays(str(tmp_path), 'test', fmt='groupnet')
    with pytest.raises(FileNotFoundError, match='MediaBrain-SJTU/GroupNet'):
        NBAArrays(str(tmp_path), 'val', fmt='groupnet')
    with pytest.raises(ValueError, match='single domain'):
        NBAArrays.leave_one_domain_out('nba', str(tmp_path))


def test_truncated_table_names_file_and_line(tmp_path):
    path = tmp_path / 'cut.csv.gz'
    write_table(str(path), [r for k in range(200)
                            for r in frame_rows(CLIP, 12 * k)])
    path.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(TrackFormatError, match='truncated') as info:
        read_socialvae_clips(str(path))
    assert info.value.path == str(path) and info.value.line > 100


@pytest.mark.slow
def test_domain_tables_are_clips_by_home_team(nba_root, clips):
    tables = NBA.domain_tables(nba_root, dt=0.4)
    assert sorted({d for d, _ in tables}) == sorted(HOME_TEAMS)
    # One gap-free segment per clip, named by the clip.
    every = all_clips(clips)
    assert len(tables) == len(every)
    assert [t.source for _, t in tables] == [c.name for c in every]
    assert {t.dt for _, t in tables} == {0.4}


def test_arrays_domain_tables(nba_root):
    tables = NBAArrays.domain_tables(
        osp.join(nba_root, 'led_visualization_excerpt'), fmt='led')
    assert len(tables) == 20 and {d for d, _ in tables} == {'nba'}
    with pytest.raises(ValueError, match='fmt must be one of'):
        NBAArrays.domain_tables(nba_root, fmt='npz')
