r"""The paper's ablation (its Table 5) at equal compute: ERM vs ML vs ML+SPT
vs ML+SPT+MM, Dual-TT backbone, ETH-UCY leave-one-scene-out.

Arms (``benchmarks/configs/ablation.json``):

* ``erm``: plain training on the union of the four source scenes;
* ``ml``: the second-order meta-train/meta-test update alone (C = J = 1);
* ``ml_spt``: plus serial and parallel training (C = J = 4);
* ``ml_spt_mm``: plus MetaMix (the paper's formula).

**Equal compute**: every run gets the same budget of training CPU seconds
on one thread (:func:`metatra_pyg.engine.train.cpu_seconds`; validation and the
final test excluded), and each JSON states the CPU seconds the run actually
used. Model selection: best source-validation minADE20; the held-out scene
is only scored at the end (K=20 independent samples, per-agent minimum,
meters, 8 observed + 12 predicted steps at 0.4 s).

Every arm is a :mod:`learned` benchmark named ``ablation_<arm>``
(``<name>_<arm>`` with ``--name``; ``--spec`` picks another arm file): its runs
go to ``runs/eth_ucy_ablation_<arm>``, per-run JSON and checkpoints are
committed under ``benchmarks/results/eth_ucy_ablation_<arm>_runs`` and
``benchmarks/checkpoints/eth_ucy_ablation_<arm>`` (so
``benchmarks/reproduce.py`` re-checks them), and the comparison goes to
``benchmarks/results/ablation.{json,md}``. Killed runs resume. ``--arms``
trains only some of the spec's arms (a long study split over sessions); the
tables still collect every arm's finished runs.

A spec may name another ``dataset`` (a name of
:mod:`metatra_pyg.datasets.registry`; ``eth_ucy`` by default), its
``protocol`` (``loo`` by default), dataset ``options`` (each arm may add its
own, e.g. ``{"relations": "merged"}``), ``horizons`` (seconds) and a
``transfer`` dataset with its ``transfer_options`` (as
:mod:`benchmarks.learned`'s flags); the files are then named after that
dataset instead of ``eth_ucy``.

    python -m benchmarks.ablation --jobs 2
    python -m benchmarks.ablation --spec benchmarks/configs/long_budget.json \
        --name long_budget --folds eth hotel --jobs 2
    python -m benchmarks.ablation --name mgtp_recipe_epochs \
        --spec benchmarks/configs/mgtp_recipe_epochs.json \
        --arms erm ml_first_order --jobs 2
"""
import argparse
import json
import multiprocessing as mp
import os.path as osp
import statistics
from types import SimpleNamespace

from benchmarks.learned import (HERE, arm_config, check_horizons,
                                check_transfer, command_line, commit,
                                default_root, load_spec, result_name,
                                run_one, summarize, write_summary)

from metatra_pyg.datasets import registry

#: Which components an arm has (the columns of the paper's table).
COMPONENTS = ('ML', 'SPT', 'MM')


def arms(spec: dict, args, prefix: str) -> list:
    r"""One :mod:`learned` run namespace per arm of :obj:`spec`. An arm
    with an ``init`` entry (a committed benchmark name, e.g.
    ``"ablation_erm"``) starts each run from that benchmark's checkpoint of
    the same fold and seed; an arm's ``options`` update the spec's dataset
    ``options`` (e.g. ``{"relations": "merged"}``); an arm's
    ``weights_dtype`` and ``inference_only`` override the spec's (e.g. a
    larger model committed in int8). With ``args.arms``, only those arms
    train; the others only collect their finished runs."""
    unknown = sorted(set(args.arms or ()) - set(spec['arms']))
    if unknown:
        raise SystemExit(f'--arms: {", ".join(unknown)} not in the spec '
                         f'(it has {", ".join(spec["arms"])})')
    out = []
    dataset = spec.get('dataset', 'eth_ucy')
    for name in spec['arms']:
        method, config = arm_config(spec, name)
        out.append(SimpleNamespace(
            arm=name, name=f'{prefix}_{name}', method=method,
            run_config=config, folds=args.folds, seeds=spec['seeds'],
            threads=1, root=args.root, progress=False,
            no_train=args.no_train or (args.arms is not None and
                                       name not in args.arms),
            dataset=dataset,
            protocol=spec.get('protocol', registry.LEAVE_ONE_OUT),
            options={**spec.get('options', {}),
                     **spec['arms'][name].get('options', {})},
            horizons=spec.get('horizons', []),
            transfer=spec.get('transfer'),
            transfer_options=spec.get('transfer_options', {}),
            runs=osp.join('runs', f'{dataset}_{prefix}_{name}'),
            init=spec['arms'][name].get('init'),
            weights_dtype=spec['arms'][name].get(
                'weights_dtype', spec.get('weights_dtype', 'float32')),
            inference_only=spec['arms'][name].get(
                'inference_only', spec.get('inference_only', False)),
            command=command_line()))
    return out


