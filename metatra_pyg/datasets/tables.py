r"""Tracks tables as the datasets read them from files: reading delimited
text, resampling to a protocol's time step, and splitting by time and by
domain.

* Reading: :func:`read_lines` (plain or gzip text, errors located at a
  line), :func:`parse_table` (named columns) and :func:`integer_ids`.
* Resampling: :func:`resample_tracks` interpolates a table onto a regular
  time grid, one table per gap-free segment, and never interpolates across
  a missing row (a gap, an absent agent, a ``NaN`` a reader dropped).
* Splitting: :func:`hold_out_by_time` keeps the first
  :obj:`1 - val_fraction` of a table's distinct frames for training and the
  rest for validation (rows are cut at the boundary, so no training window
  overlaps a validation window in time), :func:`split_by_time` applies it to
  a list of tables, and :class:`LeaveOneDomainOut` gives a dataset whose
  constructor takes :obj:`target` the leave-one-domain-out protocol.
"""
import gzip
import math
import os.path as osp
import zlib
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.datasets.base import TrajectoryDataset

#: :obj:`(domain, tracks)` pairs, as :meth:`TrajectoryDataset.read_tracks`
#: and :meth:`TrajectoryDataset.domain_tables` return them.
DomainTables = List[Tuple[str, Tracks]]

# Grid positions closer than this (in source steps) to a source frame are
# snapped onto it, so that e.g. 0.4 s / 0.04 s = 10.000000000000002 reads 10.
_SNAP = 1e-6


def read_lines(path: str) -> List[Tuple[int, str]]:
    r"""The non-blank lines of a text file, gzip-compressed when its name
    ends in :obj:`.gz`.

    Args:
        path (str): The file.

    Returns:
        List[Tuple[int, str]]: :obj:`(line number, text)` pairs (1-based,
        without the line break; CRLF and LF both work).

    Raises:
        TrackFormatError: If the file is missing, the gzip stream is truncated
            or corrupt, or a line is not UTF-8; the error names the line
            where reading stopped.
    """
    if osp.isdir(path):
        raise TrackFormatError('is a folder, not a file', path)
    if not osp.isfile(path):
        raise TrackFormatError('file is missing', path)
    opener = gzip.open if path.endswith('.gz') else open
    lines: List[Tuple[int, str]] = []
    number = 0
    try:
        with opener(path, 'rt', encoding='utf-8', newline=None) as f:
            for number, text in enumerate(f, start=1):
                text = text.rstrip('\n')
                if text.strip():
                    lines.append((number, text))
    except (EOFError, gzip.BadGzipFile, zlib.error) as e:
        raise TrackFormatError(f'gzip stream is truncated or corrupt ({e})',
                               path, number + 1) from e
    except UnicodeDecodeError as e:
        # Text mode decodes ahead of the line it returns: find the line.
        raise TrackFormatError(f'not UTF-8 text ({e.reason})', path,
                               _undecodable_line(path, opener)
                               or number + 1) from e
    return lines


def _undecodable_line(path: str, opener) -> Optional[int]:
    # The 1-based number of the first line of the file that is not UTF-8.
    try:
        with opener(path, 'rb') as f:
            data = f.read()
    except (OSError, EOFError, zlib.error):
        return None
    for number, line in enumerate(data.splitlines(), start=1):
        try:
            line.decode('utf-8')
        except UnicodeDecodeError:
            return number
    return None


def parse_table(lines: Sequence[Tuple[int, str]], path: str,
                columns: Sequence[Optional[str]],
                delimiter: Optional[str] = None,
                text_columns: Sequence[str] = ()
                ) -> Tuple[Dict[str, np.ndarray], np.ndarray]:
    r"""Splits lines into named columns.

    Args:
        lines (Sequence[Tuple[int, str]]): :obj:`(line number, text)` pairs,
            as :func:`read_lines` returns them.
        path (str): The file, for error messages.
        columns (Sequence[str or None]): The name of every field of a row, in
            order; :obj:`None` skips a field.
        delimiter (str, optional): Field separator; :obj:`None` splits on
            any run of whitespace.
        text_columns (Sequence[str]): Named columns kept as strings (with
            surrounding spaces and double quotes stripped); all other named
            columns must be numbers.

    Returns:
        Tuple[Dict[str, np.ndarray], np.ndarray]: Each named column, shape
        :obj:`[R]` (float64, or str for :obj:`text_columns`), and the line
        number of each row, shape :obj:`[R]`.

    Raises:
        TrackFormatError: On a row with the wrong number of fields or a
            field that is not a number, naming the line.
    """
    texts = [text for _, text in lines]
    line = np.array([number for number, _ in lines], dtype=np.int64)
    # Count the fields of every row first, then split all rows at once (one
    # flat list of strings, not a list per row, keeps this fast).
    counts = np.array([len(text.split(delimiter)) for text in texts],
                      dtype=np.int64)
    if (counts != len(columns)).any():
        i = int(np.flatnonzero(counts != len(columns))[0])
        raise TrackFormatError(
            f'expected {len(columns)} fields ('
            f'{", ".join(name or "-" for name in columns)}), got '
            f'{counts[i]}', path, int(line[i]))
    glue = ' ' if delimiter is None else delimiter
    tokens = glue.join(texts).split(delimiter)
    out: Dict[str, np.ndarray] = {}
    for k, name in enumerate(columns):
        if name is None:
            continue
        column = tokens[k::len(columns)]
        if name in text_columns:
            out[name] = np.array([t.strip().strip('"') for t in column],
                                 dtype=str)
            continue
        try:
            out[name] = np.array(column, dtype=np.float64)
        except ValueError:
            for number, token in zip(line, column):
                try:
                    float(token)
                except ValueError:
                    raise TrackFormatError(
                        f'{name} {token.strip()!r} is not a number', path,
                        int(number)) from None
    return out, line


