r"""What MGTP needs of a model: :class:`MetaLearnable` (a loss and
samples) and, for MetaMix, :class:`LatentModel` (the latent hooks)."""
from typing import Any, Dict, Optional, Protocol, Tuple, runtime_checkable

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.nn.cvae import LatentStats


class MetaLearnable(Protocol):
    r"""What MGTP needs of a model (the predictor protocol of
    :mod:`metatra_pyg.analysis.evaluation` plus a loss).

    * :obj:`loss(batch)`: the scalar training loss of a scene batch. It must
      depend on the weights only through the module's registered parameters
      (MGTP evaluates it under substituted parameters with
      :func:`torch.func.functional_call`) and be twice differentiable for
      second-order MGTP (e.g. unrolled :class:`torch.nn.GRUCell` instead of
      cuDNN's fused RNN kernels, which have no double backward).
    * :obj:`sample(batch, k, generator)`: :obj:`{node_type: [K, N, T_pred,
      2]}` futures, for validation.
    * :obj:`config`: constructor arguments, for checkpoints.
    """
    config: Dict[str, Any]

    def loss(self, batch: HeteroData) -> Tensor:
        ...

    def sample(self, batch: HeteroData, k: int,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        ...


@runtime_checkable
class LatentModel(Protocol):
    r"""The optional latent hooks MetaMix uses (all are evaluated under
    substituted parameters, like :obj:`loss`).

    * :obj:`posterior(batch) -> (h, past, stats)`: past features, observed
      positions (any model-specific types) and the
      :class:`~metatra_pyg.nn.cvae.LatentStats` of the posterior, one sample
      per agent (:obj:`stats.z` of shape :obj:`[1, N, d]`).
    * :obj:`decode(h, z, past)`: decodes latents :obj:`z [K, N, d]`.
    * :obj:`cvae_objective(decoded, past, target, kl)`: the CVAE
      objective, averaged over the :obj:`K` decoded samples (so decoding
      :obj:`[Z^T, Z^mix]` compares both with the same targets).
    * :obj:`targets(batch)`: true futures :obj:`[N, T_pred, 2]` in the
      decoder's frame.
    """
    def posterior(self, batch: HeteroData) -> Tuple[Any, Any, LatentStats]:
        ...

    def decode(self, h: Any, z: Tensor, past: Any) -> Any:
        ...

    def cvae_objective(self, decoded: Any, past: Any, target: Tensor,
                       kl: Tensor) -> Tensor:
        ...

    def targets(self, batch: HeteroData) -> Tensor:
        ...
