r"""Which MGTP update rule makes progress at a fixed CPU budget? (source
validation only; the held-out scene is never read).

Trains the variants of ``benchmarks/configs/mgtp_variants.json`` (ERM, the
paper's literal rule, an Adam outer step, serial Adam with and without the
second-order term) on one ETH-UCY leave-one-scene-out fold, each for the
same budget of training CPU seconds on one thread, and records the source
validation minADE20 (K=20, per-agent minimum, meters, 8 observed + 12
predicted steps at 0.4 s) after every validation. The variant the
benchmarks use is chosen from these source-validation figures alone.

Writes ``benchmarks/results/mgtp_variants.{json,md,png}``; runs are
resumable (``runs/mgtp_variants/<variant>``).

    python -m benchmarks.mgtp_variants --jobs 2
"""
import argparse
import json
import multiprocessing as mp
import os.path as osp
import platform

from benchmarks.learned import HERE, arm_config, commit, default_root, \
    load_spec

from metatra_pyg.apps.experiment import train_fold


def run_variant(job) -> dict:
    name, spec, args = job
    method, config = arm_config(spec, name)
    history = train_fold('eth_ucy', args.root, spec['fold'],
                         osp.join(args.runs, name), config, method=method,
                         seed=spec['seed'], threads=1, progress=False)
    records = history['epochs' if method == 'erm' else 'steps']
    curve = [{'train_cpu_seconds': r['train_cpu_seconds'],
              'val_minADE': r['val_minADE'], 'val_minFDE': r['val_minFDE']}
             for r in records if 'val_minADE' in r]
    return {'variant': name, 'method': method,
            'config': config['train' if method == 'erm' else 'mgtp'],
            'steps': len(records),
            'train_cpu_seconds': records[-1]['train_cpu_seconds'],
            'best_val_minADE': history['best_val_minADE'],
            'best_val_minFDE': min(curve, key=lambda c: c['val_minADE'])[
                'val_minFDE'],
            'curve': curve}


def plot(summary: dict, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in summary['variants']:
        ax.plot([c['train_cpu_seconds'] for c in r['curve']],
                [c['val_minADE'] for c in r['curve']], marker='o',
                label=r['variant'])
    ax.set_xlabel('training CPU seconds (1 thread)')
    ax.set_ylabel('source validation minADE20 (m)')
    ax.set_title(f'MGTP variants, ETH-UCY fold {summary["fold"]} (target '
                 f'not used)')
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=default_root())
    p.add_argument('--spec', default=osp.join(HERE, 'configs',
                                              'mgtp_variants.json'))
    p.add_argument('--jobs', type=int, default=2)
    p.add_argument('--runs', default=osp.join('runs', 'mgtp_variants'))
    args = p.parse_args()
    spec = load_spec(args.spec)
    jobs = [(name, spec, args) for name in spec['arms']]
    with mp.get_context('spawn').Pool(args.jobs) as pool:
        results = pool.map(run_variant, jobs, chunksize=1)
    summary = {'benchmark': 'MGTP update rules at equal CPU budget, source '
               'validation only', 'fold': spec['fold'], 'seed': spec['seed'],
               'budget_cpu_seconds_per_run': spec['budget_cpu_seconds'],
               'threads_per_run': 1, 'machine': platform.processor() or
               platform.machine(), 'variants': results, 'spec': spec,
               'commit': commit(),
               'command': 'python -m benchmarks.mgtp_variants --jobs 2'}
    out = osp.join(HERE, 'results', 'mgtp_variants')
    with open(out + '.json', 'w') as f:
        json.dump(summary, f, indent=1)
    rows = ['| variant | outer steps (ERM: epochs) | train CPU s | best '
            'source-val minADE20 / minFDE20 (m) |',
            '| --- | --- | --- | --- |']
    rows += [f'| {r["variant"]} | {r["steps"]} | '
             f'{r["train_cpu_seconds"]:.0f} | {r["best_val_minADE"]:.3f} / '
             f'{r["best_val_minFDE"]:.3f} |' for r in results]
    with open(out + '.md', 'w') as f:
        f.write('\n'.join(rows) + '\n')
    plot(summary, out + '.png')
    print('\n'.join(rows))


if __name__ == '__main__':
    main()
