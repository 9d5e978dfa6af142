r"""Predicting the futures of a user's own tracks with a trained model.

Input: a track file, read by the same reader as ``--dataset files``
(:class:`~metatra_pyg.io.track_files.TrackFileFormat`: CSV with a
header or whitespace-separated without one, found from the first line;
UTF-8 with or without a byte order mark; columns :obj:`frame` (or
:obj:`time` in seconds), :obj:`agent`, :obj:`x`, :obj:`y` and optionally
:obj:`class`, whose labels are the model's node types or are mapped to them
by :obj:`classes`; without it every agent gets the model's only node type).
With :obj:`source_dt` (seconds per frame unit) or a :obj:`time` column, the
tracks are resampled to the model's step, on a grid ending at the last
frame (one table per gap-free segment); otherwise the frames must be
evenly spaced integer ids more than 1 apart, and consecutive frames are
taken to be one step of the training data apart.

For the last :obj:`obs_len` frames (or every window of :obj:`obs_len`
consecutive frames), the agents present at all of them form one
*observed-only* scene graph (:obj:`y` is NaN) built with the relation rules
of the dataset the model was trained on (:class:`TrainingProtocol`, stored in
the checkpoint); agents
present at only some of the frames are skipped and reported on stderr. A
prediction that is not finite (e.g. NaN weights, or coordinates too large
for the model) raises :class:`FloatingPointError` naming the window and the
agent.

Output (:func:`write_prediction_csv`): one row per window, agent, sample and
predicted step, :obj:`window_start,agent,sample,step,frame,x,y`, where
:obj:`window_start` is the first observed frame, :obj:`step` counts from 1
and :obj:`frame` is the last observed frame plus :obj:`step` times the
frame spacing (in the file's frame unit); :obj:`x, y` are absolute, in the
file's unit.
"""
import os
import os.path as osp
import sys
from collections import defaultdict
from typing import List, Mapping, Optional, Sequence, Union

import numpy as np
import torch
from torch_geometric.data import Batch, HeteroData
from torch_geometric.loader import DataLoader

# TrainingProtocol and checkpoint_protocol live beside the checkpoints; they
# are re-exported here, where they were defined first.
from metatra_pyg.engine import checkpoint
from metatra_pyg.engine.checkpoint import TrainingProtocol, checkpoint_protocol
from metatra_pyg.data import (SceneBuilder, SceneSchema, TrackFormatError,
                              Tracks)
from metatra_pyg.io.track_files import TrackFileFormat
from metatra_pyg.device import device_generator, optional_device
from metatra_pyg.analysis.evaluation import check_finite_samples
from metatra_pyg.models.prediction import Prediction
from metatra_pyg.apps.pretrained import checkpoint_path
# The output and the windows were defined here first; the output's names
# are re-exported.
from metatra_pyg.apps.prediction_files import (  # noqa: F401
    PREDICTION_COLUMNS, TrackPrediction, check_output_path,
    write_prediction_csv)
from metatra_pyg.apps.track_windows import (MAX_SKIPPED_LINES,
                                            describe_skipped, frame_spacing,
                                            observed_scene, observed_windows)


def load_model(name_or_path: str) -> torch.nn.Module:
    r"""The model of a checkpoint file or of a pretrained model name (e.g.
    :obj:`"eth_ucy/eth"`, see :mod:`metatra_pyg.apps.pretrained`), with its
    weights, in eval mode.

    Raises:
        ValueError: In one line, for an unknown name
            (:class:`~metatra_pyg.apps.pretrained.UnknownModelError`) or a file
            that is not a model checkpoint
            (:func:`metatra_pyg.engine.checkpoint.load_model`).
    """
    return checkpoint.load_model(checkpoint_path(name_or_path))


def check_schema(model: torch.nn.Module, schema: SceneSchema) -> None:
    r"""Raises :class:`ValueError` unless :obj:`schema` has exactly the node
    and edge types of :obj:`model.config`."""
    node_types, edge_types = schema.metadata()
    expected = (list(model.config['node_types']),
                sorted(map(tuple, model.config['edge_types'])))
    if (node_types, sorted(edge_types)) != expected:
        raise ValueError(f'the scene schema {(node_types, edge_types)} does '
                         f'not match the model types {expected}')


