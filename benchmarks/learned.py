r"""Benchmark of a backbone trained with ERM or MGTP on any dataset and
protocol of :mod:`metatra_pyg.datasets.registry` (ETH-UCY leave-one-scene-out
by default).

For every fold (the held-out domain under ``--protocol loo``, the one fixed
split of a standard protocol such as SDD's ``trajnet`` or NBA's ``games``)
and seed: train on the source domains' train splits (``--method erm``: plain
training on their union; ``--method mgtp``: meta-learning over them), select
the checkpoint by minADE20 on their validation splits (never the held-out
domain or the test split), then score it on the test split with K=20
independent prior samples, per-agent minimum, in the dataset's unit (meters on
ETH-UCY and NBA, pixels on SDD), at the dataset's observed and predicted
lengths; with ``--horizons`` also at those horizons (seconds), and on datasets
with several node types also per node type.

Runs are resumable: each run lives in ``runs/<dataset>_<name>/<fold>_s<seed>``
and a rerun continues where a killed one stopped; finished runs are skipped.
Writes ``benchmarks/results/<dataset>_<name>.json`` (per fold and seed, mean
and std over seeds, the budget, the dataset options and the commit), a
markdown table beside it, and copies each selected checkpoint to
``benchmarks/checkpoints/<dataset>_<name>/`` for ``benchmarks/reproduce.py``.
``--options`` gives the dataset constructor options as JSON, e.g.
``'{"relations": "merged"}'`` (one relation type for all the default
relations' edges). ``--transfer DATASET`` also scores every committed
checkpoint zero-shot on each domain of another registry dataset, built with
the same options (the lengths and step) updated by ``--transfer-options``,
next to constant velocity and CVM-S on the same windows.

    python -m benchmarks.learned --seeds 0 1 2 --jobs 2
    python -m benchmarks.learned --method mgtp \
        --config benchmarks/configs/eth_ucy_mgtp.json --name dualtt_mgtp
    python -m benchmarks.learned --dataset nba --protocol games \
        --horizons 1 2 3 4 --name dualtt_erm
    python -m benchmarks.learned --dataset nba --protocol games \
        --options '{"dt": 0.2, "obs_len": 3, "pred_len": 5}' \
        --transfer metrica_excerpt --name short_erm
"""
import argparse
import copy
import json
import multiprocessing as mp
import os
import os.path as osp
import shutil
import statistics
import subprocess
import sys
import time
from types import SimpleNamespace
from typing import Dict, List, Optional

import torch

from benchmarks.baselines import baselines

from metatra_pyg.engine.checkpoint import load_model
from metatra_pyg.engine.export import export_checkpoint
from metatra_pyg.datasets import registry
from metatra_pyg.analysis.evaluation import evaluate, horizon_steps
from metatra_pyg.apps.experiment import (EXTENDS, load_config,
                                         merge_config, resolve_extends,
                                         train_fold, update_config,
                                         with_budget)
from metatra_pyg.meta import MGTPConfig

HERE = osp.dirname(osp.abspath(__file__))
#: The evaluation protocol of every committed number (reproduce.py uses it).
EVAL = {'k': 20, 'batch_size': 256, 'reduction': 'agent', 'seed': 0}


def default_root(dataset: str = 'eth_ucy') -> str:
    r"""The dataset's folder under :obj:`$METATRA_DATA` (else under the
    checkout's :obj:`datasets/`)."""
    return osp.join(os.environ.get('METATRA_DATA', 'datasets'),
                    registry.dataset_class(dataset).data_folder)


def commit() -> str:
    r"""The git commit of the checkout that ran a benchmark."""
    return subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=HERE,
                          capture_output=True, text=True).stdout.strip()


def command_line() -> str:
    r"""The command that regenerates this benchmark's results: the one
    that ran it (:obj:`python -m benchmarks.<name> ...`), without
    ``--no-train``."""
    spec = getattr(sys.modules['__main__'], '__spec__', None)
    program = ['-m', spec.name] if spec else [osp.relpath(sys.argv[0])]
    return ' '.join(['python', *program]
                    + [a for a in sys.argv[1:] if a != '--no-train'])


#: The entries of a spec's arm that are not run config sections (see
#: :func:`benchmarks.ablation.arms`).
ARM_SETTINGS = ('method', 'init', 'options', 'weights_dtype',
                'inference_only')


