import pytest
import torch
from torch_geometric.data import Batch

from metatra_pyg.meta.metamix import (metamix_loss, mix_latents,
                                      pooled_posterior, variety_loss)
from metatra_pyg.models.lstm_cvae import LSTMCVAE
from metatra_pyg.models.metatra import MetaTra
from metatra_pyg.nn.cvae import LatentStats

MU = torch.tensor([1.5, -2.0])
LOGVAR = torch.tensor([0.0, -1.0])


def stats_of(mu, logvar):
    z = mu.unsqueeze(0)
    return LatentStats(z, torch.zeros_like(mu), torch.zeros_like(mu), mu,
                       logvar)


def test_pooled_posterior_moment_matches_the_agents():
    mu = torch.tensor([[0.0, 1.0], [2.0, 3.0]])
    var = torch.tensor([[1e-20, 1.0], [2.0, 1.0]])
    mean, pooled = pooled_posterior(stats_of(mu, var.log()))
    assert torch.allclose(mean, torch.tensor([1.0, 2.0]))
    # mean of variances + variance of means: (0 + 2)/2 + 1, (1 + 1)/2 + 1
    assert torch.allclose(pooled.exp(), torch.tensor([2.0, 2.0]), atol=1e-6)
    assert not pooled.requires_grad


def test_pooled_posterior_needs_a_posterior():
    prior_only = LatentStats(torch.zeros(1, 3, 2), torch.zeros(3, 2),
                             torch.zeros(3, 2))
    with pytest.raises(ValueError, match='posterior'):
        pooled_posterior(prior_only)


def test_paper_mix_has_the_moments_of_the_paper_formula():
    # Z^T = 0: Z^mix = (1 - rho) Z^add with rho ~ U(0, 1) per call and
    # Z^add ~ N(mu, sigma^2): E = mu / 2, E[Z^2] = (sigma^2 + mu^2) / 3.
    generator = torch.Generator().manual_seed(0)
    z_test = torch.zeros(200, 3, 2)
    draws = torch.cat([mix_latents(z_test, MU, LOGVAR, 'paper',
                                   generator).view(-1, 2)
                       for _ in range(1500)])
    assert draws.shape == (1500 * 600, 2)
    assert torch.allclose(draws.mean(0), MU / 2, atol=0.03)
    second = (LOGVAR.exp() + MU**2) / 3
    assert torch.allclose((draws**2).mean(0), second, rtol=0.03)


def test_z_add_follows_the_source_statistics():
    # Both modes make the same draws under the same seed; with Z^T = 1,
    # paper - convex = 1 - rho, which recovers Z^add of every draw.
    draws = []
    for seed in range(100):
        a, c = (mix_latents(torch.ones(100, 10, 2), MU, LOGVAR, mode,
                            torch.Generator().manual_seed(seed))
                for mode in ('paper', 'convex'))
        draws.append(((a - 1) / (a - c)).view(-1, 2))
    z_add = torch.cat(draws)
    assert torch.allclose(z_add.mean(0), MU, atol=0.01)
    assert torch.allclose(z_add.var(0), LOGVAR.exp(), rtol=0.02)


@pytest.mark.slow
def test_rho_is_uniform_and_shared_by_the_batch():
    generator = torch.Generator().manual_seed(2)
    tiny = torch.full((2, ), -40.0)  # Z^add = 0
    rhos = torch.stack([mix_latents(torch.ones(1, 4, 2), torch.zeros(2),
                                    tiny, 'convex', generator)
                        for _ in range(20000)])
    assert torch.allclose(rhos, rhos[:, :, :1, :1].expand_as(rhos))
    rho = rhos[:, 0, 0, 0]
    assert abs(rho.mean() - 0.5) < 0.01 and abs(rho.var() - 1 / 12) < 0.005


def test_mix_latents_checks_its_input():
    with pytest.raises(ValueError, match='mode'):
        mix_latents(torch.zeros(1, 3, 2), MU, LOGVAR, 'off')
    with pytest.raises(ValueError, match=r'\[K, N, d\]'):
        mix_latents(torch.zeros(3, 2), MU, LOGVAR)


def test_metamix_loss_decodes_both_halves_against_replicated_targets(
        crowds):
    batch = Batch.from_data_list([crowds[0][i] for i in range(5)])
    torch.manual_seed(0)
    model = LSTMCVAE(['pedestrian'], obs_len=4, pred_len=3,
                     hidden_channels=8, latent_dim=3)
    decoded_z = []
    decode = model.decode

    def spy(h, z, past):
        decoded_z.append(z)
        return decode(h, z, past)

    model.decode = spy
    torch.manual_seed(1)
    loss = metamix_loss(model, batch, torch.zeros(3), torch.zeros(3))
    z = decoded_z[0]
    num_agents = batch['pedestrian'].num_nodes
    assert z.shape == (2, num_agents, 3)

    # The same draws by hand: the loss averages the two halves.
    torch.manual_seed(1)
    h, past, stats = model.posterior(batch)
    assert torch.equal(stats.z[0], z[0])
    target, kl = model.targets(batch), stats.kl()
    halves = [model.cvae_objective(decode(h, z[i:i + 1], past), past,
                                   target, kl) for i in range(2)]
    assert torch.allclose(loss, sum(halves) / 2, atol=1e-6)
    loss.backward()
    assert model.past_encoder.weight_ih.grad.abs().sum() > 0


