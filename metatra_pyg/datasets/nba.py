"""NBA SportVU tracking: SocialVAE's clips by home team, and the GroupNet /
LED array forms.

**SocialVAE clips** (:class:`NBA`). Four gzip CSV tables
``socialvae_clips_5home/{rebound,score}_{train,test}.csv.gz`` with the header
``clip,frame,agent_id,x,y,group``, one row per source line of SocialVAE's
``data/nba/<scenario>/<split>/<clip>.txt`` files, for the clips whose home team
is CLE, GSW, SAS, OKC or NYK. Facts the reader relies on (each checked on the
staged files by ``tests/datasets/test_nba.py``):

* a clip is named ``AWAY_HOME_GAMEID_PERIOD_CLOCKSTART_CLOCKEND`` (game clock
  in seconds); its rows are contiguous, its frames start at 0 and step by 12;
* every frame has 11 rows: the ball (id ``-1``, group ``BALL``), then the 5
  home players, then the 5 away players, in the same order in every frame of
  the clip (``team``: home 0, away 1, ball ``-1``);
* x, y are feet on the 94 x 50 ft court (converted here to meters, x 0.3048);
* one step is 0.12 s: the clock names drop by a median 0.12 s per 12-frame
  step (SocialVAE keeps every third 25 Hz SportVU moment).

Each clip is resampled to :obj:`dt` by linear interpolation on the regular grid
``k * dt`` from its first frame (see
:func:`~metatra_pyg.datasets.tables.resample_tracks`), and cut into windows
of :obj:`obs_len + pred_len` steps inside the clip. The domain of a scene is
the home team. SocialVAE's own train/test folders split clips, not games, and
are ignored: the games of each home team are ranked by the sha256 of their
game id and the first 70% / next 10% / last 20% (rounded) go to train / val /
test, so no game is on two sides.

**Arrays** (:class:`NBAArrays`). GroupNet's ``train.npy`` / ``test.npy``,
shape ``[N, 15, 11, 2]`` (5 + 10 steps of 10 SportVU moments, 0.4 s; agents
0-4 and 5-9 are the two teams in SportVU's moment order, 10 the ball; feet,
which GroupNet's loader divides by 94/28 and calls meters), and LED's
``past.npy`` ``[N, 11, 10, 2]`` + ``future.npy`` ``[N, 11, 20, 2]`` (0.2 s,
already divided by 94/28). Both are converted to meters.
"""
import gzip
import hashlib
import math
import os
import os.path as osp
import re
import zipfile
from collections import defaultdict
from dataclasses import dataclass, replace
from typing import (Any, Callable, Dict, List, Optional, Sequence, Tuple,
                    Union)

import numpy as np
from torch_geometric.data import download_url

from metatra_pyg.data import SceneSchema, TrackFormatError, Tracks
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.sports import (BALL_ID, SPORTS_SCHEMA, SportsDataset,
                                         split_bounds)
from metatra_pyg.datasets.tables import (DomainTables, read_lines,
                                         resample_tracks)

FEET_TO_METERS = 0.3048
#: The five home teams whose clips are staged (the domains of :class:`NBA`).
HOME_TEAMS = ('CLE', 'GSW', 'SAS', 'OKC', 'NYK')
#: Seconds per SocialVAE step, inferred from the clip clock names.
SOCIALVAE_DT = 0.12
#: Frame units between two SocialVAE steps.
SOCIALVAE_FRAME_STEP = 12
SOCIALVAE_COMMIT = 'eb23cbae562bac2c2dcf0d81529e6ab2ac280962'
SOCIALVAE_ARCHIVE_URL = ('https://github.com/xupei0610/SocialVAE/archive/'
                         f'{SOCIALVAE_COMMIT}.zip')
