import math

import pytest
import torch

from metatra_pyg.data.frames import (agent_frames, from_frame, rotate,
                                     to_frame)


def tracks(n=5, t=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.cumsum(torch.randn(n, t, 2, generator=g), dim=1)


def test_scene_frame_is_the_identity():
    past = tracks()
    origin, rot = agent_frames(past, 'scene')
    assert torch.equal(to_frame(past, origin, rot), past)


def test_agent_frame_puts_the_last_position_at_zero():
    past = tracks()
    local = to_frame(past, *agent_frames(past, 'agent'))
    assert torch.allclose(local[:, -1], torch.zeros(5, 2))
    assert torch.allclose(local - local[:, -1:], past - past[:, -1:])


def test_heading_frame_points_the_last_step_along_x():
    past = tracks()
    origin, rot = agent_frames(past, 'heading')
    local = to_frame(past, origin, rot)
    step = local[:, -1] - local[:, -2]
    assert torch.allclose(step[:, 1], torch.zeros(5), atol=1e-5)
    assert (step[:, 0] > 0).all()
    assert torch.allclose(rot @ rot.transpose(-1, -2),
                          torch.eye(2).expand(5, 2, 2), atol=1e-6)
    # Exactly undone, also with a sample dimension in front.
    future = torch.randn(3, 5, 4, 2)
    back = from_frame(to_frame(future, origin, rot), origin, rot)
    assert torch.allclose(back, future, atol=1e-5)
    vel = torch.randn(5, 4, 2)
    assert torch.allclose(rotate(rotate(vel, rot), rot.transpose(-1, -2)),
                          vel, atol=1e-6)


def test_standing_agents_keep_the_scene_orientation():
    past = torch.zeros(2, 4, 2)
    past[1, :, 0] = torch.arange(4.0)
    _, rot = agent_frames(past, 'heading')
    assert torch.equal(rot[0], torch.eye(2))
    assert torch.allclose(rot[1], torch.eye(2))
    assert torch.isfinite(rot).all()


def test_heading_frame_is_rotation_invariant():
    past = tracks()
    a = math.radians(37)
    turn = torch.tensor([[math.cos(a), math.sin(a)],
                         [-math.sin(a), math.cos(a)]])
    local = to_frame(past, *agent_frames(past, 'heading'))
    turned = past @ turn + torch.tensor([3.0, -1.0])
    assert torch.allclose(to_frame(turned, *agent_frames(turned, 'heading')),
                          local, atol=1e-4)


def test_unknown_frame():
    with pytest.raises(ValueError, match='frame must be one of'):
        agent_frames(tracks(), 'world')


def test_speed_frame_divides_by_the_mean_step_and_is_undone():
    past = tracks() * 3.0
    origin, basis = agent_frames(past, 'heading_speed', min_step=0.2)
    local = to_frame(past, origin, basis)
    step = (local[:, 1:] - local[:, :-1]).norm(dim=-1).mean(dim=1)
    assert torch.allclose(step, torch.ones(5), atol=1e-5)
    future = torch.randn(3, 5, 4, 2)
    back = from_frame(to_frame(future, origin, basis), origin, basis)
    assert torch.allclose(back, future, atol=1e-4)
    # Scaling the scene leaves the local view unchanged.
    o2, b2 = agent_frames(past * 2.5, 'heading_speed', min_step=0.2)
    assert torch.allclose(to_frame(past * 2.5, o2, b2), local, atol=1e-4)
    # Slow agents are divided by the minimum step only.
    slow = torch.zeros(1, 4, 2)
    slow[0, :, 0] = 0.01 * torch.arange(4.0)
    _, b = agent_frames(slow, 'heading_speed', min_step=0.2)
    assert torch.allclose(b[0], torch.eye(2) / 0.2)


def test_last_moving_heading_skips_a_final_standstill():
    # Agent 0 walks along y, then stands for its last two steps; agent 1
    # never moves; agent 2 walks along x to the end.
    past = torch.zeros(3, 5, 2)
    past[0, :, 1] = torch.tensor([0.0, 1.0, 2.0, 2.0, 2.0])
    past[2, :, 0] = torch.arange(5.0)
    _, last = agent_frames(past, 'heading')
    _, moving = agent_frames(past, 'heading', heading='last_moving')
    assert torch.equal(last[0], torch.eye(2))  # the old rule
    step = torch.tensor([0.0, 1.0]) @ moving[0]
    assert torch.allclose(step, torch.tensor([1.0, 0.0]), atol=1e-6)
    assert torch.equal(moving[1], torch.eye(2))
    assert torch.allclose(moving[2], last[2])


def test_last_moving_heading_is_rotation_invariant_for_standing_agents():
    past = tracks()
    past[:, -3:] = past[:, -3:-2]  # everyone stands for the last steps
    a = math.radians(-53)
    turn = torch.tensor([[math.cos(a), math.sin(a)],
                         [-math.sin(a), math.cos(a)]])
    turned = past @ turn + torch.tensor([1.0, 2.0])
    local = to_frame(past, *agent_frames(past, 'heading',
                                         heading='last_moving'))
    again = to_frame(turned, *agent_frames(turned, 'heading',
                                           heading='last_moving'))
    assert torch.allclose(again, local, atol=1e-4)
    with pytest.raises(ValueError, match='heading must be one of'):
        agent_frames(past, 'heading', heading='first')
