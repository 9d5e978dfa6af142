r"""What each subcommand does (``cmd_<name>``), on top of the library."""
import json
import os
import os.path as osp
import sys
from typing import Dict, Optional, Tuple

import torch

from metatra_pyg.cli.checks import (check_args, check_outputs, dataset_options,
                                    dataset_root, folds_to_run, stats_options,
                                    stats_outputs)
from metatra_pyg.cli.errors import usage_error
from metatra_pyg.cli.run_config import (check_run_config, effective_config,
                                        load_config)
from metatra_pyg.datasets import registry
from metatra_pyg.apps.scoring import evaluate_folds, evaluation_csv, non_finite


def counts(dataset) -> str:
    return f'{len(dataset)} windows, {dataset.num_agents()} agents'


def predictor(args) -> Tuple[torch.nn.Module, Dict]:
    r"""The model of :obj:`--checkpoint` or :obj:`--baseline`, and the
    dataset options to score it with: the command line's, on top of those
    the checkpoint was trained with when it names the same dataset, or of
    its window lengths and step (those the dataset takes) when it names
    another one. The
    checkpoint's :obj:`extra` is left in :obj:`args.trained` (:obj:`None`
    for a baseline)."""
    args.trained = None
    if (args.baseline is None) == (args.checkpoint is None):
        usage_error('give exactly one of --baseline, --checkpoint')
    options = dataset_options(args)
    if args.checkpoint:
        from metatra_pyg.engine.checkpoint import load_checkpoint, load_model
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
    return CVMS(pred_len, 25.0 if args.sigma is None else args.sigma), \
        options


def samples_per_agent(args) -> int:
    r"""The K of :obj:`--k`: 1 for the deterministic cv baseline, 20 by
    default."""
    return 1 if args.baseline == 'cv' else (20 if args.k is None else args.k)


def cmd_stats(args) -> None:
    from metatra_pyg.analysis import stats
    tables = registry.protocol_tables(args.dataset, dataset_root(args),
                                      args.protocol, **stats_options(args))
    result = stats.domain_statistics(tables)
    per_domain = args.protocol == registry.LEAVE_ONE_OUT
    print(stats.format_table(result, 'domain' if per_domain else 'split'))
    check_args(args)  # again: the files may have changed meanwhile
    os.makedirs(args.out, exist_ok=True)
    paths = stats_outputs(args)
    stats.save_statistics(result, paths['json'])
    title = args.dataset if per_domain else \
        f'{args.dataset}, {args.protocol} splits'
    stats.plot_statistics(result, paths['png'], title=title)
    for path in paths.values():
        print(f'wrote {path}', file=sys.stderr)


def cmd_evaluate(args) -> None:
    from metatra_pyg.atomic import atomic_write
    torch.set_num_threads(args.threads)
    model, options = predictor(args)
    k = samples_per_agent(args)
    to_files = args.json is not None or args.csv is not None
    result = evaluate_folds(args.dataset, dataset_root(args),
                            folds_to_run(args), model,
                            k, options, args.reduction, args.horizons,
                            args.batch_size, args.seed,
                            progress=True, check_finite=True,
                            protocol=args.protocol, device=args.device,
                            trained=args.trained,
                            table=sys.stderr if to_files else sys.stdout)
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
    if not to_files:
        return  # the table is on stdout
    check_args(args)  # again: the files may have changed meanwhile
    for flag, (path, content) in outputs.items():
        if path is not None:
            data = content.encode()
            atomic_write(osp.realpath(path), lambda f: f.write(data))
            print(f'wrote {path}', file=sys.stderr)


def cmd_train(args) -> None:
    from metatra_pyg.apps.experiment import with_budget
    config = load_config(args.config)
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
    check_run_config(config, f'--config {args.config}' if args.config
                     else 'the run config')
    if args.print_config:
        print(json.dumps(effective_config(config), indent=1))
        return
    from metatra_pyg.process_group import launched_by_torchrun
    if launched_by_torchrun():
        run_training_distributed(args, config)
        return
    run_training(args, config)


def run_training(args, config: Dict, device: Optional[str] = None,
                 processes: Optional[Dict] = None) -> None:
    r"""Runs :func:`~metatra_pyg.apps.experiment.train_fold` for :obj:`train`
    (in one process of several with :obj:`processes`, the
    :obj:`paths`/:obj:`shards` of :func:`run_training_distributed`; only the
    first one prints)."""
    from metatra_pyg.apps.experiment import train_fold
    processes = processes or {}
    main = all(getattr(p, 'is_main', True) for p in processes.values())
    (fold, ) = folds_to_run(args)
    options = dataset_options(args)
    # Built (and cached) here to print the counts; train_fold loads them.
    train_set, val_set, _ = registry.protocol_splits(
        args.dataset, dataset_root(args), args.protocol, fold, **options)
    if main:
        print(f'{registry.fold_label(fold, args.protocol)}: train '
              f'{counts(train_set)} ({", ".join(train_set.domains)}); val '
              f'{counts(val_set)}', file=sys.stderr)
    del train_set, val_set
    # Under a standard protocol the fold is None: the dataset's fixed
    # splits (its constructor without target).
    history = train_fold(args.dataset, dataset_root(args), fold, args.out,
                         config, method=args.method, seed=args.seed,
                         threads=args.threads, options=options,
                         init=args.init, device=device or args.device,
                         progress=main, **processes)
    if not main:
        return
    step = 'epoch' if args.method == 'erm' else 'step'
    print(f'best {step} {history["best_" + step]}: source-val minADE '
          f'{history["best_val_minADE"]:.3f}; checkpoint '
          f'{osp.join(args.out, "best.pt")}', file=sys.stderr)


