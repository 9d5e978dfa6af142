r"""Flag types, help texts and the flag groups that several subcommands
share. Building the parser imports neither torch nor the datasets (their
facts come from :mod:`~metatra_pyg.cli.catalog`), so that ``--help`` and
``--version`` are fast."""
import argparse
import importlib.metadata
import math
from typing import Any, Callable, Dict, NoReturn, Optional

from metatra_pyg.cli.catalog import (DATASETS, LEAVE_ONE_OUT,
                                     PROTOCOL_DESCRIPTIONS, datasets_taking,
                                     fixed_folds)
from metatra_pyg.cli.errors import CommandLineError


# -- argparse types: a bad value is argparse's one-line error naming the flag
def _number(text: str, kind: type, what: str,
            ok: Callable[[Any], bool], rule: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'expected {what}, got {text!r}') from None
    if (kind is float and not math.isfinite(value)) or not ok(value):
        raise argparse.ArgumentTypeError(f'must be {rule} (got {text!r})')
    return value


def positive_int(text: str) -> int:
    r"""An argparse type: an integer >= 1."""
    return _number(text, int, 'an integer', lambda v: v >= 1,
                   'an integer >= 1')


def non_negative_int(text: str) -> int:
    r"""An argparse type: an integer >= 0."""
    return _number(text, int, 'an integer', lambda v: v >= 0,
                   'an integer >= 0')


#: The most samples per agent (--k): memory grows with it.
MAX_SAMPLES = 10000


def sample_count(text: str) -> int:
    r"""An argparse type: samples per agent, an integer from 1 to
    :data:`MAX_SAMPLES`."""
    return _number(text, int, 'an integer', lambda v: 1 <= v <= MAX_SAMPLES,
                   f'an integer from 1 to {MAX_SAMPLES}')


def seed_int(text: str) -> int:
    r"""An argparse type: a seed, an integer in [0, 2**32 - 1]."""
    return _number(text, int, 'an integer', lambda v: 0 <= v < 2**32,
                   'an integer from 0 to 4294967295')


def positive_float(text: str) -> float:
    r"""An argparse type: a finite number > 0."""
    return _number(text, float, 'a number', lambda v: v > 0,
                   'a finite number > 0')


def non_negative_float(text: str) -> float:
    r"""An argparse type: a finite number >= 0."""
    return _number(text, float, 'a number', lambda v: v >= 0,
                   'a finite number >= 0')


def device_name(text: str) -> str:
    r"""An argparse type: a device name that this machine has (see
    :func:`metatra_pyg.device.resolve_device`)."""
    from metatra_pyg.device import resolve_device
    try:
        resolve_device(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def relation_kind(text: str) -> Optional[str]:
    r"""An argparse type: :obj:`typed` (the dataset's relation types, the
    constructor's :obj:`None`) or :obj:`merged`."""
    if text not in ('typed', 'merged'):
        raise argparse.ArgumentTypeError(f'choose typed or merged (got '
                                         f'{text!r})')
    return None if text == 'typed' else text


def class_map(text: str) -> Dict[str, str]:
    r"""An argparse type: :obj:`label=node_type[,label=node_type...]`, the
    node type of each label of a track file's class column."""
    out: Dict[str, str] = {}
    for item in text.split(','):
        label, sep, node_type = (part.strip() for part in item.partition(
            '='))
        if not sep or not label or not node_type:
            raise argparse.ArgumentTypeError(
                f'expected label=node_type pairs separated by commas, got '
                f'{item.strip()!r}')
        if out.setdefault(label, node_type) != node_type:
            raise argparse.ArgumentTypeError(f'label {label!r} is mapped '
                                             f'twice')
    return out


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    # Shows "(default: ...)" where there is a default worth showing.
    def _get_help_string(self, action):
        if action.default in (None, False, [], argparse.SUPPRESS):
            return action.help
        return super()._get_help_string(action)


class ArgumentParser(argparse.ArgumentParser):
    r"""An :class:`argparse.ArgumentParser` whose errors (an unknown flag, a
    missing or bad value) are one line too: they raise
    :class:`CommandLineError`, which :func:`~metatra_pyg.cli.main` prints."""
    def error(self, message: str) -> NoReturn:
        raise CommandLineError(f'{self.prog}: {message} (see {self.prog} '
                               f'--help)')


def package_version() -> str:
    r"""The installed version of metatra-pyg (its
    :obj:`importlib.metadata`), else :obj:`metatra_pyg.__version__`."""
    try:
        return importlib.metadata.version('metatra-pyg')
    except importlib.metadata.PackageNotFoundError:
        from metatra_pyg import __version__
        return __version__


def fold_help(with_all: bool) -> str:
    names = []
    for dataset in sorted(DATASETS):
        folds = fixed_folds(dataset)
        names.append(f'{dataset}: {", ".join(folds)}' if folds else
                     f'{dataset}: the domains of your files')
    return ('the held-out domain of --protocol loo'
            + (', or "all" (the default)' if with_all else ' (needed there)')
            + ' (' + '; '.join(names) + '); not with the other protocols, '
            'whose splits are fixed')


def _protocol_help() -> str:
    names = '; '.join(f'{d}: {", ".join(facts["protocols"])}'
                      for d, facts in sorted(DATASETS.items()))
    what = '; '.join(f'{name}: {text}' for name, text in
                     PROTOCOL_DESCRIPTIONS.items())
    return (f'the protocol, by dataset ({names}). {what}').replace('%', '%%')


def add_protocol_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--protocol', default=LEAVE_ONE_OUT,
                   choices=sorted(PROTOCOL_DESCRIPTIONS),
                   help=_protocol_help())


