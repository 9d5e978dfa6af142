r"""What a training run tells its user on stderr, shared by ERM
(:func:`metatra_pyg.engine.train.train`) and MGTP
(:func:`metatra_pyg.meta.mgtp.train_mgtp`): how it starts (a new run,
resuming, extending a finished one, or nothing to do), the progress of the
steps (:func:`~metatra_pyg.progress.progress`), one readable line per
epoch (or validated outer step; the records themselves go to
:obj:`history.json`) and a last line saying why it stopped.
"""
import sys
from typing import Any, Dict, Iterable, Iterator, Optional, TextIO, Tuple

from tqdm import tqdm

from metatra_pyg.progress import duration, progress


def record_line(record: Dict[str, Any], unit: str, total: int,
                best: bool) -> str:
    r"""One readable line of a step's record, e.g. :obj:`"epoch 3/10: loss
    0.4321, val minADE 0.512 minFDE 1.020 (best), 45 s"`."""
    parts = [f'{unit} {record[unit]}/{total}:']
    loss = record.get('train_loss', record.get('meta_test_loss'))
    if loss is not None:
        parts.append(f'loss {loss:.4f}')
    if 'val_minADE' in record:
        parts[-1] += ','
        parts.append(f'val minADE {record["val_minADE"]:.3f} minFDE '
                     f'{record["val_minFDE"]:.3f}' + (' (best)' if best
                                                      else ''))
    parts[-1] += ','
    parts.append(f'{duration(record.get("seconds", 0.0))}, CPU '
                 f'{duration(record.get("train_cpu_seconds", 0.0))} in all')
    return ' '.join(parts)


class TrainingLog:
    r"""The messages of one training run (silent when not :obj:`enabled`,
    e.g. in the processes of a distributed run but the first).

    Args:
        unit (str): What a step of the run's checkpoints is,
            :obj:`"epoch"` or :obj:`"step"`.
        total (int): The steps the run takes (epochs, outer steps).
        enabled (bool): Whether to print.
        stream (TextIO, optional): Where to print (default: stderr).
        every (float): Seconds between status lines when :obj:`stream` is
            not a terminal.
    """
    def __init__(self, unit: str, total: int, enabled: bool = True,
                 stream: Optional[TextIO] = None,
                 every: float = 30.0) -> None:
        self.unit, self.total, self.enabled = unit, total, enabled
        self.stream = stream
        self.every = every

    @property
    def out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def say(self, text: str) -> None:
        r"""Prints one line (above a progress bar, if one is shown)."""
        if self.enabled:
            tqdm.write(text, file=self.out)

    def start(self, done: int, path: str, extended: Optional[str] = None,
              complete: Optional[str] = None) -> None:
        r"""The first line of a run with :obj:`done` steps already in
        :obj:`path` (its :obj:`last.pt`): resuming, extending (what grew,
        :obj:`extended`) or, with :obj:`complete` (why), nothing to do."""
        if complete is not None:
            self.say(f'this run is complete: {complete}; nothing to do '
                     f'(raise the {self.unit}s or the budget to extend it)')
        elif extended is not None:
            self.say(f'extending the run in {path} ({extended}) from '
                     f'{self.unit} {done + 1} on')
        elif done:
            self.say(f'resuming from {path} at {self.unit} {done + 1} of '
                     f'{self.total}')

    def steps(self, items: Iterable, total: int, desc: str,
              initial: int = 0) -> Iterator:
        r"""The items of :obj:`items` with their progress
        (:func:`~metatra_pyg.progress.progress`)."""
        return progress(items, total, desc, initial, self.enabled,
                        self.every, self.out)

    def record(self, record: Dict[str, Any], best: bool) -> None:
        r"""The line of a finished step (:func:`record_line`)."""
        self.say(record_line(record, self.unit, self.total, best))

    def complete(self, done: int, budget_spent: bool,
                 max_seconds: float) -> Optional[str]:
        r"""Why a run with :obj:`done` steps has nothing left to do (all
        its steps done, or its budget spent), else :obj:`None`."""
        if done >= self.total:
            return f'{self.total} {self.unit}s done'
        if budget_spent:
            return (f'its budget, max_seconds {max_seconds:g} training CPU '
                    f's, is spent after {self.unit} {done}')
        return None

    def stopped(self, done: int, max_seconds: float,
                cut: Optional[Tuple[int, int]] = None) -> None:
        r"""The last line: why the run stopped after :obj:`done` steps;
        :obj:`cut` is :obj:`(batches, of)` when the budget ran out inside
        the last step."""
        budget = (f'stopped by the budget of {max_seconds:g} training CPU s '
                  f'(max_seconds)')
        if cut is not None:
            self.say(f'{budget} in {self.unit} {done} after {cut[0]} of '
                     f'{cut[1]} batches')
        elif done < self.total:
            self.say(f'{budget} after {self.unit} {done} of {self.total}')
        else:
            self.say(f'done: {self.total} {self.unit}s')