CLIP_HEADER = 'clip,frame,agent_id,x,y,group'
#: sha256 of the clip tables, relative to the dataset root.
CLIP_TABLE_SHA256 = {
    'socialvae_clips_5home/rebound_train.csv.gz':
    '45d134aa2c53497a9c95b42ea0e5ab5d8c8ab318e1864196244308773058ae98',
    'socialvae_clips_5home/rebound_test.csv.gz':
    '1ab6e053e20c865a2f58f920bc5c56e029c73294408e397e4f26a94dfa2142e9',
    'socialvae_clips_5home/score_train.csv.gz':
    '945b5c69bb27b615a3b5de39e053deae97a3abee901d255167f67af9d2bba1b2',
    'socialvae_clips_5home/score_test.csv.gz':
    '616388eda8d71258f10e1235608d405d05b81ebbc6d29b877586935dbd9c646e',
}
#: sha256 of the staged files the datasets do not read (``games.json`` is
#: the game list used to check the clip names; the LED excerpt is a sample of
#: :class:`NBAArrays`' LED form).
STAGED_SHA256 = {
    'socialvae_clips_5home/games.json':
    '559a5e68aebde33d57a45bdfacfd16d382ef47d5578721c6c1948a015d3a8b88',
    'led_visualization_excerpt/past.npy':
    'ecb8486056dc381cd4aed140ed1f92bac2607d9102a58ea5c6f5ee1177926bb0',
    'led_visualization_excerpt/future.npy':
    'eb9bee7a6d2a6daca860ef981cd8dca8147fcadfd2a8ca5b09edc83bc6a8a607',
}

_CLIP_NAME = re.compile(r'([A-Z]{3})_([A-Z]{3})_(\d{10})_(\d+)_'
                        r'(\d+(?:\.\d+)?)_(\d+(?:\.\d+)?)')
_ARCHIVE_CLIP = re.compile(r'[^/]+/data/nba/(rebound|score)/(train|test)/'
                           r'([^/]+)\.txt')
_PLAYERS_PER_TEAM = 5
_ROWS_PER_FRAME = 1 + 2 * _PLAYERS_PER_TEAM


@dataclass
class NBAClip:
    r"""One SocialVAE clip.

    Attributes:
        name (str): The clip name, e.g. ``ATL_CLE_0021500191_1_393.99_391.59``.
        away (str): Away team.
        home (str): Home team.
        game_id (str): NBA game id.
        period (int): Quarter (5 and up are overtimes).
        clock_start (float): Game clock at the first frame, seconds.
        clock_end (float): Game clock at the last frame, seconds.
        tracks (Tracks): The rows, in meters, :obj:`dt` 0.12 s, frames
            0, 12, ...; :obj:`team` maps home players to 0, away to 1.
    """
    name: str
    away: str
    home: str
    game_id: str
    period: int
    clock_start: float
    clock_end: float
    tracks: Tracks

    @property
    def num_frames(self) -> int:
        return len(self.tracks) // _ROWS_PER_FRAME


def parse_clip_name(name: str, path: Optional[str] = None,
                    line: Optional[int] = None
                    ) -> Tuple[str, str, str, int, float, float]:
    r"""Splits a clip name into :obj:`(away, home, game_id, period,
    clock_start, clock_end)`; raises :class:`TrackFormatError` (at
    :obj:`path`, :obj:`line`) when it is not
    ``AWAY_HOME_GAMEID_PERIOD_CLOCKSTART_CLOCKEND``."""
    match = _CLIP_NAME.fullmatch(name)
    if match is None:
        raise TrackFormatError(
            f'clip name {name!r} is not AWAY_HOME_GAMEID_PERIOD_CLOCKSTART_'
            f'CLOCKEND (e.g. ATL_CLE_0021500191_1_393.99_391.59)', path, line)
    away, home, game_id, period, start, end = match.groups()
    return away, home, game_id, int(period), float(start), float(end)


def _numbers(values: Sequence[str], dtype: type, what: str, path: str,
             lines: np.ndarray) -> np.ndarray:
    # Fast path for the 720k rows of the tables; on failure, find the line.
    try:
        return np.fromiter(map(dtype, values), dtype, count=len(values))
    except ValueError:
        for value, line in zip(values, lines):
            try:
                dtype(value)
            except ValueError:
                raise TrackFormatError(f'{what} {value!r} is not a number',
                                       path, int(line)) from None
        raise


