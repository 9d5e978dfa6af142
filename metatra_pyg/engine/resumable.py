r"""Training runs that survive a kill: :class:`ResumableRun` writes
:obj:`last.pt` after every step and :obj:`best.pt` on a validation
improvement, and resumes from :obj:`last.pt` to the same weights."""
import json
import math
import os
from typing import Any, Callable, Dict, Optional, Sequence

import torch
from filelock import FileLock, Timeout

from metatra_pyg.atomic import atomic_write, remove_temp_files
from metatra_pyg.engine.checkpoint import (load_checkpoint, model_entry,
                                           save_checkpoint)


def _limit(value: Any) -> float:
    # A limit of a training config, 0 (or None) meaning none.
    return math.inf if not value else float(value)


def grown_limits(stored: Any, config: Dict[str, Any],
                 extendable: Sequence[str], where: str) -> Optional[str]:
    r"""What grew from the training config :obj:`stored` of a checkpoint
    to :obj:`config` (e.g. :obj:`"epochs 10 -> 20"`), or :obj:`None` when
    they are the same.

    Raises:
        ValueError: Naming :obj:`where`, when they differ otherwise than by
            a larger value of the limits :obj:`extendable` (0 meaning
            none).
    """
    if stored == config:
        return None
    stored = stored if isinstance(stored, dict) else {}
    keys = sorted(set(stored) | set(config))
    changed = [k for k in keys if stored.get(k) != config.get(k)]
    bad = [k for k in changed if k not in extendable or
           _limit(config.get(k)) < _limit(stored.get(k))]
    if bad:
        grow = (f'only a larger {" or ".join(extendable)} extends a run; '
                if extendable else '')
        diff = ', '.join(f'{k} {stored.get(k)!r} -> {config.get(k)!r}'
                         for k in bad)
        raise ValueError(f'{where} was written with another training config '
                         f'({diff}); {grow}use a new output folder')
    return ', '.join(f'{k} {stored.get(k)} -> {config.get(k)}'
                     for k in changed)


class ResumableRun:
    r"""The checkpoints of a training run that can be killed and resumed:
    :obj:`last.pt` after every step (weights, optimizer, RNG state,
    history), :obj:`best.pt` whenever the validation minADE improves, and
    :obj:`history.json` (the records so far) after every step and at the
    end. Shared by ERM and MGTP training. From
    :meth:`resume` to :meth:`finish` the writing process holds the folder's
    :obj:`run.lock`: a second process resuming the same folder meanwhile
    gets :obj:`RuntimeError` instead of training it twice.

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
        share (Callable, optional): Gives every process the main process's
            value (e.g.
            :meth:`~metatra_pyg.engine.work_groups.WorkGroup.share`): then
            only the main process reads :obj:`last.pt` on resume and sends it
            to the others. By default every process reads it.
        extendable (Sequence[str]): Limits of :obj:`config` (e.g. the
            number of epochs, the CPU budget; 0 meaning none) that may grow
            on resume, so that a finished run can be extended; after
            :meth:`resume`, :obj:`extended` says what grew (else
            :obj:`None`). Any other difference raises :obj:`ValueError`.
    """
    def __init__(self, out_dir: str, model: torch.nn.Module, optimizer,
                 config_key: str, config: Dict[str, Any], step_key: str,
                 step_name: str, extra: Optional[Dict] = None,
                 scheduler=None, is_main: bool = True,
                 share: Optional[Callable[[Any], Any]] = None,
                 extendable: Sequence[str] = ()) -> None:
        self.out_dir = out_dir
        self.model, self.optimizer, self.scheduler = model, optimizer, \
            scheduler
        self.config_key, self.config, self.step_key = config_key, config, \
            step_key
        self.extra = dict(extra or {})
        self.is_main = is_main
        self.share = share
        self.extendable = tuple(extendable)
        self.extended: Optional[str] = None
        self.last_path = os.path.join(out_dir, 'last.pt')
        self.best_path = os.path.join(out_dir, 'best.pt')
        self.steps, self.best = f'{step_name}s', f'best_{step_name}'
        self.history: Dict[str, Any] = {self.steps: [], self.best: None,
                                        'best_val_minADE': None}
        self._lock: Optional[FileLock] = None

    def _claim(self) -> None:
        r"""Holds the run folder's :obj:`run.lock` until :meth:`finish` (or
        the end of the process), so that two processes never train the same
        folder at once."""
        self._lock = FileLock(os.path.join(self.out_dir, 'run.lock'))
        try:
            self._lock.acquire(timeout=0)
        except Timeout:
            self._lock = None
            raise RuntimeError(
                f'{self.out_dir} is being trained by another process (its '
                f'run.lock is held); wait for it or use another output '
                f'folder') from None

    def resume(self) -> int:
        r"""Loads :obj:`last.pt` when there is one and returns the index of
        the next step (0 for a new run). The temporary files of checkpoint
        writes that a kill interrupted are removed first."""
        if self.is_main:
            self._claim()
            for path in (self.last_path, self.best_path):
                remove_temp_files(path)
        read = self.share is None or self.is_main
        ckpt = (load_checkpoint(self.last_path) if read and
                os.path.isfile(self.last_path) else None)
        if self.share is not None:
            ckpt = self.share(ckpt)
        if ckpt is None:
            return 0
        self.extended = grown_limits(ckpt.get(self.config_key), self.config,
                                     self.extendable, self.last_path)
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
            self._write_history()
            ckpt = self._entry(step)
            ckpt.update(optimizer=self.optimizer.state_dict(),
                        rng_state=torch.get_rng_state())
            if self.scheduler is not None:
                ckpt['scheduler'] = self.scheduler.state_dict()
            save_checkpoint(ckpt, self.last_path)

    def _write_history(self) -> None:
        text = json.dumps(self.history, indent=1).encode()
        atomic_write(os.path.join(self.out_dir, 'history.json'),
                     lambda f: f.write(text))

    def finish(self) -> Dict[str, Any]:
        r"""Writes :obj:`history.json` and returns the history."""
        if self.is_main:
            self._write_history()
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        return self.history
