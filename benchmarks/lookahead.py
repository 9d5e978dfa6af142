r"""How far MGTP's look-ahead moves the weights, against one outer update.

MGTP evaluates the meta-test loss at the look-ahead
:math:`\theta' = \theta - \lambda \nabla L_S(\theta)`
(:func:`metatra_pyg.meta.gradient.lookahead_step`). If :math:`\theta'` is very
close to :math:`\theta`, the meta-test loss is the loss at :math:`\theta`
and meta-learning is ERM on domain-split batches. This benchmark measures,
on the source training scenes of the ETH-UCY ``hotel`` fold (source data
only) and the model of the spec's base config (the mode decoder recipe):

1. the length :math:`\|\Delta\theta\|` of ERM's Adam updates (the outer
   update of the benchmarks' MGTP with serial Adam and :math:`\kappa = 1`
   is one such update per serial step), over ``--erm-steps`` steps from the
   seed-0 initialisation;
2. for every look-ahead (the paper's SGD step at each :math:`\lambda` of
   ``--lambdas``, and the normalized step of length :math:`\lambda\sqrt{P}`
   at the serial step size), at the initial weights and at the trained
   weights of the headline's ``hotel`` seed-0 checkpoint, over ``--tasks``
   meta-tasks (medians): :math:`\|\theta' - \theta\|`, its ratio to the
   median ERM update, the relative change of the meta-test loss
   :math:`(L_T(\theta') - L_T(\theta)) / L_T(\theta)`, and the cosine
   between the second- and the first-order meta-gradient.

Writes ``benchmarks/results/lookahead.{json,md}``. With ``--updates NAME``
it instead counts the weight updates of the finished runs of the ablation
``NAME`` (``runs/eth_ucy_<NAME>_<arm>/<fold>_s<seed>/history.json``): an ERM
run's optimizer steps (epochs times batches per epoch; the last epoch may
stop early under a CPU budget, so this is an upper bound) and an MGTP run's
serial updates (outer steps times :obj:`C J`), into
``benchmarks/results/<NAME>_updates.json``.

    METATRA_DATA=../shared/data python -m benchmarks.lookahead
    METATRA_DATA=../shared/data python -m benchmarks.lookahead \
        --updates mgtp_lookahead
"""
import argparse
import copy
import json
import math
import os
import os.path as osp
import statistics

import torch
from tqdm import tqdm

from benchmarks.learned import (HERE, arm_config, command_line, commit,
                                default_root, load_spec)

from metatra_pyg.apps.experiment import build_model
from metatra_pyg.datasets.eth_ucy import ETHUCY
from metatra_pyg.engine.checkpoint import load_checkpoint, load_weights
from metatra_pyg.meta.config import MGTPConfig
from metatra_pyg.meta.gradient import (functional_loss, lookahead_step,
                                       meta_gradient)
from metatra_pyg.meta.tasks import DomainTaskSampler

FOLD = 'hotel'


def flat(tensors) -> torch.Tensor:
    return torch.cat([t.detach().reshape(-1) for t in tensors])


def model_loss(model, batch):
    return model.loss(batch)


def erm_update_lengths(model, sampler, steps: int, lr: float) -> list:
    r"""The length of each of :obj:`steps` Adam updates of a copy of
    :obj:`model` on the meta-train batches of the sampler's tasks."""
    model = copy.deepcopy(model)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(1)
    lengths = []
    for step in tqdm(range(steps), desc='ERM updates', leave=False):
        before = flat(model.parameters())
        optimizer.zero_grad()
        model.loss(sampler.sample(step, generator).meta_train).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        lengths.append(float((flat(model.parameters()) - before).norm()))
    return lengths


def lookahead_figures(model, tasks: list, inner_lr: float, lookahead: str,
                      erm_update: float) -> dict:
    r"""Medians over :obj:`tasks` of the look-ahead's length (also relative
    to :obj:`erm_update`), the relative change of the meta-test loss and
    the cosine of the second- to the first-order meta-gradient."""
    params = {n: p.detach().clone().requires_grad_()
              for n, p in model.named_parameters()}
    lengths, changes, cosines, grad_norms = [], [], [], []
    for i, task in enumerate(tasks):
        torch.manual_seed(i)
        train_loss = functional_loss(model, params, model_loss,
                                     task.meta_train)
        grads = torch.autograd.grad(train_loss, list(params.values()),
                                    materialize_grads=True)
        adapted = lookahead_step(params, grads, inner_lr, lookahead)
        with torch.no_grad():
            at_theta = float(functional_loss(model, params, model_loss,
                                             task.meta_test))
            at_lookahead = float(functional_loss(model, adapted, model_loss,
                                                 task.meta_test))
        lengths.append(float((flat(adapted.values()) -
                              flat(params.values())).norm()))
        grad_norms.append(float(flat(grads).norm()))
        changes.append((at_lookahead - at_theta) / at_theta)
        pair = []
        for first_order in (True, False):
            torch.manual_seed(i)
            pair.append(flat(meta_gradient(
                model, params, task, inner_lr, first_order,
                lookahead=lookahead)[0].values()))
        cosines.append(float(torch.nn.functional.cosine_similarity(
            *pair, dim=0)))
    finite = [c for c in changes if math.isfinite(c)]
    return {'lookahead_length': statistics.median(lengths),
            'relative_to_erm_update': statistics.median(lengths) / erm_update,
            'source_grad_norm': statistics.median(grad_norms),
            'meta_test_loss_change': (statistics.median(finite) if finite
                                      else float('nan')),
            'non_finite_tasks': len(changes) - len(finite),
            'cosine_second_first_order': statistics.median(cosines)}


