"""Team-sport tracking (basketball, soccer): what the sport datasets share.

* :data:`SPORTS_SCHEMA`: node types ``player`` and ``ball``; relations
  ``teammate`` and ``opponent`` (:class:`~metatra_pyg.data.TeamRelation`
  over every pair of players on the court or pitch) and ``ball`` (every
  player to the ball and the ball to every player, as two edge types).
* :func:`resample_segments`: linear interpolation of a tracks table onto a
  regular time grid, one table per gap-free segment, so that the windows of
  a dataset never span a gap, a clip boundary or a half-time break.
* :class:`SportsDataset`: the dataset base of the sports with domains (a
  home team, a game): domain selection and the leave-one-domain-out
  protocol.
"""
import math
from typing import Callable, List, Optional, Sequence, Tuple, Union

import numpy as np

from metatra_pyg.data import (NeighborRelation, SceneSchema, TeamRelation,
                              TrackFormatError, Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.track_files import LeaveOneDomainOut

#: Agent id of the ball in every sports tracks table.
BALL_ID = -1

#: Node and relation types of every sports scene.
SPORTS_SCHEMA = SceneSchema(
    node_types=('player', 'ball'),
    relations=(
        TeamRelation('teammate', same=True, pairs=[('player', 'player')]),
        TeamRelation('opponent', same=False, pairs=[('player', 'player')]),
        NeighborRelation(math.inf, 'ball',
                         pairs=[('player', 'ball'), ('ball', 'player')]),
    ))

# Grid positions closer than this (in source steps) to a source frame are
# snapped onto it, so that e.g. 0.4 s / 0.04 s = 10.000000000000002 reads 10.
_SNAP = 1e-6


def resample_segments(tracks: Tracks, dt: float,
                      frame_step: float = 1.0) -> List[Tracks]:
    r"""Resamples :obj:`tracks` to one row per agent every :obj:`dt` seconds.

    The table's frames are :obj:`frame_step` frame units (and
    :obj:`tracks.dt` seconds) apart. It is cut into segments at every larger
    gap; each segment gets the grid :obj:`f_0 + k * dt / tracks.dt *
    frame_step` (in the source's frame units, so :obj:`start_frame` of a
    scene still points into the source) up to its last frame. An agent's
    position at a grid time is the linear interpolation between the two
    source frames around it, and the agent is absent at that time unless it
    has a row at both (a grid time on a source frame needs only that row), so
    absences are never bridged.

    Args:
        tracks (Tracks): The table (it is validated first).
        dt (float): Seconds between two output steps.
        frame_step (float): Frame units between consecutive source frames.

    Returns:
        List[Tracks]: One table per segment, each with :obj:`dt` seconds per
        step; :obj:`line` of a row is the source line of the earlier of its
        two source rows.
    """
    if not dt > 0 or not frame_step > 0:
        raise ValueError(f'dt and frame_step must be positive (got {dt}, '
                         f'{frame_step})')
    tracks.validate()
    if len(tracks) == 0:
        return []
    frames = np.unique(tracks.frame)
    gaps = np.diff(frames) / frame_step
    off_grid = np.flatnonzero(np.abs(gaps - np.round(gaps)) > _SNAP)
    if off_grid.size:
        row = int(np.searchsorted(tracks.frame, frames[off_grid[0] + 1]))
        raise TrackFormatError(
            f'frame {frames[off_grid[0] + 1]:g} is not a multiple of '
            f'{frame_step:g} frames after frame {frames[off_grid[0]]:g}',
            tracks.source, int(tracks.line[row]))
    bounds = np.flatnonzero(np.round(gaps) > 1) + 1
    out = []
    for seg in np.split(frames, bounds):
        rows = np.flatnonzero((tracks.frame >= seg[0]) &
                              (tracks.frame <= seg[-1]))
        out.append(_resample_segment(tracks.subset(rows), dt, frame_step))
    return [t for t in out if len(t)]


def _resample_segment(tracks: Tracks, dt: float, frame_step: float) -> Tracks:
    first = tracks.frame[0]
    num_src = int(round((tracks.frame[-1] - first) / frame_step)) + 1
    agents, agent_idx = np.unique(tracks.agent, return_inverse=True)
    src_idx = np.round((tracks.frame - first) / frame_step).astype(np.int64)
    pos = np.full((len(agents), num_src, 2), np.nan)
    line = np.zeros((len(agents), num_src), dtype=np.int64)
    pos[agent_idx, src_idx] = tracks.xy
    line[agent_idx, src_idx] = tracks.line

    ratio = dt / tracks.dt
    num_out = int(math.floor((num_src - 1) / ratio + _SNAP)) + 1
    at = np.arange(num_out) * ratio
    lo = np.floor(at + _SNAP).astype(np.int64)
    w = at - lo
    w[np.abs(w) < _SNAP] = 0.0
    hi = np.minimum(lo + 1, num_src - 1)
    blend = pos[:, lo] * (1 - w)[None, :, None] + pos[:, hi] * w[None, :, None]
    out = np.where((w > 0)[None, :, None], blend, pos[:, lo])

    a, k = np.nonzero(np.isfinite(out).all(axis=-1))
    order = np.lexsort((a, k))
    a, k = a[order], k[order]
    return Tracks(first + at[k] * frame_step, agents[a], out[a, k], dt,
                  tracks.unit, tracks.source, tracks.agent_type, tracks.team,
                  line[a, lo[k]], tracks.default_type)


def split_bounds(fractions: Sequence[float]) -> Tuple[float, float]:
    r"""Checks :obj:`(train, val, test)` fractions and returns the two cut
    points :obj:`(train, train + val)` in :obj:`[0, 1]`."""
    fractions = tuple(float(f) for f in fractions)
    if (len(fractions) != 3 or min(fractions) < 0
            or not math.isclose(sum(fractions), 1.0)):
        raise ValueError(f'split_fractions must be three non-negative '
                         f'numbers summing to 1 (got {fractions})')
    return fractions[0], fractions[0] + fractions[1]


class SportsDataset(LeaveOneDomainOut, TrajectoryDataset):
    r"""Base of the sports datasets whose scenes come from named domains
    (home teams, games), each split into train / val / test (by game or by
    time, as the subclass documents).

    Without :obj:`target`, a split holds that part of every domain in
    :obj:`domains`. With :obj:`target` (the leave-one-domain-out protocol,
    see :meth:`leave_one_domain_out`), :obj:`"test"` holds *every* scene of
    the target domain and :obj:`"train"` / :obj:`"val"` those parts of the
    other domains. Raw files are read from :obj:`root` itself, in the
    source's own layout. Subclasses set :obj:`all_domains`.

    Args:
        root (str): Folder holding the source files.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        domains (str or Sequence[str], optional): The domains to keep (all of
            :obj:`all_domains` if :obj:`None`); not with :obj:`target`.
        target (str, optional): The held-out domain.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        dt (float): Seconds per step the tracks are resampled to.
        split_fractions (Sequence[float]): Train, val and test fractions.
        min_agents (int): Fewest agents of a kept window.
        processed_dir, transform, pre_transform, pre_filter, force_reload:
            As in :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    all_domains: Tuple[str, ...] = ()

    def __init__(self, root: str, split: str,
                 domains: Union[str, Sequence[str], None] = None,
                 target: Optional[str] = None, obs_len: int = 5,
                 pred_len: int = 10, dt: float = 0.4,
                 split_fractions: Sequence[float] = (0.7, 0.1, 0.2),
                 min_agents: int = 2, processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        self.check_target(target, self.all_domains)
        if target is not None and domains is not None:
            raise ValueError('give domains or target, not both')
        if isinstance(domains, str):
            domains = (domains, )
        domains = self.all_domains if domains is None else tuple(domains)
        unknown = sorted(set(domains) - set(self.all_domains))
        if unknown or not domains:
            raise ValueError(f'domains must be a non-empty subset of '
                             f'{self.all_domains} (got {domains})')
        if not dt > 0:
            raise ValueError(f'dt must be positive (got {dt})')
        self.target = target
        if target is None:
            self.selected_domains = tuple(sorted(set(domains)))
        elif split == 'test':
            self.selected_domains = (target, )
        else:
            self.selected_domains = tuple(
                sorted(set(self.all_domains) - {target}))
        self.dt = float(dt)
        self.split_fractions = tuple(float(f) for f in split_fractions)
        self.cuts = split_bounds(self.split_fractions)
        super().__init__(root, split, obs_len, pred_len, min_agents,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload)

    @property
    def whole_domains(self) -> bool:
        r"""Whether this split holds every scene of its domains (the target
        side of the leave-one-domain-out protocol)."""
        return self.target is not None and self.split == 'test'

    @property
    def raw_dir(self) -> str:
        return self.root

    @property
    def schema(self) -> SceneSchema:
        return SPORTS_SCHEMA

    @property
    def config(self) -> str:
        return (f'{super().config}-dt{self.dt}-{self.selected_domains}-'
                f'target{self.target}-{self.split_fractions}')