def add_dataset_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--dataset', default='eth_ucy',
                   choices=sorted(DATASETS), help='the dataset')
    other = ', '.join(f'{facts["folder"]} for {name}' for name, facts in
                      sorted(DATASETS.items())
                      if facts['folder'] != name)
    p.add_argument('--root', help='dataset folder (default: '
                   '$METATRA_DATA/<folder> when METATRA_DATA is set, else '
                   '$METATRA_CACHE/datasets/<folder>, $METATRA_CACHE being '
                   '~/.cache/metatra-pyg unless set; <folder> is the '
                   f'dataset name, {other})')
    p.add_argument('--obs-len', type=positive_int,
                   help='observed steps (default: the dataset\'s)')
    p.add_argument('--pred-len', type=positive_int,
                   help='predicted steps (default: the dataset\'s)')
    p.add_argument('--unit', help='unit, for the datasets that offer '
                   'several (' + ', '.join(datasets_taking('unit')) + ')')
    p.add_argument('--dt', type=positive_float,
                   help='seconds per step, for the datasets without a '
                   'fixed step (' + ', '.join(datasets_taking('dt')) + ')')
    p.add_argument('--min-agents', type=positive_int,
                   help='fewest agents of a kept window (default: the '
                   'dataset\'s, 2 for most: the Social-GAN rule)')
    own = ', '.join(datasets_taking('source_dt'))
    p.add_argument('--source-dt', type=positive_float,
                   help='seconds per unit of the frame column of your '
                   f'files ({own}): resample them to --dt (default: a time '
                   'column is in seconds; integer frames more than 1 apart '
                   'are taken as --dt apart)')
    p.add_argument('--class-map', type=class_map, dest='classes',
                   metavar='LABEL=TYPE,...',
                   help='node type of each label of the class column of '
                   f'your files ({own})')
    p.add_argument('--files', nargs='+',
                   help=f'the track files under --root to read ({own}; '
                   'default: every track file there)')
    p.add_argument('--relations', type=relation_kind,
                   metavar='{typed,merged}',
                   help='typed: the dataset\'s relation types (the '
                   'default); merged: one relation type, "interacts", with '
                   'the same edges (does typing help?); a model is scored '
                   'on scenes with the relations it was trained with')
    p.add_argument('--eth-test-scale', type=positive_float,
                   help='factor on the positions of the eth test scene ('
                   + ', '.join(datasets_taking('eth_test_scale')) + '; '
                   '0.6 is the input half of MID\'s convention: the errors '
                   'come out in that unit, and MID divides them by 0.6; '
                   'default 1: meters)')


#: The dataset flags that domain_tables (stats, the folds of your files)
#: also takes.
TABLE_OPTIONS = ('unit', 'dt', 'source_dt', 'classes', 'files')


def add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--seed', type=seed_int, default=0,
                   help='seed of the sampling (and training)')
    p.add_argument('--threads', type=positive_int,
                   help='torch CPU threads (default: torch\'s, the '
                   'machine\'s cores)')


def add_device_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--device', type=device_name, default='cpu',
                   help='where the model runs: cpu, cuda (the current GPU), '
                   'cuda:N, or auto (a GPU when CUDA is available, else the '
                   'CPU); sampling on a GPU draws other samples than on the '
                   'CPU')


def add_debug_arg(p: argparse.ArgumentParser,
                  default: Any = False) -> None:
    p.add_argument('--debug', action='store_true', default=default,
                   help='show the traceback of an error instead of one '
                   'line')
