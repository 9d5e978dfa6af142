r"""Re-evaluates the committed checkpoints and checks the committed numbers.

For every ``benchmarks/results/<dataset>_<name>.json`` of
:mod:`benchmarks.learned` that has checkpoints (or those named on the command
line) it loads ``benchmarks/checkpoints/<dataset>_<name>/<fold>_s<seed>.pt``,
scores it on the test split of its fold (the dataset, protocol and dataset
options stored in the JSON; ETH-UCY leave-one-scene-out for the JSON files
that predate them) with the evaluation stored in the JSON, prints each
figure next to the committed one, and exits with status 1 if any differs by
more than ``--tolerance`` (in the dataset's unit). Runs scored zero-shot on
another dataset (``--transfer``) are re-scored there too, and the files of
:mod:`benchmarks.rescore` (other dataset options, the checkpoints of the
benchmark their ``checkpoints_of`` names) with their options.

    METATRA_DATA=../shared/data python -m benchmarks.reproduce

The datasets are read under ``$METATRA_DATA`` (else the checkout's
``datasets/``). Checkpoints that are not in the working tree are listed in
``benchmarks/artifacts.json``: a benchmark with missing files is reported
in one line naming the command that gets them, and counts as not
reproduced; ``--fetch`` gets them first (:mod:`benchmarks.artifacts`).
"""
import argparse
import glob
import json
import os.path as osp
import sys

import torch

from benchmarks import artifacts
from benchmarks.learned import default_root

from metatra_pyg.engine.checkpoint import load_model
from metatra_pyg.datasets import registry
from metatra_pyg.analysis.evaluation import evaluate

HERE = osp.dirname(osp.abspath(__file__))


def check(model, test, run: dict, evaluation: dict, tolerance: float,
          where: str) -> bool:
    r"""Scores :obj:`model` on :obj:`test`, prints each figure next to the
    committed one of :obj:`run`; whether all agree."""
    res = evaluate(model, test, progress=False, **evaluation)
    ok = True
    for m in ('minADE', 'minFDE'):
        diff = abs(res[m] - run[m])
        ok &= diff <= tolerance
        print(f'  {where} {m} {res[m]:.4f} (committed {run[m]:.4f}) '
              f'{"ok" if diff <= tolerance else "MISMATCH"}')
    return ok


def checkpoints_of(path: str, summary: dict) -> str:
    r"""The checkpoint folder (under ``benchmarks/checkpoints``) of the
    result JSON :obj:`path` holding :obj:`summary`: its ``checkpoints_of``,
    else its own name."""
    return summary.get('checkpoints_of',
                       osp.splitext(osp.basename(path))[0])


def reproduce(path: str, summary: dict, tolerance: float) -> bool:
    name = checkpoints_of(path, summary)
    absent = artifacts.missing(name, osp.join(HERE, 'checkpoints'))
    if absent:
        total = len(artifacts.by_benchmark(artifacts.read_manifest())[name])
        print(f'{osp.basename(path)}: not scored; '
              f'{artifacts.missing_line(name, absent, total)}')
        return False
    dataset = summary.get('dataset', 'eth_ucy')
    protocol = summary.get('split_protocol', registry.LEAVE_ONE_OUT)
    transfer = summary.get('transfer')
    ok = True
    print(f'{osp.basename(path)}: {summary["method"]}, protocol '
          f'{summary["protocol"]}, dataset options '
          f'{summary.get("dataset_options", {})}')
    for fold, entry in summary['folds'].items():
        test = registry.protocol_test_split(
            dataset, default_root(dataset), protocol,
            registry.fold_of(fold, protocol),
            **summary.get('dataset_options', {}))
        for run in entry['runs']:
            model = load_model(osp.join(HERE, 'checkpoints', name,
                                        f'{fold}_s{run["seed"]}.pt'))
            where = f'{fold:<6} seed {run["seed"]}'
            ok &= check(model, test, run, summary['evaluation'], tolerance,
                        where)
            for domain, figures in run.get('transfer', {}).items():
                target = registry.protocol_test_split(
                    transfer['dataset'], default_root(transfer['dataset']),
                    registry.LEAVE_ONE_OUT, domain,
                    **transfer['dataset_options'])
                ok &= check(model, target, figures, summary['evaluation'],
                            tolerance, f'{where} -> {domain}')
    return ok


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('results', nargs='*', help='result JSON files (default: '
                   'every benchmarks/results/<name>.json whose '
                   'checkpoints are in benchmarks/artifacts.json)')
    p.add_argument('--tolerance', type=float, default=1e-4)
    p.add_argument('--threads', type=int, default=1)
    p.add_argument('--fetch', action='store_true', help='first get the '
                   'missing checkpoints (python -m benchmarks.artifacts '
                   'fetch)')
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    summaries = {}
    for p in args.results or sorted(
            glob.glob(osp.join(HERE, 'results', '*.json'))):
        if not osp.isfile(p):
            sys.exit(f'{p}: no such results file (give a path such as '
                     f'benchmarks/results/<name>.json)')
        with open(p) as f:
            summaries[p] = json.load(f)
    known = artifacts.by_benchmark(artifacts.read_manifest())
    if not args.results:
        summaries = {p: s for p, s in summaries.items()
                     if checkpoints_of(p, s) in known or osp.isdir(
                         osp.join(HERE, 'checkpoints', checkpoints_of(p, s)))}
    if not summaries:
        sys.exit('no committed results with checkpoints found')
    if args.fetch:  # what cannot be fetched is reported, not scored
        for name in sorted({checkpoints_of(p, s)
                            for p, s in summaries.items()} & set(known)):
            try:
                artifacts.fetch([name])
            except artifacts.ArtifactError as e:
                print(f'{name}: not fetched: {e}')
    ok = all([reproduce(p, s, args.tolerance)
              for p, s in summaries.items()])
    print('all figures reproduced' if ok else
          'some figures differ or were not scored (above)')
    sys.exit(0 if ok else 1)


if __name__ == '__main__':
    main()
