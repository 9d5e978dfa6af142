r"""The output of :func:`~metatra_pyg.apps.predict.predict_tracks`: the
predictions of a track file as a table (:class:`TrackPrediction`) and its
CSV file (:func:`write_prediction_csv`), written atomically and never over
an input."""
import os.path as osp
from dataclasses import dataclass
from typing import List, Mapping, Optional

import numpy as np
import torch
from torch_geometric.data import HeteroData

from metatra_pyg.atomic import atomic_write, same_file, special_file_kind
from metatra_pyg.apps.track_windows import SkippedAgent
from metatra_pyg.models.prediction import Prediction

#: The columns of the output CSV.
PREDICTION_COLUMNS = ('window_start', 'agent', 'sample', 'step', 'frame', 'x',
                      'y')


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
