import math

import pytest
import torch
from torch.func import functional_call

from metatra_pyg.nn import TemporalMining, sinusoidal_encoding


def padded_input(n=3, t=6, f=4, seed=0):
    # Agent 1 appears at step 2, agent 2 has a gap at step 3.
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(n, t, f, generator=gen)
    mask = torch.ones(n, t, dtype=torch.bool)
    mask[1, :2] = False
    mask[2, 3] = False
    return x, mask


def test_shapes_and_pooling():
    torch.manual_seed(0)
    x = torch.randn(5, 8, 4)
    steps, pooled = TemporalMining(4, 16, heads=4).eval()(x)
    assert steps.shape == (5, 8, 16) and pooled.shape == (5, 16)
    assert torch.equal(pooled, steps[:, -1])
    model = TemporalMining(4, 16, pool='mean').eval()
    steps, pooled = model(x)
    assert torch.allclose(pooled, steps.mean(dim=1))
    empty_steps, empty_pooled = model(torch.empty(0, 8, 4))
    assert empty_steps.shape == (0, 8, 16) and empty_pooled.shape == (0, 16)


@pytest.mark.parametrize('pool', ['last', 'mean'])
def test_padded_steps_do_not_leak(pool):
    torch.manual_seed(0)
    model = TemporalMining(4, 8, heads=2, pool=pool).eval()
    x, mask = padded_input()
    steps, pooled = model(x, mask)
    noisy = x.clone()
    noisy[~mask] = torch.randn(int((~mask).sum()), 4) * 100
    noisy[1, 0] = float('nan')
    steps2, pooled2 = model(noisy, mask)
    assert torch.equal(steps, steps2) and torch.equal(pooled, pooled2)
    assert (steps[~mask] == 0).all()
    # Without the mask the padded values do change the valid steps.
    assert not torch.allclose(model(x)[0][mask], model(noisy.nan_to_num())[0]
                              [mask])
    if pool == 'last':
        gap_last = torch.tensor([5, 5, 5])
        assert torch.equal(pooled, steps[torch.arange(3), gap_last])
    else:
        expected = steps.sum(1) / mask.sum(1, keepdim=True)
        assert torch.allclose(pooled, expected)


def test_last_valid_step_pooling_with_trailing_padding():
    torch.manual_seed(0)
    model = TemporalMining(4, 8, heads=2).eval()
    x, mask = padded_input()
    mask[0, 4:] = False
    steps, pooled = model(x, mask)
    assert torch.equal(pooled[0], steps[0, 3])


def test_bad_input_raises():
    model = TemporalMining(4, 8, heads=2, max_len=6)
    x, mask = padded_input()
    mask[0] = False
    with pytest.raises(ValueError, match=r'agents \[0\] have no valid step'):
        model(x, mask)
    with pytest.raises(ValueError, match='bool tensor of shape'):
        model(x, mask[:, :3])
    with pytest.raises(ValueError, match='exceed max_len=6'):
        model(torch.randn(2, 7, 4))
    with pytest.raises(ValueError, match=r'\[N, T, F\]'):
        model(torch.randn(2, 4))
    with pytest.raises(ValueError, match='divisible by heads'):
        TemporalMining(4, 10, heads=4)
    with pytest.raises(ValueError, match='pool must be one of'):
        TemporalMining(4, 8, pool='max')


def test_sinusoidal_encoding():
    pe = sinusoidal_encoding(10, 5)
    assert pe.shape == (10, 5)
    assert torch.allclose(pe[0], torch.tensor([0., 1., 0., 1., 0.]))
    assert math.isclose(pe[3, 2].item(), math.sin(3 / 10000**(2 / 5)),
                        rel_tol=1e-5)
    assert math.isclose(pe[3, 3].item(), math.cos(3 / 10000**(2 / 5)),
                        rel_tol=1e-5)


def test_gradgradcheck():
    torch.manual_seed(0)
    model = TemporalMining(2, 4, heads=2, num_layers=1).double()
    x, mask = padded_input(n=3, t=4, f=2)
    x = x.double().requires_grad_()

    def run(x):
        steps, pooled = model(x, mask)
        return steps.sum(-1), pooled

    assert torch.autograd.gradcheck(run, (x, ))
    assert torch.autograd.gradgradcheck(run, (x, ))


def test_functional_call_second_order():
    torch.manual_seed(0)
    model = TemporalMining(4, 8, heads=2)
    x, mask = padded_input()
    params = dict(model.named_parameters())
    out = functional_call(model, params, (x, mask))
    assert torch.equal(out[1], model(x, mask)[1])
    # MAML-style step: gradient of a loss at adapted parameters.
    grads = torch.autograd.grad(out[1].pow(2).sum(), list(params.values()),
                                create_graph=True)
    fast = {k: v - 0.1 * g for (k, v), g in zip(params.items(), grads)}
    meta_loss = functional_call(model, fast, (x, mask))[1].pow(2).sum()
    meta_grad = torch.autograd.grad(meta_loss, params['lin.weight'])[0]
    assert torch.isfinite(meta_grad).all() and meta_grad.abs().sum() > 0


def test_repr_and_reset_parameters():
    model = TemporalMining(4, 8, heads=2, num_layers=3)
    assert repr(model) == ("TemporalMining(4, 8, heads=2, num_layers=3, "
                           "pool='last')")
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
    model.reset_parameters()
    assert model.lin.weight.abs().sum() > 0
    for layer in model.layers:
        assert layer.qkv.weight.abs().sum() > 0
        assert layer.ffn2.weight.abs().sum() > 0
        assert torch.equal(layer.norm1.weight, torch.ones(8))


@pytest.mark.parametrize('masked', [False, True])
def test_agent_chunks_do_not_change_the_output(monkeypatch, masked):
    from metatra_pyg.nn import temporal_mining
    torch.manual_seed(0)
    model = TemporalMining(3, 8, heads=2, num_layers=2).eval()
    x = torch.randn(7, 5, 3)
    mask = torch.rand(7, 5) > 0.3 if masked else None
    if masked:
        mask[:, 0] = True
    expected = model(x, mask)
    monkeypatch.setattr(temporal_mining, 'AGENT_CHUNK', 2)
    for out, ref in zip(model(x, mask), expected):
        assert torch.allclose(out, ref, atol=1e-6)
