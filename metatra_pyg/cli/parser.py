r"""The argument parser of ``metatra-pyg`` and its subcommands. The
subcommands (:mod:`~metatra_pyg.cli.commands`, which import torch) are
imported when one runs, not to parse or to show the help."""
import argparse
import os
from typing import Callable

from metatra_pyg.cli.arguments import (
    ArgumentParser, HelpFormatter, add_dataset_args, add_debug_arg,
    add_device_arg, add_protocol_arg, add_run_args, class_map, fold_help,
    non_negative_float, non_negative_int, package_version, positive_float,
    positive_int, sample_count)
from metatra_pyg.cli.catalog import EVALUATE_CSV_COLUMNS, SYNTHETIC_DOMAINS


CHECKPOINT_HELP = ('a trained model (best.pt), or the name of a pretrained '
                   'model, e.g. eth_ucy/zara1 (see metatra-pyg models)')


def command(name: str) -> Callable:
    r"""Runs :obj:`cmd_<name>` of :mod:`~metatra_pyg.cli.commands`,
    imported then."""
    def run(args) -> None:
        import metatra_pyg.cli.commands as commands
        getattr(commands, f'cmd_{name}')(args)
    return run


def subcommand(sub, name: str, help: str) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help, description=help,
                       formatter_class=HelpFormatter)
    add_debug_arg(p, default=argparse.SUPPRESS)  # the global one's value
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog='metatra-pyg', description='Domain-generalizing multi-agent '
        'trajectory prediction on PyTorch Geometric. Errors are one line '
        '(exit code 2: a bad command line, 1: bad data); --debug shows '
        'the traceback.', formatter_class=HelpFormatter)
    parser.add_argument('--version', action='version',
                        version=f'%(prog)s {package_version()}')
    add_debug_arg(parser)
    sub = parser.add_subparsers(dest='command', required=True,
                                metavar='command')

    p = subcommand(sub, 'stats', 'density, speed and acceleration per '
                   'domain (table + bar plot PNG)')
    add_dataset_args(p)
    add_protocol_arg(p)
    p.add_argument('--out', default='reports/stats',
                   help='folder for the JSON and PNG (per domain under '
                   '--protocol loo, per split under the others)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the JSON and PNG files if they exist')
    p.set_defaults(func=command('stats'))

    p = subcommand(sub, 'evaluate', 'best-of-K minADE/minFDE on the '
                   'test split of a protocol: the held-out domain(s) of the '
                   'leave-one-out protocol, or a fixed test split; only '
                   'the test split is built')
    add_dataset_args(p)
    add_protocol_arg(p)
    p.add_argument('--fold', help=fold_help(True))
    p.add_argument('--baseline', choices=['cv', 'cvm-s'],
                   help='score a baseline (constant velocity, CVM-S)')
    p.add_argument('--checkpoint', help=CHECKPOINT_HELP)
    p.add_argument('--k', type=sample_count,
                   help='samples per agent (default: 20; not with the '
                   'deterministic --baseline cv, which has one)')
    p.add_argument('--sigma', type=non_negative_float,
                   help='CVM-S heading noise in degrees (--baseline cvm-s; '
                   'default: 25)')
    p.add_argument('--reduction', default='agent',
                   choices=['agent', 'scene', 'fde'],
                   help='minimum per agent, per scene, or the FDE-selected '
                   'sample')
    p.add_argument('--horizons', type=positive_float, nargs='*', default=[],
                   help='also report these horizons (seconds)')
    p.add_argument('--batch-size', type=positive_int, default=256,
                   help='scenes per batch')
    add_run_args(p)
    add_device_arg(p)
    p.add_argument('--json', help='write the results here as JSON (without '
                   '--json and --csv, a table on stdout)')
    p.add_argument('--csv', help='write one row per fold here ('
                   + ','.join(EVALUATE_CSV_COLUMNS) + '; with several '
                   'folds also an "average" row)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the --json and --csv files if they exist')
    p.set_defaults(func=command('evaluate'))

    p = subcommand(sub, 'train', 'train MetaTra on the train split of a '
                   'protocol: the source domains of one fold, or a fixed '
                   'train split (resumes from --out)')
    add_dataset_args(p)
    add_protocol_arg(p)
    p.add_argument('--fold', help=fold_help(False))
    p.add_argument('--out', help='run folder (required, unless '
                   '--print-config)')
    p.add_argument('--config', help='JSON run config (see '
                   'metatra_pyg.apps.experiment.DEFAULT_CONFIG; without it, '
                   'the README\'s recipe, metatra_pyg/configs/default.json; '
                   'an "extends" entry starts from another config file)')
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
    add_run_args(p)
    add_device_arg(p)
    p.set_defaults(func=command('train'))

    p = subcommand(sub, 'demo', 'end to end on the built-in synthetic '
                   'domains; writes a report folder')
    p.add_argument('--out', default='reports/demo', help='report folder')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the report files (report.json, stats.png, '
                   'prediction.png) if they exist')
    p.add_argument('--target', default='erratic',
                   choices=list(SYNTHETIC_DOMAINS),
                   help='the synthetic domain held out as unseen')
    p.add_argument('--epochs', type=positive_int, default=6,
                   help='training epochs')
    p.add_argument('--data-root', default='datasets/synthetic',
                   help='cache of the generated scenes')
    add_run_args(p)
    p.set_defaults(func=command('demo'))

    p = subcommand(sub, 'predict', 'K futures of the agents of a tracks '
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
                   help='replace the output file (and the --plot PNGs) if '
                   'they exist')
    p.add_argument('--plot', metavar='DIR',
                   help='also save a PNG per window here: the observed '
                   'tracks and the K predicted futures (<input stem>_'
                   '<window>.png)')
    p.add_argument('--k', type=sample_count, default=20,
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
    add_run_args(p)
    add_device_arg(p)
    p.set_defaults(func=command('predict'))

    p = subcommand(sub, 'plot', 'PNGs of test scenes of a fold: past, K '
                   'predictions and ground truth')
    add_dataset_args(p)
    add_protocol_arg(p)
    p.add_argument('--fold', help=fold_help(False))
    p.add_argument('--checkpoint', help=CHECKPOINT_HELP)
    p.add_argument('--baseline', choices=['cv', 'cvm-s'],
                   help='plot a baseline (constant velocity, CVM-S)')
    p.add_argument('--sigma', type=non_negative_float,
                   help='CVM-S heading noise in degrees (--baseline cvm-s; '
                   'default: 25)')
    which = p.add_mutually_exclusive_group()
    which.add_argument('--index', type=non_negative_int,
                       help='plot this test scene')
    which.add_argument('--num', type=positive_int, default=4,
                       help='plot this many evenly spaced test scenes')
    p.add_argument('--k', type=sample_count,
                   help='samples per agent (default: 20; not with the '
                   'deterministic --baseline cv, which has one)')
    p.add_argument('--out', required=True, help='folder of the PNGs')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the PNG files if they exist')
    add_run_args(p)
    p.set_defaults(func=command('plot'))

    p = subcommand(sub, 'models', 'the pretrained models that '
                   '--checkpoint takes by name: those shipped with the '
                   'package and those of the manifests in $METATRA_MODELS '
                   '(JSON files, separated by ' + repr(os.pathsep) + ')')
    p.set_defaults(func=command('models'))
    return parser
