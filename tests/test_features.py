import pytest
import torch

from metatra_pyg.analysis.features import (balanced_sample, domain_probe,
                                           encoder_features,
                                           linear_probe_accuracy, silhouette)
from metatra_pyg.models import MetaTra


def test_silhouette_by_hand():
    # two labels on a line: a = {0, 1}, b = {4}... needs two points each
    x = torch.tensor([[0.], [1.], [4.], [6.]])
    labels = torch.tensor([0, 0, 1, 1])
    # point 0: a=1, b=(4+6)/2=5 -> 0.8; point 1: a=1, b=4 -> 0.75
    # point 2: a=2, b=(4+3)/2=3.5 -> 1-2/3.5; point 3: a=2, b=5.5 -> 1-2/5.5
    want = (0.8 + 0.75 + (1 - 2 / 3.5) + (1 - 2 / 5.5)) / 4
    assert silhouette(x, labels) == pytest.approx(want)
    with pytest.raises(ValueError, match='two points'):
        silhouette(x[:3], labels[:3])


def test_silhouette_matches_sklearn():
    sklearn = pytest.importorskip('sklearn.metrics')
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(60, 5, generator=gen)
    labels = torch.randint(0, 3, (60, ), generator=gen)
    want = sklearn.silhouette_score(x.numpy(), labels.numpy())
    assert silhouette(x, labels) == pytest.approx(want, abs=1e-9)


def test_probe_separates_separable_and_not_identical_domains():
    gen = torch.Generator().manual_seed(0)
    labels = torch.arange(3).repeat_interleave(40)
    apart = torch.randn(120, 4, generator=gen) + 5 * torch.nn.functional \
        .one_hot(labels, 4).double()[:, :4].float()
    assert linear_probe_accuracy(apart, labels) > 0.95
    same = torch.randn(120, 4, generator=gen)
    assert linear_probe_accuracy(same, labels) < 0.6


def test_balanced_sample_takes_the_smallest_domain_size():
    domains = ['a'] * 5 + ['b'] * 2 + ['c'] * 9
    idx = balanced_sample(domains, per_domain=4)
    picked = [domains[i] for i in idx.tolist()]
    assert sorted(picked) == ['a', 'a', 'b', 'b', 'c', 'c']
    assert len(set(idx.tolist())) == 6


def test_encoder_features_label_every_agent(crowds):
    train = crowds[0]
    schema = train.schema
    net = MetaTra(*schema.metadata(), obs_len=4, pred_len=3,
                  hidden_channels=8, latent_dim=4, num_layers=1)
    first = train[0].domain
    feats, domains = encoder_features(net, train[:10], batch_size=4,
                                      domain_of={first: 'renamed'})
    agents = sum(train[i][nt].x.size(0) for i in range(10)
                 for nt in net.node_types)
    assert feats.shape == (agents, 16)
    # per batch of 4 scenes: node types in model order, scenes in order
    want = [{first: 'renamed'}.get(train[i].domain, train[i].domain)
            for start in range(0, 10, 4)
            for nt in net.node_types for i in range(start, min(start + 4, 10))
            for _ in range(train[i][nt].x.size(0))]
    assert domains == want
    out = domain_probe(torch.cat([feats, feats + 100]),
                       domains + ['target'] * len(domains), per_domain=20)
    assert out['domains'][-1] == 'target'
    assert 0 <= out['probe_accuracy'] <= 1
    with pytest.raises(ValueError, match='domain labels'):
        domain_probe(feats, domains[:-1])
