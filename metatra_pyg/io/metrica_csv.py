r"""Metrica Sports' CSV tracking pair
(``Sample_Game_{1,2}_RawTrackingData_{Home,Away}_Team.csv``).

Three header lines (the team name per column, the jersey numbers, then
``Period,Frame,Time [s],Player<N>,,...,Ball,``), then one line per frame with
an x, y pair per player and for the ball. Player ``<N>`` gets agent id ``N``
(ids are unique across the two files); the ball (id ``-1``) is read from the
home file. ``Time [s]`` is ``Frame / 25``. Coordinates are normalized to
[0, 1] from the top-left corner and are scaled to the 105 x 68 m pitch (axes
kept: x right, y down); a ``NaN`` position (a player off the pitch, an
untracked ball) gives that agent no row at that frame.
"""
import re
from dataclasses import dataclass
from typing import List

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.sports import BALL_ID, period_tables
from metatra_pyg.io.text import integer_ids, parse_table, read_lines

#: Pitch size in meters (length x, width y), as Metrica states.
PITCH_SIZE = (105.0, 68.0)
#: Frames per second of Metrica's CSV tracking.
CSV_FRAME_RATE = 25.0

_PLAYER_COLUMN = re.compile(r'Player(\d+)')
_CSV_INDEX_COLUMNS = ['Period', 'Frame', 'Time [s]']


@dataclass
class _CSVTeam:
    line: np.ndarray  # [F], file line of each frame
    period: np.ndarray  # [F]
    frame: np.ndarray  # [F]
    player: List[int]  # [P]
    pos: np.ndarray  # [F, P, 2], normalized
    ball: np.ndarray  # [F, 2], normalized


def _read_csv_team(path: str, side: str) -> _CSVTeam:
    lines = read_lines(path)
    if len(lines) < 3:
        raise TrackFormatError(f'expected 3 header lines, got {len(lines)}',
                               path)
    (_, teams), _, (names_line, names) = [(n, text.split(','))
                                          for n, text in lines[:3]]
    if names[:3] != _CSV_INDEX_COLUMNS or len(names) % 2 == 0:
        raise TrackFormatError(f'third header line must start with '
                               f'{",".join(_CSV_INDEX_COLUMNS)} and hold an '
                               f'x, y column pair per agent', path,
                               names_line)
    player = []
    for c in range(3, len(names) - 2, 2):
        match = _PLAYER_COLUMN.fullmatch(names[c])
        if match is None or names[c + 1]:
            raise TrackFormatError(f'column {c + 1} must be Player<N> '
                                   f'followed by an empty column (got '
                                   f'{names[c]!r}, {names[c + 1]!r})', path,
                                   names_line)
        player.append(int(match.group(1)))
    if names[-2:] != ['Ball', '']:
        raise TrackFormatError(f'the last column pair must be Ball (got '
                               f'{names[-2:]})', path, names_line)
    if len(teams) < 4 or teams[3] != side:
        raise TrackFormatError(f'expected the {side} team file (the first '
                               f'header line names {teams[3:4]})', path,
                               lines[0][0])
    agents = [f'Player{p}' for p in player] + ['Ball']
    columns = ['period', 'frame', 'time'] + [f'{a} {axis}' for a in agents
                                             for axis in 'xy']
    cols, line = parse_table(lines[3:], path, columns, delimiter=',')
    period = integer_ids(cols['period'], 'Period', path, line)
    frame = integer_ids(cols['frame'], 'Frame', path, line)
    late = np.abs(cols['time'] - frame / CSV_FRAME_RATE) > 1e-3
    if late.any():
        i = int(np.flatnonzero(late)[0])
        raise TrackFormatError(f'Time [s] {cols["time"][i]} is not Frame / '
                               f'{CSV_FRAME_RATE:g} ({frame[i]})', path,
                               int(line[i]))
    back = np.flatnonzero(np.diff(frame) <= 0)
    if back.size:
        raise TrackFormatError(f'frame {frame[back[0] + 1]} does not follow '
                               f'frame {frame[back[0]]}', path,
                               int(line[back[0] + 1]))
    coords = np.stack([cols[c] for c in columns[3:]], axis=1)
    coords = coords.reshape(len(frame), len(agents), 2)
    return _CSVTeam(line, period, frame, player, coords[:, :-1],
                    coords[:, -1])


def read_metrica_csv(home_path: str, away_path: str) -> List[Tracks]:
    r"""Reads one game in Metrica's CSV format.

    Args:
        home_path (str): The home team file.
        away_path (str): The away team file (same frames, line by line).

    Returns:
        List[Tracks]: One table per period, in meters, :obj:`dt` 0.04 s,
        frames as in the files; :obj:`team` is 0 (home) / 1 (away), the ball
        has id :data:`BALL_ID`; :obj:`line` is the frame's home-file line.

    Raises:
        TrackFormatError: Naming the file and line, on a bad header, a row
            with the wrong column count, a bad number, a time that is not
            frame / 25, frames out of order, frames that differ between the
            files, or a player id in both files.
    """
    home = _read_csv_team(home_path, 'Home')
    away = _read_csv_team(away_path, 'Away')
    if len(home.frame) != len(away.frame) or (
            (home.frame != away.frame) | (home.period != away.period)).any():
        n = min(len(home.frame), len(away.frame))
        diff = np.flatnonzero((home.frame[:n] != away.frame[:n]) |
                              (home.period[:n] != away.period[:n]))
        i = int(diff[0]) if diff.size else n - 1
        raise TrackFormatError(f'frames differ from {home_path} from its '
                               f'line {home.line[min(i, len(home.line) - 1)]}'
                               f' on', away_path,
                               int(away.line[min(i, len(away.line) - 1)]))
    both = sorted(set(home.player) & set(away.player))
    if both:
        raise TrackFormatError(f'players {both} are also in {home_path}',
                               away_path, 3)
    player = np.array(home.player + away.player + [BALL_ID])
    pos = np.concatenate([home.pos, away.pos, home.ball[:, None]], axis=1)
    num_frames, num_agents = pos.shape[:2]
    scale = np.array(PITCH_SIZE)
    team = {**{p: 0 for p in home.player}, **{p: 1 for p in away.player}}
    return period_tables(np.repeat(home.frame, num_agents),
                         np.repeat(home.period, num_agents),
                         np.tile(player, num_frames),
                         pos.reshape(-1, 2) * scale,
                         np.repeat(home.line, num_agents),
                         1 / CSV_FRAME_RATE, home_path, team)
