r"""The ``metatra-pyg`` command line: a thin layer over the library.

Every error ends the command with one line on stderr, ``error: ...``,
naming the file (and line), flag or config key it is about, and an exit
code: 2 for a bad command line (a bad flag or value, flags that do not go
together, an output that would replace an input or an existing file) and 1
for bad data (a missing, unreadable or malformed track file, checkpoint or
config; a failed download; non-finite results). ``--debug`` (before or
after the subcommand) shows the traceback instead.
"""
import argparse
import importlib.metadata
import inspect
import json
import math
import os
import os.path as osp
import sys
import urllib.error
from typing import Any, Callable, Dict, List, NoReturn, Optional, Tuple

import torch

from metatra_pyg.datasets import registry
from metatra_pyg.scoring import (EVALUATE_CSV_COLUMNS, evaluate_folds,
                                 evaluation_csv, non_finite)


class CommandLineError(Exception):
    r"""A bad command line; :func:`main` prints it in one line and exits
    with code 2."""


def _usage_error(message: str) -> NoReturn:
    r"""Ends the command with a one-line error on stderr and exit code 2
    (a bad command line), without a traceback (see :func:`main`)."""
    raise CommandLineError(message)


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


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    # Shows "(default: ...)" where there is a default worth showing.
    def _get_help_string(self, action):
        if action.default in (None, False, [], argparse.SUPPRESS):
            return action.help
        return super()._get_help_string(action)


class ArgumentParser(argparse.ArgumentParser):
    r"""An :class:`argparse.ArgumentParser` whose errors (an unknown flag, a
    missing or bad value) are one line too: they raise
    :class:`CommandLineError`, which :func:`main` prints."""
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


def _fixed_folds(dataset: str) -> Optional[List[str]]:
    # The fold names of a dataset that has fixed ones, else None.
    try:
        return registry.folds(dataset)
    except ValueError:  # they depend on the data (your own files)
        return None


def _fold_help(with_all: bool) -> str:
    names = []
    for dataset in sorted(registry.DATASETS):
        folds = _fixed_folds(dataset)
        names.append(f'{dataset}: {", ".join(folds)}' if folds else
                     f'{dataset}: the domains of your files')
    return ('the held-out domain of --protocol loo'
            + (', or "all" (the default)' if with_all else ' (needed there)')
            + ' (' + '; '.join(names) + '); not with the other protocols, '
            'whose splits are fixed')


def _protocol_help() -> str:
    names = '; '.join(f'{d}: {", ".join(registry.protocols(d))}'
                      for d in sorted(registry.DATASETS))
    what = '; '.join(f'{name}: {text}' for name, text in
                     registry.PROTOCOL_DESCRIPTIONS.items())
    return (f'the protocol, by dataset ({names}). {what}').replace('%', '%%')


def _add_protocol_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--protocol', default=registry.LEAVE_ONE_OUT,
                   choices=sorted(registry.PROTOCOL_DESCRIPTIONS),
                   help=_protocol_help())


def _datasets_taking(option: str) -> List[str]:
    return [name for name in sorted(registry.DATASETS)
            if registry.accepted_options(name, {option: 1})]


def _add_dataset_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--dataset', default='eth_ucy',
                   choices=sorted(registry.DATASETS), help='the dataset')
    p.add_argument('--root', help='dataset folder (default: '
                   '$METATRA_DATA/<dataset> or datasets/<dataset>)')
    p.add_argument('--obs-len', type=positive_int,
                   help='observed steps (default: the dataset\'s)')
    p.add_argument('--pred-len', type=positive_int,
                   help='predicted steps (default: the dataset\'s)')
    p.add_argument('--unit', help='unit, for the datasets that offer '
                   'several (' + ', '.join(_datasets_taking('unit')) + ')')
    p.add_argument('--dt', type=positive_float,
                   help='seconds per step, for the datasets without a '
                   'fixed step (' + ', '.join(_datasets_taking('dt')) + ')')
    p.add_argument('--min-agents', type=positive_int,
                   help='fewest agents of a kept window (default: the '
                   'dataset\'s, 2 for most: the Social-GAN rule)')
    own = ', '.join(_datasets_taking('source_dt'))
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


#: The dataset flags, by constructor option.
DATASET_OPTIONS = ('obs_len', 'pred_len', 'unit', 'dt', 'min_agents',
                   'source_dt', 'classes', 'files', 'relations')
