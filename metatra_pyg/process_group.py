r"""The :mod:`torch.distributed` plumbing shared by the multi-process runs
(the work groups of :mod:`metatra_pyg.engine.work_groups`: data-parallel
ERM's shards and MGTP's parallel paths): the process group of a :obj:`torchrun`
launch, and the collective operations they use.

Backends: gloo on the CPU, NCCL on GPUs (one GPU per process,
:obj:`cuda:LOCAL_RANK`).
"""
import os
from typing import Any, Dict, Optional, Union

import torch
import torch.distributed as dist
from torch import Tensor

from metatra_pyg.device import resolve_device


def launched_by_torchrun() -> bool:
    r"""Whether this process is one of several that :obj:`torchrun` started
    (:obj:`WORLD_SIZE` > 1 in the environment)."""
    return int(os.environ.get('WORLD_SIZE', '1')) > 1


def init_distributed(backend: Optional[str] = None,
                     device: Union[str, torch.device, None] = None
                     ) -> torch.device:
    r"""Initialises the default process group from the :obj:`torchrun`
    environment (:obj:`RANK`, :obj:`WORLD_SIZE`, :obj:`MASTER_ADDR`, ...)
    and returns this process's device.

    Args:
        backend (str, optional): :obj:`"gloo"` or :obj:`"nccl"`; by default
            NCCL on a CUDA device, gloo on the CPU.
        device (str or torch.device, optional): :obj:`"cpu"`,
            :obj:`"cuda"` (this process's GPU, :obj:`cuda:LOCAL_RANK`) or
            :obj:`"auto"`; by default a GPU when CUDA is available (as
            :obj:`"auto"`).
    """
    kind = resolve_device('auto' if device is None else device).type
    if backend is None:
        backend = 'nccl' if kind == 'cuda' else 'gloo'
    if kind == 'cuda':
        where = torch.device('cuda', int(os.environ.get('LOCAL_RANK', 0)))
        torch.cuda.set_device(where)
    else:
        where = torch.device('cpu')
    dist.init_process_group(backend)
    return where


def broadcast_parameters(model: torch.nn.Module, src: int = 0,
                         group: Optional[dist.ProcessGroup] = None) -> None:
    r"""Copies rank :obj:`src`'s weights (and buffers) to every process."""
    for tensor in model.state_dict().values():
        dist.broadcast(tensor, src, group=group)


def all_reduce_sum(tensors: Dict[str, Tensor],
                   group: Optional[dist.ProcessGroup] = None
                   ) -> Dict[str, Tensor]:
    r"""The sums over the processes of :obj:`tensors` (of one dtype and
    device), with one all-reduce of a flat buffer."""
    names = list(tensors)
    values = [tensors[n] for n in names]
    flat = torch.cat([v.reshape(-1) for v in values])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM, group=group)
    parts = flat.split([v.numel() for v in values])
    return {n: p.view_as(v) for n, p, v in zip(names, parts, values)}


def all_reduce_total(value: float,
                     group: Optional[dist.ProcessGroup] = None) -> float:
    r"""The sum of :obj:`value` over the processes (in float64)."""
    tensor = torch.tensor([value], dtype=torch.float64)
    if dist.get_backend(group) == 'nccl':
        tensor = tensor.cuda()
    dist.all_reduce(tensor, op=dist.ReduceOp.SUM, group=group)
    return float(tensor)


def broadcast_object(value: Any, src: int = 0,
                     group: Optional[dist.ProcessGroup] = None) -> Any:
    r"""Rank :obj:`src`'s :obj:`value` (any picklable object, e.g. a
    checkpoint dict) in every process."""
    box = [value]
    dist.broadcast_object_list(box, src, group=group)
    return box[0]
