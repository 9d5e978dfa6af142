import math

import pytest
import torch
from torch.autograd import gradgradcheck
from torch.distributions import Normal, kl_divergence
from torch.func import functional_call

from metatra_pyg.nn.cvae import CVAE, LatentStats, reparameterize
from metatra_pyg.nn.losses import cvae_loss, gaussian_kl, trajectory_error


def make_cvae(dtype=torch.float32):
    torch.manual_seed(0)
    return CVAE(6, 5, latent_dim=3, hidden_channels=8).to(dtype)


def test_prior_samples_at_test_time():
    cvae = make_cvae()
    stats = cvae(torch.randn(7, 6), num_samples=20)
    assert stats.z.shape == (20, 7, 3)
    assert stats.prior_mu.shape == stats.prior_logvar.shape == (7, 3)
    assert not stats.has_posterior and stats.posterior_mu is None
    with pytest.raises(ValueError, match='needs the posterior'):
        stats.kl()


def test_posterior_samples_in_training():
    cvae = make_cvae()
    stats = cvae(torch.randn(7, 6), torch.randn(7, 5))
    assert stats.z.shape == (1, 7, 3)
    assert stats.has_posterior
    assert stats.posterior_mu.shape == stats.posterior_logvar.shape == (7, 3)
    assert stats.kl().shape == (7, )
    assert not torch.allclose(stats.posterior_mu, stats.prior_mu)


@pytest.mark.parametrize('with_future', [False, True])
def test_samples_follow_the_sampled_distribution(with_future):
    cvae = make_cvae()
    past, future = torch.randn(4, 6), torch.randn(4, 5)
    stats = cvae(past, future if with_future else None, num_samples=40000)
    mu, logvar = ((stats.posterior_mu, stats.posterior_logvar)
                  if with_future else (stats.prior_mu, stats.prior_logvar))
    std = torch.exp(0.5 * logvar)
    assert ((stats.z.mean(0) - mu).abs() < 0.03 * std).all()
    assert torch.allclose(stats.z.std(0), std, rtol=0.03)


def test_bad_feature_shapes_raise():
    cvae = make_cvae()
    with pytest.raises(ValueError, match=r'past features .* \[N, 6\]'):
        cvae(torch.randn(7, 5))
    with pytest.raises(ValueError, match=r'future features .* \[7, 5\]'):
        cvae(torch.randn(7, 6), torch.randn(6, 5))


def test_gaussian_kl_matches_torch_distributions():
    torch.manual_seed(1)
    mu_q, mu_p = torch.randn(2, 10, 4, dtype=torch.float64)
    logvar_q, logvar_p = torch.randn(2, 10, 4, dtype=torch.float64)
    expected = kl_divergence(Normal(mu_q, torch.exp(0.5 * logvar_q)),
                             Normal(mu_p, torch.exp(0.5 * logvar_p))).sum(-1)
    kl = gaussian_kl(mu_q, logvar_q, mu_p, logvar_p)
    assert kl.shape == (10, )
    assert torch.allclose(kl, expected)
    assert torch.allclose(gaussian_kl(mu_q, logvar_q, mu_q, logvar_q),
                          torch.zeros(10, dtype=torch.float64))


def test_latent_stats_kl_is_posterior_to_prior():
    cvae = make_cvae(torch.float64)
    stats = cvae(torch.randn(5, 6, dtype=torch.float64),
                 torch.randn(5, 5, dtype=torch.float64))
    q = Normal(stats.posterior_mu, torch.exp(0.5 * stats.posterior_logvar))
    p = Normal(stats.prior_mu, torch.exp(0.5 * stats.prior_logvar))
    assert torch.allclose(stats.kl(), kl_divergence(q, p).sum(-1))


def test_reparameterize_statistics_and_gradients():
    mu = torch.tensor([1.0, -2.0], requires_grad=True)
    logvar = torch.tensor([math.log(0.25), math.log(4.0)],
                          requires_grad=True)
    gen = torch.Generator().manual_seed(0)
    z = reparameterize(mu, logvar, num_samples=200000, generator=gen)
    assert z.shape == (200000, 2)
    assert torch.allclose(z.mean(0), mu, atol=0.02)
    assert torch.allclose(z.var(0), torch.tensor([0.25, 4.0]), rtol=0.02)

    z.sum().backward()
    assert torch.allclose(mu.grad, torch.full((2, ), 200000.0))
    eps = (z - mu) / torch.exp(0.5 * logvar)
    expected = (0.5 * torch.exp(0.5 * logvar) * eps).sum(0)
    assert torch.allclose(logvar.grad, expected.detach(), rtol=1e-3)
    with pytest.raises(ValueError, match='num_samples'):
        reparameterize(mu, logvar, num_samples=0)