#: The dataset flags that domain_tables (stats, the folds of your files)
#: also takes.
TABLE_OPTIONS = ('unit', 'dt', 'source_dt', 'classes', 'files')


def _given_options(args, names) -> Dict:
    return {name: getattr(args, name, None) for name in names}


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--seed', type=seed_int, default=0,
                   help='seed of the sampling (and training)')
    p.add_argument('--threads', type=positive_int,
                   default=torch.get_num_threads(),
                   help='torch CPU threads')


def _add_device_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument('--device', type=device_name, default='cpu',
                   help='where the model runs: cpu, cuda (the current GPU), '
                   'cuda:N, or auto (a GPU when CUDA is available, else the '
                   'CPU); sampling on a GPU draws other samples than on the '
                   'CPU')


def _add_debug_arg(p: argparse.ArgumentParser,
                   default: Any = False) -> None:
    p.add_argument('--debug', action='store_true', default=default,
                   help='show the traceback of an error instead of one '
                   'line')


def _dataset_options(args) -> Dict:
    return registry.accepted_options(args.dataset,
                                     _given_options(args, DATASET_OPTIONS))


def _stats_options(args) -> Dict:
    # The options domain_tables takes (a subset of the dataset's); those
    # not given are the dataset's defaults (domain_tables of your own files
    # has none).
    given = _given_options(args, TABLE_OPTIONS)
    taken = registry.accepted_options(args.dataset, dict.fromkeys(given, 0))
    return {k: registry.default_option(args.dataset, k) if given[k] is None
            else given[k] for k in taken}


def _root(args) -> str:
    return args.root or registry.default_root(args.dataset)


def _check_dataset_args(args) -> None:
    r"""Usage errors of the dataset flags, found without reading data: a
    flag the dataset does not take (e.g. :obj:`--dt` where the step is
    fixed), a unit it does not offer, an unknown fold name."""
    given = _given_options(args, DATASET_OPTIONS)
    taken = registry.accepted_options(args.dataset, given)
    for option, value in given.items():
        if value is not None and option not in taken:
            flag = '--' + {'classes': 'class-map'}.get(
                option, option.replace('_', '-'))
            what = {'dt': 'a fixed step', 'unit': 'a fixed unit'}.get(
                option, f'no {flag}')
            _usage_error(f'{flag}: the dataset {args.dataset} has {what}; '
                         f'{flag} is for '
                         f'{", ".join(_datasets_taking(option))}')
    units = getattr(registry.dataset_class(args.dataset), 'units', None)
    if args.unit is not None and units and args.unit not in units:
        _usage_error(f'--unit {args.unit!r} is not a unit of '
                     f'{args.dataset}; choose from {", ".join(units)}')
    protocol = getattr(args, 'protocol', registry.LEAVE_ONE_OUT)
    choices = registry.protocols(args.dataset)
    if protocol not in choices:
        _usage_error(f'--protocol {protocol!r} is not a protocol of '
                     f'{args.dataset}; choose from {", ".join(choices)}')
    if not hasattr(args, 'fold') or getattr(args, 'print_config', False):
        return
    fold = args.fold
    if protocol != registry.LEAVE_ONE_OUT:
        if fold is not None:
            _usage_error(f'--fold: the {protocol} protocol of '
                         f'{args.dataset} has fixed splits, no folds; leave '
                         f'out --fold, or give --protocol '
                         f'{registry.LEAVE_ONE_OUT}')
        return
    if fold is None:
        if args.command == 'evaluate':
            return  # every fold
        _usage_error(f'{args.command} needs one --fold (the held-out domain '
                     f'of --protocol {registry.LEAVE_ONE_OUT})')
    if fold == 'all' and args.command != 'evaluate':
        _usage_error(f'{args.command} needs one --fold, not "all"')
    folds = _fixed_folds(args.dataset)
    if folds is not None and fold != 'all':
        _check_fold(args, folds)


def _check_fold(args, folds: List[str]) -> None:
    if args.fold not in folds:
        choices = folds + (['all'] if args.command == 'evaluate' else [])
        _usage_error(f'--fold {args.fold!r} is not a domain of '
                     f'{args.dataset}; choose from {", ".join(choices)}')


def _folds(args) -> List[Optional[str]]:
    # The folds to run: [None] under a standard protocol.
    if args.protocol != registry.LEAVE_ONE_OUT:
        return [None]
    all_folds = registry.folds(args.dataset, _root(args),
                               _stats_options(args))
    if args.fold in (None, 'all'):
        return all_folds
    _check_fold(args, all_folds)
    return [args.fold]


