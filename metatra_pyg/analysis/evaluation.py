r"""Scoring any predictor on a dataset under an explicit protocol.

A predictor is anything with ``sample(batch, k, generator=None)`` returning
``{node_type: [K, N, T_pred, 2]}`` positions relative to each scene's origin
(the frame of ``batch[nt].y``); the baselines and the learned models all
follow it.
"""
import time
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import torch
from torch import Tensor
from torch_geometric.loader import DataLoader

from metatra_pyg.device import device_generator, optional_device
from metatra_pyg.analysis.metrics import (ErrorAccumulator, Protocol,
                                          concat_node_types)
from metatra_pyg.progress import progress as progress_bar


def horizon_steps(seconds: Sequence[float], dt: float,
                  pred_len: int) -> List[int]:
    r"""The step counts of horizons given in seconds.

    Raises:
        ValueError: If a horizon is not a whole number of steps of
            :obj:`dt`, or lies outside :obj:`1..pred_len` steps.
    """
    steps = []
    for s in seconds:
        n = round(s / dt)
        if abs(n * dt - s) > 1e-6 or not 1 <= n <= pred_len:
            raise ValueError(f'horizon {s:g} s is not a whole number of '
                             f'steps of {dt:g} s within 1..{pred_len} steps')
        steps.append(n)
    return steps


def checkpoint_warnings(trained: Mapping, dataset: str,
                        domains: Sequence[str], dt: float, unit: str,
                        fixed_split: bool = False) -> List[str]:
    r"""Why figures of a checkpoint on a test set may mislead, one line
    each: the test domains were in its training data, or the test data's
    step or unit is not the one it was trained with.

    Args:
        trained (Mapping): The checkpoint's :obj:`extra` (what training
            stored: :obj:`dataset`, :obj:`fold`, :obj:`source_domains`,
            :obj:`protocol` with :obj:`dt` and :obj:`unit`).
        dataset (str): The name of the test set's dataset.
        domains (Sequence[str]): The domains of the test set.
        dt (float): Seconds per step of the test set.
        unit (str): Unit of the test set.
        fixed_split (bool): Whether the test set is the fixed test split of
            the standard protocol the checkpoint was trained under (whose
            domains are meant to be shared with the training split).
    """
    out = []
    seen = sorted(set(domains) & set(trained.get('source_domains') or ()))
    if trained.get('dataset') == dataset and seen and not fixed_split:
        held_out = trained.get('fold')
        out.append(f'the test domain(s) {", ".join(seen)} were in the '
                   f'training data of the checkpoint ({dataset}, held out: '
                   f'{held_out or "none"}); these figures are not of '
                   f'unseen domains')
    protocol = trained.get('protocol') or {}
    if 'dt' in protocol and abs(float(protocol['dt']) - dt) > 1e-9:
        out.append(f'the test data has steps of {dt:g} s, the checkpoint '
                   f'was trained on steps of {float(protocol["dt"]):g} s')
    if 'unit' in protocol and protocol['unit'] != unit:
        out.append(f'the test data is in {unit!r}, the checkpoint was '
                   f'trained in {protocol["unit"]!r}')
    return out


def check_lengths(model, dataset) -> None:
    r"""Raises :class:`ValueError` in one line when :obj:`model` observes or
    predicts another number of steps than :obj:`dataset`'s windows hold
    (models without :obj:`obs_len` / :obj:`pred_len` attributes, such as
    the constant-velocity baselines, take any window)."""
    for name in ('obs_len', 'pred_len'):
        want = getattr(model, name, None)
        have = getattr(dataset, name, None)
        if want is not None and have is not None and want != have:
            raise ValueError(f'the model was built for {name}={want}, the '
                             f'test windows have {name}={have}; build them '
                             f'with {name}={want}')


def check_finite_samples(samples: Dict[str, Tensor], batch, where: str,
                         first_window: int = 0) -> None:
    r"""Raises :class:`FloatingPointError` at the first agent of
    :obj:`batch` with a sample that is not finite.

    Args:
        samples (Dict[str, Tensor]): Per node type, :obj:`[K, N, T, 2]`.
        batch: The scene batch they were sampled for.
        where (str): What the scenes are (a file, a fold), first in the
            message.
        first_window (int): Index of the batch's first scene, to number the
            windows.

    Raises:
        FloatingPointError: In one line naming the window (its index,
            domain and first frame) and the agent (node type and id).
    """
    for nt, value in samples.items():
        bad = ~torch.isfinite(value).flatten(2).all(-1).all(0)
        if not bad.any():
            continue
        i = int(bad.nonzero()[0])
        store = batch[nt]
        scene = int(store.batch[i]) if 'batch' in store else 0
        agent = int(store.agent_id[i]) if 'agent_id' in store else i
        domain = batch.domain if isinstance(batch.domain, str) else \
            batch.domain[scene]
        start = float(batch.start_frame.view(-1)[scene])
        found = value[:, i][~torch.isfinite(value[:, i])][0].item()
        far = _farthest_agent(batch, scene)
        unit = batch.unit if isinstance(batch.unit, str) else \
            batch.unit[scene]
        cause = 'NaN weights, or coordinates too large for the model?'
        if far is not None and far[1] > FAR_OFFSET:
            cause = (f'agent {far[0]} is observed {far[1]:.3g} {unit} from '
                     f'the scene origin: coordinates too large for the '
                     f'model')
        raise FloatingPointError(
            f'{where}: the predicted future of {nt} agent {agent} in window '
            f'{first_window + scene} ({domain}, from frame {start:g}) is '
            f'{found} ({cause})')


