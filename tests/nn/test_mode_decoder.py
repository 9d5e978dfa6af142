import pytest
import torch

from metatra_pyg.nn import (ModeDecoder, ModeOutput, best_mode, mode_loss,
                            ranked_modes)
from metatra_pyg.nn import mode_decoder

OBS, PRED, K = 5, 4, 6


def decoder(**kwargs):
    torch.manual_seed(0)
    return ModeDecoder(8, 16, OBS, PRED, num_modes=K, heads=2, **kwargs)


def inputs(n=7):
    g = torch.Generator().manual_seed(1)
    past = torch.cumsum(torch.randn(n, OBS, 2, generator=g), dim=1)
    return torch.randn(n, 8, generator=g), past


def test_shapes_and_repr():
    out = decoder()(*inputs())
    assert out.future.shape == (K, 7, PRED, 2)
    assert out.logits.shape == (7, K)
    assert repr(decoder()) == 'ModeDecoder(8, 16, num_modes=6, mixer=True)'


def test_zero_heads_give_constant_velocity():
    net = decoder()
    for head in (net.endpoint, net.path.lins[-1]):
        torch.nn.init.zeros_(head.weight)
        torch.nn.init.zeros_(head.bias)
    h, past = inputs()
    out = net(h, past)
    step = past[:, -1] - past[:, -2]
    cv = past[:, -1:] + step.unsqueeze(1) * torch.arange(
        1, PRED + 1).view(1, -1, 1)
    assert torch.allclose(out.future, cv.expand(K, -1, -1, -1), atol=1e-5)


def test_endpoint_is_set_by_the_endpoint_head_alone():
    net = decoder()
    h, past = inputs()
    base = net(h, past).future[..., -1, :]
    torch.nn.init.normal_(net.path.lins[-1].weight)
    assert torch.allclose(net(h, past).future[..., -1, :], base, atol=1e-5)


def test_translation_of_the_track_translates_the_hypotheses():
    net = decoder()
    h, past = inputs()
    shift = torch.tensor([3.0, -2.0])
    a, b = net(h, past), net(h, past + shift)
    assert torch.allclose(b.future, a.future + shift, atol=1e-5)
    assert torch.allclose(b.logits, a.logits, atol=1e-5)


def test_deterministic_and_chunked_equals_whole(monkeypatch):
    net = decoder()
    h, past = inputs(9)
    whole = net(h, past)
    assert torch.equal(net(h, past).future, whole.future)
    monkeypatch.setattr(mode_decoder, 'AGENT_CHUNK', 2)
    chunked = net(h, past)
    assert torch.allclose(chunked.future, whole.future, atol=1e-6)
    assert torch.allclose(chunked.logits, whole.logits, atol=1e-6)


def test_refinement_corrects_the_proposals():
    net = decoder(refine=True)
    assert repr(net) == ('ModeDecoder(8, 16, num_modes=6, mixer=True, '
                         'refine=True)')
    h, past = inputs()
    out = net(h, past)
    assert out.proposal.shape == out.future.shape == (K, 7, PRED, 2)
    assert decoder()(h, past).proposal is None
    # A zero correction head leaves the proposals as they are.
    head = net.correction.lins[-1]
    torch.nn.init.zeros_(head.weight)
    torch.nn.init.zeros_(head.bias)
    out = net(h, past)
    assert torch.equal(out.future, out.proposal)
    shift = torch.tensor([3.0, -2.0])
    moved = net(h, past + shift)
    assert torch.allclose(moved.future, out.future + shift, atol=1e-5)
    assert torch.allclose(moved.logits, out.logits, atol=1e-5)


def test_refined_loss_adds_the_proposals_winner_error():
    future = torch.zeros(3, 2, PRED, 2)
    proposal = future + 1.0
    logits = torch.zeros(2, 3)
    target = torch.zeros(2, PRED, 2)
    plain = mode_loss(ModeOutput(future, logits), target)
    refined = mode_loss(ModeOutput(future, logits, proposal), target)
    # The proposals are 2 ** 0.5 from the truth at every step: ADE + FDE.
    assert torch.isclose(refined - plain, torch.tensor(2 * 2 ** 0.5))


