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
extra gradient-free posterior pass).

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
import math
import os
import time
from dataclasses import dataclass
from typing import (Any, Callable, Dict, Optional, Protocol, Sequence,
                    Tuple, runtime_checkable)

import torch
from torch import Tensor
from torch.func import functional_call
from torch_geometric.data import HeteroData

from metatra_pyg.engine.resumable import ResumableRun
from metatra_pyg.data.domains import DomainGroups, check_domain_groups
from metatra_pyg.meta.metamix import MIX_MODES, metamix_loss, pooled_posterior
from metatra_pyg.meta.tasks import (TASK_SAMPLING, DomainTaskSampler, MetaTask,
                                    task_seed)
from metatra_pyg.nn.cvae import LatentStats
from metatra_pyg.engine.train import (cpu_seconds, seed_everything,
                                      spent_seconds, stored_config, validate,
                                      within_budget)
from metatra_pyg.engine.training_log import TrainingLog
from metatra_pyg.engine.work_groups import PathGroup

OUTER_OPTIMIZERS = ('plain', 'adam')
SERIAL_OPTIMIZERS = ('sgd', 'adam')
#: Which learning rate the MGTP schedule decays (:obj:`MGTPConfig.lr_decay`).
LR_DECAYS = ('serial', 'outer', 'both')
#: How the look-ahead :math:`\theta'` steps (:func:`lookahead_step`).
LOOKAHEADS = ('sgd', 'normalized')
#: :class:`MGTPConfig` fields added after runs were checkpointed: stored in
#: checkpoints only when not at their defaults, so that those runs resume
#: (see :func:`~metatra_pyg.engine.train.stored_config`).
LATE_FIELDS = ('task_sampling', 'domain_groups', 'metamix_keep_variety',
               'lr_step', 'lr_gamma', 'lr_decay', 'epochs', 'weight_decay',
               'lookahead', 'serial_lr')


