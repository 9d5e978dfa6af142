r"""The former home of the text readers, the resampling and the split rules,
kept as an import path for :mod:`metatra_pyg.datasets.track_files` until it
imports them from :mod:`metatra_pyg.io.text`,
:mod:`metatra_pyg.datasets.resample` and
:mod:`metatra_pyg.datasets.splits` directly."""
from metatra_pyg.datasets.resample import resample_tracks
from metatra_pyg.datasets.splits import (DomainTables, check_target,
                                         leave_one_out_tables, split_by_time)
from metatra_pyg.io.text import integer_ids, parse_table, read_lines


class LeaveOneDomainOut:
    r"""The split helpers of :mod:`metatra_pyg.datasets.splits` as static
    methods (the protocol's classmethods are on
    :class:`~metatra_pyg.datasets.TrajectoryDataset`)."""

    check_target = staticmethod(check_target)
    leave_one_out_tables = staticmethod(leave_one_out_tables)


__all__ = ['DomainTables', 'LeaveOneDomainOut', 'integer_ids', 'parse_table',
           'read_lines', 'resample_tracks', 'split_by_time']
