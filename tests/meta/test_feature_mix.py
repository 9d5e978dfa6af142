import pytest
import torch
from torch_geometric.data import Batch

from metatra_pyg.meta.feature_mix import (feature_metamix_loss, mix_features,
                                          pooled_features)
from metatra_pyg.meta.metamix import mix_latents
from metatra_pyg.meta.protocols import (FeatureMixModel, LatentModel,
                                        metamix_space, require_metamix_space)
from metatra_pyg.models.lstm_cvae import LSTMCVAE
from metatra_pyg.models.metatra import MetaTra


def tiny_modes(crowds, **kwargs):
    torch.manual_seed(0)
    return MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                   hidden_channels=8, heads=2, num_layers=1, decoder='modes',
                   num_modes=4, **kwargs)


def a_batch(crowds, n=6):
    return Batch.from_data_list([crowds[0][i] for i in range(n)])


#: A source that adds nothing: h^add ~ N(0, 0) is exactly 0.
NOTHING = (torch.zeros(16), torch.full((16, ), -float('inf')))


def test_pooled_features_are_the_moments_over_agents():
    h = torch.tensor([[0.0, 1.0, 5.0], [2.0, 3.0, 5.0], [4.0, -1.0, 5.0]],
                     requires_grad=True)
    mean, logvar = pooled_features(h)
    assert torch.allclose(mean, torch.tensor([2.0, 1.0, 5.0]))
    # population variance: (4 + 0 + 4) / 3; a constant column is floored
    var = logvar.exp()
    assert torch.allclose(var[:2], torch.full((2, ), 8 / 3))
    tiny = torch.tensor(torch.finfo(h.dtype).tiny)
    assert logvar[2] == tiny.log() and torch.isfinite(logvar[2])
    assert not mean.requires_grad and not logvar.requires_grad
    one_mean, one_logvar = pooled_features(h[:1])  # one agent: variance 0
    assert torch.equal(one_mean, h[0].detach()) and torch.isfinite(
        one_logvar).all()
    with pytest.raises(ValueError, match='zero agents'):
        pooled_features(h[:0])
    with pytest.raises(ValueError, match=r'\[N, D\]'):
        pooled_features(h[0])


@pytest.mark.parametrize('mode', ['paper', 'convex'])
def test_mixed_features_follow_the_latent_rule(mode):
    h = torch.randn(5, 3, requires_grad=True)
    mu, logvar = torch.tensor([1.0, -2.0, 0.5]), torch.zeros(3)
    torch.manual_seed(4)
    mixed = mix_features(h, mu, logvar, mode)
    torch.manual_seed(4)
    by_rule = mix_latents(h.unsqueeze(0), mu, logvar, mode)
    assert mixed.shape == h.shape and torch.equal(mixed, by_rule[0])
    mixed.sum().backward()  # differentiable in h^T
    assert h.grad.abs().sum() > 0
    with pytest.raises(ValueError, match=r'\[N, D\]'):
        mix_features(h.unsqueeze(0), mu, logvar, mode)


def test_the_hooks_give_the_model_loss(crowds):
    model, batch = tiny_modes(crowds), a_batch(crowds)
    assert isinstance(model, FeatureMixModel)
    h, past = model.encode(batch)
    assert torch.equal(model.feature_objective(h, past, model.targets(batch)),
                       model.loss(batch))


def test_a_mix_that_adds_nothing_is_the_model_loss(crowds):
    # h^add = 0: the paper's h^mix is h^T, both halves are the model's loss
    # (the convex rho h^T is not h^T).
    model, batch = tiny_modes(crowds, refine=True), a_batch(crowds)
    loss = feature_metamix_loss(model, batch, *NOTHING, 'paper')
    assert torch.allclose(loss, model.loss(batch), rtol=0, atol=1e-6)
    convex = feature_metamix_loss(model, batch, *NOTHING, 'convex')
    assert not torch.allclose(convex, loss, atol=1e-4)


@pytest.mark.parametrize('mode', ['paper', 'convex'])
def test_metamix_loss_is_the_mean_of_the_two_halves(crowds, mode):
    model, batch = tiny_modes(crowds), a_batch(crowds)
    h, _ = model.encode(batch)
    source = pooled_features(h * 3 + 1)
    torch.manual_seed(5)
    loss = feature_metamix_loss(model, batch, *source, mode)
    torch.manual_seed(5)
    h, past = model.encode(batch)
    h_mix = mix_features(h, *source, mode)
    target = model.targets(batch)
    halves = [model.feature_objective(x, past, target) for x in (h, h_mix)]
    assert torch.allclose(loss, sum(halves) / 2, atol=1e-6)
    assert not torch.allclose(halves[0], halves[1])  # the mix matters
    loss.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all()
               for p in model.parameters())


def test_the_feature_mix_is_deterministic_under_a_seed(crowds):
    model, batch = tiny_modes(crowds), a_batch(crowds)
    source = pooled_features(model.encode(batch)[0])
    losses = []
    for seed in (11, 11, 12):
        torch.manual_seed(seed)
        losses.append(feature_metamix_loss(model, batch, *source))
    assert torch.equal(losses[0], losses[1])
    assert not torch.equal(losses[0], losses[2])


def test_each_model_gets_its_metamix_space(crowds):
    cvae = MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                   hidden_channels=8, latent_dim=3, heads=2, num_layers=1)
    flow = MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                   hidden_channels=8, heads=2, num_layers=1, decoder='flow')
    lstm = LSTMCVAE(['pedestrian'], obs_len=4, pred_len=3, hidden_channels=8,
                    latent_dim=3)
    assert metamix_space(cvae) == 'latent' == metamix_space(lstm)
    assert metamix_space(tiny_modes(crowds)) == 'features'
    assert isinstance(flow, LatentModel) and metamix_space(flow) is None
    with pytest.raises(TypeError, match=r'flow.*metamix_space=None.*'
                       r'latent hooks.*feature hooks.*metamix="off"'):
        require_metamix_space(flow)
    with pytest.raises(ValueError, match='feature objective needs'):
        flow.feature_objective(*flow.encode(a_batch(crowds)),
                               flow.targets(a_batch(crowds)))

    class Claims(LSTMCVAE):  # declares a space it has no hooks for
        metamix_space = 'features'

    claims = Claims(['pedestrian'], obs_len=4, pred_len=3)
    with pytest.raises(TypeError, match="metamix_space='features'"):
        require_metamix_space(claims)