class MetaLearnable(Protocol):
    r"""What MGTP needs of a model (the predictor protocol of
    :mod:`metatra_pyg.analysis.evaluation` plus a loss).

    * :obj:`loss(batch)`: the scalar training loss of a scene batch. It must
      depend on the weights only through the module's registered parameters
      (MGTP evaluates it under substituted parameters with
      :func:`torch.func.functional_call`) and be twice differentiable for
      second-order MGTP (e.g. unrolled :class:`torch.nn.GRUCell` instead of
      cuDNN's fused RNN kernels, which have no double backward).
    * :obj:`sample(batch, k, generator)`: :obj:`{node_type: [K, N, T_pred,
      2]}` futures, for validation.
    * :obj:`config`: constructor arguments, for checkpoints.
    """
    config: Dict[str, Any]

    def loss(self, batch: HeteroData) -> Tensor:
        ...

    def sample(self, batch: HeteroData, k: int,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        ...


@runtime_checkable
class LatentModel(Protocol):
    r"""The optional latent hooks MetaMix uses (all are evaluated under
    substituted parameters, like :obj:`loss`).

    * :obj:`posterior(batch) -> (h, past, stats)`: past features, observed
      positions (any model-specific types) and the
      :class:`~metatra_pyg.nn.cvae.LatentStats` of the posterior, one sample
      per agent (:obj:`stats.z` of shape :obj:`[1, N, d]`).
    * :obj:`decode(h, z, past)`: decodes latents :obj:`z [K, N, d]`.
    * :obj:`cvae_objective(decoded, past, target, kl)`: the CVAE
      objective, averaged over the :obj:`K` decoded samples (so decoding
      :obj:`[Z^T, Z^mix]` compares both with the same targets).
    * :obj:`targets(batch)`: true futures :obj:`[N, T_pred, 2]` in the
      decoder's frame.
    """
    def posterior(self, batch: HeteroData) -> Tuple[Any, Any, LatentStats]:
        ...

    def decode(self, h: Any, z: Tensor, past: Any) -> Any:
        ...

    def cvae_objective(self, decoded: Any, past: Any, target: Tensor,
                       kl: Tensor) -> Tensor:
        ...

    def targets(self, batch: HeteroData) -> Tensor:
        ...


@dataclass
class MGTPConfig:
    r"""Options of MGTP (paper defaults where the paper gives them).

    Args:
        outer_steps (int): Outer (parallel) iterations.
        paths (int): Parallel paths :obj:`C`.
        serial_steps (int): Serial updates :obj:`J` per path.
        batch_size (int): Scenes :obj:`B` per meta-train and per meta-test
            task.
        inner_lr (float): Serial learning rate :math:`\lambda` (of the
            look-ahead and of the serial update).
        lookahead (str): :obj:`"sgd"` (the paper's look-ahead) or
            :obj:`"normalized"` (a step of length :math:`\lambda\sqrt{P}`);
            see :func:`lookahead_step`.
        serial_lr (float): Step size of the serial update (0: the paper's
            single :math:`\lambda`, :obj:`inner_lr`); with it the
            look-ahead's :math:`\lambda` can be swept while the serial
            update keeps the step size of ERM's optimizer.
        serial_optimizer (str): :obj:`"sgd"` (the paper's serial update)
            or :obj:`"adam"` (an Adam step on the meta-gradient; see the
            module docstring).
        outer_lr (float): Outer learning rate :math:`\kappa`.
        outer_optimizer (str): :obj:`"plain"` (the paper's
            :math:`\theta + \kappa(\bar\theta_J - \theta)`) or :obj:`"adam"`
            (Adam on the pseudo-gradient); see the module docstring.
        first_order (bool): Drop the second-order term of the meta-test
            gradient.
        metamix (str): :obj:`"paper"` (the paper's formula),
            :obj:`"convex"` or :obj:`"off"`; see
            :mod:`metatra_pyg.meta.metamix`.
        metamix_keep_variety (bool): With MetaMix on, keep the model's
            variety term in the meta-test loss (the default drops it; see
            :mod:`metatra_pyg.meta.metamix`).
        grad_clip (float): Max norm of each serial update's meta-gradient
            (0: none), with the semantics of ERM's
            :obj:`TrainConfig.grad_clip` (see the module docstring).
        weight_decay (float): L2 weight decay of the serial update, with
            the semantics of ERM's :obj:`TrainConfig.weight_decay` (see the
            module docstring).
        lr_step (int): MGTP epochs between learning-rate decays (0: none;
            see the module docstring).
        lr_gamma (float): Decay factor of the schedule.
        lr_decay (str): The rate the schedule decays: :obj:`"serial"` (the
            serial update's step, not the look-ahead), :obj:`"outer"`
            (:math:`\kappa`) or :obj:`"both"`.
        task_sampling (str): :obj:`"domain"` (the unseen role rotates over
            the source domains) or :obj:`"proportional"` (drawn with the
            domains' sizes); see :mod:`metatra_pyg.meta.tasks`.
        domain_groups: What a domain is for task splitting: :obj:`None`
            (the scene labels), a preset (:obj:`"scene_labels"`,
            :obj:`"merged"`: ETH-UCY's five-fold source scenes, zara3 and
            uni_examples merged into zara2/zara1 and univ) or a dict of
            label -> group; see
            :func:`~metatra_pyg.data.domains.resolve_domain_groups`.
        max_seconds (float): Budget of training CPU seconds (0: none);
            see :func:`~metatra_pyg.engine.train.within_budget`.
        epochs (float): Budget of MGTP epochs (0: none): the run stops
            after the first outer step that completes this many passes over
            the source training scenes (:func:`outer_step_limit`), the
            counterpart of ERM's :obj:`TrainConfig.epochs` for comparisons
            at equal epochs.
        val_every (int): Outer steps between validations.
        val_k (int): Samples per agent in validation.
        seed (int): Seed of initialisation, tasks and sampling.
        threads (int): torch CPU threads.
        progress (bool): Report on stderr (a bar of the outer steps, a
            line per validation, why the run stopped).
    """
    outer_steps: int = 1000
    paths: int = 4
    serial_steps: int = 4
    batch_size: int = 32
    inner_lr: float = 0.0015
    lookahead: str = 'sgd'
    serial_lr: float = 0.0
    serial_optimizer: str = 'sgd'
    outer_lr: float = 0.001
    outer_optimizer: str = 'plain'
    first_order: bool = False
    metamix: str = 'paper'
    metamix_keep_variety: bool = False
    grad_clip: float = 0.0
    weight_decay: float = 0.0
    lr_step: int = 0
    lr_gamma: float = 0.5
    lr_decay: str = 'serial'
    task_sampling: str = 'domain'
    domain_groups: DomainGroups = None
    max_seconds: float = 0.0
    epochs: float = 0.0
    val_every: int = 50
    val_k: int = 20
    seed: int = 0
    threads: int = 2
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ('outer_steps', 'paths', 'serial_steps', 'batch_size',
                     'val_every', 'val_k', 'threads'):
            if getattr(self, name) < 1:
                raise ValueError(f'MGTPConfig.{name} must be >= 1 (got '
                                 f'{getattr(self, name)})')
        if self.outer_optimizer not in OUTER_OPTIMIZERS:
            raise ValueError(f'unknown outer_optimizer '
                             f'{self.outer_optimizer!r}; expected one of '
                             f'{OUTER_OPTIMIZERS}')
        if self.serial_optimizer not in SERIAL_OPTIMIZERS:
            raise ValueError(f'unknown serial_optimizer '
                             f'{self.serial_optimizer!r}; expected one of '
                             f'{SERIAL_OPTIMIZERS}')
        if self.metamix not in MIX_MODES:
            raise ValueError(f'unknown metamix mode {self.metamix!r}; '
                             f'expected one of {MIX_MODES}')
        if not self.epochs >= 0:
            raise ValueError(f'MGTPConfig.epochs must be >= 0 (got '
                             f'{self.epochs})')
        if not self.weight_decay >= 0:
            raise ValueError(f'MGTPConfig.weight_decay must be >= 0 (got '
                             f'{self.weight_decay})')
        if self.lr_step < 0 or self.lr_gamma <= 0:
            raise ValueError(f'MGTPConfig.lr_step must be >= 0 and lr_gamma '
                             f'> 0 (got {self.lr_step}, {self.lr_gamma})')
        if not self.serial_lr >= 0:
            raise ValueError(f'MGTPConfig.serial_lr must be >= 0 (got '
                             f'{self.serial_lr})')
        if self.lookahead not in LOOKAHEADS:
            raise ValueError(f'unknown lookahead {self.lookahead!r}; '
                             f'expected one of {LOOKAHEADS}')
        if self.lr_decay not in LR_DECAYS:
            raise ValueError(f'unknown lr_decay {self.lr_decay!r}; expected '
                             f'one of {LR_DECAYS}')
        if self.task_sampling not in TASK_SAMPLING:
            raise ValueError(f'unknown task_sampling '
                             f'{self.task_sampling!r}; expected one of '
                             f'{TASK_SAMPLING}')
        check_domain_groups(self.domain_groups)


def scenes_drawn(config: MGTPConfig, outer_step: int) -> int:
    r"""The scenes MGTP has drawn before outer step :obj:`outer_step`
    (0-based): :math:`t \cdot C J \cdot 2B`, the meta-train and meta-test
    tasks of every serial update at their nominal size :obj:`B`."""
    return (outer_step * config.paths * config.serial_steps * 2 *
            config.batch_size)


def outer_step_limit(config: MGTPConfig, num_scenes: int) -> int:
    r"""The outer steps a run takes: :obj:`outer_steps`, or with an
    :obj:`epochs` budget the fewest steps :math:`t` whose drawn scenes
    :math:`t \cdot C J \cdot 2B` (:func:`scenes_drawn`) reach
    :math:`\text{epochs} \cdot N` for :obj:`num_scenes` :math:`N`, if
    that is fewer."""
    if not config.epochs:
        return config.outer_steps
    needed = math.ceil(config.epochs * num_scenes / scenes_drawn(config, 1))
    return min(config.outer_steps, max(needed, 1))


def serial_step_size(config: MGTPConfig) -> float:
    r"""The unscheduled step size of the serial update:
    :obj:`config.serial_lr`, or :obj:`config.inner_lr` when that is 0."""
    return config.serial_lr or config.inner_lr


def learning_rates(config: MGTPConfig, outer_step: int,
                   num_scenes: int) -> Tuple[float, float]:
    r"""The serial and the outer learning rate of outer step
    :obj:`outer_step` under the step schedule of :obj:`config`.

    The rates are multiplied by :obj:`lr_gamma` every :obj:`lr_step` MGTP
    epochs, an epoch being :obj:`num_scenes` drawn scenes
    (:func:`scenes_drawn`): the factor is :math:`\gamma^{\lfloor S_t /
    (N \cdot lr\_step) \rfloor}` with :math:`S_t` the scenes drawn before
    the step, as ERM's ``"step"`` schedule gives :math:`\gamma^{\lfloor e /
    lr\_step \rfloor}` in epoch :math:`e`. :obj:`lr_decay` picks which rate
    decays.

    Args:
        config (MGTPConfig): Options.
        outer_step (int): The outer step (0-based).
        num_scenes (int): :obj:`N`, the scenes of the source training set.

    Returns:
        Tuple[float, float]: The serial step size (of the serial update,
        :func:`serial_step_size`; the look-ahead always uses
        :obj:`inner_lr`) and :math:`\kappa`.
    """
    if config.lr_step <= 0:
        return serial_step_size(config), config.outer_lr
    if num_scenes < 1:
        raise ValueError(f'num_scenes must be >= 1 (got {num_scenes})')
    decays = scenes_drawn(config, outer_step) // (config.lr_step *
                                                  num_scenes)
    factor = config.lr_gamma ** decays
    serial, outer = serial_step_size(config), config.outer_lr
    if config.lr_decay in ('serial', 'both'):
        serial = serial * factor
    if config.lr_decay in ('outer', 'both'):
        outer = outer * factor
    return serial, outer