def test_deterministic_under_a_seed():
    past, future = torch.randn(3, 6), torch.randn(3, 5)
    runs = []
    for _ in range(2):
        cvae = make_cvae()
        torch.manual_seed(7)
        runs.append(cvae(past, future, num_samples=4).z)
    assert torch.equal(runs[0], runs[1])
    cvae = make_cvae()
    z1 = cvae(past, num_samples=4,
              generator=torch.Generator().manual_seed(3)).z
    z2 = cvae(past, num_samples=4,
              generator=torch.Generator().manual_seed(3)).z
    assert torch.equal(z1, z2)


def test_latent_stats_narrow_and_cat_round_trip():
    cvae = make_cvae()
    stats = cvae(torch.randn(6, 6), torch.randn(6, 5), num_samples=2)
    head, tail = stats.narrow(0, 2), stats.narrow(2, 4)
    assert head.z.shape == (2, 2, 3) and tail.num_agents == 4
    assert torch.equal(tail.posterior_mu, stats.posterior_mu[2:])
    back = LatentStats.cat([head, tail])
    for name in ('z', 'prior_mu', 'prior_logvar', 'posterior_mu',
                 'posterior_logvar'):
        assert torch.equal(getattr(back, name), getattr(stats, name))
    prior_only = cvae(torch.randn(1, 6), num_samples=2)
    with pytest.raises(ValueError, match='with and without'):
        LatentStats.cat([head, prior_only])


def test_latent_stats_validates_shapes():
    mu = torch.zeros(4, 3)
    with pytest.raises(ValueError, match=r"\['K', 4, 3\]"):
        LatentStats(torch.zeros(4, 3), mu, mu)
    with pytest.raises(ValueError, match='set together'):
        LatentStats(torch.zeros(1, 4, 3), mu, mu, posterior_mu=mu)


def test_loss_on_hand_made_cases():
    future = torch.zeros(2, 3, 2)
    past = torch.ones(2, 4, 2)
    future_pred = future + torch.tensor([3.0, 4.0])  # error 5 at every step
    past_pred = past + torch.tensor([0.0, 1.0])  # error 1 at every step
    kl = torch.tensor([1.0, 3.0])
    assert trajectory_error(future_pred, future).item() == pytest.approx(5)
    loss = cvae_loss(future_pred, future, past_pred, past, kl, zeta=0.5,
                     eta=2.0)
    assert loss.item() == pytest.approx(5 + 0.5 * 2 + 2 * 1)
    # K = 2 samples, the second one exact: errors average over samples.
    two = torch.stack([future_pred, future])
    assert trajectory_error(two, future).item() == pytest.approx(2.5)
    # One agent off by 2 at one of its three steps: mean over steps/agents.
    one = future.clone()
    one[1, 2] = torch.tensor([0.0, 2.0])
    assert trajectory_error(one, future).item() == pytest.approx(2 / 6)


def test_loss_rejects_mismatched_inputs():
    y = torch.zeros(2, 3, 2)
    with pytest.raises(ValueError, match='do not match'):
        trajectory_error(torch.zeros(2, 4, 2), y)
    with pytest.raises(ValueError, match='zero agents'):
        trajectory_error(torch.zeros(0, 3, 2), torch.zeros(0, 3, 2))
    with pytest.raises(ValueError, match='one value per agent'):
        cvae_loss(y, y, y, y, kl=torch.zeros(3))


def test_twice_differentiable_under_functional_call():
    torch.manual_seed(0)
    cvae = CVAE(3, 2, latent_dim=2, hidden_channels=4).double()
    names = [n for n, _ in cvae.named_parameters()]
    params = tuple(p.detach().clone().requires_grad_()
                   for _, p in cvae.named_parameters())
    past = torch.randn(3, 3, dtype=torch.float64)
    future = torch.randn(3, 2, dtype=torch.float64)

    def objective(*values):
        gen = torch.Generator().manual_seed(0)
        stats = functional_call(cvae, dict(zip(names, values)),
                                (past, future), {'num_samples': 2,
                                                 'generator': gen})
        return stats.kl().mean() + (stats.z**2).mean()

    assert gradgradcheck(objective, params)


def test_loss_is_twice_differentiable():
    gen = torch.Generator().manual_seed(0)
    future, past = (torch.randn(3, 4, 2, dtype=torch.float64, generator=gen),
                    torch.randn(3, 2, 2, dtype=torch.float64, generator=gen))
    preds = (torch.randn(2, 3, 4, 2, dtype=torch.float64, generator=gen),
             torch.randn(2, 3, 2, 2, dtype=torch.float64, generator=gen),
             torch.rand(3, dtype=torch.float64, generator=gen))
    preds = tuple(p.requires_grad_() for p in preds)

    def objective(future_pred, past_pred, kl):
        return cvae_loss(future_pred, future, past_pred, past, kl, zeta=0.3,
                         eta=0.7)

    assert gradgradcheck(objective, preds)
