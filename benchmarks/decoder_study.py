r"""The decoder study of the prediction-quality issue (ETH-UCY, seed 0).

Arms: the CVAE decoder of the current recipe (its committed seed-0 runs),
and the mode decoder (:class:`~metatra_pyg.nn.ModeDecoder`, with the
``last_moving`` heading) trained with the scale augmentation of the recipe
(``[0.7, 2.0]``, a range chosen when eth's speeds were known) or with a range
set from the source scenes' speeds alone (``"source_speeds"``: ``[1/r, r]``,
``r`` the ratio of the fastest to the slowest source scene's mean speed, see
:func:`metatra_pyg.apps.experiment.source_speed_ratio`), for 10 epochs (the
CVAE's budget in epochs), and with the recipe's range for 30 epochs (learning
rate halved every 15), about the CVAE's 10 epochs in training CPU time, since
an epoch of the mode decoder costs about a third of one of the CVAE.
``--extra`` also runs the arms of :data:`EXTRA_ARMS`, added after the choice
(the flow decoder, :class:`~metatra_pyg.nn.FlowDecoder`, 10 Euler steps,
``last_moving`` heading, 10 epochs; the mode decoder with its refinement
stage, ``refine=True``, 10 epochs): they are reported, not chosen from.
``--second-round`` runs the arms of :data:`SECOND_ROUND`, tried after the
headline missed its targets: the mode decoder for 60 epochs (the budget), and
with hidden size 128 for 12 epochs (capacity: an epoch costs 2.5 times one
of hidden size 64, so 12 epochs are about the chosen arm's 30 in training CPU
time); the rule then runs over the arms of both rounds
(``chosen_second_round``).
Each new arm runs the five leave-one-scene-out folds with seed 0 through
:mod:`benchmarks.learned` (resumable; finished runs are skipped).

Selection rule (source data only): the arm with the lowest mean over the five
folds of its best source-validation minADE20 (the score each run selects its
epoch with) is the recipe of the headline, as it is; the held-out scores are
reported but never read by the rule.
Writes ``benchmarks/results/decoder_study.{json,md}``.

    METATRA_DATA=../shared/data python -m benchmarks.decoder_study --jobs 2
"""
import argparse
import json
import os.path as osp
import statistics
import subprocess
import sys

HERE = osp.dirname(osp.abspath(__file__))

#: label -> (run config, benchmark name); a config of None means the
#: benchmark is committed and is only read.
ARMS = {
    'cvae, scale [0.7, 2.0]': (None, 'dualtt_cvae'),
    'modes, scale [0.7, 2.0]': ('decoder_modes.json', 'decoder_modes'),
    'modes, scale from source speeds': (
        'decoder_modes_source_speeds.json', 'decoder_modes_source_speeds'),
    # Chosen: its seed-0 runs are those of the headline, read from
    # eth_ucy_dualtt_erm (trained by the command that its JSON records,
    # with benchmarks/configs/decoder_modes_30epochs.json).
    'modes, scale [0.7, 2.0], 30 epochs': (None, 'dualtt_erm'),
}
#: Arms added after the choice was made: reported next to the others (once
#: run with ``--extra``), never part of the rule.
EXTRA_ARMS = {
    'flow, scale [0.7, 2.0] (after the choice)': ('decoder_flow.json',
                                                  'decoder_flow'),
    'modes + refinement, scale [0.7, 2.0] (after the choice)': (
        'decoder_modes_refine.json', 'decoder_modes_refine'),
}
#: A second round, after the headline was chosen and missed its targets: most
#: 30-epoch runs selected one of their last epochs, so the budget is doubled
#: (learning rate halved every 30); and capacity, not studied in the first
#: round, at the chosen arm's training CPU time (hidden size 128, 12 epochs,
#: learning rate halved every 6). ``--second-round`` runs it; the same rule
#: then runs again over the arms of both rounds.
SECOND_ROUND = {
    'modes, scale [0.7, 2.0], 60 epochs (second round)': (
        'decoder_modes_60epochs.json', 'decoder_modes_60epochs'),
    'modes, scale [0.7, 2.0], hidden 128, 12 epochs (second round)': (
        'decoder_modes_hidden128.json', 'decoder_modes_hidden128'),
}
FOLDS = ('eth', 'hotel', 'univ', 'zara1', 'zara2')
SEED = 0


