import pytest
import torch
from torch.func import functional_call
from torch_geometric.data import Batch, HeteroData
from torch_geometric.nn import HANConv
from torch_geometric.utils import coalesce, scatter, to_torch_coo_tensor

from metatra_pyg.nn import RelationAttention

NODE_TYPES = ['ped', 'bike']
EDGE_TYPES = [('ped', 'near', 'ped'), ('bike', 'near', 'ped'),
              ('ped', 'near', 'bike'), ('ped', 'group', 'ped')]
METADATA = (NODE_TYPES, EDGE_TYPES)


def random_graph(num_ped, num_bike, num_edges, seed, channels=6):
    # Random features and edges; the last pedestrian has no neighbours.
    gen = torch.Generator().manual_seed(seed)
    data = HeteroData()
    data['ped'].x = torch.randn(num_ped, channels, generator=gen)
    data['bike'].x = torch.randn(num_bike, channels, generator=gen)
    sizes = {'ped': num_ped - 1, 'bike': num_bike}
    for src, rel, dst in EDGE_TYPES:
        row = torch.randint(sizes[src], (num_edges, ), generator=gen)
        col = torch.randint(sizes[dst], (num_edges, ), generator=gen)
        keep = (row != col) | (src != dst)
        data[src, rel, dst].edge_index = torch.stack([row, col])[:, keep]
    return data


def test_shapes_and_attention_weights():
    torch.manual_seed(0)
    data = random_graph(5, 3, 6, seed=0)
    conv = RelationAttention(6, 8, METADATA, heads=2)
    out, alpha, gamma = conv(data.x_dict, data.edge_index_dict,
                             return_attention_weights=True,
                             return_semantic_attention_weights=True)
    assert out['ped'].shape == (5, 8) and out['bike'].shape == (3, 8)
    for et, (edge_index, beta) in alpha.items():
        num_dst = data[et[2]].num_nodes
        assert beta.shape == (edge_index.size(1), 2)
        has_in = edge_index[1].unique()
        total = scatter(beta, edge_index[1], 0, num_dst, reduce='sum')
        assert torch.allclose(total[has_in], torch.ones(len(has_in), 2))
    # Self-loops on same-type relations only.
    pp_index = alpha['ped', 'near', 'ped'][0]
    assert (pp_index[0] == pp_index[1]).sum() == 5
    bp_index = alpha['bike', 'near', 'ped'][0]
    assert torch.equal(bp_index, data['bike', 'near', 'ped'].edge_index)
    assert gamma['ped'].shape == (1, 3) and gamma['bike'].shape == (1, 1)
    assert torch.allclose(gamma['ped'].sum(-1), torch.ones(1))
    assert conv.relations_into('bike') == [('ped', 'near', 'bike')]


def hanconv_pair():
    r"""A random graph, a HANConv and a RelationAttention with its weights
    and HANConv's semantics (batch pooling, no self-loops)."""
    torch.manual_seed(0)
    data = random_graph(6, 4, 8, seed=1)
    han = HANConv(6, 8, METADATA, heads=2)
    conv = RelationAttention(6, 8, METADATA, heads=2,
                             semantic_pooling='batch', add_self_loops=False)
    conv.load_state_dict(han.state_dict())
    return data, han, conv


def test_equals_hanconv_in_batch_mode():
    data, han, conv = hanconv_pair()
    expected, expected_gamma = han(data.x_dict, data.edge_index_dict,
                                   return_semantic_attention_weights=True)
    out, gamma = conv(data.x_dict, data.edge_index_dict,
                      return_semantic_attention_weights=True)
    for nt in NODE_TYPES:
        assert torch.allclose(out[nt], expected[nt], atol=1e-6)
        assert torch.allclose(gamma[nt][0], expected_gamma[nt], atol=1e-6)


def batched(*graphs):
    batch = Batch.from_data_list(list(graphs))
    return batch.x_dict, batch.edge_index_dict, batch.batch_dict