#: Observed offsets from the scene origin beyond which
#: :func:`check_finite_samples` blames the coordinates (in the data's unit).
FAR_OFFSET = 1e6


def _farthest_agent(batch, scene: int) -> Optional[Tuple[int, float]]:
    # (agent id, largest observed |coordinate| relative to the origin) of
    # the agent of the scene that is observed farthest from its origin.
    best = None
    for nt in batch.node_types:
        store = batch[nt]
        if 'x' not in store or 'agent_id' not in store or \
                store.num_nodes == 0:
            continue
        mine = store.batch == scene if 'batch' in store else \
            torch.ones(store.num_nodes, dtype=torch.bool)
        offset = store.x[mine][..., :2].abs().flatten(1).amax(1)
        if offset.numel():
            j = int(offset.argmax())
            if best is None or float(offset[j]) > best[1]:
                best = (int(store.agent_id[mine][j]), float(offset[j]))
    return best


@torch.inference_mode()
def evaluate(model, dataset, k: int = 20, batch_size: int = 256,
             reduction: str = 'agent', horizons_s: Sequence[float] = (),
             node_types: Optional[Sequence[str]] = None, seed: int = 0,
             progress: bool = True, desc: str = 'evaluate',
             device: Union[str, torch.device, None] = None,
             check_finite: bool = False, per_type: bool = False) -> Dict:
    r"""Best-of-K figures of :obj:`model` on :obj:`dataset`.

    Args:
        model: A predictor (see the module docstring).
        dataset: A :class:`~metatra_pyg.datasets.TrajectoryDataset`.
        k (int): Samples per agent.
        batch_size (int): Scenes per batch.
        reduction (str): See :mod:`metatra_pyg.analysis.metrics`.
        horizons_s (Sequence[float]): Horizons in seconds to report as well.
        node_types (Sequence[str], optional): The agent types scored (all by
            default); with :obj:`reduction="scene"` the minimum is joint
            over the agents of these types of a scene.
        seed (int): Seed of the sampling generator.
        progress (bool): Show the progress on stderr (a bar on a
            terminal, else a status line every 30 s).
        desc (str): What is evaluated (e.g. the fold), for the bar and the
            errors.
        check_finite (bool): Raise :class:`FloatingPointError` naming the
            window and agent of a sample that is not finite
            (:func:`check_finite_samples`), instead of scoring it.
        per_type (bool): Also score each node type of :obj:`node_types` on
            its own, from the same samples (as
            :obj:`evaluate(..., node_types=[t])` would, without sampling
            again); types without agents are left out.
        device (str or torch.device, optional): Where the model samples
            (:func:`~metatra_pyg.device.resolve_device`; a model is moved
            there); by default where the model's weights are (the CPU for
            the baselines). The sampling generator lives there too, so a
            CUDA run draws other samples than a CPU run with the same seed.

    Returns:
        Dict: :obj:`num_windows`, :obj:`num_agents`, :obj:`minADE`,
        :obj:`minFDE`, :obj:`k`, :obj:`protocol`, :obj:`seconds`, with
        horizons :obj:`horizons`, and with :obj:`per_type` :obj:`per_type`
        (:obj:`minADE`, :obj:`minFDE`, :obj:`num_agents` by node type).
    """
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f'k must be an integer >= 1 (got {k!r})')
    if len(dataset) == 0:
        raise ValueError(f'{dataset!r} has no scenes to evaluate')
    check_lengths(model, dataset)
    first = dataset[0]
    dt, unit = float(first.dt), first.unit
    pred_len = dataset.pred_len
    node_types = list(node_types or dataset.schema.node_types)
    acc = ErrorAccumulator(reduction,
                           horizon_steps(horizons_s, dt, pred_len))
    by_type = {nt: ErrorAccumulator(reduction) for nt in node_types} \
        if per_type else {}
    device = optional_device(device, model)
    generator = device_generator(device, seed)
    if isinstance(model, torch.nn.Module):
        model.to(device).eval()
    start = time.perf_counter()
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    scored = 0
    for batch in progress_bar(loader, len(loader), desc,
                              enabled=progress):
        samples = model.sample(batch.to(device), k, generator=generator)
        if check_finite:
            check_finite_samples(samples, batch, desc, scored)
        scored += batch.num_graphs
        if device.type != 'cpu':  # the metrics run on the CPU
            batch = batch.cpu()
            samples = {nt: s.cpu() for nt, s in samples.items()}
        # All node types at once: reduction="scene" is the joint minimum
        # over every agent of a scene.
        joint = concat_node_types(samples, batch, node_types)
        if joint is not None:
            acc.update(*joint, num_windows=0)
        acc.num_windows += batch.num_graphs
        for nt, type_acc in by_type.items():
            alone = concat_node_types(samples, batch, [nt])
            if alone is not None:
                type_acc.update(*alone, num_windows=0)
    out = acc.compute()
    if per_type:
        out['per_type'] = {nt: {k: v for k, v in a.compute().items()
                                if k in ('minADE', 'minFDE', 'num_agents')}
                           for nt, a in by_type.items() if a.num_agents}
    if 'horizons' in out:
        out['horizons'] = {f'{int(h) * dt:g}s': v
                           for h, v in out['horizons'].items()}
    out['k'] = k
    out['protocol'] = Protocol(dataset.obs_len, pred_len, dt, unit, k,
                               reduction).to_dict()
    out['protocol']['node_types'] = node_types
    out['seconds'] = time.perf_counter() - start
    return out
