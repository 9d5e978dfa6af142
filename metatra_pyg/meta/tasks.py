r"""Meta-train and meta-test tasks drawn from the source domains.

MGTP (Sec. 3.3 of the paper) simulates the shift to an unseen domain inside
the source data: at every serial step one source domain plays the unseen
one. The *meta-train* task is a minibatch of :obj:`B` scenes from the other
source domains (pooled), the *meta-test* task a minibatch of :obj:`B` scenes
from the unseen one. The unseen role rotates over the source domains with
the global serial step index, so every domain plays it equally often.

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
from typing import Dict, List, NamedTuple

import torch
from torch import Tensor
from torch_geometric.data import Batch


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
    """
    def __init__(self, dataset, batch_size: int) -> None:
        if batch_size < 1:
            raise ValueError(f'batch_size must be >= 1 (got {batch_size})')
        self.dataset = dataset
        self.batch_size = batch_size
        self.domain_indices: Dict[str, Tensor] = dataset.domain_indices()
        if len(self.domain_indices) < 2:
            raise ValueError(
                f'{dataset!r} has the source domains '
                f'{list(self.domain_indices)}; meta-train and meta-test '
                f'tasks need at least two')

    @property
    def domains(self) -> List[str]:
        r"""The source domains, in the order the unseen role rotates."""
        return list(self.domain_indices)

    def unseen_domain(self, serial_step: int) -> str:
        r"""The domain playing the unseen one at a global serial step."""
        return self.domains[serial_step % len(self.domains)]

    def sample(self, serial_step: int,
               generator: torch.Generator) -> MetaTask:
        r"""The tasks of global serial step :obj:`serial_step`.

        Args:
            serial_step (int): Index of the serial step over the whole run;
                it picks the unseen domain.
            generator (torch.Generator): Source of the scene choice.

        Returns:
            MetaTask: Two minibatches of at most :obj:`batch_size` scenes.
        """
        unseen = self.unseen_domain(serial_step)
        seen = torch.cat([idx for domain, idx in self.domain_indices.items()
                          if domain != unseen])
        return MetaTask(self._minibatch(seen, generator),
                        self._minibatch(self.domain_indices[unseen],
                                        generator), unseen)

    def _minibatch(self, pool: Tensor, generator: torch.Generator) -> Batch:
        order = torch.randperm(pool.numel(), generator=generator)
        picked = pool[order[:self.batch_size]].tolist()
        return Batch.from_data_list([self.dataset[i] for i in picked])

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}(domains={self.domains}, '
                f'batch_size={self.batch_size})')
