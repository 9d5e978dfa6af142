r"""CPU cost of one MGTP serial update relative to one ERM step.

On the ETH-UCY ``hotel`` fold's source training scenes, with the Dual-TT of
``benchmarks/configs/ablation.json`` and one thread, measures the process
CPU seconds (:func:`metatra_pyg.engine.train.cpu_seconds`) of

* an ERM step: loss, backward and Adam on a batch of B=32 scenes;
* a serial MGTP update (meta-train and meta-test batches of B=32 scenes
  each, task sampling included), first- and second-order, with MetaMix off
  and with the paper's MetaMix;

each on the same ``--repeats`` tasks after a warm-up (median reported; the
ERM step trains on each task's meta-train batch). It
also measures how much the second-order term changes the meta-gradient:
``|g_2 - g_1| / |g_1|`` and the cosine of first- and second-order
meta-gradients over ``--repeats`` tasks, at the random initialisation and
at the trained ablation ERM checkpoint of the fold (when committed), for
the benchmarks' look-ahead step lambda and larger ones. An
outer step of C paths of J serial updates costs C x J serial updates; the
benchmarks' equal-compute budgets are in these same CPU seconds. Writes
``benchmarks/results/mgtp_cost.{json,md}``.

``--spec`` measures the ``ml`` arm of another arms spec (e.g. the current
recipe's ``benchmarks/configs/mgtp_recipe.json``), ``--trained`` names the
committed benchmark whose ``hotel_s0`` checkpoint gives the trained weights
(it must hold the training-only submodules, i.e. not be inference-only) and
``--name`` the results' file name::

    python -m benchmarks.mgtp_cost
    python -m benchmarks.mgtp_cost --spec benchmarks/configs/mgtp_recipe.json \
        --trained eth_ucy_dualtt_erm --name mgtp_cost_recipe
"""
import argparse
import copy
import json
import os.path as osp
import statistics

import torch
from benchmarks.learned import HERE, arm_config, command_line, commit, \
    default_root, load_spec

from metatra_pyg.engine.checkpoint import load_checkpoint, load_weights
from metatra_pyg.datasets.eth_ucy import ETHUCY
from metatra_pyg.apps.experiment import build_model
from metatra_pyg.meta import (MGTPConfig, MetaOptimizer, meta_gradient,
                              serial_update)
from metatra_pyg.meta.tasks import DomainTaskSampler
from metatra_pyg.engine.train import cpu_seconds


def median_seconds(fn, tasks: list) -> float:
    r"""Median CPU seconds of :obj:`fn(task)` over :obj:`tasks` (after a
    warm-up call on the first)."""
    fn(tasks[0])
    times = []
    for task in tasks:
        start = cpu_seconds()
        fn(task)
        times.append(cpu_seconds() - start)
    return statistics.median(times)


