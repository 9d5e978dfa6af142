r"""Which model-selection rule picks the better recipe for an unseen scene?
Source ``_val`` selection against leave-one-source-domain-out (LOSDO)
selection, on the arms of the recipe study (ETH-UCY, ERM).

* **Source-val rule** (what ``benchmarks/recipe.py`` uses): the recipe with
  the lowest mean best source-validation minADE20 of its runs for that fold
  (the ``_val`` files of the four source scenes).
* **LOSDO rule** (DomainBed's "leave-one-domain-out"): for the target scene
  ``t`` and each of its source scenes ``s``, train on the sources but ``s``
  and score on ``s``'s ``_val`` files; the recipe with the lowest mean over
  ``s`` is picked. Neither rule reads ``t``.

A run trained without ``s`` and ``t`` serves both targets: its score on
``s`` counts for target ``t`` and its score on ``t`` for target ``s``. So each
recipe needs one run per unordered pair of the five scenes (10 runs), and no
checkpoint selection happens inside a run: the final weights are scored
(``last.pt``), because picking an epoch on ``s`` would let ``s`` into the
figure used for target ``s``. zara3 and uni_examples are always trained on.
The figures of the recipe study are those of its seeds (0 and 1).

The figure the rules are judged by is each picked recipe's held-out-scene
minADE20 from the recipe study (``benchmarks/results/recipe.json``; the first
recipe is the ``erm`` arm of ``benchmarks/results/ablation.json``, the same
config and budget). Budget per run: the spec's training CPU seconds on one
thread. Writes ``benchmarks/results/selection.{json,md}`` and one JSON per
run under ``benchmarks/results/selection_runs/`` (no checkpoints are
committed: these runs only rank recipes). Killed runs resume.

    python -m benchmarks.selection --jobs 2
"""
import argparse
import itertools
import json
import multiprocessing as mp
import os
import os.path as osp
import statistics

import torch

from benchmarks.learned import EVAL, HERE, arm_config, commit, default_root, \
    load_spec
from benchmarks.recipe import arm_rows

from metatra_pyg.engine.checkpoint import load_model
from metatra_pyg.datasets.eth_ucy import ETHUCY, FOLDS
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.apps.experiment import hold_out_source, train_fold

RUNS = osp.join(HERE, 'results', 'selection_runs')


def source_val(root: str, target: str, source: str):
    r"""The ``_val`` scenes of :obj:`source` in the fold of :obj:`target`."""
    train, val, _ = ETHUCY.leave_one_domain_out(target, root)
    return hold_out_source(train, val, source)[1]


def run_pair(job) -> dict:
    r"""Trains arm :obj:`arm` without scenes :obj:`a` and :obj:`b` and
    scores its final weights on both scenes' ``_val`` files."""
    arm, a, b, seed, args = job
    name = f'{arm}_{a}_{b}_s{seed}'
    out = osp.join(RUNS, name + '.json')
    if osp.isfile(out):
        with open(out) as f:
            return json.load(f)
    torch.set_num_threads(1)
    method, config = arm_config(args.spec, arm)
    config['train']['val_every'] = 10 ** 6  # validates at the end only
    run_dir = osp.join('runs', 'selection', name)
    history = train_fold('eth_ucy', args.root, a, run_dir, config,
                         method=method, seed=seed, threads=1,
                         progress=False, validation_domain=b)
    model = load_model(osp.join(run_dir, 'last.pt'))
    scores = {}
    for target, held in ((a, b), (b, a)):
        res = evaluate(model, source_val(args.root, target, held),
                       progress=False, **EVAL)
        scores[held] = {'minADE': res['minADE'], 'minFDE': res['minFDE'],
                        'num_windows': res['num_windows']}
    result = {'arm': arm, 'held_out': [a, b], 'seed': seed,
              'val_scores': scores,
              'train_cpu_seconds': history['epochs'][-1][
                  'train_cpu_seconds']}
    os.makedirs(RUNS, exist_ok=True)
    with open(out, 'w') as f:
        json.dump(result, f, indent=1)
    print(f'{name}: {a} {scores[a]["minADE"]:.3f}, {b} '
          f'{scores[b]["minADE"]:.3f}', flush=True)
    return result


def study_figures(arm: str) -> dict:
    r"""Per fold: mean best source-val minADE20 and mean held-out minADE20
    / minFDE20 of an arm of the recipe study, over the study's seeds."""
    name = 'ablation_erm' if arm == 'first' else f'recipe_{arm}'
    with open(osp.join(HERE, 'results', f'eth_ucy_{name}.json')) as f:
        summary = json.load(f)
    with open(osp.join(HERE, 'configs', 'recipe.json')) as f:
        seeds = json.load(f)['seeds']
    rows = arm_rows(summary, seeds)
    return {fold: {'source_val': e['best_val_minADE'],
                   'target_minADE': e['minADE'], 'target_minFDE': e['minFDE']}
            for fold, e in rows.items() if fold != 'average'}


