"""Metrica Sports tracking (soccer, the NBA -> soccer transfer target): the
CSV pair and the FIFA EPTS text + XML metadata formats.

**CSV pair** (``Sample_Game_{1,2}_RawTrackingData_{Home,Away}_Team.csv``):
three header lines (the team name per column, the jersey numbers, then
``Period,Frame,Time [s],Player<N>,,...,Ball,``), then one line per frame with
an x, y pair per player and for the ball. Player ``<N>`` gets agent id ``N``
(ids are unique across the two files); the ball (id ``-1``) is read from the
home file. ``Time [s]`` is ``Frame / 25``.

**FIFA EPTS** (``Sample_Game_3_tracking.txt`` + ``_metadata.xml``): each line
is ``frame:`` then one ``;``-separated group of channels per player slot, then
``:`` and the ball's channels, laid out by the metadata's
``DataFormatSpecification`` for that frame range (substitutions change which
player fills a slot). A player gets, as agent id, its 1-based position in the
metadata's ``<Players>``; the local team (``Score/@idLocalTeam``) is team 0.

Coordinates are normalized to [0, 1] from the top-left corner and are scaled
to the 105 x 68 m pitch (axes kept: x right, y down). A ``NaN`` position
means the player is not on the pitch (or the ball is not tracked): that agent
has **no row** at that frame, so a window keeps only agents present at all of
its frames. Tracks are split by period (and at frame gaps), resampled from
25 fps to :obj:`dt` (see
:func:`~metatra_pyg.datasets.tables.resample_tracks`), and windowed inside
each segment. The domain of a scene is its game; each game is split by time:
the first 70% / next 10% / last 20% of its frame range are train / val /
test.
"""
import math
import os.path as osp
import re
import xml.etree.ElementTree as ET
from bisect import bisect_right
from dataclasses import dataclass
from typing import (Callable, Dict, List, Optional, Sequence, Tuple, Union)

import numpy as np
from torch_geometric.data import download_url

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.datasets.sports import BALL_ID, SportsDataset
from metatra_pyg.datasets.tables import (DomainTables, integer_ids,
                                         parse_table, read_lines,
                                         resample_tracks)

#: Pitch size in meters (length x, width y), as Metrica states.
PITCH_SIZE = (105.0, 68.0)
#: Frames per second of Metrica's CSV tracking.
CSV_FRAME_RATE = 25.0
SAMPLE_DATA_COMMIT = 'e706dd506b360d69d9d123d5b8026e7294b13996'
SAMPLE_DATA_URL = ('https://raw.githubusercontent.com/metrica-sports/'
                   f'sample-data/{SAMPLE_DATA_COMMIT}/data')
#: The tracking files of each sample game, relative to the dataset root (the
#: repository's ``data/`` folder): the home and away CSV, or the EPTS
#: tracking text and its metadata.
GAMES = {
    f'Sample_Game_{k}': tuple(
        f'Sample_Game_{k}/Sample_Game_{k}_RawTrackingData_{side}_Team.csv'
        for side in ('Home', 'Away'))
    for k in (1, 2)
}
GAMES['Sample_Game_3'] = ('Sample_Game_3/Sample_Game_3_tracking.txt',
                          'Sample_Game_3/Sample_Game_3_metadata.xml')
#: sha256 of the game files known here. The tracking files themselves (4 MiB
#: and more) were not available to hash, so they are not verified.
GAME_FILE_SHA256 = {
    'Sample_Game_3/Sample_Game_3_metadata.xml':
    '009c7dcfcb66192014917ca1559c158f612353e390eafb85f8214b06a1c7dec1',
}
#: sha256 of the staged files that are not game files (event data and the
#: kloppy test excerpts of both tracking formats).
STAGED_SHA256 = {
    'sample_data/Sample_Game_1_RawEventsData.csv':
    '097dda6345e17390dca095331458fd00e47960c480c76f4356fd4edf2575ef05',
    'sample_data/Sample_Game_2_RawEventsData.csv':
    'edf31a18599265b77a8baf150f2ce6d89456fb0324b62ea7a391229657a619ba',
    'sample_data/Sample_Game_3_events.json.gz':
    'f28b1d1d8e696e82a3cdd4b5df8d3c9dae1c741868339d2eccb07142cac2637d',
    'sample_data/Sample_Game_3_metadata.xml':
    '009c7dcfcb66192014917ca1559c158f612353e390eafb85f8214b06a1c7dec1',
    'kloppy_test_excerpts/epts_metrica_metadata.xml':
    '3c55bf546dbabe960f566c5dbefd325b39da490997c3d88da64c557f445ccb2a',
    'kloppy_test_excerpts/epts_metrica_tracking.txt':
    'a0324b1ebe093a088bb441f64bc82430596d2225c2f08a0b42a89308c8152971',
    'kloppy_test_excerpts/metrica_away.csv':
    'e9aa012f0105b4b5b37f0da4c3c841f2c579c35bbcd3eb27ab0bef326dbcaae4',
    'kloppy_test_excerpts/metrica_home.csv':
    'fdfd699e4b7228e882fb8c365cedac4f45c40862c79180ceab3ecd0a05526fab',
}

