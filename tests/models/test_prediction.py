import pytest
import torch
from torch_geometric.data import Batch, HeteroData

from metatra_pyg.models.prediction import Prediction, node_batch
from metatra_pyg.nn.cvae import CVAE
from metatra_pyg.nn.residual_decoder import ResidualDecoder

K, PRED = 4, 3
ORIGIN = torch.tensor([[10.0, 20.0], [100.0, 200.0]])


def scene(num_ped, num_cyc, origin, offset=0.0):
    data = HeteroData()
    for nt, n in (('pedestrian', num_ped), ('cyclist', num_cyc)):
        data[nt].x = torch.zeros(n, 2, 4)
        data[nt].y = offset + torch.arange(n * PRED * 2.0).view(n, PRED, 2)
    data.origin = origin.view(1, 2)
    return data


def two_scenes():
    r"""Pedestrians in scenes [0, 0, 1], cyclists in scenes [0, 1]."""
    return Batch.from_data_list([scene(2, 1, ORIGIN[0]),
                                 scene(1, 1, ORIGIN[1], 50.0)])


def relative():
    torch.manual_seed(0)
    return {'pedestrian': torch.randn(K, 3, PRED, 2),
            'cyclist': torch.randn(K, 2, PRED, 2)}


def latent(num_agents):
    cvae = CVAE(2, 2, latent_dim=3, hidden_channels=4)
    return cvae(torch.randn(num_agents, 2), torch.randn(num_agents, 2),
                num_samples=K)


def test_from_relative_adds_the_origin_of_each_scene():
    rel = relative()
    pred = Prediction.from_relative(rel, two_scenes())
    assert pred.node_types == ('pedestrian', 'cyclist')
    assert pred.num_samples == K and pred.num_agents == 5
    ped = pred['pedestrian']
    assert torch.allclose(ped[:, :2], rel['pedestrian'][:, :2] + ORIGIN[0])
    assert torch.allclose(ped[:, 2], rel['pedestrian'][:, 2] + ORIGIN[1])
    assert torch.allclose(pred['cyclist'][:, 1],
                          rel['cyclist'][:, 1] + ORIGIN[1])
    assert pred.batch['cyclist'].tolist() == [0, 1]


def test_from_relative_rejects_a_wrong_agent_count():
    rel = relative()
    # One agent would silently broadcast over the three pedestrians.
    rel['pedestrian'] = rel['pedestrian'][:, :1]
    with pytest.raises(ValueError, match=r"'pedestrian' .* \[K, 3, T_pred"):
        Prediction.from_relative(rel, two_scenes())


def test_flat_concatenates_node_types_in_order():
    pred = Prediction.from_relative(relative(), two_scenes())
    samples, batch = pred.flat()
    assert samples.shape == (K, 5, PRED, 2)
    assert torch.equal(samples[:, :3], pred['pedestrian'])
    assert torch.equal(samples[:, 3:], pred['cyclist'])
    assert batch.tolist() == [0, 0, 1, 0, 1]


def test_targets_of_a_batch_follow_the_flat_order():
    data = two_scenes()
    first, second = data.get_example(0), data.get_example(1)
    rel = {nt: torch.zeros(K, data[nt].num_nodes, PRED, 2)
           for nt in ('pedestrian', 'cyclist')}
    pred = Prediction.from_relative(rel, data)
    targets = pred.targets(data)
    assert targets.shape == (5, PRED, 2)
    expected = torch.cat([
        first['pedestrian'].y + ORIGIN[0], second['pedestrian'].y + ORIGIN[1],
        first['cyclist'].y + ORIGIN[0], second['cyclist'].y + ORIGIN[1]
    ])
    assert torch.allclose(targets, expected)
    # Zero relative samples sit at the origin of their own scene.
    samples, _ = pred.flat()
    assert torch.allclose(samples[0, :, 0], ORIGIN[[0, 0, 1, 0, 1]])


def test_one_unbatched_scene():
    data = scene(2, 1, ORIGIN[1])
    assert node_batch(data, 'cyclist').tolist() == [0]
    rel = {'pedestrian': torch.zeros(K, 2, PRED, 2),
           'cyclist': torch.ones(K, 1, PRED, 2)}
    pred = Prediction.from_relative(rel, data)
    assert torch.allclose(pred['cyclist'], 1 + ORIGIN[1])
    assert torch.allclose(pred.targets(data)[2],
                          data['cyclist'].y[0] + ORIGIN[1])
    with pytest.raises(ValueError, match="targets of 'pedestrian'"):
        pred.targets(scene(3, 1, ORIGIN[1]))


def test_select_restricts_node_types_and_latents():
    stats = latent(5)
    pred = Prediction.from_relative(relative(), two_scenes(), stats)
    cyc = pred.select('cyclist')
    assert cyc.node_types == ('cyclist', )
    assert torch.equal(cyc['cyclist'], pred['cyclist'])
    assert torch.equal(cyc.latent.z, stats.z[:, 3:])
    swapped = pred.select('cyclist', 'pedestrian')
    assert torch.equal(swapped.latent.prior_mu,
                       stats.prior_mu[[3, 4, 0, 1, 2]])
    assert swapped.flat()[1].tolist() == [0, 1, 0, 0, 1]
    with pytest.raises(ValueError, match=r"got \['car'\]"):
        pred.select('car')
    with pytest.raises(KeyError, match="no node type 'car'"):
        pred['car']


def test_invalid_predictions_raise():
    pred = Prediction.from_relative(relative(), two_scenes())
    samples, batch = pred.samples, pred.batch
    with pytest.raises(ValueError, match='same node types'):
        Prediction(samples, {'pedestrian': batch['pedestrian']})
    with pytest.raises(ValueError, match="samples of 'cyclist'"):
        Prediction({**samples, 'cyclist': samples['cyclist'][0]}, batch)
    with pytest.raises(ValueError, match="batch of 'pedestrian'"):
        Prediction(samples, {**batch, 'pedestrian': torch.tensor([0, 1])})
    with pytest.raises(ValueError, match=r'disagree on \(K, T_pred\)'):
        Prediction({**samples, 'cyclist': samples['cyclist'][:2]}, batch)
    with pytest.raises(ValueError, match='latent statistics of 4 agents'):
        Prediction(samples, batch, latent(4))


def test_from_decoder_output():
    torch.manual_seed(0)
    cvae = CVAE(6, 6, latent_dim=2, hidden_channels=8)
    decoder = ResidualDecoder(6, 2, hidden_channels=8, obs_len=2,
                              pred_len=PRED)
    h, past = torch.randn(5, 6), torch.randn(5, 2, 2)
    stats = cvae(h, num_samples=K)
    future = decoder(h, stats.z, past).future
    pred = Prediction.from_relative(
        {'pedestrian': future[:, :3], 'cyclist': future[:, 3:]},
        two_scenes(), stats)
    samples, _ = pred.flat()
    assert samples.shape == (K, 5, PRED, 2)
    assert torch.allclose(samples[:, 4], future[:, 4] + ORIGIN[1])
    assert pred.latent is stats
