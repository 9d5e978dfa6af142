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
from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch
from torch_geometric.data import Batch, HeteroData
from torch_geometric.loader import DataLoader

from metatra_pyg.atomic import atomic_write, same_file, special_file_kind
# TrainingProtocol and checkpoint_protocol live beside the checkpoints; they
# are re-exported here, where they were defined first.
from metatra_pyg.engine import checkpoint
from metatra_pyg.engine.checkpoint import TrainingProtocol, checkpoint_protocol
from metatra_pyg.data import (SceneBuilder, SceneSchema, TrackFormatError,
                              Tracks, Window, sliding_windows)
from metatra_pyg.io.track_files import TrackFileFormat
from metatra_pyg.device import device_generator, optional_device
from metatra_pyg.analysis.evaluation import check_finite_samples
from metatra_pyg.models.prediction import Prediction
from metatra_pyg.apps.pretrained import checkpoint_path

#: The skipped agents :func:`predict_tracks` names on stderr; one more
#: line counts the others.
MAX_SKIPPED_LINES = 5

#: The columns of the output CSV.
PREDICTION_COLUMNS = ('window_start', 'agent', 'sample', 'step', 'frame', 'x',
                      'y')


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


@dataclass
class TrackPrediction:
    r"""Predicted futures of the windows of a tracks table.

    Args:
        prediction (Prediction): :obj:`K` absolute futures per agent;
            :obj:`prediction.batch` indexes :obj:`scenes`.
        scenes (List[HeteroData]): The observed-only scenes, in window order.
        frame_step (float): Frame units between consecutive frames.
        skipped (List[SkippedAgent]): Agents left out of some window.
    """
    prediction: Prediction
    scenes: List[HeteroData]
    frame_step: float
    skipped: List[SkippedAgent]

    def table(self) -> np.ndarray:
        r"""The rows of the output CSV, sorted by window, agent, sample and
        step, shape :obj:`[R, 7]` (columns :data:`PREDICTION_COLUMNS`)."""
        obs_len = self.scenes[0][self.prediction.node_types[0]].x.size(1)
        start = torch.tensor([float(s.start_frame) for s in self.scenes],
                             dtype=torch.float64)
        last = start + (obs_len - 1) * self.frame_step
        parts = []
        for nt, samples in self.prediction.samples.items():
            k, n, t = samples.shape[:3]
            agent = torch.cat([s[nt].agent_id for s in self.scenes])
            scene = self.prediction.batch[nt]
            step = torch.arange(1, t + 1, dtype=torch.float64)
            shape = (k, n, t)
            cols = [start[scene].view(1, n, 1).expand(shape),
                    agent.double().view(1, n, 1).expand(shape),
                    torch.arange(k, dtype=torch.float64).view(k, 1, 1).expand(
                        shape), step.view(1, 1, t).expand(shape),
                    (last[scene].view(1, n, 1) + step.view(1, 1, t) *
                     self.frame_step).expand(shape),
                    samples[..., 0].double(), samples[..., 1].double()]
            parts.append(torch.stack(cols, dim=-1).reshape(-1, 7))
        rows = torch.cat(parts).numpy()
        return rows[np.lexsort(rows[:, 3::-1].T)]


def check_output_path(output: str,
                      protected: Optional[Mapping[str, str]] = None,
                      overwrite: bool = False) -> None:
    r"""Checks that writing :obj:`output` destroys nothing it must not.

    Args:
        output (str): The file to be written.
        protected (Mapping[str, str], optional): Files that must never be
            replaced (e.g. the input and the checkpoint), by the name to
            report them by; compared by resolved real path and by inode, so
            a symlink or hard link to one of them is caught too.
        overwrite (bool): Whether an existing :obj:`output` (that is not
            protected) may be replaced.

    A device or a FIFO (e.g. :obj:`/dev/null`) is written in place, never
    replaced (:func:`~metatra_pyg.atomic.atomic_write`), so it needs no
    :obj:`overwrite`.

    Raises:
        ValueError: In one line, when :obj:`output` is empty, one of the
            protected files, a folder, or an existing file and
            :obj:`overwrite` is off.
    """
    for name, path in (protected or {}).items():
        if path is not None and same_file(output, path):
            raise ValueError(f'the output {output} is the same file as '
                             f'{name} {path}; refusing to overwrite it')
    if not output:
        raise ValueError('the output file name is empty')
    if osp.isdir(output):
        raise ValueError(f'the output {output} is a folder')
    if osp.lexists(output) and not overwrite and \
            special_file_kind(output) is None:
        raise ValueError(f'the output {output} exists; pass --overwrite '
                         f'to replace it')


def write_prediction_csv(result: TrackPrediction, path: str,
                         overwrite: bool = True) -> None:
    r"""Writes :meth:`TrackPrediction.table` as CSV with a header.

    The file is written atomically (a temporary file beside it, then
    renamed), so an error or a kill never leaves a partial output; when
    :obj:`path` is a symlink, its target is replaced.

    Args:
        result (TrackPrediction): The predictions.
        path (str): The CSV file.
        overwrite (bool): Whether an existing file may be replaced
            (otherwise :class:`FileExistsError` is raised).
    """
    if not overwrite and osp.lexists(path) and \
            special_file_kind(path) is None:
        raise FileExistsError(f'{path}: the output exists')
    table = result.table()
    atomic_write(osp.realpath(path), lambda f: _write_rows(f, table))


#: The format of a row of :func:`write_prediction_csv`: frames with 15
#: significant digits (integer frames up to 10^15, e.g. Unix milliseconds,
#: come back as read), positions with 10 (a tenth of a millimetre at
#: 10^6 m).
_ROW_FORMAT = '%.15g,%d,%d,%d,%.15g,%.10g,%.10g\n'


def _write_rows(f, table: np.ndarray, rows_per_write: int = 65536) -> None:
    # The header and the rows of table [R, 7], formatted a block of rows at
    # a time by one %-format (as np.savetxt formats each row, but without
    # a Python call per row).
    f.write((','.join(PREDICTION_COLUMNS) + '\n').encode())
    for lo in range(0, len(table), rows_per_write):
        block = table[lo:lo + rows_per_write]
        f.write(((_ROW_FORMAT * len(block)) % tuple(block.ravel().tolist())
                 ).encode())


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