def read_socialvae_clips(path: str) -> List[NBAClip]:
    r"""Reads one clip table (``<scenario>_<split>.csv.gz``).

    Args:
        path (str): The gzip CSV file.

    Returns:
        List[NBAClip]: Its clips, in file order.

    Raises:
        TrackFormatError: Naming the file and line, on a truncated or
            corrupt gzip stream, a wrong header or field count, a bad number
            or clip name, a clip whose rows are split, a frame without
            exactly 11 rows (ball, 5 home, 5 away), a frame out of the 0, 12,
            24, ... sequence, or players that change order.
    """
    lines = read_lines(path)
    header = lines[0][1] if lines else ''
    if header != CLIP_HEADER:
        raise TrackFormatError(f'header must be {CLIP_HEADER!r} (got '
                               f'{header!r})', path,
                               lines[0][0] if lines else 1)
    rows = [text for _, text in lines[1:]]
    line = np.array([number for number, _ in lines[1:]], dtype=np.int64)
    commas = np.fromiter((r.count(',') for r in rows), np.int64, len(rows))
    bad = np.flatnonzero(commas != 5)
    if bad.size:
        raise TrackFormatError(f'expected 6 comma-separated fields '
                               f'({CLIP_HEADER}), got {commas[bad[0]] + 1}',
                               path, int(line[bad[0]]))
    if not rows:
        return []
    cells = ','.join(rows).split(',')
    clip, group = np.array(cells[0::6]), np.array(cells[5::6])
    frame = _numbers(cells[1::6], int, 'frame', path, line)
    agent = _numbers(cells[2::6], int, 'agent_id', path, line)
    xy = np.stack([_numbers(cells[3::6], float, 'x', path, line),
                   _numbers(cells[4::6], float, 'y', path, line)],
                  axis=1)

    starts = np.flatnonzero(np.r_[True, clip[1:] != clip[:-1]])
    ends = np.r_[starts[1:], len(clip)]
    seen: Dict[str, int] = {}
    clips = []
    for s, e in zip(starts, ends):
        name = str(clip[s])
        if name in seen:
            raise TrackFormatError(f'rows of clip {name} are not contiguous '
                                   f'(it also starts on line {seen[name]})',
                                   path, int(line[s]))
        seen[name] = int(line[s])
        clips.append(_clip(name, frame[s:e], agent[s:e], xy[s:e],
                           group[s:e], path, line[s:e]))
    return clips


def _clip(name: str, frame: np.ndarray, agent: np.ndarray, xy: np.ndarray,
          group: np.ndarray, path: str, lines: np.ndarray) -> NBAClip:
    first_line = int(lines[0])
    away, home, game_id, period, start, end = parse_clip_name(
        name, path, first_line)
    run_starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
    run_sizes = np.diff(np.r_[run_starts, len(frame)])
    for k, (s, size) in enumerate(zip(run_starts, run_sizes)):
        if frame[s] != k * SOCIALVAE_FRAME_STEP:
            raise TrackFormatError(
                f'clip {name}: frame {frame[s]} where frame '
                f'{k * SOCIALVAE_FRAME_STEP} was expected (frames start at 0 '
                f'and step by {SOCIALVAE_FRAME_STEP})', path, int(lines[s]))
        if size != _ROWS_PER_FRAME:
            raise TrackFormatError(
                f'clip {name}: frame {frame[s]} has {size} rows, expected '
                f'{_ROWS_PER_FRAME} (the ball, {_PLAYERS_PER_TEAM} home and '
                f'{_PLAYERS_PER_TEAM} away players)', path, int(lines[s]))
    agent2d = agent.reshape(-1, _ROWS_PER_FRAME)
    group2d = group.reshape(-1, _ROWS_PER_FRAME)
    lines2d = lines.reshape(-1, _ROWS_PER_FRAME)
    bad_ball = (agent2d[:, 0] != BALL_ID) | (group2d[:, 0] != 'BALL')
    if bad_ball.any():
        i = int(np.flatnonzero(bad_ball)[0])
        raise TrackFormatError(
            f'clip {name}: the first row of a frame must be the ball '
            f'(agent_id {BALL_ID}, group BALL), got agent_id {agent2d[i, 0]}, '
            f'group {group2d[i, 0]!r}', path, int(lines2d[i, 0]))
    bad_player = ((agent2d[:, 1:] == BALL_ID) |
                  (group2d[:, 1:] != 'PLAYER'))
    if bad_player.any():
        i, j = (int(v) for v in np.argwhere(bad_player)[0])
        raise TrackFormatError(
            f'clip {name}: rows 2-{_ROWS_PER_FRAME} of a frame must be '
            f'players (group PLAYER), got agent_id {agent2d[i, j + 1]}, group '
            f'{group2d[i, j + 1]!r}', path, int(lines2d[i, j + 1]))
    players = agent2d[:, 1:]
    moved = players != players[0]
    if moved.any():
        i, j = (int(v) for v in np.argwhere(moved)[0])
        raise TrackFormatError(
            f'clip {name}: player {players[i, j]} where the first frame has '
            f'player {players[0, j]} (players must keep their row order: 5 '
            f'home, then 5 away)', path, int(lines2d[i, j + 1]))
    if len(set(players[0].tolist())) != len(players[0]):
        raise TrackFormatError(f'clip {name}: a player appears twice in a '
                               f'frame', path, first_line)
    ids = players[0].tolist()
    team = {a: int(k >= _PLAYERS_PER_TEAM) for k, a in enumerate(ids)}
    tracks = Tracks(frame, agent, xy * FEET_TO_METERS, SOCIALVAE_DT, 'm',
                    path, agent_type={BALL_ID: 'ball'}, team=team,
                    line=lines, default_type='player')
    return NBAClip(name, away, home, game_id, period, start, end, tracks)


