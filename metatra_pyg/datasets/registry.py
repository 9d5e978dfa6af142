r"""Datasets by name, for the command line and the benchmarks."""
import importlib
import inspect
import os
import os.path as osp
from typing import Dict, List, Optional, Tuple, Type

from metatra_pyg.datasets.base import TrajectoryDataset

#: name -> (module, class, folder under the data root)
DATASETS: Dict[str, Tuple[str, str, str]] = {
    'eth_ucy': ('metatra_pyg.datasets.eth_ucy', 'ETHUCY', 'eth_ucy'),
    'synthetic': ('metatra_pyg.datasets.synthetic', 'SyntheticCrowds',
                  'synthetic'),
    'sdd': ('metatra_pyg.datasets.sdd', 'SDD', 'sdd'),
    'sdd_all': ('metatra_pyg.datasets.sdd', 'SDDAllAgents', 'sdd'),
    'nba': ('metatra_pyg.datasets.nba', 'NBA', 'nba'),
    'metrica': ('metatra_pyg.datasets.metrica', 'Metrica', 'metrica'),
    'files': ('metatra_pyg.datasets.track_files', 'TrackFiles', 'files'),
}


def dataset_class(name: str) -> Type[TrajectoryDataset]:
    r"""The dataset class registered as :obj:`name`."""
    if name not in DATASETS:
        raise ValueError(f'unknown dataset {name!r}; choose from '
                         f'{sorted(DATASETS)}')
    module, cls, _ = DATASETS[name]
    return getattr(importlib.import_module(module), cls)


def default_root(name: str) -> str:
    r""":obj:`$METATRA_DATA/<folder>` when set, else
    :obj:`datasets/<folder>` (the project's default data root)."""
    folder = DATASETS[name][2]
    base = os.environ.get('METATRA_DATA')
    return osp.join(base, folder) if base else osp.join('datasets', folder)


def folds(name: str, root: Optional[str] = None,
          options: Optional[Dict] = None) -> List[str]:
    r"""The target domains of the dataset's leave-one-domain-out protocol:
    the class's :obj:`FOLDS`, or, for datasets whose domains depend on the
    data (your own track files), the domains of
    :obj:`domain_tables(root, **options)`."""
    cls = dataset_class(name)
    if hasattr(cls, 'FOLDS'):
        return list(cls.FOLDS)
    if root is None:
        raise ValueError(f'the folds of {name!r} depend on its data; give '
                         f'its root')
    return sorted({d for d, _ in cls.domain_tables(root, **(options or {}))})


def accepted_options(name: str, options: Dict) -> Dict:
    r"""The entries of :obj:`options` (not :obj:`None`) that the dataset's
    constructor takes."""
    params = inspect.signature(dataset_class(name).__init__).parameters
    return {k: v for k, v in options.items()
            if v is not None and k in params}


def default_option(name: str, option: str):
    r"""The default of a constructor argument of the dataset, e.g. its
    :obj:`pred_len`."""
    params = inspect.signature(dataset_class(name).__init__).parameters
    return params[option].default
