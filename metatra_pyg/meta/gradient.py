r"""The second-order step of MGTP: the look-ahead (:func:`lookahead_step`)
and the meta-gradient of one serial update (:func:`meta_gradient`, with
:func:`torch.func.functional_call`), the functional Adam of the serial
updates (:func:`adam_step`, :func:`serial_update`) and one parallel path
(:func:`run_path`)."""
import math
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

import torch
from torch import Tensor
from torch.func import functional_call
from torch_geometric.data import HeteroData

from metatra_pyg.meta.feature_mix import feature_metamix_loss, pooled_features
from metatra_pyg.meta.metamix import metamix_loss, pooled_posterior
from metatra_pyg.meta.protocols import require_metamix_space
from metatra_pyg.meta.tasks import DomainTaskSampler, MetaTask, task_seed

from metatra_pyg.meta.config import LOOKAHEADS, MGTPConfig, serial_step_size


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


def _pooled_source_features(model, batch: HeteroData
                            ) -> Tuple[Tensor, Tensor]:
    return pooled_features(model.encode(batch)[0])


def _feature_metamix_loss(model, batch: HeteroData, source_mu: Tensor,
                          source_logvar: Tensor, mode: str,
                          keep_variety: bool) -> Tensor:
    # The feature objective is the model's whole loss: no variety term to
    # keep or drop.
    return feature_metamix_loss(model, batch, source_mu, source_logvar, mode)


def _metamix_hooks(space: str) -> Tuple[Callable, Callable]:
    # Per MetaMix space (metamix_space): the pooled statistics of the
    # meta-train batch at theta and the mixed meta-test loss at theta'.
    if space == 'latent':
        return _pooled_source, metamix_loss
    return _pooled_source_features, _feature_metamix_loss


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
        model (torch.nn.Module): A :class:`MetaLearnable` model (unless
            :obj:`metamix="off"`, with the hooks of a MetaMix space,
            :func:`~metatra_pyg.meta.protocols.metamix_space`: the
            :class:`LatentModel` hooks, mixed by
            :func:`~metatra_pyg.meta.metamix.metamix_loss`, or the
            :class:`FeatureMixModel` hooks, mixed by
            :func:`~metatra_pyg.meta.feature_mix.feature_metamix_loss`).
        params (Dict[str, Tensor]): :math:`\theta`, keyed like
            :meth:`named_parameters`, each requiring grad.
        task (MetaTask): The meta-train and meta-test batches.
        inner_lr (float): :math:`\lambda` of :math:`\theta'`.
        first_order (bool, optional): Treat :math:`\nabla L_S` in
            :math:`\theta'` as a constant. (default: :obj:`False`)
        metamix (str, optional): MetaMix mode of the meta-test loss.
            (default: :obj:`"off"`)
        keep_variety (bool, optional): With the latent MetaMix, keep the
            model's variety term in the meta-test loss (see
            :func:`~metatra_pyg.meta.metamix.metamix_loss`; the feature
            MetaMix's objective is the model's whole loss).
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
        pooled, mixed_loss = _metamix_hooks(require_metamix_space(model))
        with torch.no_grad():
            source = functional_loss(model, params, pooled, task.meta_train)
        test_loss = functional_loss(model, adapted, mixed_loss,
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