def load_spec(path: str, chain: tuple = ()) -> dict:
    r"""A benchmark spec (``benchmarks/configs/ablation.json`` and
    friends). Its ``base`` run config may start from a run config file: an
    ``"extends"`` entry, a path relative to the spec's folder (e.g.
    ``{"extends": "recipe_current.json", "train": {"epochs": 1000}}``, see
    :func:`~metatra_pyg.apps.experiment.resolve_extends`). A spec may start
    from another spec the same way, with an ``"extends"`` entry of its own:
    its entries replace the other's, except ``base``, which updates the
    other's section by section (:func:`update_config`), and ``arms``, which
    replace or add arms by name (e.g. the same arms at another budget)."""
    with open(path) as f:
        spec = json.load(f)
    spec['base'] = resolve_extends(spec.get('base', {}), osp.dirname(path),
                                   f'{path}: base')
    parent = spec.pop(EXTENDS, None)
    if parent is None:
        return spec
    parent = osp.normpath(osp.join(osp.dirname(path), parent))
    chain = (*chain, osp.realpath(path))
    if osp.realpath(parent) in chain:
        raise ValueError(f'{path}: extends {parent}, which extends it back')
    if not osp.isfile(parent):
        raise FileNotFoundError(f'{path}: extends {parent}: no such file')
    other = load_spec(parent, chain)
    return {**other, **spec,
            'base': update_config(other['base'], spec['base']),
            'arms': {**other['arms'], **spec.get('arms', {})}}


def arm_config(spec: dict, name: str) -> tuple:
    r"""The method and run config of arm :obj:`name` of a benchmark spec
    (``benchmarks/configs/ablation.json`` and friends): the spec's ``base``
    config updated with the arm's sections, with the spec's budget of
    training CPU seconds (:func:`metatra_pyg.apps.experiment.with_budget`)."""
    arm = spec['arms'][name]
    override = copy.deepcopy(spec['base'])
    for section, values in arm.items():
        if section not in ARM_SETTINGS:
            override.setdefault(section, {}).update(values)
    method = arm['method']
    return method, with_budget(merge_config(override), method,
                               spec['budget_cpu_seconds'])


def run_name(args, fold: Optional[str], seed: int) -> str:
    r"""The name of a run's folder and committed files: ``<fold>_s<seed>``
    (:func:`~metatra_pyg.datasets.registry.fold_label`)."""
    return f'{registry.fold_label(fold, args.protocol)}_s{seed}'


def result_name(args) -> str:
    r"""The name of a benchmark's results and checkpoint folder:
    ``<dataset>_<name>``."""
    return f'{args.dataset}_{args.name}'


def committed(args, fold: Optional[str], seed: int):
    r"""Where a finished run's result JSON and checkpoint are committed."""
    name = run_name(args, fold, seed)
    prefix = result_name(args)
    return (osp.join(HERE, 'results', f'{prefix}_runs', name + '.json'),
            osp.join(HERE, 'checkpoints', prefix, name + '.pt'))


def held_out_split(args, fold: Optional[str]):
    r"""The test split of a fold (its train and val splits are not built)."""
    return registry.protocol_test_split(args.dataset, args.root,
                                        args.protocol, fold, **args.options)


def score(model, test, horizons: List[float]) -> Dict:
    r"""The committed figures of :obj:`model` on :obj:`test`
    (:data:`EVAL`): minADE/minFDE, counts and protocol, the figures at the
    :obj:`horizons` (seconds) and, with several node types, per type."""
    several = len(test.schema.node_types) > 1
    res = evaluate(model, test, progress=False, horizons_s=horizons,
                   per_type=several, **EVAL)
    return {k: res[k] for k in ('minADE', 'minFDE', 'num_windows',
                                'num_agents', 'protocol', 'horizons',
                                'per_type') if k in res}


def check_transfer(args) -> None:
    r"""Stops (one line) before any training when the ``--transfer``
    dataset cannot be built with its options (e.g. no window fits)."""
    try:
        transfer_splits(args)
    except (ValueError, OSError) as e:
        raise SystemExit(f'--transfer {args.transfer}: {e}')


def check_horizons(args) -> None:
    r"""Stops (one line) before any training when a ``--horizons`` entry is
    not a whole number of the test split's steps within its horizon."""
    if not args.horizons:
        return
    test = held_out_split(args, args.folds[0])
    try:
        horizon_steps(args.horizons, float(test[0].dt), test.pred_len)
    except ValueError as e:
        raise SystemExit(f'--horizons: {e}')