def clip_tables(clip: NBAClip, dt: float) -> List[Tracks]:
    r"""The clip resampled to :obj:`dt` (see
    :func:`~metatra_pyg.datasets.tables.resample_tracks`), one table per
    gap-free segment, each with :obj:`source` the clip name."""
    return [replace(t, source=clip.name) for t in resample_tracks(
        clip.tracks, dt, SOCIALVAE_FRAME_STEP)]


def check_sides(clips: Sequence[NBAClip]) -> None:
    r"""Raises :class:`TrackFormatError` if a player is on the home side in
    one clip and on the away side in another clip of the same game."""
    side_of: Dict[Tuple[str, int], Tuple[int, str]] = {}
    for clip in clips:
        for player, side in clip.tracks.team.items():
            key = (clip.game_id, player)
            other = side_of.setdefault(key, (side, clip.name))
            if other[0] != side:
                raise TrackFormatError(
                    f'clip {clip.name}: player {player} is '
                    f'{"away" if side else "home"} here but '
                    f'{"away" if other[0] else "home"} in clip {other[1]} of '
                    f'the same game', clip.tracks.source,
                    int(clip.tracks.line[0]))


def split_games(home_of_game: Dict[str, str],
                cuts: Tuple[float, float]) -> Dict[str, str]:
    r"""Assigns every game to :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.

    The games of each home team are ranked by the sha256 of their id; the
    first :obj:`round(cuts[0] * n)` are train, those up to
    :obj:`round(cuts[1] * n)` val, the rest test (rounding half up).

    Args:
        home_of_game (Dict[str, str]): The home team of each game id.
        cuts (Tuple[float, float]): See
            :func:`~metatra_pyg.datasets.sports.split_bounds`.

    Returns:
        Dict[str, str]: The split of each game id.
    """
    games_of: Dict[str, List[str]] = defaultdict(list)
    for game, home in home_of_game.items():
        games_of[home].append(game)
    out = {}
    for games in games_of.values():
        games.sort(key=lambda g: hashlib.sha256(g.encode()).hexdigest())
        n_train, n_train_val = (math.floor(c * len(games) + 0.5)
                                for c in cuts)
        for rank, game in enumerate(games):
            out[game] = ('train' if rank < n_train else
                         'val' if rank < n_train_val else 'test')
    return out


