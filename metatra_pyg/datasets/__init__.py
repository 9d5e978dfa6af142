r"""Trajectory datasets as scene graphs."""
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.cache import default_cache_dir
from metatra_pyg.datasets.crowd_simulation import (DOMAINS, CrowdParams,
                                                   generate_domain)
from metatra_pyg.datasets.synthetic import SyntheticCrowds
from metatra_pyg.datasets.track_files import TrackFiles
from metatra_pyg.datasets.eth_ucy import ETHUCY
from metatra_pyg.datasets.sdd import SDD, SDDAllAgents
from metatra_pyg.datasets.nba import NBA, NBAArrays
from metatra_pyg.datasets.metrica import Metrica, MetricaExcerpt
from metatra_pyg.io import read_social_gan_txt, sha256_of, verify_checksums

__all__ = [
    'TrajectoryDataset', 'verify_checksums', 'sha256_of', 'default_cache_dir',
    'SyntheticCrowds', 'CrowdParams', 'DOMAINS', 'generate_domain',
    'TrackFiles', 'ETHUCY', 'read_social_gan_txt', 'SDD', 'SDDAllAgents',
    'NBA', 'NBAArrays', 'Metrica', 'MetricaExcerpt'
]
