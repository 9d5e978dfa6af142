r"""What the library's CVAE predictors share.

A :class:`LatentTrajectoryModel` puts the agents of all node types on one
axis (in :obj:`node_types` order), works in coordinates divided by
:obj:`scale`, and draws its :obj:`K` futures from the CVAE prior. Subclasses
implement :meth:`encode` (past features and observed positions),
:meth:`decode` (futures from latents) and :meth:`loss`; this gives them the
predictor protocol of :mod:`metatra_pyg.analysis.evaluation` (:meth:`sample`),
the absolute-coordinate :meth:`predict`, and the :meth:`targets` hook of the
meta-learner.
"""
from typing import Dict, List, Optional, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.models.prediction import Prediction
from metatra_pyg.nn.cvae import CVAE


class LatentTrajectoryModel(torch.nn.Module):
    r"""Base class of CVAE trajectory predictors over scene graphs.

    Subclasses set :obj:`node_types` (List[str]), :obj:`scale` (float) and
    :obj:`cvae` (:class:`~metatra_pyg.nn.CVAE`) in their constructor, and
    name in :attr:`training_only` the submodules that only the training
    loss reads (the posterior side of the CVAE), which an inference-only
    checkpoint leaves out
    (:func:`~metatra_pyg.engine.export.export_checkpoint`).
    """
    node_types: List[str]
    scale: float
    cvae: CVAE
    #: Submodules (dotted names) that :meth:`sample` never runs.
    training_only: Tuple[str, ...] = ('cvae.posterior', )

    @classmethod
    def from_pretrained(cls, name_or_path: str) -> 'LatentTrajectoryModel':
        r"""A pretrained model by name (e.g. :obj:`"eth_ucy/eth"`; see
        :mod:`metatra_pyg.apps.pretrained`) or a checkpoint file, with its
        weights, in eval mode (:func:`metatra_pyg.apps.predict.load_model`,
        reached through the package root's lazy exports, so this layer does
        not import the layers above it).

        Raises:
            ValueError: If the checkpoint holds another class than
                :obj:`cls`, besides the errors of
                :func:`~metatra_pyg.apps.predict.load_model`.
        """
        import metatra_pyg
        model = metatra_pyg.load_model(name_or_path)
        if not isinstance(model, cls):
            raise ValueError(f'{name_or_path}: holds a {type(model).__name__}'
                             f', not a {cls.__name__}')
        return model

    def check_node_types(self, batch: HeteroData) -> None:
        r"""Raises :class:`ValueError` if :obj:`batch` lacks a node type of
        the model."""
        missing = set(self.node_types) - set(batch.node_types)
        if missing:
            raise ValueError(f'the batch lacks node types {sorted(missing)} '
                             f'of the model')

    def agents(self, batch: HeteroData, key: str) -> Tensor:
        r"""The attribute :obj:`key` of every node type, concatenated along
        the agent axis in :obj:`node_types` order."""
        self.check_node_types(batch)
        return torch.cat([batch[nt][key] for nt in self.node_types])

    def targets(self, batch: HeteroData) -> Tensor:
        r"""True futures :obj:`[N, T_pred, 2]` (scaled)."""
        return self.agents(batch, 'y') / self.scale

    def encode(self, batch: HeteroData) -> Tuple[Tensor, Tensor]:
        r"""Past features :obj:`[N, H]` and observed positions
        :obj:`[N, T_obs, 2]` (scaled)."""
        raise NotImplementedError

    def decoded_future(self, h: Tensor, z: Tensor, past: Tensor) -> Tensor:
        r"""Futures :obj:`[K, N, T_pred, 2]` (scaled) of latents
        :obj:`z [K, N, d]`."""
        raise NotImplementedError

    def sample(self, batch: HeteroData, k: int = 20,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        r"""K futures per agent from the prior, :obj:`{nt: [K, N, T_pred,
        2]}` relative to the scene origin."""
        h, past = self.encode(batch)
        stats = self.cvae(h, num_samples=k, generator=generator)
        future = self.decoded_future(h, stats.z, past) * self.scale
        return self.per_type(batch, future)

    def per_type(self, batch: HeteroData, future: Tensor) -> Dict[str, Tensor]:
        r"""Futures :obj:`[K, N, T_pred, 2]` of all agents split by node
        type, :obj:`{nt: [K, N_nt, T_pred, 2]}`."""
        sizes = [batch[nt].x.size(0) for nt in self.node_types]
        return dict(zip(self.node_types, future.split(sizes, dim=1)))

    @torch.no_grad()
    def predict(self, batch: HeteroData, k: int = 20,
                generator: Optional[torch.Generator] = None) -> Prediction:
        r"""K futures per agent in absolute coordinates."""
        return Prediction.from_relative(self.sample(batch, k, generator),
                                        batch)