class _MethodCall(torch.nn.Module):
    # Holds a model so that functional_call can run any function of it
    # (MetaTra and friends have no forward()).
    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, fn: Callable, *args: Any) -> Any:
        return fn(self.model, *args)


def functional_loss(model: torch.nn.Module, params: Dict[str, Tensor],
                    fn: Callable, *args: Any) -> Any:
    r"""Evaluates :obj:`fn(model, *args)` with :obj:`model`'s parameters
    replaced by :obj:`params` (keyed like :meth:`named_parameters`), through
    :func:`torch.func.functional_call`; buffers stay the module's."""
    wrapped = {f'model.{name}': p for name, p in params.items()}
    return functional_call(_MethodCall(model), wrapped, (fn, ) + args)


def _loss(model, batch: HeteroData) -> Tensor:
    return model.loss(batch)


def _pooled_source(model, batch: HeteroData) -> Tuple[Tensor, Tensor]:
    return pooled_posterior(model.posterior(batch)[2])


def _check_finite(loss: Tensor, what: str, task: MetaTask) -> None:
    if not torch.isfinite(loss):
        raise FloatingPointError(
            f'non-finite {what} loss (unseen domain '
            f'{task.unseen_domain!r}); lower inner_lr or check the data')


def lookahead_step(params: Dict[str, Tensor], grads: Sequence[Tensor],
                   inner_lr: float, lookahead: str = 'sgd'
                   ) -> Dict[str, Tensor]:
    r"""The look-ahead :math:`\theta'` of :math:`\theta` and
    :math:`\nabla_\theta L_S` (differentiable in both; see the module
    docstring).

    Args:
        params (Dict[str, Tensor]): :math:`\theta`.
        grads (Sequence[Tensor]): :math:`\nabla_\theta L_S`, in the order
            of :obj:`params`.
        inner_lr (float): :math:`\lambda`.
        lookahead (str, optional): :obj:`"sgd"`
            (:math:`\theta - \lambda \nabla L_S`) or :obj:`"normalized"`
            (the step of length :math:`\lambda \sqrt{P}` along
            :math:`-\nabla L_S`). (default: :obj:`"sgd"`)

    Returns:
        Dict[str, Tensor]: :math:`\theta'`, keyed like :obj:`params`.
    """
    if lookahead not in LOOKAHEADS:
        raise ValueError(f'unknown lookahead {lookahead!r}; expected one of '
                         f'{LOOKAHEADS}')
    step = inner_lr
    if lookahead == 'normalized':
        size = sum(p.numel() for p in params.values())
        norm = torch.sqrt(sum(g.pow(2).sum() for g in grads))
        step = inner_lr * math.sqrt(size) / (norm + 1e-12)
    return {n: p - step * g for (n, p), g in zip(params.items(), grads)}


