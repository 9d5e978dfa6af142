"""The tracks table: one row per agent and annotated frame.

Every reader turns its raw format into a :class:`Tracks` table, and everything
downstream (windowing, scene graphs, statistics) starts from it.
"""
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence

import numpy as np

from metatra_pyg.data.errors import TrackFormatError


@dataclass
class Tracks:
    r"""A table of agent positions, sorted by frame.

    Args:
        frame (np.ndarray): Frame number of each row, shape :obj:`[R]`.
        agent (np.ndarray): Agent id of each row, shape :obj:`[R]` (int64).
        xy (np.ndarray): Positions, shape :obj:`[R, 2]` (float64), in
            :obj:`unit`.
        dt (float): Seconds between two consecutive annotated frames.
        unit (str): Unit of :obj:`xy`, e.g. :obj:`"m"`, :obj:`"px"`.
        source (str): The file (or name) the rows came from.
        agent_type (Dict[int, str], optional): Node type of each agent id;
            agents missing from it get :obj:`default_type`.
        team (Dict[int, int], optional): Team of each agent id (e.g. home 0,
            away 1), used by team relations; missing agents get :obj:`-1`.
        line (np.ndarray, optional): Source line of each row, shape
            :obj:`[R]`, for error messages.
        default_type (str): Node type of agents not in :obj:`agent_type`.
        frame_seconds (float, optional): Seconds per unit of :obj:`frame`
            when the source says so (e.g. a track file's :obj:`source_dt`);
            :obj:`None` when consecutive frames are merely taken to be
            :obj:`dt` apart.
    """
    frame: np.ndarray
    agent: np.ndarray
    xy: np.ndarray
    dt: float
    unit: str
    source: str
    agent_type: Dict[int, str] = field(default_factory=dict)
    team: Dict[int, int] = field(default_factory=dict)
    line: Optional[np.ndarray] = None
    default_type: str = 'pedestrian'
    frame_seconds: Optional[float] = None

    def __post_init__(self) -> None:
        self.frame = np.asarray(self.frame, dtype=np.float64)
        self.agent = np.asarray(self.agent, dtype=np.int64)
        self.xy = np.asarray(self.xy, dtype=np.float64).reshape(-1, 2)
        if not (len(self.frame) == len(self.agent) == len(self.xy)):
            raise TrackFormatError(
                f'columns differ in length ({len(self.frame)} frames, '
                f'{len(self.agent)} agents, {len(self.xy)} positions)',
                self.source)
        if self.line is None:
            self.line = np.arange(1, len(self.frame) + 1)
        order = np.argsort(self.frame, kind='stable')
        if not np.all(order == np.arange(len(order))):
            self.frame, self.agent = self.frame[order], self.agent[order]
            self.xy, self.line = self.xy[order], self.line[order]

    def __len__(self) -> int:
        return len(self.frame)

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.source!r}, '
                f'rows={len(self)}, '
                f'agents={len(np.unique(self.agent))}, dt={self.dt}, '
                f'unit={self.unit!r})')

    def validate(self) -> 'Tracks':
        r"""Raises :class:`TrackFormatError` on a non-finite coordinate or a
        duplicate (frame, agent) row, naming the source line; returns
        :obj:`self`."""
        bad = ~np.isfinite(self.xy).all(axis=1) | ~np.isfinite(self.frame)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise TrackFormatError(
                f'non-finite value (frame {self.frame[i]}, agent '
                f'{self.agent[i]}, x {self.xy[i, 0]}, y {self.xy[i, 1]})',
                self.source, int(self.line[i]))
        key = np.stack([self.frame, self.agent.astype(np.float64)], axis=1)
        _, first, counts = np.unique(key, axis=0, return_index=True,
                                     return_counts=True)
        if (counts > 1).any():
            dup = key[first[counts > 1][0]]
            rows = np.flatnonzero((key == dup).all(axis=1))
            raise TrackFormatError(
                f'duplicate row for frame {dup[0]:g}, agent {int(dup[1])} '
                f'(also on line {int(self.line[rows[0]])})', self.source,
                int(self.line[rows[1]]))
        return self

    def type_of(self, agent_id: int) -> str:
        r"""The node type of :obj:`agent_id`."""
        return self.agent_type.get(int(agent_id), self.default_type)

    def team_of(self, agent_id: int) -> int:
        r"""The team of :obj:`agent_id` (:obj:`-1` if unknown)."""
        return self.team.get(int(agent_id), -1)

    def subset(self, rows: Sequence[int]) -> 'Tracks':
        r"""A table with only the given rows (same metadata)."""
        rows = np.asarray(rows)
        return Tracks(self.frame[rows], self.agent[rows], self.xy[rows],
                      self.dt, self.unit, self.source, self.agent_type,
                      self.team, self.line[rows], self.default_type,
                      self.frame_seconds)