#: Weight dtypes of committed checkpoints, finest first.
WEIGHT_DTYPES = ('float32', 'float16', 'int8')


def weights_format(entry: Dict) -> tuple:
    r"""(dtype, inference-only) of a committed result or of the run
    options (``vars(args)``): :obj:`weights_dtype`, :obj:`inference_only`."""
    return (entry.get('weights_dtype', 'float32'),
            bool(entry.get('inference_only', False)))


def coarser(new: tuple, old: tuple) -> bool:
    r"""Whether weights of format :obj:`new` can be made from those of
    :obj:`old` (no finer dtype, no omitted submodule brought back)."""
    return (WEIGHT_DTYPES.index(new[0]) >= WEIGHT_DTYPES.index(old[0])
            and (new[1] or not old[1]))


def collect(args, fold: Optional[str], seed: int, result: dict,
            source: Optional[str] = None) -> dict:
    r"""Commits a finished run: its result JSON and selected checkpoint.
    With ``args.weights_dtype`` ``'float16'`` or ``'int8'`` the committed
    checkpoint holds half-precision or row-quantized int8 weights, with
    ``args.inference_only`` without the training-only submodules
    (:func:`~metatra_pyg.engine.export.export_checkpoint`), and the
    held-out
    figures are those of that checkpoint (the float32 figures stay in the
    JSON as ``minADE_float32`` / ``minFDE_float32``). :obj:`source` is the
    checkpoint to commit (default: the run's ``best.pt``); a committed one
    of a finer format is re-exported this way when the run folder is gone.
    """
    json_path, ckpt_path = committed(args, fold, seed)
    os.makedirs(osp.dirname(json_path), exist_ok=True)
    os.makedirs(osp.dirname(ckpt_path), exist_ok=True)
    source = source or osp.join(args.runs, run_name(args, fold, seed),
                                'best.pt')
    dtype, inference_only = weights_format(vars(args))
    if (dtype, inference_only) == ('float32', False):
        shutil.copy(source, ckpt_path)
    else:
        export_checkpoint(source, ckpt_path, getattr(torch, dtype),
                          inference_only)
        res = score(load_model(ckpt_path), held_out_split(args, fold),
                    args.horizons)
        result = {**result, 'weights_dtype': dtype,
                  'minADE_float32': result.get('minADE_float32',
                                               result['minADE']),
                  'minFDE_float32': result.get('minFDE_float32',
                                               result['minFDE']),
                  **{k: v for k, v in res.items() if k != 'protocol'}}
        if inference_only:
            result['inference_only'] = True
    if args.transfer:
        result = {**result, 'transfer': transfer_scores(
            load_model(ckpt_path), args)}
    with open(json_path, 'w') as f:
        json.dump(result, f, indent=1)
    return result


def transfer_options(args) -> Dict:
    r"""The options of the ``--transfer`` dataset: the training options
    (lengths, step, relations) updated by ``--transfer-options``."""
    return {**args.options, **args.transfer_options}


def transfer_splits(args) -> Dict[str, object]:
    r"""Each domain of the ``--transfer`` dataset, whole, as a test split
    (its leave-one-domain-out test side), by domain."""
    root = default_root(args.transfer)
    options = transfer_options(args)
    return {domain: registry.protocol_test_split(
                args.transfer, root, registry.LEAVE_ONE_OUT, domain,
                **options)
            for domain in registry.folds(args.transfer, root, options)}


def transfer_scores(model, args) -> Dict[str, Dict]:
    r"""The figures of :obj:`model` on every ``--transfer`` domain."""
    return {domain: {k: v for k, v in score(model, test, []).items()
                     if k != 'protocol'}
            for domain, test in transfer_splits(args).items()}


def baseline_scores(test, evaluation: Dict = EVAL) -> Dict[str, Dict]:
    r"""Constant velocity (K=1) and CVM-S (K=20) on :obj:`test`, with the
    batch size, reduction and seed of :obj:`evaluation`."""
    out = {}
    for name, (model, k) in baselines(test.pred_len).items():
        res = evaluate(model, test, progress=False, **{**evaluation, 'k': k})
        out[name] = {m: res[m] for m in ('minADE', 'minFDE')}
    return out


