r"""Resampling a tracks table to a protocol's time step:
:func:`resample_tracks` interpolates a table onto a regular time grid, one
table per gap-free segment, and never interpolates across a missing row (a
gap, an absent agent, a ``NaN`` a reader dropped)."""
import math
from typing import List

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks

# Grid positions closer than this (in source steps) to a source frame are
# snapped onto it, so that e.g. 0.4 s / 0.04 s = 10.000000000000002 reads 10.
_SNAP = 1e-6


def resample_tracks(tracks: Tracks, dt: float,
                    frame_step: float = 1.0) -> List[Tracks]:
    r"""Resamples :obj:`tracks` to one row per agent every :obj:`dt` seconds,
    cutting it at gaps and never interpolating across a missing row.

    The table's frames are :obj:`frame_step` frame units (and
    :obj:`tracks.dt` seconds) apart. It is cut into segments at every larger
    gap between distinct frames; each segment gets the grid :obj:`f_0 + k *
    dt / tracks.dt * frame_step` from its first frame :obj:`f_0` up to its
    last frame (in the source's frame units, so :obj:`start_frame` of a
    scene still points into the source). An agent's position at a grid time
    is the linear interpolation between the two source frames around it, and
    the agent is absent at that time unless it has a row at both (a grid
    time on a source frame needs only that row): a missing row, e.g. a
    ``NaN`` position a reader left out, is never bridged. :obj:`dt` may be
    coarser or finer than :obj:`tracks.dt`.

    Args:
        tracks (Tracks): The table, :obj:`R` rows (it is validated first).
        dt (float): Seconds between two output steps.
        frame_step (float): Frame units between consecutive source frames.

    Returns:
        List[Tracks]: One table per gap-free segment (empty ones dropped),
        each with :obj:`dt` seconds per step; :obj:`line` of a row is the
        source line of the earlier of its two source rows.

    Raises:
        TrackFormatError: Naming the line of the first frame that is not a
            whole number of :obj:`frame_step` after the previous one.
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
    # Positions on a dense [agents, source steps, 2] grid (NaN where an agent
    # has no row), blended between the two source steps around each output
    # step; NaN propagates, so absences stay absent.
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
