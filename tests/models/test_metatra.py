import math

import numpy as np
import pytest
import torch
from torch_geometric.data import Batch

from metatra_pyg.data import (MergedRelation, NeighborRelation, SceneBuilder,
                              SceneSchema, Tracks, scenes_from_tracks)
from metatra_pyg.models.metatra import MetaTra

SCHEMA = SceneSchema(('pedestrian', 'cyclist'), (NeighborRelation(3.0), ))
OBS, PRED = 6, 4


def scenes():
    rng = np.random.default_rng(0)
    rows = []
    for a in range(4):
        pos = np.array([0.0, 0.7 * a])
        for f in range(12):
            pos = pos + np.array([0.4, 0.1 * a]) + rng.normal(0, 0.05, 2)
            rows.append((f, a, *pos))
    r = np.array(rows)
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'toy.txt',
                    agent_type={0: 'cyclist'})
    return Batch.from_data_list(scenes_from_tracks(
        tracks, SceneBuilder(SCHEMA, OBS, PRED), 'toy')[:3])


def model(**kwargs):
    torch.manual_seed(0)
    return MetaTra(*SCHEMA.metadata(), obs_len=OBS, pred_len=PRED,
                   hidden_channels=16, latent_dim=4, heads=2, num_layers=1,
                   variety_k=3, **kwargs).eval()


def moved(batch, turn, shift):
    # The whole scene rotated by `turn` and translated by `shift`.
    batch = batch.clone()
    for nt in SCHEMA.node_types:
        x = batch[nt].x
        batch[nt].x = torch.cat([x[..., :2] @ turn + shift,
                                 x[..., 2:4] @ turn], dim=-1)
        batch[nt].y = batch[nt].y @ turn + shift
    return batch


def sample(net, batch):
    return net.sample(batch, k=5, generator=torch.Generator().manual_seed(1))


@pytest.mark.parametrize('edge_features,extrapolation',
                         [(False, 'position'), (True, 'position'),
                          (True, 'velocity')])
def test_heading_frame_is_rotation_and_translation_equivariant(
        edge_features, extrapolation):
    net = model(input_frame='heading', edge_features=edge_features,
                extrapolation=extrapolation)
    batch = scenes()
    a = math.radians(71)
    turn = torch.tensor([[math.cos(a), math.sin(a)],
                         [-math.sin(a), math.cos(a)]])
    shift = torch.tensor([2.5, -4.0])
    base = sample(net, batch)
    other = sample(net, moved(batch, turn, shift))
    for nt in SCHEMA.node_types:
        assert torch.allclose(other[nt], base[nt] @ turn + shift, atol=1e-4)
    # The training loss does not change either.
    torch.manual_seed(2)
    loss = net.loss(batch)
    torch.manual_seed(2)
    assert torch.allclose(net.loss(moved(batch, turn, shift)), loss,
                          atol=1e-4)


def test_agent_frame_is_translation_equivariant_but_scene_frame_is_not():
    batch = scenes()
    shift = torch.tensor([5.0, 3.0])
    eye = torch.eye(2)
    for frame, equivariant in (('agent', True), ('scene', False)):
        net = model(input_frame=frame, edge_features=True)
        base, other = sample(net, batch), sample(net,
                                                 moved(batch, eye, shift))
        same = torch.allclose(other['pedestrian'], base['pedestrian'] + shift,
                              atol=1e-4)
        assert same == equivariant


def test_edge_features_change_the_encoding():
    batch = scenes()
    with_edges = model(input_frame='agent', edge_features=True)
    h, _ = with_edges.encode(batch)
    assert h.shape == (batch['pedestrian'].num_nodes +
                       batch['cyclist'].num_nodes, 32)
    with torch.no_grad():
        for layer in (with_edges.encoder.it_relation,
                      with_edges.encoder.ti_relation):
            for lin in layer.lin_edge.values():
                lin.weight.zero_()
    assert not torch.allclose(with_edges.encode(batch)[0], h)


def test_train_step_and_config_round_trip():
    net = model(input_frame='heading', edge_features=True).train()
    loss = net.loss(scenes())
    loss.backward()
    assert torch.isfinite(loss)
    assert net.config['input_frame'] == 'heading'
    assert net.config['edge_features'] is True
    clone = MetaTra(**net.config)
    assert clone.input_frame == 'heading' and clone.edge_features
    with pytest.raises(ValueError, match='input_frame'):
        model(input_frame='world')