def _counts(dataset) -> str:
    return f'{len(dataset)} windows, {dataset.num_agents()} agents'


def _check_outputs(outputs: Dict[str, Optional[str]],
                   protected: Dict[str, Optional[str]],
                   overwrite: bool, root: Optional[str] = None) -> None:
    r"""Usage errors of output files (by flag): two flags naming the same
    file, an output that is a protected file (an input, the checkpoint),
    a folder, a file under the dataset folder :obj:`root`, or an existing
    file without :obj:`overwrite`."""
    from metatra_pyg.predict import check_output_path
    given = [(flag, path) for flag, path in outputs.items()
             if path is not None]
    for i, (flag, path) in enumerate(given):
        for other, other_path in given[i + 1:]:
            if osp.realpath(path) == osp.realpath(other_path):
                _usage_error(f'{flag} and {other} name the same file '
                             f'{path}')
        if root is not None and osp.isfile(path):
            real, data = osp.realpath(path), osp.realpath(root)
            if real.startswith(data.rstrip(os.sep) + os.sep):
                _usage_error(f'{flag}: the output {path} is a file in the '
                             f'dataset folder {root}; refusing to '
                             f'overwrite it')
        try:
            check_output_path(path, protected, overwrite=overwrite)
        except ValueError as e:
            _usage_error(f'{flag}: {e}')


def _check_out_folder(flag: str, path: str) -> None:
    if osp.exists(path) and not osp.isdir(path):
        _usage_error(f'{flag} {path} is a file, not a folder')


def _check_args(args) -> None:
    r"""The usage errors that argparse cannot see: flags that do not go
    together or that the dataset does not take, unknown folds, outputs
    that would replace files."""
    if hasattr(args, 'dataset'):
        _check_dataset_args(args)
    if getattr(args, 'checkpoint', None) is not None:
        args.checkpoint = _checkpoint_file(args.checkpoint)
    if args.command == 'train' and args.out is None and \
            not args.print_config:
        _usage_error('train needs --out (the run folder), unless '
                     '--print-config')
    if args.command == 'train' and args.method != 'erm' and \
            args.data_shards is not None:
        _usage_error('--data-shards is for --method erm (MGTP spreads its '
                     'parallel paths, --C, over the processes)')
    if args.command in ('evaluate', 'plot') and (
            args.baseline is None) == (args.checkpoint is None):
        _usage_error('give exactly one of --baseline, --checkpoint')
    for flag in ('out', 'data_root'):
        if args.command in ('train', 'plot', 'stats', 'demo') and \
                getattr(args, flag, None) is not None:
            _check_out_folder('--' + flag.replace('_', '-'),
                              getattr(args, flag))
    if args.command == 'stats':
        for option in DATASET_OPTIONS:
            if option not in TABLE_OPTIONS and \
                    getattr(args, option, None) is not None:
                flag = '--' + option.replace('_', '-')
                _usage_error(f'{flag}: stats describes the raw tracks, not '
                             f'windows or scene graphs; leave out {flag}')
        _check_outputs({f'--out ({kind})': path for kind, path in
                        _stats_outputs(args).items()}, {}, args.overwrite,
                       _root(args))
    if args.command == 'evaluate':
        _check_outputs({'--json': args.json, '--csv': args.csv},
                       {'--checkpoint': args.checkpoint}, args.overwrite,
                       _root(args))
    if args.command == 'predict':
        _check_outputs({'--output': args.output},
                       {'--input': args.input,
                        '--checkpoint': args.checkpoint}, args.overwrite)


def _checkpoint_file(name_or_path: str) -> str:
    r"""The checkpoint file of :obj:`--checkpoint`: a path, or the verified
    local file of a pretrained model's name (:mod:`metatra_pyg.pretrained`);
    an unknown model name is a usage error."""
    from metatra_pyg.pretrained import UnknownModelError, checkpoint_path
    try:
        return checkpoint_path(name_or_path)
    except UnknownModelError as e:
        _usage_error(f'--checkpoint: {e}')


