r"""The usage errors that argparse cannot see (flags that do not go
together or that the dataset does not take, unknown folds, outputs that
would replace files) and the dataset options the flags give."""
import os
import os.path as osp
from typing import Dict, List, Optional

from metatra_pyg.cli.arguments import TABLE_OPTIONS
from metatra_pyg.cli.catalog import (DATASET_OPTIONS, datasets_taking,
                                     fixed_folds)
from metatra_pyg.cli.errors import usage_error
from metatra_pyg.datasets import registry


def given_options(args, names) -> Dict:
    return {name: getattr(args, name, None) for name in names}


def dataset_options(args) -> Dict:
    return registry.accepted_options(args.dataset,
                                     given_options(args, DATASET_OPTIONS))


def stats_options(args) -> Dict:
    # The options domain_tables takes (a subset of the dataset's); those
    # not given are the dataset's defaults (domain_tables of your own files
    # has none).
    given = given_options(args, TABLE_OPTIONS)
    taken = registry.accepted_options(args.dataset, dict.fromkeys(given, 0))
    return {k: registry.default_option(args.dataset, k) if given[k] is None
            else given[k] for k in taken}


def dataset_root(args) -> str:
    return args.root or registry.default_root(args.dataset)


def check_dataset_args(args) -> None:
    r"""Usage errors of the dataset flags, found without reading data: a
    flag the dataset does not take (e.g. :obj:`--dt` where the step is
    fixed), a unit it does not offer, an unknown fold name."""
    given = given_options(args, DATASET_OPTIONS)
    taken = registry.accepted_options(args.dataset, given)
    for option, value in given.items():
        if value is not None and option not in taken:
            flag = '--' + {'classes': 'class-map'}.get(
                option, option.replace('_', '-'))
            what = {'dt': 'a fixed step', 'unit': 'a fixed unit'}.get(
                option, f'no {flag}')
            usage_error(f'{flag}: the dataset {args.dataset} has {what}; '
                        f'{flag} is for '
                        f'{", ".join(datasets_taking(option))}')
    units = getattr(registry.dataset_class(args.dataset), 'units', None)
    if args.unit is not None and units and args.unit not in units:
        usage_error(f'--unit {args.unit!r} is not a unit of '
                    f'{args.dataset}; choose from {", ".join(units)}')
    protocol = getattr(args, 'protocol', registry.LEAVE_ONE_OUT)
    choices = registry.protocols(args.dataset)
    if protocol not in choices:
        usage_error(f'--protocol {protocol!r} is not a protocol of '
                    f'{args.dataset}; choose from {", ".join(choices)}')
    if not hasattr(args, 'fold') or getattr(args, 'print_config', False):
        return
    fold = args.fold
    if protocol != registry.LEAVE_ONE_OUT:
        if fold is not None:
            usage_error(f'--fold: the {protocol} protocol of '
                        f'{args.dataset} has fixed splits, no folds; leave '
                        f'out --fold, or give --protocol '
                        f'{registry.LEAVE_ONE_OUT}')
        return
    if fold is None:
        if args.command == 'evaluate':
            return  # every fold
        usage_error(f'{args.command} needs one --fold (the held-out domain '
                    f'of --protocol {registry.LEAVE_ONE_OUT})')
    if fold == 'all' and args.command != 'evaluate':
        usage_error(f'{args.command} needs one --fold, not "all"')
    folds = fixed_folds(args.dataset)
    if folds is not None and fold != 'all':
        check_fold(args, folds)


def check_fold(args, folds: List[str]) -> None:
    if args.fold not in folds:
        choices = folds + (['all'] if args.command == 'evaluate' else [])
        usage_error(f'--fold {args.fold!r} is not a domain of '
                    f'{args.dataset}; choose from {", ".join(choices)}')


def folds_to_run(args) -> List[Optional[str]]:
    # The folds to run: [None] under a standard protocol.
    if args.protocol != registry.LEAVE_ONE_OUT:
        return [None]
    all_folds = registry.folds(args.dataset, dataset_root(args),
                               stats_options(args))
    if args.fold in (None, 'all'):
        return all_folds
    check_fold(args, all_folds)
    return [args.fold]


def check_outputs(outputs: Dict[str, Optional[str]],
                  protected: Dict[str, Optional[str]],
                  overwrite: bool, root: Optional[str] = None) -> None:
    r"""Usage errors of output files (by flag): two flags naming the same
    file, an output that is a protected file (an input, the checkpoint),
    a folder, a file under the dataset folder :obj:`root`, or an existing
    file without :obj:`overwrite`."""
    from metatra_pyg.apps.prediction_files import check_output_path
    given = [(flag, path) for flag, path in outputs.items()
             if path is not None]
    for i, (flag, path) in enumerate(given):
        for other, other_path in given[i + 1:]:
            if osp.realpath(path) == osp.realpath(other_path):
                usage_error(f'{flag} and {other} name the same file '
                            f'{path}')
        if root is not None and osp.isfile(path):
            real, data = osp.realpath(path), osp.realpath(root)
            if real.startswith(data.rstrip(os.sep) + os.sep):
                usage_error(f'{flag}: the output {path} is a file in the '
                            f'dataset folder {root}; refusing to '
                            f'overwrite it')
        try:
            check_output_path(path, protected, overwrite=overwrite)
        except ValueError as e:
            usage_error(f'{flag}: {e}')