def meta_gradient(model: torch.nn.Module, params: Dict[str, Tensor],
                  task: MetaTask, inner_lr: float, first_order: bool = False,
                  metamix: str = 'off', keep_variety: bool = False,
                  lookahead: str = 'sgd'
                  ) -> Tuple[Dict[str, Tensor], Tensor, Tensor]:
    r""":math:`\nabla_\theta (L_S(\theta) + L_T(\theta'))` of one serial
    step.

    Args:
        model (torch.nn.Module): A :class:`MetaLearnable` model (with the
            :class:`LatentModel` hooks unless :obj:`metamix="off"`).
        params (Dict[str, Tensor]): :math:`\theta`, keyed like
            :meth:`named_parameters`, each requiring grad.
        task (MetaTask): The meta-train and meta-test batches.
        inner_lr (float): :math:`\lambda` of :math:`\theta'`.
        first_order (bool, optional): Treat :math:`\nabla L_S` in
            :math:`\theta'` as a constant. (default: :obj:`False`)
        metamix (str, optional): MetaMix mode of the meta-test loss.
            (default: :obj:`"off"`)
        keep_variety (bool, optional): With MetaMix, keep the model's
            variety term in the meta-test loss (see
            :func:`~metatra_pyg.meta.metamix.metamix_loss`).
            (default: :obj:`False`)
        lookahead (str, optional): How :math:`\theta'` steps
            (:func:`lookahead_step`). (default: :obj:`"sgd"`)

    Returns:
        Tuple[Dict[str, Tensor], Tensor, Tensor]: The gradient (detached,
        shaped like :obj:`params`), :math:`L_S(\theta)` and
        :math:`L_T(\theta')` (detached scalars).
    """
    names, values = list(params), list(params.values())
    train_loss = functional_loss(model, params, _loss, task.meta_train)
    _check_finite(train_loss, 'meta-train', task)
    train_grads = torch.autograd.grad(train_loss, values,
                                      create_graph=not first_order,
                                      materialize_grads=True)
    adapted = lookahead_step(params, train_grads, inner_lr, lookahead)
    if metamix == 'off':
        test_loss = functional_loss(model, adapted, _loss, task.meta_test)
    else:
        with torch.no_grad():
            source = functional_loss(model, params, _pooled_source,
                                     task.meta_train)
        test_loss = functional_loss(model, adapted, metamix_loss,
                                    task.meta_test, *source, metamix,
                                    keep_variety)
    _check_finite(test_loss, 'meta-test', task)
    test_grads = torch.autograd.grad(test_loss, values,
                                     materialize_grads=True)
    grads = {n: gs.detach() + gt
             for n, gs, gt in zip(names, train_grads, test_grads)}
    return grads, train_loss.detach(), test_loss.detach()


