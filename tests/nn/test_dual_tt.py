import numpy as np
import pytest
import torch
from torch.func import functional_call
from torch_geometric.data import Batch

from metatra_pyg.data import (GroupRelation, NeighborRelation, SceneBuilder,
                              SceneSchema, Tracks, scenes_from_tracks,
                              static_time_edge_index, time_edge_index_dict)
from metatra_pyg.data.transforms import TimeExpand
from metatra_pyg.nn import DualTT

SCHEMA = SceneSchema(('pedestrian', 'cyclist'),
                     (NeighborRelation(2.0), GroupRelation(1.0, 0.3)))
OBS, PRED, HIDDEN = 8, 4, 8


def toy_scenes(seed, num_agents=4, num_frames=14, obs=OBS):
    # Random walks near each other; agent 0 is a cyclist.
    rng = np.random.default_rng(seed)
    rows = []
    for a in range(num_agents):
        pos = np.array([0.0, 0.6 * a]) + rng.normal(0, 0.2, 2)
        for f in range(num_frames):
            pos = pos + np.array([0.4, 0.0]) + rng.normal(0, 0.05, 2)
            rows.append((f, a, *pos))
    r = np.array(rows)
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', f'toy{seed}.txt',
                    agent_type={0: 'cyclist'})
    return scenes_from_tracks(tracks, SceneBuilder(SCHEMA, obs, PRED), 'toy')


def model(**kwargs):
    torch.manual_seed(0)
    return DualTT(4, HIDDEN, SCHEMA.metadata(), heads=2, **kwargs).eval()


def test_shapes_and_single_scene():
    scenes = toy_scenes(0)
    dual = model()
    out, steps = dual(*DualTT.scene_inputs(Batch.from_data_list(scenes)),
                      return_step_features=True)
    num = {'pedestrian': 3 * len(scenes), 'cyclist': len(scenes)}
    for nt, n in num.items():
        assert out[nt].shape == (n, 2 * HIDDEN)
        assert steps[nt].shape == (n, OBS, 2 * HIDDEN)
        assert torch.isfinite(out[nt]).all()
    # A plain scene (no batch vector) is one graph.
    alone = dual(*DualTT.scene_inputs(scenes[0]))
    for nt in num:
        assert torch.allclose(alone[nt], out[nt][:alone[nt].size(0)],
                              atol=1e-5)


def test_scene_independence():
    a, b = toy_scenes(1)[0], toy_scenes(2, num_agents=5)[0]
    for pooling in ['graph', 'batch']:
        dual = model(semantic_pooling=pooling)
        alone = dual(*DualTT.scene_inputs(Batch.from_data_list([a])))
        both = dual(*DualTT.scene_inputs(Batch.from_data_list([a, b])))
        same = all(torch.allclose(both[nt][:a[nt].num_nodes], alone[nt],
                                  atol=1e-5) for nt in SCHEMA.node_types)
        assert same == (pooling == 'graph')


def test_paths_use_their_relations():
    scene = toy_scenes(3)[0]
    dual = model()
    inputs = list(DualTT.scene_inputs(scene))
    base = dual(*inputs)
    et = ('pedestrian', 'neighbor', 'pedestrian')
    assert scene[et].edge_index.size(1) > 0

    # Dropping frame 0's relations changes only the IT half.
    frame_edges = dict(inputs[2])
    frame_edges[et] = frame_edges[et][:, frame_edges[et][0] % OBS > 0]
    it_changed = dual(inputs[0], inputs[1], frame_edges)
    ped = base['pedestrian']
    assert not torch.allclose(it_changed['pedestrian'][:, :HIDDEN],
                              ped[:, :HIDDEN])
    assert torch.equal(it_changed['pedestrian'][:, HIDDEN:], ped[:, HIDDEN:])

    # Dropping the last frame's relations changes only the TI half.
    edges = dict(inputs[1])
    edges[et] = edges[et][:, :0]
    ti_changed = dual(inputs[0], edges, inputs[2])
    assert torch.equal(ti_changed['pedestrian'][:, :HIDDEN], ped[:, :HIDDEN])
    assert not torch.allclose(ti_changed['pedestrian'][:, HIDDEN:],
                              ped[:, HIDDEN:])