@pytest.mark.parametrize('pooling', ['graph', 'batch'])
def test_scene_independence(pooling):
    torch.manual_seed(0)
    a, b = random_graph(4, 2, 5, seed=2), random_graph(7, 3, 12, seed=3)
    conv = RelationAttention(6, 8, METADATA, heads=2,
                             semantic_pooling=pooling)
    alone = conv(*batched(a))
    both, gamma = conv(*batched(a, b), return_semantic_attention_weights=True)
    same = all(torch.allclose(both[nt][:a[nt].num_nodes], alone[nt],
                              atol=1e-6) for nt in NODE_TYPES)
    # Per-scene semantic attention keeps scene A's output; HANConv's
    # batch-global mean does not.
    assert same == (pooling == 'graph')
    assert gamma['ped'].shape == ((2, 3) if pooling == 'graph' else (1, 3))
    # No batch_dict: one graph.
    single = conv(a.x_dict, a.edge_index_dict)
    assert all(torch.allclose(single[nt], alone[nt], atol=1e-6)
               for nt in NODE_TYPES)


def test_nodes_without_neighbours():
    torch.manual_seed(0)
    data = random_graph(5, 3, 6, seed=4)
    lonely = 4  # The last pedestrian is nobody's neighbour.
    conv = RelationAttention(6, 8, METADATA, heads=2, add_self_loops=False)
    out = conv(data.x_dict, data.edge_index_dict)
    assert torch.isfinite(out['ped']).all()
    assert torch.equal(out['ped'][lonely], torch.zeros(8))

    conv = RelationAttention(6, 8, METADATA, heads=2)
    out, gamma = conv(data.x_dict, data.edge_index_dict,
                      return_semantic_attention_weights=True)
    # Self-loops: the lonely agent attends to itself in the two same-type
    # relations and gets a zero message from bikes.
    own = torch.relu(conv.proj['ped'](data['ped'].x[lonely]))
    same_type = gamma['ped'][0, [0, 2]].sum()
    assert torch.allclose(out['ped'][lonely], same_type * own, atol=1e-6)

    # All edge types empty, and an empty node type: still finite.
    empty = {et: torch.empty(2, 0, dtype=torch.long) for et in EDGE_TYPES}
    x_dict = {'ped': data['ped'].x, 'bike': torch.empty(0, 6)}
    out = conv(x_dict, empty)
    assert torch.isfinite(out['ped']).all() and out['bike'].shape == (0, 8)


def test_node_type_without_relations_gets_zeros():
    conv = RelationAttention(6, 8, (NODE_TYPES, EDGE_TYPES[:2]), heads=2)
    data = random_graph(5, 3, 6, seed=5)
    edge_index_dict = {et: data[et].edge_index for et in EDGE_TYPES[:2]}
    out, gamma = conv(data.x_dict, edge_index_dict,
                      return_semantic_attention_weights=True)
    assert torch.equal(out['bike'], torch.zeros(3, 8))
    assert gamma['bike'].shape == (1, 0)


def test_bad_input_raises():
    conv = RelationAttention(6, 8, METADATA, heads=2)
    data = random_graph(5, 3, 6, seed=6)
    with pytest.raises(ValueError, match=r"batch_dict\['ped'\]"):
        conv(data.x_dict, data.edge_index_dict,
             {'ped': torch.zeros(2, dtype=torch.long),
              'bike': torch.zeros(3, dtype=torch.long)})
    with pytest.raises(ValueError, match='divisible by heads'):
        RelationAttention(6, 10, METADATA, heads=4)
    with pytest.raises(ValueError, match='semantic_pooling'):
        RelationAttention(6, 8, METADATA, semantic_pooling='scene')
    with pytest.raises(ValueError, match='edge_chunk'):
        RelationAttention(6, 8, METADATA, edge_chunk=0)


