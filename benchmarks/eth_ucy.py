r"""ETH-UCY leave-one-scene-out benchmark of a backbone trained with ERM or
MGTP.

For every fold (eth, hotel, univ, zara1, zara2) and seed: train on the four
source scenes' ``_train`` files (``--method erm``: plain training on their
union; ``--method mgtp``: meta-learning over them), select the checkpoint by
minADE20 on their ``_val`` files (never the held-out scene), then score it on
the held-out scene with K=20 independent prior samples, per-agent minimum,
meters, 8 observed + 12 predicted steps at 0.4 s.

Runs are resumable: each run lives in ``runs/eth_ucy_<method>/<fold>_s<seed>``
and a rerun continues where a killed one stopped; finished runs are skipped.
Writes ``benchmarks/results/eth_ucy_<name>.json`` (per fold and seed, mean and
std over seeds, the budget and the commit), a markdown table beside it, and
copies each selected checkpoint to ``benchmarks/checkpoints/eth_ucy_<name>/``
for ``benchmarks/reproduce.py``.

    python -m benchmarks.eth_ucy --seeds 0 1 2 --jobs 2
    python -m benchmarks.eth_ucy --method mgtp \
        --config benchmarks/configs/eth_ucy_mgtp.json --name dualtt_mgtp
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
import time
from types import SimpleNamespace
from typing import Optional

import torch

from metatra_pyg.checkpoint import export_checkpoint, load_model
from metatra_pyg.datasets.eth_ucy import ETHUCY, FOLDS
from metatra_pyg.evaluation import evaluate
from metatra_pyg.experiment import (load_config, merge_config, train_fold,
                                    with_budget)

HERE = osp.dirname(osp.abspath(__file__))
#: The evaluation protocol of every committed number (reproduce.py uses it).
EVAL = {'k': 20, 'batch_size': 256, 'reduction': 'agent', 'seed': 0}


def default_root() -> str:
    return osp.join(os.environ.get('METATRA_DATA', 'datasets'), 'eth_ucy')


def commit() -> str:
    r"""The git commit of the checkout that ran a benchmark."""
    return subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=HERE,
                          capture_output=True, text=True).stdout.strip()


def arm_config(spec: dict, name: str) -> tuple:
    r"""The method and run config of arm :obj:`name` of a benchmark spec
    (``benchmarks/configs/ablation.json`` and friends): the spec's ``base``
    config updated with the arm's sections, with the spec's budget of
    training CPU seconds (:func:`metatra_pyg.experiment.with_budget`)."""
    arm = dict(spec['arms'][name])
    method = arm.pop('method')
    arm.pop('init', None)  # see ablation.arms
    override = copy.deepcopy(spec['base'])
    for section, values in arm.items():
        override.setdefault(section, {}).update(values)
    return method, with_budget(merge_config(override), method,
                               spec['budget_cpu_seconds'])


def committed(args, fold: str, seed: int):
    r"""Where a finished run's result JSON and checkpoint are committed."""
    name = f'{fold}_s{seed}'
    return (osp.join(HERE, 'results', f'eth_ucy_{args.name}_runs',
                     name + '.json'),
            osp.join(HERE, 'checkpoints', f'eth_ucy_{args.name}',
                     name + '.pt'))


def collect(args, fold: str, seed: int, result: dict) -> dict:
    r"""Commits a finished run: its result JSON and selected checkpoint.
    With ``args.weights_dtype == 'float16'`` the committed checkpoint holds
    half-precision weights (:func:`~metatra_pyg.checkpoint.export_checkpoint`)
    and the held-out figures are those of that checkpoint (the float32
    figures stay in the JSON as ``minADE_float32`` / ``minFDE_float32``)."""
    json_path, ckpt_path = committed(args, fold, seed)
    os.makedirs(osp.dirname(json_path), exist_ok=True)
    os.makedirs(osp.dirname(ckpt_path), exist_ok=True)
    best = osp.join(args.runs, f'{fold}_s{seed}', 'best.pt')
    if args.weights_dtype == 'float32':
        shutil.copy(best, ckpt_path)
    else:
        export_checkpoint(best, ckpt_path, getattr(torch, args.weights_dtype))
        test = ETHUCY.test_split(fold, args.root)
        res = evaluate(load_model(ckpt_path), test, progress=False, **EVAL)
        result = {**result, 'weights_dtype': args.weights_dtype,
                  'minADE_float32': result['minADE'],
                  'minFDE_float32': result['minFDE'],
                  'minADE': res['minADE'], 'minFDE': res['minFDE']}
    with open(json_path, 'w') as f:
        json.dump(result, f, indent=1)
    return result


