r"""The run config of ``train``: reading ``--config`` with one-line errors,
and the effective config that ``--print-config`` prints."""
import inspect
import json
import math
from typing import Any, Dict, Optional

from metatra_pyg.cli.errors import error_message


def model_defaults(model_cls: type) -> Dict[str, Any]:
    # The constructor arguments of a backbone that a run config's "model"
    # section sets (the others come from the data), with their defaults.
    return {k: None if p.default is inspect.Parameter.empty else p.default
            for k, p in inspect.signature(model_cls).parameters.items()
            if k not in ('node_types', 'edge_types', 'obs_len', 'pred_len')}


#: Training options that come from flags (--seed, --threads) rather than
#: from the run config; :func:`effective_config` leaves them out.
FLAG_OPTIONS = ('seed', 'threads', 'progress')


def effective_config(config: Dict) -> Dict:
    r"""A run config (:func:`~metatra_pyg.apps.experiment.merge_config`) with
    every default spelled out: the backbone's constructor arguments, every
    field of the ``train`` and ``mgtp`` sections but
    :data:`FLAG_OPTIONS`, and the three ``augment`` switches. What
    ``train --print-config`` prints; it reads back with ``--config``."""
    import dataclasses

    from metatra_pyg.meta.config import MGTPConfig
    from metatra_pyg.models.registry import model_class
    from metatra_pyg.engine.train import TrainConfig
    out = {'backbone': config['backbone'],
           'model': {**model_defaults(model_class(config['backbone'])),
                     **config['model']}}
    for section, cls in (('train', TrainConfig), ('mgtp', MGTPConfig)):
        out[section] = {k: v for k, v in dataclasses.asdict(
            cls(**config[section])).items() if k not in FLAG_OPTIONS}
    out['augment'] = {'rotate': False, 'flip': False, 'scale': None,
                      **config['augment']}
    return out


def load_config(path: Optional[str]) -> Dict:
    r"""The run config of :obj:`--config` (:obj:`None`: the defaults;
    ``"extends"`` resolved, see
    :func:`~metatra_pyg.apps.experiment.read_config`),
    with one-line errors naming the file and the line (bad JSON), section
    or key (unknown, or a value of the wrong type)."""
    import dataclasses

    from metatra_pyg.models.registry import model_class
    from metatra_pyg.apps.experiment import (DEFAULT_CONFIG, merge_config,
                                             read_config)
    from metatra_pyg.meta.config import MGTPConfig
    from metatra_pyg.engine.train import TrainConfig
    if path is None:
        return merge_config()
    where = f'--config {path}'
    override = read_config(path, where)
    sections = sorted(DEFAULT_CONFIG)
    backbone = override.get('backbone', DEFAULT_CONFIG['backbone'])
    try:
        model_cls = model_class(backbone, 'backbone')
    except ValueError as e:
        raise ValueError(f'{where}: {e}') from None
    model_keys = model_defaults(model_cls)
    fields = {'train': TrainConfig, 'mgtp': MGTPConfig}
    for section, values in override.items():
        if section == 'backbone':
            continue
        if section not in DEFAULT_CONFIG:
            raise ValueError(f'{where}: unknown section "{section}"; '
                             f'expected one of {", ".join(sections)}')
        if not isinstance(values, dict):
            raise ValueError(f'{where}: section "{section}" must be a JSON '
                             f'object, not {json.dumps(values)}')
        if section == 'model':
            known = model_keys
        elif section in fields:
            known = {f.name: f.default
                     for f in dataclasses.fields(fields[section])}
        else:
            continue  # augment: merge_config names unknown keys
        for key, value in values.items():
            if key not in known:
                raise ValueError(f'{where}: unknown key "{key}" in section '
                                 f'"{section}"; expected one of '
                                 f'{", ".join(sorted(known))}')
            default = known[key]
            ok = {bool: (bool, ), int: (int, ), float: (int, float),
                  str: (str, )}.get(type(default))
            if ok and (not isinstance(value, ok) or (
                    type(default) is not bool and isinstance(value, bool))):
                raise ValueError(f'{where}: "{section}.{key}" must be '
                                 f'{type(default).__name__} (like '
                                 f'{json.dumps(default)}), not '
                                 f'{json.dumps(value)}')
    try:
        return merge_config(override)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f'{where}: {error_message(e)}') from e


#: Options of the ``train`` and ``mgtp`` sections that must be > 0; their
#: other numbers (and the model's) must be >= 0 (0: none, e.g. MGTP's
#: epoch budget), and every number finite.
POSITIVE_OPTIONS = {
    'train': ('epochs', 'batch_size', 'lr', 'lr_gamma', 'val_k',
              'val_every'),
    'mgtp': ('outer_steps', 'paths', 'serial_steps', 'batch_size',
             'inner_lr', 'outer_lr', 'lr_gamma', 'val_k', 'val_every')}


def check_run_config(config: Dict, where: str) -> None:
    r"""The checks ``train`` makes of a run config before it reads any
    data, also made by ``--print-config``: the numbers of the ``model``,
    ``train`` and ``mgtp`` sections are finite and not negative (those of
    :data:`POSITIVE_OPTIONS` positive), the sections build their configs
    and the ``model`` section builds a backbone within
    :data:`~metatra_pyg.engine.checkpoint.MAX_MODEL_PARAMETERS` (counted on the
    meta device: nothing is allocated). Errors name :obj:`where` and the
    key."""
    import dataclasses

    from metatra_pyg.data import NeighborRelation, SceneSchema
    from metatra_pyg.engine.checkpoint import check_model_size
    from metatra_pyg.models.registry import model_class, schema_arguments
    from metatra_pyg.meta.config import MGTPConfig
    from metatra_pyg.engine.train import TrainConfig
    for section in ('model', 'train', 'mgtp'):
        for key, value in config[section].items():
            if isinstance(value, bool) or not isinstance(
                    value, (int, float)) or key == 'seed':
                continue
            positive = key in POSITIVE_OPTIONS.get(section, ())
            if not math.isfinite(value) or value < 0 or (
                    positive and value == 0):
                rule = '> 0' if positive else '>= 0'
                raise ValueError(f'{where}: "{section}.{key}" must be a '
                                 f'finite number {rule}, not '
                                 f'{json.dumps(value)}')
            if key == 'dropout' and value >= 1:
                raise ValueError(f'{where}: "model.dropout" must be below 1, '
                                 f'not {json.dumps(value)}')
    try:
        for section, cls in (('train', TrainConfig), ('mgtp', MGTPConfig)):
            dataclasses.replace(cls(), **config[section])
        model_cls = model_class(config['backbone'])
        schema = SceneSchema(('agent', ), (NeighborRelation(1.0, 'near'), ))
        check_model_size(model_cls, {**schema_arguments(model_cls, schema),
                                     **config['model']})
    except (TypeError, ValueError) as e:
        raise ValueError(f'{where}: {error_message(e)}') from e