def test_absent_edge_types_are_skipped_like_hanconv():
    # An edge type missing from edge_index_dict drops out of the semantic
    # attention, as in HANConv; a node type without any relation left gets
    # zeros, and node types missing from x_dict get no output.
    data, han, conv = hanconv_pair()
    edge_index_dict = data.edge_index_dict
    del edge_index_dict['ped', 'group', 'ped']
    del edge_index_dict['ped', 'near', 'bike']
    expected = han(data.x_dict, edge_index_dict)
    out, gamma = conv(data.x_dict, edge_index_dict,
                      return_semantic_attention_weights=True)
    assert torch.allclose(out['ped'], expected['ped'], atol=1e-6)
    assert gamma['ped'].shape == (1, 2)
    assert torch.equal(out['bike'], torch.zeros(4, 8))
    only_ped = conv({'ped': data['ped'].x},
                    {('ped', 'near', 'ped'): data['ped', 'near',
                                                  'ped'].edge_index})
    assert set(only_ped) == {'ped'}


@pytest.mark.filterwarnings("ignore:Sparse invariant checks")
def test_sparse_adjacency_equals_edge_index():
    # A transposed sparse adjacency [N_dst, N_src] (PyG's adj_t) gives the
    # output of the edge_index it stands for.
    torch.manual_seed(0)
    data = random_graph(6, 4, 8, seed=3)
    conv = RelationAttention(6, 8, METADATA, heads=2, edge_dim=2)
    edge_index_dict, attr = {}, {}
    for et in EDGE_TYPES:
        edge_index = coalesce(data[et].edge_index)
        edge_index_dict[et] = edge_index
        attr[et] = torch.randn(edge_index.size(1), 2)
    sparse = {}
    for et, edge_index in edge_index_dict.items():
        size = (data[et[2]].num_nodes, data[et[0]].num_nodes)
        sparse[et] = to_torch_coo_tensor(edge_index.flip(0), size=size)
    # The coalesced order of adj_t sorts by target; the features follow it.
    sparse_attr = {}
    for et, edge_index in edge_index_dict.items():
        order = (edge_index[1] * 100 + edge_index[0]).argsort()
        sparse_attr[et] = attr[et][order]
    expected = conv(data.x_dict, edge_index_dict, edge_attr_dict=attr)
    out = conv(data.x_dict, sparse, edge_attr_dict=sparse_attr)
    for nt in NODE_TYPES:
        assert torch.allclose(out[nt], expected[nt], atol=1e-6)


def test_lazy_and_per_type_in_channels():
    data = random_graph(5, 3, 6, seed=4)
    data['bike'].x = torch.randn(3, 2)
    for in_channels in (-1, {'ped': 6, 'bike': 2}, {'ped': -1}):
        conv = RelationAttention(in_channels, 8, METADATA, heads=2)
        out = conv(data.x_dict, data.edge_index_dict)
        assert out['ped'].shape == (5, 8) and out['bike'].shape == (3, 8)
    assert conv.proj['bike'].in_channels == 2


def test_gradgradcheck():
    torch.manual_seed(0)
    conv = RelationAttention(3, 4, METADATA, heads=2).double()
    x_dict, edge_index_dict, batch_dict = batched(
        random_graph(3, 2, 3, seed=7, channels=3),
        random_graph(3, 2, 3, seed=8, channels=3))
    x_ped = x_dict['ped'].double().requires_grad_()
    x_bike = x_dict['bike'].double().requires_grad_()
    q = conv.q.detach().clone().requires_grad_()

    def run(x_ped, x_bike, q):
        out = functional_call(conv, {'q': q}, ({
            'ped': x_ped,
            'bike': x_bike
        }, edge_index_dict, batch_dict), strict=False)
        return out['ped'], out['bike']

    assert torch.autograd.gradcheck(run, (x_ped, x_bike, q))
    assert torch.autograd.gradgradcheck(run, (x_ped, x_bike, q))