def run_one(job) -> Optional[dict]:
    r"""Trains and scores one (fold, seed), unless it is already committed
    or (with --no-train) not finished."""
    fold, seed, args = job
    json_path, _ = committed(args, fold, seed)
    run_dir = osp.join(args.runs, f'{fold}_s{seed}')
    done = osp.join(run_dir, 'result.json')
    if osp.isfile(json_path):
        with open(json_path) as f:
            result = json.load(f)
        if (result.get('weights_dtype', 'float32') == args.weights_dtype
                or not osp.isfile(done)):
            return result
    if osp.isfile(done):  # finished: (re)commit it
        with open(done) as f:
            return collect(args, fold, seed, json.load(f))
    if args.no_train:
        return None
    torch.set_num_threads(args.threads)
    init = args.init  # a committed benchmark to continue, or None
    if init is not None:
        init = osp.relpath(committed(SimpleNamespace(name=init), fold,
                                     seed)[1])  # no machine paths
    start = time.perf_counter()
    history = train_fold('eth_ucy', args.root, fold, run_dir, args.run_config,
                         method=args.method, seed=seed, threads=args.threads,
                         progress=args.progress, init=init)
    step = 'epoch' if args.method == 'erm' else 'step'
    train_seconds = time.perf_counter() - start
    model = load_model(osp.join(run_dir, 'best.pt'))
    test = ETHUCY.test_split(fold, args.root)
    res = evaluate(model, test, progress=False, **EVAL)
    result = {'fold': fold, 'seed': seed, 'minADE': res['minADE'],
              'minFDE': res['minFDE'], 'num_windows': res['num_windows'],
              'num_agents': res['num_agents'],
              'method': args.method, f'best_{step}': history[f'best_{step}'],
              'best_val_minADE': history['best_val_minADE'],
              'train_seconds': train_seconds,
              'train_cpu_seconds': history[f'{step}s'][-1].get(
                  'train_cpu_seconds'),
              'protocol': res['protocol']}
    with open(done, 'w') as f:
        json.dump(result, f, indent=1)
    print(f'{fold} seed {seed}: minADE20 {res["minADE"]:.3f} minFDE20 '
          f'{res["minFDE"]:.3f} (best {step} {history[f"best_{step}"]}, '
          f'{train_seconds / 60:.1f} min)', flush=True)
    return collect(args, fold, seed, result)


def summarize(results, args) -> dict:
    r"""Mean and std over seeds per fold, and of the per-seed averages
    over folds (only seeds with every fold finished count there)."""
    config = args.run_config
    folds = {}
    for fold in args.folds:
        runs = sorted((r for r in results if r['fold'] == fold),
                      key=lambda r: r['seed'])
        if not runs:
            continue
        entry = {'runs': runs}
        for m in ('minADE', 'minFDE'):
            vals = [r[m] for r in runs]
            entry[m] = statistics.mean(vals)
            entry[f'{m}_std'] = statistics.stdev(vals) if len(vals) > 1 \
                else 0.0
        folds[fold] = entry
    per_seed = {s: [r for r in results if r['seed'] == s] for s in args.seeds}
    complete = [s for s, rs in per_seed.items() if len(rs) == len(args.folds)]
    avg = {'seeds': complete}
    for m in ('minADE', 'minFDE'):
        seed_avgs = [statistics.mean(r[m] for r in per_seed[s])
                     for s in complete]
        if not seed_avgs:
            continue
        avg[m] = statistics.mean(seed_avgs)
        avg[f'{m}_std'] = statistics.stdev(seed_avgs) if len(seed_avgs) > 1 \
            else 0.0
    return {
        'benchmark': 'eth_ucy leave-one-scene-out', 'method': args.name,
        'protocol': results[0]['protocol'], 'evaluation': EVAL,
        'seeds': args.seeds, 'folds': folds, 'average': avg,
        'budget': {'method': args.method,
                   **({'epochs': config['train']['epochs']}
                      if args.method == 'erm' else
                      {'outer_steps': config['mgtp']['outer_steps'],
                       'paths': config['mgtp']['paths'],
                       'serial_steps': config['mgtp']['serial_steps']}),
                   'max_train_cpu_seconds': config[
                       'train' if args.method == 'erm' else 'mgtp'].get(
                           'max_seconds', 0.0),
                   'threads_per_run': args.threads,
                   'train_minutes_total': sum(r['train_seconds']
                                              for r in results) / 60,
                   'device': 'CPU'},
        'config': config, 'commit': commit(), 'command': args.command,
    }


