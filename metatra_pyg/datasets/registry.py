r"""Datasets by name, for the command line and the benchmarks, and their
evaluation protocols.

Every dataset has the leave-one-domain-out protocol :data:`LEAVE_ONE_OUT`
(:obj:`"loo"`; a fold is the held-out domain, the :obj:`target` of the
constructor). Some also have a *standard* protocol with fixed splits, the
dataset class's :obj:`standard_protocol` (its constructor without
:obj:`target`): :obj:`"trajnet"` for :obj:`sdd`, :obj:`"videos"` for
:obj:`sdd_all`, :obj:`"games"` for :obj:`nba`, :obj:`"all"` (every scene,
in-domain, no benchmark) for :obj:`eth_ucy`. Under a standard protocol
the fold is :obj:`None`, also in the checkpoints it trains (their
:obj:`extra["fold"]`)."""
import importlib
import inspect
from typing import Dict, List, Optional, Tuple, Type

from metatra_pyg.data import Tracks
from metatra_pyg.datasets.base import TrajectoryDataset

#: name -> (module, class); the folder under the data root is the class's
#: :obj:`data_folder`.
DATASETS: Dict[str, Tuple[str, str]] = {
    'eth_ucy': ('metatra_pyg.datasets.eth_ucy', 'ETHUCY'),
    'synthetic': ('metatra_pyg.datasets.synthetic', 'SyntheticCrowds'),
    'sdd': ('metatra_pyg.datasets.sdd', 'SDD'),
    'sdd_all': ('metatra_pyg.datasets.sdd', 'SDDAllAgents'),
    'nba': ('metatra_pyg.datasets.nba', 'NBA'),
    'metrica': ('metatra_pyg.datasets.metrica', 'Metrica'),
    'metrica_excerpt': ('metatra_pyg.datasets.metrica', 'MetricaExcerpt'),
    'files': ('metatra_pyg.datasets.track_files', 'TrackFiles'),
}


#: The leave-one-domain-out protocol, which every dataset has (the default).
LEAVE_ONE_OUT = 'loo'

#: What each protocol is, by name.
PROTOCOL_DESCRIPTIONS: Dict[str, str] = {
    LEAVE_ONE_OUT: 'leave one domain out (a scene, location, home team, '
    'game or file domain; the fold is the held-out domain)',
    'trajnet': 'the TrajNet split: train on the 30 TrajNet train scenes '
    '(first 80% of each scene\'s frames; val the last 20%), test on the 17 '
    'TrajNet test scenes (1,999 windows, 2,829 pedestrians)',
    'videos': 'split by video (11 train, 4 val, 8 test videos)',
    'games': 'split by game (70% / 10% / 20% of each home team\'s games '
    'to train / val / test)',
    'all': 'every scene: the _train files of all eight scenes to train, '
    'their _val files to validate and test (in-domain, the selection '
    'windows; for a model of one\'s own pedestrian data, not a benchmark)',
}


def dataset_class(name: str) -> Type[TrajectoryDataset]:
    r"""The dataset class registered as :obj:`name`."""
    if name not in DATASETS:
        raise ValueError(f'unknown dataset {name!r}; choose from '
                         f'{sorted(DATASETS)}')
    module, cls = DATASETS[name]
    return getattr(importlib.import_module(module), cls)


