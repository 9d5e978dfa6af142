r"""Builds the pretrained models shipped with the package
(``metatra_pyg/weights/``: checkpoints and ``manifest.json``, see
:mod:`metatra_pyg.apps.pretrained`) from committed benchmarks, all with the
mode decoder of the headline recipe: one model per ETH-UCY fold
(``eth_ucy/<held-out scene>``), the model of all ETH-UCY scenes
(``eth_ucy/all``, the one for your own pedestrian data), the NBA model of
the split by game (``nba/games``, meters) and the SDD model of the TrajNet
split (``sdd/trajnet``, pixels).

Selection rule (source data only): per fold, the seed with the lowest best
source-validation minADE20 (``best_val_minADE`` of the run in the result
JSON; the held-out or test figures are not read to choose). The checkpoint
is copied byte for byte from ``benchmarks/checkpoints/<benchmark>/``
(weights only, float16), so git stores it once.

    python benchmarks/pretrained.py            # rewrites metatra_pyg/weights
    python benchmarks/pretrained.py --check    # exit 1 if they differ
"""
import argparse
import json
import os.path as osp
import shutil
import sys
from typing import Dict, List

from metatra_pyg.apps.pretrained import sha256_of

HERE = osp.dirname(osp.abspath(__file__))
WEIGHTS = osp.join(osp.dirname(HERE), 'metatra_pyg', 'weights')
RULE = ('the seed with the lowest best source-validation minADE20 of the '
        'benchmark\'s seeds')


def pick_runs(summary: Dict) -> Dict[str, Dict]:
    r"""Per fold, the run of :data:`RULE`."""
    return {fold: min(entry['runs'], key=lambda r: r['best_val_minADE'])
            for fold, entry in summary['folds'].items()}


#: The committed benchmarks whose models are shipped, in manifest order.
BENCHMARKS = ('eth_ucy_dualtt_erm', 'eth_ucy_all_decoder_modes_30epochs',
              'nba_games_decoder_modes_30epochs',
              'sdd_trajnet_decoder_modes_30epochs')


def manifest_entries(benchmark: str) -> List[Dict]:
    r"""The manifest entries of :obj:`benchmark` (a result name such as
    :obj:`"eth_ucy_dualtt_erm"`), with the source checkpoint of each under
    :obj:`"source"`. A model is named :obj:`<dataset>/<fold>`, the fold
    being the held-out domain, or the protocol for a standard protocol's
    fixed split (:func:`~metatra_pyg.datasets.registry.fold_label`)."""
    result = osp.join('benchmarks', 'results', f'{benchmark}.json')
    with open(osp.join(osp.dirname(HERE), result)) as f:
        summary = json.load(f)
    dataset = summary.get('dataset', 'eth_ucy')
    protocol = summary.get('split_protocol', 'loo')
    entries = []
    for fold, run in pick_runs(summary).items():
        source = osp.join('benchmarks', 'checkpoints', benchmark,
                          f'{fold}_s{run["seed"]}.pt')
        path = osp.join(osp.dirname(HERE), source)
        entries.append({
            'name': f'{dataset}/{fold}', 'dataset': dataset, 'fold': fold,
            'protocol': protocol, 'file': f'{dataset}_{fold}.pt',
            'sha256': sha256_of(path), 'size': osp.getsize(path),
            'backbone': summary['config']['backbone'],
            'unit': summary['protocol']['unit'],
            'source': source, 'benchmark': result,
            'selection': f'{RULE}: seed {run["seed"]} of '
                         f'{", ".join(map(str, summary["seeds"]))}',
            'source_val_minADE20': run['best_val_minADE'],
            'held_out_minADE20': run['minADE'],
            'held_out_minFDE20': run['minFDE']})
    return entries


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--benchmarks', nargs='+', default=list(BENCHMARKS),
                   help='the benchmarks (benchmarks/results/<name>.json)')
    p.add_argument('--check', action='store_true',
                   help='only compare with metatra_pyg/weights')
    args = p.parse_args()
    entries = [e for b in args.benchmarks for e in manifest_entries(b)]
    text = json.dumps({'models': entries}, indent=1) + '\n'
    manifest = osp.join(WEIGHTS, 'manifest.json')
    if args.check:
        same = osp.isfile(manifest) and open(manifest).read() == text and \
            all(osp.isfile(osp.join(WEIGHTS, e['file'])) and sha256_of(
                osp.join(WEIGHTS, e['file'])) == e['sha256'] for e in entries)
        print('metatra_pyg/weights is up to date' if same else
              'metatra_pyg/weights differs; rerun without --check')
        sys.exit(0 if same else 1)
    for e in entries:
        shutil.copyfile(osp.join(osp.dirname(HERE), e['source']),
                        osp.join(WEIGHTS, e['file']))
        print(f'{e["name"]}: {e["selection"]} ({e["source"]})')
    with open(manifest, 'w') as f:
        f.write(text)
    print(f'wrote {manifest}')


if __name__ == '__main__':
    main()
