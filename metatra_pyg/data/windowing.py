"""Cutting a tracks table into fixed-length windows (the Social-GAN rule).

A window is :obj:`seq_len` consecutive entries of the table's sorted list of
distinct frames. An agent belongs to a window when it has a row at every one
of those frames; a window is kept when at least :obj:`min_agents` agents
belong to it. Agents are ordered by id, as Social-GAN's ``np.unique`` does.
This is exactly the windowing of Social-GAN's ``TrajectoryDataset`` with
``skip=1`` and ``min_ped=1`` (it keeps windows with *more than* one agent).

Because the rule pairs consecutive *distinct* frames, a window spans a time
gap when nobody is present during it (ETH-UCY has such gaps, and Social-GAN
keeps those windows). :obj:`even_spacing=True` drops every window whose
frames are not evenly spaced (see :func:`evenly_spaced_starts`).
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


def evenly_spaced_starts(frames: np.ndarray, seq_len: int) -> np.ndarray:
    r"""Which windows of :obj:`seq_len` consecutive distinct frames have
    evenly spaced frames.

    Args:
        frames (np.ndarray): The sorted distinct frames, shape :obj:`[F]`.
        seq_len (int): Frames per window.

    Returns:
        np.ndarray: Per window start :obj:`s` in :obj:`0 .. F - seq_len`,
        whether all :obj:`seq_len - 1` steps of :obj:`frames[s:s + seq_len]`
        are equal (to a relative :obj:`1e-6`), shape
        :obj:`[max(F - seq_len + 1, 0)]` (bool).
    """
    num = max(len(frames) - seq_len + 1, 0)
    steps = np.diff(frames)
    # changed[i]: step i + 1 differs from step i; a window of seq_len - 1
    # steps is even when none of its seq_len - 2 inner changes is set.
    changed = ~np.isclose(steps[1:], steps[:-1], rtol=1e-6, atol=0.0)
    count = np.r_[0, np.cumsum(changed)]
    starts = np.arange(num)
    return count[starts + seq_len - 2] - count[starts] == 0


def sliding_windows(tracks: Tracks, seq_len: int, min_agents: int = 2,
                    stride: int = 1,
                    even_spacing: bool = False) -> List[Window]:
    r"""Cuts :obj:`tracks` into windows of :obj:`seq_len` frames.

    Args:
        tracks (Tracks): A validated tracks table.
        seq_len (int): Frames per window (observed + predicted).
        min_agents (int): Fewest agents a kept window has.
        stride (int): Distance, in distinct frames, between window starts.
        even_spacing (bool): Drop windows whose frames are not evenly spaced,
            i.e. that span a time gap with nobody present. :obj:`False` (the
            default) is the Social-GAN rule.

    Returns:
        List[Window]: The kept windows, by start frame.
    """
    if seq_len < 2:
        raise ValueError(f'seq_len must be at least 2 (got {seq_len})')
    frames = np.unique(tracks.frame)
    frame_pos = np.searchsorted(frames, tracks.frame)
    even = (evenly_spaced_starts(frames, seq_len) if even_spacing else
            np.ones(max(len(frames) - seq_len + 1, 0), dtype=bool))
    members: Dict[int, List[Tuple[int, np.ndarray]]] = {}
    for agent, (pos, rows) in _agent_runs(tracks, frame_pos).items():
        # Split into runs of consecutive frame positions.
        breaks = np.flatnonzero(np.diff(pos) != 1) + 1
        for run_pos, run_rows in zip(np.split(pos, breaks),
                                     np.split(rows, breaks)):
            for k in range(len(run_pos) - seq_len + 1):
                start = int(run_pos[k])
                if start % stride == 0 and even[start]:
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
