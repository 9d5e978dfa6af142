r"""The run config of ``train``: reading ``--config`` with one-line errors,
and the effective config that ``--print-config`` prints."""
import inspect
import json
from typing import Any, Dict, Optional

import torch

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
    r"""A run config (:func:`~metatra_pyg.experiment.merge_config`) with
    every default spelled out: the backbone's constructor arguments, every
    field of the ``train`` and ``mgtp`` sections but
    :data:`FLAG_OPTIONS`, and the three ``augment`` switches. What
    ``train --print-config`` prints; it reads back with ``--config``."""
    import dataclasses

    from metatra_pyg import models
    from metatra_pyg.meta.mgtp import MGTPConfig
    from metatra_pyg.train import TrainConfig
    out = {'backbone': config['backbone'],
           'model': {**model_defaults(getattr(models, config['backbone'])),
                     **config['model']}}
    for section, cls in (('train', TrainConfig), ('mgtp', MGTPConfig)):
        out[section] = {k: v for k, v in dataclasses.asdict(
            cls(**config[section])).items() if k not in FLAG_OPTIONS}
    out['augment'] = {'rotate': False, 'flip': False, 'scale': None,
                      **config['augment']}
    return out


def load_config(path: Optional[str]) -> Dict:
    r"""The run config of :obj:`--config` (:obj:`None`: the defaults;
    ``"extends"`` resolved, see :func:`~metatra_pyg.experiment.read_config`),
    with one-line errors naming the file and the line (bad JSON), section
    or key (unknown, or a value of the wrong type)."""
    import dataclasses

    from metatra_pyg import models
    from metatra_pyg.experiment import (DEFAULT_CONFIG, merge_config,
                                        read_config)
    from metatra_pyg.meta.mgtp import MGTPConfig
    from metatra_pyg.train import TrainConfig
    if path is None:
        return merge_config()
    where = f'--config {path}'
    override = read_config(path, where)
    sections = sorted(DEFAULT_CONFIG)
    backbone = override.get('backbone', DEFAULT_CONFIG['backbone'])
    model_cls = getattr(models, backbone, None) if isinstance(
        backbone, str) else None
    if not isinstance(model_cls, type) or not issubclass(
            model_cls, torch.nn.Module):
        raise ValueError(f'{where}: unknown backbone {backbone!r}; '
                         f'expected "MetaTra" or "LSTMCVAE"')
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