def test_speed_frame_is_scale_equivariant_for_moving_agents():
    net = model(input_frame='heading_speed', edge_features=True)
    batch = scenes()
    base = sample(net, batch)
    bigger = sample(net, moved(batch, torch.eye(2) * 1.5, torch.zeros(2)))
    for nt in SCHEMA.node_types:
        assert torch.allclose(bigger[nt], base[nt] * 1.5, atol=1e-4)


def test_best_of_k_term_equals_decoding_every_sample_with_gradients():
    # The loss decodes the K prior samples without autograd to pick each
    # agent's best and decodes the pick again; value and gradients equal
    # those of the best-of-K term written out over all K samples.
    net = model(input_frame='heading', edge_features=True).train()
    batch = scenes()

    def reference(batch):
        h, past, stats = net.posterior(batch)
        target = net.targets(batch)
        loss = net.cvae_objective(net.decode(h, stats.z, past), past,
                                  target, stats.kl())
        prior = net.cvae(h, num_samples=net.variety_k)
        future = net.decode(h, prior.z, past).future
        err = (future - target).norm(dim=-1).mean(-1)
        return loss + err.min(0).values.mean()

    results = []
    for fn in (net.loss, reference):
        net.zero_grad()
        torch.manual_seed(3)
        loss = fn(batch)
        loss.backward()
        results.append((loss.detach(), {n: p.grad.clone() for n, p in
                                        net.named_parameters()
                                        if p.grad is not None}))
    (fast, fast_grads), (ref, ref_grads) = results
    assert torch.allclose(fast, ref, atol=1e-6)
    assert fast_grads.keys() == ref_grads.keys()
    for name, grad in ref_grads.items():
        assert torch.allclose(fast_grads[name], grad, atol=1e-6), name


def test_scenes_with_other_relations_are_refused():
    # A model trained on merged relations never reads typed scenes as
    # scenes without interactions (and the other way round).
    merged = SceneSchema(SCHEMA.node_types, (MergedRelation(
        SCHEMA.relations), ))
    torch.manual_seed(0)
    net = MetaTra(*merged.metadata(), obs_len=OBS, pred_len=PRED,
                  hidden_channels=16, latent_dim=4, heads=2, num_layers=1,
                  variety_k=3).eval()
    with pytest.raises(ValueError, match='lack the relations'):
        sample(net, scenes())
    with pytest.raises(ValueError, match='lack the relations'):
        net.loss(scenes())


def test_sampling_never_runs_the_training_only_submodules():
    # What an inference-only checkpoint leaves out (MetaTra.training_only)
    # may be NaN without changing a sample or an encoding.
    batch, net = scenes(), model(input_frame='heading', edge_features=True)
    before, (h, _) = sample(net, batch), net.encode(batch)
    with torch.no_grad():
        for name in net.training_only:
            for p in net.get_submodule(name).parameters():
                p.fill_(float('nan'))
    assert net.training_only == ('future_encoder', 'cvae.posterior')
    assert all(torch.equal(before[nt], out) for nt, out in
               sample(net, batch).items())
    assert torch.equal(net.encode(batch)[0], h)
    assert not torch.isfinite(net.loss(batch))


def standing(batch):
    # Every agent stands still for its last two observed steps.
    batch = batch.clone()
    for nt in SCHEMA.node_types:
        x = batch[nt].x.clone()
        x[:, -2:, :2] = x[:, -3:-2, :2]
        x[:, -2:, 2:4] = 0.0
        batch[nt].x = x
    return batch


@pytest.mark.parametrize('decoder,refine', [('cvae', False),
                                            ('modes', False),
                                            ('modes', True),
                                            ('flow', False)])