def transfer_baselines(args) -> Dict[str, Dict]:
    r"""Constant velocity and CVM-S (K=20) on every ``--transfer`` domain,
    with :data:`EVAL`'s reduction and seed."""
    return {domain: baseline_scores(test)
            for domain, test in transfer_splits(args).items()}


def run_one(job) -> Optional[dict]:
    r"""Trains and scores one (fold, seed), unless it is already committed
    or (with --no-train) not finished."""
    fold, seed, args = job
    json_path, ckpt_path = committed(args, fold, seed)
    run_dir = osp.join(args.runs, run_name(args, fold, seed))
    label = registry.fold_label(fold, args.protocol)
    done = osp.join(run_dir, 'result.json')
    if osp.isfile(json_path):
        with open(json_path) as f:
            result = json.load(f)
        have, want = weights_format(result), weights_format(vars(args))
        if have == want:
            return result
        if not osp.isfile(done):  # re-export the committed checkpoint
            if not coarser(want, have) or not osp.isfile(ckpt_path):
                return result
            return collect(args, fold, seed, result, ckpt_path)
    if osp.isfile(done):  # finished: (re)commit it
        with open(done) as f:
            return collect(args, fold, seed, json.load(f))
    if args.no_train:
        return None
    torch.set_num_threads(args.threads)
    init = args.init  # a committed benchmark to continue, or None
    if init is not None:
        init = osp.relpath(committed(SimpleNamespace(
            name=init, dataset=args.dataset, protocol=args.protocol),
            fold, seed)[1])  # no machine paths
    start = time.perf_counter()
    history = train_fold(args.dataset, args.root, fold, run_dir,
                         args.run_config, method=args.method, seed=seed,
                         threads=args.threads, options=args.options,
                         progress=args.progress, init=init)
    step = 'epoch' if args.method == 'erm' else 'step'
    train_seconds = time.perf_counter() - start
    model = load_model(osp.join(run_dir, 'best.pt'))
    res = score(model, held_out_split(args, fold), args.horizons)
    result = {'fold': label, 'seed': seed, **res,
              'method': args.method, f'best_{step}': history[f'best_{step}'],
              'best_val_minADE': history['best_val_minADE'],
              'train_seconds': train_seconds,
              'train_cpu_seconds': history[f'{step}s'][-1].get(
                  'train_cpu_seconds')}
    with open(done, 'w') as f:
        json.dump(result, f, indent=1)
    print(f'{result_name(args)}, {label} seed {seed}: minADE20 '
          f'{res["minADE"]:.3f} minFDE20 {res["minFDE"]:.3f} (best {step} '
          f'{history[f"best_{step}"]}, {train_seconds / 60:.1f} min)',
          flush=True)
    return collect(args, fold, seed, result)


def mean_std(values: List[float]) -> tuple:
    return (statistics.mean(values),
            statistics.stdev(values) if len(values) > 1 else 0.0)


def mgtp_budget(mgtp: MGTPConfig) -> dict:
    r"""The budget entries of an MGTP run (the dataclass fills in what a run
    config file leaves out)."""
    return {key: getattr(mgtp, key)
            for key in ('outer_steps', 'epochs', 'paths', 'serial_steps')}


