r"""MetaMix: meta-test latents diversified with meta-train statistics.

Sec. 3.3 of the paper ("Domain Feature Augmentation"). In the meta-test
phase of a serial step,

1. the posterior latents :math:`Z^T` :obj:`[1, N_T, d]` of the meta-test
   batch are drawn as usual,
2. the meta-train posterior statistics are pooled over the meta-train
   batch's agents into one Gaussian :math:`\mathcal{N}(\mu^S,
   \sigma^{S\,2})` (:func:`pooled_posterior`),
3. one coefficient :math:`\rho \sim Beta(1, 1)` is drawn per batch and one
   :math:`Z^{add} \sim \mathcal{N}(\mu^S, \sigma^{S\,2})` per meta-test
   agent, and mixed (:func:`mix_latents`) as the paper writes it,
   :math:`Z^{mix} = Z^T + (1 - \rho) Z^{add}` (mode :obj:`"paper"`), or
   as the convex mixup :math:`\rho Z^T + (1 - \rho) Z^{add}` (mode
   :obj:`"convex"`),
4. both :math:`Z^T` and :math:`Z^{mix}` are decoded (:obj:`2 N_T`
   trajectories) and the test loss compares them with the replicated true
   past and future (:func:`metamix_loss`).

The pooled statistics are treated as data (detached): MetaMix augments the
meta-test features, it does not train the meta-train posterior. The
meta-test loss is the model's CVAE objective (:obj:`cvae_objective`);
by default, extra terms of a model's :obj:`loss` (e.g. MetaTra's optional
best-of-:obj:`variety_k` term) enter through the meta-train loss only, so
switching MetaMix on also drops them from the meta-test loss. With
:obj:`keep_variety=True` (:obj:`MGTPConfig.metamix_keep_variety`) the
variety term of the meta-test batch (:func:`variety_loss`) is added, so the
meta-test objective is the model's :obj:`loss` with the MetaMix half
averaged into its CVAE term, and comparing MetaMix on and off compares the
mixing alone.

A decoder without a latent space (MetaTra's mode decoder) gets the same
mixing rule on its input features instead (:mod:`metatra_pyg.meta.
feature_mix`, a deviation from the paper).
"""
from typing import Any, Optional, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.nn.cvae import LatentStats, reparameterize
from metatra_pyg.nn.losses import best_of_k_loss

#: The mixing rules of :func:`mix_latents` (:obj:`"off"`: no MetaMix).
MIX_MODES = ('paper', 'convex', 'off')


def pooled_posterior(stats: LatentStats) -> Tuple[Tensor, Tensor]:
    r"""One Gaussian for the posteriors of all agents of a batch.

    The moment-matched Gaussian of the equal-weight mixture of the agents'
    posteriors :math:`\mathcal{N}(\mu_i, \sigma_i^2)`:
    :math:`\mu^S = \frac{1}{N}\sum_i \mu_i` and :math:`\sigma^{S\,2} =
    \frac{1}{N}\sum_i (\sigma_i^2 + \mu_i^2) - (\mu^S)^2`, so it covers the
    spread of the agents' means as well as their own uncertainty.

    Args:
        stats (LatentStats): Statistics with a posterior, over :obj:`N >= 1`
            agents.

    Returns:
        Tuple[Tensor, Tensor]: :math:`\mu^S` and :math:`\log\sigma^{S\,2}`,
        each of shape :obj:`[d]`, detached.
    """
    if not stats.has_posterior:
        raise ValueError('MetaMix needs the posterior statistics of the '
                         'meta-train batch (pass the future features to the '
                         'CVAE)')
    if stats.num_agents == 0:
        raise ValueError('cannot pool the posterior of zero agents')
    mu = stats.posterior_mu.detach()
    var = stats.posterior_logvar.detach().exp()
    mean = mu.mean(0)
    second_moment = (var + mu**2).mean(0)
    pooled_var = (second_moment - mean**2).clamp_min(
        torch.finfo(mu.dtype).tiny)
    return mean, pooled_var.log()