def test_repr_and_reset_parameters():
    conv = RelationAttention(6, 8, METADATA, heads=2)
    assert repr(conv) == ("RelationAttention(8, heads=2, relations=4, "
                          "semantic_pooling='graph')")
    with torch.no_grad():
        for p in conv.parameters():
            p.zero_()
    conv.reset_parameters()
    params = dict(conv.named_parameters())
    for name in ['proj.ped.weight', 'lin_src.ped__near__ped',
                 'lin_dst.bike__near__ped', 'k_lin.weight', 'q']:
        assert params[name].abs().sum() > 0, name


def test_edge_chunks_do_not_change_the_output():
    # Messages summed a few edges at a time equal HANConv's one-shot sum.
    torch.manual_seed(0)
    data = random_graph(9, 5, 20, seed=9)
    han = HANConv(6, 8, METADATA, heads=2)
    conv = RelationAttention(6, 8, METADATA, heads=2,
                             semantic_pooling='batch', add_self_loops=False,
                             edge_chunk=3)
    conv.load_state_dict(han.state_dict())
    expected = han(data.x_dict, data.edge_index_dict)
    out = conv(data.x_dict, data.edge_index_dict)
    for nt in NODE_TYPES:
        assert torch.allclose(out[nt], expected[nt], atol=1e-6)


def edge_features(data, dim=3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return {et: torch.randn(data[et].edge_index.size(1), dim, generator=gen)
            for et in EDGE_TYPES}


def test_edge_features_enter_logits_and_messages():
    torch.manual_seed(0)
    data = random_graph(5, 3, 6, seed=2)
    conv = RelationAttention(6, 8, METADATA, heads=2, edge_dim=3)
    assert 'edge_dim=3' in repr(conv)
    attr = edge_features(data)
    out, alpha = conv(data.x_dict, data.edge_index_dict,
                      edge_attr_dict=attr, return_attention_weights=True)
    assert out['ped'].shape == (5, 8)
    # Other edge features change both the weights and the output.
    other, alpha2 = conv(data.x_dict, data.edge_index_dict,
                         edge_attr_dict=edge_features(data, seed=1),
                         return_attention_weights=True)
    et = ('ped', 'near', 'ped')
    assert not torch.allclose(alpha[et][1], alpha2[et][1])
    assert not torch.allclose(other['ped'], out['ped'])
    # With zero edge weights the layer is the one without edge features.
    plain = RelationAttention(6, 8, METADATA, heads=2)
    plain.load_state_dict(conv.state_dict(), strict=False)
    with torch.no_grad():
        for lin in conv.lin_edge.values():
            lin.weight.zero_()
    assert torch.allclose(conv(data.x_dict, data.edge_index_dict,
                               edge_attr_dict=attr)['ped'],
                          plain(data.x_dict, data.edge_index_dict)['ped'],
                          atol=1e-6)


def test_edge_features_are_checked():
    data = random_graph(5, 3, 6, seed=2)
    conv = RelationAttention(6, 8, METADATA, heads=2, edge_dim=3)
    with pytest.raises(ValueError, match='edge_attr_dict must be given'):
        conv(data.x_dict, data.edge_index_dict)
    bad = edge_features(data, dim=2)
    with pytest.raises(ValueError, match='expected'):
        conv(data.x_dict, data.edge_index_dict, edge_attr_dict=bad)


def test_gradgradcheck_with_edge_features():
    torch.manual_seed(0)
    conv = RelationAttention(3, 4, METADATA, heads=2, edge_dim=2).double()
    data = random_graph(3, 2, 3, seed=7, channels=3)
    attr = {et: a.double() for et, a in edge_features(data, 2).items()}
    x_ped = data['ped'].x.double().requires_grad_()
    x_bike = data['bike'].x.double().requires_grad_()
    e = attr[('ped', 'near', 'ped')].requires_grad_()

    def run(x_ped, x_bike, e):
        out = conv({'ped': x_ped, 'bike': x_bike}, data.edge_index_dict,
                   edge_attr_dict={**attr, ('ped', 'near', 'ped'): e})
        return out['ped'], out['bike']

    assert torch.autograd.gradgradcheck(run, (x_ped, x_bike, e))