_PLAYER_COLUMN = re.compile(r'Player(\d+)')
_CSV_INDEX_COLUMNS = ['Period', 'Frame', 'Time [s]']


def _tables(frame: np.ndarray, period: np.ndarray, agent: np.ndarray,
            xy: np.ndarray, line: np.ndarray, dt: float, source: str,
            team: Dict[int, int]) -> List[Tracks]:
    # One table per period; rows with a NaN coordinate are left out.
    present = ~np.isnan(xy).any(axis=1)
    out = []
    for p in np.unique(period):
        rows = present & (period == p)
        out.append(Tracks(frame[rows], agent[rows], xy[rows], dt, 'm', source,
                          agent_type={BALL_ID: 'ball'}, team=team,
                          line=line[rows], default_type='player'))
    return out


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
    return _tables(np.repeat(home.frame, num_agents),
                   np.repeat(home.period, num_agents),
                   np.tile(player, num_frames),
                   pos.reshape(-1, 2) * scale,
                   np.repeat(home.line, num_agents),
                   1 / CSV_FRAME_RATE, home_path, team)


@dataclass
class EPTSLayout:
    r"""The line layout of one frame range of an EPTS tracking file.

    Attributes:
        start (int): First frame.
        end (int): Last frame.
        separators (Tuple[str, str, str]): Between the frame, players and
            ball parts; between player slots; between a slot's channels.
        slots (List[Tuple[int, int, int, int]]): Per player slot: the agent
            id, the slot's number of channels, and the positions of its x and
            y channels.
        ball (Tuple[int, int, int]): The ball's number of channels and the
            positions of its x and y channels.
    """
    start: int
    end: int
    separators: Tuple[str, str, str]
    slots: List[Tuple[int, int, int, int]]
    ball: Tuple[int, int, int]


@dataclass
class EPTSMetadata:
    r"""What :func:`read_metrica_epts` takes from an EPTS metadata file.

    Attributes:
        frame_rate (float): Frames per second.
        pitch_size (Tuple[float, float]): Field width (x) and height (y), m.
        player_ids (List[str]): The ``<Player>`` ids; agent id ``k + 1`` is
            ``player_ids[k]``.
        team (Dict[int, int]): Team of each agent id (local 0, visiting 1).
        period_starts (List[int]): First frames of the halves given.
        layouts (List[EPTSLayout]): The line layouts, by start frame.
    """
    frame_rate: float
    pitch_size: Tuple[float, float]
    player_ids: List[str]
    team: Dict[int, int]
    period_starts: List[int]
    layouts: List[EPTSLayout]


def _xy_positions(refs: List[str], what: str, path: str) -> Tuple[int, int]:
    if refs.count('x') != 1 or refs.count('y') != 1:
        raise TrackFormatError(f'{what} must have one x and one y channel '
                               f'(got {refs})', path)
    return refs.index('x'), refs.index('y')


