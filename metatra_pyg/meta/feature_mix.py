r"""MetaMix for a decoder without a latent space: the meta-test agent features
diversified with meta-train statistics.

Sec. 3.3 of the paper ("Domain Feature Augmentation") mixes the CVAE's
latents (:mod:`metatra_pyg.meta.metamix`). A decoder without a latent space
(MetaTra's mode decoder) has nothing to mix there, so for it MetaMix mixes
the per-agent features :math:`h` the decoder reads (the hooks of
:class:`~metatra_pyg.meta.protocols.FeatureMixModel`); **this is a deviation
from the paper**, which describes the mix on the latents only. In the
meta-test phase of a serial step,

1. the meta-train features :math:`h^S` :obj:`[N_S, D]` (at :math:`\theta`,
   without gradients) are pooled into one diagonal Gaussian
   :math:`\mathcal{N}(\mu^S, \sigma^{S\,2})`, the per-dimension mean and
   variance over the agents (:func:`pooled_features`; there is no
   posterior variance to add, unlike :func:`~metatra_pyg.meta.metamix.
   pooled_posterior`),
2. the meta-test features :math:`h^T` :obj:`[N_T, D]` (at :math:`\theta'`,
   with gradients) are mixed by the rule of the latents
   (:func:`~metatra_pyg.meta.metamix.mix_latents`: one :math:`\rho \sim
   Beta(1, 1)` per batch, one :math:`h^{add} \sim \mathcal{N}(\mu^S,
   \sigma^{S\,2})` per agent, :math:`h^{mix} = h^T + (1 - \rho) h^{add}`
   in mode :obj:`"paper"`, :math:`\rho h^T + (1 - \rho) h^{add}` in mode
   :obj:`"convex"`),
3. the meta-test loss is the mean of the decoder's objective on
   :math:`h^T` and on :math:`h^{mix}` with the same targets
   (:func:`feature_metamix_loss`; both halves in one decoder call).

The pooled statistics are treated as data (detached). The feature objective
is the model's whole loss (:obj:`feature_objective(*encode(batch),
targets(batch))` is :obj:`loss(batch)`), so with a mix that adds nothing the
meta-test loss is the model's :obj:`loss` and comparing MetaMix on and off
compares the mixing alone (there is no variety term to keep or drop).
"""
from typing import Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.meta.metamix import mix_latents


def pooled_features(h: Tensor) -> Tuple[Tensor, Tensor]:
    r"""One diagonal Gaussian for the features of all agents of a batch:
    the per-dimension mean :math:`\mu^S` and variance :math:`\sigma^{S\,2}`
    over the agents (the population variance, zero for one agent; floored at
    the smallest positive float so that its log is finite).

    Args:
        h (Tensor): Agent features, shape :obj:`[N, D]`, :obj:`N >= 1`.

    Returns:
        Tuple[Tensor, Tensor]: :math:`\mu^S` and :math:`\log\sigma^{S\,2}`,
        each of shape :obj:`[D]`, detached.
    """
    if h.dim() != 2:
        raise ValueError(f'h must have shape [N, D] (got {list(h.shape)})')
    if h.size(0) == 0:
        raise ValueError('cannot pool the features of zero agents')
    var, mean = torch.var_mean(h.detach(), dim=0, correction=0)
    return mean, var.clamp_min(torch.finfo(h.dtype).tiny).log()


def mix_features(h: Tensor, source_mu: Tensor, source_logvar: Tensor,
                 mode: str = 'paper') -> Tensor:
    r""":math:`h^{mix}` of agent features :obj:`h [N, D]` (the rule of
    :func:`~metatra_pyg.meta.metamix.mix_latents`, draws from the global
    generator), shape :obj:`[N, D]`."""
    if h.dim() != 2:
        raise ValueError(f'h must have shape [N, D] (got {list(h.shape)})')
    return mix_latents(h.unsqueeze(0), source_mu, source_logvar, mode)[0]


def feature_metamix_loss(model, batch: HeteroData, source_mu: Tensor,
                         source_logvar: Tensor,
                         mode: str = 'paper') -> Tensor:
    r"""The meta-test loss of :obj:`batch` with the feature MetaMix, the
    MetaMix of a decoder without a latent space (MetaTra's mode decoder; a
    deviation from the paper, which mixes the CVAE's latents).

    Evaluates the model's :obj:`feature_objective` once on
    :obj:`torch.cat([h^T, h^mix])` with the observed positions and the
    targets replicated; the objective is a mean over agents, so this is the
    mean of the objectives of the two halves.

    Args:
        model: A model with the feature hooks of
            :class:`~metatra_pyg.meta.protocols.FeatureMixModel`.
        batch (HeteroData): The meta-test scenes.
        source_mu (Tensor): :math:`\mu^S`, shape :obj:`[D]`.
        source_logvar (Tensor): :math:`\log\sigma^{S\,2}`, shape :obj:`[D]`.
        mode (str, optional): See :func:`~metatra_pyg.meta.metamix.
            mix_latents`. (default: :obj:`"paper"`)

    Returns:
        Tensor: A scalar.
    """
    h, past = model.encode(batch)
    h_mix = mix_features(h, source_mu, source_logvar, mode)
    target = model.targets(batch)
    return model.feature_objective(torch.cat([h, h_mix]),
                                   torch.cat([past, past]),
                                   torch.cat([target, target]))