def integer_ids(values: np.ndarray, what: str, path: str,
                line: np.ndarray) -> np.ndarray:
    r"""Integer-valued numbers as :obj:`int64`.

    Args:
        values (np.ndarray): Parsed ids, shape :obj:`[R]` (float64).
        what (str): Column name, for error messages.
        path (str): The file, for error messages.
        line (np.ndarray): Line number of each value, shape :obj:`[R]`.

    Returns:
        np.ndarray: The ids, shape :obj:`[R]` (int64).

    Raises:
        TrackFormatError: Naming the first line whose id is not a finite
            integer.
    """
    bad = ~np.isfinite(values) | (values != np.round(values))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TrackFormatError(f'{what} {values[i]:g} is not an integer',
                               path, int(line[i]))
    return values.astype(np.int64)


def hold_out_by_time(tracks: Tracks, val_fraction: float
                     ) -> Tuple[Tracks, Tracks]:
    r"""Splits a table at a frame: the first :obj:`1 - val_fraction` of its
    distinct frames (rounded up) for training, the rest for validation.

    Rows are cut at the boundary, so a window of either part never overlaps
    the other part in time; windows that would cross the boundary are lost.

    Args:
        tracks (Tracks): The table.
        val_fraction (float): Share of the distinct frames held out, in
            :obj:`(0, 1)`.

    Returns:
        Tuple[Tracks, Tracks]: The training and the validation rows.
    """
    if not 0 < val_fraction < 1:
        raise ValueError(f'val_fraction must be in (0, 1) (got '
                         f'{val_fraction})')
    frames = np.unique(tracks.frame)
    if len(frames) == 0:
        return tracks, tracks
    cut = min(math.ceil((1 - val_fraction) * len(frames)), len(frames) - 1)
    late = tracks.frame >= frames[cut]
    return (tracks.subset(np.flatnonzero(~late)),
            tracks.subset(np.flatnonzero(late)))


def split_by_time(tables: DomainTables, split: str,
                  val_fraction: float) -> DomainTables:
    r"""The training (:obj:`split="train"`) or validation
    (:obj:`split="val"`) part of every table, by :func:`hold_out_by_time`;
    empty parts are dropped."""
    if split not in ('train', 'val'):
        raise ValueError(f'split must be "train" or "val" (got {split!r})')
    part = int(split == 'val')
    out = []
    for domain, tracks in tables:
        held = hold_out_by_time(tracks, val_fraction)[part]
        if len(held):
            out.append((domain, held))
    return out


class LeaveOneDomainOut:
    r"""Mixin for datasets whose constructor takes :obj:`target`: with a
    target domain, :obj:`split="test"` is every window of that domain and
    :obj:`"train"`/:obj:`"val"` are the other domains split by
    :func:`hold_out_by_time` (see :meth:`leave_one_out_tables`)."""

    @classmethod
    def leave_one_domain_out(cls, target: str, root: str, **kwargs
                             ) -> Tuple[TrajectoryDataset, TrajectoryDataset,
                                        TrajectoryDataset]:
        r"""The leave-one-domain-out protocol.

        Args:
            target (str): The unseen domain.
            root (str): The dataset root.
            **kwargs: Further constructor options.

        Returns:
            Tuple: :obj:`(source_train, source_val, target_test)`.
        """
        return tuple(cls(root, split=split, target=target, **kwargs)
                     for split in ('train', 'val', 'test'))

    @classmethod
    def test_split(cls, target: Optional[str], root: str,
                   **kwargs) -> TrajectoryDataset:
        r"""The target test split of :meth:`leave_one_domain_out` alone
        (:obj:`target=None`: the test split of the dataset's standard
        protocol), without building or caching the source splits.

        Args:
            target (str, optional): The unseen domain.
            root (str): The dataset root.
            **kwargs: Further constructor options.
        """
        return cls(root, split='test', target=target, **kwargs)

    @staticmethod
    def check_target(target: Optional[str], domains: Sequence[str]) -> None:
        r"""Raises :class:`ValueError` unless :obj:`target` is :obj:`None` or
        one of :obj:`domains`."""
        if target is not None and target not in domains:
            raise ValueError(f'unknown target domain {target!r} (domains: '
                             f'{sorted(domains)})')

    @staticmethod
    def leave_one_out_tables(tables: DomainTables, target: str, split: str,
                             val_fraction: float) -> DomainTables:
        r"""The tables of :obj:`split` under the leave-one-domain-out
        protocol with unseen domain :obj:`target`."""
        if split == 'test':
            return [(d, t) for d, t in tables if d == target]
        return split_by_time([(d, t) for d, t in tables if d != target],
                             split, val_fraction)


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
