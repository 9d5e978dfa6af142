r"""Per-agent coordinate frames: the input frames of MetaTra's recipe.

A scene graph stores positions relative to the scene origin
(:mod:`metatra_pyg.data.scene`). A predictor may instead look at each agent
in a frame of its own:

* :obj:`"scene"`: the stored frame (no change);
* :obj:`"agent"`: translated to the agent's last observed position;
* :obj:`"heading"`: translated likewise and rotated so that the agent's
  heading points along :obj:`+x`. The heading (:obj:`heading`) is the last
  observed displacement (:obj:`"last"`: an agent whose last step is shorter
  than :obj:`min_speed` keeps the scene's orientation), or the last
  displacement longer than :obj:`min_speed` (:obj:`"last_moving"`: only an
  agent that never moves while observed keeps the scene's orientation, so a
  rotated scene gives rotated frames for every agent that moved);
* :obj:`"heading_speed"`: the heading frame divided by the agent's mean
  observed step length (at least :obj:`min_step`), so that fast and slow
  walkers look alike (a frame against speed shifts between domains).

A frame is an origin :obj:`[N, 2]` and a basis :obj:`[N, 2, 2]` (a rotation,
scaled in the speed frame) acting on row vectors,
:obj:`local = (p - origin) @ basis`; :func:`from_frame` inverts
:func:`to_frame` exactly up to floating point, so predictions made in a local
frame go back to the scene frame without loss. Displacements (velocities) are
mapped by the basis but not translated (:func:`rotate`).
"""
from typing import Tuple

import torch
from torch import Tensor

INPUT_FRAMES = ('scene', 'agent', 'heading', 'heading_speed')

#: Which displacement gives the heading of the heading frames.
HEADINGS = ('last', 'last_moving')


def agent_frames(past: Tensor, frame: str, min_speed: float = 1e-4,
                 min_step: float = 0.2,
                 heading: str = 'last') -> Tuple[Tensor, Tensor]:
    r"""The frame of every agent from its observed positions.

    Args:
        past (Tensor): Observed positions, shape :obj:`[N, T, 2]`,
            :obj:`T >= 2`.
        frame (str): One of :obj:`INPUT_FRAMES`.
        min_speed (float): Displacements per step shorter than this give no
            heading. (default: :obj:`1e-4`)
        min_step (float): Smallest step length the speed frame divides by
            (in the input's unit; 0.2 m per 0.4 s step is 0.5 m/s).
            (default: :obj:`0.2`)
        heading (str): One of :obj:`HEADINGS` (see the module docstring).
            (default: :obj:`"last"`)

    Returns:
        Tuple[Tensor, Tensor]: Origins :obj:`[N, 2]` and bases
        :obj:`[N, 2, 2]`.
    """
    if frame not in INPUT_FRAMES:
        raise ValueError(f'frame must be one of {INPUT_FRAMES} (got '
                         f'{frame!r})')
    if heading not in HEADINGS:
        raise ValueError(f'heading must be one of {HEADINGS} (got '
                         f'{heading!r})')
    n = past.size(0)
    eye = torch.eye(2, dtype=past.dtype, device=past.device).expand(n, 2, 2)
    if frame == 'scene':
        return past.new_zeros(n, 2), eye
    origin = past[:, -1]
    if frame == 'agent':
        return origin, eye
    step = past[:, -1] - past[:, -2]
    if heading == 'last_moving':
        steps = past[:, 1:] - past[:, :-1]  # [N, T - 1, 2]
        moved = steps.norm(dim=-1) > min_speed
        order = torch.arange(1, steps.size(1) + 1, device=past.device)
        last = (moved * order).argmax(dim=1)  # 0 when the agent never moved
        step = steps[torch.arange(n, device=past.device), last]
    length = step.norm(dim=-1, keepdim=True)
    moving = length > min_speed
    unit = torch.where(moving, step / length.clamp_min(min_speed),
                       step.new_tensor([1.0, 0.0]))
    c, s = unit[:, 0], unit[:, 1]
    # Row vectors: [c, s] @ [[c, -s], [s, c]] = [1, 0].
    rotation = torch.stack([torch.stack([c, -s], -1),
                            torch.stack([s, c], -1)], dim=-2)
    if frame == 'heading_speed':
        step_length = (past[:, 1:] - past[:, :-1]).norm(dim=-1).mean(dim=1)
        rotation = rotation / step_length.clamp_min(min_step).view(-1, 1, 1)
    return origin, rotation


def rotate(vec: Tensor, basis: Tensor) -> Tensor:
    r"""Maps vectors :obj:`[..., N, S, 2]` by per-agent bases
    :obj:`[N, 2, 2]` (no translation)."""
    return vec @ basis


def to_frame(pos: Tensor, origin: Tensor, basis: Tensor) -> Tensor:
    r"""Positions :obj:`[..., N, S, 2]` in the frames :obj:`(origin [N, 2],
    basis [N, 2, 2])`."""
    return (pos - origin.unsqueeze(-2)) @ basis


def from_frame(local: Tensor, origin: Tensor, basis: Tensor) -> Tensor:
    r"""The inverse of :func:`to_frame`: positions :obj:`[..., N, S, 2]`
    back in the scene frame. A basis is a rotation times a positive scale
    :obj:`1 / s`, so its inverse is :obj:`s^2` times its transpose."""
    scale2 = basis[:, 0].pow(2).sum(dim=-1).view(-1, 1, 1)
    return local @ (basis.transpose(-1, -2) / scale2) + origin.unsqueeze(-2)