def second_order_share(model, sampler, tasks: int,
                       lrs=(0.0015, 0.015, 0.15)) -> dict:
    r"""Median relative change and cosine between the first- and
    second-order meta-gradients over :obj:`tasks` tasks, per look-ahead
    step size."""
    params = dict(model.named_parameters())
    out = {}
    for lam in lrs:
        changes, cosines = [], []
        for i in range(tasks):
            task = sampler.sample(i, torch.Generator().manual_seed(i))
            flat = []
            for first_order in (True, False):
                torch.manual_seed(i)  # the same latent noise in both
                grads = meta_gradient(model, params, task, lam,
                                      first_order)[0]
                flat.append(torch.cat([g.flatten() for g in grads.values()]))
            g1, g2 = flat
            changes.append(float((g2 - g1).norm() / g1.norm()))
            cosines.append(float(torch.nn.functional.cosine_similarity(
                g1, g2, dim=0)))
        out[str(lam)] = {'relative_change': statistics.median(changes),
                         'cosine': statistics.median(cosines)}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=default_root())
    p.add_argument('--repeats', type=int, default=10)
    p.add_argument('--spec', default=osp.join(HERE, 'configs',
                                              'ablation.json'),
                   help='the arms spec whose "ml" arm is measured')
    p.add_argument('--trained', default='eth_ucy_ablation_erm',
                   help='the committed benchmark of the trained weights')
    p.add_argument('--name', default='mgtp_cost',
                   help='the results\' name under benchmarks/results/')
    args = p.parse_args()
    torch.set_num_threads(1)
    spec = load_spec(args.spec)
    _, config = arm_config(spec, 'ml')
    train_set = ETHUCY.leave_one_domain_out('hotel', args.root)[0]
    torch.manual_seed(0)
    model = build_model(config, train_set)
    batch_size = config['train']['batch_size']

    # The same tasks for every variant; an ERM step trains on the meta-train
    # batch of each (B scenes; a serial update reads 2B).
    sampler = DomainTaskSampler(train_set, batch_size)
    generator = torch.Generator().manual_seed(0)
    tasks = [sampler.sample(i, generator) for i in range(args.repeats)]
    erm_model = copy.deepcopy(model)  # keeps `model` at its initialisation
    optimizer = torch.optim.Adam(erm_model.parameters(), lr=1e-3)

    def erm_step(task):
        optimizer.zero_grad()
        erm_model.loss(task.meta_train).backward()
        optimizer.step()

    figures = {'erm_step': median_seconds(erm_step, tasks)}
    for first_order in (True, False):
        for metamix in ('off', 'paper'):
            mgtp = MGTPConfig(**{**config['mgtp'], 'first_order': first_order,
                                 'metamix': metamix})
            state = MetaOptimizer(model, mgtp)
            params = {n: p.detach().clone().requires_grad_()
                      for n, p in model.named_parameters()}

            def update(task):
                serial_update(model, params, task, mgtp, state.moments, 1)

            name = (f'serial_update_{"first" if first_order else "second"}'
                    f'_order_metamix_{metamix}')
            figures[name] = median_seconds(update, tasks)
    erm = figures['erm_step']
    second_order = {'random_init': second_order_share(
        model, sampler, args.repeats)}
    ckpt = osp.join(HERE, 'checkpoints', args.trained, 'hotel_s0.pt')
    if osp.isfile(ckpt):
        trained = build_model(config, train_set)
        load_weights(trained, load_checkpoint(ckpt))
        key = args.trained.replace('eth_ucy_', '', 1) + '_hotel_s0'
        second_order[key] = second_order_share(trained, sampler,
                                               args.repeats)
    report = {
        'benchmark': 'CPU seconds of an MGTP serial update vs an ERM step',
        'fold': 'hotel', 'batch_size': batch_size, 'threads': 1,
        'repeats': args.repeats, 'cpu_seconds_median': figures,
        'relative_to_erm_step': {k: v / erm for k, v in figures.items()},
        'outer_step_c4_j4_relative_to_erm_step': {
            k: 16 * v / erm for k, v in figures.items() if k != 'erm_step'},
        'second_order_term': second_order,
        'spec': osp.relpath(args.spec, osp.dirname(HERE)),
        'commit': commit(), 'command': command_line()}
    out = osp.join(HERE, 'results', args.name)
    with open(out + '.json', 'w') as f:
        json.dump(report, f, indent=1)
    rows = ['| step | CPU s (median) | x ERM step | C=J=4 outer step, x ERM '
            'step |', '| --- | --- | --- | --- |']
    for k, v in figures.items():
        outer = f'{16 * v / erm:.0f}' if k != 'erm_step' else ''
        rows.append(f'| {k} | {v:.3f} | {v / erm:.2f} | {outer} |')
    rows += ['', '| weights | lambda | \\|g2 - g1\\| / \\|g1\\| | '
             'cos(g1, g2) |', '| --- | --- | --- | --- |']
    for weights, by_lr in second_order.items():
        for lam, e in by_lr.items():
            rows.append(f'| {weights} | {lam} | {e["relative_change"]:.4f} '
                        f'| {e["cosine"]:.4f} |')
    with open(out + '.md', 'w') as f:
        f.write('\n'.join(rows) + '\n')
    print('\n'.join(rows))


if __name__ == '__main__':
    main()