def run_arm(config: str, name: str, jobs: int, train: bool = True) -> None:
    subprocess.run([sys.executable, '-m', 'benchmarks.learned',
                    '--config', osp.join(HERE, 'configs', config),
                    '--name', name, '--seeds', str(SEED), '--jobs',
                    str(jobs), '--weights-dtype', 'float16']
                   + ([] if train else ['--no-train']), check=True)


def finished(arms: dict) -> dict:
    r"""The arms of :obj:`arms` whose benchmark has its results file."""
    return {label: arm for label, arm in arms.items()
            if osp.isfile(osp.join(HERE, 'results',
                                   f'eth_ucy_{arm[1]}.json'))}


def arm_row(name: str) -> dict:
    r"""The seed-0 figures of benchmark ``eth_ucy_<name>``, per fold."""
    with open(osp.join(HERE, 'results', f'eth_ucy_{name}.json')) as f:
        summary = json.load(f)
    runs = {fold: next(r for r in summary['folds'][fold]['runs']
                       if r['seed'] == SEED) for fold in FOLDS}
    row = {'benchmark': f'eth_ucy_{name}', 'folds': {
        fold: {key: r[key] for key in ('best_val_minADE', 'minADE',
                                       'minFDE', 'best_epoch',
                                       'train_cpu_seconds')}
        for fold, r in runs.items()}}
    for key in ('best_val_minADE', 'minADE', 'minFDE', 'train_cpu_seconds'):
        row[key] = statistics.mean(r[key] for r in row['folds'].values())
    return row


def markdown(study: dict) -> str:
    lines = ['| arm | source val minADE20 (mean of folds) | held-out '
             'minADE20 / minFDE20 (m) | training CPU-s per run |',
             '| --- | --- | --- | --- |']
    for label, row in study['arms'].items():
        mark = ' (chosen)' if label == study['chosen'] else ''
        if label == study.get('chosen_second_round'):
            mark += ' (chosen in the second round)'
        lines.append(f'| {label}{mark} | {row["best_val_minADE"]:.4f} | '
                     f'{row["minADE"]:.3f} / {row["minFDE"]:.3f} | '
                     f'{row["train_cpu_seconds"]:.0f} |')
    lines += ['', f'Rule: {study["rule"]}', '']
    lines += ['| fold | ' + ' | '.join(study['arms']) + ' |',
              '| --- |' + ' --- |' * len(study['arms'])]
    for fold in FOLDS:
        cells = [f'{row["folds"][fold]["minADE"]:.3f} / '
                 f'{row["folds"][fold]["minFDE"]:.3f}'
                 for row in study['arms'].values()]
        lines.append(f'| {fold} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--jobs', type=int, default=2)
    p.add_argument('--extra', action='store_true',
                   help='also run the arms added after the choice')
    p.add_argument('--second-round', action='store_true',
                   help='also run the arms of the second round')
    p.add_argument('--no-train', action='store_true',
                   help='only collect the finished runs')
    args = p.parse_args()
    extra = EXTRA_ARMS if args.extra else finished(EXTRA_ARMS)
    second = SECOND_ROUND if args.second_round else finished(SECOND_ROUND)
    for config, name in [*ARMS.values(), *extra.values(), *second.values()]:
        if config is not None:
            run_arm(config, name, args.jobs, not args.no_train)
    arms = {label: arm_row(name) for label, (_, name) in ARMS.items()}
    chosen = min(arms, key=lambda label: arms[label]['best_val_minADE'])
    rounds = {'chosen': chosen}
    if second:
        arms.update({label: arm_row(name)
                     for label, (_, name) in second.items()})
        rounds['chosen_second_round'] = min(
            arms, key=lambda label: arms[label]['best_val_minADE'])
    arms.update({label: arm_row(name) for label, (_, name) in extra.items()})
    study = {
        'rule': 'lowest mean over the five folds of the best source-'
                'validation minADE20 (seed 0); held-out scores are not read',
        'protocol': 'ETH-UCY leave one scene out, K=20, per-agent minimum, '
                    'meters, 8 observed + 12 predicted steps; 10 epochs on '
                    'one CPU thread per run',
        'seed': SEED, 'arms': arms, **rounds,
        'command': 'python -m benchmarks.decoder_study'
                   + (' --extra' if extra else '')
                   + (' --second-round' if second else '')}
    out = osp.join(HERE, 'results', 'decoder_study')
    with open(out + '.json', 'w') as f:
        json.dump(study, f, indent=1)
    with open(out + '.md', 'w') as f:
        f.write(markdown(study))
    print(markdown(study))


if __name__ == '__main__':
    main()