def summarize(results, args) -> dict:
    r"""Mean and std over seeds per fold (also per horizon and node type),
    and of the per-seed averages over folds (only seeds with every fold
    finished count there)."""
    config = args.run_config
    folds = {}
    labels = [registry.fold_label(f, args.protocol) for f in args.folds]
    for label in labels:
        runs = sorted((r for r in results if r['fold'] == label),
                      key=lambda r: r['seed'])
        if not runs:
            continue
        entry = {'runs': runs}
        for m in ('minADE', 'minFDE'):
            entry[m], entry[f'{m}_std'] = mean_std([r[m] for r in runs])
        for group in ('horizons', 'per_type', 'transfer'):
            if group in runs[0]:
                entry[group] = {key: {
                    f'{m}{suffix}': value
                    for m in ('minADE', 'minFDE')
                    for suffix, value in zip(('', '_std'), mean_std(
                        [r[group][key][m] for r in runs]))}
                    for key in runs[0][group]}
        folds[label] = entry
    per_seed = {s: [r for r in results if r['seed'] == s] for s in args.seeds}
    complete = [s for s, rs in per_seed.items() if len(rs) == len(labels)]
    avg = {'seeds': complete}
    for m in ('minADE', 'minFDE'):
        seed_avgs = [statistics.mean(r[m] for r in per_seed[s])
                     for s in complete]
        if seed_avgs:
            avg[m], avg[f'{m}_std'] = mean_std(seed_avgs)
    return {
        'benchmark': f'{args.dataset} {args.protocol}: '
        f'{registry.PROTOCOL_DESCRIPTIONS[args.protocol]}',
        'method': args.name, 'dataset': args.dataset,
        'split_protocol': args.protocol, 'dataset_options': args.options,
        'protocol': results[0]['protocol'], 'evaluation': EVAL,
        'horizons_s': args.horizons,
        'seeds': args.seeds, 'folds': folds, 'average': avg,
        'budget': {'method': args.method,
                   **({'epochs': config['train']['epochs']}
                      if args.method == 'erm' else
                      mgtp_budget(MGTPConfig(**config['mgtp']))),
                   'max_train_cpu_seconds': config[
                       'train' if args.method == 'erm' else 'mgtp'].get(
                           'max_seconds', 0.0),
                   'threads_per_run': args.threads,
                   'train_minutes_total': sum(r['train_seconds']
                                              for r in results) / 60,
                   'device': 'CPU'},
        **({'transfer': {'dataset': args.transfer,
                         'dataset_options': transfer_options(args),
                         'baselines': transfer_baselines(args)}}
           if args.transfer else {}),
        'config': config, 'commit': commit(), 'command': args.command,
    }


def run_figures(summary: dict) -> list:
    r"""The (fold, seed, minADE, minFDE) of every run of a summary."""
    return sorted((r['fold'], r['seed'], r['minADE'], r['minFDE'])
                  for e in summary['folds'].values() for r in e['runs'])


def write_summary(out: str, summary: dict) -> dict:
    r"""Writes :obj:`summary` to :obj:`out` ``.json`` and ``.md`` and
    returns it, unless the JSON there already summarises the same runs: then
    that file stays (with the commit and command that ran them) and is
    returned."""
    if osp.isfile(out + '.json'):
        with open(out + '.json') as f:
            old = json.load(f)
        if run_figures(old) == run_figures(summary):
            return old
    with open(out + '.json', 'w') as f:
        json.dump(summary, f, indent=1)
    with open(out + '.md', 'w') as f:
        f.write(markdown(summary))
    return summary


def markdown(summary: dict) -> str:
    unit = summary['protocol'].get('unit', 'm')
    rows = [f'| fold | minADE20 ({unit}) | minFDE20 ({unit}) | windows | '
            f'agents |', '| --- | --- | --- | --- | --- |']
    for fold, e in summary['folds'].items():
        r = e['runs'][0]
        rows.append(f'| {fold} | {e["minADE"]:.3f} ± {e["minADE_std"]:.3f} '
                    f'| {e["minFDE"]:.3f} ± {e["minFDE_std"]:.3f} | '
                    f'{r["num_windows"]} | {r["num_agents"]} |')
        for group in ('horizons', 'per_type', 'transfer'):
            for key, g in e.get(group, {}).items():
                key = f'-> {key}' if group == 'transfer' else key
                rows.append(f'| {fold}, {key} | {g["minADE"]:.3f} ± '
                            f'{g["minADE_std"]:.3f} | {g["minFDE"]:.3f} ± '
                            f'{g["minFDE_std"]:.3f} | | |')
    a = summary['average']
    if 'minADE' in a and len(summary['folds']) > 1:
        rows.append(f'| **average** | **{a["minADE"]:.3f} ± '
                    f'{a["minADE_std"]:.3f}** | **{a["minFDE"]:.3f} ± '
                    f'{a["minFDE_std"]:.3f}** | | |')
    for domain, models in summary.get('transfer', {}).get(
            'baselines', {}).items():
        for name, g in models.items():
            rows.append(f'| -> {domain}, {name} | {g["minADE"]:.3f} | '
                        f'{g["minFDE"]:.3f} | | |')
    return '\n'.join(rows) + '\n'


