import pytest
import torch
from torch.autograd import gradgradcheck
from torch.func import functional_call

from metatra_pyg.nn.residual_decoder import ResidualDecoder

H, D, OBS, PRED = 5, 3, 4, 6


def make_decoder(num_stages=2, dtype=torch.float32, seed=0,
                 extrapolation='position'):
    torch.manual_seed(seed)
    return ResidualDecoder(H, D, hidden_channels=8, obs_len=OBS,
                           pred_len=PRED, num_stages=num_stages,
                           encoder_channels=4,
                           extrapolation=extrapolation).to(dtype)


def inputs(n=7, k=3, seed=1):
    gen = torch.Generator().manual_seed(seed)
    return (torch.randn(n, H, generator=gen),
            torch.randn(k, n, D, generator=gen),
            torch.randn(n, OBS, 2, generator=gen) * 3)


def zero_output(stage):
    last = stage.decoder.lins[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)


def test_output_shapes():
    h, z, past = inputs()
    out = make_decoder()(h, z, past)
    assert out.future.shape == (3, 7, PRED, 2)
    assert out.past.shape == (3, 7, OBS, 2)


def test_unbatched_latent_equals_one_sample():
    decoder = make_decoder()
    h, z, past = inputs(k=1)
    single = decoder(h, z[0], past)
    assert single.future.shape == (7, PRED, 2)
    assert single.past.shape == (7, OBS, 2)
    batched = decoder(h, z, past)
    assert torch.allclose(single.future, batched.future[0])
    assert torch.allclose(single.past, batched.past[0])


def test_samples_are_decoded_independently():
    decoder = make_decoder()
    h, z, past = inputs(k=3)
    together = decoder(h, z, past)
    for k in range(3):
        alone = decoder(h, z[k], past)
        assert torch.allclose(together.future[k], alone.future, atol=1e-6)
        assert torch.allclose(together.past[k], alone.past, atol=1e-6)


def test_zero_output_is_the_constant_position_guess():
    decoder = make_decoder()
    for stage in decoder.stages:
        zero_output(stage)
    h, z, past = inputs()
    out = decoder(h, z, past)
    last = past[:, -1:]
    assert torch.allclose(out.future, last.expand(3, -1, PRED, -1))
    assert torch.allclose(out.past, last.expand(3, -1, OBS, -1))


def test_zero_output_of_velocity_extrapolation_is_constant_velocity():
    decoder = make_decoder(extrapolation='velocity')
    for stage in decoder.stages:
        zero_output(stage)
    h, z, past = inputs()
    out = decoder(h, z, past)
    last, step = past[:, -1], past[:, -1] - past[:, -2]
    steps = torch.arange(1, PRED + 1, dtype=past.dtype).view(-1, 1)
    expected = last[:, None] + steps * step[:, None]  # [N, PRED, 2]
    assert torch.allclose(out.future, expected.expand(3, -1, -1, -1),
                          atol=1e-5)
    assert torch.allclose(out.past, last[:, None].expand(3, -1, OBS, -1))


def test_velocity_extrapolation_adds_the_last_step_to_every_step():
    # Same weights, both extrapolations: the futures differ by t * v.
    h, z, past = inputs()
    a = make_decoder()(h, z, past)
    b = make_decoder(extrapolation='velocity')(h, z, past)
    step = past[:, -1] - past[:, -2]
    t = torch.arange(1, PRED + 1, dtype=past.dtype).view(-1, 1)
    assert torch.allclose(b.future - a.future, t * step[:, None], atol=1e-5)
    assert torch.equal(a.past, b.past)


def test_bad_extrapolation_raises():
    with pytest.raises(ValueError, match='extrapolation must be one of'):
        ResidualDecoder(H, D, 8, OBS, PRED, extrapolation='accel')
    with pytest.raises(ValueError, match='obs_len >= 2'):
        ResidualDecoder(H, D, 8, 1, PRED, extrapolation='velocity')


def test_future_cumulates_displacements_from_the_last_position():
    decoder = make_decoder(num_stages=1)
    h, z, past = inputs()
    steps = decoder.stages[0](h, z, past - past[:, -1:]).future
    out = decoder(h, z, past)
    assert torch.allclose(out.future[:, :, 0], past[:, -1] + steps[:, :, 0])
    assert torch.allclose(out.future[:, :, 1:] - out.future[:, :, :-1],
                          steps[:, :, 1:], atol=1e-5)