def tiny_metatra(crowds, variety_k=3):
    torch.manual_seed(0)
    return MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                   hidden_channels=8, latent_dim=3, heads=2, num_layers=1,
                   variety_k=variety_k)


def test_keep_variety_with_a_mix_that_adds_nothing_is_the_model_loss(
        crowds):
    # Z^add ~ N(0, e^-40) is ~1e-9: Z^mix = Z^T, and the MetaMix loss is
    # the CVAE term of model.loss; keep_variety adds the variety term.
    batch = Batch.from_data_list([crowds[0][i] for i in range(6)])
    model = tiny_metatra(crowds)
    nothing = (torch.zeros(3), torch.full((3, ), -40.0))
    losses = {}
    for name, fn in (('loss', lambda: model.loss(batch)),
                     ('kept', lambda: metamix_loss(model, batch, *nothing,
                                                   'paper', True)),
                     ('dropped', lambda: metamix_loss(model, batch,
                                                      *nothing))):
        torch.manual_seed(7)
        losses[name] = fn()
    torch.manual_seed(7)
    h, past, stats = model.posterior(batch)
    target = model.targets(batch)
    cvae_term = model.cvae_objective(model.decode(h, stats.z, past),
                                     past, target, stats.kl())
    variety = variety_loss(model, h, past, target)
    assert variety > 0.1 * cvae_term  # a term that matters
    assert torch.allclose(losses['kept'], losses['loss'], atol=1e-6)
    assert torch.allclose(losses['loss'], cvae_term + variety, atol=1e-6)
    assert torch.allclose(losses['dropped'], cvae_term, atol=1e-6)


@pytest.mark.parametrize('mode', ['paper', 'convex'])
def test_keep_variety_adds_the_variety_term_to_the_metamix_loss(
        crowds, mode):
    batch = Batch.from_data_list([crowds[0][i] for i in range(6)])
    model = tiny_metatra(crowds)
    torch.manual_seed(3)
    loss = metamix_loss(model, batch, MU[:1].expand(3), LOGVAR[:1].expand(3),
                        mode, keep_variety=True)
    # By hand, in the same order of draws: posterior, variety, mix.
    torch.manual_seed(3)
    h, past, stats = model.posterior(batch)
    target = model.targets(batch)
    variety = variety_loss(model, h, past, target)
    z_mix = mix_latents(stats.z, MU[:1].expand(3), LOGVAR[:1].expand(3),
                        mode)
    mixed = model.cvae_objective(
        model.decode(h, torch.cat([stats.z, z_mix]), past), past, target,
        stats.kl())
    assert torch.allclose(loss, mixed + variety, atol=1e-6)
    assert variety > 0


def test_keep_variety_changes_nothing_without_a_variety_term(crowds):
    batch = Batch.from_data_list([crowds[0][i] for i in range(4)])
    for model in (tiny_metatra(crowds, variety_k=0),
                  LSTMCVAE(['pedestrian'], obs_len=4, pred_len=3,
                           hidden_channels=8, latent_dim=3)):
        losses = []
        for keep in (False, True):
            torch.manual_seed(2)
            losses.append(metamix_loss(model, batch, MU[:1].expand(3),
                                       LOGVAR[:1].expand(3), 'paper', keep))
        assert torch.equal(*losses)


def test_metatra_variety_term_equals_decoding_every_sample_with_autograd(
        crowds):
    # MetaTra.variety_loss decodes only each agent's best prior sample with
    # gradients; value and gradients equal the term written out over all K.
    batch = Batch.from_data_list([crowds[0][i] for i in range(6)])
    model = tiny_metatra(crowds, variety_k=5)

    def every_sample(h, past, target):
        prior = model.cvae(h, num_samples=model.variety_k)
        future = model.decoded_future(h, prior.z, past)
        return (future - target).norm(dim=-1).mean(-1).min(0).values.mean()

    results = []
    for fn in (lambda *a: variety_loss(model, *a), every_sample):
        model.zero_grad()
        torch.manual_seed(4)
        h, past, _ = model.posterior(batch)
        loss = fn(h, past, model.targets(batch))
        loss.backward()
        results.append((loss.detach(), {n: p.grad.clone() for n, p in
                                        model.named_parameters()
                                        if p.grad is not None}))
    (fast, fast_grads), (ref, ref_grads) = results
    assert torch.allclose(fast, ref, atol=1e-6) and fast > 0
    assert fast_grads.keys() == ref_grads.keys()
    for name, grad in ref_grads.items():
        assert torch.allclose(fast_grads[name], grad, atol=1e-6), name