def adam_step(params: Dict[str, Tensor], grads: Dict[str, Tensor],
              moments: Dict[str, Tensor], step: int, lr: float,
              betas: Tuple[float, float] = (0.9, 0.999), eps: float = 1e-8
              ) -> Tuple[Dict[str, Tensor], Dict[str, Tensor]]:
    r"""One Adam step (the arithmetic of :class:`torch.optim.Adam`) on
    explicit tensors.

    Args:
        params (Dict[str, Tensor]): The parameters.
        grads (Dict[str, Tensor]): Their gradients.
        moments (Dict[str, Tensor]): :obj:`"exp_avg.<name>"` and
            :obj:`"exp_avg_sq.<name>"` of every parameter.
        step (int): The 1-based index of this step (bias correction).
        lr (float): The step size.

    Returns:
        Tuple[Dict[str, Tensor], Dict[str, Tensor]]: The new parameters
        (detached) and moments.
    """
    beta1, beta2 = betas
    new, new_moments = {}, {}
    for name, p in params.items():
        g = grads[name]
        m = moments[f'exp_avg.{name}'] * beta1 + (1 - beta1) * g
        v = moments[f'exp_avg_sq.{name}'] * beta2 + (1 - beta2) * g * g
        m_hat = m / (1 - beta1 ** step)
        v_hat = v / (1 - beta2 ** step)
        new[name] = p.detach() - lr * m_hat / (v_hat.sqrt() + eps)
        new_moments[f'exp_avg.{name}'] = m
        new_moments[f'exp_avg_sq.{name}'] = v
    return new, new_moments