def write_clip_tables(archive: str, folder: str) -> None:
    r"""Builds the four clip tables from SocialVAE's repository archive.

    Takes every ``data/nba/<scenario>/<split>/<clip>.txt`` of a home team in
    :data:`HOME_TEAMS`, sorted by clip name, and writes
    ``folder/socialvae_clips_5home/<scenario>_<split>.csv.gz``: one row per
    non-blank source line, the clip name then its 5 whitespace-separated
    tokens verbatim (gzip level 9, no time stamp, so the bytes, and thus
    :data:`CLIP_TABLE_SHA256`, are reproducible).

    Args:
        archive (str): The zip of the repository at :data:`SOCIALVAE_COMMIT`.
        folder (str): The dataset root.
    """
    members: Dict[str, List[Tuple[str, str]]] = {
        osp.basename(name)[:-len('.csv.gz')]: []
        for name in CLIP_TABLE_SHA256}
    with zipfile.ZipFile(archive) as zf:
        for member in zf.namelist():
            match = _ARCHIVE_CLIP.fullmatch(member)
            if match is None:
                continue
            scenario, split, stem = match.groups()
            _, home, *_ = parse_clip_name(stem, f'{archive}:{member}')
            if home in HOME_TEAMS:
                members[f'{scenario}_{split}'].append((stem, member))
        os.makedirs(osp.join(folder, 'socialvae_clips_5home'), exist_ok=True)
        for table, clips in members.items():
            out = [CLIP_HEADER]
            for stem, member in sorted(clips):
                text = zf.read(member).decode()
                for i, line in enumerate(text.splitlines()):
                    tokens = line.split()
                    if not tokens:
                        continue
                    if len(tokens) != 5:
                        raise TrackFormatError(
                            f'expected 5 tokens (frame agent_id x y group), '
                            f'got {len(tokens)}', f'{archive}:{member}',
                            i + 1)
                    out.append(','.join([stem] + tokens))
            path = osp.join(folder, 'socialvae_clips_5home',
                            f'{table}.csv.gz')
            with open(path, 'wb') as raw, gzip.GzipFile(
                    filename=f'{table}.csv', mode='wb', fileobj=raw,
                    compresslevel=9, mtime=0) as f:
                f.write(('\n'.join(out) + '\n').encode())


