r"""The ``metatra-pyg`` command line: a thin layer over the library.

Every error ends the command with one line on stderr, ``error: ...``,
naming the file (and line), flag or config key it is about, and an exit
code: 2 for a bad command line (a bad flag or value, flags that do not go
together, an output that would replace an input or an existing file) and 1
for bad data (a missing, unreadable or malformed track file, checkpoint or
config; a failed download; non-finite results). ``--debug`` (before or
after the subcommand) shows the traceback instead.

The modules: :mod:`~metatra_pyg.cli.errors` (the error texts),
:mod:`~metatra_pyg.cli.arguments` (flag types and shared flags),
:mod:`~metatra_pyg.cli.checks` (usage checks), :mod:`~metatra_pyg.cli.
run_config` (``--config``), :mod:`~metatra_pyg.cli.commands` (the
subcommands), :mod:`~metatra_pyg.cli.catalog` (what the help says of the
datasets) and :mod:`~metatra_pyg.cli.parser`. Parsing and ``--help`` import
neither torch nor the datasets.
"""
import contextlib
import os
import signal
import sys
import threading
import urllib.error
from typing import Iterator, List, Optional

from metatra_pyg.cli.errors import DATA_ERRORS, CommandLineError, error_message
from metatra_pyg.cli.parser import build_parser


def _exit_interrupted(signum, frame) -> None:
    os.write(2, b'error: interrupted\n')
    os._exit(130)


@contextlib.contextmanager
def start_up_interrupts() -> Iterator[None]:
    r"""While the command starts (parsing, importing torch and the
    datasets), Ctrl-C ends the process at once with exit code 130 and one
    line: a :class:`KeyboardInterrupt` raised inside an import can leave a
    module half-imported and surface as an unrelated error. Afterwards the
    previous handler is back, and the command handles Ctrl-C itself."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, _exit_interrupted)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def main(argv: Optional[List[str]] = None) -> None:
    r"""Runs the command line :obj:`argv` (default: :obj:`sys.argv[1:]`).

    An error ends it with one line on stderr and :class:`SystemExit`: code
    2 for a bad command line, 1 for bad data; with :obj:`--debug` the
    error is raised instead (a traceback).
    """
    args = None
    try:
        with start_up_interrupts():
            args = build_parser().parse_args(argv)
            from metatra_pyg.cli.checks import check_args  # imports torch
            check_args(args)
        args.func(args)
    except KeyboardInterrupt:
        if args is not None and args.debug:
            raise
        print('error: interrupted', file=sys.stderr)
        raise SystemExit(130) from None
    except Exception as e:
        if args is not None and args.debug:
            raise
        text = error_message(e)
        if isinstance(e, urllib.error.URLError) and args is not None and \
                hasattr(args, 'dataset'):
            from metatra_pyg.cli.checks import dataset_root
            from metatra_pyg.datasets import registry
            text += (f'; without network, put the {args.dataset} files '
                     f'under --root {dataset_root(args)} (see python -m '
                     f'pydoc {registry.DATASETS[args.dataset][0]})')
        elif not isinstance(e, (CommandLineError, ) + DATA_ERRORS):
            text = (f'{type(e).__name__}: {text} (unexpected; --debug shows '
                    f'the traceback)')
        print(f'error: {text}', file=sys.stderr)
        raise SystemExit(2 if isinstance(e, CommandLineError) else 1) \
            from None
