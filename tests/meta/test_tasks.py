from collections import Counter

import pytest
import torch

from metatra_pyg.datasets.eth_ucy import FOLDS, SCENE_DOMAIN
from metatra_pyg.meta.tasks import (DomainTaskSampler, resolve_domain_groups,
                                    task_seed)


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


def imbalanced(train_set):
    # Domains of 54, 20, 6 and 30 scenes.
    parts = train_set.domain_indices()
    keep = [idx[:n] for idx, n in zip(parts.values(), (54, 20, 6, 30))]
    return train_set[torch.cat(keep)]


def drawn_shares(sampler, steps, seed):
    # Empirical unseen-domain and per-task scene-domain frequencies.
    labels = sampler.dataset.domain_of_scene
    group = {label: g for g, idx in sampler.domain_indices.items()
             for label in {labels[i] for i in idx.tolist()}}
    generator = torch.Generator().manual_seed(seed)
    counts = {k: Counter() for k in ('unseen', 'meta_train', 'meta_test')}
    for step in range(steps):
        unseen, train_idx, test_idx = sampler.draw(step, generator)
        counts['unseen'][unseen] += 1
        for key, idx in (('meta_train', train_idx), ('meta_test', test_idx)):
            counts[key].update(group[labels[i]] for i in idx.tolist())
    counts['all'] = counts['meta_train'] + counts['meta_test']
    return {k: {d: c[d] / sum(c.values()) for d in sampler.domains}
            for k, c in counts.items()}


@pytest.mark.parametrize('mode', ['domain', 'proportional'])
def test_drawn_domain_frequencies_match_the_expectation(crowds, mode):
    data = imbalanced(crowds[0])
    sampler = DomainTaskSampler(data, batch_size=4, task_sampling=mode)
    sizes = {d: len(i) for d, i in sampler.domain_indices.items()}
    total = sum(sizes.values())
    expected = sampler.domain_shares()
    if mode == 'domain':  # the paper's rotation: every domain equally often
        assert sampler.unseen_probabilities == {d: 0.25 for d in sizes}
        assert expected['meta_test'] == pytest.approx(
            {d: 0.25 for d in sizes})
    else:  # the meta-test scenes follow the domains' sizes
        assert sampler.unseen_probabilities == pytest.approx(
            {d: n / total for d, n in sizes.items()})
        assert expected['meta_test'] == pytest.approx(
            {d: n / total for d, n in sizes.items()})
    for shares in expected.values():
        assert sum(shares.values()) == pytest.approx(1.0)

    steps = 4000
    empirical = drawn_shares(sampler, steps, seed=0)
    for key in ('meta_train', 'meta_test', 'all'):
        assert empirical[key] == pytest.approx(expected[key], abs=0.02), key
    assert empirical['unseen'] == pytest.approx(
        sampler.unseen_probabilities, abs=0.02)
    if mode == 'domain':
        assert empirical['unseen'] == {d: 0.25 for d in sizes}  # exact
    # The smallest domain: 25 % of the meta-test tasks under the rotation,
    # its 5.6 % share of the scenes with proportional tasks.
    small = min(sizes, key=sizes.get)
    assert empirical['meta_test'][small] == pytest.approx(
        0.25 if mode == 'domain' else 6 / 110, abs=0.02)
    # Seeded and reproducible; another seed draws other tasks.
    assert drawn_shares(sampler, 200, seed=1) == drawn_shares(sampler, 200,
                                                              seed=1)
    a, b = (sampler.draw(5, torch.Generator().manual_seed(s))
            for s in (1, 2))
    assert not torch.equal(a[1], b[1])


def test_sample_collates_the_drawn_scenes(crowds):
    data = imbalanced(crowds[0])
    for mode in ('domain', 'proportional'):
        sampler = DomainTaskSampler(data, 3, task_sampling=mode)
        unseen, train_idx, test_idx = sampler.draw(
            2, torch.Generator().manual_seed(4))
        task = sampler.sample(2, torch.Generator().manual_seed(4))
        assert task.unseen_domain == unseen
        for batch, idx in ((task.meta_train, train_idx),
                           (task.meta_test, test_idx)):
            assert batch.start_frame.tolist() == [
                data[i].start_frame for i in idx.tolist()]
    proportional = DomainTaskSampler(data, 3, task_sampling='proportional')
    with pytest.raises(ValueError, match='generator'):
        proportional.unseen_domain(0)
    with pytest.raises(ValueError, match='task_sampling'):
        DomainTaskSampler(data, 3, task_sampling='uniform')


def test_domain_groups_merge_labels_into_task_domains(crowds):
    train_set = crowds[0]
    plain = DomainTaskSampler(train_set, 4)
    for groups in (None, 'scene_labels', {}):  # today's domains, unchanged
        sampler = DomainTaskSampler(train_set, 4, domain_groups=groups)
        assert sampler.domains == plain.domains
        assert all(torch.equal(sampler.domain_indices[d], idx)
                   for d, idx in train_set.domain_indices().items())
    merged = DomainTaskSampler(train_set, 6,
                               domain_groups={'erratic': 'corridor'})
    assert merged.domains == ['corridor', 'dense_slow', 'sparse_fast']
    parts = train_set.domain_indices()
    assert sorted(merged.domain_indices['corridor'].tolist()) == sorted(
        parts['corridor'].tolist() + parts['erratic'].tolist())
    generator = torch.Generator().manual_seed(0)
    for step in range(6):
        task = merged.sample(step, generator)
        members = ({'corridor', 'erratic'} if task.unseen_domain ==
                   'corridor' else {task.unseen_domain})
        assert domains_of(task.meta_test) <= members
        assert not domains_of(task.meta_train) & members
    with pytest.raises(ValueError, match='at least two'):
        DomainTaskSampler(train_set, 4, domain_groups={
            d: 'all' for d in plain.domains})


def test_merged_preset_gives_the_source_scenes_of_each_eth_ucy_fold():
    labels = sorted(set(SCENE_DOMAIN.values()))
    assert {'zara3', 'uni_examples'} <= set(labels)  # labels of their own
    for fold in FOLDS:
        sources = [d for d in labels if d != fold]
        assert resolve_domain_groups(None, sources) == {d: d
                                                        for d in sources}
        assert resolve_domain_groups('scene_labels', sources) == \
            resolve_domain_groups(None, sources)
        mapping = resolve_domain_groups('merged', sources)
        groups = set(mapping.values())
        if fold == 'univ':  # univ is the target: uni_examples stays alone
            assert groups == {'eth', 'hotel', 'uni_examples', 'zara1',
                              'zara2'}
        else:  # the four source scenes of the five-fold protocol
            assert groups == set(FOLDS) - {fold}
            assert mapping['uni_examples'] == 'univ'
        assert mapping['zara3'] == ('zara1' if fold == 'zara2' else 'zara2')
    with pytest.raises(ValueError, match='preset'):
        resolve_domain_groups('scenes', labels)
    with pytest.raises(ValueError, match='candidate'):
        resolve_domain_groups({'zara3': []}, labels)