def json_options(text: str) -> Dict:
    r"""``--options``: a JSON object of dataset constructor options."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f'not JSON ({e})')
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError('must be a JSON object')
    return value


def main(dataset: str = 'eth_ucy') -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--dataset', default=dataset,
                   choices=sorted(registry.DATASETS))
    p.add_argument('--protocol', default=registry.LEAVE_ONE_OUT,
                   help='the evaluation protocol (loo: leave one domain '
                   'out; trajnet for sdd, videos for sdd_all, games for nba)')
    p.add_argument('--options', type=json_options, default={},
                   help='dataset constructor options as a JSON object')
    p.add_argument('--root', help='dataset root (default '
                   '$METATRA_DATA/<dataset folder>)')
    p.add_argument('--transfer', choices=sorted(registry.DATASETS),
                   help='also score each checkpoint on every domain of this '
                   'dataset (zero-shot)')
    p.add_argument('--transfer-options', type=json_options, default={},
                   help='options of the --transfer dataset as a JSON object '
                   '(default: those of --options)')
    p.add_argument('--folds', nargs='+', help='held-out domains under '
                   '--protocol loo (default: all)')
    p.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    p.add_argument('--horizons', nargs='+', type=float, default=[],
                   help='horizons (seconds) to report as well')
    p.add_argument('--config', default=osp.join(
        HERE, '..', 'metatra_pyg', 'configs', 'default.json'))
    p.add_argument('--method', default='erm', choices=['erm', 'mgtp'])
    p.add_argument('--name', default='dualtt_erm')
    p.add_argument('--jobs', type=int, default=1,
                   help='runs in parallel (one process each)')
    p.add_argument('--threads', type=int, default=1,
                   help='torch threads per run')
    p.add_argument('--runs', help='run folder (default '
                   'runs/<dataset>_<name>)')
    p.add_argument('--progress', action='store_true')
    p.add_argument('--weights-dtype', default='float32',
                   choices=WEIGHT_DTYPES,
                   help='dtype of the committed checkpoints\' weights')
    p.add_argument('--inference-only', action='store_true',
                   help='commit checkpoints without the training-only '
                   'submodules (they predict, but cannot start a run)')
    p.add_argument('--no-train', action='store_true',
                   help='only collect finished runs and write the summary')
    args = p.parse_args()
    try:
        registry.check_protocol(args.dataset, args.protocol)
    except ValueError as e:
        p.error(f'--protocol: {e}')
    args.root = args.root or default_root(args.dataset)
    if args.protocol != registry.LEAVE_ONE_OUT and args.folds:
        p.error(f'--folds: the {args.protocol} protocol has one fixed split')
    args.folds = args.folds or registry.protocol_folds(
        args.dataset, args.protocol, args.root, args.options)
    prefix = result_name(args)
    args.runs = args.runs or osp.join('runs', prefix)
    args.run_config = load_config(args.config)
    args.init = None  # fresh runs (ablation.py's arms may continue others)
    args.command = ' '.join(
        ['python -m benchmarks.learned', f'--dataset {args.dataset}',
         f'--protocol {args.protocol}', f'--method {args.method}',
         f'--config {osp.relpath(args.config)}', f'--name {args.name}',
         f'--seeds {" ".join(map(str, args.seeds))}',
         f'--weights-dtype {args.weights_dtype}']
        + (['--inference-only'] if args.inference_only else [])
        + ([f'--horizons {" ".join(map(str, args.horizons))}']
           if args.horizons else [])
        + ([f"--options '{json.dumps(args.options)}'"]
           if args.options else [])
        + ([f'--transfer {args.transfer}'] if args.transfer else [])
        + ([f"--transfer-options '{json.dumps(args.transfer_options)}'"]
           if args.transfer_options else []))
    jobs = [(f, s, args) for s in args.seeds for f in args.folds]
    if not args.no_train:  # process the caches once, before any worker
        for fold in args.folds:
            registry.protocol_splits(args.dataset, args.root, args.protocol,
                                     fold, **args.options)
        check_horizons(args)
        if args.transfer:
            check_transfer(args)
    if args.jobs > 1:
        with mp.get_context('spawn').Pool(args.jobs) as pool:
            results = pool.map(run_one, jobs, chunksize=1)
    else:
        results = [run_one(j) for j in jobs]
    results = [r for r in results if r is not None]
    if not results:
        raise SystemExit('no finished run yet')
    summary = write_summary(osp.join(HERE, 'results', prefix),
                            summarize(results, args))
    print(markdown(summary))


if __name__ == '__main__':
    main()
