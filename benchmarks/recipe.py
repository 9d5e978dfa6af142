r"""The accuracy recipe study: input frame, edge features and augmentation
of the Dual-TT backbone, trained with ERM on ETH-UCY leave-one-scene-out.

Arms (``benchmarks/configs/recipe.json``), each changing the first recipe
(scene-origin inputs, rotation augmentation; its figures at the same budget
are the ``erm`` arm of ``benchmarks/results/ablation.json``, listed as
``first`` here, seeds 0 and 1):

* ``agent_edge``: each agent's inputs relative to its own last observed
  position, neighbours' relative positions and displacements as edge
  features of the relation attention;
* ``heading_edge``: the same, also rotated to the agent's heading (the
  decoder predicts in that frame and is rotated back);
* ``heading_edge_scale``: plus spatial / speed scale augmentation, factors
  log-uniform in [0.7, 2.0];
* ``heading_speed_edge``: the heading frame divided by each agent's mean
  observed step length;
* on top of ``heading_edge_scale``: ``_flip`` (random flips), ``_no_variety``
  (the CVAE objective alone), ``_zeta01`` and ``_zeta001`` (KL weight 0.1
  and 0.01), ``_layers2`` (two transformer layers), ``_hidden128``,
  ``_lr2e3`` (learning rate 2e-3), ``_cv`` (the decoder corrects a
  constant-velocity guess, ``extrapolation="velocity"``) and ``_zeta01_cv``;
  ``_control`` is ``heading_edge_scale`` itself, run again beside them,
  because a CPU second buys a different amount of training on another
  machine or under another load;
* on top of ``heading_edge_scale_zeta01_cv`` (the second batch's pick):
  ``_heads8``, ``_latent32``, ``_wd1e4`` (Adam weight decay 1e-4),
  ``_batch64`` (64-scene batches), ``_cosine`` (a cosine schedule over 5
  epochs after one warm-up epoch) and ``_control`` (the pick, run again).

Budget: the spec's training CPU seconds per run on one thread (validation and
the final test excluded). **Selection rule**: the recipe is chosen by the
mean best source-validation minADE20 over all its runs (the ``_val`` files
of the four source scenes); the held-out scene's figures are reported beside
it and were not used to choose. Scoring: K=20 independent prior samples,
per-agent minimum, meters, 8 observed + 12 predicted steps at 0.4 s.

Every arm is an :mod:`eth_ucy` benchmark named ``recipe_<arm>``; the
comparison goes to ``benchmarks/results/recipe.{json,md}``, with the source
validation figures and the ``first`` row in ``recipe_selection.md``. Killed
runs resume.

    python -m benchmarks.recipe --jobs 2
"""
import json
import os.path as osp
import statistics

from benchmarks.ablation import run_benchmark
from benchmarks.learned import HERE

#: The first recipe's runs at the same budget (the ablation's ERM arm).
FIRST = 'eth_ucy_ablation_erm.json'


def label(arm: str) -> str:
    return arm


def arm_rows(summary: dict, seeds) -> dict:
    r"""Per fold and on average over folds: mean ± std over :obj:`seeds`
    of held-out minADE20 / minFDE20 and of best source-val minADE20."""
    out = {}
    per_seed = {s: {} for s in seeds}
    for fold, e in summary['folds'].items():
        runs = [r for r in e['runs'] if r['seed'] in seeds]
        entry = {}
        for key in ('minADE', 'minFDE', 'best_val_minADE'):
            vals = [r[key] for r in runs]
            entry[key] = statistics.mean(vals)
            entry[key + '_std'] = statistics.stdev(vals) if len(vals) > 1 \
                else 0.0
            for r in runs:
                per_seed[r['seed']].setdefault(key, []).append(r[key])
        out[fold] = entry
    avg = {}
    for key in ('minADE', 'minFDE', 'best_val_minADE'):
        vals = [statistics.mean(v[key]) for v in per_seed.values()
                if len(v.get(key, [])) == len(out)]
        if vals:
            avg[key] = statistics.mean(vals)
            avg[key + '_std'] = statistics.stdev(vals) if len(vals) > 1 \
                else 0.0
    out['average'] = avg
    return out


def selection_table() -> str:
    r"""Writes ``benchmarks/results/recipe_selection.{json,md}``: every arm
    and the first recipe with source-val and held-out figures, and the arm
    the selection rule picks."""
    with open(osp.join(HERE, 'configs', 'recipe.json')) as f:
        spec = json.load(f)
    seeds = spec['seeds']
    arms = {'first': FIRST}
    arms.update({a: f'eth_ucy_recipe_{a}.json' for a in spec['arms']})
    rows = {}
    for arm, name in arms.items():
        path = osp.join(HERE, 'results', name)
        if osp.isfile(path):
            with open(path) as f:
                rows[arm] = arm_rows(json.load(f), seeds)
    complete = {a: r for a, r in rows.items()
                if 'best_val_minADE' in r['average']}
    pick = min(complete, key=lambda a: complete[a]['average'][
        'best_val_minADE']) if complete else None
    folds = [f for f in rows['first'] if f != 'average']
    head = ['arm', 'source-val minADE20'] + [f'{f} ADE/FDE' for f in folds] \
        + ['average ADE/FDE']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + ' --- |' * len(head)]
    for arm, r in rows.items():
        a = r['average']
        cells = [arm + (' (picked)' if arm == pick else ''),
                 f'{a["best_val_minADE"]:.3f}±{a["best_val_minADE_std"]:.3f}'
                 if 'best_val_minADE' in a else '']
        for f in folds + ['average']:
            e = r.get(f, {})
            cells.append(f'{e["minADE"]:.3f}±{e["minADE_std"]:.3f} / '
                         f'{e["minFDE"]:.3f}±{e["minFDE_std"]:.3f}'
                         if 'minADE' in e else '')
        lines.append('| ' + ' | '.join(cells) + ' |')
    text = '\n'.join(lines) + '\n'
    with open(osp.join(HERE, 'results', 'recipe_selection.md'), 'w') as f:
        f.write(text)
    with open(osp.join(HERE, 'results', 'recipe_selection.json'), 'w') as f:
        json.dump({'seeds': seeds, 'rule': 'lowest mean best source-val '
                   'minADE20 over all runs', 'picked': pick, 'arms': rows},
                  f, indent=1)
    print(text)
    return text


if __name__ == '__main__':
    try:
        run_benchmark(__doc__, 'recipe', 'ETH-UCY leave-one-scene-out recipe '
                      'study of the Dual-TT backbone (ERM) at equal training '
                      'CPU time', label)
    finally:
        selection_table()
