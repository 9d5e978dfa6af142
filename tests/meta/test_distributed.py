import pytest
import torch
from gloo import run_gloo

from metatra_pyg.datasets import SyntheticCrowds
from metatra_pyg.engine.work_groups import DistributedPaths
from metatra_pyg.meta import MGTPConfig, MetaOptimizer, spt_step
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


def worker(rank, root, kwargs):
    paths = DistributedPaths(2)
    assert list(paths.paths) == [rank]
    weights = torch.nn.Linear(2, 2)
    torch.nn.init.constant_(weights.weight, float(rank))
    paths.broadcast(weights)  # rank 0's weights everywhere
    assert torch.equal(weights.weight, torch.zeros(2, 2))
    train_set = SyntheticCrowds.leave_one_domain_out('plaza', root,
                                                     **kwargs)[0]
    return train_steps(train_set, paths)


@pytest.mark.slow
def test_two_processes_match_the_single_process_run(crowds, crowds_root,
                                                    crowds_kwargs, tmp_path):
    single = train_steps(crowds[0])
    states = run_gloo(worker, 2, tmp_path, crowds_root, crowds_kwargs)
    for state in states:
        for name, value in single.items():
            assert torch.allclose(state[name], value, atol=1e-6), name


def test_distributed_paths_need_a_process_group():
    with pytest.raises(RuntimeError, match='not initialised'):
        DistributedPaths(2)