def markdown(summary: dict) -> str:
    rows = ['| fold | minADE20 (m) | minFDE20 (m) | windows | agents |',
            '| --- | --- | --- | --- | --- |']
    for fold, e in summary['folds'].items():
        r = e['runs'][0]
        rows.append(f'| {fold} | {e["minADE"]:.3f} ± {e["minADE_std"]:.3f} '
                    f'| {e["minFDE"]:.3f} ± {e["minFDE_std"]:.3f} | '
                    f'{r["num_windows"]} | {r["num_agents"]} |')
    a = summary['average']
    if 'minADE' not in a:
        return '\n'.join(rows) + '\n'
    rows.append(f'| **average** | **{a["minADE"]:.3f} ± '
                f'{a["minADE_std"]:.3f}**'
                f' | **{a["minFDE"]:.3f} ± {a["minFDE_std"]:.3f}** | | |')
    return '\n'.join(rows) + '\n'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=default_root())
    p.add_argument('--folds', nargs='+', default=list(FOLDS))
    p.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    p.add_argument('--config', default=osp.join(
        HERE, '..', 'metatra_pyg', 'configs', 'default.json'))
    p.add_argument('--method', default='erm', choices=['erm', 'mgtp'])
    p.add_argument('--name', default='dualtt_erm')
    p.add_argument('--jobs', type=int, default=1,
                   help='runs in parallel (one process each)')
    p.add_argument('--threads', type=int, default=1,
                   help='torch threads per run')
    p.add_argument('--runs', help='run folder (default runs/eth_ucy_<name>)')
    p.add_argument('--progress', action='store_true')
    p.add_argument('--weights-dtype', default='float32',
                   choices=['float32', 'float16'],
                   help='dtype of the committed checkpoints\' weights')
    p.add_argument('--no-train', action='store_true',
                   help='only collect finished runs and write the summary')
    args = p.parse_args()
    args.runs = args.runs or osp.join('runs', f'eth_ucy_{args.name}')
    args.run_config = load_config(args.config)
    args.init = None  # fresh runs (ablation.py's arms may continue others)
    args.command = (f'python -m benchmarks.eth_ucy --method {args.method} '
                    f'--config {osp.relpath(args.config)} --name {args.name} '
                    f'--seeds {" ".join(map(str, args.seeds))} '
                    f'--weights-dtype {args.weights_dtype}')
    jobs = [(f, s, args) for s in args.seeds for f in args.folds]
    if not args.no_train:  # process the caches once, before any worker
        for fold in args.folds:
            ETHUCY.leave_one_domain_out(fold, args.root)
    if args.jobs > 1:
        with mp.get_context('spawn').Pool(args.jobs) as pool:
            results = pool.map(run_one, jobs, chunksize=1)
    else:
        results = [run_one(j) for j in jobs]
    results = [r for r in results if r is not None]
    if not results:
        raise SystemExit('no finished run yet')
    summary = summarize(results, args)
    out = osp.join(HERE, 'results', f'eth_ucy_{args.name}')
    with open(out + '.json', 'w') as f:
        json.dump(summary, f, indent=1)
    with open(out + '.md', 'w') as f:
        f.write(markdown(summary))
    print(markdown(summary))


if __name__ == '__main__':
    main()
