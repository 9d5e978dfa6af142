r"""SocialVAE's NBA SportVU clips, as the four gzip CSV clip tables
``<scenario>_<split>.csv.gz`` (header ``clip,frame,agent_id,x,y,group``, one
row per source line of SocialVAE's ``data/nba/<scenario>/<split>/<clip>.txt``
files).

Facts the reader relies on (and checks):

* a clip is named ``AWAY_HOME_GAMEID_PERIOD_CLOCKSTART_CLOCKEND`` (game clock
  in seconds); its rows are contiguous, its frames start at 0 and step by 12;
* every frame has 11 rows: the ball (id ``-1``, group ``BALL``), then the 5
  home players, then the 5 away players, in the same order in every frame of
  the clip (``team``: home 0, away 1, ball ``-1``);
* x, y are feet on the 94 x 50 ft court (converted to meters, x 0.3048);
* one step is 0.12 s: the clock names drop by a median 0.12 s per 12-frame
  step (SocialVAE keeps every third 25 Hz SportVU moment).
"""
import gzip
import os
import os.path as osp
import re
import zipfile
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.sports import BALL_ID, FEET_TO_METERS, PLAYERS_PER_TEAM
from metatra_pyg.io.text import read_lines

#: Seconds per SocialVAE step, inferred from the clip clock names.
SOCIALVAE_DT = 0.12
#: Frame units between two SocialVAE steps.
SOCIALVAE_FRAME_STEP = 12
CLIP_HEADER = 'clip,frame,agent_id,x,y,group'
#: The clip tables, ``<scenario>_<split>``.
CLIP_TABLES = ('rebound_train', 'rebound_test', 'score_train', 'score_test')

_CLIP_NAME = re.compile(r'([A-Z]{3})_([A-Z]{3})_(\d{10})_(\d+)_'
                        r'(\d+(?:\.\d+)?)_(\d+(?:\.\d+)?)')
_ARCHIVE_CLIP = re.compile(r'[^/]+/data/nba/(rebound|score)/(train|test)/'
                           r'([^/]+)\.txt')
_ROWS_PER_FRAME = 1 + 2 * PLAYERS_PER_TEAM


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
                f'{_ROWS_PER_FRAME} (the ball, {PLAYERS_PER_TEAM} home and '
                f'{PLAYERS_PER_TEAM} away players)', path, int(lines[s]))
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
    team = {a: int(k >= PLAYERS_PER_TEAM) for k, a in enumerate(ids)}
    tracks = Tracks(frame, agent, xy * FEET_TO_METERS, SOCIALVAE_DT, 'm',
                    path, agent_type={BALL_ID: 'ball'}, team=team,
                    line=lines, default_type='player')
    return NBAClip(name, away, home, game_id, period, start, end, tracks)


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


def write_clip_tables(archive: str, folder: str,
                      home_teams: Sequence[str]) -> None:
    r"""Builds the four clip tables from SocialVAE's repository archive.

    Takes every ``data/nba/<scenario>/<split>/<clip>.txt`` of a home team in
    :obj:`home_teams`, sorted by clip name, and writes
    ``folder/<scenario>_<split>.csv.gz``: one row per non-blank source line,
    the clip name then its 5 whitespace-separated tokens verbatim (gzip
    level 9, no time stamp, so the bytes, and thus their sha256, are
    reproducible).

    Args:
        archive (str): The zip of SocialVAE's repository.
        folder (str): Where to write the tables.
        home_teams (Sequence[str]): The home teams to keep.
    """
    members: Dict[str, List[Tuple[str, str]]] = {t: [] for t in CLIP_TABLES}
    with zipfile.ZipFile(archive) as zf:
        for member in zf.namelist():
            match = _ARCHIVE_CLIP.fullmatch(member)
            if match is None:
                continue
            scenario, split, stem = match.groups()
            _, home, *_ = parse_clip_name(stem, f'{archive}:{member}')
            if home in home_teams:
                members[f'{scenario}_{split}'].append((stem, member))
        os.makedirs(folder, exist_ok=True)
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
            path = osp.join(folder, f'{table}.csv.gz')
            with open(path, 'wb') as raw, gzip.GzipFile(
                    filename=f'{table}.csv', mode='wb', fileobj=raw,
                    compresslevel=9, mtime=0) as f:
                f.write(('\n'.join(out) + '\n').encode())
