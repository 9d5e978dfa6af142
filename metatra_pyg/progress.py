r"""Progress of a long loop on stderr: a bar with an ETA on a terminal, a
one-line status every :obj:`every` seconds otherwise (a log file gets
readable lines, not a bar redrawn with carriage returns). Shared by
training (:mod:`metatra_pyg.engine.training_log`) and evaluation
(:func:`metatra_pyg.analysis.evaluation.evaluate`); it imports nothing else of
the package."""
import sys
import time
from typing import Iterable, Iterator, Optional, TextIO

from tqdm import tqdm


def duration(seconds: float) -> str:
    r"""A short duration, e.g. :obj:`"42 s"`, :obj:`"3 min 05 s"`,
    :obj:`"2 h 04 min"`."""
    seconds = int(round(seconds))
    if seconds < 60:
        return f'{seconds} s'
    if seconds < 3600:
        return f'{seconds // 60} min {seconds % 60:02d} s'
    return f'{seconds // 3600} h {seconds % 3600 // 60:02d} min'


def is_terminal(stream: TextIO) -> bool:
    r"""Whether :obj:`stream` is a terminal."""
    isatty = getattr(stream, 'isatty', None)
    return bool(isatty and isatty())


def progress(items: Iterable, total: int, desc: str, initial: int = 0,
             enabled: bool = True, every: float = 30.0,
             stream: Optional[TextIO] = None) -> Iterator:
    r"""The items of :obj:`items` with their progress on :obj:`stream`
    (default: stderr).

    Args:
        items (Iterable): What to loop over.
        total (int): All the steps, :obj:`initial` of them done before.
        desc (str): What the loop is, e.g. :obj:`"epoch 3/10"`.
        initial (int): Steps done before :obj:`items`.
        enabled (bool): Show nothing when off.
        every (float): Seconds between status lines when :obj:`stream` is
            not a terminal, e.g. :obj:`"epoch 3/10: 40/176 steps, ETA 3 min
            10 s"`.
        stream (TextIO, optional): Where (default: stderr at the time of
            the call).
    """
    stream = stream if stream is not None else sys.stderr
    if not enabled:
        yield from items
        return
    if is_terminal(stream):
        yield from tqdm(items, total=total, initial=initial, desc=desc,
                        leave=False, file=stream, dynamic_ncols=True)
        return
    start = last = time.monotonic()
    for i, item in enumerate(items):
        yield item
        now = time.monotonic()
        if now - last >= every:
            last = now
            eta = (now - start) / (i + 1) * (total - initial - i - 1)
            tqdm.write(f'{desc}: {initial + i + 1}/{total} steps, ETA '
                       f'{duration(eta)}', file=stream)
