r"""Does MGTP align domains? Encoder features of committed ETH-UCY models,
measured (:mod:`metatra_pyg.analysis.features`) and drawn (t-SNE), per domain.

For every fold and seed of each named benchmark (default: the ERM and
ML+SPT+MM arms of the equal-compute ablation), the committed checkpoint
``benchmarks/checkpoints/eth_ucy_<arm>/<fold>_s<seed>.pt`` encodes the agents
of the fold's source training scenes and of its held-out test scenes. The
domains are the source scenes of the five-fold protocol (the ``"merged"``
grouping of :mod:`metatra_pyg.data.domains`) plus the target. Per run it
reports, on a class-balanced sample of agents (``--per-domain`` per domain,
the same draw for every arm):

* ``probe_accuracy``: 5-fold cross-validated accuracy of a linear classifier
  that tells all domains apart (chance: 1 / number of domains);
* ``target_probe_accuracy``: the same for source vs target (chance 0.5);
* ``silhouette``: silhouette score of the domain labels.

Lower means better aligned. Scenes are drawn at random, at most
``--scenes`` per domain (seed 0), before encoding. Results go to
``benchmarks/results/domain_alignment.{json,md}`` (mean ± std over seeds)
and the t-SNE picture of ``--plot FOLD SEED`` (scikit-learn's TSNE, the
``analysis`` extra) to ``benchmarks/results/figures/tsne_<fold>_s<seed>.png``
(``--figure`` names another).

    METATRA_DATA=../shared/data python -m benchmarks.tsne
"""
import argparse
import json
import os
import os.path as osp
import statistics
import sys

import torch

from benchmarks import artifacts
from benchmarks.learned import command_line
from metatra_pyg.engine.checkpoint import load_model
from metatra_pyg.data.domains import resolve_domain_groups
from metatra_pyg.datasets.eth_ucy import ETHUCY, FOLDS
from metatra_pyg.analysis.features import balanced_sample, domain_probe, \
    encoder_features

HERE = osp.dirname(osp.abspath(__file__))
ARMS = ('ablation_erm', 'ablation_ml_spt_mm')
METRICS = ('probe_accuracy', 'target_probe_accuracy', 'silhouette')


def scene_sample(dataset, per_domain: int, seed: int = 0):
    r"""At most :obj:`per_domain` random scenes of every domain label."""
    labels = [dataset[i].domain for i in range(len(dataset))]
    gen = torch.Generator().manual_seed(seed)
    picked = []
    for d in sorted(set(labels)):
        idx = torch.tensor([i for i, x in enumerate(labels) if x == d])
        picked += idx[torch.randperm(len(idx), generator=gen)[:per_domain]
                      ].tolist()
    return dataset[sorted(picked)]


def fold_scenes(fold: str, root: str, scenes: int):
    r"""Sampled source training scenes, target test scenes and the map of
    scene labels to reported domains."""
    source = ETHUCY.leave_one_domain_out(fold, root)[0]
    target = ETHUCY.test_split(fold, root)
    labels = sorted({source[i].domain for i in range(len(source))})
    groups = resolve_domain_groups('merged', labels)
    return scene_sample(source, scenes), scene_sample(target, scenes), groups


def features_of(ckpt: str, data) -> tuple:
    source, target, groups = data
    model = load_model(ckpt)
    fs, ds = encoder_features(model, source, domain_of=groups)
    ft, _ = encoder_features(model, target)
    return torch.cat([fs, ft]), ds + ['target'] * ft.size(0)


def probe(features, domains, per_domain: int) -> dict:
    out = domain_probe(features, domains, per_domain=per_domain)
    binary = ['target' if d == 'target' else 'source' for d in domains]
    out['target_probe_accuracy'] = domain_probe(
        features, binary, per_domain=per_domain)['probe_accuracy']
    return out


