import pytest
import torch

from metatra_pyg.nn import FlowDecoder, flow_loss
from metatra_pyg.nn.flow_decoder import time_code

OBS, PRED = 5, 4


def decoder(**kwargs):
    torch.manual_seed(0)
    return FlowDecoder(8, 16, OBS, PRED, **kwargs)


def inputs(n=6):
    g = torch.Generator().manual_seed(1)
    past = torch.cumsum(torch.randn(n, OBS, 2, generator=g), dim=1)
    return torch.randn(n, 8, generator=g), past


def test_shapes_repr_and_reproducible_samples():
    net = decoder()
    h, past = inputs()
    a = net.sample(h, past, 7, torch.Generator().manual_seed(3))
    b = net.sample(h, past, 7, torch.Generator().manual_seed(3))
    assert a.shape == (7, 6, PRED, 2) and torch.equal(a, b)
    assert repr(net) == 'FlowDecoder(8, 16, steps=10)'
    assert time_code(torch.zeros(3, 2)).shape == (3, 2, 16)


def test_a_zero_field_gives_the_noise_around_constant_velocity():
    net = decoder(steps=4)
    torch.nn.init.zeros_(net.field.lins[-1].weight)
    torch.nn.init.zeros_(net.field.lins[-1].bias)
    h, past = inputs()
    out = net.sample(h, past, 3, torch.Generator().manual_seed(5))
    noise = torch.randn(3, 6, 2 * PRED,
                        generator=torch.Generator().manual_seed(5))
    cv = net.constant_velocity(past)
    assert torch.allclose(out, cv + noise.view(3, 6, PRED, 2), atol=1e-6)
    step = past[:, -1] - past[:, -2]
    assert torch.allclose(cv[:, 0], past[:, -1] + step)


def test_translation_of_the_track_translates_the_samples():
    net = decoder()
    h, past = inputs()
    shift = torch.tensor([4.0, -1.0])
    g = [torch.Generator().manual_seed(2) for _ in range(2)]
    assert torch.allclose(net.sample(h, past + shift, 4, g[0]),
                          net.sample(h, past, 4, g[1]) + shift, atol=1e-5)


def test_training_fits_a_fixed_future():
    # One future per agent: the flow learns to carry any noise to it.
    net = decoder(steps=20)
    h, past = inputs(8)
    target = net.constant_velocity(past) + torch.tensor([0.5, -0.3])
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    torch.manual_seed(0)
    for _ in range(400):
        loss = flow_loss(net, h, past, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    out = net.sample(h, past, 16, torch.Generator().manual_seed(1))
    assert (out - target).norm(dim=-1).mean() < 0.25


def test_twice_differentiable():
    net = decoder().double()
    h, past = (x.double() for x in inputs(3))
    target = torch.randn(3, PRED, 2, dtype=torch.float64)
    torch.manual_seed(0)
    grads = torch.autograd.grad(flow_loss(net, h, past, target),
                                tuple(net.parameters()), create_graph=True)
    second = torch.autograd.grad(sum(g.pow(2).sum() for g in grads),
                                 net.field.lins[0].weight)[0]
    assert torch.isfinite(second).all() and second.abs().sum() > 0


def test_bad_input_is_a_one_line_error():
    net = decoder()
    h, past = inputs()
    with pytest.raises(ValueError, match='features must have shape'):
        net.sample(h[:, :2], past, 2)
    with pytest.raises(ValueError, match='observed trajectory'):
        net.sample(h, past[:, :1], 2)
    with pytest.raises(ValueError, match='k must be'):
        net.sample(h, past, 0)
    with pytest.raises(ValueError, match='steps'):
        FlowDecoder(8, 16, OBS, PRED, steps=0)