def default_root(name: str) -> str:
    r"""The root of the dataset :obj:`name` when none is given (its class's
    :meth:`~metatra_pyg.datasets.base.TrajectoryDataset.default_root`:
    :obj:`$METATRA_DATA/<folder>` when set, else :obj:`<folder>` in the
    user's cache; never the current directory)."""
    return dataset_class(name).default_root()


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
    constructor takes (its signature: its own options and the shared
    ones, see :class:`~metatra_pyg.datasets.base.TrajectoryDataset`)."""
    params = inspect.signature(dataset_class(name)).parameters
    return {k: v for k, v in options.items()
            if v is not None and k in params}


def default_option(name: str, option: str):
    r"""The default of a constructor argument of the dataset, e.g. its
    :obj:`pred_len`."""
    params = inspect.signature(dataset_class(name)).parameters
    return params[option].default


def protocols(name: str) -> List[str]:
    r"""The protocols of the dataset: :data:`LEAVE_ONE_OUT`, then its
    standard protocol if it has one."""
    standard = getattr(dataset_class(name), 'standard_protocol', None)
    return [LEAVE_ONE_OUT] + ([standard] if standard else [])


def check_protocol(name: str, protocol: str,
                   fold: Optional[str] = None) -> None:
    r"""Raises :class:`ValueError` unless :obj:`protocol` is one of the
    dataset's and :obj:`fold` fits it (:obj:`None` under a standard
    protocol)."""
    choices = protocols(name)
    if protocol not in choices:
        raise ValueError(f'{protocol!r} is not a protocol of {name}; choose '
                         f'from {", ".join(choices)}')
    if protocol != LEAVE_ONE_OUT and fold is not None:
        raise ValueError(f'the {protocol} protocol of {name} has fixed '
                         f'splits, no fold (got {fold!r})')


def protocol_folds(name: str, protocol: str, root: Optional[str] = None,
                   options: Optional[Dict] = None) -> List[Optional[str]]:
    r"""The folds of :obj:`protocol`: the domains of :func:`folds` under
    :data:`LEAVE_ONE_OUT`, :obj:`[None]` under a standard protocol."""
    check_protocol(name, protocol)
    if protocol == LEAVE_ONE_OUT:
        return folds(name, root, options)
    return [None]


def fold_label(fold: Optional[str], protocol: str) -> str:
    r"""The name of a fold in outputs and file names: the held-out domain,
    or the protocol (e.g. :obj:`"trajnet"`) for a standard protocol's fixed
    splits (fold :obj:`None`)."""
    return protocol if fold is None else fold


def fold_of(label: str, protocol: str) -> Optional[str]:
    r"""The fold of a :func:`fold_label` under :obj:`protocol`."""
    return label if protocol == LEAVE_ONE_OUT else None


def protocol_splits(name: str, root: str, protocol: str = LEAVE_ONE_OUT,
                    fold: Optional[str] = None, **options
                    ) -> Tuple[TrajectoryDataset, TrajectoryDataset,
                               TrajectoryDataset]:
    r"""The :obj:`(train, val, test)` datasets of :obj:`fold` of
    :obj:`protocol` (what :func:`metatra_pyg.apps.experiment.train_fold` trains
    on; :obj:`fold=None` under a standard protocol); :obj:`options` go to
    the constructor."""
    check_protocol(name, protocol, fold)
    return dataset_class(name).leave_one_domain_out(fold, root, **options)


def protocol_test_split(name: str, root: str,
                        protocol: str = LEAVE_ONE_OUT,
                        fold: Optional[str] = None,
                        **options) -> TrajectoryDataset:
    r"""The test split alone of :obj:`fold` of :obj:`protocol` (the
    classes' :obj:`test_split`): the train and val splits are neither built
    nor cached."""
    check_protocol(name, protocol, fold)
    return dataset_class(name).test_split(fold, root, **options)


def protocol_tables(name: str, root: str, protocol: str = LEAVE_ONE_OUT,
                    **options) -> List[Tuple[str, Tracks]]:
    r"""The raw tables of the dataset for per-group statistics, unsplit and
    tagged by domain under :data:`LEAVE_ONE_OUT` (:obj:`domain_tables`),
    tagged by split (:obj:`"train"`, :obj:`"val"`, :obj:`"test"`) under a
    standard protocol (:obj:`split_tables`); nothing is processed."""
    check_protocol(name, protocol)
    cls = dataset_class(name)
    if protocol == LEAVE_ONE_OUT:
        return cls.domain_tables(root, **options)
    return [(split, tracks) for split in cls.splits
            for _, tracks in cls.split_tables(root, split, **options)]