def test_second_stage_corrects_the_first_from_the_residual():
    decoder = make_decoder()
    h, z, past = inputs()
    last = past[:, -1:]
    local = past - last
    first = decoder.stages[0](h, z, local)

    seen = {}
    decoder.stages[1].register_forward_pre_hook(
        lambda module, args: seen.update(residual=args[2]))
    out = decoder(h, z, past)
    assert torch.allclose(seen['residual'], local - first.past)

    second = decoder.stages[1](h, z, local - first.past)
    assert torch.allclose(out.past, last + first.past + second.past)
    assert torch.allclose(
        out.future, last + torch.cumsum(first.future + second.future, -2))


def test_silent_second_stage_leaves_the_first_stage_result():
    two = make_decoder(num_stages=2)
    zero_output(two.stages[1])
    one = make_decoder(num_stages=1)
    one.stages[0].load_state_dict(two.stages[0].state_dict())
    h, z, past = inputs()
    assert torch.allclose(two(h, z, past).future, one(h, z, past).future)
    assert torch.allclose(two(h, z, past).past, one(h, z, past).past)


def test_translation_equivariant():
    decoder = make_decoder()
    h, z, past = inputs()
    shift = torch.tensor([10.0, -4.0])
    moved, out = decoder(h, z, past + shift), decoder(h, z, past)
    assert torch.allclose(moved.future, out.future + shift, atol=1e-5)
    assert torch.allclose(moved.past, out.past + shift, atol=1e-5)


def test_deterministic_under_a_seed():
    h, z, past = inputs()
    first = make_decoder(seed=5)(h, z, past).future
    assert torch.equal(first, make_decoder(seed=5)(h, z, past).future)
    assert not torch.equal(first, make_decoder(seed=6)(h, z, past).future)


def test_bad_shapes_raise():
    decoder = make_decoder()
    h, z, past = inputs()
    with pytest.raises(ValueError, match=r'features .* \[N, 5\]'):
        decoder(h[:, :4], z, past)
    with pytest.raises(ValueError, match=r'latent codes .* \[K, 7, 3\]'):
        decoder(h, z[:, :6], past)
    with pytest.raises(ValueError,
                       match=r'observed trajectory .* \[7, 4, 2\]'):
        decoder(h, z, past[:, :3])
    with pytest.raises(ValueError, match='num_stages'):
        ResidualDecoder(H, D, 8, OBS, PRED, num_stages=0)


def test_reset_parameters_reinitialises():
    decoder = make_decoder()
    before = [p.clone() for p in decoder.parameters()]
    decoder.reset_parameters()
    assert all(not torch.equal(a, b)
               for a, b in zip(before, decoder.parameters()))


def test_twice_differentiable_under_functional_call():
    torch.manual_seed(0)
    decoder = ResidualDecoder(2, 2, hidden_channels=3, obs_len=3, pred_len=2,
                              encoder_channels=2).double()
    names = [n for n, _ in decoder.named_parameters()]
    params = tuple(p.detach().clone().requires_grad_()
                   for _, p in decoder.named_parameters())
    h = torch.randn(2, 2, dtype=torch.float64)
    z = torch.randn(2, 2, 2, dtype=torch.float64)
    past = torch.randn(2, 3, 2, dtype=torch.float64)

    def objective(*values):
        out = functional_call(decoder, dict(zip(names, values)), (h, z, past))
        return (out.future**2).mean() + (out.past**2).mean()

    assert gradgradcheck(objective, params, fast_mode=True)


def test_agent_chunks_do_not_change_the_output(monkeypatch):
    from metatra_pyg.nn import residual_decoder
    torch.manual_seed(0)
    decoder = ResidualDecoder(6, 3, 10, obs_len=4, pred_len=5)
    h, z, past = torch.randn(7, 6), torch.randn(4, 7, 3), torch.randn(7, 4, 2)
    expected = decoder(h, z, past)
    monkeypatch.setattr(residual_decoder, 'DECODE_ROWS', 8)  # 2 agents
    out = decoder(h, z, past)
    assert torch.allclose(out.future, expected.future, atol=1e-6)
    assert torch.allclose(out.past, expected.past, atol=1e-6)
