r"""ERM training on the union of the source domains.

Any model with ``loss(batch) -> Tensor``, ``sample(batch, k, generator)``
(see :mod:`metatra_pyg.analysis.evaluation`) and a ``config`` dict of
constructor
arguments can be trained. Model selection uses the source-domain validation
split only (best validation minADE_K); the held-out target domain is never
read here.

Budgets: :obj:`TrainConfig.max_seconds` caps the CPU time of the training
steps (:func:`cpu_seconds`, validation excluded), so that runs of different
methods can be compared at equal compute; the history records the
cumulative figure (``train_cpu_seconds``) after every epoch.

Resuming: ``train`` checkpoints ``last.pt`` after every epoch (weights,
optimizer, scheduler, RNG states, history) and, when ``out_dir`` already holds
one, continues from it; a finished run is extended when only its epoch
count (not under the cosine schedule, which depends on it) or its budget
grew. Shuffling uses a generator re-seeded per epoch from
``seed + epoch``, and the global RNG state is restored, so a run killed after
any epoch and resumed ends with the same weights as an uninterrupted run.

Domain weighting (:obj:`TrainConfig.sampling`, :func:`epoch_loader`): by
default an epoch is a shuffled pass over the scenes, so every domain is
drawn in proportion to its size (``"proportional"``). ``"domain_balanced"``
is the control for MGTP's task rotation: every scene of an epoch is drawn
(with replacement) from a domain chosen uniformly at random, so every source
domain is equally likely; an epoch has as many scenes (and batches) as the
training set, and the draws come from the same per-epoch generator, so
resuming stays exact. :obj:`TrainConfig.domain_groups` says what a domain is
(as MGTP's :obj:`MGTPConfig.domain_groups`, see
:func:`metatra_pyg.data.domains.resolve_domain_groups`).

Devices: the model trains where its weights are, or on :obj:`device`
(:func:`train`); batches are moved there. A resumed CUDA run restores the
CPU random state only, so it is not bit-identical to an uninterrupted one.

Data-parallel training (:obj:`TrainConfig.data_shards`,
:class:`~metatra_pyg.engine.work_groups.DataShards`,
:class:`~metatra_pyg.engine.work_groups.DistributedShards`): the scenes of
every step's batch are cut into :obj:`S` shards (scenes :obj:`s, s + S, ...`);
the loss of each is computed under its own seed (:func:`shard_seed`, so that
the CVAE's noise does not depend on which process draws it) and weighted by its
share of the batch's agents, because the loss is a mean over agents. Their
gradients summed are the gradient of the batch. :obj:`W` processes
(:obj:`torchrun`) compute the shards :obj:`rank, rank + W, ...` and sum the
gradients with one all-reduce, so a :obj:`W`-process run gives the parameters
of the single-process run with the same :obj:`S` (to the float rounding of the
sum). Every process draws the same batches and augmentations; the first process
validates and writes the checkpoints, and a resumed run reads :obj:`last.pt`
there and sends it to the others. :obj:`S = 1` (the default) is the plain loop
of one batch per step.
"""
import math
import os
import random
import time
from dataclasses import asdict, dataclass, fields
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader as SceneListLoader
from torch.utils.data import WeightedRandomSampler
from torch_geometric.data import Batch, HeteroData
from torch_geometric.loader import DataLoader

from metatra_pyg.engine.resumable import ResumableRun
from metatra_pyg.data.domains import check_domain_groups, group_domain_indices
from metatra_pyg.device import optional_device
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.engine.training_log import TrainingLog
from metatra_pyg.engine.work_groups import DataShards


