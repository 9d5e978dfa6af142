r"""Scoring any predictor on a dataset under an explicit protocol.

A predictor is anything with ``sample(batch, k, generator=None)`` returning
``{node_type: [K, N, T_pred, 2]}`` positions relative to each scene's origin
(the frame of ``batch[nt].y``); the baselines and the learned models all
follow it.
"""
import time
from typing import Dict, List, Optional, Sequence, Union

import torch
from torch_geometric.loader import DataLoader
from tqdm import tqdm

from metatra_pyg.device import device_generator, optional_device
from metatra_pyg.metrics import ErrorAccumulator, Protocol, concat_node_types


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


@torch.inference_mode()
def evaluate(model, dataset, k: int = 20, batch_size: int = 256,
             reduction: str = 'agent', horizons_s: Sequence[float] = (),
             node_types: Optional[Sequence[str]] = None, seed: int = 0,
             progress: bool = True, desc: str = 'evaluate',
             device: Union[str, torch.device, None] = None) -> Dict:
    r"""Best-of-K figures of :obj:`model` on :obj:`dataset`.

    Args:
        model: A predictor (see the module docstring).
        dataset: A :class:`~metatra_pyg.datasets.TrajectoryDataset`.
        k (int): Samples per agent.
        batch_size (int): Scenes per batch.
        reduction (str): See :mod:`metatra_pyg.metrics`.
        horizons_s (Sequence[float]): Horizons in seconds to report as well.
        node_types (Sequence[str], optional): The agent types scored (all by
            default); with :obj:`reduction="scene"` the minimum is joint
            over the agents of these types of a scene.
        seed (int): Seed of the sampling generator.
        progress (bool): Show a tqdm bar on stderr.
        desc (str): The label of the bar.
        device (str or torch.device, optional): Where the model samples
            (:func:`~metatra_pyg.device.resolve_device`; a model is moved
            there); by default where the model's weights are (the CPU for
            the baselines). The sampling generator lives there too, so a
            CUDA run draws other samples than a CPU run with the same seed.

    Returns:
        Dict: :obj:`num_windows`, :obj:`num_agents`, :obj:`minADE`,
        :obj:`minFDE`, :obj:`k`, :obj:`protocol`, :obj:`seconds` and,
        with horizons, :obj:`horizons`.
    """
    if len(dataset) == 0:
        raise ValueError(f'{dataset!r} has no scenes to evaluate')
    first = dataset[0]
    dt, unit = float(first.dt), first.unit
    pred_len = dataset.pred_len
    node_types = list(node_types or dataset.schema.node_types)
    acc = ErrorAccumulator(reduction,
                           horizon_steps(horizons_s, dt, pred_len))
    device = optional_device(device, model)
    generator = device_generator(device, seed)
    if isinstance(model, torch.nn.Module):
        model.to(device).eval()
    start = time.perf_counter()
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    for batch in tqdm(loader, desc=desc, disable=not progress, leave=False):
        samples = model.sample(batch.to(device), k, generator=generator)
        if device.type != 'cpu':  # the metrics run on the CPU
            batch = batch.cpu()
            samples = {nt: s.cpu() for nt, s in samples.items()}
        # All node types at once: reduction="scene" is the joint minimum
        # over every agent of a scene.
        joint = concat_node_types(samples, batch, node_types)
        if joint is not None:
            acc.update(*joint, num_windows=0)
        acc.num_windows += batch.num_graphs
    out = acc.compute()
    if 'horizons' in out:
        out['horizons'] = {f'{int(h) * dt:g}s': v
                           for h, v in out['horizons'].items()}
    out['k'] = k
    out['protocol'] = Protocol(dataset.obs_len, pred_len, dt, unit, k,
                               reduction).to_dict()
    out['protocol']['node_types'] = node_types
    out['seconds'] = time.perf_counter() - start
    return out