def check_out_folder(flag: str, path: str) -> None:
    if osp.exists(path) and not osp.isdir(path):
        usage_error(f'{flag} {path} is a file, not a folder')


def stats_outputs(args) -> Dict[str, str]:
    # The files of stats by what they are: per domain under loo (the file
    # names of before), per split otherwise.
    name = args.dataset if args.protocol == registry.LEAVE_ONE_OUT else \
        f'{args.dataset}_{args.protocol}'
    return {kind: osp.join(args.out, f'{name}_stats.{kind}')
            for kind in ('json', 'png')}


def check_args(args) -> None:
    r"""The usage errors that argparse cannot see: flags that do not go
    together or that the dataset does not take, unknown folds, outputs
    that would replace files."""
    if hasattr(args, 'threads') and args.threads is None:
        import torch
        args.threads = torch.get_num_threads()
    if hasattr(args, 'dataset'):
        check_dataset_args(args)
    if getattr(args, 'checkpoint', None) is not None:
        args.checkpoint = checkpoint_file(args.checkpoint)
    if args.command == 'train' and args.out is None and \
            not args.print_config:
        usage_error('train needs --out (the run folder), unless '
                    '--print-config')
    if args.command == 'train' and args.method != 'erm' and \
            args.data_shards is not None:
        usage_error('--data-shards is for --method erm (MGTP spreads its '
                    'parallel paths, --C, over the processes)')
    if args.command in ('evaluate', 'plot') and (
            args.baseline is None) == (args.checkpoint is None):
        usage_error('give exactly one of --baseline, --checkpoint')
    check_flags_apply(args)
    if args.command == 'train' and args.init is not None and \
            args.out is not None:
        from metatra_pyg.atomic import same_file
        for name in ('best.pt', 'last.pt'):
            if same_file(args.init, osp.join(args.out, name)):
                usage_error(f'--init {args.init} is the {name} that '
                            f'training in --out {args.out} replaces; copy '
                            f'it elsewhere first, or use another --out')
    for flag in ('out', 'data_root', 'plot'):  # output folders
        if getattr(args, flag, None) is not None:
            check_out_folder('--' + flag.replace('_', '-'),
                             getattr(args, flag))
    if args.command == 'stats':
        for option in DATASET_OPTIONS:
            if option not in TABLE_OPTIONS and \
                    getattr(args, option, None) is not None:
                flag = '--' + option.replace('_', '-')
                usage_error(f'{flag}: stats describes the raw tracks, not '
                            f'windows or scene graphs; leave out {flag}')
        check_outputs({f'--out ({kind})': path for kind, path in
                       stats_outputs(args).items()}, {}, args.overwrite,
                      dataset_root(args))
    if args.command == 'demo':
        from metatra_pyg.apps.demo import REPORT_FILES
        check_outputs({f'--out ({name})': osp.join(args.out, name)
                       for name in REPORT_FILES}, {}, args.overwrite)
    if args.command == 'evaluate':
        check_outputs({'--json': args.json, '--csv': args.csv},
                      {'--checkpoint': args.checkpoint}, args.overwrite,
                      dataset_root(args))
    if args.command == 'predict':
        check_outputs({'--output': args.output},
                      {'--input': args.input,
                       '--checkpoint': args.checkpoint}, args.overwrite)


#: The flags of train that only MGTP takes, by their args name.
MGTP_FLAGS = ('outer_steps', 'first_order', 'C', 'J', 'metamix')


def check_flags_apply(args) -> None:
    r"""Usage errors of flags given where they change nothing: the CVM-S
    noise without :obj:`--baseline cvm-s`, :obj:`--k` with the
    deterministic cv baseline, MGTP's flags with :obj:`--method erm` (and
    :obj:`--epochs` with MGTP), :obj:`--eth-test-scale` on a fold other
    than eth."""
    baseline = getattr(args, 'baseline', None)
    if getattr(args, 'sigma', None) is not None and baseline != 'cvm-s':
        usage_error('--sigma is the noise of --baseline cvm-s; leave it '
                    'out' + (' with --checkpoint' if baseline is None else
                             f' with --baseline {baseline}'))
    if baseline == 'cv' and getattr(args, 'k', None) is not None:
        usage_error('--k: the cv baseline is deterministic (one sample); '
                    'leave out --k')
    if args.command == 'train':
        if args.method == 'erm':
            given = [name for name in MGTP_FLAGS
                     if getattr(args, name) is not None]
            if given:
                flag = '--' + given[0].replace('_', '-')
                usage_error(f'{flag} is for --method mgtp; leave it out '
                            f'with --method erm')
        elif args.epochs is not None:
            usage_error('--epochs is for --method erm; MGTP runs '
                        '--outer-steps')
    scale = getattr(args, 'eth_test_scale', None)
    fold = getattr(args, 'fold', None)
    if scale is not None and fold not in (None, 'all', 'eth'):
        usage_error(f'--eth-test-scale scales the eth test scene only; '
                    f'leave it out with --fold {fold}')


def checkpoint_file(name_or_path: str) -> str:
    r"""The checkpoint file of :obj:`--checkpoint`: a path, or the verified
    local file of a pretrained model's name
    (:mod:`metatra_pyg.apps.pretrained`);
    an unknown model name is a usage error."""
    from metatra_pyg.apps.pretrained import UnknownModelError, checkpoint_path
    try:
        return checkpoint_path(name_or_path)
    except UnknownModelError as e:
        usage_error(f'--checkpoint: {e}')
