r"""CPU cost of one MGTP serial update relative to one ERM step.

On the ETH-UCY ``hotel`` fold's source training scenes, with the Dual-TT of
``benchmarks/configs/ablation.json`` and one thread, measures the process
CPU seconds (:func:`metatra_pyg.train.cpu_seconds`) of

* an ERM step: loss, backward and Adam on a batch of B=32 scenes;
* a serial MGTP update (meta-train and meta-test batches of B=32 scenes
  each, task sampling included), first- and second-order, with MetaMix off
  and with the paper's MetaMix;

each repeated ``--repeats`` times after a warm-up (median reported). An
outer step of C paths of J serial updates costs C x J serial updates; the
benchmarks' equal-compute budgets are in these same CPU seconds. Writes
``benchmarks/results/mgtp_cost.{json,md}``.

    python benchmarks/mgtp_cost.py
"""
import argparse
import json
import os.path as osp
import statistics

import torch
from eth_ucy import HERE, arm_config, commit, default_root
from torch_geometric.loader import DataLoader

from metatra_pyg.datasets.eth_ucy import ETHUCY
from metatra_pyg.experiment import build_model
from metatra_pyg.meta.mgtp import MGTPConfig, MetaOptimizer, serial_update
from metatra_pyg.meta.tasks import DomainTaskSampler
from metatra_pyg.train import cpu_seconds


def median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = cpu_seconds()
        fn()
        times.append(cpu_seconds() - start)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=default_root())
    p.add_argument('--repeats', type=int, default=10)
    args = p.parse_args()
    torch.set_num_threads(1)
    with open(osp.join(HERE, 'configs', 'ablation.json')) as f:
        spec = json.load(f)
    _, config = arm_config(spec, 'ml')
    train_set = ETHUCY.leave_one_domain_out('hotel', args.root)[0]
    torch.manual_seed(0)
    model = build_model(config, train_set)
    batch_size = config['train']['batch_size']

    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    batches = iter(DataLoader(train_set, batch_size=batch_size, shuffle=True,
                              generator=torch.Generator().manual_seed(0)))

    def erm_step():
        optimizer.zero_grad()
        model.loss(next(batches)).backward()
        optimizer.step()

    sampler = DomainTaskSampler(train_set, batch_size)
    generator = torch.Generator().manual_seed(0)
    figures = {'erm_step': median_seconds(erm_step, args.repeats)}
    for first_order in (True, False):
        for metamix in ('off', 'paper'):
            mgtp = MGTPConfig(**{**config['mgtp'], 'first_order': first_order,
                                 'metamix': metamix})
            state = MetaOptimizer(model, mgtp)
            params = {n: p.detach().clone().requires_grad_()
                      for n, p in model.named_parameters()}

            def update():
                task = sampler.sample(0, generator)
                serial_update(model, params, task, mgtp, state.moments, 1)

            name = (f'serial_update_{"first" if first_order else "second"}'
                    f'_order_metamix_{metamix}')
            figures[name] = median_seconds(update, args.repeats)
    erm = figures['erm_step']
    report = {
        'benchmark': 'CPU seconds of an MGTP serial update vs an ERM step',
        'fold': 'hotel', 'batch_size': batch_size, 'threads': 1,
        'repeats': args.repeats, 'cpu_seconds_median': figures,
        'relative_to_erm_step': {k: v / erm for k, v in figures.items()},
        'outer_step_c4_j4_relative_to_erm_step': {
            k: 16 * v / erm for k, v in figures.items() if k != 'erm_step'},
        'commit': commit(), 'command': 'python benchmarks/mgtp_cost.py'}
    out = osp.join(HERE, 'results', 'mgtp_cost')
    with open(out + '.json', 'w') as f:
        json.dump(report, f, indent=1)
    rows = ['| step | CPU s (median) | x ERM step | C=J=4 outer step, x ERM '
            'step |', '| --- | --- | --- | --- |']
    for k, v in figures.items():
        outer = f'{16 * v / erm:.0f}' if k != 'erm_step' else ''
        rows.append(f'| {k} | {v:.3f} | {v / erm:.2f} | {outer} |')
    with open(out + '.md', 'w') as f:
        f.write('\n'.join(rows) + '\n')
    print('\n'.join(rows))


if __name__ == '__main__':
    main()
