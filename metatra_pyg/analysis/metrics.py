r"""Best-of-K displacement metrics with an explicit protocol.

Trajectory papers report "minADE_K / minFDE_K" under different protocols, and
the numbers are not comparable across them. The protocol is therefore an
argument here, never implicit:

* ``reduction='agent'`` (default): per agent, the minimum over the K samples
  of the ADE and, independently, of the FDE; then the mean over agents
  (AgentFormer, GroupNet, LED, Social-STGCNN, Trajectron++ ``best_of``).
* ``reduction='scene'``: per scene, the sample with the smallest *sum* over
  all agents of the scene, of every node type (joint minimum), as in
  Social-GAN's original evaluator: the ADE figure takes the sample with the
  smallest summed ADE, the FDE figure the sample with the smallest summed
  FDE (each its own joint minimum, as Social-GAN sums and minimizes them
  separately); the reported figure is the mean over agents of the chosen
  samples' errors. Pass the agents of all node types of a scene together
  (see :func:`per_agent_errors`), or the minimum is taken per node type.
* ``reduction='fde'``: per agent, the sample with the smallest FDE is chosen
  and both its ADE and FDE are reported (Argoverse / QCNet style).

Errors are Euclidean distances in the unit of the inputs.
"""
from dataclasses import asdict, dataclass, field
from typing import Dict, Mapping, Optional, Sequence, Tuple

import torch
from torch import Tensor

REDUCTIONS = ('agent', 'scene', 'fde')


@dataclass
class Protocol:
    r"""Everything that defines how a figure was measured.

    Args:
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        dt (float): Seconds per step.
        unit (str): Unit of the errors.
        k (int): Samples per agent.
        reduction (str): One of :obj:`REDUCTIONS`.
    """
    obs_len: int
    pred_len: int
    dt: float
    unit: str
    k: int
    reduction: str = 'agent'

    def to_dict(self) -> Dict:
        return asdict(self)


def displacement(pred: Tensor, target: Tensor) -> Tensor:
    r"""Per-step Euclidean errors.

    Args:
        pred (Tensor): Samples, shape :obj:`[K, N, T, 2]`.
        target (Tensor): Ground truth, shape :obj:`[N, T, 2]`.

    Returns:
        Tensor: Shape :obj:`[K, N, T]`.
    """
    if pred.dim() != 4 or pred.shape[1:] != target.shape:
        raise ValueError(f'pred must be [K, N, T, 2] matching target '
                         f'[N, T, 2] (got {list(pred.shape)} and '
                         f'{list(target.shape)})')
    return (pred - target.unsqueeze(0)).norm(dim=-1)


def _select(ade: Tensor, fde: Tensor, reduction: str,
            batch: Optional[Tensor]):
    # ade, fde: [K, N]; returns per-agent errors [N], [N].
    if reduction == 'agent':
        return ade.min(0).values, fde.min(0).values
    if reduction == 'fde':
        best = fde.argmin(0, keepdim=True)
        return ade.gather(0, best)[0], fde.gather(0, best)[0]
    if reduction == 'scene':
        if batch is None:
            batch = ade.new_zeros(ade.size(1), dtype=torch.long)
        num_scenes = int(batch.max()) + 1 if batch.numel() else 0
        total = ade.new_zeros(ade.size(0), num_scenes).index_add_(
            1, batch, ade)
        best = total.argmin(0)[batch].view(1, -1)
        total_f = fde.new_zeros(fde.size(0), num_scenes).index_add_(
            1, batch, fde)
        best_f = total_f.argmin(0)[batch].view(1, -1)
        return ade.gather(0, best)[0], fde.gather(0, best_f)[0]
    raise ValueError(f'reduction must be one of {REDUCTIONS} '
                     f'(got {reduction!r})')


def per_agent_errors(pred: Tensor, target: Tensor, reduction: str = 'agent',
                     batch: Optional[Tensor] = None,
                     horizon: Optional[int] = None):
    r"""Best-of-K ADE and FDE of every agent.

    Args:
        pred (Tensor): Samples, shape :obj:`[K, N, T, 2]`.
        target (Tensor): Ground truth, shape :obj:`[N, T, 2]`.
        reduction (str): :obj:`"agent"`, :obj:`"scene"` or :obj:`"fde"`
            (see the module docstring).
        batch (Tensor, optional): Scene of each agent, shape :obj:`[N]`
            (needed for :obj:`"scene"`; one scene if omitted). For
            :obj:`"scene"`, the :obj:`N` agents must be those of every node
            type of the scenes (e.g. :func:`concat_node_types`), since the
            minimum is joint over the agents given together.
        horizon (int, optional): Only the first :obj:`horizon` steps.

    Returns:
        Tuple[Tensor, Tensor]: ADE and FDE per agent, each :obj:`[N]`.
    """
    err = displacement(pred, target)
    if horizon is not None:
        if not 1 <= horizon <= err.size(-1):
            raise ValueError(f'horizon {horizon} outside 1..{err.size(-1)}')
        err = err[..., :horizon]
    return _select(err.mean(-1), err[..., -1], reduction, batch)


