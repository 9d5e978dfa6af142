"""Cutting a tracks table into fixed-length windows (the Social-GAN rule).

A window is :obj:`seq_len` consecutive entries of the table's sorted list of
distinct frames. An agent belongs to a window when it has a row at every one
of those frames; a window is kept when at least :obj:`min_agents` agents
belong to it. Agents are ordered by id, as Social-GAN's ``np.unique`` does.
This is exactly the windowing of Social-GAN's ``TrajectoryDataset`` with
``skip=1`` and ``min_ped=1`` (it keeps windows with *more than* one agent).
"""
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from metatra_pyg.data.tracks import Tracks


@dataclass
class Window:
    r"""One window of a tracks table.

    Attributes:
        tracks (Tracks): The table the window was cut from.
        start (int): Index of the first frame in the table's distinct frames.
        frames (np.ndarray): The window's frame numbers, shape :obj:`[L]`.
        agent (np.ndarray): Agent ids, ascending, shape :obj:`[N]`.
        pos (np.ndarray): Positions, shape :obj:`[N, L, 2]`.
    """
    tracks: Tracks
    start: int
    frames: np.ndarray
    agent: np.ndarray
    pos: np.ndarray

    @property
    def start_frame(self) -> float:
        return float(self.frames[0])


def _agent_runs(tracks: Tracks, frame_pos: np.ndarray
                ) -> Dict[int, Tuple[np.ndarray, np.ndarray]]:
    # Per agent: the sorted distinct-frame positions and the matching rows.
    out = {}
    order = np.lexsort((frame_pos, tracks.agent))
    agents, starts = np.unique(tracks.agent[order], return_index=True)
    bounds = list(starts[1:]) + [len(order)]
    for a, s, e in zip(agents, starts, bounds):
        rows = order[s:e]
        out[int(a)] = (frame_pos[rows], rows)
    return out


def sliding_windows(tracks: Tracks, seq_len: int, min_agents: int = 2,
                    stride: int = 1) -> List[Window]:
    r"""Cuts :obj:`tracks` into windows of :obj:`seq_len` frames.

    Args:
        tracks (Tracks): A validated tracks table.
        seq_len (int): Frames per window (observed + predicted).
        min_agents (int): Fewest agents a kept window has.
        stride (int): Distance, in distinct frames, between window starts.

    Returns:
        List[Window]: The kept windows, by start frame.
    """
    if seq_len < 2:
        raise ValueError(f'seq_len must be at least 2 (got {seq_len})')
    frames = np.unique(tracks.frame)
    frame_pos = np.searchsorted(frames, tracks.frame)
    members: Dict[int, List[Tuple[int, np.ndarray]]] = {}
    for agent, (pos, rows) in _agent_runs(tracks, frame_pos).items():
        # Split into runs of consecutive frame positions.
        breaks = np.flatnonzero(np.diff(pos) != 1) + 1
        for run_pos, run_rows in zip(np.split(pos, breaks),
                                     np.split(rows, breaks)):
            for k in range(len(run_pos) - seq_len + 1):
                start = int(run_pos[k])
                if start % stride == 0:
                    members.setdefault(start, []).append(
                        (agent, run_rows[k:k + seq_len]))
    windows = []
    for start in sorted(members):
        group = sorted(members[start], key=lambda m: m[0])
        if len(group) < min_agents:
            continue
        agent = np.array([a for a, _ in group], dtype=np.int64)
        pos = np.stack([tracks.xy[rows] for _, rows in group])
        windows.append(Window(tracks, start, frames[start:start + seq_len],
                              agent, pos))
    return windows
