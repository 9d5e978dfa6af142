r"""The split rules of every dataset, in one place.

* Leave one domain out (:func:`protocol_domains`, :func:`check_target`,
  :func:`leave_one_out_tables`): with a :obj:`target` domain, :obj:`"test"`
  is every window of the target and :obj:`"train"` / :obj:`"val"` come from
  the other domains; the datasets' classmethod
  :meth:`~metatra_pyg.datasets.TrajectoryDataset.leave_one_domain_out`
  builds the three splits.
* Hold out by time: :func:`hold_out_by_time` keeps the first
  :obj:`1 - val_fraction` of a table's distinct frames for training and the
  rest for validation (rows are cut at the boundary, so no training window
  overlaps a validation window in time), :func:`split_by_time` applies it to
  a list of tables, and :func:`hold_out_by_frame_range` cuts a recording's
  frame range into train / val / test fractions (:func:`split_bounds`).
* Hold out by group: :func:`rank_split` assigns whole groups (e.g. games)
  to train / val / test by the sha256 rank of their id within each domain.
"""
import hashlib
import math
from collections import defaultdict
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from metatra_pyg.data import Tracks

#: The splits of every dataset.
SPLITS = ('train', 'val', 'test')

#: :obj:`(domain, tracks)` pairs, as :meth:`TrajectoryDataset.read_tracks`
#: and :meth:`TrajectoryDataset.domain_tables` return them.
DomainTables = List[Tuple[str, Tracks]]


def check_target(target: Optional[str], domains: Sequence[str]) -> None:
    r"""Raises :class:`ValueError` unless :obj:`target` is :obj:`None` or
    one of :obj:`domains`."""
    if target is not None and target not in domains:
        raise ValueError(f'unknown target domain {target!r} (domains: '
                         f'{sorted(domains)})')


def protocol_domains(domains: Sequence[str], target: Optional[str],
                     split: str) -> Tuple[str, ...]:
    r"""The domains :obj:`split` reads: all of :obj:`domains` without a
    target, the target alone for :obj:`"test"`, the others for
    :obj:`"train"` / :obj:`"val"` (in the order of :obj:`domains`)."""
    check_target(target, domains)
    if target is None:
        return tuple(domains)
    if split == 'test':
        return (target, )
    return tuple(d for d in domains if d != target)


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


def leave_one_out_tables(tables: DomainTables, target: str, split: str,
                         val_fraction: float) -> DomainTables:
    r"""The tables of :obj:`split` under the leave-one-domain-out protocol
    with unseen domain :obj:`target`: the target's tables for
    :obj:`"test"`, the other domains' tables cut by :func:`split_by_time`
    for :obj:`"train"` / :obj:`"val"`."""
    if split == 'test':
        return [(d, t) for d, t in tables if d == target]
    return split_by_time([(d, t) for d, t in tables if d != target],
                         split, val_fraction)


def split_bounds(fractions: Sequence[float]) -> Tuple[float, float]:
    r"""Checks :obj:`(train, val, test)` fractions and returns the two cut
    points :obj:`(train, train + val)` in :obj:`[0, 1]`."""
    fractions = tuple(float(f) for f in fractions)
    if (len(fractions) != 3 or min(fractions) < 0
            or not math.isclose(sum(fractions), 1.0)):
        raise ValueError(f'split_fractions must be three non-negative '
                         f'numbers summing to 1 (got {fractions})')
    return fractions[0], fractions[0] + fractions[1]


def hold_out_by_frame_range(tables: Sequence[Tracks],
                            split: Optional[str],
                            cuts: Tuple[float, float]) -> List[Tracks]:
    r"""The rows of :obj:`split` of one recording held as several tables
    (e.g. the periods of a game): the first :obj:`cuts[0]` of its frame
    range (from its first to its last frame) for :obj:`"train"`, up to
    :obj:`cuts[1]` for :obj:`"val"`, the rest for :obj:`"test"`;
    :obj:`split=None` keeps every row.

    Args:
        tables (Sequence[Tracks]): The non-empty tables of the recording.
        split (str, optional): The split, or :obj:`None` for all rows.
        cuts (Tuple[float, float]): See :func:`split_bounds`.

    Returns:
        List[Tracks]: The part of every table, in order.
    """
    lo = min(t.frame[0] for t in tables)
    span = max(t.frame[-1] for t in tables) + 1 - lo
    bounds = (0.0, math.inf) if split is None else {
        'train': (0.0, cuts[0]), 'val': cuts, 'test': (cuts[1], math.inf)
    }[split]
    a, b = (lo + c * span for c in bounds)
    return [t.subset(np.flatnonzero((t.frame >= a) & (t.frame < b)))
            for t in tables]


def rank_split(domain_of_group: Dict[str, str],
               cuts: Tuple[float, float]) -> Dict[str, str]:
    r"""Assigns every group (e.g. a game) to :obj:`"train"`, :obj:`"val"` or
    :obj:`"test"`, so that no group is on two sides.

    The groups of each domain are ranked by the sha256 of their id; the
    first :obj:`round(cuts[0] * n)` are train, those up to
    :obj:`round(cuts[1] * n)` val, the rest test (rounding half up).

    Args:
        domain_of_group (Dict[str, str]): The domain of each group id.
        cuts (Tuple[float, float]): See :func:`split_bounds`.

    Returns:
        Dict[str, str]: The split of each group id.
    """
    groups_of: Dict[str, List[str]] = defaultdict(list)
    for group, domain in domain_of_group.items():
        groups_of[domain].append(group)
    out = {}
    for groups in groups_of.values():
        groups.sort(key=lambda g: hashlib.sha256(g.encode()).hexdigest())
        n_train, n_train_val = (math.floor(c * len(groups) + 0.5)
                                for c in cuts)
        for rank, group in enumerate(groups):
            out[group] = ('train' if rank < n_train else
                          'val' if rank < n_train_val else 'test')
    return out
