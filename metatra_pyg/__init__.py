r"""metatra-pyg: domain-generalizing multi-agent trajectory prediction on
PyG.

The main classes and functions are re-exported here and imported on first
use, so that ``import metatra_pyg`` stays cheap (it imports neither torch
nor PyG): ``from metatra_pyg import MetaTra, ETHUCY, evaluate``.

The folders are the layers of ``docs/architecture.md``; the modules of the
package root are its base. The modules that moved into a layer's folder
keep their first names (:data:`MOVED_MODULES`): ``metatra_pyg.predict`` is
the module ``metatra_pyg.apps.predict`` under its old name.
"""
import importlib
import importlib.abc
import importlib.util
import sys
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
    'evaluate': 'metatra_pyg.analysis.evaluation',
    'TrainConfig': 'metatra_pyg.engine.train',  # train(): the module's name
    **dict.fromkeys(['load_model', 'predict_tracks'],
                    'metatra_pyg.apps.predict'),
    'available_models': 'metatra_pyg.apps.pretrained',
}

__all__ = ['__version__', *LAZY_EXPORTS]

#: The first name of every module that moved into a layer's folder, and
#: where it is now.
MOVED_MODULES: Dict[str, str] = {
    **{f'metatra_pyg.{m}': f'metatra_pyg.analysis.{m}'
       for m in ('metrics', 'evaluation', 'features', 'stats', 'viz')},
    **{f'metatra_pyg.{m}': f'metatra_pyg.engine.{m}'
       for m in ('checkpoint', 'train', 'training_log')},
    **{f'metatra_pyg.{m}': f'metatra_pyg.apps.{m}'
       for m in ('experiment', 'predict', 'pretrained', 'scoring', 'demo')},
    'metatra_pyg.meta.distributed': 'metatra_pyg.apps.distributed',
    'metatra_pyg.datasets.resample': 'metatra_pyg.data.resample',
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    # Imports a module of MOVED_MODULES under its first name as the very
    # module of its new name (one module object, two names), also for
    # ``python -m`` of the first name.
    def find_spec(self, name, path=None, target=None):
        if name not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        module = importlib.import_module(MOVED_MODULES[spec.name])
        spec.loader_state = module.__spec__  # the import system replaces it
        return module

    def exec_module(self, module) -> None:
        module.__spec__ = module.__spec__.loader_state

    def get_code(self, name):
        spec = importlib.util.find_spec(MOVED_MODULES[name])
        return spec.loader.get_code(spec.name)


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())


def __getattr__(name: str) -> Any:
    if f'{__name__}.{name}' in MOVED_MODULES:
        return importlib.import_module(f'{__name__}.{name}')
    if name not in LAZY_EXPORTS:
        raise AttributeError(f'module {__name__!r} has no attribute '
                             f'{name!r}')
    value = getattr(importlib.import_module(LAZY_EXPORTS[name]), name)
    globals()[name] = value  # later accesses skip __getattr__
    return value


def __dir__() -> List[str]:
    return sorted(set(globals()) | set(LAZY_EXPORTS))
