r"""The conditional variational autoencoder (CVAE) head of Dual-TT.

The head models the stochastic future of every agent through a latent code
:math:`Z \in \mathbb{R}^{N \times d}` (Sec. 3.2 of the paper):

* the prior :math:`p(Z|X) = \mathcal{N}(\mu_p, \sigma_p^2)` is computed from
  the fused past features,
* the posterior :math:`q(Z|X,Y) = \mathcal{N}(\mu_q, \sigma_q^2)` from the
  past and future features (training only),
* :math:`Z` is drawn with the Gaussian reparameterisation
  :math:`Z = \mu + \sigma \odot \epsilon`, :math:`\epsilon \sim
  \mathcal{N}(0, I)`, from the posterior during training and from the prior
  at test time.

The paper says the posterior sample is "acquired by the Gumbel Softmax".
Gumbel-softmax relaxes *categorical* latents; the distributions the paper
defines, and the ones MetaMix resamples from
(:math:`\mathcal{N}(\mu^S, \delta^S)`), are Gaussian. For a Gaussian the
reparameterisation above is exact (no temperature, no relaxation bias), gives
low-variance pathwise gradients, is smooth (twice differentiable, as the
second-order meta-learner needs) and admits the closed-form KL divergence of
:func:`gaussian_kl`, so it is used instead.

Standard deviations are parameterised by log-variances
(:math:`\sigma = \exp(\tfrac{1}{2}\log\sigma^2)`).

MetaMix (Sec. 3.3) needs no extra module: draw
:math:`Z^{add}` with :func:`reparameterize` from the meta-train posterior
statistics (:class:`LatentStats`), form
:math:`Z^{mix} = Z^T + (1 - \rho) Z^{add}`, and decode
:obj:`torch.cat([z_T, z_mix])` (:obj:`[2K, N, d]`) in one call; the losses
of :func:`cvae_loss` average over the sample dimension, which replicates the
true past and future for both halves.
"""
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import torch
from torch import Tensor
from torch_geometric.nn import MLP

from metatra_pyg.nn.losses import gaussian_kl


def reparameterize(mu: Tensor, logvar: Tensor, num_samples: int = 1,
                   generator: Optional[torch.Generator] = None) -> Tensor:
    r"""Draws :math:`\mu + \sigma \odot \epsilon`, differentiable in
    :obj:`mu` and :obj:`logvar`.

    Args:
        mu (Tensor): Means, shape :obj:`[*, d]`.
        logvar (Tensor): Log-variances, shape broadcastable with :obj:`mu`.
        num_samples (int, optional): Independent samples :obj:`K`.
            (default: :obj:`1`)
        generator (torch.Generator, optional): Source of :math:`\epsilon`;
            the global generator if :obj:`None`. (default: :obj:`None`)

    Returns:
        Tensor: Samples, shape :obj:`[K, *, d]`.
    """
    if num_samples < 1:
        raise ValueError(f'num_samples must be >= 1 (got {num_samples})')
    shape = torch.broadcast_shapes(mu.shape, logvar.shape)
    eps = torch.randn((num_samples, ) + shape, generator=generator,
                      dtype=mu.dtype, device=mu.device)
    return mu + torch.exp(0.5 * logvar) * eps


@dataclass
class LatentStats:
    r"""The latent statistics of one CVAE pass over :obj:`N` agents.

    Args:
        z (Tensor): The sampled codes, shape :obj:`[K, N, d]` (from the
            posterior when it is set, else from the prior).
        prior_mu (Tensor): :math:`\mu_p`, shape :obj:`[N, d]`.
        prior_logvar (Tensor): :math:`\log\sigma_p^2`, shape :obj:`[N, d]`.
        posterior_mu (Tensor, optional): :math:`\mu_q`, shape :obj:`[N, d]`.
        posterior_logvar (Tensor, optional): :math:`\log\sigma_q^2`, shape
            :obj:`[N, d]`.
    """
    z: Tensor
    prior_mu: Tensor
    prior_logvar: Tensor
    posterior_mu: Optional[Tensor] = None
    posterior_logvar: Optional[Tensor] = None

    def __post_init__(self) -> None:
        if (self.posterior_mu is None) != (self.posterior_logvar is None):
            raise ValueError('posterior_mu and posterior_logvar must be set '
                             'together')
        if self.z.dim() != 3 or self.z.shape[1:] != self.prior_mu.shape:
            expected = ['K'] + list(self.prior_mu.shape)
            raise ValueError(f'z must have shape {expected} (got '
                             f'{list(self.z.shape)})')

    @property
    def num_agents(self) -> int:
        return self.prior_mu.size(0)

    @property
    def has_posterior(self) -> bool:
        return self.posterior_mu is not None

    def kl(self) -> Tensor:
        r"""The divergence :math:`KL(q(Z|X,Y) \,\|\, p(Z|X))` per agent,
        shape :obj:`[N]`."""
        if not self.has_posterior:
            raise ValueError('the KL divergence needs the posterior; pass the '
                             'future features to the CVAE')
        return gaussian_kl(self.posterior_mu, self.posterior_logvar,
                           self.prior_mu, self.prior_logvar)

    def narrow(self, start: int, length: int) -> 'LatentStats':
        r"""The statistics of agents :obj:`start, ..., start + length - 1`."""
        def cut(t: Optional[Tensor]) -> Optional[Tensor]:
            return None if t is None else t.narrow(-2, start, length)

        return LatentStats(cut(self.z), cut(self.prior_mu),
                           cut(self.prior_logvar), cut(self.posterior_mu),
                           cut(self.posterior_logvar))

    @staticmethod
    def cat(parts: Sequence['LatentStats']) -> 'LatentStats':
        r"""Concatenates the statistics of disjoint agent sets (the inverse
        of :meth:`narrow`)."""
        if not parts:
            raise ValueError('cannot concatenate zero LatentStats')
        if len({p.has_posterior for p in parts}) > 1:
            raise ValueError('cannot concatenate statistics with and without '
                             'a posterior')

        def cat(name: str) -> Optional[Tensor]:
            values = [getattr(p, name) for p in parts]
            return None if values[0] is None else torch.cat(values, dim=-2)

        return LatentStats(cat('z'), cat('prior_mu'), cat('prior_logvar'),
                           cat('posterior_mu'), cat('posterior_logvar'))