def _predictor(args) -> Tuple[torch.nn.Module, Dict]:
    r"""The model of :obj:`--checkpoint` or :obj:`--baseline`, and the
    dataset options to score it with: the command line's, on top of those
    the checkpoint was trained with when it names the same dataset, or of
    its window lengths and step (those the dataset takes) when it names
    another one. The
    checkpoint's :obj:`extra` is left in :obj:`args.trained` (:obj:`None`
    for a baseline)."""
    args.trained = None
    if (args.baseline is None) == (args.checkpoint is None):
        _usage_error('give exactly one of --baseline, --checkpoint')
    options = _dataset_options(args)
    if args.checkpoint:
        from metatra_pyg.checkpoint import load_checkpoint, load_model
        model = load_model(args.checkpoint)
        extra = load_checkpoint(args.checkpoint).get('extra', {})
        args.trained = extra if isinstance(extra, dict) else {}
        if isinstance(extra, dict) and extra.get('dataset') == args.dataset:
            options = {**extra.get('options', {}), **options}
        elif isinstance(extra, dict):  # a transfer: the model's windows
            window = {'obs_len': getattr(model, 'obs_len', None),
                      'pred_len': getattr(model, 'pred_len', None),
                      'dt': (extra.get('protocol') or {}).get('dt')}
            options = {**registry.accepted_options(args.dataset, window),
                       **options}
        return model, options
    from metatra_pyg.models.baselines import CVMS, ConstantVelocity
    pred_len = args.pred_len or registry.default_option(args.dataset,
                                                        'pred_len')
    if args.baseline == 'cv':
        return ConstantVelocity(pred_len), options
    return CVMS(pred_len, args.sigma), options


def _model_defaults(model_cls: type) -> Dict[str, Any]:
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
           'model': {**_model_defaults(getattr(models, config['backbone'])),
                     **config['model']}}
    for section, cls in (('train', TrainConfig), ('mgtp', MGTPConfig)):
        out[section] = {k: v for k, v in dataclasses.asdict(
            cls(**config[section])).items() if k not in FLAG_OPTIONS}
    out['augment'] = {'rotate': False, 'flip': False, 'scale': None,
                      **config['augment']}
    return out


def _load_config(path: Optional[str]) -> Dict:
    r"""The run config of :obj:`--config` (:obj:`None`: the defaults),
    with one-line errors naming the file and the line (bad JSON), section
    or key (unknown, or a value of the wrong type)."""
    import dataclasses

    from metatra_pyg import models
    from metatra_pyg.experiment import DEFAULT_CONFIG, merge_config
    from metatra_pyg.meta.mgtp import MGTPConfig
    from metatra_pyg.train import TrainConfig
    if path is None:
        return merge_config()
    where = f'--config {path}'
    if osp.isdir(path):
        raise IsADirectoryError(f'{where}: is a folder, not a JSON file')
    if not osp.isfile(path):
        raise FileNotFoundError(f'{where}: no such file')
    try:
        with open(path, encoding='utf-8-sig') as f:
            text = f.read()
    except UnicodeDecodeError:
        raise ValueError(f'{where}: not UTF-8 text') from None
    try:
        override = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f'{path}:{e.lineno}:{e.colno}: not valid JSON '
                         f'({e.msg})') from None
    sections = sorted(DEFAULT_CONFIG)
    if not isinstance(override, dict):
        raise ValueError(f'{where}: a run config is a JSON object of the '
                         f'sections {", ".join(sections)}, not a '
                         f'{type(override).__name__}')
    backbone = override.get('backbone', DEFAULT_CONFIG['backbone'])
    model_cls = getattr(models, backbone, None) if isinstance(
        backbone, str) else None
    if not isinstance(model_cls, type) or not issubclass(
            model_cls, torch.nn.Module):
        raise ValueError(f'{where}: unknown backbone {backbone!r}; '
                         f'expected "MetaTra" or "LSTMCVAE"')
    model_keys = _model_defaults(model_cls)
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


def _stats_outputs(args) -> Dict[str, str]:
    # The files of stats by what they are: per domain under loo (the file
    # names of before), per split otherwise.
    name = args.dataset if args.protocol == registry.LEAVE_ONE_OUT else \
        f'{args.dataset}_{args.protocol}'
    return {kind: osp.join(args.out, f'{name}_stats.{kind}')
            for kind in ('json', 'png')}


def cmd_stats(args) -> None:
    from metatra_pyg import stats
    tables = registry.protocol_tables(args.dataset, _root(args),
                                      args.protocol, **_stats_options(args))
    result = stats.domain_statistics(tables)
    per_domain = args.protocol == registry.LEAVE_ONE_OUT
    print(stats.format_table(result, 'domain' if per_domain else 'split'))
    _check_args(args)  # again: the files may have changed meanwhile
    os.makedirs(args.out, exist_ok=True)
    paths = _stats_outputs(args)
    stats.save_statistics(result, paths['json'])
    title = args.dataset if per_domain else \
        f'{args.dataset}, {args.protocol} splits'
    stats.plot_statistics(result, paths['png'], title=title)
    for path in paths.values():
        print(f'wrote {path}', file=sys.stderr)


