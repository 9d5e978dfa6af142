r"""The ``metatra-pyg`` command line: a thin layer over the library."""
import argparse
import json
import os
import os.path as osp
import sys
from typing import Dict, List, NoReturn, Optional, Tuple

import torch

from metatra_pyg.datasets import registry


def _add_dataset_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--dataset', default='eth_ucy',
                   choices=sorted(registry.DATASETS))
    p.add_argument('--root', help='dataset folder (default: '
                   '$METATRA_DATA/<dataset> or datasets/<dataset>)')
    p.add_argument('--obs-len', type=int)
    p.add_argument('--pred-len', type=int)
    p.add_argument('--unit', help='unit, where the dataset offers several')
    p.add_argument('--dt', type=float, help='seconds per step')


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--threads', type=int, default=torch.get_num_threads())


def _usage_error(message: str) -> NoReturn:
    r"""Ends the command with a one-line error on stderr and exit code 2
    (a bad command line), without a traceback."""
    print(f'error: {message}', file=sys.stderr)
    raise SystemExit(2)


def _dataset_options(args) -> Dict:
    return registry.accepted_options(args.dataset, {
        'obs_len': args.obs_len, 'pred_len': args.pred_len,
        'unit': args.unit, 'dt': args.dt})


def _stats_options(args) -> Dict:
    # The options domain_tables takes (a subset of the dataset's).
    return registry.accepted_options(args.dataset, {'unit': args.unit,
                                                    'dt': args.dt})


def _root(args) -> str:
    return args.root or registry.default_root(args.dataset)


def _folds(args) -> List[str]:
    all_folds = registry.folds(args.dataset, _root(args),
                               _stats_options(args))
    if args.fold == 'all':
        return all_folds
    if args.fold not in all_folds:
        raise SystemExit(f'error: --fold {args.fold!r} is not one of '
                         f'{all_folds + ["all"]}')
    return [args.fold]


def _predictor(args) -> Tuple[torch.nn.Module, Dict]:
    r"""The model of :obj:`--checkpoint` or :obj:`--baseline`, and the
    dataset options to score it with: the command line's, on top of those
    the checkpoint was trained with when it names the same dataset."""
    if (args.baseline is None) == (args.checkpoint is None):
        raise SystemExit('error: give exactly one of --baseline, '
                         '--checkpoint')
    options = _dataset_options(args)
    if args.checkpoint:
        from metatra_pyg.checkpoint import load_checkpoint, load_model
        extra = load_checkpoint(args.checkpoint).get('extra', {})
        if extra.get('dataset') == args.dataset:
            options = {**extra.get('options', {}), **options}
        return load_model(args.checkpoint), options
    from metatra_pyg.models.baselines import CVMS, ConstantVelocity
    pred_len = args.pred_len or registry.default_option(args.dataset,
                                                        'pred_len')
    if args.baseline == 'cv':
        return ConstantVelocity(pred_len), options
    return CVMS(pred_len, args.sigma), options


def cmd_stats(args) -> None:
    from metatra_pyg import stats
    cls = registry.dataset_class(args.dataset)
    tables = cls.domain_tables(_root(args), **_stats_options(args))
    result = stats.domain_statistics(tables)
    print(stats.format_table(result))
    os.makedirs(args.out, exist_ok=True)
    stats.save_statistics(result, osp.join(args.out,
                                           f'{args.dataset}_stats.json'))
    png = osp.join(args.out, f'{args.dataset}_stats.png')
    stats.plot_statistics(result, png, title=args.dataset)
    print(f'wrote {png}', file=sys.stderr)


def evaluate_folds(dataset: str, root: str, fold_names: List[str], model,
                   k: int, options: Dict, reduction: str = 'agent',
                   horizons_s=(), batch_size: int = 256, seed: int = 0,
                   progress: bool = True) -> Dict:
    r"""Scores :obj:`model` on the target test split of each fold."""
    from metatra_pyg.evaluation import evaluate
    cls = registry.dataset_class(dataset)
    out = {'dataset': dataset, 'k': k, 'folds': {}}
    for fold in fold_names:
        test = cls.leave_one_domain_out(fold, root, **options)[2]
        res = evaluate(model, test, k=k, batch_size=batch_size,
                       reduction=reduction, horizons_s=horizons_s,
                       seed=seed, progress=progress, desc=fold)
        out['folds'][fold] = res
        out['protocol'] = res['protocol']
        print(f'{fold:<14} windows {res["num_windows"]:>6}  agents '
              f'{res["num_agents"]:>6}  minADE{k} {res["minADE"]:.3f}  '
              f'minFDE{k} {res["minFDE"]:.3f}  ({res["seconds"]:.1f} s)',
              file=sys.stderr)
    if len(fold_names) > 1:
        vals = list(out['folds'].values())
        out['average'] = {m: sum(v[m] for v in vals) / len(vals)
                          for m in ('minADE', 'minFDE')}
        print(f'{"average":<14} minADE{k} {out["average"]["minADE"]:.3f}  '
              f'minFDE{k} {out["average"]["minFDE"]:.3f}', file=sys.stderr)
    return out