def read_epts_metadata(path: str) -> EPTSMetadata:
    r"""Parses a FIFA EPTS metadata XML file (see :class:`EPTSMetadata`);
    raises :class:`TrackFormatError` naming the file when it is not
    well-formed or lacks what the tracking lines need."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise TrackFormatError(f'not well-formed XML ({e})', path) from None

    def text(tag: str) -> str:
        node = root.find(f'.//{tag}')
        if node is None or not (node.text or '').strip():
            raise TrackFormatError(f'no <{tag}>', path)
        return node.text.strip()

    frame_rate = float(text('FrameRate'))
    pitch = (float(text('FieldSize/Width')), float(text('FieldSize/Height')))
    teams = [t.get('id') for t in root.iterfind('.//Teams/Team')]
    score = root.find('.//Score')
    if score is not None and score.get('idLocalTeam') in teams:
        teams = [score.get('idLocalTeam'), score.get('idVisitingTeam')]
    players = list(root.iterfind('.//Players/Player'))
    player_ids = [p.get('id') for p in players]
    team = {}
    for k, p in enumerate(players):
        if p.get('teamId') not in teams:
            raise TrackFormatError(f'player {p.get("id")} has an unknown '
                                   f'teamId {p.get("teamId")!r}', path)
        team[k + 1] = teams.index(p.get('teamId'))
    channels = {c.get('id'): (c.get('playerId'), c.get('channelId'))
                for c in root.iterfind('.//PlayerChannels/PlayerChannel')}
    starts = []
    for param in root.iterfind('.//ProviderGlobalParameters/'
                               'ProviderParameter'):
        value = (param.findtext('Value') or '').strip()
        if (param.findtext('Name') or '').endswith('half_start') and value:
            starts.append(int(value))
    layouts = [_layout(spec, channels, player_ids, path)
               for spec in root.iterfind('.//DataFormatSpecification')]
    if not layouts:
        raise TrackFormatError('no <DataFormatSpecification>', path)
    return EPTSMetadata(frame_rate, pitch, player_ids, team, sorted(starts),
                        sorted(layouts, key=lambda s: s.start))


def _layout(spec: ET.Element, channels: Dict[str, Tuple[str, str]],
            player_ids: List[str], path: str) -> EPTSLayout:
    parts = list(spec)
    if ([p.tag for p in parts] != ['StringRegister', 'SplitRegister',
                                   'SplitRegister']
            or parts[0].get('name') != 'frameCount'):
        raise TrackFormatError('a DataFormatSpecification must be frameCount, '
                               'then the players, then the ball', path)
    slots = []
    for slot in parts[1]:
        refs = [channels.get(r.get('playerChannelId'))
                for r in slot.iterfind('PlayerChannelRef')]
        owners = {r[0] for r in refs if r is not None}
        if None in refs or len(owners) != 1 or \
                next(iter(owners)) not in player_ids:
            raise TrackFormatError('a player slot must refer to channels of '
                                   'one known player', path)
        x, y = _xy_positions([r[1] for r in refs], 'a player slot', path)
        slots.append((player_ids.index(next(iter(owners))) + 1, len(refs),
                      x, y))
    ball_refs = [r.get('channelId')
                 for r in parts[2].iterfind('BallChannelRef')]
    x, y = _xy_positions(ball_refs, 'the ball', path)
    separators = (spec.get('separator'), parts[1].get('separator'),
                  parts[1][0].get('separator') if len(parts[1]) else ',')
    return EPTSLayout(int(spec.get('startFrame')), int(spec.get('endFrame')),
                      separators, slots, (len(ball_refs), x, y))


def read_metrica_epts(tracking_path: str,
                      metadata_path: str) -> List[Tracks]:
    r"""Reads one game in the FIFA EPTS format.

    Args:
        tracking_path (str): The tracking text file.
        metadata_path (str): Its metadata XML.

    Returns:
        List[Tracks]: One table per period (split at the metadata's
        ``*_half_start`` frames), in meters, :obj:`dt` one frame; agent ids
        and teams as in :class:`EPTSMetadata`, the ball :data:`BALL_ID`.

    Raises:
        TrackFormatError: Naming the file and line, on a frame outside every
            layout, a line with the wrong number of parts, players or
            channels, a bad number, or frames out of order.
    """
    meta = read_epts_metadata(metadata_path)
    starts = [s.start for s in meta.layouts]
    frame, agent, xy, line = [], [], [], []
    last = None
    with open(tracking_path) as f:
        for n, text in enumerate(f, start=1):
            text = text.strip()
            if not text:
                continue
            head = text.split(meta.layouts[0].separators[0], 1)[0]
            try:
                number = int(head)
            except ValueError:
                raise TrackFormatError(f'frame {head!r} is not a number',
                                       tracking_path, n) from None
            k = bisect_right(starts, number) - 1
            if k < 0 or number > meta.layouts[k].end:
                raise TrackFormatError(f'frame {number} is outside every '
                                       f'DataFormatSpecification',
                                       tracking_path, n)
            if last is not None and number <= last:
                raise TrackFormatError(f'frame {number} does not follow '
                                       f'frame {last}', tracking_path, n)
            last = number
            for a, x, y in _epts_line(text, meta.layouts[k], tracking_path,
                                      n):
                frame.append(number)
                agent.append(a)
                xy.append((x, y))
                line.append(n)
    frame = np.array(frame, dtype=np.int64)
    xy = np.array(xy, dtype=np.float64).reshape(-1, 2) * meta.pitch_size
    period = np.searchsorted(np.array(meta.period_starts), frame,
                             side='right')
    return _tables(frame, period, np.array(agent, dtype=np.int64), xy,
                   np.array(line, dtype=np.int64), 1 / meta.frame_rate,
                   tracking_path, meta.team)


def _epts_line(text: str, layout: EPTSLayout, path: str,
               line: int) -> List[Tuple[int, float, float]]:
    top, between_slots, in_slot = layout.separators
    parts = text.split(top)
    if len(parts) != 3:
        raise TrackFormatError(f'expected frame{top}players{top}ball, got '
                               f'{len(parts)} parts', path, line)
    slots = parts[1].split(between_slots)
    if len(slots) != len(layout.slots):
        raise TrackFormatError(f'expected {len(layout.slots)} players, got '
                               f'{len(slots)}', path, line)
    out = []
    groups = [(a, n, x, y, s) for (a, n, x, y), s in zip(layout.slots, slots)]
    groups.append((BALL_ID, *layout.ball, parts[2]))
    for agent, count, x, y, values in groups:
        values = values.split(in_slot)
        if len(values) != count:
            what = 'the ball' if agent == BALL_ID else f'player {agent}'
            raise TrackFormatError(f'expected {count} channels for {what}, '
                                   f'got {len(values)}', path, line)
        try:
            pos = (float(values[x]), float(values[y]))
        except ValueError:
            raise TrackFormatError(f'position {values[x]!r}, {values[y]!r} '
                                   f'is not a number', path, line) from None
        if any(math.isinf(v) for v in pos):
            raise TrackFormatError('position is infinite', path, line)
        out.append((agent, *pos))
    return out


class Metrica(SportsDataset):
    r"""Metrica Sports' sample games (anonymized soccer tracking) as scene
    graphs with the node and relation types of :class:`~metatra_pyg.datasets.
    nba.NBA` (``player``, ``ball``; ``teammate``, ``opponent``, ``ball``),
    resampled to the NBA protocol's :obj:`dt`.

    See the module docstring for the formats, the handling of ``NaN`` and the
    split by time.

    Args:
        root (str): The sample-data repository's ``data/`` folder (or a folder
            with the same layout, see :data:`GAMES`).
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"` (by time
            within each game).
        games (str or Sequence[str], optional): Games to keep (all three if
            :obj:`None`); the domain of a scene is its game. Not with
            :obj:`target`.
        target (str, optional): Held-out game: :obj:`"test"` is then all of
            it, :obj:`"train"` / :obj:`"val"` those parts of the other games
            (see :meth:`leave_one_domain_out`).
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        dt (float): Seconds per step after resampling.
        split_fractions (Sequence[float]): Fractions of each game's frame
            range in train, val and test.
        min_agents, processed_dir, transform, pre_transform, pre_filter,
        force_reload: As in :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    FOLDS = tuple(GAMES)

    def __init__(self, root: str, split: str = 'train',
                 games: Union[str, Sequence[str], None] = None,
                 target: Optional[str] = None, obs_len: int = 5,
                 pred_len: int = 10, dt: float = 0.4,
                 split_fractions: Sequence[float] = (0.7, 0.1, 0.2),
                 min_agents: int = 2, processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        super().__init__(root, split, games, target, obs_len, pred_len, dt,
                         split_fractions, min_agents, processed_dir,
                         transform, pre_transform, pre_filter, force_reload)

    @property
    def raw_file_names(self) -> List[str]:
        return [f for g in self.selected_domains for f in GAMES[g]]

    @property
    def checksums(self) -> Dict[str, str]:
        return {f: GAME_FILE_SHA256[f] for f in self.raw_file_names
                if f in GAME_FILE_SHA256}

    def download(self) -> None:
        for name in self.raw_file_names:
            download_url(f'{SAMPLE_DATA_URL}/{name}',
                         osp.join(self.raw_dir, osp.dirname(name)))

    @staticmethod
    def read_game(root: str, game: str) -> List[Tracks]:
        r"""The per-period tables of :obj:`game` under :obj:`root` (see
        :func:`read_metrica_csv` and :func:`read_metrica_epts`)."""
        first, second = (osp.join(osp.expanduser(root), f)
                         for f in GAMES[game])
        if first.endswith('.csv'):
            return read_metrica_csv(first, second)
        return read_metrica_epts(first, second)

    @classmethod
    def domain_tables(cls, root: str, dt: float = 0.4) -> DomainTables:
        r"""Every period of every game of :data:`GAMES` under :obj:`root`,
        resampled to :obj:`dt` (one table per gap-free segment), tagged by
        game."""
        return [(game, t) for game in GAMES
                for period in cls.read_game(root, game)
                for t in resample_tracks(period, dt)]

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        out = []
        for game in self.selected_domains:
            periods = [t for t in self.read_game(self.raw_dir, game)
                       if len(t)]
            if not periods:
                continue
            lo = min(t.frame[0] for t in periods)
            span = max(t.frame[-1] for t in periods) + 1 - lo
            bounds = (0.0, math.inf) if self.whole_domains else {
                'train': (0.0, self.cuts[0]), 'val': self.cuts,
                'test': (self.cuts[1], math.inf)}[self.split]
            a, b = (lo + c * span for c in bounds)
            for tracks in periods:
                rows = np.flatnonzero((tracks.frame >= a) &
                                      (tracks.frame < b))
                out += [(game, t) for t in resample_tracks(
                    tracks.subset(rows), self.dt)]
        return out
