import pytest
import torch

from metatra_pyg.meta.tasks import DomainTaskSampler, task_seed


def domains_of(batch):
    return set(batch.domain)


def test_tasks_split_seen_and_unseen_domains_and_rotate(crowds):
    train_set, _, test_set = crowds
    sampler = DomainTaskSampler(train_set, batch_size=6)
    assert len(sampler.domains) == 4
    assert test_set.domains[0] not in sampler.domains
    generator = torch.Generator().manual_seed(0)
    unseen = []
    for step in range(8):
        task = sampler.sample(step, generator)
        unseen.append(task.unseen_domain)
        assert domains_of(task.meta_test) == {task.unseen_domain}
        assert task.unseen_domain not in domains_of(task.meta_train)
        assert task.meta_train.num_graphs == 6
        assert task.meta_test.num_graphs == 6
    assert unseen == 2 * sampler.domains  # every domain in turn


def test_tasks_are_deterministic_under_a_seed(crowds):
    sampler = DomainTaskSampler(crowds[0], batch_size=4)

    def starts(seed):
        task = sampler.sample(3, torch.Generator().manual_seed(seed))
        return (task.meta_train.start_frame.tolist(),
                task.meta_test.start_frame.tolist())

    assert starts(7) == starts(7)
    assert starts(7) != starts(8)


def test_small_domains_give_all_their_scenes(crowds):
    sampler = DomainTaskSampler(crowds[0], batch_size=10_000)
    task = sampler.sample(0, torch.Generator().manual_seed(0))
    sizes = {d: len(i) for d, i in sampler.domain_indices.items()}
    assert task.meta_test.num_graphs == sizes[task.unseen_domain]
    assert task.meta_train.num_graphs == sum(sizes.values()) - \
        sizes[task.unseen_domain]


def test_a_single_domain_is_rejected(crowds):
    with pytest.raises(ValueError, match='at least two'):
        DomainTaskSampler(crowds[2], batch_size=4)
    with pytest.raises(ValueError, match='batch_size'):
        DomainTaskSampler(crowds[0], batch_size=0)


def test_task_seeds_differ_per_step_and_path():
    seeds = {task_seed(0, step, path) for step in range(50)
             for path in range(4)}
    assert len(seeds) == 200
    assert task_seed(1, 0, 0) != task_seed(0, 0, 0)
    assert all(0 <= s < 2**63 for s in seeds)
