r"""Re-scores the committed checkpoints of a benchmark under other dataset
options, e.g. ETH-UCY with the eth test scene at MID's scale.

For each result JSON of :mod:`benchmarks.learned` named on the command line
(``benchmarks/results/<dataset>_<name>.json``), loads every committed
checkpoint (``benchmarks/checkpoints/<dataset>_<name>/<fold>_s<seed>.pt``),
scores it on the test split of its fold built with the JSON's dataset options
updated by ``--options``, with the JSON's evaluation (K, reduction, seed), and
scores constant velocity and CVM-S (K=20) on the same windows. Nothing is
trained and no selection is made: the checkpoints are those the benchmark
selected on its source validation splits. Writes
``benchmarks/results/<dataset>_<name>_<suffix>.{json,md}``; the JSON names
the checkpoints it read (``checkpoints_of``), so ``benchmarks/reproduce.py``
re-scores it too.

    METATRA_DATA=../shared/data python -m benchmarks.rescore \
        eth_ucy_dualtt_erm eth_ucy_dualtt_erm_second \
        eth_ucy_dualtt_erm_first \
        --options '{"eth_test_scale": 0.6}' --suffix mid_eth
"""
import argparse
import json
import os.path as osp
import statistics
import sys
from typing import Dict, List

import torch
from tqdm import tqdm

from benchmarks import artifacts
from benchmarks.learned import (baseline_scores, commit, default_root,
                                markdown, mean_std)

from metatra_pyg.engine.checkpoint import load_model
from metatra_pyg.datasets import registry
from metatra_pyg.analysis.evaluation import evaluate

HERE = osp.dirname(osp.abspath(__file__))


def rescore(name: str, options: Dict, suffix: str, command: str) -> Dict:
    r"""The summary of :obj:`name`'s committed checkpoints re-scored with
    the dataset options updated by :obj:`options`."""
    with open(osp.join(HERE, 'results', f'{name}.json')) as f:
        source = json.load(f)
    dataset = source.get('dataset', 'eth_ucy')
    protocol = source.get('split_protocol', registry.LEAVE_ONE_OUT)
    dataset_options = {**source.get('dataset_options', {}), **options}
    evaluation = source['evaluation']
    folds, per_seed = {}, {}
    for label, entry in tqdm(source['folds'].items(), desc=name,
                             leave=False):
        test = registry.protocol_test_split(
            dataset, default_root(dataset), protocol,
            registry.fold_of(label, protocol), **dataset_options)
        runs = []
        for run in entry['runs']:
            model = load_model(osp.join(HERE, 'checkpoints', name,
                                        f'{label}_s{run["seed"]}.pt'))
            res = evaluate(model, test, progress=False, **evaluation)
            runs.append({'fold': label, 'seed': run['seed'],
                         'minADE': res['minADE'], 'minFDE': res['minFDE'],
                         'num_windows': res['num_windows'],
                         'num_agents': res['num_agents'],
                         'source_minADE': run['minADE'],
                         'source_minFDE': run['minFDE']})
            per_seed.setdefault(run['seed'], []).append(runs[-1])
        fold = {'runs': runs}
        for m in ('minADE', 'minFDE'):
            fold[m], fold[f'{m}_std'] = mean_std([r[m] for r in runs])
        fold['baselines'] = baseline_scores(test, evaluation)
        folds[label] = fold
    average = {'seeds': sorted(s for s, rs in per_seed.items()
                               if len(rs) == len(folds))}
    for m in ('minADE', 'minFDE'):
        seed_avgs = [statistics.mean(r[m] for r in per_seed[s])
                     for s in average['seeds']]
        if seed_avgs:
            average[m], average[f'{m}_std'] = mean_std(seed_avgs)
    for model_name in ('cv', 'cvm-s'):
        average[model_name] = {m: statistics.mean(
            f['baselines'][model_name][m] for f in folds.values())
            for m in ('minADE', 'minFDE')}
    return {**{k: v for k, v in source.items()
               if k not in ('folds', 'average', 'commit', 'command')},
            'method': f'{source["method"]}_{suffix}',
            'dataset_options': dataset_options,
            'checkpoints_of': name, 'rescored_options': options,
            'folds': folds, 'average': average,
            'commit': commit(), 'command': command}


def baseline_rows(summary: Dict) -> List[str]:
    unit = summary['protocol'].get('unit', 'm')
    rows = ['', f'| fold | CV minADE / minFDE ({unit}) | CVM-S (K=20) '
            f'minADE / minFDE ({unit}) |', '| --- | --- | --- |']
    for label, fold in list(summary['folds'].items()) + [
            ('**average**', {'baselines': summary['average']})]:
        b = fold['baselines']
        rows.append(f'| {label} | {b["cv"]["minADE"]:.3f} / '
                    f'{b["cv"]["minFDE"]:.3f} | {b["cvm-s"]["minADE"]:.3f} '
                    f'/ {b["cvm-s"]["minFDE"]:.3f} |')
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('results', nargs='+', help='benchmark names, e.g. '
                   'eth_ucy_dualtt_erm (benchmarks/results/<name>.json)')
    p.add_argument('--options', type=json.loads, required=True,
                   help='dataset options as JSON, e.g. '
                   '\'{"eth_test_scale": 0.6}\'')
    p.add_argument('--suffix', required=True,
                   help='appended to the names of the written files')
    p.add_argument('--threads', type=int, default=1)
    args = p.parse_args()
    for name in args.results:
        absent = artifacts.missing(name)
        if absent or not osp.isdir(osp.join(HERE, 'checkpoints', name)):
            sys.exit(artifacts.missing_line(name, absent, len(
                artifacts.by_benchmark(artifacts.read_manifest()).get(
                    name, []))))
    torch.set_num_threads(args.threads)
    command = 'python -m benchmarks.rescore ' + ' '.join(
        args.results) + f" --options '{json.dumps(args.options)}' " \
        f'--suffix {args.suffix}'
    for name in args.results:
        summary = rescore(name, args.options, args.suffix, command)
        out = osp.join(HERE, 'results', f'{name}_{args.suffix}')
        with open(out + '.json', 'w') as f:
            json.dump(summary, f, indent=1)
        header = (f'Committed checkpoints of `{name}` re-scored with the '
                  f'dataset options `{json.dumps(args.options)}` (`{command}`'
                  f'); figures of a scaled split are in the scaled unit.\n')
        with open(out + '.md', 'w') as f:
            lines = [header, markdown(summary)] + baseline_rows(summary)
            f.write('\n'.join(lines) + '\n')
        a = summary['average']
        print(f'{name}_{args.suffix}: average {a["minADE"]:.3f} / '
              f'{a["minFDE"]:.3f}; written to {out}.json')


if __name__ == '__main__':
    main()