def cmd_evaluate(args) -> None:
    from metatra_pyg.atomic import atomic_write
    torch.set_num_threads(args.threads)
    model, options = _predictor(args)
    k = args.k if args.k is not None else (1 if args.baseline == 'cv'
                                           else 20)
    result = evaluate_folds(args.dataset, _root(args), _folds(args), model,
                            k, options, args.reduction, args.horizons,
                            args.batch_size, args.seed,
                            progress=sys.stderr.isatty(), check_finite=True,
                            protocol=args.protocol, device=args.device,
                            trained=args.trained)
    result['model'] = repr(model)
    if args.checkpoint:
        result['checkpoint'] = args.checkpoint
    found = non_finite(result)
    if found:
        raise FloatingPointError(f'{found[0]} is {found[1]}; nothing was '
                                 f'written')
    text = json.dumps(result, indent=1, allow_nan=False)
    outputs = {'--json': (args.json, text + '\n'),
               '--csv': (args.csv, evaluation_csv(result))}
    if args.json is None and args.csv is None:
        print(text)
        return
    _check_args(args)  # again: the files may have changed meanwhile
    for flag, (path, content) in outputs.items():
        if path is not None:
            data = content.encode()
            atomic_write(osp.realpath(path), lambda f: f.write(data))
            print(f'wrote {path}', file=sys.stderr)


def cmd_train(args) -> None:
    from metatra_pyg.experiment import with_budget
    config = _load_config(args.config)
    if args.epochs is not None:
        config['train']['epochs'] = args.epochs
    if args.data_shards is not None:
        config['train']['data_shards'] = args.data_shards
    mgtp = {'first_order': args.first_order, 'paths': args.C,
            'serial_steps': args.J, 'outer_steps': args.outer_steps,
            'metamix': args.metamix}
    config['mgtp'].update({k: v for k, v in mgtp.items() if v is not None})
    if args.max_seconds is not None:
        config = with_budget(config, args.method, args.max_seconds)
    if args.print_config:
        print(json.dumps(effective_config(config), indent=1))
        return
    from metatra_pyg.process_group import launched_by_torchrun
    if launched_by_torchrun():
        _train_distributed(args, config)
        return
    _train(args, config)


def _train(args, config: Dict, device: Optional[str] = None,
           processes: Optional[Dict] = None) -> None:
    r"""Runs :func:`~metatra_pyg.experiment.train_fold` for :obj:`train`
    (in one process of several with :obj:`processes`, the
    :obj:`paths`/:obj:`shards` of :func:`_train_distributed`; only the
    first one prints)."""
    from metatra_pyg.experiment import train_fold
    processes = processes or {}
    main = all(getattr(p, 'is_main', True) for p in processes.values())
    (fold, ) = _folds(args)
    options = _dataset_options(args)
    # Built (and cached) here to print the counts; train_fold loads them.
    train_set, val_set, _ = registry.protocol_splits(
        args.dataset, _root(args), args.protocol, fold, **options)
    if main:
        print(f'{registry.fold_label(fold, args.protocol)}: train '
              f'{_counts(train_set)} ({", ".join(train_set.domains)}); val '
              f'{_counts(val_set)}', file=sys.stderr)
    del train_set, val_set
    # Under a standard protocol the fold is None: the dataset's fixed
    # splits (its constructor without target).
    history = train_fold(args.dataset, _root(args), fold, args.out, config,
                         method=args.method, seed=args.seed,
                         threads=args.threads, options=options,
                         init=args.init, device=device or args.device,
                         progress=main, **processes)
    if not main:
        return
    step = 'epoch' if args.method == 'erm' else 'step'
    print(f'best {step} {history["best_" + step]}: source-val minADE '
          f'{history["best_val_minADE"]:.3f}; checkpoint '
          f'{osp.join(args.out, "best.pt")}', file=sys.stderr)