def mix_latents(z_test: Tensor, source_mu: Tensor, source_logvar: Tensor,
                mode: str = 'paper',
                generator: Optional[torch.Generator] = None) -> Tensor:
    r"""Mixes meta-test latents with draws from the meta-train statistics.

    Args:
        z_test (Tensor): :math:`Z^T`, shape :obj:`[K, N, d]`.
        source_mu (Tensor): :math:`\mu^S`, shape :obj:`[d]`.
        source_logvar (Tensor): :math:`\log\sigma^{S\,2}`, shape :obj:`[d]`.
        mode (str, optional): :obj:`"paper"` (:math:`Z^T + (1 - \rho)
            Z^{add}`, the paper's formula) or :obj:`"convex"`
            (:math:`\rho Z^T + (1 - \rho) Z^{add}`).
            (default: :obj:`"paper"`)
        generator (torch.Generator, optional): Source of :math:`\rho` and
            :math:`Z^{add}` (the global RNG if :obj:`None`).
            (default: :obj:`None`)

    Returns:
        Tensor: :math:`Z^{mix}`, shape :obj:`[K, N, d]`.
    """
    if mode not in ('paper', 'convex'):
        raise ValueError(f'unknown MetaMix mode {mode!r}; expected '
                         f'"paper" or "convex"')
    if z_test.dim() != 3 or source_mu.shape != z_test.shape[-1:]:
        raise ValueError(f'z_test must have shape [K, N, d] and source_mu '
                         f'[d] (got {list(z_test.shape)} and '
                         f'{list(source_mu.shape)})')
    # Beta(1, 1) is the uniform distribution on [0, 1].
    rho = torch.rand((), generator=generator, dtype=z_test.dtype,
                     device=z_test.device)
    num_samples, num_agents, _ = z_test.shape
    z_add = reparameterize(source_mu.expand(num_agents, -1),
                           source_logvar.expand(num_agents, -1), num_samples,
                           generator)
    if mode == 'paper':
        return z_test + (1 - rho) * z_add
    return rho * z_test + (1 - rho) * z_add


def variety_loss(model, h: Any, past: Any, target: Tensor) -> Tensor:
    r"""The best-of-:obj:`K` ("variety") term of a model's :obj:`loss`:
    the mean over agents of the smallest average displacement error among
    :obj:`model.variety_k` futures decoded from prior samples (MetaTra's
    optional term; zero for a model without :obj:`variety_k` or with
    :obj:`variety_k = 0`).

    A model may define its own :obj:`variety_loss(h, past, target)`, which is
    then used (:meth:`~metatra_pyg.models.MetaTra.variety_loss` decodes the
    :obj:`K` samples without autograd and only each agent's best with it, as
    its :obj:`loss` does); otherwise all :obj:`K` futures are decoded from
    the model's :obj:`cvae` (prior samples) with :obj:`decoded_future`.

    Args:
        model: A model with the latent hooks of
            :class:`~metatra_pyg.meta.protocols.LatentModel`.
        h: Past features (from :obj:`model.posterior`).
        past: Observed positions (from :obj:`model.posterior`).
        target (Tensor): True futures :obj:`[N, T_pred, 2]`
            (:obj:`model.targets`).

    Returns:
        Tensor: A scalar.
    """
    own = getattr(model, 'variety_loss', None)
    if callable(own):
        return own(h, past, target)
    k = int(getattr(model, 'variety_k', 0) or 0)
    if k <= 0:
        return target.new_zeros(())
    prior = model.cvae(h, num_samples=k)
    return best_of_k_loss(model.decoded_future(h, prior.z, past), target)


def metamix_loss(model, batch: HeteroData, source_mu: Tensor,
                 source_logvar: Tensor, mode: str = 'paper',
                 keep_variety: bool = False) -> Tensor:
    r"""The meta-test loss of :obj:`batch` with MetaMix.

    Decodes :obj:`torch.cat([Z^T, Z^mix])` in one call; the model's
    :obj:`cvae_objective` averages over that leading sample dimension,
    which compares both halves with the same (replicated) true past and
    future. With :obj:`keep_variety`, :func:`variety_loss` is added; its
    prior samples are drawn right after the posterior sample, before the
    MetaMix draws, in the order of the model's :obj:`loss` (so with a mix
    that adds nothing the loss is :obj:`model.loss(batch)` under the same
    seed).

    Args:
        model: A model with the latent hooks of
            :class:`~metatra_pyg.meta.protocols.LatentModel`.
        batch (HeteroData): The meta-test scenes.
        source_mu (Tensor): :math:`\mu^S`, shape :obj:`[d]`.
        source_logvar (Tensor): :math:`\log\sigma^{S\,2}`, shape :obj:`[d]`.
        mode (str, optional): See :func:`mix_latents`.
            (default: :obj:`"paper"`)
        keep_variety (bool, optional): Add the variety term of the model's
            :obj:`loss`. (default: :obj:`False`)

    Returns:
        Tensor: A scalar.
    """
    h, past, stats = model.posterior(batch)
    if not keep_variety:
        z_mix = mix_latents(stats.z, source_mu, source_logvar, mode)
        decoded = model.decode(h, torch.cat([stats.z, z_mix]), past)
        return model.cvae_objective(decoded, past, model.targets(batch),
                                    stats.kl())
    target = model.targets(batch)
    variety = variety_loss(model, h, past, target)
    z_mix = mix_latents(stats.z, source_mu, source_logvar, mode)
    decoded = model.decode(h, torch.cat([stats.z, z_mix]), past)
    return model.cvae_objective(decoded, past, target,
                                stats.kl()) + variety
