r"""metatra-pyg: domain-generalizing multi-agent trajectory prediction on
PyG.

The main classes and functions are re-exported here and imported on first
use, so that ``import metatra_pyg`` stays cheap (it imports neither torch
nor PyG): ``from metatra_pyg import MetaTra, ETHUCY, evaluate``.
"""
import importlib
from typing import Any, Dict, List

__version__ = '0.1.0'

#: The top-level names and the module each comes from (imported on first
#: access; the modules are the layers of ``docs/architecture.md``).
LAZY_EXPORTS: Dict[str, str] = {
    **dict.fromkeys(['SceneGraph', 'SceneSchema', 'Tracks',
                     'TrackFormatError'], 'metatra_pyg.data'),
    **dict.fromkeys(['ETHUCY', 'SDD', 'SDDAllAgents', 'NBA', 'Metrica',
                     'MetricaExcerpt', 'SyntheticCrowds', 'TrackFiles',
                     'TrajectoryDataset'], 'metatra_pyg.datasets'),
    **dict.fromkeys(['RelationAttention', 'TemporalMining', 'DualTT', 'CVAE',
                     'ResidualDecoder'], 'metatra_pyg.nn'),
    **dict.fromkeys(['MetaTra', 'LSTMCVAE', 'CVMS', 'ConstantVelocity'],
                    'metatra_pyg.models'),
    **dict.fromkeys(['MGTPConfig', 'train_mgtp'], 'metatra_pyg.meta'),
    'evaluate': 'metatra_pyg.evaluation',
    'TrainConfig': 'metatra_pyg.train',  # train() itself: the module's name
    **dict.fromkeys(['load_model', 'predict_tracks'], 'metatra_pyg.predict'),
    'available_models': 'metatra_pyg.pretrained',
}

__all__ = ['__version__', *LAZY_EXPORTS]


def __getattr__(name: str) -> Any:
    if name not in LAZY_EXPORTS:
        raise AttributeError(f'module {__name__!r} has no attribute '
                             f'{name!r}')
    value = getattr(importlib.import_module(LAZY_EXPORTS[name]), name)
    globals()[name] = value  # later accesses skip __getattr__
    return value


def __dir__() -> List[str]:
    return sorted(set(globals()) | set(LAZY_EXPORTS))