def serial_update(model: torch.nn.Module, params: Dict[str, Tensor],
                  task: MetaTask, config: MGTPConfig,
                  moments: Optional[Dict[str, Tensor]] = None,
                  step: int = 1, lr: Optional[float] = None
                  ) -> Tuple[Dict[str, Tensor], Optional[Dict[str, Tensor]],
                             Tensor, Tensor]:
    r"""One serial update of :math:`\theta` with the meta-gradient
    :math:`\nabla_\theta(L_S(\theta) + L_T(\theta'))` (see
    :func:`meta_gradient`, clipped to :obj:`config.grad_clip`, plus
    :obj:`config.weight_decay` times :math:`\theta`): an SGD step
    of size :math:`\lambda`, or with :obj:`config.serial_optimizer="adam"`
    an :func:`adam_step`.

    Args:
        moments (Dict[str, Tensor], optional): The serial Adam moments
            (with :obj:`"adam"` only).
        step (int): 1-based index of this Adam step.
        lr (float, optional): The step size of the update (the scheduled
            rate of :func:`learning_rates`); the look-ahead uses
            :obj:`config.inner_lr` regardless. (default:
            :func:`serial_step_size`)

    Returns:
        Tuple: The new parameters (fresh leaves requiring grad), the new
        moments (:obj:`None` for SGD), :math:`L_S` and :math:`L_T`.
    """
    grads, train_loss, test_loss = meta_gradient(
        model, params, task, config.inner_lr, config.first_order,
        config.metamix, config.metamix_keep_variety, config.lookahead)
    if config.grad_clip > 0:
        norm = torch.nn.utils.get_total_norm(list(grads.values()))
        scale = float(torch.clamp(config.grad_clip / (norm + 1e-6), max=1.0))
        grads = {n: g * scale for n, g in grads.items()}
    if config.weight_decay:
        grads = {n: g + config.weight_decay * params[n].detach()
                 for n, g in grads.items()}
    lr = serial_step_size(config) if lr is None else lr
    if config.serial_optimizer == 'adam':
        new, moments = adam_step(params, grads, moments, step, lr)
    else:
        new = {n: p.detach() - lr * grads[n] for n, p in params.items()}
    new = {n: p.requires_grad_() for n, p in new.items()}
    return new, moments, train_loss, test_loss


