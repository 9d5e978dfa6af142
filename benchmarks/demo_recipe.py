r"""Chooses the demo model's input frame, KL weight, extrapolation and decoder
on the demo's source domains.

Trains ``make demo``'s model once per candidate (target ``erratic``, seed 0,
the demo's 6 epochs, the demo's own best-epoch selection) and records its best
source-validation minADE20 (the selection figure: validation windows of the
four source domains) and its figures on the held-out target (reported, never
used for the choice). Rule: the candidate with the lowest best source-val
minADE20 is picked; :obj:`metatra_pyg.apps.demo.DEMO_MODEL` holds that pick,
and a test checks that it matches ``benchmarks/results/demo_recipe.json``.

Candidates: the CVAE decoder with every input frame, KL weight and
extrapolation of the grid, and the mode decoder (``heading_modes``: heading
frame with the ``last_moving`` heading, edge features; it has no KL weight and
always extrapolates constant velocity). Each candidate trains in
``runs/demo_recipe/<arm>`` and resumes from there when killed; a finished
candidate is not trained again, and a candidate whose row is already in the
results JSON with the same options is read from there.

    python -m benchmarks.demo_recipe [--threads 1]
"""
import argparse
import itertools
import json
import os.path as osp

import torch

from benchmarks.learned import HERE, commit

from metatra_pyg.apps.demo import DEMO_MODEL, run_demo

OUT = osp.join(HERE, 'results', 'demo_recipe')
RUNS = osp.join('runs', 'demo_recipe')
FRAMES = {'scene': dict(input_frame='scene', edge_features=False),
          'heading': dict(input_frame='heading', edge_features=True)}
KL_WEIGHTS = (1.0, 0.1, 0.01)
EXTRAPOLATIONS = ('position', 'velocity')


MODES = {'heading_modes': dict(FRAMES['heading'], decoder='modes',
                               heading='last_moving')}


def candidates() -> dict:
    r"""Arm name -> the :class:`MetaTra` options it sets."""
    grid = {f'{frame}_kl{zeta:g}_{extrapolation}':
            {**FRAMES[frame], 'zeta': zeta, 'extrapolation': extrapolation}
            for frame, zeta, extrapolation in itertools.product(
                FRAMES, KL_WEIGHTS, EXTRAPOLATIONS)}
    return {**grid, **MODES}


def committed_rows() -> dict:
    r"""Arm name -> its row in the committed results JSON (if any)."""
    if not osp.isfile(OUT + '.json'):
        return {}
    with open(OUT + '.json') as f:
        return {row['arm']: row for row in json.load(f)['arms']}


def run_arm(arm: str, options: dict) -> dict:
    r"""Trains (or reads back) one candidate and returns its row."""
    out = osp.join(RUNS, arm)
    path = osp.join(out, 'report.json')
    if not osp.exists(path):
        run_demo(out, progress=False, model_options=options)
    with open(path) as f:
        report = json.load(f)
    results = report['results']
    return {'arm': arm, 'options': options,
            'best_val_minADE': report['training']['history'][
                'best_val_minADE'],
            'target': {name: {key: results[name][key]
                              for key in ('minADE', 'minFDE')}
                       for name in results},
            'seconds': report['seconds']}


def markdown(summary: dict) -> str:
    r"""The table of :obj:`summary` (arms by their selection figure)."""
    lines = ['| arm | source-val minADE20 | target minADE20 / minFDE20 '
             '| seconds |', '| --- | --- | --- | --- |']
    for row in sorted(summary['arms'], key=lambda r: r['best_val_minADE']):
        ours = row['target']['metatra']
        mark = ' (**picked**)' if row['arm'] == summary['picked'] else ''
        lines.append(f'| {row["arm"]}{mark} | {row["best_val_minADE"]:.3f} '
                     f'| {ours["minADE"]:.3f} / {ours["minFDE"]:.3f} '
                     f'| {row["seconds"]:.0f} |')
    cvms = summary['arms'][0]['target']['cvm-s']
    lines.append(f'\nCVM-S (K=20) on the target: {cvms["minADE"]:.3f} / '
                 f'{cvms["minFDE"]:.3f}. Rule: {summary["rule"]}.')
    return '\n'.join(lines) + '\n'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--threads', type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    done = committed_rows()
    rows = [done[arm] if arm in done and done[arm]['options'] == options
            else run_arm(arm, options)
            for arm, options in candidates().items()]
    picked = min(rows, key=lambda r: r['best_val_minADE'])
    summary = {'rule': 'lowest best source-val minADE20 (the target is not '
                       'read for the choice)',
               'protocol': 'demo: target erratic, seed 0, 6 epochs, K=20, '
                           'per-agent minimum, meters',
               'threads': args.threads, 'commit': commit(),
               'base': {k: v for k, v in DEMO_MODEL.items()
                        if k not in picked['options']},
               'picked': picked['arm'], 'arms': rows}
    with open(OUT + '.json', 'w') as f:
        json.dump(summary, f, indent=1)
    with open(OUT + '.md', 'w') as f:
        f.write(markdown(summary))
    print(markdown(summary))


if __name__ == '__main__':
    main()