def _train_distributed(args, config: Dict) -> None:
    r"""``train`` as one of the processes of a :obj:`torchrun` launch:
    data-parallel ERM (:class:`~metatra_pyg.train.DistributedShards`; at
    least one data shard per process) or MGTP's parallel paths
    (:class:`~metatra_pyg.meta.distributed.DistributedPaths`)."""
    import torch.distributed as dist

    from metatra_pyg.meta.distributed import DistributedPaths
    from metatra_pyg.meta.mgtp import MGTPConfig
    from metatra_pyg.process_group import init_distributed
    from metatra_pyg.train import DistributedShards
    device = init_distributed(device=args.device)
    try:
        world = dist.get_world_size()
        if args.method == 'erm':
            shards = config['train'].get('data_shards', 1)
            if shards < world:
                if args.data_shards is not None:
                    _usage_error(f'--data-shards {shards}: {world} '
                                 f'processes need at least {world}')
                config['train']['data_shards'] = shards = world
            processes = {'shards': DistributedShards(shards)}
        else:
            processes = {'paths': DistributedPaths(config['mgtp'].get(
                'paths', MGTPConfig.paths))}
        _train(args, config, str(device), processes)
    finally:
        dist.destroy_process_group()


def cmd_demo(args) -> None:
    from metatra_pyg.demo import run_demo
    torch.set_num_threads(args.threads)
    run_demo(args.out, target=args.target, epochs=args.epochs,
             seed=args.seed, data_root=args.data_root)


def cmd_predict(args) -> None:
    from metatra_pyg.predict import predict_tracks, write_prediction_csv
    torch.set_num_threads(args.threads)
    result = predict_tracks(args.checkpoint, args.input, k=args.k,
                            all_windows=args.all_windows, seed=args.seed,
                            device=args.device, source_dt=args.source_dt,
                            classes=args.classes)
    _check_args(args)  # again: the files may have changed meanwhile
    write_prediction_csv(result, args.output)
    print(f'wrote {args.output}: {len(result.scenes)} window(s), '
          f'{result.prediction.num_agents} agent prediction(s), K={args.k}',
          file=sys.stderr)


def cmd_plot(args) -> None:
    from metatra_pyg.predict import plot_predictions
    torch.set_num_threads(args.threads)
    model, options = _predictor(args)
    (fold, ) = _folds(args)
    name = registry.fold_label(fold, args.protocol)
    test = registry.protocol_test_split(args.dataset, _root(args),
                                        args.protocol, fold, **options)
    if args.index is not None:
        if not 0 <= args.index < len(test):
            _usage_error(f'--index {args.index} is outside the {len(test)} '
                         f'test scenes of {name}')
        indices = [args.index]
    else:
        indices = torch.linspace(0, len(test) - 1, min(args.num, len(test))
                                 ).round().long().unique().tolist()
    print(f'{name}: test {_counts(test)}', file=sys.stderr)
    paths = plot_predictions(model, [test[i] for i in indices],
                             [f'{name}_{i:05d}' for i in indices], args.out,
                             k=args.k, seed=args.seed)
    for path in paths:
        print(f'wrote {path}', file=sys.stderr)


CHECKPOINT_HELP = ('a trained model (best.pt), or the name of a pretrained '
                   'model, e.g. eth_ucy/zara1 (see metatra-pyg models)')


def cmd_models(args) -> None:
    from metatra_pyg.pretrained import available_models, models_table
    print(models_table(list(available_models().values())))


