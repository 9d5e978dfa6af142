r"""MGTP: meta-learning for generalized trajectory prediction.

Sec. 3.3 and Algorithm 1 of the paper, for any model of the
:class:`MetaLearnable` protocol.

**Serial update** (:func:`meta_gradient`, :func:`serial_update`). With a
meta-train task :math:`\tau_S` and a meta-test task :math:`\tau_T`
(:mod:`metatra_pyg.meta.tasks`),

.. math::
    \theta' = \theta - \lambda \nabla_\theta L_S(\theta), \qquad
    \theta \leftarrow \theta - \lambda \nabla_\theta \big(L_S(\theta) +
    L_T(\theta')\big).

By default the gradient of :math:`L_T(\theta')` flows through
:math:`\theta'` into :math:`\nabla_\theta L_S` (second order, MLDG-style:
the losses are evaluated under explicit parameters with
:func:`torch.func.functional_call` and :math:`\nabla_\theta L_S` is taken
with :obj:`create_graph=True`). :obj:`first_order=True` treats
:math:`\nabla_\theta L_S` in :math:`\theta'` as a constant, so the meta-test
term contributes :math:`\nabla L_T` evaluated at :math:`\theta'`.

**Look-ahead length** (:obj:`lookahead`, :func:`lookahead_step`). The
paper's look-ahead is the SGD step above (:obj:`"sgd"`); its length
:math:`\lambda \|\nabla L_S\|` is tiny at the paper's :math:`\lambda`
next to one Adam update of the weights. :obj:`"normalized"` takes the step
along :math:`-\nabla L_S` with the length :math:`\lambda \sqrt{P}`
(:obj:`P` parameters), the length of an update that moves every parameter by
:math:`\lambda` (about one Adam step of size :math:`\lambda`):
:math:`\theta' = \theta - \lambda \sqrt{P}\, \nabla L_S /
\|\nabla L_S\|`.
With MetaMix on, :math:`L_T` is :func:`~metatra_pyg.meta.metamix.metamix_loss`
with the pooled posterior of the meta-train batch at :math:`\theta` (one
extra gradient-free posterior pass); for a decoder without a latent space
(MetaTra's mode decoder) it is
:func:`~metatra_pyg.meta.feature_mix.feature_metamix_loss` with the pooled
agent features of the meta-train batch (a deviation from the paper; the
space is :func:`~metatra_pyg.meta.protocols.metamix_space`).

**Serial and parallel training** (:func:`run_path`, :func:`spt_step`).
:obj:`C` paths each start from :math:`\theta` and run :obj:`J` serial
updates; the outer step moves :math:`\theta` towards the mean end point,

.. math::
    \theta \leftarrow \theta + \kappa \Big(\frac{1}{C}\sum_{c=1}^{C}
    \tilde\theta_J^c - \theta\Big),

implemented as an optimizer step on the pseudo-gradient
:math:`\theta - \frac{1}{C}\sum_c \tilde\theta_J^c`: plain SGD with learning
rate :math:`\kappa` is the paper's rule (:obj:`outer_optimizer="plain"`),
Adam with learning rate :math:`\kappa` the alternative (:obj:`"adam"`).

The paper's defaults are :obj:`C = J = 4`, :math:`\lambda = 0.0015`,
:math:`\kappa = 0.001`. With the plain rule they barely move
:math:`\theta`: one outer step moves it by :math:`\kappa` times the
displacement of :obj:`J` SGD steps of size :math:`\lambda`, i.e. like SGD
with a learning rate of about :math:`\kappa\lambda J = 6 \cdot 10^{-6}`
(thousands of outer steps change a freshly initialised model very little).
With Adam each parameter moves by up to about :math:`\kappa = 10^{-3}` per
outer step, the step size of one ERM Adam step, for the price of
:math:`C J` serial updates.

**Serial Adam** (:obj:`serial_optimizer="adam"`). The serial update can
instead be an Adam step of size :math:`\lambda` on the same meta-gradient
(the look-ahead :math:`\theta'` stays an SGD step of size :math:`\lambda`).
Adam's moments are shared by all paths at the start of an outer step and
averaged over the paths at its end, like the weights
(:class:`MetaOptimizer`). With :math:`\kappa = 1` and the plain rule the
outer step then simply averages the paths' end points, and every serial
update makes the progress of an Adam step; this is what the benchmarks use
(see ``benchmarks/ablation.py`` for how the variants compare at equal
compute).

**Budgets.** :obj:`MGTPConfig.max_seconds` caps the CPU time of the outer
steps (:func:`~metatra_pyg.engine.train.cpu_seconds`, validation excluded), the
clock that ERM's :obj:`TrainConfig.max_seconds` uses too (equal compute);
:obj:`MGTPConfig.epochs` caps the MGTP epochs defined below, the
counterpart of ERM's :obj:`TrainConfig.epochs` (equal epochs).

**Parity with ERM** (switches for a controlled MGTP-vs-ERM comparison; the
defaults are the behaviour above):

* *Domain weighting*: :obj:`task_sampling` and :obj:`domain_groups` (see
  :mod:`metatra_pyg.meta.tasks`); ERM's counterpart is
  :obj:`TrainConfig.sampling="domain_balanced"`.
* *Objective*: :obj:`metamix_keep_variety` keeps the model's variety term in
  the MetaMix meta-test loss (see :mod:`metatra_pyg.meta.metamix`).
* *Clipping*: :obj:`grad_clip` rescales each serial update's meta-gradient
  to at most that norm, as :func:`torch.nn.utils.clip_grad_norm_` does
  ERM's gradient (:obj:`TrainConfig.grad_clip`), before the SGD or Adam
  step (the look-ahead gradient is not clipped).
* *Weight decay*: :obj:`weight_decay` adds :math:`w\,\theta` to each
  serial update's (clipped) meta-gradient, as :class:`torch.optim.Adam`'s
  :obj:`weight_decay` does ERM's (:obj:`TrainConfig.weight_decay`); the
  look-ahead :math:`\theta'` is not decayed.
* *Schedule*: :obj:`lr_step` / :obj:`lr_gamma` decay the learning rate like
  ERM's ``"step"`` schedule, by :obj:`lr_gamma` every :obj:`lr_step`
  *MGTP epochs* (:func:`learning_rates`). An MGTP epoch is as many drawn
  scenes as the source training set holds (:obj:`N`), counting the
  meta-train and the meta-test scenes of every serial update of every path
  at the nominal :obj:`B` scenes per task: outer step :obj:`t` starts after
  :math:`t \cdot C J \cdot 2B` scenes (:func:`scenes_drawn`), i.e. in MGTP
  epoch :math:`\lfloor t C J 2B / N \rfloor`; the rate is constant within
  an outer step. :obj:`lr_decay` says which rate decays: the serial
  update's step (:obj:`"serial"`, the counterpart of ERM's Adam step; the
  look-ahead :math:`\theta'` keeps :math:`\lambda`, so the meta-objective
  does not change during the run), the outer :math:`\kappa`
  (:obj:`"outer"`) or both.

**Randomness.** Every path of every outer step runs under its own seed
(:func:`~metatra_pyg.meta.tasks.task_seed` of the run seed, the outer step
and the path index): task sampling, dataset transforms, dropout, latent
noise and MetaMix draws inside a path depend on nothing else. Paths can thus
run in any order or in separate processes
(:mod:`metatra_pyg.apps.distributed`) with identical results, and a killed
:func:`train_mgtp` run resumes exactly.
"""
import os
import time
from typing import Any, Dict, Optional