def run_arms(spec: dict, args, prefix: str) -> list:
    r"""Runs (or collects) every (arm, fold, seed), two at a time, and
    writes each arm's :mod:`learned` summary; returns the summaries."""
    runs = arms(spec, args, prefix)
    if not args.no_train:  # process the caches once, before any worker
        done = []
        for arm in runs:
            if arm.no_train or arm.options in done:
                continue
            done.append(arm.options)
            for fold in args.folds:
                registry.protocol_splits(arm.dataset, arm.root, arm.protocol,
                                         fold, **arm.options)
            check_horizons(arm)
            if arm.transfer:
                check_transfer(arm)
    jobs = [(fold, seed, arm) for seed in spec['seeds'] for arm in runs
            for fold in args.folds]
    with mp.get_context('spawn').Pool(args.jobs) as pool:
        results = pool.map(run_one, jobs, chunksize=1)
    summaries = []
    for arm in runs:
        mine = [r for r, (_, _, a) in zip(results, jobs)
                if r is not None and a is arm]
        if not mine:
            continue
        summary = summarize(mine, arm)
        summary['arm'] = arm.arm
        summaries.append(write_summary(
            osp.join(HERE, 'results', result_name(arm)), summary))
    return summaries


def cpu_seconds(summary: dict) -> dict:
    r"""Mean, min and max training CPU seconds of an arm's runs."""
    used = [r['train_cpu_seconds'] for e in summary['folds'].values()
            for r in e['runs']]
    return {'mean': statistics.mean(used), 'min': min(used),
            'max': max(used)}


def seed_averages(summary: dict) -> dict:
    r"""seed -> minADE averaged over the arm's folds, for every seed that
    has a run on each of them."""
    folds = summary['folds'].values()
    by_seed = [{r['seed']: r['minADE'] for r in e['runs']} for e in folds]
    seeds = set.intersection(*(set(s) for s in by_seed))
    return {seed: statistics.mean(s[seed] for s in by_seed)
            for seed in sorted(seeds)}


def source_validation(summary: dict) -> float:
    r"""Mean over an arm's runs of the source-validation minADE20 of the
    selected checkpoint: what picks among arms without the target."""
    return statistics.mean(r['best_val_minADE']
                           for e in summary['folds'].values()
                           for r in e['runs'])


def table(summaries: list, spec: dict, label) -> str:
    r"""The comparison table: one row per arm, mean ± std over seeds per
    fold and (with several folds) for the average over folds, the change
    against the ``erm`` arm (when there is one) on the mean and per seed
    (each seed's average over the folds against ERM's of the same seed),
    the mean source-validation minADE20 (:func:`source_validation`) and
    the CPU seconds used."""
    folds = list(summaries[0]['folds'])
    several = len(folds) > 1
    erm = next((s for s in summaries if s['arm'] == 'erm'), None)
    erm_seeds = seed_averages(erm) if erm else {}
    header = (['arm'] + [f'{f} ADE/FDE' for f in folds]
              + (['average ADE/FDE'] if several else [])
              + (['vs ERM (ADE)', 'per seed vs ERM (ADE)'] if erm else [])
              + ['source val ADE', 'train CPU s'])
    rows = ['| ' + ' | '.join(header) + ' |',
            '|' + ' --- |' * len(header)]
    for s in summaries:
        cells = [label(s['arm'])]
        for f in folds:
            e = s['folds'].get(f)
            cells.append(f'{e["minADE"]:.3f}±{e["minADE_std"]:.3f} / '
                         f'{e["minFDE"]:.3f}±{e["minFDE_std"]:.3f}'
                         if e else '')
        a = s['average']
        if several:
            cells.append(f'**{a["minADE"]:.3f}±{a["minADE_std"]:.3f} / '
                         f'{a["minFDE"]:.3f}±{a["minFDE_std"]:.3f}**'
                         if 'minADE' in a else '')
        if erm:
            ours, base = ((a.get('minADE'), erm['average'].get('minADE'))
                          if several else
                          (s['folds'][folds[0]]['minADE'],
                           erm['folds'][folds[0]]['minADE']))
            cells.append(f'{100 * (ours / base - 1):+.1f} %'
                         if ours is not None and base is not None else '')
            mine = seed_averages(s)
            cells.append(', '.join(
                f'{100 * (mine[seed] / erm_seeds[seed] - 1):+.1f} %'
                for seed in mine if seed in erm_seeds))
        cells.append(f'{source_validation(s):.4f}')
        cells.append(f'{cpu_seconds(s)["mean"]:.0f}')
        rows.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(rows) + '\n'


