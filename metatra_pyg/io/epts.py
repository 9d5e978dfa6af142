r"""FIFA EPTS tracking: a text file (``Sample_Game_3_tracking.txt``) laid out
by its XML metadata (``Sample_Game_3_metadata.xml``).

Each line is ``frame:`` then one ``;``-separated group of channels per
player slot, then ``:`` and the ball's channels, laid out by the metadata's
``DataFormatSpecification`` for that frame range (substitutions change which
player fills a slot). A player gets, as agent id, its 1-based position in
the metadata's ``<Players>``; the local team (``Score/@idLocalTeam``) is team
0. Coordinates are normalized to [0, 1] and scaled to the field size of the
metadata; a ``NaN`` position gives that agent no row at that frame.
"""
import math
import xml.etree.ElementTree as ET
from bisect import bisect_right
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.sports import BALL_ID, period_tables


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
    return period_tables(frame, period, np.array(agent, dtype=np.int64),
                         xy, np.array(line, dtype=np.int64),
                         1 / meta.frame_rate, tracking_path, meta.team)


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
