import os.path as osp

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from metatra_pyg.datasets import SyntheticCrowds
from metatra_pyg.meta.distributed import DistributedPaths
from metatra_pyg.meta.mgtp import MGTPConfig, MetaOptimizer, spt_step
from metatra_pyg.meta.tasks import DomainTaskSampler
from metatra_pyg.models.lstm_cvae import LSTMCVAE

# Serial Adam with an Adam outer step: both optimizer states must agree.
CONFIG = dict(paths=2, serial_steps=2, batch_size=4, threads=1,
              serial_optimizer='adam', outer_optimizer='adam',
              progress=False)
OUTER_STEPS = 2


def train_steps(train_set, paths=None):
    torch.manual_seed(0)
    model = LSTMCVAE(['pedestrian'], obs_len=4, pred_len=3,
                     hidden_channels=8, latent_dim=3)
    config = MGTPConfig(**CONFIG)
    sampler = DomainTaskSampler(train_set, config.batch_size)
    optimizer = MetaOptimizer(model, config)
    for step in range(OUTER_STEPS):
        spt_step(model, sampler, config, step, optimizer, paths)
    return model.state_dict()


def worker(rank, world_size, init_file, root, kwargs, out):
    torch.set_num_threads(1)
    dist.init_process_group('gloo', init_method=f'file://{init_file}',
                            rank=rank, world_size=world_size)
    try:
        paths = DistributedPaths(2)
        assert list(paths.paths) == [rank]
        weights = torch.nn.Linear(2, 2)
        torch.nn.init.constant_(weights.weight, float(rank))
        paths.broadcast(weights)  # rank 0's weights everywhere
        assert torch.equal(weights.weight, torch.zeros(2, 2))
        train_set = SyntheticCrowds.leave_one_domain_out('plaza', root,
                                                         **kwargs)[0]
        state = train_steps(train_set, paths)
        torch.save(state, osp.join(out, f'rank{rank}.pt'))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_processes_match_the_single_process_run(crowds, crowds_root,
                                                    crowds_kwargs, tmp_path):
    single = train_steps(crowds[0])
    mp.spawn(worker, args=(2, str(tmp_path / 'init'), crowds_root,
                           crowds_kwargs,
                           str(tmp_path)), nprocs=2, join=True)
    for rank in range(2):
        state = torch.load(tmp_path / f'rank{rank}.pt', weights_only=True)
        for name, value in single.items():
            assert torch.allclose(state[name], value, atol=1e-6), name


def test_distributed_paths_need_a_process_group():
    with pytest.raises(RuntimeError, match='not initialised'):
        DistributedPaths(2)