def plot(points: dict, domains: list, path: str, title: str) -> None:
    r"""One t-SNE panel per arm of the same agents, coloured by domain."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    try:
        from sklearn.manifold import TSNE
    except ImportError:
        sys.exit('the t-SNE picture needs scikit-learn: '
                 'pip install "metatra-pyg[analysis]"')
    names = sorted(set(domains), key=lambda d: (d == 'target', d))
    fig, axes = plt.subplots(1, len(points), figsize=(5 * len(points), 4.6))
    for ax, (arm, x) in zip(axes, points.items()):
        xy = TSNE(init='pca', random_state=0, perplexity=30).fit_transform(
            ((x - x.mean(0)) / x.std(0).clamp_min(1e-8)).numpy())
        for d in names:
            m = [i for i, v in enumerate(domains) if v == d]
            ax.scatter(xy[m, 0], xy[m, 1], s=5, alpha=0.6, label=d,
                       marker='x' if d == 'target' else 'o')
        ax.set_title(arm)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0].legend(markerscale=3, fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    os.makedirs(osp.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_table(results: dict, folds: list) -> str:
    head = ['arm', 'metric'] + folds + ['average']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + ' --- |' * len(head)]
    for arm, per_fold in results.items():
        for metric in METRICS:
            cells = [arm, metric]
            seeds_avg = {}
            for fold in folds:
                vals = [r[metric] for r in per_fold[fold]]
                cells.append(f'{statistics.mean(vals):.3f}±'
                             f'{statistics.pstdev(vals):.3f}')
                for r in per_fold[fold]:
                    seeds_avg.setdefault(r['seed'], []).append(r[metric])
            avg = [statistics.mean(v) for v in seeds_avg.values()]
            cells.append(f'**{statistics.mean(avg):.3f}±'
                         f'{statistics.pstdev(avg):.3f}**')
            lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=osp.join(
        os.environ.get('METATRA_DATA', 'datasets'), 'eth_ucy'))
    p.add_argument('--arms', nargs='+', default=list(ARMS),
                   help='committed benchmarks (eth_ucy_<arm>)')
    p.add_argument('--folds', nargs='+', default=list(FOLDS))
    p.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    p.add_argument('--scenes', type=int, default=150,
                   help='scenes drawn per domain label before encoding')
    p.add_argument('--per-domain', type=int, default=300,
                   help='agents per domain in the probes')
    p.add_argument('--plot', nargs=2, default=['eth', '0'],
                   metavar=('FOLD', 'SEED'))
    p.add_argument('--out', default=osp.join(HERE, 'results',
                                             'domain_alignment'))
    p.add_argument('--figure', default='tsne', help='name of the plot: '
                   'benchmarks/results/figures/<figure>_<fold>_s<seed>.png')
    args = p.parse_args()
    torch.set_num_threads(1)
    results = {arm: {} for arm in args.arms}
    for fold in args.folds:
        data = fold_scenes(fold, args.root, args.scenes)
        for seed in args.seeds:
            points, domains = {}, None
            for arm in args.arms:
                ckpt = osp.join(HERE, 'checkpoints', f'eth_ucy_{arm}',
                                f'{fold}_s{seed}.pt')
                if not osp.isfile(ckpt):
                    sys.exit(artifacts.missing_line(
                        f'eth_ucy_{arm}', artifacts.missing(f'eth_ucy_{arm}'),
                        len(args.folds) * len(args.seeds)))
                feats, domains = features_of(ckpt, data)
                res = probe(feats, domains, args.per_domain)
                res['seed'] = seed
                results[arm].setdefault(fold, []).append(res)
                points[arm] = feats
                print(f'{arm} {fold} s{seed}: ' + ', '.join(
                    f'{m} {res[m]:.3f}' for m in METRICS), flush=True)
            if [fold, str(seed)] == args.plot:
                idx = balanced_sample(domains, args.per_domain,
                                      torch.Generator().manual_seed(0))
                plot({a: x[idx] for a, x in points.items()},
                     [domains[i] for i in idx.tolist()],
                     osp.join(HERE, 'results', 'figures',
                              f'{args.figure}_{fold}_s{seed}.png'),
                     f'encoder features, held-out {fold}, seed {seed}')
    text = summary_table(results, args.folds)
    with open(args.out + '.md', 'w') as f:
        f.write(text)
    with open(args.out + '.json', 'w') as f:
        json.dump({'arms': args.arms, 'folds': args.folds,
                   'seeds': args.seeds, 'scenes_per_domain': args.scenes,
                   'agents_per_domain': args.per_domain,
                   'domains': 'merged source scenes + target',
                   'command': command_line(),
                   'results': results}, f, indent=1)
    print(text)


if __name__ == '__main__':
    main()
