import pytest
import torch
from torch_geometric.data import Batch

from metatra_pyg.engine import checkpoint
from metatra_pyg.datasets import SyntheticCrowds
from metatra_pyg.models.lstm_cvae import LSTMCVAE
from metatra_pyg.engine.train import TrainConfig, train

KWARGS = dict(frames_per_split={'train': 40, 'val': 30, 'test': 30},
              obs_len=4, pred_len=3, domains=['plaza', 'corridor'])


@pytest.fixture(scope='module')
def splits(tmp_path_factory):
    root = str(tmp_path_factory.mktemp('crowds'))
    return SyntheticCrowds.leave_one_domain_out('plaza', root, **KWARGS)


def tiny(**kwargs):
    torch.manual_seed(0)
    return LSTMCVAE(['pedestrian'], obs_len=4, pred_len=3,
                    hidden_channels=8, latent_dim=3, **kwargs)


def test_shapes_of_the_hooks_and_samples(splits):
    batch = Batch.from_data_list([splits[0][i] for i in range(3)])
    n = batch['pedestrian'].num_nodes
    model = tiny()
    h, past, stats = model.posterior(batch)
    assert h.shape == (n, 8) and past.shape == (n, 4, 2)
    assert stats.z.shape == (1, n, 3) and stats.has_posterior
    assert model.decode(h, torch.randn(5, n, 3), past).shape == (5, n, 3, 2)
    out = model.sample(batch, k=7, generator=torch.Generator())
    assert out['pedestrian'].shape == (7, n, 3, 2)
    assert torch.isfinite(model.loss(batch))
    assert 'LSTMCVAE(hidden=8' in repr(model)


def test_a_zero_readout_predicts_the_last_observed_position(splits):
    # With a zero readout the decoder predicts no displacement: the future
    # stays at the last observed position (scaled frame).
    batch = Batch.from_data_list([splits[0][0]])
    model = tiny(scale=2.0)
    torch.nn.init.zeros_(model.readout.weight)
    torch.nn.init.zeros_(model.readout.bias)
    h, past = model.encode(batch)
    future = model.decode(h, torch.zeros(1, h.size(0), 3), past)
    assert torch.allclose(future, past[:, -1:].expand_as(future[0]))
    assert torch.allclose(past * 2.0, batch['pedestrian'].x[..., :2])


def test_loss_is_twice_differentiable(splits):
    batch = Batch.from_data_list([splits[0][i] for i in range(2)])
    model = tiny()
    params = list(model.parameters())
    grads = torch.autograd.grad(model.loss(batch), params,
                                create_graph=True)
    norm = sum((g**2).sum() for g in grads)
    second = torch.autograd.grad(norm, params, allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in second)


def test_trains_with_erm_and_reloads_from_a_checkpoint(splits, tmp_path):
    train_set, val_set, _ = splits
    model = tiny()
    history = train(model, train_set, val_set,
                    TrainConfig(epochs=2, batch_size=8, val_k=2,
                                threads=1, progress=False),
                    str(tmp_path))
    assert history['best_epoch'] is not None
    loaded = checkpoint.load_model(str(tmp_path / 'last.pt'))
    assert isinstance(loaded, LSTMCVAE)
    for a, b in zip(loaded.state_dict().values(),
                    model.state_dict().values()):
        assert torch.equal(a, b)


def test_a_missing_node_type_is_named(splits):
    batch = Batch.from_data_list([splits[0][0]])
    model = LSTMCVAE(['pedestrian', 'cyclist'], obs_len=4, pred_len=3,
                     hidden_channels=8, latent_dim=3)
    with pytest.raises(ValueError, match='cyclist'):
        model.loss(batch)


def test_sampling_never_runs_the_training_only_submodules(splits):
    batch = Batch.from_data_list([splits[0][i] for i in range(3)])
    model = tiny().eval()
    before = model.sample(batch, k=4, generator=torch.Generator())
    with torch.no_grad():
        for name in model.training_only:
            for p in model.get_submodule(name).parameters():
                p.fill_(float('nan'))
    after = model.sample(batch, k=4, generator=torch.Generator())
    assert torch.equal(before['pedestrian'], after['pedestrian'])
    assert not torch.isfinite(model.loss(batch))
