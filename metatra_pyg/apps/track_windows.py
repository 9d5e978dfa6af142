r"""The observed windows of a user's track file: the last :obj:`obs_len`
frames (or every window of them), the agents present at all of them as one
observed-only scene graph, and the agents skipped."""
from dataclasses import dataclass
from collections import defaultdict
from typing import Dict, List, Sequence, Tuple

import numpy as np
from torch_geometric.data import HeteroData

from metatra_pyg.data import (SceneBuilder, TrackFormatError, Tracks, Window,
                              sliding_windows)
from metatra_pyg.io.track_files import TrackFileFormat

#: The skipped agents :func:`~metatra_pyg.apps.predict.predict_tracks`
#: names on stderr; one more line counts the others.
MAX_SKIPPED_LINES = 5


def frame_spacing(tracks: Tracks) -> float:
    r"""The spacing of the table's distinct frames.

    Raises:
        TrackFormatError: If there are fewer than two distinct frames or they
            are not evenly spaced (naming the first row after the odd gap).
    """
    frames = np.unique(tracks.frame)
    if len(frames) < 2:
        raise TrackFormatError(f'{len(frames)} distinct frame(s); need at '
                               'least 2 to infer the frame spacing',
                               tracks.source)
    gaps = np.diff(frames)
    step = TrackFileFormat.frame_step(frames)
    odd = np.flatnonzero(np.abs(gaps - step) > 1e-6 * step)
    if len(odd):
        i = int(odd[0])
        row = int(np.flatnonzero(tracks.frame == frames[i + 1])[0])
        raise TrackFormatError(
            f'frames are not evenly spaced: frame {frames[i + 1]:g} follows '
            f'{frames[i]:g} ({gaps[i]:g} apart, the smallest spacing is '
            f'{step:g})', tracks.source, int(tracks.line[row]))
    return step


@dataclass(frozen=True)
class SkippedAgent:
    r"""An agent left out of a window for missing some observed frames.

    Args:
        window_start (float): First observed frame of the window.
        agent (int): The agent id.
        frames_present (int): Observed frames at which it has a row.
    """
    window_start: float
    agent: int
    frames_present: int


def observed_windows(tracks: Tracks, obs_len: int, all_windows: bool = False
                     ) -> Tuple[List[Window], List[SkippedAgent]]:
    r"""The windows of :obj:`obs_len` consecutive frames to predict from.

    Args:
        tracks (Tracks): A validated table with evenly spaced frames.
        obs_len (int): Observed steps.
        all_windows (bool): Every window instead of the last one.

    Returns:
        (List[Window], List[SkippedAgent]): The windows (agents present at
        all of their frames) and the agents present at only some.

    Raises:
        TrackFormatError: With fewer than :obj:`obs_len` frames, or when no
            agent is present at all frames of a window (of the last one
            unless :obj:`all_windows`).
    """
    frames = np.unique(tracks.frame)
    if len(frames) < obs_len:
        raise TrackFormatError(f'{len(frames)} distinct frames; the model '
                               f'observes {obs_len}', tracks.source)
    windows = sliding_windows(tracks, obs_len, min_agents=1)
    first = 0 if all_windows else len(frames) - obs_len
    windows = [w for w in windows if all_windows or w.start == first]
    if not windows:
        raise TrackFormatError(
            f'no agent is present at all of {obs_len} consecutive frames '
            f'from frame {frames[first]:g} on', tracks.source)
    skipped = []
    for w in windows:
        inside = (tracks.frame >= w.frames[0]) & (tracks.frame <= w.frames[-1])
        ids, counts = np.unique(tracks.agent[inside], return_counts=True)
        full = set(w.agent.tolist())
        skipped += [SkippedAgent(w.start_frame, a, c) for a, c in zip(
            ids.tolist(), counts.tolist()) if a not in full]
    return windows, skipped


def describe_skipped(skipped: Sequence[SkippedAgent],
                     obs_len: int) -> List[str]:
    r"""One line per skipped agent, naming the windows it was left out of
    and why."""
    by_agent: Dict[int, List[SkippedAgent]] = defaultdict(list)
    for s in skipped:
        by_agent[s.agent].append(s)
    return [f'skipped agent {a} in the window(s) starting at frame '
            f'{", ".join(f"{s.window_start:g}" for s in items)}: present at '
            f'{", ".join(str(s.frames_present) for s in items)} of the '
            f'{obs_len} observed frames, not all'
            for a, items in sorted(by_agent.items())]


def observed_scene(window: Window, builder: SceneBuilder,
                   domain: str) -> HeteroData:
    r"""The scene graph of an observed-only window: :obj:`x` as usual,
    :obj:`y` of shape :obj:`[N, pred_len, 2]` all NaN (unknown future)."""
    future = np.full((len(window.agent), builder.pred_len, 2), np.nan)
    padded = Window(window.tracks, window.start, window.frames, window.agent,
                    np.concatenate([window.pos, future], axis=1))
    return builder(padded, domain)