def test_without_frame_edges_the_last_frame_graph_holds_at_every_frame():
    scene = toy_scenes(3)[0]
    dual = model(edge_dim=2)
    x_dict, edges, _, _ = DualTT.scene_inputs(scene)
    gen = torch.Generator().manual_seed(0)
    attr = {et: torch.randn(e.size(1), 2, generator=gen)
            for et, e in edges.items()}
    static = {et: static_time_edge_index(e, OBS) for et, e in edges.items()}
    static_attr = {et: a.repeat(OBS, 1) for et, a in attr.items()}
    expected = dual(x_dict, edges, static, edge_attr_dict=attr,
                    frame_edge_attr_dict=static_attr)
    out = dual(x_dict, edges, edge_attr_dict=attr)
    for nt in SCHEMA.node_types:
        assert torch.equal(out[nt], expected[nt])
    # Edge (i, j) at frame t joins agent-frame nodes i * T + t, j * T + t.
    et = ('pedestrian', 'neighbor', 'pedestrian')
    i, j = edges[et][:, 0].tolist()
    assert [i * OBS + 5, j * OBS + 5] in static[et].t().tolist()


def test_time_expand_batches_right():
    # TimeExpand's stored graph is the one DualTT would build, and batching
    # offsets it by N * T per scene: batch == scenes one by one.
    scenes = toy_scenes(7)[:3]
    expanded = [TimeExpand()(s) for s in scenes]
    dual = model()
    batch = Batch.from_data_list(expanded)
    assert torch.equal(
        batch['pedestrian', 'neighbor', 'pedestrian'].time_edge_index,
        time_edge_index_dict(Batch.from_data_list(scenes))[
            'pedestrian', 'neighbor', 'pedestrian'])
    together = dual(*DualTT.scene_inputs(batch))
    alone = [dual(*DualTT.scene_inputs(s)) for s in expanded]
    for nt in SCHEMA.node_types:
        assert torch.allclose(together[nt],
                              torch.cat([a[nt] for a in alone]), atol=1e-6)


def test_functional_call_second_order():
    batch = Batch.from_data_list(toy_scenes(4))
    inputs = DualTT.scene_inputs(batch)
    dual = model()
    params = dict(dual.named_parameters())

    def loss(p):
        out = functional_call(dual, p, inputs)
        return sum(o.pow(2).mean() for o in out.values())

    grads = torch.autograd.grad(loss(params), list(params.values()),
                                create_graph=True)
    fast = {k: v - 0.1 * g for (k, v), g in zip(params.items(), grads)}
    meta = torch.autograd.grad(loss(fast), list(params.values()),
                               allow_unused=True)
    assert all(g is not None and torch.isfinite(g).all() for g in meta)


def test_gradgradcheck():
    scene = toy_scenes(5, num_agents=3, num_frames=7, obs=3)[0]
    torch.manual_seed(0)
    dual = DualTT(4, 4, SCHEMA.metadata(), heads=2, num_layers=1).double()
    _, edges, frame_edges, _ = DualTT.scene_inputs(scene)
    x_ped = scene['pedestrian'].x.double().requires_grad_()
    x_cyc = scene['cyclist'].x.double().requires_grad_()

    def run(x_ped, x_cyc):
        out = dual({'pedestrian': x_ped, 'cyclist': x_cyc}, edges,
                   frame_edges)
        return out['pedestrian'], out['cyclist']

    assert torch.autograd.gradgradcheck(run, (x_ped, x_cyc), fast_mode=True)


def test_bad_input_raises():
    scene = toy_scenes(6)[0]
    x_dict, *rest = DualTT.scene_inputs(scene)
    x_dict = dict(x_dict, cyclist=x_dict['cyclist'][:, :5])
    with pytest.raises(ValueError, match='different numbers of observed'):
        model()(x_dict, *rest)
    with pytest.raises(ValueError, match='one size'):
        DualTT({'pedestrian': 4, 'cyclist': 3}, HIDDEN, SCHEMA.metadata())


def test_lazy_in_channels():
    scene = toy_scenes(6)[0]
    torch.manual_seed(0)
    dual = DualTT(-1, HIDDEN, SCHEMA.metadata(), heads=2)
    out = dual(*DualTT.scene_inputs(scene))
    assert out['pedestrian'].shape == (scene['pedestrian'].num_nodes,
                                       2 * HIDDEN)


def test_repr_and_reset_parameters():
    dual = model()
    assert repr(dual) == 'DualTT(4, 8, node_types=2, relations=8)'
    with torch.no_grad():
        for p in dual.parameters():
            p.zero_()
    dual.reset_parameters()
    for name in ['step_embed.weight', 'it_relation.q',
                 'it_temporal.lin.weight', 'ti_temporal.layers.0.qkv.weight',
                 'ti_relation.proj.cyclist.weight']:
        assert dict(dual.named_parameters())[name].abs().sum() > 0, name


def test_the_old_argument_order_is_refused():
    with pytest.raises(TypeError, match="in PyG's order"):
        DualTT(SCHEMA.metadata(), 4, HIDDEN)
