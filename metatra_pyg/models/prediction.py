r"""The output of a trajectory predictor: :obj:`K` sampled futures per agent
in absolute coordinates, grouped by node type."""
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.data.scene import absolute
from metatra_pyg.nn.cvae import LatentStats


def node_batch(data: HeteroData, node_type: str) -> Tensor:
    r"""The scene of every :obj:`node_type` agent of :obj:`data` (a batch
    of scenes or one scene), shape :obj:`[N]`."""
    store = data[node_type]
    if 'batch' in store:
        return store.batch
    return torch.zeros(store.num_nodes, dtype=torch.long,
                       device=data.origin.device)


@dataclass
class Prediction:
    r"""Sampled futures of the agents of a batch of scenes.

    Agents are ordered node type by node type, in the key order of
    :obj:`samples`, and within a node type as in the scene batch; the flat
    views (:meth:`flat`, :meth:`targets`) and :obj:`latent` use that order.

    Args:
        samples (Dict[str, Tensor]): Per node type, absolute positions of
            shape :obj:`[K, N_nt, T_pred, 2]`.
        batch (Dict[str, Tensor]): Per node type, the scene of every agent,
            shape :obj:`[N_nt]`.
        latent (LatentStats, optional): The CVAE statistics of all
            :obj:`N = sum N_nt` agents. (default: :obj:`None`)
    """
    samples: Dict[str, Tensor]
    batch: Dict[str, Tensor]
    latent: Optional[LatentStats] = None

    def __post_init__(self) -> None:
        if list(self.samples) != list(self.batch):
            raise ValueError(f'samples and batch must have the same node '
                             f'types (got {list(self.samples)} and '
                             f'{list(self.batch)})')
        shapes = set()
        for nt, value in self.samples.items():
            if value.dim() != 4 or value.size(-1) != 2:
                raise ValueError(f"samples of '{nt}' must have shape [K, N, "
                                 f"T_pred, 2] (got {list(value.shape)})")
            if self.batch[nt].shape != value.shape[1:2]:
                raise ValueError(f"batch of '{nt}' must have shape "
                                 f"[{value.size(1)}] (got "
                                 f"{list(self.batch[nt].shape)})")
            shapes.add((value.size(0), value.size(2)))
        if len(shapes) > 1:
            raise ValueError(f'node types disagree on (K, T_pred): '
                             f'{sorted(shapes)}')
        if self.latent is not None and (self.latent.num_agents !=
                                        self.num_agents):
            raise ValueError(f'latent statistics of {self.latent.num_agents}'
                             f' agents for {self.num_agents} predicted ones')

    @classmethod
    def from_relative(cls, rel: Dict[str, Tensor], data: HeteroData,
                      latent: Optional[LatentStats] = None) -> 'Prediction':
        r"""Builds a prediction from positions relative to the scene origins
        (the frame of :obj:`data[nt].y` and of the predictors' outputs).

        Args:
            rel (Dict[str, Tensor]): Per node type, shape
                :obj:`[K, N_nt, T_pred, 2]`.
            data (HeteroData): The predicted scene or batch of scenes; gives
                :obj:`origin` :obj:`[B, 2]` and the :obj:`batch` vectors.
            latent (LatentStats, optional): See the class.
        """
        batch = {nt: node_batch(data, nt) for nt in rel}
        for nt, value in rel.items():
            if value.dim() != 4 or value.size(1) != batch[nt].numel():
                raise ValueError(f"relative samples of '{nt}' must have "
                                 f'shape [K, {batch[nt].numel()}, T_pred, 2]'
                                 f' (got {list(value.shape)})')
        samples = {nt: absolute(value, data.origin, batch[nt])
                   for nt, value in rel.items()}
        return cls(samples, batch, latent)

    @property
    def node_types(self) -> Tuple[str, ...]:
        return tuple(self.samples)

    @property
    def num_samples(self) -> int:
        return next(iter(self.samples.values())).size(0)

    @property
    def num_agents(self) -> int:
        return sum(value.size(1) for value in self.samples.values())

    def __getitem__(self, node_type: str) -> Tensor:
        r"""The samples of one node type, shape :obj:`[K, N_nt, T_pred, 2]`.
        """
        if node_type not in self.samples:
            raise KeyError(f"no node type '{node_type}' in the prediction "
                           f'(has {list(self.samples)})')
        return self.samples[node_type]

    def select(self, *node_types: str) -> 'Prediction':
        r"""The prediction restricted to :obj:`node_types` (in that order),
        with the matching latent statistics."""
        missing = [nt for nt in node_types if nt not in self.samples]
        if not node_types or missing:
            raise ValueError(f'select needs node types out of '
                             f'{list(self.samples)} (got {list(node_types)})')
        latent = None
        if self.latent is not None:
            start, parts = 0, {}
            for nt, value in self.samples.items():
                parts[nt] = self.latent.narrow(start, value.size(1))
                start += value.size(1)
            latent = LatentStats.cat([parts[nt] for nt in node_types])
        return Prediction({nt: self.samples[nt] for nt in node_types},
                          {nt: self.batch[nt] for nt in node_types}, latent)

    def flat(self) -> Tuple[Tensor, Tensor]:
        r"""All agents' samples as one tensor, the input of the metrics.

        Returns:
            (Tensor, Tensor): Samples :obj:`[K, N, T_pred, 2]` and the scene
            of every agent :obj:`[N]`.
        """
        return (torch.cat(list(self.samples.values()), dim=1),
                torch.cat(list(self.batch.values())))

    def targets(self, data: HeteroData) -> Tensor:
        r"""The true futures of :obj:`data` (the scenes this prediction is
        for) in absolute coordinates and in the order of :meth:`flat`.

        Args:
            data (HeteroData): A scene or a batch of scenes with
                :obj:`y` per node type and :obj:`origin`.

        Returns:
            Tensor: Shape :obj:`[N, T_pred, 2]`.
        """
        parts = []
        for nt, value in self.samples.items():
            y = data[nt].y
            if y.shape != value.shape[1:]:
                raise ValueError(f"targets of '{nt}' have shape "
                                 f'{list(y.shape)}, samples '
                                 f'{list(value.shape)}')
            parts.append(absolute(y, data.origin, node_batch(data, nt)))
        return torch.cat(parts, dim=0)