def track_format(protocol: TrainingProtocol,
                 source_dt: Optional[float] = None,
                 classes: Optional[Mapping[str, str]] = None
                 ) -> TrackFileFormat:
    r"""The reader of track files for a model of :obj:`protocol`.

    Args:
        protocol (TrainingProtocol): The model's training protocol.
        source_dt (float, optional): Seconds per unit of the frame column.
        classes (Mapping[str, str], optional): Node type of each label of
            the class column; by default the labels are the node types.

    Raises:
        ValueError: If :obj:`classes` maps a label to a node type the model
            does not predict.
    """
    node_types = list(protocol.schema.node_types)
    classes = dict(classes) if classes else {nt: nt for nt in node_types}
    unknown = sorted(set(classes.values()) - set(node_types))
    if unknown:
        raise ValueError(f'the class map names node type(s) '
                         f'{", ".join(unknown)}; the model predicts '
                         f'{", ".join(node_types)}')
    fmt = TrackFileFormat(protocol.dt, protocol.unit, classes=classes,
                          source_dt=source_dt,
                          default_type=node_types[0]
                          if len(node_types) == 1 else None)
    return fmt


def read_tracks(path: str, protocol: TrainingProtocol,
                source_dt: Optional[float] = None,
                classes: Optional[Mapping[str, str]] = None
                ) -> List[Tracks]:
    r"""Reads a track file (see the module docstring) for a model of
    :obj:`protocol`, at its step.

    Args:
        path (str): The file (:obj:`.gz` is decompressed).
        protocol (TrainingProtocol): The model's step, unit and node types.
        source_dt (float, optional): Seconds per unit of the frame column.
        classes (Mapping[str, str], optional): See :func:`track_format`.

    Returns:
        List[Tracks]: The validated tables, each :obj:`R` rows (:obj:`xy` of
        shape :obj:`[R, 2]`): one per gap-free segment when resampled (on a
        grid ending at each segment's last frame), else the file's.

    Raises:
        TrackFormatError: Naming file and line (see
            :meth:`~metatra_pyg.io.track_files.TrackFileFormat.read`).
    """
    fmt = track_format(protocol, source_dt, classes)
    tables = fmt.to_protocol(fmt.read(path), align_last=True)
    if not tables:
        raise TrackFormatError('no agent has rows at two consecutive '
                               'frames to resample', path)
    return tables


def predict_tracks(model_or_checkpoint: Union[str, torch.nn.Module],
                   tracks: Union[str, Tracks, Sequence[Tracks]], k: int = 20,
                   all_windows: bool = False,
                   protocol: Optional[TrainingProtocol] = None,
                   seed: int = 0, batch_size: int = 64,
                   device: Union[str, torch.device, None] = None,
                   source_dt: Optional[float] = None,
                   classes: Optional[Mapping[str, str]] = None
                   ) -> TrackPrediction:
    r"""Predicts :obj:`k` futures of every fully observed agent.

    Args:
        model_or_checkpoint (str or torch.nn.Module): A checkpoint path, the
            name of a pretrained model (e.g. :obj:`"eth_ucy/zara1"`, see
            :mod:`metatra_pyg.apps.pretrained`) or a learned model (with
            :obj:`config` and :meth:`predict`, e.g.
            :class:`~metatra_pyg.models.MetaTra`).
        tracks (str, Tracks or Sequence[Tracks]): A track file (see the
            module docstring), or validated tables at the model's step
            (e.g. the segments :func:`read_tracks` returns).
        k (int): Samples per agent.
        all_windows (bool): Predict from every window of :obj:`obs_len`
            frames, not only the last one.
        protocol (TrainingProtocol, optional): Schema, step and unit of the
            training data; read from the checkpoint by default (required with
            a model).
        seed (int): Seed of the sampling.
        batch_size (int): Scenes per forward pass.
        device (str or torch.device, optional): Where the model runs
            (:func:`~metatra_pyg.device.resolve_device`); by default where
            a given model is, the CPU for a checkpoint. The sampling
            generator lives there too (CUDA draws other samples than the
            CPU).
        source_dt (float, optional): Seconds per unit of the file's frame
            column (resample to the model's step).
        classes (Mapping[str, str], optional): Node type of each label of
            the file's class column (see :func:`track_format`).

    Returns:
        TrackPrediction: The futures, scenes and skipped agents (the skipped
        agents are also reported on stderr, the first
        :data:`MAX_SKIPPED_LINES` by name).

    Raises:
        FloatingPointError: If a prediction is not finite, naming the file,
            the window and the agent.
    """
    if isinstance(model_or_checkpoint, str):
        path = checkpoint_path(model_or_checkpoint)
        model = load_model(path)
        protocol = protocol or checkpoint_protocol(path)
    elif protocol is None:
        raise ValueError('pass the TrainingProtocol with a model')
    else:
        model = model_or_checkpoint.eval()
    check_schema(model, protocol.schema)
    obs_len, pred_len = model.config['obs_len'], model.config['pred_len']
    if isinstance(tracks, str):
        tables = read_tracks(tracks, protocol, source_dt, classes)
    else:
        tables = [tracks] if isinstance(tracks, Tracks) else list(tracks)
    # The segments long enough to observe (the last one unless all_windows;
    # observed_windows explains why when there is none).
    usable = [t for t in tables
              if len(np.unique(t.frame)) >= obs_len] or tables[-1:]
    usable = usable if all_windows else usable[-1:]
    windows, skipped = [], []
    for table in usable:
        step = frame_spacing(table)
        found, missing = observed_windows(table, obs_len, all_windows)
        windows += found
        skipped += missing
    source = usable[-1].source
    messages = describe_skipped(skipped, obs_len)
    for message in messages[:MAX_SKIPPED_LINES]:
        print(f'{source}: {message}', file=sys.stderr)
    if len(messages) > MAX_SKIPPED_LINES:
        print(f'{source}: and {len(messages) - MAX_SKIPPED_LINES} more '
              f'agents skipped, present at only some of the {obs_len} '
              f'observed frames (TrackPrediction.skipped lists them)',
              file=sys.stderr)
    builder = SceneBuilder(protocol.schema, obs_len, pred_len)
    domain = osp.basename(source)
    scenes = [observed_scene(w, builder, domain) for w in windows]

    device = optional_device(device, model)
    model.to(device)
    generator = device_generator(device, seed)
    samples, batches, offset = defaultdict(list), defaultdict(list), 0
    for batch in DataLoader(scenes, batch_size=batch_size):
        pred = model.predict(batch.to(device), k, generator)
        check_finite_samples(pred.samples, batch, source, offset)
        for nt in pred.node_types:
            samples[nt].append(pred[nt].cpu())
            batches[nt].append(pred.batch[nt].cpu() + offset)
        offset += batch.num_graphs
    prediction = Prediction({nt: torch.cat(v, dim=1)
                             for nt, v in samples.items()},
                            {nt: torch.cat(v) for nt, v in batches.items()})
    return TrackPrediction(prediction, scenes, step, skipped)