@dataclass
class TrainConfig:
    r"""Options of :func:`train`.

    Args:
        epochs (int): Passes over the training scenes.
        batch_size (int): Scenes per batch.
        lr (float): Adam learning rate.
        weight_decay (float): Adam weight decay.
        lr_step (int): Epochs between learning-rate decays (0: none) of the
            ``"step"`` schedule.
        lr_gamma (float): Decay factor of the ``"step"`` schedule.
        lr_schedule (str): ``"step"`` (multiply by :obj:`lr_gamma` every
            :obj:`lr_step` epochs) or ``"cosine"`` (linear warm-up over
            :obj:`warmup_epochs`, then a cosine decay to 0 at
            :obj:`epochs`), applied per epoch.
        warmup_epochs (int): Warm-up epochs of the cosine schedule.
        grad_clip (float): Max gradient norm (0: none).
        sampling (str): ``"proportional"`` (shuffled epochs, every domain
            in proportion to its size) or ``"domain_balanced"`` (every
            source domain equally likely per scene); see the module
            docstring and :func:`epoch_loader`.
        domain_groups: What a domain is for ``"domain_balanced"``:
            :obj:`None` (the scene labels), a preset name or a dict of
            label -> group (see
            :func:`metatra_pyg.data.domains.resolve_domain_groups`).
        max_seconds (float): Budget of training CPU seconds (0: none); the
            epoch in which it runs out ends early and is the last (see
            :func:`within_budget`).
        data_shards (int): Shards of every step's batch, each with its own
            seed, their gradients weighted by their agents (see the module
            docstring); at least the number of processes of a
            data-parallel run. 1: one batch per step.
        val_k (int): Samples per agent in validation.
        val_every (int): Epochs between validations.
        seed (int): Seed of initialisation, shuffling and sampling.
        threads (int): torch CPU threads.
        progress (bool): Report on stderr (:class:`~metatra_pyg.
            training_log.TrainingLog`): a bar per epoch, a line per
            epoch and why the run stopped.
    """
    epochs: int = 50
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.0
    lr_step: int = 0
    lr_gamma: float = 0.5
    lr_schedule: str = 'step'
    warmup_epochs: int = 0
    grad_clip: float = 1.0
    sampling: str = 'proportional'
    domain_groups: Optional[Union[str, Dict[str, Any]]] = None
    max_seconds: float = 0.0
    data_shards: int = 1
    val_k: int = 20
    val_every: int = 1
    seed: int = 0
    threads: int = 2
    progress: bool = True

    def __post_init__(self) -> None:
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f'lr_schedule must be one of {LR_SCHEDULES} '
                             f'(got {self.lr_schedule!r})')
        if not self.weight_decay >= 0:
            raise ValueError(f'weight_decay must be >= 0 (got '
                             f'{self.weight_decay})')
        if self.sampling not in SAMPLINGS:
            raise ValueError(f'sampling must be one of {SAMPLINGS} (got '
                             f'{self.sampling!r})')
        if self.domain_groups is not None:
            if self.sampling != 'domain_balanced':
                raise ValueError('domain_groups only matters with '
                                 'sampling="domain_balanced"')
            check_domain_groups(self.domain_groups)
        if isinstance(self.data_shards, bool) or not isinstance(
                self.data_shards, int) or self.data_shards < 1:
            raise ValueError(f'data_shards must be an integer >= 1 (got '
                             f'{self.data_shards!r})')


LR_SCHEDULES = ('step', 'cosine')
SAMPLINGS = ('proportional', 'domain_balanced')
#: :class:`TrainConfig` fields added after runs were checkpointed: stored in
#: checkpoints only when not at their defaults (see :func:`stored_config`).
LATE_FIELDS = ('sampling', 'domain_groups', 'data_shards')


def stored_config(config, late_fields: Sequence[str]) -> Dict[str, Any]:
    r"""The training config as checkpoints store it (and compare it on
    resume): :func:`dataclasses.asdict` of :obj:`config` without those of
    :obj:`late_fields` that are at their default values. Options added
    later thus leave the checkpoints of runs that do not use them as they
    were, and runs checkpointed before the options existed still resume."""
    stored = asdict(config)
    defaults = {f.name: f.default for f in fields(config)}
    for name in late_fields:
        if stored[name] == defaults[name]:
            del stored[name]
    return stored


def domain_weights(train_set, domain_groups=None) -> torch.Tensor:
    r"""Per-scene sampling weights (float64, summing to 1) that give every
    domain (group) of :obj:`train_set` the same total weight."""
    groups = group_domain_indices(train_set.domain_indices(), domain_groups)
    weights = torch.zeros(len(train_set), dtype=torch.float64)
    for idx in groups.values():
        weights[idx] = 1.0 / (len(groups) * len(idx))
    return weights


def epoch_loader(train_set, config: TrainConfig, epoch: int,
                 collate: bool = True):
    r"""The batches of training epoch :obj:`epoch` (0-based), drawn with a
    generator seeded from :obj:`config.seed` and :obj:`epoch` (see the
    module docstring): a shuffled pass for ``"proportional"``,
    :obj:`len(train_set)` scenes drawn with :func:`domain_weights` for
    ``"domain_balanced"``. With :obj:`collate` off, each batch is the list
    of its scenes (the same scenes in the same order)."""
    shuffle = torch.Generator().manual_seed(config.seed * 100003 + epoch)
    loader = DataLoader if collate else SceneListLoader
    extra = {} if collate else {'collate_fn': list}
    if config.sampling == 'proportional':
        return loader(train_set, batch_size=config.batch_size,
                      shuffle=True, generator=shuffle, **extra)
    sampler = WeightedRandomSampler(
        domain_weights(train_set, config.domain_groups), len(train_set),
        replacement=True, generator=shuffle)
    return loader(train_set, batch_size=config.batch_size, sampler=sampler,
                  **extra)


