r"""Meta-train and meta-test tasks drawn from the source domains.

MGTP (Sec. 3.3 of the paper) simulates the shift to an unseen domain inside
the source data: at every serial step one source domain plays the unseen
one. The *meta-train* task is a minibatch of :obj:`B` scenes from the other
source domains (pooled), the *meta-test* task a minibatch of :obj:`B` scenes
from the unseen one.

**Which domain is unseen** (:obj:`task_sampling`). :obj:`"domain"` (the
default, the paper's): the unseen role rotates over the source domains with
the global serial step index, so every domain plays it equally often, and a
small domain's scenes are drawn far more often than under ERM.
:obj:`"proportional"`: at every serial step the unseen domain is drawn at
random (from the path's generator) with probability :math:`n_d / N`, the
domain's share of the source scenes, so the meta-test scenes follow the
domains' sizes as ERM's batches do; the meta-train scenes are drawn from the
pooled other domains as before. :meth:`DomainTaskSampler.domain_shares`
gives the expected share of every domain among the drawn scenes in either
mode (with :obj:`"proportional"` the meta-test shares are exactly
:math:`n_d / N`; the meta-train shares
:math:`n_d \sum_{u \ne d} p_u / (N - n_u)` are slightly above it for small
domains).

**What a domain is** (:obj:`domain_groups`): every scene label by default,
or groups of labels (e.g. the preset :obj:`"merged"` of ETH-UCY's five-fold
source scenes); see :mod:`metatra_pyg.data.domains`, which ERM's
:obj:`"domain_balanced"` sampling shares. The grouping only changes which
scenes form a task; the scenes keep their labels.

Only the source-train dataset of a leave-one-domain-out split is ever
given to :class:`DomainTaskSampler`; the held-out target domain is not
part of it and never reaches training.

Randomness: which scenes a task holds comes from the
:class:`torch.Generator` passed to :meth:`DomainTaskSampler.sample`;
:func:`task_seed` derives the seed of every parallel path of every outer
step from the run seed, so paths can run in any order, or in separate
processes, and draw the same tasks.
"""
import hashlib
from typing import Dict, List, NamedTuple, Optional, Tuple

import torch
from torch import Tensor
from torch_geometric.data import Batch

# The domain groups are shared with ERM's domain-balanced sampling; they are
# re-exported here, where they were defined first.
from metatra_pyg.data.domains import (DOMAIN_GROUP_PRESETS,  # noqa: F401
                                      DomainGroups, check_domain_groups,
                                      group_domain_indices,
                                      resolve_domain_groups)


class MetaTask(NamedTuple):
    r"""One serial step's pair of tasks.

    Args:
        meta_train (Batch): Scenes of the seen source domains.
        meta_test (Batch): Scenes of :obj:`unseen_domain`.
        unseen_domain (str): The source domain playing the unseen one.
    """
    meta_train: Batch
    meta_test: Batch
    unseen_domain: str


#: How the unseen domain of a serial step is chosen (see the module
#: docstring).
TASK_SAMPLING = ('domain', 'proportional')


def task_seed(seed: int, outer_step: int, path: int) -> int:
    r"""The seed of parallel path :obj:`path` at outer step
    :obj:`outer_step` of a run seeded with :obj:`seed` (a 63-bit hash, so
    nearby arguments give unrelated streams)."""
    digest = hashlib.sha256(f'{seed}/{outer_step}/{path}'.encode()).digest()
    return int.from_bytes(digest[:8], 'little') >> 1