def concat_node_types(samples: Mapping[str, Tensor], batch,
                      node_types: Sequence[str]
                      ) -> Optional[Tuple[Tensor, Tensor, Tensor]]:
    r"""The samples, ground truth and scene ids of the agents of every node
    type of a batch of scenes, concatenated along the agent axis (in the
    order of :obj:`node_types`), so that :obj:`reduction="scene"` takes the
    joint minimum over all agents of a scene.

    Args:
        samples (Mapping[str, Tensor]): :obj:`[K, N_t, T, 2]` per node type.
        batch: A (batched) :class:`~torch_geometric.data.HeteroData` whose
            node type :obj:`t` has :obj:`y` :obj:`[N_t, T, 2]` and, when
            batched, :obj:`batch` :obj:`[N_t]`.
        node_types (Sequence[str]): The node types to include.

    Returns:
        Tuple[Tensor, Tensor, Tensor] or None: :obj:`pred [K, N, T, 2]`,
        :obj:`target [N, T, 2]` and :obj:`scene [N]`; :obj:`None` when no
        node type has agents.
    """
    preds, targets, scenes = [], [], []
    for nt in node_types:
        store = batch[nt]
        if store.y.size(0) == 0:
            continue
        preds.append(samples[nt])
        targets.append(store.y)
        scene = getattr(store, 'batch', None)
        scenes.append(store.y.new_zeros(store.y.size(0), dtype=torch.long)
                      if scene is None else scene)
    if not preds:
        return None
    return torch.cat(preds, 1), torch.cat(targets), torch.cat(scenes)


def min_ade(pred: Tensor, target: Tensor, reduction: str = 'agent',
            batch: Optional[Tensor] = None) -> Tensor:
    r"""Mean over agents of the best-of-K average displacement error.

    Shapes as in :func:`per_agent_errors`; returns a scalar tensor."""
    return per_agent_errors(pred, target, reduction, batch)[0].mean()


def min_fde(pred: Tensor, target: Tensor, reduction: str = 'agent',
            batch: Optional[Tensor] = None) -> Tensor:
    r"""Mean over agents of the best-of-K final displacement error.

    Shapes as in :func:`per_agent_errors`; returns a scalar tensor."""
    return per_agent_errors(pred, target, reduction, batch)[1].mean()


@dataclass
class ErrorAccumulator:
    r"""Sums per-agent errors over batches, overall and per horizon.

    Args:
        reduction (str): See :func:`per_agent_errors`.
        horizons (Sequence[int]): Step counts to report separately (e.g. the
            steps of 1, 2, 3, 4 s).
    """
    reduction: str = 'agent'
    horizons: Sequence[int] = ()
    num_agents: int = 0
    num_windows: int = 0
    _sums: Dict[str, float] = field(default_factory=dict)

    def update(self, pred: Tensor, target: Tensor,
               batch: Optional[Tensor] = None,
               num_windows: Optional[int] = None) -> None:
        r"""Adds a batch: :obj:`pred [K, N, T, 2]`, :obj:`target [N, T, 2]`,
        :obj:`batch [N]` scene ids (local to this call)."""
        pred, target = pred.detach().double(), target.detach().double()
        for name, h in [('all', None)] + [(str(h), h) for h in self.horizons]:
            ade, fde = per_agent_errors(pred, target, self.reduction, batch, h)
            self._sums[f'ade@{name}'] = (self._sums.get(f'ade@{name}', 0.0)
                                         + float(ade.sum()))
            self._sums[f'fde@{name}'] = (self._sums.get(f'fde@{name}', 0.0)
                                         + float(fde.sum()))
        self.num_agents += target.size(0)
        if num_windows is None:
            num_windows = 1 if batch is None else int(batch.max()) + 1
        self.num_windows += num_windows

    def _mean(self, key: str) -> float:
        if self.num_agents == 0:
            raise ValueError('no agents were evaluated')
        return self._sums[key] / self.num_agents

    def compute(self) -> Dict:
        r"""The figures: :obj:`minADE`, :obj:`minFDE`, counts and, per
        horizon (in steps), its :obj:`minADE` / :obj:`minFDE`."""
        out = {'num_windows': self.num_windows,
               'num_agents': self.num_agents,
               'minADE': self._mean('ade@all'),
               'minFDE': self._mean('fde@all')}
        if self.horizons:
            out['horizons'] = {str(h): {'minADE': self._mean(f'ade@{h}'),
                                        'minFDE': self._mean(f'fde@{h}')}
                               for h in self.horizons}
        return out
