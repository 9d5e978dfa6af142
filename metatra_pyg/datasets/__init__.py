r"""Trajectory datasets as scene graphs."""
from metatra_pyg.datasets.base import (TrajectoryDataset, verify_checksums,
                                       sha256_of, default_cache_dir)

__all__ = ['TrajectoryDataset', 'verify_checksums', 'sha256_of',
           'default_cache_dir']