def test_hypotheses_differ_at_initialisation():
    out = decoder()(*inputs())
    ends = out.future[:, :, -1]  # [K, N, 2]
    assert (ends - ends.mean(0)).norm(dim=-1).mean() > 1e-2


def test_best_mode_and_ranking():
    future = torch.zeros(3, 2, PRED, 2)
    future[1, 0] += 1.0
    future[2, 1] += 1.0
    target = torch.ones(2, PRED, 2)
    assert best_mode(future, target).tolist() == [1, 2]
    logits = torch.tensor([[0.0, 2.0, 1.0], [5.0, -1.0, 0.0]])
    top = ranked_modes(ModeOutput(future, logits), 2)
    assert torch.equal(top[0, 0], future[1, 0])
    assert torch.equal(top[1, 0], future[2, 0])
    assert torch.equal(top[0, 1], future[0, 1])
    assert torch.equal(top[1, 1], future[2, 1])
    with pytest.raises(ValueError, match='between 1 and'):
        ranked_modes(ModeOutput(future, logits), 4)


def test_only_the_winner_gets_a_regression_gradient():
    future = torch.zeros(3, 2, PRED, 2, requires_grad=True)
    target = torch.zeros(2, PRED, 2)
    target[0] += 1.0
    target[1] += 0.02
    with torch.no_grad():
        future[1, 0] += 0.9  # the winner of agent 0
        future[1, 1] -= 0.5
        future[2, 1] += 0.1  # not the winner of agent 1 (mode 0 is)
    logits = torch.zeros(2, 3, requires_grad=True)
    mode_loss(ModeOutput(future, logits), target).backward()
    grad = future.grad.abs().sum(dim=(2, 3))
    assert grad[1, 0] > 0 and grad[0, 1] > 0
    assert grad[0, 0] == 0 and grad[2, 0] == 0
    assert grad[1, 1] == 0 and grad[2, 1] == 0
    # The winner's label raises its score.
    assert logits.grad[0, 1] < 0 and logits.grad[1, 0] < 0


def test_loss_value():
    future = torch.zeros(2, 1, 2, 2)
    future[1] += torch.tensor([3.0, 4.0])
    target = torch.zeros(1, 2, 2)
    logits = torch.zeros(1, 2)
    loss = mode_loss(ModeOutput(future, logits), target, score_weight=0.5)
    expected = 0.0 + 0.5 * torch.log(torch.tensor(2.0))
    assert torch.allclose(loss, expected)


def test_training_lowers_the_loss():
    net = decoder()
    h, past = inputs(16)
    target = past[:, -1:] + torch.randn(16, PRED, 2,
                                        generator=torch.Generator()
                                        .manual_seed(3)).cumsum(1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    first = mode_loss(net(h, past), target).item()
    for _ in range(60):
        loss = mode_loss(net(h, past), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.5 * first


@pytest.mark.parametrize('refine', [False, True])
def test_twice_differentiable(refine):
    net = decoder(refine=refine).double()
    h, past = inputs(3)
    h, past = h.double(), past.double()
    target = torch.randn(3, PRED, 2, dtype=torch.float64)
    params = tuple(p for p in net.parameters())
    grads = torch.autograd.grad(mode_loss(net(h, past), target), params,
                                create_graph=True)
    total = sum(g.pow(2).sum() for g in grads)
    second = torch.autograd.grad(total, net.queries)[0]
    assert torch.isfinite(second).all() and second.abs().sum() > 0


def test_bad_shapes_are_one_line_errors():
    net = decoder()
    h, past = inputs()
    with pytest.raises(ValueError, match=r'features must have shape'):
        net(h[:, :3], past)
    with pytest.raises(ValueError, match=r'observed trajectory must have'):
        net(h, past[:, :2])
    with pytest.raises(ValueError, match='heads'):
        ModeDecoder(8, 15, OBS, PRED, heads=2)
    with pytest.raises(ValueError, match='obs_len'):
        ModeDecoder(8, 16, 1, PRED)