class DomainTaskSampler:
    r"""Draws :class:`MetaTask` pairs from a multi-domain dataset.

    Args:
        dataset: The source-train scenes (a
            :class:`~metatra_pyg.datasets.TrajectoryDataset`; its
            :meth:`domain_indices` groups them by domain). Its
            :obj:`transform`, if any, is applied to every drawn scene.
        batch_size (int): Scenes :obj:`B` per task (a domain with fewer
            scenes gives all of them).
        task_sampling (str, optional): :obj:`"domain"` (the unseen role
            rotates over the domains) or :obj:`"proportional"` (the unseen
            domain is drawn with probability proportional to its size); see
            the module docstring. (default: :obj:`"domain"`)
        domain_groups (optional): What a domain is (see
            :func:`resolve_domain_groups`). (default: :obj:`None`, the scene
            labels)
    """
    def __init__(self, dataset, batch_size: int,
                 task_sampling: str = 'domain',
                 domain_groups: DomainGroups = None) -> None:
        if batch_size < 1:
            raise ValueError(f'batch_size must be >= 1 (got {batch_size})')
        if task_sampling not in TASK_SAMPLING:
            raise ValueError(f'unknown task_sampling {task_sampling!r}; '
                             f'expected one of {TASK_SAMPLING}')
        self.dataset = dataset
        self.batch_size = batch_size
        self.task_sampling = task_sampling
        self.domain_indices: Dict[str, Tensor] = group_domain_indices(
            dataset.domain_indices(), domain_groups)
        if len(self.domain_indices) < 2:
            raise ValueError(
                f'{dataset!r} has the source domains '
                f'{list(self.domain_indices)}; meta-train and meta-test '
                f'tasks need at least two')
        sizes = torch.tensor([float(len(i)) for i in
                              self.domain_indices.values()],
                             dtype=torch.float64)
        self._weights = sizes / sizes.sum()

    @property
    def domains(self) -> List[str]:
        r"""The source domains, in the order the unseen role rotates."""
        return list(self.domain_indices)

    @property
    def unseen_probabilities(self) -> Dict[str, float]:
        r"""Every domain's chance to be the unseen one at a serial step
        (with :obj:`"domain"`: on average over a rotation)."""
        if self.task_sampling == 'domain':
            return {d: 1.0 / len(self.domains) for d in self.domains}
        return dict(zip(self.domains, self._weights.tolist()))

    def unseen_domain(self, serial_step: int,
                      generator: Optional[torch.Generator] = None) -> str:
        r"""The domain playing the unseen one at a global serial step
        (with :obj:`"proportional"` a draw from :obj:`generator`)."""
        if self.task_sampling == 'domain':
            return self.domains[serial_step % len(self.domains)]
        if generator is None:
            raise ValueError('task_sampling="proportional" draws the unseen '
                             'domain: pass a generator')
        pick = torch.multinomial(self._weights, 1, generator=generator)
        return self.domains[int(pick)]

    def draw(self, serial_step: int, generator: torch.Generator
             ) -> Tuple[str, Tensor, Tensor]:
        r"""The unseen domain and the scene indices of the meta-train and
        meta-test tasks of global serial step :obj:`serial_step` (what
        :meth:`sample` collates)."""
        unseen = self.unseen_domain(serial_step, generator)
        seen = torch.cat([idx for domain, idx in self.domain_indices.items()
                          if domain != unseen])
        return (unseen, self._pick(seen, generator),
                self._pick(self.domain_indices[unseen], generator))

    def sample(self, serial_step: int,
               generator: torch.Generator) -> MetaTask:
        r"""The tasks of global serial step :obj:`serial_step`.

        Args:
            serial_step (int): Index of the serial step over the whole run;
                it picks the unseen domain (with :obj:`"domain"`).
            generator (torch.Generator): Source of the scene choice (and,
                with :obj:`"proportional"`, of the unseen domain).

        Returns:
            MetaTask: Two minibatches of at most :obj:`batch_size` scenes.
        """
        unseen, train_idx, test_idx = self.draw(serial_step, generator)
        return MetaTask(self._collate(train_idx), self._collate(test_idx),
                        unseen)

    def domain_shares(self) -> Dict[str, Dict[str, float]]:
        r"""The expected share of every domain among the drawn scenes.

        With :obj:`u` the unseen domain (probabilities
        :attr:`unseen_probabilities`), a serial step draws
        :math:`\min(B, n_u)` scenes of :obj:`u` and :math:`\min(B, N -
        n_u)` scenes of the other domains, each of these scenes of domain
        :obj:`d` with probability :math:`n_d / (N - n_u)`.

        Returns:
            Dict[str, Dict[str, float]]: :obj:`"meta_train"`,
            :obj:`"meta_test"` and :obj:`"all"` (both tasks together), each
            mapping domain -> share (summing to 1).
        """
        sizes = {d: len(i) for d, i in self.domain_indices.items()}
        total, b = sum(sizes.values()), self.batch_size
        counts = {'meta_train': dict.fromkeys(sizes, 0.0),
                  'meta_test': dict.fromkeys(sizes, 0.0)}
        for u, p in self.unseen_probabilities.items():
            counts['meta_test'][u] += p * min(b, sizes[u])
            rest = total - sizes[u]
            for d, n in sizes.items():
                if d != u:
                    counts['meta_train'][d] += p * min(b, rest) * n / rest
        counts['all'] = {d: counts['meta_train'][d] + counts['meta_test'][d]
                         for d in sizes}
        return {k: {d: c / sum(v.values()) for d, c in v.items()}
                for k, v in counts.items()}

    def _pick(self, pool: Tensor, generator: torch.Generator) -> Tensor:
        order = torch.randperm(pool.numel(), generator=generator)
        return pool[order[:self.batch_size]]

    def _collate(self, picked: Tensor) -> Batch:
        return Batch.from_data_list([self.dataset[i]
                                     for i in picked.tolist()])

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(domains={self.domains}, '
                f'batch_size={self.batch_size}, '
                f'task_sampling={self.task_sampling!r})')