import torch
from torch import Tensor

from metatra_pyg.engine.resumable import ResumableRun
from metatra_pyg.meta.tasks import DomainTaskSampler
from metatra_pyg.engine.train import (cpu_seconds, seed_everything,
                                      spent_seconds, stored_config, validate,
                                      within_budget)
from metatra_pyg.engine.training_log import TrainingLog
from metatra_pyg.engine.work_groups import PathGroup

from metatra_pyg.meta.config import (LATE_FIELDS, MGTPConfig, learning_rates,
                                     outer_step_limit)
from metatra_pyg.meta.gradient import run_path
from metatra_pyg.meta.optimizer import MetaOptimizer
from metatra_pyg.meta.protocols import require_metamix_space


def spt_step(model: torch.nn.Module, sampler: DomainTaskSampler,
             config: MGTPConfig, outer_step: int,
             optimizer: MetaOptimizer,
             paths: Optional[PathGroup] = None) -> Dict[str, float]:
    r"""One outer iteration of serial and parallel training, in place.

    Args:
        model (torch.nn.Module): The model holding :math:`\theta`.
        sampler (DomainTaskSampler): Source of the tasks.
        config (MGTPConfig): Options.
        outer_step (int): Index of this outer step (0-based).
        optimizer (MetaOptimizer): The state between outer steps.
        paths (PathGroup, optional): The paths of this process (all
            :obj:`config.paths` if :obj:`None`).

    Returns:
        Dict[str, float]: Mean meta-train and meta-test losses over all
        paths (and, with a learning-rate schedule, the serial and outer
        rates of the step).
    """
    paths = paths or PathGroup(config.paths)
    theta = dict(model.named_parameters())
    scheduled = config.lr_step > 0
    serial_lr = outer_lr = None
    if scheduled:
        serial_lr, outer_lr = learning_rates(config, outer_step,
                                             len(sampler.dataset))
    totals: Dict[str, Tensor] = {}
    for path in paths.paths:
        end, moments, train_loss, test_loss = run_path(
            model, theta, sampler, config, outer_step, path,
            optimizer.moments, optimizer.adam_steps, serial_lr)
        for name, value in (*end.items(), *(moments or {}).items(),
                            ('meta_train_loss', train_loss),
                            ('meta_test_loss', test_loss)):
            totals[name] = totals[name] + value if name in totals else value
    mean = paths.average(totals)
    optimizer.step(model, mean, config.serial_steps, outer_lr)
    out = {'meta_train_loss': float(mean['meta_train_loss']),
           'meta_test_loss': float(mean['meta_test_loss'])}
    if scheduled:
        out.update(serial_lr=serial_lr, outer_lr=outer_lr)
    return out