def runs_commit(summaries: list):
    r"""The commit of the arms' runs, as their summaries record it (kept
    when unchanged runs are collected again): one commit, or arm -> commit
    when the arms ran different code."""
    commits = {s['arm']: s['commit'] if 'commit' in s else commit()
               for s in summaries}
    return (next(iter(commits.values())) if len(set(commits.values())) == 1
            else commits)


def write(summaries: list, spec: dict, name: str, description: str,
          label) -> None:
    r"""Writes ``benchmarks/results/<name>.{json,md}``
    (``<dataset>_<name>`` when the spec names a dataset other than
    ETH-UCY)."""
    dataset = spec.get('dataset', 'eth_ucy')
    out = osp.join(HERE, 'results', name if dataset == 'eth_ucy'
                   else f'{dataset}_{name}')
    report = {
        'benchmark': description, 'protocol': summaries[0]['protocol'],
        'evaluation': summaries[0]['evaluation'],
        'budget': {'train_cpu_seconds_per_run': spec['budget_cpu_seconds'],
                   'threads_per_run': 1, 'device': 'CPU',
                   'measured_train_cpu_seconds': {
                       s['arm']: cpu_seconds(s) for s in summaries}},
        'arms': {s['arm']: {'folds': {f: {k: e[k] for k in (
            'minADE', 'minADE_std', 'minFDE', 'minFDE_std')}
            for f, e in s['folds'].items()}, 'average': s['average'],
            'results': f'{dataset}_{name}_{s["arm"]}.json'}
            for s in summaries},
        'dataset': dataset,
        'split_protocol': spec.get('protocol', registry.LEAVE_ONE_OUT),
        'spec': spec, 'commit': runs_commit(summaries),
        'command': command_line(),
    }
    with open(out + '.json', 'w') as f:
        json.dump(report, f, indent=1)
    text = table(summaries, spec, label)
    with open(out + '.md', 'w') as f:
        f.write(text)
    print(text)


def label(arm: str) -> str:
    r"""The arm's name and its components, read from the name's words
    (``ml``, ``spt``, ``mm``; e.g. ``ml_spt_first_order``)."""
    words = arm.split('_')
    return arm + ' (' + ' '.join(
        c + ('✓' if c.lower() in words else '✗') for c in COMPONENTS) + ')'


def run_benchmark(doc: str, name: str, description: str, label) -> None:
    r"""The command line of an arms benchmark: runs (or with ``--no-train``
    collects) every arm of ``benchmarks/configs/<name>.json`` (or
    ``--spec``) on the spec's ``folds`` (default: all five, or ``--folds``)
    and writes ``benchmarks/results/<name>.{json,md}``."""
    p = argparse.ArgumentParser(description=doc.split('\n')[0])
    p.add_argument('--root', help='dataset root (default '
                   '$METATRA_DATA/<the spec\'s dataset folder>)')
    p.add_argument('--spec', default=osp.join(HERE, 'configs', name + '.json'))
    p.add_argument('--folds', nargs='+')
    p.add_argument('--arms', nargs='+', help='train only these arms of the '
                   'spec (default: all); the table still collects every '
                   'arm\'s finished runs')
    p.add_argument('--jobs', type=int, default=2,
                   help='runs in parallel (one process and thread each)')
    p.add_argument('--no-train', action='store_true',
                   help='only collect finished runs and write the tables')
    p.add_argument('--name', default=name, help='name of the results (use '
                   'another with another --spec)')
    args = p.parse_args()
    spec = load_spec(args.spec)
    dataset = spec.get('dataset', 'eth_ucy')
    args.root = args.root or default_root(dataset)
    args.folds = args.folds or spec.get('folds') or registry.protocol_folds(
        dataset, spec.get('protocol', registry.LEAVE_ONE_OUT), args.root,
        spec.get('options'))
    summaries = run_arms(spec, args, args.name)
    if not summaries:
        raise SystemExit('no finished run yet')
    write(summaries, spec, args.name, description, label)


if __name__ == '__main__':
    run_benchmark(__doc__, 'ablation', 'ETH-UCY leave-one-scene-out '
                  'ablation of MGTP at equal training CPU time', label)
