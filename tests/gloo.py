r"""Runs a function in several gloo processes, for the tests of the
multi-process paths: MGTP's parallel paths (tests/meta/test_distributed.py)
and data-parallel ERM (tests/test_train.py)."""
import os.path as osp
from typing import Any, Callable, List

import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _process(rank: int, world_size: int, folder: str, target: Callable,
             args: tuple) -> None:
    torch.set_num_threads(1)
    dist.init_process_group('gloo', init_method=f'file://{folder}/init',
                            rank=rank, world_size=world_size)
    try:
        result = target(rank, *args)
        torch.save(result, osp.join(folder, f'rank{rank}.pt'))
    finally:
        dist.destroy_process_group()


def run_gloo(target: Callable, world_size: int, folder, *args) -> List[Any]:
    r"""Runs :obj:`target(rank, *args)` in :obj:`world_size` processes of
    one gloo group (initialised through a file in :obj:`folder`) and
    returns what each returned (tensors and plain data, saved with
    :func:`torch.save`). :obj:`target` must be a module-level function."""
    folder = str(folder)
    mp.spawn(_process, args=(world_size, folder, target, args),
             nprocs=world_size, join=True)
    return [torch.load(osp.join(folder, f'rank{rank}.pt'), weights_only=True)
            for rank in range(world_size)]
