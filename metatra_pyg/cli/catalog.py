r"""What the command line's flags and help say about the datasets, known
without importing them (and torch), so that ``--help`` and ``--version``
stay fast: their names, fixed folds, protocols and the dataset flags each
one takes, the synthetic domains and the columns of ``evaluate --csv``.

The tables are copies: :func:`current` computes them from
:mod:`metatra_pyg.datasets.registry`, a test checks that they agree, and
``python -m metatra_pyg.cli.catalog`` prints them after a dataset changes.
"""
import os.path as osp
import pprint
from typing import Dict, List, Optional, Tuple

#: The leave-one-domain-out protocol
#: (:data:`metatra_pyg.datasets.registry.LEAVE_ONE_OUT`).
LEAVE_ONE_OUT = 'loo'

#: The dataset flags, by constructor option.
DATASET_OPTIONS = ('obs_len', 'pred_len', 'unit', 'dt', 'min_agents',
                   'source_dt', 'classes', 'files', 'relations',
                   'eth_test_scale')

#: By dataset name: its folder under the data root, its fixed folds
#: (:obj:`None`: the domains of your files), its protocols, and the
#: constructor options among the dataset flags
#: (:data:`DATASET_OPTIONS`) it takes.
DATASETS: Dict[str, Dict] = {
    'eth_ucy': {
        'folder': 'eth_ucy',
        'folds': ['eth', 'hotel', 'univ', 'zara1', 'zara2'],
        'protocols': ['loo', 'all'],
        'options': ['eth_test_scale', 'min_agents', 'obs_len', 'pred_len',
                    'relations']},
    'files': {
        'folder': 'files',
        'folds': None,
        'protocols': ['loo'],
        'options': ['classes', 'dt', 'files', 'min_agents', 'obs_len',
                    'pred_len', 'relations', 'source_dt', 'unit']},
    'metrica': {
        'folder': 'metrica',
        'folds': ['Sample_Game_1', 'Sample_Game_2', 'Sample_Game_3'],
        'protocols': ['loo'],
        'options': ['dt', 'min_agents', 'obs_len', 'pred_len', 'relations']},
    'metrica_excerpt': {
        'folder': 'metrica',
        'folds': ['kloppy_epts_excerpt'],
        'protocols': ['loo'],
        'options': ['dt', 'min_agents', 'obs_len', 'pred_len', 'relations']},
    'nba': {
        'folder': 'nba',
        'folds': ['CLE', 'GSW', 'SAS', 'OKC', 'NYK'],
        'protocols': ['loo', 'games'],
        'options': ['dt', 'min_agents', 'obs_len', 'pred_len', 'relations']},
    'sdd': {
        'folder': 'sdd',
        'folds': ['bookstore', 'coupa', 'deathCircle', 'gates', 'hyang',
                  'little', 'nexus', 'quad'],
        'protocols': ['loo', 'trajnet'],
        'options': ['min_agents', 'obs_len', 'pred_len', 'relations',
                    'unit']},
    'sdd_all': {
        'folder': 'sdd',
        'folds': ['deathCircle', 'gates', 'hyang', 'little', 'nexus',
                  'quad'],
        'protocols': ['loo', 'videos'],
        'options': ['min_agents', 'obs_len', 'pred_len', 'relations',
                    'unit']},
    'synthetic': {
        'folder': 'synthetic',
        'folds': ['sparse_fast', 'plaza', 'corridor', 'dense_slow',
                  'erratic'],
        'protocols': ['loo'],
        'options': ['min_agents', 'obs_len', 'pred_len', 'relations']},
}

#: What each protocol is, by name
#: (:data:`metatra_pyg.datasets.registry.PROTOCOL_DESCRIPTIONS`).
PROTOCOL_DESCRIPTIONS: Dict[str, str] = {
    'loo': 'leave one domain out (a scene, location, home team, game or '
    'file domain; the fold is the held-out domain)',
    'trajnet': 'the TrajNet split: train on the 30 TrajNet train scenes '
    '(first 80% of each scene\'s frames; val the last 20%), test on the 17 '
    'TrajNet test scenes (1,999 windows, 2,829 pedestrians)',
    'videos': 'split by video (11 train, 4 val, 8 test videos)',
    'games': 'split by game (70% / 10% / 20% of each home team\'s games to '
    'train / val / test)',
    'all': 'every scene: the _train files of all eight scenes to train, '
    'their _val files to validate and test (in-domain, the selection '
    'windows; for a model of one\'s own pedestrian data, not a benchmark)',
}

#: The synthetic domains
#: (:data:`metatra_pyg.datasets.synthetic.DOMAINS`).
SYNTHETIC_DOMAINS: Tuple[str, ...] = ('sparse_fast', 'plaza', 'corridor',
                                      'dense_slow', 'erratic')

#: The columns of ``evaluate --csv``
#: (:data:`metatra_pyg.apps.scoring.EVALUATE_CSV_COLUMNS`).
EVALUATE_CSV_COLUMNS: Tuple[str, ...] = (
    'fold', 'windows', 'agents', 'minADE', 'minFDE', 'k', 'unit',
    'reduction', 'protocol')


def fixed_folds(dataset: str) -> Optional[List[str]]:
    r"""The fold names of a dataset that has fixed ones, else :obj:`None`
    (they depend on the data: your own files)."""
    return DATASETS[dataset]['folds']


def datasets_taking(option: str) -> List[str]:
    r"""The datasets whose constructor takes :obj:`option`."""
    return [name for name in sorted(DATASETS)
            if option in DATASETS[name]['options']]


def current() -> Dict:
    r"""The tables of this module as the package computes them (importing
    every dataset)."""
    from metatra_pyg.datasets import registry
    from metatra_pyg.datasets.synthetic import DOMAINS
    from metatra_pyg.apps.scoring import EVALUATE_CSV_COLUMNS as COLUMNS
    datasets = {}
    for name in sorted(registry.DATASETS):
        cls = registry.dataset_class(name)
        datasets[name] = {
            'folder': osp.basename(registry.default_root(name)),
            'folds': list(cls.FOLDS) if hasattr(cls, 'FOLDS') else None,
            'protocols': registry.protocols(name),
            'options': sorted(registry.accepted_options(
                name, dict.fromkeys(DATASET_OPTIONS, 0)))}
    return {'LEAVE_ONE_OUT': registry.LEAVE_ONE_OUT, 'DATASETS': datasets,
            'PROTOCOL_DESCRIPTIONS': dict(registry.PROTOCOL_DESCRIPTIONS),
            'SYNTHETIC_DOMAINS': tuple(DOMAINS),
            'EVALUATE_CSV_COLUMNS': tuple(COLUMNS)}


if __name__ == '__main__':
    for key, value in current().items():
        print(f'{key} = {pprint.pformat(value, width=70)}')