def update_counts(name: str, spec: dict, root: str) -> dict:
    r"""The weight updates of every finished run of the ablation
    :obj:`name` (see the module docstring), per arm and run."""
    counts = {}
    batches = {}
    for arm in spec['arms']:
        method, config = arm_config(spec, arm)
        folder = osp.join(osp.dirname(HERE), 'runs', f'eth_ucy_{name}_{arm}')
        counts[arm] = {}
        for run in sorted(os.listdir(folder)) if osp.isdir(folder) else ():
            path = osp.join(folder, run, 'history.json')
            if not osp.isfile(path):
                continue
            with open(path) as f:
                history = json.load(f)
            if method == 'erm':
                fold = run.rsplit('_s', 1)[0]
                if fold not in batches:
                    size = len(ETHUCY.leave_one_domain_out(fold, root)[0])
                    batches[fold] = math.ceil(
                        size / config['train']['batch_size'])
                updates = len(history['epochs']) * batches[fold]
            else:
                mgtp = MGTPConfig(**config['mgtp'])
                updates = (len(history['steps']) * mgtp.paths *
                           mgtp.serial_steps)
            counts[arm][run] = updates
    return counts


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default=default_root())
    p.add_argument('--spec', default=osp.join(HERE, 'configs',
                                              'mgtp_lookahead.json'))
    p.add_argument('--trained', default='eth_ucy_dualtt_erm',
                   help='the committed benchmark of the trained weights')
    p.add_argument('--lambdas', nargs='+', type=float,
                   default=[0.0015, 0.015, 0.15, 1.5])
    p.add_argument('--tasks', type=int, default=10)
    p.add_argument('--erm-steps', type=int, default=100)
    p.add_argument('--updates', metavar='NAME',
                   help='count the weight updates of the ablation NAME')
    args = p.parse_args()
    torch.set_num_threads(1)
    spec = load_spec(args.spec)
    if args.updates:
        out = osp.join(HERE, 'results', f'{args.updates}_updates.json')
        with open(out, 'w') as f:
            json.dump({'updates': update_counts(args.updates, spec,
                                                args.root),
                       'spec': osp.relpath(args.spec, osp.dirname(HERE)),
                       'command': command_line()}, f, indent=1)
        print(out)
        return
    _, config = arm_config(spec, 'erm')
    train_set = ETHUCY.leave_one_domain_out(FOLD, args.root)[0]
    torch.manual_seed(0)
    model = build_model(config, train_set)
    num_params = sum(p.numel() for p in model.parameters())
    sampler = DomainTaskSampler(train_set, config['train']['batch_size'])
    lengths = erm_update_lengths(model, sampler, args.erm_steps,
                                 config['train']['lr'])
    erm_update = statistics.median(lengths)
    trained = build_model(config, train_set)
    load_weights(trained, load_checkpoint(
        osp.join(HERE, 'checkpoints', args.trained, f'{FOLD}_s0.pt')))
    generator = torch.Generator().manual_seed(0)
    tasks = [sampler.sample(i, generator) for i in range(args.tasks)]
    serial_lr = config['mgtp']['serial_lr']
    variants = [('sgd', lam) for lam in args.lambdas]
    variants.append(('normalized', serial_lr))
    rows = {}
    for weights, net in (('initial', model), ('trained', trained)):
        for lookahead, lam in tqdm(variants, desc=f'{weights} weights'):
            rows[f'{weights}, {lookahead}, lambda={lam:g}'] = dict(
                weights=weights, lookahead=lookahead, inner_lr=lam,
                **lookahead_figures(net, tasks, lam, lookahead, erm_update))
    report = {
        'benchmark': "MGTP look-ahead length against ERM's Adam update",
        'fold': FOLD, 'data': 'source training scenes of the fold',
        'parameters': num_params,
        'erm_update': {'lr': config['train']['lr'], 'steps': args.erm_steps,
                       'median_length': erm_update,
                       'first_length': lengths[0],
                       'last_length': lengths[-1]},
        'trained_weights': f'benchmarks/checkpoints/{args.trained}/'
                           f'{FOLD}_s0.pt',
        'tasks': args.tasks, 'rows': rows,
        'spec': osp.relpath(args.spec, osp.dirname(HERE)),
        'commit': commit(), 'command': command_line()}
    out = osp.join(HERE, 'results', 'lookahead')
    with open(out + '.json', 'w') as f:
        json.dump(report, f, indent=1)
    lines = [f'ERM Adam update (lr {config["train"]["lr"]:g}, median of '
             f'{args.erm_steps} steps from the initialisation): '
             f'{erm_update:.4f}; P = {num_params} parameters, '
             f'sqrt(P) = {math.sqrt(num_params):.0f}.', '',
             '| weights | look-ahead | lambda | \\|theta\' - theta\\| | '
             'x ERM update | \\|grad L_S\\| | L_T change | cos(2nd, 1st) |',
             '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in rows.values():
        lines.append(
            f'| {r["weights"]} | {r["lookahead"]} | {r["inner_lr"]:g} | '
            f'{r["lookahead_length"]:.4g} | '
            f'{r["relative_to_erm_update"]:.3g} | '
            f'{r["source_grad_norm"]:.3g} | '
            f'{r["meta_test_loss_change"]:+.2%} | '
            f'{r["cosine_second_first_order"]:.4f} |')
    with open(out + '.md', 'w') as f:
        f.write('\n'.join(lines) + '\n')
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
