r"""Trajectory datasets as scene graphs."""
from metatra_pyg.datasets.base import (TrajectoryDataset, verify_checksums,
                                       sha256_of, default_cache_dir)
from metatra_pyg.datasets.synthetic import (DOMAINS, CrowdParams,
                                            SyntheticCrowds, generate_domain)

__all__ = [
    'TrajectoryDataset', 'verify_checksums', 'sha256_of', 'default_cache_dir',
    'SyntheticCrowds', 'CrowdParams', 'DOMAINS', 'generate_domain'
]