def _subcommand(sub, name: str, help: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help, description=help,
                       formatter_class=_HelpFormatter)
    _add_debug_arg(p, default=argparse.SUPPRESS)  # the global one's value
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog='metatra-pyg', description='Domain-generalizing multi-agent '
        'trajectory prediction on PyTorch Geometric. Errors are one line '
        '(exit code 2: a bad command line, 1: bad data); --debug shows '
        'the traceback.', formatter_class=_HelpFormatter)
    parser.add_argument('--version', action='version',
                        version=f'%(prog)s {package_version()}')
    _add_debug_arg(parser)
    sub = parser.add_subparsers(dest='command', required=True,
                                metavar='command')

    p = _subcommand(sub, 'stats', 'density, speed and acceleration per '
                    'domain (table + bar plot PNG)')
    _add_dataset_args(p)
    _add_protocol_arg(p)
    p.add_argument('--out', default='reports/stats',
                   help='folder for the JSON and PNG (per domain under '
                   '--protocol loo, per split under the others)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the JSON and PNG files if they exist')
    p.set_defaults(func=cmd_stats)

    p = _subcommand(sub, 'evaluate', 'best-of-K minADE/minFDE on the '
                    'test split of a protocol: the held-out domain(s) of the '
                    'leave-one-out protocol, or a fixed test split; only '
                    'the test split is built')
    _add_dataset_args(p)
    _add_protocol_arg(p)
    p.add_argument('--fold', help=_fold_help(True))
    p.add_argument('--baseline', choices=['cv', 'cvm-s'],
                   help='score a baseline (constant velocity, CVM-S)')
    p.add_argument('--checkpoint', help=CHECKPOINT_HELP)
    p.add_argument('--k', type=positive_int,
                   help='samples per agent (default: 1 for cv, 20 otherwise)')
    p.add_argument('--sigma', type=non_negative_float, default=25.0,
                   help='CVM-S heading noise in degrees')
    p.add_argument('--reduction', default='agent',
                   choices=['agent', 'scene', 'fde'],
                   help='minimum per agent, per scene, or the FDE-selected '
                   'sample')
    p.add_argument('--horizons', type=positive_float, nargs='*', default=[],
                   help='also report these horizons (seconds)')
    p.add_argument('--batch-size', type=positive_int, default=256,
                   help='scenes per batch')
    _add_run_args(p)
    _add_device_arg(p)
    p.add_argument('--json', help='write the results here (default: to '
                   'stdout, unless --csv is given)')
    p.add_argument('--csv', help='write one row per fold here ('
                   + ','.join(EVALUATE_CSV_COLUMNS) + '; with several '
                   'folds also an "average" row)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the --json and --csv files if they exist')
    p.set_defaults(func=cmd_evaluate)

    p = _subcommand(sub, 'train', 'train MetaTra on the train split of a '
                    'protocol: the source domains of one fold, or a fixed '
                    'train split (resumes from --out)')
    _add_dataset_args(p)
    _add_protocol_arg(p)
    p.add_argument('--fold', help=_fold_help(False))
    p.add_argument('--out', help='run folder (required, unless '
                   '--print-config)')
    p.add_argument('--config', help='JSON run config (see '
                   'metatra_pyg.experiment.DEFAULT_CONFIG; without it, '
                   'the README\'s recipe, metatra_pyg/configs/default.json)')
    p.add_argument('--print-config', action='store_true',
                   help='print the effective run config as JSON (the '
                   'defaults, --config and the flags that override it, '
                   'every option spelled out; --seed and --threads apart) '
                   'and exit')
    p.add_argument('--method', default='erm', choices=['erm', 'mgtp'],
                   help='plain training on the union of the source domains, '
                   'or MGTP meta-learning')
    p.add_argument('--epochs', type=positive_int,
                   help='override train.epochs (erm)')
    p.add_argument('--outer-steps', type=positive_int,
                   help='override mgtp.outer_steps (mgtp)')
    p.add_argument('--first-order', action='store_true', default=None,
                   help='drop the second-order term (mgtp)')
    p.add_argument('--C', type=positive_int, help='parallel paths (mgtp)')
    p.add_argument('--J', type=positive_int,
                   help='serial updates per path (mgtp)')
    p.add_argument('--metamix', choices=['paper', 'convex', 'off'],
                   help='latent mixup of the meta-test batch (mgtp)')
    p.add_argument('--max-seconds', type=positive_float,
                   help='budget of training CPU seconds (compare methods '
                   'at equal compute)')
    p.add_argument('--init', help='start from the weights of this '
                   'checkpoint (a run on the same fold)')
    p.add_argument('--data-shards', type=positive_int,
                   help='override train.data_shards (erm): shards of every '
                   'batch, each with its own seed; under torchrun at least '
                   'the number of processes (by default that number)')
    _add_run_args(p)
    _add_device_arg(p)
    p.set_defaults(func=cmd_train)

    from metatra_pyg.datasets.synthetic import DOMAINS
    p = _subcommand(sub, 'demo', 'end to end on the built-in synthetic '
                    'domains; writes a report folder')
    p.add_argument('--out', default='reports/demo', help='report folder')
    p.add_argument('--target', default='erratic', choices=list(DOMAINS),
                   help='the synthetic domain held out as unseen')
    p.add_argument('--epochs', type=positive_int, default=6,
                   help='training epochs')
    p.add_argument('--data-root', default='datasets/synthetic',
                   help='cache of the generated scenes')
    _add_run_args(p)
    p.set_defaults(func=cmd_demo)

    p = _subcommand(sub, 'predict', 'K futures of the agents of a tracks '
                    'CSV (frame,agent,x,y[,class]) with a trained model')
    p.add_argument('--checkpoint', required=True, help=CHECKPOINT_HELP)
    p.add_argument('--input', required=True,
                   help='track file: CSV with a header (frame or time, '
                   'agent, x, y[, class]) or whitespace-separated frame '
                   'agent x y [class] without one')
    p.add_argument('--output', required=True,
                   help='CSV of window_start,agent,sample,step,frame,x,y '
                   '(never the input or the checkpoint)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the output file if it exists')
    p.add_argument('--k', type=positive_int, default=20,
                   help='samples per agent')
    p.add_argument('--all-windows', action='store_true',
                   help='predict from every window, not only the last '
                   'obs_len frames')
    p.add_argument('--source-dt', type=positive_float,
                   help='seconds per unit of the frame column: resample '
                   'the tracks to the model\'s step (default: a time '
                   'column is in seconds; integer frames more than 1 apart '
                   'are taken as one model step apart)')
    p.add_argument('--class-map', type=class_map, dest='classes',
                   metavar='LABEL=TYPE,...',
                   help='node type of each label of the class column '
                   '(default: the labels are the model\'s node types)')
    _add_run_args(p)
    _add_device_arg(p)
    p.set_defaults(func=cmd_predict)

    p = _subcommand(sub, 'plot', 'PNGs of test scenes of a fold: past, K '
                    'predictions and ground truth')
    _add_dataset_args(p)
    _add_protocol_arg(p)
    p.add_argument('--fold', help=_fold_help(False))
    p.add_argument('--checkpoint', help=CHECKPOINT_HELP)
    p.add_argument('--baseline', choices=['cv', 'cvm-s'],
                   help='plot a baseline (constant velocity, CVM-S)')
    p.add_argument('--sigma', type=non_negative_float, default=25.0,
                   help='CVM-S heading noise in degrees')
    which = p.add_mutually_exclusive_group()
    which.add_argument('--index', type=non_negative_int,
                       help='plot this test scene')
    which.add_argument('--num', type=positive_int, default=4,
                       help='plot this many evenly spaced test scenes')
    p.add_argument('--k', type=positive_int, default=20,
                   help='samples per agent')
    p.add_argument('--out', required=True, help='folder of the PNGs')
    _add_run_args(p)
    p.set_defaults(func=cmd_plot)

    p = _subcommand(sub, 'models', 'the pretrained models that '
                    '--checkpoint takes by name: those shipped with the '
                    'package and those of the manifests in $METATRA_MODELS '
                    '(JSON files, separated by ' + repr(os.pathsep) + ')')
    p.set_defaults(func=cmd_models)
    return parser