def track_plot_paths(result: TrackPrediction, out_dir: str,
                     stem: str) -> List[str]:
    r"""The PNGs :func:`plot_track_prediction` writes: :obj:`<stem>_<j>.png`
    in :obj:`out_dir` for window :obj:`j` (5 digits)."""
    return [osp.join(out_dir, f'{stem}_{j:05d}.png')
            for j in range(len(result.scenes))]


def plot_track_prediction(result: TrackPrediction, out_dir: str,
                          stem: str) -> List[str]:
    r"""Saves one PNG per window of a :func:`predict_tracks` result: the
    observed tracks and the :obj:`K` predicted futures, without ground
    truth (there is none; :func:`~metatra_pyg.analysis.viz.plot_scene`).

    Args:
        result (TrackPrediction): The predictions.
        out_dir (str): Output folder (created).
        stem (str): Start of the file names (e.g. the track file's).

    Returns:
        List[str]: The PNG paths (:func:`track_plot_paths`).
    """
    from metatra_pyg.analysis.viz import plot_scene
    os.makedirs(out_dir, exist_ok=True)
    paths = track_plot_paths(result, out_dir, stem)
    pred = result.prediction
    for j, (scene, path) in enumerate(zip(result.scenes, paths)):
        origin = scene.origin.view(1, 1, 1, 2).double()
        samples = {nt: (s[:, pred.batch[nt] == j].double() - origin).float()
                   for nt, s in pred.samples.items()}
        plot_scene(scene, path, samples,
                   title=f'{stem}: from frame {float(scene.start_frame):g}, '
                   f'K={next(iter(samples.values())).size(0)}')
    return paths


def plot_predictions(model: torch.nn.Module, scenes: Sequence[HeteroData],
                     names: Sequence[str], out_dir: str, k: int = 20,
                     seed: int = 0) -> List[str]:
    r"""Saves one PNG per scene with its past, :obj:`k` sampled futures and
    ground truth (:func:`~metatra_pyg.analysis.viz.plot_scene`).

    Args:
        model (torch.nn.Module): Any predictor (:obj:`sample(batch, k,
            generator)`).
        scenes (Sequence[HeteroData]): Scenes with ground truth.
        names (Sequence[str]): File stem of each scene.
        out_dir (str): Output folder.
        k (int): Samples per agent.
        seed (int): Seed of the sampling.

    Returns:
        List[str]: The PNG paths.
    """
    from metatra_pyg.analysis.viz import plot_scene
    os.makedirs(out_dir, exist_ok=True)
    generator = torch.Generator().manual_seed(seed)
    paths = []
    for scene, name in zip(scenes, names):
        with torch.no_grad():
            samples = model.sample(Batch.from_data_list([scene]), k,
                                   generator)
        path = osp.join(out_dir, f'{name}.png')
        plot_scene(scene, path, samples)
        paths.append(path)
    return paths