def lr_scheduler(optimizer: torch.optim.Optimizer, config: TrainConfig):
    r"""The per-epoch learning-rate scheduler of :obj:`config`
    (:obj:`None` for a constant rate)."""
    if config.lr_schedule == 'cosine':
        warmup, total = config.warmup_epochs, config.epochs

        def factor(epoch: int) -> float:
            if epoch < warmup:
                return (epoch + 1) / (warmup + 1)
            progress = (epoch - warmup) / max(total - warmup, 1)
            return 0.5 * (1.0 + math.cos(math.pi * progress))
        return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    if config.lr_step > 0:
        return torch.optim.lr_scheduler.StepLR(optimizer, config.lr_step,
                                               config.lr_gamma)
    return None


def cpu_seconds() -> float:
    r"""CPU time of this process (all its threads), the clock of training
    budgets: unlike wall time it is not inflated by other processes sharing
    the machine."""
    return time.process_time()


def spent_seconds(records: List[Dict]) -> Tuple[float, float]:
    r"""The training CPU seconds used so far by a (resumed) run whose
    history lists :obj:`records`, and the cost of its last step."""
    if not records:
        return 0.0, 0.0
    return (records[-1].get('train_cpu_seconds', 0.0),
            records[-1].get('step_cpu_seconds', 0.0))


def within_budget(spent: float, step_cost: float, budget: float) -> bool:
    r"""Whether to take another step of a run with a budget of
    :obj:`budget` training CPU seconds (0: none) after :obj:`spent` seconds,
    when the last step took :obj:`step_cost`: yes while the next step is
    expected to end nearer the budget than this one (so runs whose steps
    cost differently still use the budget equally on average)."""
    return not budget or spent + 0.5 * step_cost < budget