def run_path(model: torch.nn.Module, theta: Dict[str, Tensor],
             sampler: DomainTaskSampler, config: MGTPConfig, outer_step: int,
             path: int, moments: Optional[Dict[str, Tensor]] = None,
             adam_steps: int = 0, serial_lr: Optional[float] = None
             ) -> Tuple[Dict[str, Tensor], Optional[Dict[str, Tensor]],
                        Tensor, Tensor]:
    r"""Runs :obj:`J` serial updates of path :obj:`path` from
    :math:`\theta`, under the path's own seed (see the module docstring).

    The global serial step index :obj:`(outer_step * C + path) * J + i`
    chooses the unseen domain of the :obj:`i`-th update, so the role
    rotates over the source domains across updates, paths and outer steps
    (with :obj:`task_sampling="proportional"` the path's generator draws
    it).

    Args:
        moments (Dict[str, Tensor], optional): The shared serial Adam
            moments at the start of the outer step (serial Adam only).
        adam_steps (int): Serial Adam steps taken before this outer step.
        serial_lr (float, optional): The step size of the serial updates
            (see :func:`serial_update`). (default:
            :func:`serial_step_size`)

    Returns:
        Tuple: :math:`\tilde\theta_J` (detached), the path's final Adam
        moments (or :obj:`None`), and the mean :math:`L_S` and :math:`L_T`
        over the path.
    """
    seed = task_seed(config.seed, outer_step, path)
    generator = torch.Generator().manual_seed(seed)
    device = next(iter(theta.values())).device
    params = {n: p.detach().clone().requires_grad_()
              for n, p in theta.items()}
    train_total = test_total = 0.0
    rng_devices = [device] if device.type == 'cuda' else []
    with torch.random.fork_rng(devices=rng_devices):
        torch.manual_seed(seed)
        for i in range(config.serial_steps):
            serial = (outer_step * config.paths + path) * \
                config.serial_steps + i
            task = sampler.sample(serial, generator)
            task = MetaTask(task.meta_train.to(device),
                            task.meta_test.to(device), task.unseen_domain)
            params, moments, train_loss, test_loss = serial_update(
                model, params, task, config, moments, adam_steps + i + 1,
                serial_lr)
            train_total = train_total + train_loss
            test_total = test_total + test_loss
    end = {n: p.detach() for n, p in params.items()}
    return (end, moments, train_total / config.serial_steps,
            test_total / config.serial_steps)


class MetaOptimizer:
    r"""The optimizer state MGTP carries from one outer step to the next:
    the outer optimizer of the pseudo-gradient (SGD for
    :obj:`outer_optimizer="plain"`, Adam for :obj:`"adam"`, learning rate
    :math:`\kappa`) and, with :obj:`serial_optimizer="adam"`, the serial
    Adam moments that every path starts from.

    Args:
        model (torch.nn.Module): The model holding :math:`\theta`.
        config (MGTPConfig): Options.
    """
    def __init__(self, model: torch.nn.Module, config: MGTPConfig) -> None:
        cls = (torch.optim.Adam if config.outer_optimizer == 'adam'
               else torch.optim.SGD)
        self.outer = cls(model.parameters(), lr=config.outer_lr)
        self.moments: Optional[Dict[str, Tensor]] = None
        if config.serial_optimizer == 'adam':
            self.moments = {f'{kind}.{n}': torch.zeros_like(p)
                            for n, p in model.named_parameters()
                            for kind in ('exp_avg', 'exp_avg_sq')}
        self.adam_steps = 0

    def step(self, model: torch.nn.Module, mean: Dict[str, Tensor],
             serial_steps: int, outer_lr: Optional[float] = None) -> None:
        r"""Moves :math:`\theta` towards the mean path end point
        :obj:`mean` (keyed like :meth:`named_parameters`) and adopts the
        mean moments (the :obj:`"exp_avg*"` entries of :obj:`mean`);
        :obj:`outer_lr`, if given, replaces the outer learning rate
        first."""
        if outer_lr is not None:
            for group in self.outer.param_groups:
                group['lr'] = outer_lr
        self.outer.zero_grad()
        with torch.no_grad():
            for name, p in model.named_parameters():
                p.grad = p - mean[name]  # the pseudo-gradient
        self.outer.step()
        if self.moments is not None:
            self.moments = {k: mean[k] for k in self.moments}
            self.adam_steps += serial_steps

    def state_dict(self) -> Dict[str, Any]:
        return {'outer': self.outer.state_dict(), 'moments': self.moments,
                'adam_steps': self.adam_steps}

    def load_state_dict(self, state: Dict[str, Any]) -> None:
        self.outer.load_state_dict(state['outer'])
        self.moments, self.adam_steps = state['moments'], state['adam_steps']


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
    if config.metamix != 'off' and not isinstance(model, LatentModel):
        raise TypeError(f'{type(model).__name__} lacks the latent hooks of '
                        f'LatentModel that MetaMix needs; set '
                        f'metamix="off"')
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
