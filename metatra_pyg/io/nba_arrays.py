r"""The NBA array forms of GroupNet and LED, as tracks tables.

GroupNet's ``train.npy`` / ``test.npy``, shape ``[N, 15, 11, 2]`` (5 + 10
steps of 10 SportVU moments, 0.4 s; agents 0-4 and 5-9 are the two teams in
SportVU's moment order, 10 the ball; feet, which GroupNet's loader divides by
94/28 and calls meters), and LED's ``past.npy`` ``[N, 11, 10, 2]`` +
``future.npy`` ``[N, 11, 20, 2]`` (0.2 s, already divided by 94/28). Both
are converted to meters.
"""
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.sports import BALL_ID, FEET_TO_METERS, PLAYERS_PER_TEAM


@dataclass(frozen=True)
class ArrayFormat:
    r"""How an NBA array form stores its scenes.

    Attributes:
        obs_len (int): Observed steps of a scene.
        pred_len (int): Predicted steps.
        dt (float): Seconds per step.
        to_meters (float): Factor from the stored unit to meters.
        files (Tuple[str, ...]): File names; ``{split}`` is filled in.
        where (str): Where users obtain the files.
    """
    obs_len: int
    pred_len: int
    dt: float
    to_meters: float
    files: Tuple[str, ...]
    where: str


ARRAY_FORMATS = {
    'groupnet': ArrayFormat(
        5, 10, 0.4, FEET_TO_METERS, ('{split}.npy', ),
        "GroupNet's datasets/nba/train.npy and test.npy "
        "(github.com/MediaBrain-SJTU/GroupNet; its datasets/nba/"
        "generate_dataset.py builds them from the SportVU game logs of "
        "github.com/linouk23/NBA-Player-Movements)"),
    'led': ArrayFormat(
        10, 20, 0.2, 94 / 28 * FEET_TO_METERS, ('past.npy', 'future.npy'),
        "LED's past/future tensors (github.com/MediaBrain-SJTU/LED: the "
        "past_traj/future_traj its NBA loader yields, e.g. visualization/"
        "data/past.pt and future.pt), saved with numpy.save"),
}


def _load_array(path: str, shape: Tuple[Optional[int], ...]) -> np.ndarray:
    arr = np.load(path)
    if arr.ndim != len(shape) or any(
            s is not None and a != s for a, s in zip(arr.shape, shape)):
        want = ', '.join('N' if s is None else str(s) for s in shape)
        raise TrackFormatError(f'array of shape {list(arr.shape)}, expected '
                               f'[{want}]', path)
    return arr.astype(np.float64)


def read_nba_arrays(paths: Sequence[str], fmt: str) -> List[Tracks]:
    r"""Reads GroupNet's or LED's arrays into one tracks table per scene.

    Args:
        paths (Sequence[str]): GroupNet: the :obj:`[N, 15, 11, 2]` array;
            LED: the :obj:`[N, 11, 10, 2]` past and :obj:`[N, 11, 20, 2]`
            future arrays.
        fmt (str): :obj:`"groupnet"` or :obj:`"led"`.

    Returns:
        List[Tracks]: Per scene, 11 agents (players 0-9, team 0 for 0-4 and 1
        for 5-9, and the ball as id :data:`BALL_ID`) at frames
        :obj:`0 .. T-1`, in meters; :obj:`line` is the 1-based scene index.
    """
    spec = ARRAY_FORMATS[fmt]
    steps = spec.obs_len + spec.pred_len
    if fmt == 'groupnet':
        pos = _load_array(paths[0], (None, steps, 11, 2)).transpose(0, 2, 1, 3)
    else:
        past = _load_array(paths[0], (None, 11, spec.obs_len, 2))
        future = _load_array(paths[1], (None, 11, spec.pred_len, 2))
        if len(past) != len(future):
            raise TrackFormatError(f'{len(past)} past scenes but '
                                   f'{len(future)} future scenes in '
                                   f'{paths[1]}', paths[0])
        pos = np.concatenate([past, future], axis=2)
    agent = np.r_[np.arange(10), BALL_ID]
    team = {a: int(a >= PLAYERS_PER_TEAM) for a in range(10)}
    frame = np.tile(np.arange(steps), 11)
    agents = np.repeat(agent, steps)
    return [Tracks(frame, agents, scene.reshape(-1, 2) * spec.to_meters,
                   spec.dt, 'm', paths[0], agent_type={BALL_ID: 'ball'},
                   team=team, line=np.full(len(frame), i + 1),
                   default_type='player') for i, scene in enumerate(pos)]
