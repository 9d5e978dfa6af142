r"""The options of MGTP (:class:`MGTPConfig`) and its schedules: the scenes
drawn per outer step, the outer-step limit of an epoch budget and the
learning rates of a step (:func:`learning_rates`)."""
import math
from dataclasses import dataclass
from typing import Tuple

from metatra_pyg.data.domains import DomainGroups, check_domain_groups
from metatra_pyg.meta.metamix import MIX_MODES
from metatra_pyg.meta.tasks import TASK_SAMPLING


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
            :mod:`metatra_pyg.meta.metamix` (the latents) and
            :mod:`metatra_pyg.meta.feature_mix` (the features of a decoder
            without latents).
        metamix_keep_variety (bool): With the latent MetaMix on, keep the
            model's variety term in the meta-test loss (the default drops
            it; see :mod:`metatra_pyg.meta.metamix`).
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
