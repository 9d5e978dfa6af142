r"""Constant-velocity baselines on every dataset with staged data.

For each dataset (ETH-UCY, SDD TrajNet in pixels, all-agent SDD in pixels,
NBA), scores CV (K = 1) and CVM-S (K = 20, 25 degree heading noise) on the
target test split of every fold of its leave-one-domain-out protocol with
:func:`metatra_pyg.apps.scoring.evaluate_folds`. NBA is also scored at the 1,
2, 3 and 4 s horizons, both at its default 5 + 10 steps of 0.4 s and at LED's
10 + 20 steps of 0.2 s (where all four horizons are whole steps). ETH-UCY is
scored both ways: with Social-GAN's windows (the
default) and with the windows that span a time gap dropped
(:obj:`even_spacing=True`). Writes

* ``<out>/baselines_<dataset>.json``: per variant its dataset options and
  the :func:`~metatra_pyg.apps.scoring.evaluate_folds` result of each model,
* ``<out>/baselines.md``: minADE / minFDE per fold as markdown tables, for
  every dataset with a JSON file in ``<out>`` (run now or before),
* ``<stats_out>/<dataset>_stats.{json,png}``: per-domain density, speed and
  acceleration (:func:`metatra_pyg.analysis.stats.domain_statistics`) of the
  dataset's :meth:`~metatra_pyg.datasets.TrajectoryDataset.domain_tables`.

Run from the repository root (one thread; processed scenes are cached, see
:func:`metatra_pyg.datasets.default_cache_dir`)::

    METATRA_DATA=../shared/data .venv/bin/python -m benchmarks.baselines
"""
import argparse
import json
import os
import os.path as osp
from typing import Dict, List

import torch
from tqdm import tqdm

from metatra_pyg.analysis import stats
from metatra_pyg.apps.scoring import evaluate_folds
from metatra_pyg.datasets import registry
from metatra_pyg.models.baselines import CVMS, ConstantVelocity

#: Per dataset: its variants (name -> constructor options), the options of
#: its statistics tables, and per variant the horizons (s) reported besides
#: the full one (whole numbers of steps only).
BENCHMARKS: Dict[str, Dict] = {
    'eth_ucy': {'variants': {'social_gan': {},
                             'even_spacing': {'even_spacing': True}},
                'stats': {}, 'horizons': {}},
    'sdd': {'variants': {'px': {'unit': 'px'}}, 'stats': {'unit': 'px'},
            'horizons': {}},
    'sdd_all': {'variants': {'px': {'unit': 'px'}}, 'stats': {'unit': 'px'},
                'horizons': {}},
    # At 0.4 s steps 1 s and 3 s are not whole steps, so that variant reports
    # 0.8 s and 2.8 s; at 0.2 s (LED's 10 + 20) 1, 2, 3 and 4 s are exact.
    'nba': {'variants': {'dt0.4': {'dt': 0.4},
                         'dt0.2': {'dt': 0.2, 'obs_len': 10, 'pred_len': 20}},
            'stats': {'dt': 0.4},
            'horizons': {'dt0.4': (0.8, 2.0, 2.8, 4.0),
                         'dt0.2': (1.0, 2.0, 3.0, 4.0)}},
}
#: Heading noise of CVM-S, degrees (the CLI's default).
CVMS_SIGMA = 25.0


def baselines(pred_len: int) -> Dict[str, tuple]:
    r"""Model name -> :obj:`(predictor, K)`."""
    return {'cv': (ConstantVelocity(pred_len), 1),
            'cvm-s': (CVMS(pred_len, CVMS_SIGMA), 20)}


def portable(root: str) -> str:
    r""":obj:`root` as written in the results: relative to
    :obj:`$METATRA_DATA` when it lies there, else to the working folder."""
    base = os.environ.get('METATRA_DATA')
    if base and osp.abspath(root).startswith(osp.abspath(base) + os.sep):
        return osp.join('$METATRA_DATA', osp.relpath(root, base))
    return osp.relpath(root)


