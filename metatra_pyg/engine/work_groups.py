r"""Work groups: the units of work of one step that a process runs (ERM's
data shards, MGTP's parallel paths), and how their results meet.

A :class:`WorkGroup` runs all :obj:`num_units` units in one process; a
:class:`DistributedWorkGroup` runs units :obj:`rank, rank + W, ...` of
:obj:`W` processes of an initialised process group
(:func:`metatra_pyg.process_group.init_distributed`). Each kind of work
is a pair: :class:`DataShards` and :class:`DistributedShards`,
:class:`PathGroup` and :class:`DistributedPaths`.
"""
from typing import Any, Dict, Optional

import torch
import torch.distributed as dist
from torch import Tensor

from metatra_pyg.process_group import (all_reduce_sum, all_reduce_total,
                                       broadcast_object, broadcast_parameters)


class WorkGroup:
    r"""All :obj:`num_units` units of work in this process.

    Args:
        num_units (int): The units of every step.
    """
    #: The name of the constructor argument, in errors.
    size_name = 'num_units'
    #: What the units are, in errors.
    unit_name = 'units'

    def __init__(self, num_units: int) -> None:
        if num_units < 1:
            raise ValueError(f'{self.size_name} must be >= 1 (got '
                             f'{num_units})')
        self.num_units = num_units

    @property
    def units(self) -> range:
        r"""The units this process runs."""
        return range(self.num_units)

    @property
    def is_main(self) -> bool:
        r"""Whether this process validates, writes checkpoints and shows
        progress."""
        return True

    def sum(self, tensors: Dict[str, Tensor]) -> Dict[str, Tensor]:
        r"""The sums of :obj:`tensors` over the processes."""
        return tensors

    def total(self, seconds: float) -> float:
        r"""The CPU seconds all processes spent, from this process's
        :obj:`seconds` (the same figure in every process, so that they all
        stop at the same step of a budget)."""
        return seconds

    def share(self, value: Any) -> Any:
        r"""The main process's :obj:`value` in every process."""
        return value

    def broadcast(self, model: torch.nn.Module) -> None:
        r"""Gives every process the main one's weights (nothing to do in a
        single process)."""

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}({self.num_units})'


class DistributedWorkGroup(WorkGroup):
    r"""This process's units in an initialised process group: units
    :obj:`rank, rank + W, ...` of :obj:`W` processes.

    Args:
        num_units (int): The units of every step (at least the world size).
        group (dist.ProcessGroup, optional): The group (the default one if
            :obj:`None`).

    Raises:
        RuntimeError: If :mod:`torch.distributed` is not initialised.
        ValueError: If there are more processes than units.
    """
    def __init__(self, num_units: int,
                 group: Optional[dist.ProcessGroup] = None) -> None:
        super().__init__(num_units)
        if not dist.is_initialized():
            raise RuntimeError('torch.distributed is not initialised; call '
                               'init_distributed() (or run under torchrun)')
        self.group = group
        self.rank = dist.get_rank(group)
        self.world_size = dist.get_world_size(group)
        if self.world_size > num_units:
            raise ValueError(f'{self.world_size} processes for {num_units} '
                             f'{self.unit_name}: every process needs at '
                             f'least one')

    @property
    def units(self) -> range:
        return range(self.rank, self.num_units, self.world_size)

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def sum(self, tensors: Dict[str, Tensor]) -> Dict[str, Tensor]:
        r"""All-reduces (sums) :obj:`tensors` in one flat buffer."""
        return all_reduce_sum(tensors, self.group)

    def total(self, seconds: float) -> float:
        r"""All-reduces (sums) the CPU seconds of the processes."""
        return all_reduce_total(seconds, self.group)

    def share(self, value: Any) -> Any:
        return broadcast_object(value, 0, self.group)

    def broadcast(self, model: torch.nn.Module) -> None:
        r"""Copies rank 0's weights to every process
        (:func:`~metatra_pyg.process_group.broadcast_parameters`)."""
        broadcast_parameters(model, group=self.group)

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.num_units}, '
                f'rank={self.rank}, world_size={self.world_size})')


class DataShards(WorkGroup):
    r"""The shards of every step's batch (:obj:`S`,
    :obj:`TrainConfig.data_shards`) that this process computes; in a single
    process all of them, their gradients summed by autograd.

    Args:
        num_shards (int): :obj:`S`.
    """
    size_name = 'num_shards'
    unit_name = 'data shards (train.data_shards)'

    def __init__(self, num_shards: int = 1) -> None:
        super().__init__(num_shards)

    @property
    def num_shards(self) -> int:
        return self.num_units

    @property
    def shards(self) -> range:
        r"""The shard indices this process computes."""
        return self.units

    def sum_gradients(self, model: torch.nn.Module, loss: float) -> float:
        r"""Sums the gradients of :obj:`model` and the weighted loss
        :obj:`loss` over the processes; returns the loss of the batch."""
        return loss


class DistributedShards(DistributedWorkGroup, DataShards):
    r"""The data shards of this process in an initialised process group.

    Args:
        num_shards (int): :obj:`S` (at least the world size).
        group (dist.ProcessGroup, optional): The group (the default one if
            :obj:`None`).
    """
    def sum_gradients(self, model: torch.nn.Module, loss: float) -> float:
        r"""All-reduces (sums) the gradients, which parameters have one and
        the loss in one flat buffer. A parameter without a gradient in
        every process keeps none (as in a single process)."""
        params = list(model.parameters())
        ref = params[0]
        parts = {f'g{i}': p.grad if p.grad is not None else
                 torch.zeros_like(p) for i, p in enumerate(params)}
        parts['has_grad'] = torch.tensor(
            [p.grad is not None for p in params], dtype=ref.dtype,
            device=ref.device)
        parts['loss'] = torch.tensor([loss], dtype=ref.dtype,
                                     device=ref.device)
        summed = self.sum(parts)
        for i, p in enumerate(params):
            p.grad = summed[f'g{i}'] if summed['has_grad'][i] > 0 else None
        return float(summed['loss'])


class PathGroup(WorkGroup):
    r"""The parallel paths of MGTP (:obj:`C`) that this process runs, and
    how their end points are averaged; in a single process all of them.

    Args:
        num_paths (int): :obj:`C`.
    """
    size_name = 'num_paths'
    unit_name = 'paths'

    def __init__(self, num_paths: int) -> None:
        super().__init__(num_paths)

    @property
    def num_paths(self) -> int:
        return self.num_units

    @property
    def paths(self) -> range:
        r"""The path indices this process runs."""
        return self.units

    def average(self, totals: Dict[str, Tensor]) -> Dict[str, Tensor]:
        r"""The sums of :obj:`totals` over the processes' paths (one flat
        buffer), divided by :obj:`C`."""
        return {n: t / self.num_paths for n, t in self.sum(totals).items()}


class DistributedPaths(DistributedWorkGroup, PathGroup):
    r"""The parallel paths of this process in an initialised process group
    (see :mod:`metatra_pyg.apps.distributed`).

    Args:
        num_paths (int): :obj:`C` (at least the world size).
        group (dist.ProcessGroup, optional): The group (the default one if
            :obj:`None`).
    """