def test_last_moving_heading_makes_standing_agents_equivariant(decoder,
                                                               refine):
    batch = standing(scenes())
    a = math.radians(40)
    turn = torch.tensor([[math.cos(a), math.sin(a)],
                         [-math.sin(a), math.cos(a)]])
    shift = torch.tensor([-1.5, 3.0])
    net = model(input_frame='heading', edge_features=True,
                extrapolation='velocity', decoder=decoder,
                heading='last_moving', num_modes=5, refine=refine)
    base = sample(net, batch)
    other = sample(net, moved(batch, turn, shift))
    for nt in SCHEMA.node_types:
        assert torch.allclose(other[nt], base[nt] @ turn + shift, atol=1e-4)
    # The old rule keeps the scene's orientation for them.
    old = model(input_frame='heading', edge_features=True,
                extrapolation='velocity', decoder=decoder, num_modes=5)
    base, other = sample(old, batch), sample(old, moved(batch, turn, shift))
    assert not all(torch.allclose(other[nt], base[nt] @ turn + shift,
                                  atol=1e-2) for nt in SCHEMA.node_types)


def test_mode_decoder_samples_the_best_scored_modes_deterministically():
    net = model(input_frame='heading', edge_features=True, decoder='modes',
                heading='last_moving', num_modes=6)
    batch = scenes()
    a, b = net.sample(batch, k=6), net.sample(batch, k=6)
    top = net.sample(batch, k=2)
    for nt in SCHEMA.node_types:
        assert a[nt].shape == (6, batch[nt].num_nodes, PRED, 2)
        assert torch.equal(a[nt], b[nt])
        assert torch.equal(top[nt], a[nt][:2])
    with pytest.raises(ValueError, match='between 1 and'):
        net.sample(batch, k=7)


def test_mode_decoder_trains_and_has_no_latent_space():
    net = model(input_frame='heading', edge_features=True, decoder='modes',
                heading='last_moving', num_modes=6).train()
    loss = net.loss(scenes())
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for p in net.decoder.parameters())
    assert not hasattr(net, 'cvae') and not hasattr(net, 'future_encoder')
    assert net.config['decoder'] == 'modes'
    assert net.config['heading'] == 'last_moving'
    clone = MetaTra(**net.config)
    assert clone.decoder_type == 'modes' and clone.num_modes == 6
    assert repr(net) == 'MetaTra(hidden=16, modes=6, relations=4)'
    with pytest.raises(ValueError, match='needs decoder="cvae"'):
        net.posterior(scenes())
    with pytest.raises(ValueError, match='decoder must be one of'):
        model(decoder='diffusion')


def test_the_cvae_config_stores_no_later_option():
    # Checkpoints written before the decoder switch keep equal configs.
    net = model(input_frame='heading')
    assert not {'decoder', 'heading', 'num_modes', 'refine'} & set(
        net.config)
    assert net.decoder_type == 'cvae' and net.heading == 'last'


def test_refined_modes_train_both_stages_and_rebuild_from_the_config():
    net = model(input_frame='heading', edge_features=True, decoder='modes',
                heading='last_moving', num_modes=6, refine=True).train()
    h, past = net.encode(scenes())
    out = net.modes(h, past)
    assert out.proposal.shape == out.future.shape
    net.loss(scenes()).backward()
    assert all(p.grad is not None for p in net.decoder.parameters())
    assert net.config['refine'] is True
    assert MetaTra(**net.config).decoder.refine
    assert 'refine' not in model(decoder='modes').config
    with pytest.raises(ValueError, match='refine needs decoder="modes"'):
        model(refine=True)


def test_flow_decoder_samples_iid_reproducible_futures_and_trains():
    net = model(input_frame='heading', edge_features=True, decoder='flow',
                heading='last_moving')
    batch = scenes()
    a, b = sample(net, batch), sample(net, batch)
    other = net.sample(batch, k=5,
                       generator=torch.Generator().manual_seed(2))
    for nt in SCHEMA.node_types:
        assert a[nt].shape == (5, batch[nt].num_nodes, PRED, 2)
        assert torch.equal(a[nt], b[nt])
        assert not torch.allclose(a[nt], other[nt])
        assert (a[nt][0] - a[nt][1]).abs().sum() > 0  # samples differ
    net.train()
    loss = net.loss(batch)
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for p in net.decoder.parameters())
    assert not hasattr(net, 'cvae')
    assert repr(net) == 'MetaTra(hidden=16, flow, relations=4)'
    assert MetaTra(**net.config).decoder_type == 'flow'