def cmd_evaluate(args) -> None:
    torch.set_num_threads(args.threads)
    model, options = _predictor(args)
    k = args.k or (1 if args.baseline == 'cv' else 20)
    result = evaluate_folds(args.dataset, _root(args), _folds(args), model,
                            k, options, args.reduction, args.horizons,
                            args.batch_size, args.seed)
    result['model'] = repr(model)
    if args.checkpoint:
        result['checkpoint'] = args.checkpoint
    if args.json:
        os.makedirs(osp.dirname(osp.abspath(args.json)), exist_ok=True)
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=1)
        print(f'wrote {args.json}', file=sys.stderr)
    else:
        print(json.dumps(result, indent=1))


def cmd_train(args) -> None:
    from metatra_pyg.experiment import load_config, train_fold, with_budget
    config = load_config(args.config)
    if args.epochs is not None:
        config['train']['epochs'] = args.epochs
    mgtp = {'first_order': args.first_order, 'paths': args.C,
            'serial_steps': args.J, 'outer_steps': args.outer_steps,
            'metamix': args.metamix}
    config['mgtp'].update({k: v for k, v in mgtp.items() if v is not None})
    if args.max_seconds is not None:
        config = with_budget(config, args.method, args.max_seconds)
    if args.fold == 'all':
        raise SystemExit('error: train needs one --fold')
    (fold, ) = _folds(args)
    history = train_fold(args.dataset, _root(args), fold, args.out, config,
                         method=args.method, seed=args.seed,
                         threads=args.threads,
                         options=_dataset_options(args), init=args.init)
    step = 'epoch' if args.method == 'erm' else 'step'
    print(f'best {step} {history["best_" + step]}: source-val minADE '
          f'{history["best_val_minADE"]:.3f}; checkpoint '
          f'{osp.join(args.out, "best.pt")}', file=sys.stderr)


def cmd_demo(args) -> None:
    from metatra_pyg.demo import run_demo
    torch.set_num_threads(args.threads)
    run_demo(args.out, target=args.target, epochs=args.epochs,
             seed=args.seed, data_root=args.data_root)


def cmd_predict(args) -> None:
    from metatra_pyg.predict import (check_output_path, predict_tracks,
                                     write_prediction_csv)

    def check_output():
        try:  # never the input or the checkpoint; others with --overwrite
            check_output_path(args.output, {'--input': args.input,
                                            '--checkpoint': args.checkpoint},
                              overwrite=args.overwrite)
        except ValueError as e:
            _usage_error(str(e))

    check_output()
    torch.set_num_threads(args.threads)
    result = predict_tracks(args.checkpoint, args.input, k=args.k,
                            all_windows=args.all_windows, seed=args.seed)
    check_output()  # again: the files may have changed meanwhile
    write_prediction_csv(result, args.output)
    print(f'wrote {args.output}: {len(result.scenes)} window(s), '
          f'{result.prediction.num_agents} agent prediction(s), K={args.k}',
          file=sys.stderr)