class GaussianHead(torch.nn.Module):
    r"""Two separate perceptrons mapping features to :math:`(\mu,
    \log\sigma^2)`.

    Args:
        in_channels (int): Input feature size.
        hidden_channels (int): Hidden size of both perceptrons.
        latent_dim (int): Latent size :obj:`d`.
        act (str, optional): Hidden activation. (default: :obj:`"relu"`)
    """
    def __init__(self, in_channels: int, hidden_channels: int,
                 latent_dim: int, act: str = 'relu'):
        super().__init__()
        channels = [in_channels, hidden_channels, latent_dim]
        self.mu = MLP(channels, act=act, norm=None)
        self.logvar = MLP(channels, act=act, norm=None)

    def reset_parameters(self) -> None:
        self.mu.reset_parameters()
        self.logvar.reset_parameters()

    def forward(self, x: Tensor) -> Tuple[Tensor, Tensor]:
        r"""Maps :obj:`x` of shape :obj:`[N, C]` to :obj:`(mu, logvar)`, each
        of shape :obj:`[N, d]`."""
        return self.mu(x), self.logvar(x)


class CVAE(torch.nn.Module):
    r"""The CVAE head: prior :math:`p(Z|X)`, posterior :math:`q(Z|X,Y)` and
    reparameterised samples of :math:`Z` (see the module docstring).

    Args:
        past_channels (int): Size :obj:`Hp` of the fused past features.
        future_channels (int): Size :obj:`Hf` of the future features.
        latent_dim (int): Latent size :obj:`d`.
        hidden_channels (int): Hidden size of the four perceptrons.
        act (str, optional): Hidden activation. (default: :obj:`"relu"`)
    """
    def __init__(self, past_channels: int, future_channels: int,
                 latent_dim: int, hidden_channels: int, act: str = 'relu'):
        super().__init__()
        self.past_channels = past_channels
        self.future_channels = future_channels
        self.latent_dim = latent_dim
        self.hidden_channels = hidden_channels
        self.prior = GaussianHead(past_channels, hidden_channels, latent_dim,
                                  act)
        self.posterior = GaussianHead(past_channels + future_channels,
                                      hidden_channels, latent_dim, act)

    def reset_parameters(self) -> None:
        self.prior.reset_parameters()
        self.posterior.reset_parameters()

    def forward(self, past: Tensor, future: Optional[Tensor] = None,
                num_samples: int = 1,
                generator: Optional[torch.Generator] = None) -> LatentStats:
        r"""Computes the latent statistics and samples :obj:`Z`.

        Args:
            past (Tensor): Fused past features, shape :obj:`[N, Hp]`.
            future (Tensor, optional): Future features, shape
                :obj:`[N, Hf]`. If given (training), :obj:`Z` is drawn from
                the posterior; otherwise (test time) from the prior.
                (default: :obj:`None`)
            num_samples (int, optional): Samples :obj:`K` per agent.
                (default: :obj:`1`)
            generator (torch.Generator, optional): Source of the noise.
                (default: :obj:`None`)

        Returns:
            LatentStats: With :obj:`z` of shape :obj:`[K, N, d]`.
        """
        if past.dim() != 2 or past.size(-1) != self.past_channels:
            raise ValueError(f'past features must have shape [N, '
                             f'{self.past_channels}] (got {list(past.shape)})')
        prior_mu, prior_logvar = self.prior(past)
        if future is None:
            z = reparameterize(prior_mu, prior_logvar, num_samples, generator)
            return LatentStats(z, prior_mu, prior_logvar)

        expected = [past.size(0), self.future_channels]
        if list(future.shape) != expected:
            raise ValueError(f'future features must have shape {expected} '
                             f'(got {list(future.shape)})')
        post_mu, post_logvar = self.posterior(torch.cat([past, future], -1))
        z = reparameterize(post_mu, post_logvar, num_samples, generator)
        return LatentStats(z, prior_mu, prior_logvar, post_mu, post_logvar)

    def __repr__(self) -> str:
        return (f'{self.__class__.__name__}({self.past_channels}, '
                f'{self.future_channels}, latent_dim={self.latent_dim}, '
                f'hidden_channels={self.hidden_channels})')