def summarize(results: list, arms: list) -> dict:
    losdo = {arm: {} for arm in arms}
    for t in FOLDS:
        for arm in arms:
            vals = [r['val_scores'][s]['minADE'] for r in results
                    if r['arm'] == arm and t in r['held_out']
                    for s in r['held_out'] if s != t]
            losdo[arm][t] = statistics.mean(vals) if len(vals) == 4 else None
    # Arms whose ten runs are not all finished are left out.
    arms = [a for a in arms if all(v is not None for v in losdo[a].values())]
    study = {arm: study_figures(arm) for arm in arms}
    folds = {}
    for t in FOLDS:
        by_val = min(arms, key=lambda a: study[a][t]['source_val'])
        by_losdo = min(arms, key=lambda a: losdo[a][t])
        best = min(arms, key=lambda a: study[a][t]['target_minADE'])
        folds[t] = {
            'losdo_minADE': {a: losdo[a][t] for a in arms},
            'source_val_minADE': {a: study[a][t]['source_val']
                                  for a in arms},
            'pick_source_val': by_val, 'pick_losdo': by_losdo,
            'oracle': best,
            'target_minADE_source_val_pick': study[by_val][t][
                'target_minADE'],
            'target_minADE_losdo_pick': study[by_losdo][t]['target_minADE'],
            'target_minADE_oracle': study[best][t]['target_minADE']}
    avg = {key: statistics.mean(f[key] for f in folds.values())
           for key in ('target_minADE_source_val_pick',
                       'target_minADE_losdo_pick', 'target_minADE_oracle')
           } if folds else {}
    return {'arms': arms, 'folds': folds, 'average': avg, 'study': study}


def markdown(summary: dict, arms: list) -> str:
    head = (['target', 'rule'] + arms + ['pick', 'pick\'s held-out minADE20'])
    rows = ['| ' + ' | '.join(head) + ' |', '|' + ' --- |' * len(head)]
    for t, f in summary['folds'].items():
        for rule, key in (('source val', 'source_val'), ('LOSDO', 'losdo')):
            scores = f[f'{key}_minADE']
            rows.append('| ' + ' | '.join(
                [t, rule] + [f'{scores[a]:.3f}' for a in arms] +
                [f[f'pick_{key}'],
                 f'{f[f"target_minADE_{key}_pick"]:.3f}']) + ' |')
    a = summary['average']
    if a:
        rows.append(f'\nAverage held-out minADE20 of the picks: source val '
                    f'{a["target_minADE_source_val_pick"]:.3f}, LOSDO '
                    f'{a["target_minADE_losdo_pick"]:.3f} (best arm per fold '
                    f'in hindsight: {a["target_minADE_oracle"]:.3f}).')
    return '\n'.join(rows) + '\n'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=default_root())
    p.add_argument('--spec', default=osp.join(HERE, 'configs',
                                              'selection.json'))
    p.add_argument('--jobs', type=int, default=2)
    p.add_argument('--no-train', action='store_true')
    args = p.parse_args()
    args.spec = load_spec(args.spec)
    arms = list(args.spec['arms'])
    jobs = [(arm, a, b, seed, args) for seed in args.spec['seeds']
            for arm in arms for a, b in itertools.combinations(FOLDS, 2)]
    if args.no_train:
        results = [run_pair(j) for j in jobs if osp.isfile(osp.join(
            RUNS, f'{j[0]}_{j[1]}_{j[2]}_s{j[3]}.json'))]
    else:
        for fold in FOLDS:  # process the caches once, before any worker
            ETHUCY.leave_one_domain_out(fold, args.root)
        with mp.get_context('spawn').Pool(args.jobs) as pool:
            results = pool.map(run_pair, jobs, chunksize=1)
    summary = summarize(results, arms)
    arms = summary['arms']
    summary.update(spec=args.spec, commit=commit(),
                   command='python -m benchmarks.selection',
                   evaluation=EVAL)
    with open(osp.join(HERE, 'results', 'selection.json'), 'w') as f:
        json.dump(summary, f, indent=1)
    text = markdown(summary, arms)
    with open(osp.join(HERE, 'results', 'selection.md'), 'w') as f:
        f.write(text)
    print(text)


if __name__ == '__main__':
    main()