def run_dataset(name: str, root: str) -> Dict:
    r"""Every variant and baseline of one dataset (see :data:`BENCHMARKS`)."""
    spec = BENCHMARKS[name]
    folds = registry.folds(name)
    out = {'dataset': name, 'root': portable(root), 'variants': {}}
    for variant, options in spec['variants'].items():
        pred_len = options.get('pred_len',
                               registry.default_option(name, 'pred_len'))
        results = {'options': options}
        for model_name, (model, k) in baselines(pred_len).items():
            result = evaluate_folds(name, root, folds, model, k, options,
                                    horizons_s=spec['horizons'].get(
                                        variant, ()),
                                    progress=False)
            result['model'] = repr(model)
            results[model_name] = result
        out['variants'][variant] = results
    return out


def write_stats(name: str, root: str, folder: str) -> Dict:
    r"""Writes :obj:`<folder>/<name>_stats.{json,png}`; returns the
    statistics."""
    cls = registry.dataset_class(name)
    result = stats.domain_statistics(
        cls.domain_tables(root, **BENCHMARKS[name]['stats']))
    stats.save_statistics(result, osp.join(folder, f'{name}_stats.json'))
    stats.plot_statistics(result, osp.join(folder, f'{name}_stats.png'),
                          title=name)
    return result


def markdown(results: List[Dict]) -> str:
    r"""One minADE / minFDE table per dataset variant."""
    parts = ['# Baselines: leave-one-domain-out target test',
             '', 'Written by `benchmarks/baselines.py`; minADE / minFDE '
             '(best of K, per agent) in the dataset unit.', '']
    for res in results:
        for variant, runs in res['variants'].items():
            models = [m for m in runs if m != 'options']
            first = runs[models[0]]
            protocol = first['protocol']
            folds = list(first['folds'])
            parts += [f'## {res["dataset"]} ({variant})', '',
                      f'options `{json.dumps(runs["options"])}`; '
                      f'{protocol["obs_len"]} + {protocol["pred_len"]} steps '
                      f'of {protocol["dt"]:g} s, unit {protocol["unit"]}', '',
                      '| model | K | ' + ' | '.join(folds) + ' | average |',
                      '| --- | --- |' + ' --- |' * (len(folds) + 1)]
            for m in models:
                r = runs[m]
                cells = [f'{v["minADE"]:.3f} / {v["minFDE"]:.3f}'
                         for v in r['folds'].values()]
                avg = r.get('average', next(iter(r['folds'].values())))
                cells.append(f'{avg["minADE"]:.3f} / {avg["minFDE"]:.3f}')
                parts.append(f'| {m} | {r["k"]} | ' + ' | '.join(cells) + ' |')
            windows = ', '.join(f'{f} {v["num_windows"]}'
                                for f, v in first['folds'].items())
            parts += ['', f'Windows per fold: {windows}.', '']
            horizons = {m: runs[m]['folds'] for m in models
                        if 'horizons' in next(iter(runs[m]['folds'].values()))}
            for m, per_fold in horizons.items():
                parts += [f'{m} by horizon (minADE / minFDE):', '',
                          '| fold | ' + ' | '.join(
                              next(iter(per_fold.values()))['horizons']) +
                          ' |', '| --- |' + ' --- |' * len(
                              next(iter(per_fold.values()))['horizons'])]
                for fold, v in per_fold.items():
                    parts.append(f'| {fold} | ' + ' | '.join(
                        f'{h["minADE"]:.3f} / {h["minFDE"]:.3f}'
                        for h in v['horizons'].values()) + ' |')
                parts.append('')
    return '\n'.join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--datasets', nargs='*', default=list(BENCHMARKS),
                        choices=list(BENCHMARKS))
    parser.add_argument('--out', default='benchmarks/results')
    parser.add_argument('--stats-out', default='docs/stats')
    args = parser.parse_args()
    torch.set_num_threads(1)
    os.makedirs(args.out, exist_ok=True)
    os.makedirs(args.stats_out, exist_ok=True)
    for name in tqdm(args.datasets, desc='datasets'):
        root = registry.default_root(name)
        write_stats(name, root, args.stats_out)
        res = run_dataset(name, root)
        with open(osp.join(args.out, f'baselines_{name}.json'), 'w') as f:
            json.dump(res, f, indent=1)
    # The table covers every dataset with results, run now or before.
    results = []
    for name in BENCHMARKS:
        path = osp.join(args.out, f'baselines_{name}.json')
        if osp.isfile(path):
            with open(path) as f:
                results.append(json.load(f))
    with open(osp.join(args.out, 'baselines.md'), 'w') as f:
        f.write(markdown(results) + '\n')


if __name__ == '__main__':
    main()