def run_training_distributed(args, config: Dict) -> None:
    r"""``train`` as one of the processes of a :obj:`torchrun` launch:
    data-parallel ERM
    (:class:`~metatra_pyg.engine.work_groups.DistributedShards`; at least one
    data shard per process) or MGTP's parallel paths
    (:class:`~metatra_pyg.engine.work_groups.DistributedPaths`)."""
    import torch.distributed as dist

    from metatra_pyg.engine.work_groups import DistributedPaths
    from metatra_pyg.meta.config import MGTPConfig
    from metatra_pyg.process_group import init_distributed
    from metatra_pyg.engine.work_groups import DistributedShards
    device = init_distributed(device=args.device)
    try:
        world = dist.get_world_size()
        if args.method == 'erm':
            shards = config['train'].get('data_shards', 1)
            if shards < world:
                if args.data_shards is not None:
                    usage_error(f'--data-shards {shards}: {world} '
                                f'processes need at least {world}')
                config['train']['data_shards'] = shards = world
            processes = {'shards': DistributedShards(shards)}
        else:
            processes = {'paths': DistributedPaths(config['mgtp'].get(
                'paths', MGTPConfig.paths))}
        run_training(args, config, str(device), processes)
    finally:
        dist.destroy_process_group()


def cmd_demo(args) -> None:
    from metatra_pyg.apps.demo import run_demo
    torch.set_num_threads(args.threads)
    run_demo(args.out, target=args.target, epochs=args.epochs,
             seed=args.seed, data_root=args.data_root)


def cmd_predict(args) -> None:
    from metatra_pyg.apps.predict import (plot_track_prediction,
                                          predict_tracks, track_plot_paths,
                                          write_prediction_csv)
    torch.set_num_threads(args.threads)
    result = predict_tracks(args.checkpoint, args.input, k=args.k,
                            all_windows=args.all_windows, seed=args.seed,
                            device=args.device, source_dt=args.source_dt,
                            classes=args.classes)
    unit = result.scenes[0].unit
    if unit != 'm':  # e.g. an SDD pixel model on tracks in meters
        print(f'note: the model works in {unit}; {args.input} was read as '
              f'{unit} (the unit of its training data)', file=sys.stderr)
    check_args(args)  # again: the files may have changed meanwhile
    stem = osp.splitext(osp.basename(args.input))[0]
    if args.plot is not None:
        check_outputs({f'--plot ({osp.basename(path)})': path for path in
                       track_plot_paths(result, args.plot, stem)},
                      {'--input': args.input}, args.overwrite)
    write_prediction_csv(result, args.output)
    print(f'wrote {args.output}: {len(result.scenes)} window(s), '
          f'{result.prediction.num_agents} agent prediction(s), K={args.k}',
          file=sys.stderr)
    if args.plot is not None:
        for path in plot_track_prediction(result, args.plot, stem):
            print(f'wrote {path}', file=sys.stderr)


def cmd_plot(args) -> None:
    from metatra_pyg.apps.predict import plot_predictions
    torch.set_num_threads(args.threads)
    model, options = predictor(args)
    (fold, ) = folds_to_run(args)
    name = registry.fold_label(fold, args.protocol)
    test = registry.protocol_test_split(args.dataset, dataset_root(args),
                                        args.protocol, fold, **options)
    if args.index is not None:
        if not 0 <= args.index < len(test):
            usage_error(f'--index {args.index} is outside the {len(test)} '
                        f'test scenes of {name}')
        indices = [args.index]
    else:
        indices = torch.linspace(0, len(test) - 1, min(args.num, len(test))
                                 ).round().long().unique().tolist()
    names = [f'{name}_{i:05d}' for i in indices]
    check_outputs({f'--out ({n}.png)': osp.join(args.out, f'{n}.png')
                   for n in names}, {}, args.overwrite)
    print(f'{name}: test {counts(test)}', file=sys.stderr)
    paths = plot_predictions(model, [test[i] for i in indices], names,
                             args.out, k=samples_per_agent(args),
                             seed=args.seed)
    for path in paths:
        print(f'wrote {path}', file=sys.stderr)


def cmd_models(args) -> None:
    from metatra_pyg.apps.pretrained import available_models, models_table
    print(models_table(list(available_models().values())))
