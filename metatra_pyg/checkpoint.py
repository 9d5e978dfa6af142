r"""Checkpoints that survive a killed job and load with
``torch.load(weights_only=True)``.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts:
``model`` (class name + constructor config), ``state_dict``, and whatever
training state the caller adds. Writes go to a temporary file that is renamed
into place, so a kill never leaves a truncated checkpoint.
"""
import importlib
import os
from typing import Any, Dict

import torch

#: Where model classes named in checkpoints are looked up.
MODEL_MODULES = ('metatra_pyg.models', )


def save_checkpoint(obj: Dict[str, Any], path: str) -> None:
    r"""Atomically writes :obj:`obj` to :obj:`path`."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f'{path}.tmp{os.getpid()}'
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str) -> Dict[str, Any]:
    r"""Reads a checkpoint with :obj:`weights_only=True`."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f'{path}: no such checkpoint')
    try:
        return torch.load(path, map_location='cpu', weights_only=True)
    except Exception as e:  # a clear message instead of a pickle trace
        raise ValueError(f'{path}: not a readable checkpoint ({e})') from e


def model_entry(model: torch.nn.Module) -> Dict[str, Any]:
    r"""What a checkpoint stores to rebuild :obj:`model`: its class name and
    constructor config (:obj:`model.config`)."""
    return {'class': type(model).__name__, 'config': dict(model.config)}


def build_model(entry: Dict[str, Any]) -> torch.nn.Module:
    r"""Rebuilds a model from :func:`model_entry`."""
    for name in MODEL_MODULES:
        module = importlib.import_module(name)
        if hasattr(module, entry['class']):
            return getattr(module, entry['class'])(**entry['config'])
    raise ValueError(f'unknown model class {entry["class"]!r}')


def load_model(path: str) -> torch.nn.Module:
    r"""The model stored in a checkpoint, with its weights, in eval mode."""
    ckpt = load_checkpoint(path)
    model = build_model(ckpt['model'])
    model.load_state_dict(ckpt['state_dict'])
    return model.eval()