def seed_everything(seed: int) -> None:
    r"""Seeds Python, NumPy and torch."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def validate(model: torch.nn.Module, val_set, k: int, batch_size: int,
             seed: int) -> Dict:
    r"""Source-validation figures of :obj:`model` (:func:`evaluate` with a
    seeded generator), leaving the global RNG state as it was so that
    validating does not change the rest of training."""
    rng = torch.get_rng_state()
    try:
        return evaluate(model, val_set, k=k, batch_size=batch_size,
                        seed=seed, progress=False)
    finally:
        torch.set_rng_state(rng)


def num_agents(scene: HeteroData) -> int:
    r"""The agents of a scene (or batch): nodes of every type."""
    return sum(scene[nt].num_nodes for nt in scene.node_types)


def shard_seed(seed: int, epoch: int, step: int, shard: int) -> int:
    r"""The seed of shard :obj:`shard` of step :obj:`step` (0-based) of
    epoch :obj:`epoch` of a run seeded :obj:`seed` (the same in every
    process)."""
    return int(np.random.SeedSequence([seed, epoch, step, shard])
               .generate_state(1, np.uint64)[0])


def sharded_backward(model: torch.nn.Module, scenes: Sequence[HeteroData],
                     shards: DataShards, key: Tuple[int, int, int],
                     device: torch.device) -> float:
    r"""Accumulates into :obj:`model`'s gradients those of this process's
    shards of :obj:`scenes` (see the module docstring): shard :obj:`s`
    holds scenes :obj:`s, s + S, ...`, runs under
    :func:`shard_seed` :obj:`(*key, s)` and its loss is weighted by its
    agents over the batch's. Gradients are then summed over the processes.

    Args:
        model (torch.nn.Module): A model with :obj:`loss(batch)`, a mean
            over agents.
        scenes (Sequence[HeteroData]): The step's batch, the same in every
            process.
        shards (DataShards): Which shards this process computes.
        key (Tuple[int, int, int]): Seed, epoch and step.
        device (torch.device): Where the model is.

    Returns:
        float: The loss of the batch (the agent-weighted mean of the
        shards' losses).
    """
    count = shards.num_shards
    total = sum(num_agents(scene) for scene in scenes)
    rng_devices = [device] if device.type == 'cuda' else []
    loss_sum = 0.0
    for s in shards.shards:
        part = list(scenes[s::count])
        if not part:
            continue
        batch = Batch.from_data_list(part).to(device)
        weight = num_agents(batch) / total
        with torch.random.fork_rng(devices=rng_devices):
            torch.manual_seed(shard_seed(*key, s))
            loss = model.loss(batch)
            check_finite_loss(loss, key[1])
            (loss * weight).backward()
        loss_sum += float(loss.detach()) * weight
    return shards.sum_gradients(model, loss_sum)


def check_finite_loss(loss: Tensor, epoch: int) -> None:
    r"""Raises :class:`FloatingPointError` if :obj:`loss` is not finite."""
    if not torch.isfinite(loss):
        raise FloatingPointError(
            f'non-finite training loss at epoch {epoch + 1}; '
            f'lower --lr or check the data')


def train(model: torch.nn.Module, train_set, val_set, config: TrainConfig,
          out_dir: str, extra: Optional[Dict] = None,
          device: Union[str, torch.device, None] = None,
          shards: Optional[DataShards] = None) -> Dict:
    r"""Trains :obj:`model` (in place), resuming from :obj:`out_dir`.

    Args:
        model (torch.nn.Module): A freshly built model (its initial weights
            are replaced by the checkpoint's when resuming).
        train_set: Source-domain training scenes.
        val_set: Source-domain validation scenes.
        config (TrainConfig): Options.
        out_dir (str): Where :obj:`last.pt`, :obj:`best.pt` and
            :obj:`history.json` go.
        extra (Dict, optional): JSON-able facts stored in the checkpoints
            (e.g. dataset, fold).
        device (str or torch.device, optional): Where to train
            (:func:`~metatra_pyg.device.resolve_device`: :obj:`"cpu"`,
            :obj:`"cuda"`, ...); the model is moved there. By default where
            the model is.
        shards (DataShards, optional): The data shards of this process
            (:class:`~metatra_pyg.engine.work_groups.DistributedShards` in
            a data-parallel run); by default all :obj:`config.data_shards`
            shards in this process.

    Returns:
        Dict: The history: per epoch the mean training loss, validation
        figures and seconds, plus the best epoch.
    """
    torch.set_num_threads(config.threads)
    device = optional_device(device, model)
    model.to(device)
    if shards is None:
        shards = DataShards(config.data_shards)
    elif shards.num_shards != config.data_shards:
        raise ValueError(f'{shards!r} for a config of data_shards='
                         f'{config.data_shards}')
    main = shards.is_main
    if main:
        os.makedirs(out_dir, exist_ok=True)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr,
                                 weight_decay=config.weight_decay)
    scheduler = lr_scheduler(optimizer, config)
    # The cosine schedule depends on the epoch count: only the budget of
    # such a run may grow.
    extendable = ('max_seconds', ) if config.lr_schedule == 'cosine' else (
        'epochs', 'max_seconds')
    run = ResumableRun(out_dir, model, optimizer, 'train_config',
                       stored_config(config, LATE_FIELDS), 'epoch', 'epoch',
                       extra, scheduler, is_main=main, share=shards.share,
                       extendable=extendable)
    log = TrainingLog('epoch', config.epochs, config.progress and main)
    start_epoch = run.resume()
    if start_epoch == 0:
        seed_everything(config.seed)
    shards.broadcast(model)
    spent, step_cost = spent_seconds(run.history['epochs'])
    sharded = config.data_shards > 1
    complete = log.complete(start_epoch, not within_budget(
        spent, step_cost, config.max_seconds), config.max_seconds)
    log.start(start_epoch, run.last_path, run.extended, complete)

    cut = None
    for epoch in range(start_epoch, config.epochs):
        if not within_budget(spent, step_cost, config.max_seconds):
            break
        start = time.perf_counter()
        model.train()
        loader = epoch_loader(train_set, config, epoch, collate=not sharded)
        total, count = 0.0, 0
        bar = log.steps(loader, len(loader),
                        f'epoch {epoch + 1}/{config.epochs}')
        clock = cpu_seconds()  # batch collation counts too
        for step, batch in enumerate(bar):
            if not within_budget(spent, step_cost, config.max_seconds):
                cut = (step, len(loader))
                break
            optimizer.zero_grad()
            if sharded:
                value = sharded_backward(model, batch, shards,
                                         (config.seed, epoch, step), device)
                graphs = len(batch)
            else:
                loss = model.loss(batch.to(device))
                check_finite_loss(loss, epoch)
                loss.backward()
                value, graphs = float(loss.detach()), batch.num_graphs
            if config.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(),
                                               config.grad_clip)
            optimizer.step()
            now = cpu_seconds()
            step_cost, clock = shards.total(now - clock), now
            spent += step_cost
            total += value * graphs
            count += graphs
        if scheduler is not None:
            scheduler.step()
        record = {'epoch': epoch + 1, 'train_loss': total / max(count, 1),
                  'train_cpu_seconds': spent, 'step_cpu_seconds': step_cost}
        last = epoch + 1 == config.epochs or not within_budget(
            spent, step_cost, config.max_seconds)
        val = None
        if (epoch + 1) % config.val_every == 0 or last:
            if main:
                val = validate(model, val_set, config.val_k,
                               max(config.batch_size, 128), config.seed)
            val = shards.share(val)
        record['seconds'] = time.perf_counter() - start
        run.record(epoch, record, val)
        log.record(record, run.history['best_epoch'] == epoch + 1
                   and val is not None)
    if complete is None:
        log.stopped(len(run.history['epochs']), config.max_seconds, cut)
    return run.finish()