def error_message(error: BaseException) -> str:
    r"""The one-line text of an error: the message of a :obj:`KeyError`
    without the quotes of its repr, :obj:`<file>: <reason>` for an
    :class:`OSError` of a file, the line and column of a JSON error; the
    lines of a multi-line message joined."""
    if isinstance(error, KeyError) and len(error.args) == 1 and \
            isinstance(error.args[0], str):
        text = error.args[0]
    elif isinstance(error, json.JSONDecodeError):
        text = (f'not valid JSON at line {error.lineno}, column '
                f'{error.colno} ({error.msg})')
    elif isinstance(error, urllib.error.URLError):
        text = f'download failed ({error.reason})'
    elif isinstance(error, OSError) and error.filename is not None and \
            error.strerror:
        text = f'{error.filename}: {error.strerror}'
        if error.filename2 is not None:
            text += f' ({error.filename2})'
    else:
        text = str(error)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return ' '.join(lines) or type(error).__name__


#: Errors of bad data, printed by their message alone; any other error
#: also names its type.
DATA_ERRORS = (ValueError, KeyError, OSError, FloatingPointError)


def main(argv: Optional[List[str]] = None) -> None:
    r"""Runs the command line :obj:`argv` (default: :obj:`sys.argv[1:]`).

    An error ends it with one line on stderr and :class:`SystemExit`: code
    2 for a bad command line, 1 for bad data; with :obj:`--debug` the
    error is raised instead (a traceback).
    """
    args = None
    try:
        args = build_parser().parse_args(argv)
        _check_args(args)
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
            text += (f'; without network, put the {args.dataset} files '
                     f'under --root {_root(args)} (see its README)')
        elif not isinstance(e, (CommandLineError, ) + DATA_ERRORS):
            text = (f'{type(e).__name__}: {text} (unexpected; --debug shows '
                    f'the traceback)')
        print(f'error: {text}', file=sys.stderr)
        raise SystemExit(2 if isinstance(e, CommandLineError) else 1) \
            from None


if __name__ == '__main__':
    main()
