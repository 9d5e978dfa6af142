r"""The :obj:`torchrun` entry point of MGTP with its parallel paths as
processes of :mod:`torch.distributed`
(:class:`~metatra_pyg.engine.work_groups.DistributedPaths`).

Each of :obj:`W` processes runs the paths :obj:`rank, rank + W, ...` of the
:obj:`C` paths of every outer step; their end points are summed with one
all-reduce and divided by :obj:`C`, so every process holds the same
:math:`\bar\theta_J` and takes the same outer step. Since every path runs
under its own seed (:mod:`metatra_pyg.meta.mgtp`), a :obj:`W`-process run
gives the parameters of the single-process run with the same seed (up to
the summation order of the all-reduce). Rank 0 validates and writes the
checkpoints; all ranks resume from :obj:`last.pt`.

Backends: gloo on CPU, NCCL on GPUs (one GPU per process,
:obj:`cuda:LOCAL_RANK`). Launch with :obj:`torchrun`, e.g. the paper's
:obj:`C = 4` paths on a 4-GPU machine::

    torchrun --standalone --nproc_per_node=4 -m metatra_pyg.apps.distributed \
        --dataset eth_ucy --root /data/eth_ucy --fold eth --out runs/mgtp-eth \
        --config mgtp.json

where :obj:`mgtp.json` is a run config of :mod:`metatra_pyg.apps.experiment`
(e.g. :obj:`{"model": {...}, "mgtp": {...MGTPConfig fields...}}`, and
:obj:`"backbone": "LSTMCVAE"` for the LSTM-CVAE backbone).
:obj:`--nproc_per_node` must not exceed :obj:`C`; with fewer processes each
runs several paths. On CPU the same command runs :obj:`W` gloo processes
(set :obj:`OMP_NUM_THREADS` so that :obj:`W` times it fits the cores).
"""
import argparse
from typing import List, Optional

import torch
import torch.distributed as dist

from metatra_pyg.apps.experiment import load_config, train_fold
from metatra_pyg.engine.work_groups import DistributedPaths
from metatra_pyg.meta.config import MGTPConfig
from metatra_pyg.process_group import init_distributed


def main(argv: Optional[List[str]] = None) -> None:
    r"""The :obj:`torchrun` entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog='python -m metatra_pyg.apps.distributed',
        description='MGTP with one process per group of parallel paths')
    parser.add_argument('--dataset', required=True)
    parser.add_argument('--root', required=True)
    parser.add_argument('--fold', required=True,
                        help='the held-out target domain')
    parser.add_argument('--out', required=True)
    parser.add_argument('--config', help='JSON run config (see '
                        'metatra_pyg.apps.experiment)')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    config = load_config(args.config)
    device = init_distributed()
    try:
        train_fold(args.dataset, args.root, args.fold, args.out, config,
                   method='mgtp', seed=args.seed,
                   threads=torch.get_num_threads(), device=str(device),
                   paths=DistributedPaths(config['mgtp'].get(
                       'paths', MGTPConfig.paths)))
    finally:
        dist.destroy_process_group()


if __name__ == '__main__':
    main()