class NBA(SportsDataset):
    r"""NBA SportVU clips of SocialVAE (2015-16 season) for the home-team
    domains CLE, GSW, SAS, OKC and NYK, as scene graphs (node types
    ``player``, ``ball``; relations ``teammate``, ``opponent``, ``ball``).

    See the module docstring for the format, the resampling and the split by
    game; at the default 5 + 10 steps of 0.4 s a window spans 5.6 s, which
    only ``score`` clips reach (``rebound`` clips last 2.3-5.3 s).

    Args:
        root (str): Folder holding ``socialvae_clips_5home/`` (e.g.
            ``$METATRA_DATA/nba``).
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        home_team (str or Sequence[str], optional): Home teams to keep (all
            five if :obj:`None`); not with :obj:`target`.
        target (str, optional): Held-out home team: :obj:`"test"` is then
            every clip of it, :obj:`"train"` / :obj:`"val"` the games of the
            other four (see :meth:`leave_one_domain_out`).
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        dt (float): Seconds per step after resampling.
        split_fractions (Sequence[float]): Fractions of each home team's
            games in train, val and test.
        min_agents, processed_dir, transform, pre_transform, pre_filter,
        force_reload: As in :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    FOLDS = HOME_TEAMS
    #: The protocol without :obj:`target`: the split by game.
    standard_protocol = 'games'

    def __init__(self, root: str, split: str = 'train',
                 home_team: Union[str, Sequence[str], None] = None,
                 target: Optional[str] = None, obs_len: int = 5,
                 pred_len: int = 10, dt: float = 0.4,
                 split_fractions: Sequence[float] = (0.7, 0.1, 0.2),
                 min_agents: int = 2, processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        super().__init__(root, split, home_team, target, obs_len, pred_len,
                         dt, split_fractions, min_agents, processed_dir,
                         transform, pre_transform, pre_filter, force_reload)

    @property
    def raw_file_names(self) -> List[str]:
        return list(CLIP_TABLE_SHA256)

    @property
    def checksums(self) -> Dict[str, str]:
        return CLIP_TABLE_SHA256

    def download(self) -> None:
        archive = download_url(SOCIALVAE_ARCHIVE_URL, self.raw_dir)
        write_clip_tables(archive, self.raw_dir)
        os.remove(archive)

    @staticmethod
    def read_clips(root: str) -> List[NBAClip]:
        r"""Every clip of the four tables under :obj:`root` (all teams, all
        splits), after :func:`check_sides`."""
        clips = [c for name in CLIP_TABLE_SHA256 for c in
                 read_socialvae_clips(osp.join(osp.expanduser(root), name))]
        check_sides(clips)
        return clips

    @classmethod
    def domain_tables(cls, root: str, dt: float = 0.4) -> DomainTables:
        r"""Every clip of the four tables, resampled to :obj:`dt` (one table
        per gap-free segment), tagged by home team."""
        return [(clip.home, tracks) for clip in cls.read_clips(root)
                for tracks in clip_tables(clip, dt)]

    @classmethod
    def split_tables(cls, root: str, split: str, dt: float = 0.4,
                     split_fractions: Sequence[float] = (0.7, 0.1, 0.2)
                     ) -> DomainTables:
        r"""The clips of the games in :obj:`split` of the split by game (the
        standard protocol, :obj:`target=None`), resampled to :obj:`dt`,
        tagged by home team; nothing is processed or cached."""
        return cls._tables(cls.read_clips(root), split, HOME_TEAMS, False,
                           split_bounds(split_fractions), dt)

    @staticmethod
    def _tables(clips: Sequence[NBAClip], split: str,
                domains: Sequence[str], whole_domains: bool,
                cuts: Tuple[float, float], dt: float) -> DomainTables:
        # The clips of the home teams in domains, all of them or those of
        # the games of split, resampled to dt.
        split_of = split_games({c.game_id: c.home for c in clips}, cuts)
        out = []
        for clip in clips:
            if clip.home not in domains or not (
                    whole_domains or split_of[clip.game_id] == split):
                continue
            out += [(clip.home, t) for t in clip_tables(clip, dt)]
        return out

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        return self._tables(self.read_clips(self.raw_dir), self.split,
                            self.selected_domains, self.whole_domains,
                            self.cuts, self.dt)


@dataclass(frozen=True)
class ArrayFormat:
    r"""How an NBA array form stores its scenes.

    Attributes:
        obs_len (int): Observed steps of a scene.
        pred_len (int): Predicted steps.
        dt (float): Seconds per step.
        to_meters (float): Factor from the stored unit to meters.
        files (Tuple[str, ...]): File names; ``{split}`` is filled in.
        where (str): Where users obtain the files.
    """
    obs_len: int
    pred_len: int
    dt: float
    to_meters: float
    files: Tuple[str, ...]
    where: str


ARRAY_FORMATS = {
    'groupnet': ArrayFormat(
        5, 10, 0.4, FEET_TO_METERS, ('{split}.npy', ),
        "GroupNet's datasets/nba/train.npy and test.npy "
        "(github.com/MediaBrain-SJTU/GroupNet; its datasets/nba/"
        "generate_dataset.py builds them from the SportVU game logs of "
        "github.com/linouk23/NBA-Player-Movements)"),
    'led': ArrayFormat(
        10, 20, 0.2, 94 / 28 * FEET_TO_METERS, ('past.npy', 'future.npy'),
        "LED's past/future tensors (github.com/MediaBrain-SJTU/LED: the "
        "past_traj/future_traj its NBA loader yields, e.g. visualization/"
        "data/past.pt and future.pt), saved with numpy.save"),
}


def _load_array(path: str, shape: Tuple[Optional[int], ...]) -> np.ndarray:
    arr = np.load(path)
    if arr.ndim != len(shape) or any(
            s is not None and a != s for a, s in zip(arr.shape, shape)):
        want = ', '.join('N' if s is None else str(s) for s in shape)
        raise TrackFormatError(f'array of shape {list(arr.shape)}, expected '
                               f'[{want}]', path)
    return arr.astype(np.float64)


def read_nba_arrays(paths: Sequence[str], fmt: str) -> List[Tracks]:
    r"""Reads GroupNet's or LED's arrays into one tracks table per scene.

    Args:
        paths (Sequence[str]): GroupNet: the :obj:`[N, 15, 11, 2]` array;
            LED: the :obj:`[N, 11, 10, 2]` past and :obj:`[N, 11, 20, 2]`
            future arrays.
        fmt (str): :obj:`"groupnet"` or :obj:`"led"`.

    Returns:
        List[Tracks]: Per scene, 11 agents (players 0-9, team 0 for 0-4 and 1
        for 5-9, and the ball as id :data:`BALL_ID`) at frames
        :obj:`0 .. T-1`, in meters; :obj:`line` is the 1-based scene index.
    """
    spec = ARRAY_FORMATS[fmt]
    steps = spec.obs_len + spec.pred_len
    if fmt == 'groupnet':
        pos = _load_array(paths[0], (None, steps, 11, 2)).transpose(0, 2, 1, 3)
    else:
        past = _load_array(paths[0], (None, 11, spec.obs_len, 2))
        future = _load_array(paths[1], (None, 11, spec.pred_len, 2))
        if len(past) != len(future):
            raise TrackFormatError(f'{len(past)} past scenes but '
                                   f'{len(future)} future scenes in '
                                   f'{paths[1]}', paths[0])
        pos = np.concatenate([past, future], axis=2)
    agent = np.r_[np.arange(10), BALL_ID]
    team = {a: int(a >= _PLAYERS_PER_TEAM) for a in range(10)}
    frame = np.tile(np.arange(steps), 11)
    agents = np.repeat(agent, steps)
    return [Tracks(frame, agents, scene.reshape(-1, 2) * spec.to_meters,
                   spec.dt, 'm', paths[0], agent_type={BALL_ID: 'ball'},
                   team=team, line=np.full(len(frame), i + 1),
                   default_type='player') for i, scene in enumerate(pos)]


class NBAArrays(TrajectoryDataset):
    r"""NBA scenes that users bring as GroupNet or LED arrays, as the same
    scene graphs as :class:`NBA` (one scene per array entry, at the format's
    own steps: GroupNet 5 + 10 at 0.4 s, LED 10 + 20 at 0.2 s).

    The files hold no game or team identities, so every scene has the domain
    :obj:`"nba"`; ``team`` splits agents 0-4 / 5-9 as the arrays order them.

    Args:
        root (str): Folder holding the files: GroupNet ``{split}.npy``; LED
            ``past.npy`` and ``future.npy`` (one split per folder, named by
            :obj:`split`).
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        fmt (str): :obj:`"groupnet"` or :obj:`"led"`.
        min_agents, processed_dir, transform, pre_transform, pre_filter,
        force_reload: As in :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    raw_folder = None  # the files lie in root itself
    domain = 'nba'

    def __init__(self, root: str, split: str = 'test', fmt: str = 'groupnet',
                 min_agents: int = 2, processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        if fmt not in ARRAY_FORMATS:
            raise ValueError(f'fmt must be one of {sorted(ARRAY_FORMATS)} '
                             f'(got {fmt!r})')
        self.fmt = fmt
        spec = ARRAY_FORMATS[fmt]
        super().__init__(root, split, spec.obs_len, spec.pred_len, min_agents,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload)

    @property
    def raw_file_names(self) -> List[str]:
        return [f.format(split=self.split)
                for f in ARRAY_FORMATS[self.fmt].files]

    @property
    def checksums(self) -> Dict[str, str]:
        # Users' own files: no published checksums; shapes are checked.
        return {}

    @property
    def schema(self) -> SceneSchema:
        return SPORTS_SCHEMA

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'fmt': self.fmt}

    def download(self) -> None:
        raise FileNotFoundError(
            f'{", ".join(self.raw_paths)} not found. These arrays are not '
            f'downloadable here: obtain {ARRAY_FORMATS[self.fmt].where} and '
            f'put them at those paths.')

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        return [(self.domain, t)
                for t in read_nba_arrays(self.raw_paths, self.fmt)]

    @classmethod
    def domain_tables(cls, root: str, split: str = 'test',
                      fmt: str = 'groupnet') -> DomainTables:
        r"""Every scene of the :obj:`split` arrays under :obj:`root`, all in
        the domain :obj:`"nba"`."""
        if fmt not in ARRAY_FORMATS:
            raise ValueError(f'fmt must be one of {sorted(ARRAY_FORMATS)} '
                             f'(got {fmt!r})')
        paths = [osp.join(osp.expanduser(root), f.format(split=split))
                 for f in ARRAY_FORMATS[fmt].files]
        return [(cls.domain, t) for t in read_nba_arrays(paths, fmt)]

    @classmethod
    def leave_one_domain_out(cls, target: str, root: str, **kwargs):
        r"""Not available: the arrays have a single domain (no team or game
        identities); use :meth:`NBA.leave_one_domain_out`. Always raises
        :class:`ValueError`."""
        raise ValueError(f'{cls.__name__} has the single domain '
                         f'{cls.domain!r} (the arrays carry no team or game '
                         f'identities); use NBA.leave_one_domain_out for '
                         f'home-team domains')

    @classmethod
    def test_split(cls, target: str, root: str, **kwargs):
        r"""Not available, as :meth:`leave_one_domain_out`; the test arrays
        are :obj:`NBAArrays(root, "test", ...)`. Always raises
        :class:`ValueError`."""
        cls.leave_one_domain_out(target, root, **kwargs)