def cmd_plot(args) -> None:
    from metatra_pyg.predict import plot_predictions
    torch.set_num_threads(args.threads)
    model, options = _predictor(args)
    if args.fold == 'all':
        raise SystemExit('error: plot needs one --fold')
    (fold, ) = _folds(args)
    test = registry.dataset_class(args.dataset).leave_one_domain_out(
        fold, _root(args), **options)[2]
    if args.index is not None:
        if not 0 <= args.index < len(test):
            raise SystemExit(f'error: --index {args.index} is outside the '
                             f'{len(test)} test scenes of {fold}')
        indices = [args.index]
    else:
        indices = torch.linspace(0, len(test) - 1, min(args.num, len(test))
                                 ).round().long().unique().tolist()
    paths = plot_predictions(model, [test[i] for i in indices],
                             [f'{fold}_{i:05d}' for i in indices], args.out,
                             k=args.k, seed=args.seed)
    for path in paths:
        print(f'wrote {path}', file=sys.stderr)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='metatra-pyg', description='Domain-generalizing multi-agent '
        'trajectory prediction on PyTorch Geometric.')
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('stats', help='density, speed and acceleration per '
                       'domain (table + bar plot PNG)')
    _add_dataset_args(p)
    p.add_argument('--out', default='reports/stats',
                   help='folder for the JSON and PNG')
    p.set_defaults(func=cmd_stats)

    p = sub.add_parser('evaluate', help='best-of-K minADE/minFDE on the '
                       'held-out domain(s) of the leave-one-out protocol')
    _add_dataset_args(p)
    p.add_argument('--fold', default='all',
                   help='target domain, or "all" (default)')
    p.add_argument('--baseline', choices=['cv', 'cvm-s'])
    p.add_argument('--checkpoint', help='a trained model (best.pt)')
    p.add_argument('--k', type=int,
                   help='samples per agent (default: 1 for cv, 20 otherwise)')
    p.add_argument('--sigma', type=float, default=25.0,
                   help='CVM-S heading noise in degrees')
    p.add_argument('--reduction', default='agent',
                   choices=['agent', 'scene', 'fde'],
                   help='minimum per agent (default), per scene, or the '
                   'FDE-selected sample')
    p.add_argument('--horizons', type=float, nargs='*', default=[],
                   help='also report these horizons (seconds)')
    p.add_argument('--batch-size', type=int, default=256)
    _add_run_args(p)
    p.add_argument('--json', help='write the results here')
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser('train', help='train MetaTra on the source domains '
                       'of one fold (resumes from --out)')
    _add_dataset_args(p)
    p.add_argument('--fold', required=True, help='the held-out domain')
    p.add_argument('--out', required=True, help='run folder')
    p.add_argument('--config', help='JSON run config (see '
                   'metatra_pyg.experiment.DEFAULT_CONFIG)')
    p.add_argument('--method', default='erm', choices=['erm', 'mgtp'],
                   help='plain training on the union of the source domains, '
                   'or MGTP meta-learning')
    p.add_argument('--epochs', type=int, help='override train.epochs (erm)')
    p.add_argument('--outer-steps', type=int,
                   help='override mgtp.outer_steps (mgtp)')
    p.add_argument('--first-order', action='store_true', default=None,
                   help='drop the second-order term (mgtp)')
    p.add_argument('--C', type=int, help='parallel paths (mgtp)')
    p.add_argument('--J', type=int, help='serial updates per path (mgtp)')
    p.add_argument('--metamix', choices=['paper', 'convex', 'off'],
                   help='latent mixup of the meta-test batch (mgtp)')
    p.add_argument('--max-seconds', type=float,
                   help='budget of training CPU seconds (compare methods '
                   'at equal compute)')
    p.add_argument('--init', help='start from the weights of this '
                   'checkpoint (a run on the same fold)')
    _add_run_args(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser('demo', help='end to end on the built-in synthetic '
                       'domains; writes a report folder')
    p.add_argument('--out', default='reports/demo')
    p.add_argument('--target', default='erratic',
                   help='the synthetic domain held out as unseen')
    p.add_argument('--epochs', type=int, default=6)
    p.add_argument('--data-root', default='datasets/synthetic',
                   help='cache of the generated scenes')
    _add_run_args(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser('predict', help='K futures of the agents of a tracks '
                       'CSV (frame,agent,x,y[,class]) with a trained model')
    p.add_argument('--checkpoint', required=True,
                   help='a trained model (best.pt)')
    p.add_argument('--input', required=True, help='tracks CSV with header')
    p.add_argument('--output', required=True,
                   help='CSV of window_start,agent,sample,step,frame,x,y '
                   '(never the input or the checkpoint)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace the output file if it exists')
    p.add_argument('--k', type=int, default=20, help='samples per agent')
    p.add_argument('--all-windows', action='store_true',
                   help='predict from every window, not only the last '
                   'obs_len frames')
    _add_run_args(p)
    p.set_defaults(func=cmd_predict)

    p = sub.add_parser('plot', help='PNGs of test scenes of a fold: past, K '
                       'predictions and ground truth')
    _add_dataset_args(p)
    p.add_argument('--fold', required=True, help='the held-out domain')
    p.add_argument('--checkpoint', help='a trained model (best.pt)')
    p.add_argument('--baseline', choices=['cv', 'cvm-s'])
    p.add_argument('--sigma', type=float, default=25.0,
                   help='CVM-S heading noise in degrees')
    which = p.add_mutually_exclusive_group()
    which.add_argument('--index', type=int, help='plot this test scene')
    which.add_argument('--num', type=int, default=4,
                       help='plot this many evenly spaced test scenes')
    p.add_argument('--k', type=int, default=20, help='samples per agent')
    p.add_argument('--out', required=True, help='folder of the PNGs')
    _add_run_args(p)
    p.set_defaults(func=cmd_plot)
    return parser


def main(argv: Optional[List[str]] = None) -> None:
    args = build_parser().parse_args(argv)
    args.func(args)


if __name__ == '__main__':
    main()
