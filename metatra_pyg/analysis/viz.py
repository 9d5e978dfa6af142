r"""Plots of scenes and their predicted futures."""
from typing import Dict, Optional

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

COLORS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:purple', 'tab:brown')


def plot_scene(scene: HeteroData, path: str,
               samples: Optional[Dict[str, Tensor]] = None,
               title: str = '') -> None:
    r"""Saves a PNG of one scene: observed past (solid), ground-truth future
    (dashed, where the scene has one: an observed-only scene's :obj:`y` is
    NaN) and predicted samples (thin), in absolute coordinates; the legend
    says which is which.

    Args:
        scene (HeteroData): One scene (not a batch).
        path (str): Output PNG path.
        samples (Dict[str, Tensor], optional): Per node type
            :obj:`[K, N, T_pred, 2]` relative to the scene origin.
        title (str): Figure title.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    origin = scene.origin.view(1, 1, 2)
    samples = None if samples is None else {
        nt: s.detach() for nt, s in samples.items()}
    typed = len(scene.node_types) > 1
    labels = set()

    def label(text: str) -> Optional[str]:
        # Each text once in the legend.
        if text in labels:
            return None
        labels.add(text)
        return text

    fig, ax = plt.subplots(figsize=(6, 6))
    for c, nt in enumerate(scene.node_types):
        store = scene[nt]
        if store.x.size(0) == 0:
            continue
        color = COLORS[c % len(COLORS)]
        kind = f' {nt}' if typed else ''
        past = store.x[..., :2] + origin
        future = store.y + origin
        if samples is not None and nt in samples:
            pred = samples[nt] + origin.unsqueeze(0)
            for k in range(pred.size(0)):
                for i in range(pred.size(1)):
                    tail = torch.cat([past[i, -1:], pred[k, i]])
                    ax.plot(tail[:, 0], tail[:, 1], color=color, lw=0.5,
                            alpha=0.35,
                            label=label(f'predicted{kind} (K='
                                        f'{pred.size(0)})'))
        for i in range(past.size(0)):
            ax.plot(past[i, :, 0], past[i, :, 1], color=color, lw=2,
                    label=label(f'observed{kind}'))
            if not bool(torch.isfinite(future[i]).all()):
                continue  # no ground truth (a prediction of new tracks)
            tail = torch.cat([past[i, -1:], future[i]])
            ax.plot(tail[:, 0], tail[:, 1], color='black', lw=1.2, ls='--',
                    label=label('ground truth'))
    ax.set_aspect('equal', adjustable='datalim')
    ax.set_xlabel(f'x ({scene.unit})')
    ax.set_ylabel(f'y ({scene.unit})')
    ax.legend(loc='best', fontsize=8)
    ax.set_title(title or f'{scene.domain}: {scene.source} @ '
                 f'{float(scene.start_frame):g}')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