def _validation_copy(model: torch.nn.Module) -> torch.nn.Module:
    # metatra_pyg.analysis.evaluation runs on the CPU.
    device = next(model.parameters()).device
    if device.type == 'cpu':
        return model
    copy = type(model)(**model.config)
    copy.load_state_dict({k: v.cpu() for k, v in model.state_dict().items()})
    return copy


def train_mgtp(model: torch.nn.Module, train_set, val_set,
               config: MGTPConfig, out_dir: str,
               extra: Optional[Dict] = None,
               paths: Optional[PathGroup] = None) -> Dict:
    r"""Trains :obj:`model` (in place) with MGTP, resuming from
    :obj:`out_dir`; the counterpart of :func:`metatra_pyg.engine.train.train`.

    Every outer step is checkpointed to :obj:`last.pt` (weights, outer
    optimizer, RNG state, history); every :obj:`val_every` outer steps (and
    after the last) the model is scored on :obj:`val_set` (minADE of
    :obj:`val_k` samples) and the best is kept in :obj:`best.pt`. Only the
    source domains are read: tasks come from :obj:`train_set`, model
    selection uses :obj:`val_set`.

    Args:
        model (torch.nn.Module): A freshly built :class:`MetaLearnable`
            model (its weights are replaced by the checkpoint's when
            resuming).
        train_set: Source-domain training scenes (at least two domains).
        val_set: Source-domain validation scenes.
        config (MGTPConfig): Options.
        out_dir (str): Where :obj:`last.pt`, :obj:`best.pt` and
            :obj:`history.json` go.
        extra (Dict, optional): JSON-able facts stored in the checkpoints.
        paths (PathGroup, optional): The paths of this process; pass a
            :class:`~metatra_pyg.engine.work_groups.DistributedPaths` in a
            multi-process run. (default: all paths in this process)

    Returns:
        Dict: The history: per outer step the mean losses, seconds and
        (when validated) the validation figures, plus the best step.
    """
    if config.metamix != 'off':
        require_metamix_space(model)
    paths = paths or PathGroup(config.paths)
    if paths.num_paths != config.paths:
        raise ValueError(f'{paths!r} does not run the {config.paths} paths '
                         f'of the config')
    torch.set_num_threads(config.threads)
    sampler = DomainTaskSampler(train_set, config.batch_size,
                                config.task_sampling, config.domain_groups)
    optimizer = MetaOptimizer(model, config)
    if paths.is_main:
        os.makedirs(out_dir, exist_ok=True)
    run = ResumableRun(out_dir, model, optimizer, 'mgtp_config',
                       stored_config(config, LATE_FIELDS), 'outer_step',
                       'step', extra, is_main=paths.is_main,
                       extendable=('outer_steps', 'epochs', 'max_seconds'))
    start_step = run.resume()
    if start_step == 0:
        seed_everything(config.seed)
    spent, step_cost = spent_seconds(run.history['steps'])

    total = outer_step_limit(config, len(train_set))
    log = TrainingLog('step', total, config.progress and paths.is_main)
    complete = log.complete(start_step, not within_budget(
        spent, step_cost, config.max_seconds), config.max_seconds)
    log.start(start_step, run.last_path, run.extended, complete)
    for step in log.steps(range(start_step, total), total,
                          'MGTP outer steps', initial=start_step):
        if not within_budget(spent, step_cost, config.max_seconds):
            break
        start, clock = time.perf_counter(), cpu_seconds()
        model.train()
        record: Dict[str, Any] = {'step': step + 1}
        record.update(spt_step(model, sampler, config, step, optimizer,
                               paths))
        step_cost = paths.total(cpu_seconds() - clock)
        spent += step_cost
        record.update(train_cpu_seconds=spent, step_cpu_seconds=step_cost)
        last = step + 1 == total or not within_budget(
            spent, step_cost, config.max_seconds)
        val = None
        if paths.is_main and ((step + 1) % config.val_every == 0 or last):
            val = validate(_validation_copy(model), val_set, config.val_k,
                           max(config.batch_size, 128), config.seed)
        record['seconds'] = time.perf_counter() - start
        run.record(step, record, val)
        if val is not None:
            log.record(record, run.history['best_step'] == step + 1)
    if complete is None:
        log.stopped(len(run.history['steps']), config.max_seconds)
    return run.finish()
