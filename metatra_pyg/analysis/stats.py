r"""Per-domain motion statistics (the paper's Fig. 1(a)).

For every domain: *density*, the mean number of agents per annotated frame;
*speed*, the mean norm of the velocity between consecutive annotated frames
of an agent; *acceleration*, the mean norm of the change of that velocity
between consecutive steps. Velocities use the table's ``dt``; a pair of rows
counts only when the two frames are adjacent in the table's list of distinct
frames, so track gaps do not produce fake jumps.
"""
import json
import math
from collections import defaultdict
from typing import Any, Dict, Iterable, List, Tuple

import numpy as np

from metatra_pyg.atomic import atomic_write
from metatra_pyg.data import Tracks

STATISTICS = ('density', 'speed', 'acceleration')


def track_motion(tracks: Tracks) -> Tuple[np.ndarray, np.ndarray]:
    r"""Speeds :obj:`[S]` and acceleration norms :obj:`[A]` of all agents of
    a table, in unit/s and unit/s^2."""
    frames = np.unique(tracks.frame)
    pos = np.searchsorted(frames, tracks.frame)
    order = np.lexsort((pos, tracks.agent))
    agent, pos, xy = tracks.agent[order], pos[order], tracks.xy[order]
    step = (agent[1:] == agent[:-1]) & (pos[1:] - pos[:-1] == 1)
    vel = (xy[1:] - xy[:-1]) / tracks.dt
    speeds = np.linalg.norm(vel[step], axis=1)
    both = step[1:] & step[:-1]
    acc = np.linalg.norm((vel[1:] - vel[:-1])[both], axis=1) / tracks.dt
    return speeds, acc


def domain_statistics(tables: Iterable[Tuple[str, Tracks]]
                      ) -> Dict[str, Dict[str, float]]:
    r"""Density, speed and acceleration per domain.

    Args:
        tables: :obj:`(domain, tracks)` pairs; several tables may share a
            domain.

    Returns:
        Dict[str, Dict[str, float]]: Per domain the three statistics plus
        :obj:`num_frames`, :obj:`num_agents`, :obj:`unit`.
    """
    parts: Dict[str, List] = defaultdict(list)
    units: Dict[str, str] = {}
    for domain, tracks in tables:
        parts[domain].append(tracks)
        if units.setdefault(domain, tracks.unit) != tracks.unit:
            raise ValueError(f'domain {domain!r} mixes units '
                             f'{units[domain]!r} and {tracks.unit!r}')
    out = {}
    for domain, group in sorted(parts.items()):
        counts, speeds, accs, agents = [], [], [], 0
        for tracks in group:
            _, c = np.unique(tracks.frame, return_counts=True)
            counts.append(c)
            s, a = track_motion(tracks)
            speeds.append(s)
            accs.append(a)
            agents += len(np.unique(tracks.agent))
        counts = np.concatenate(counts)
        out[domain] = {
            'density': float(counts.mean()),
            'speed': float(np.concatenate(speeds).mean()),
            'acceleration': float(np.concatenate(accs).mean()),
            'num_frames': int(counts.size),
            'num_agents': agents,
            'unit': units[domain],
        }
    return out


def format_table(stats: Dict[str, Dict[str, float]],
                 label: str = 'domain') -> str:
    r"""A plain-text table of :func:`domain_statistics`; :obj:`label`
    heads the first column (what the groups are, e.g. :obj:`"split"`)."""
    unit = next(iter(stats.values()))['unit'] if stats else ''
    head = (f'{label:<14}{"agents/frame":>14}{"speed " + unit + "/s":>14}'
            f'{"acc. " + unit + "/s^2":>15}{"frames":>9}{"agents":>9}')
    rows = [head, '-' * len(head)]
    for domain, s in stats.items():
        rows.append(f'{domain:<14}{s["density"]:>14.2f}{s["speed"]:>14.3f}'
                    f'{s["acceleration"]:>15.3f}{s["num_frames"]:>9d}'
                    f'{s["num_agents"]:>9d}')
    return '\n'.join(rows)


def plot_statistics(stats: Dict[str, Dict[str, float]], path: str,
                    title: str = '') -> None:
    r"""Saves a bar plot (one panel per statistic) as a PNG file."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    domains = list(stats)
    unit = stats[domains[0]]['unit'] if domains else ''
    labels = {'density': 'agents per frame', 'speed': f'speed ({unit}/s)',
              'acceleration': f'acceleration ({unit}/s$^2$)'}
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.5))
    for ax, key in zip(axes, STATISTICS):
        ax.bar(domains, [stats[d][key] for d in domains], color='tab:blue')
        ax.set_title(labels[key])
        ax.tick_params(axis='x', rotation=45)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _finite_or_none(value: Any) -> Any:
    # The value with every non-finite float replaced by None (JSON null).
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    return value


def save_statistics(stats: Dict, path: str) -> None:
    r"""Writes :func:`domain_statistics` as JSON, atomically; a statistic
    that is not defined (e.g. the speed of a domain where no agent has two
    consecutive frames, NaN) is written as :obj:`null`, never as a bare
    :obj:`NaN`."""
    text = json.dumps(_finite_or_none(stats), indent=1, allow_nan=False)
    atomic_write(path, lambda f: f.write(text.encode()))
