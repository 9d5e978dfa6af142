r"""Checkpoints that survive a killed job and load with
``torch.load(weights_only=True)``.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts:
``model`` (class name + constructor config), ``state_dict``, and whatever
training state the caller adds. Writes go to a temporary file that is renamed
into place, so a kill never leaves a truncated checkpoint.
"""
import importlib
import json
import os
from typing import Any, Dict, Optional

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


class ResumableRun:
    r"""The checkpoints of a training run that can be killed and resumed:
    :obj:`last.pt` after every step (weights, optimizer, RNG state,
    history), :obj:`best.pt` whenever the validation minADE improves, and
    :obj:`history.json` at the end. Shared by ERM and MGTP training.

    Args:
        out_dir (str): The run folder.
        model (torch.nn.Module): The model being trained.
        optimizer (torch.optim.Optimizer): Its optimizer.
        config_key (str): Checkpoint key of the training config.
        config (Dict): The training config (JSON-able); resuming a run of
            another config raises :obj:`ValueError`.
        step_key (str): Checkpoint key of the last finished step.
        step_name (str): What a step is (:obj:`"epoch"`, :obj:`"step"`):
            the history lists :obj:`<step_name>s` and
            :obj:`best_<step_name>`.
        extra (Dict, optional): JSON-able facts stored in the checkpoints.
        scheduler (optional): A learning-rate scheduler to checkpoint.
        is_main (bool): Whether this process writes (one of several
            distributed processes writes).
    """
    def __init__(self, out_dir: str, model: torch.nn.Module, optimizer,
                 config_key: str, config: Dict[str, Any], step_key: str,
                 step_name: str, extra: Optional[Dict] = None,
                 scheduler=None, is_main: bool = True) -> None:
        self.out_dir = out_dir
        self.model, self.optimizer, self.scheduler = model, optimizer, \
            scheduler
        self.config_key, self.config, self.step_key = config_key, config, \
            step_key
        self.extra = dict(extra or {})
        self.is_main = is_main
        self.last_path = os.path.join(out_dir, 'last.pt')
        self.best_path = os.path.join(out_dir, 'best.pt')
        self.steps, self.best = f'{step_name}s', f'best_{step_name}'
        self.history: Dict[str, Any] = {self.steps: [], self.best: None,
                                        'best_val_minADE': None}

    def resume(self) -> int:
        r"""Loads :obj:`last.pt` when there is one and returns the index of
        the next step (0 for a new run)."""
        if not os.path.isfile(self.last_path):
            return 0
        ckpt = load_checkpoint(self.last_path)
        if ckpt.get(self.config_key) != self.config:
            raise ValueError(f'{self.last_path} was written with another '
                             f'training config; use a new output folder')
        self.model.load_state_dict(ckpt['state_dict'])
        self.optimizer.load_state_dict(ckpt['optimizer'])
        if self.scheduler is not None:
            self.scheduler.load_state_dict(ckpt['scheduler'])
        torch.set_rng_state(ckpt['rng_state'])
        self.history = json.loads(ckpt['history'])
        return ckpt[self.step_key] + 1

    def _entry(self, step: int) -> Dict[str, Any]:
        return {'model': model_entry(self.model),
                'state_dict': {k: v.cpu() for k, v in
                               self.model.state_dict().items()},
                self.config_key: self.config, self.step_key: step,
                'extra': self.extra, 'history': json.dumps(self.history)}

    def record(self, step: int, record: Dict[str, Any],
               val: Optional[Dict] = None) -> None:
        r"""Adds the record of finished step :obj:`step` (0-based) with its
        validation figures, if any; writes :obj:`best.pt` on a new best and
        :obj:`last.pt` always."""
        if val is not None:
            record['val_minADE'], record['val_minFDE'] = (val['minADE'],
                                                          val['minFDE'])
            best = self.history['best_val_minADE']
            if best is None or val['minADE'] < best:
                self.history[self.best] = step + 1
                self.history['best_val_minADE'] = val['minADE']
                if self.is_main:
                    save_checkpoint(self._entry(step), self.best_path)
        self.history[self.steps].append(record)
        if self.is_main:
            ckpt = self._entry(step)
            ckpt.update(optimizer=self.optimizer.state_dict(),
                        rng_state=torch.get_rng_state())
            if self.scheduler is not None:
                ckpt['scheduler'] = self.scheduler.state_dict()
            save_checkpoint(ckpt, self.last_path)

    def finish(self) -> Dict[str, Any]:
        r"""Writes :obj:`history.json` and returns the history."""
        if self.is_main:
            with open(os.path.join(self.out_dir, 'history.json'), 'w') as f:
                json.dump(self.history, f, indent=1)
        return self.history
