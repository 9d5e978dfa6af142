r"""What MGTP needs of a model: :class:`MetaLearnable` (a loss and
samples) and, for MetaMix, :class:`LatentModel` (the latent hooks, mixed in
the latent space) or :class:`FeatureMixModel` (the feature hooks, mixed in
the decoder's input features); :func:`metamix_space` says which a model
uses."""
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


@runtime_checkable
class FeatureMixModel(Protocol):
    r"""The optional feature hooks of MetaMix for a decoder without a
    latent space (:mod:`metatra_pyg.meta.feature_mix`; evaluated under
    substituted parameters, like :obj:`loss`).

    * :obj:`encode(batch) -> (h, past)`: the per-agent features
      :obj:`[N, D]` the decoder reads and the observed positions, a tensor
      with a leading agent axis (e.g. :obj:`[N, T_obs, 2]`).
    * :obj:`feature_objective(h, past, target)`: the decoder's objective,
      a mean over the agents of per-agent terms (so the objective of
      :obj:`[h^T; h^mix]` with replicated :obj:`past` and :obj:`target` is
      the mean of the two halves), with
      :obj:`feature_objective(*encode(batch), targets(batch))` equal to
      :obj:`loss(batch)`.
    * :obj:`targets(batch)`: true futures :obj:`[N, T_pred, 2]` in the
      decoder's frame.
    """
    def encode(self, batch: HeteroData) -> Tuple[Tensor, Tensor]:
        ...

    def feature_objective(self, h: Tensor, past: Tensor,
                          target: Tensor) -> Tensor:
        ...

    def targets(self, batch: HeteroData) -> Tensor:
        ...


#: The hooks of each space MetaMix can mix in.
METAMIX_HOOKS = {'latent': LatentModel, 'features': FeatureMixModel}

_UNDECLARED = object()


def metamix_space(model: Any) -> Optional[str]:
    r"""Where MetaMix mixes for :obj:`model`: :obj:`"latent"`
    (:class:`LatentModel`, :mod:`metatra_pyg.meta.metamix`),
    :obj:`"features"` (:class:`FeatureMixModel`,
    :mod:`metatra_pyg.meta.feature_mix`) or :obj:`None` (no MetaMix).

    A model whose usable hooks depend on its configuration (MetaTra's
    decoder) says which with an attribute :obj:`metamix_space` (a space or
    :obj:`None`); otherwise the hooks it has decide, the latent ones first.
    A space is only given if the model has its hooks.
    """
    declared = getattr(model, 'metamix_space', _UNDECLARED)
    spaces = list(METAMIX_HOOKS) if declared is _UNDECLARED else [declared]
    return next((space for space in spaces if space in METAMIX_HOOKS and
                 isinstance(model, METAMIX_HOOKS[space])), None)


def require_metamix_space(model: Any) -> str:
    r""":func:`metamix_space` of :obj:`model`; raises :class:`TypeError`
    for a model that supports no MetaMix."""
    space = metamix_space(model)
    if space is None:
        declared = getattr(model, 'metamix_space', _UNDECLARED)
        what = type(model).__name__ if declared is _UNDECLARED else \
            f'{model!r} (metamix_space={declared!r})'
        raise TypeError(f'{what} lacks the latent hooks of LatentModel and '
                        f'the feature hooks of FeatureMixModel that MetaMix '
                        f'needs; set metamix="off"')
    return space
