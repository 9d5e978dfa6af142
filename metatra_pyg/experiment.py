r"""One training run on a leave-one-domain-out fold: the glue shared by the
``metatra-pyg train`` command and the benchmarks.

A run config is a JSON-able dict with ``model`` (keyword arguments of
:class:`~metatra_pyg.models.MetaTra` other than the types and lengths, which
come from the data), ``train`` (fields of
:class:`~metatra_pyg.train.TrainConfig`) and ``augment`` (random rotation
of training scenes, on by default).
"""
import copy
import json
from typing import Dict, Optional

from metatra_pyg.data.transforms import RandomRotation
from metatra_pyg.datasets import registry
from metatra_pyg.models.metatra import MetaTra
from metatra_pyg.train import TrainConfig, seed_everything, train

DEFAULT_CONFIG: Dict = {
    'model': {'hidden_channels': 64, 'latent_dim': 16, 'heads': 4,
              'num_layers': 1, 'dropout': 0.0, 'zeta': 1.0, 'eta': 1.0,
              'variety_k': 0, 'scale': 1.0},
    'train': {'epochs': 30, 'batch_size': 32, 'lr': 1e-3, 'lr_step': 10,
              'lr_gamma': 0.5},
    'augment': {'rotate': True},
}


def merge_config(override: Optional[Dict] = None) -> Dict:
    r""":obj:`DEFAULT_CONFIG` updated section by section with
    :obj:`override` (unknown sections or keys raise :obj:`KeyError`)."""
    config = copy.deepcopy(DEFAULT_CONFIG)
    for section, values in (override or {}).items():
        if section not in config:
            raise KeyError(f'unknown config section {section!r}; expected '
                           f'{sorted(config)}')
        config[section].update(values)
    TrainConfig(**config['train'])  # validates the keys
    return config


def load_config(path: Optional[str]) -> Dict:
    r"""Reads a JSON run config (or the defaults when :obj:`path` is
    :obj:`None`)."""
    if path is None:
        return merge_config()
    with open(path) as f:
        return merge_config(json.load(f))


def train_fold(dataset: str, root: str, fold: str, out_dir: str,
               config: Dict, seed: int = 0, threads: int = 2,
               options: Optional[Dict] = None, progress: bool = True
               ) -> Dict:
    r"""Trains MetaTra on the source domains of :obj:`fold` (selecting on
    their validation split) and returns the training history. Resumes when
    :obj:`out_dir` holds a checkpoint of the same run."""
    options = dict(options or {})
    cls = registry.dataset_class(dataset)
    transform = RandomRotation() if config['augment'].get('rotate') else None
    train_set, val_set, _ = cls.leave_one_domain_out(fold, root, **options)
    if transform is not None:
        train_set.transform = transform
    seed_everything(seed)
    model = MetaTra(*train_set.schema.metadata(), obs_len=train_set.obs_len,
                    pred_len=train_set.pred_len, **config['model'])
    train_config = TrainConfig(**{**config['train'], 'seed': seed,
                                  'threads': threads, 'progress': progress})
    return train(model, train_set, val_set, train_config, out_dir, extra={
        'dataset': dataset, 'fold': fold, 'options': options,
        'config': json.dumps(config), 'source_domains': train_set.domains})
