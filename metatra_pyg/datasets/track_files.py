r"""Users' own track files as a dataset, and the reading and splitting
helpers every file-based dataset of the library shares.

A track file is a delimited text file (optionally gzip-compressed) with one
row per agent and annotated frame: frame number, agent id, x, y and
optionally an agent-class label. :class:`TrackFiles` reads a list of them,
resamples each to the protocol's time step when the file's frame spacing
differs (see :func:`resample_tracks`), cuts Social-GAN windows (see
:mod:`metatra_pyg.data.windowing`) and builds one scene graph per window,
with one domain per file.

Splits shared by the datasets of this package:

* :func:`hold_out_by_time` keeps the first :obj:`1 - val_fraction` of a
  table's distinct frames for training and the rest for validation (rows
  are cut at the boundary, so no training window overlaps a validation
  window in time),
* :class:`LeaveOneDomainOut` gives a dataset whose constructor takes
  :obj:`target` the :meth:`~LeaveOneDomainOut.leave_one_domain_out`
  protocol: the target domain's windows form the test split and the other
  domains, held out by time, the training and validation splits.
"""
import gzip
import math
import os.path as osp
import zlib
from typing import (Callable, Dict, List, Mapping, Optional, Sequence, Tuple,
                    Union)

import numpy as np

from metatra_pyg.data import (GroupRelation, NeighborRelation, RelationRule,
                              SceneSchema, TrackFormatError, Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset, sha256_of

#: Column names :func:`read_table` and :class:`TrackFiles` understand.
TRACK_COLUMNS = ('frame', 'agent', 'x', 'y', 'class')

DomainTables = List[Tuple[str, Tracks]]


def read_lines(path: str) -> List[Tuple[int, str]]:
    r"""The non-blank lines of a text file, gzip-compressed when its name
    ends in :obj:`.gz`.

    Args:
        path (str): The file.

    Returns:
        List[Tuple[int, str]]: :obj:`(line number, text)` pairs (1-based,
        without the line break; CRLF and LF both work).

    Raises:
        TrackFormatError: If the file is missing, the gzip stream is truncated
            or corrupt, or a line is not UTF-8; the error names the line
            where reading stopped.
    """
    if not osp.isfile(path):
        raise TrackFormatError('file is missing', path)
    opener = gzip.open if path.endswith('.gz') else open
    lines: List[Tuple[int, str]] = []
    number = 0
    try:
        with opener(path, 'rt', encoding='utf-8', newline=None) as f:
            for number, text in enumerate(f, start=1):
                text = text.rstrip('\n')
                if text.strip():
                    lines.append((number, text))
    except (EOFError, gzip.BadGzipFile, zlib.error) as e:
        raise TrackFormatError(f'gzip stream is truncated or corrupt ({e})',
                               path, number + 1) from e
    except UnicodeDecodeError as e:
        raise TrackFormatError(f'not UTF-8 text ({e.reason})', path,
                               number + 1) from e
    return lines


def parse_table(lines: Sequence[Tuple[int, str]], path: str,
                columns: Sequence[Optional[str]],
                delimiter: Optional[str] = None,
                text_columns: Sequence[str] = ()
                ) -> Tuple[Dict[str, np.ndarray], np.ndarray]:
    r"""Splits lines into named columns.

    Args:
        lines (Sequence[Tuple[int, str]]): :obj:`(line number, text)` pairs,
            as :func:`read_lines` returns them.
        path (str): The file, for error messages.
        columns (Sequence[str or None]): The name of every field of a row, in
            order; :obj:`None` skips a field.
        delimiter (str, optional): Field separator; :obj:`None` splits on
            any run of whitespace.
        text_columns (Sequence[str]): Named columns kept as strings (with
            surrounding spaces and double quotes stripped); all other named
            columns must be numbers.

    Returns:
        Tuple[Dict[str, np.ndarray], np.ndarray]: Each named column, shape
        :obj:`[R]` (float64, or str for :obj:`text_columns`), and the line
        number of each row, shape :obj:`[R]`.

    Raises:
        TrackFormatError: On a row with the wrong number of fields or a
            field that is not a number, naming the line.
    """
    texts = [text for _, text in lines]
    line = np.array([number for number, _ in lines], dtype=np.int64)
    # Count the fields of every row first, then split all rows at once (one
    # flat list of strings, not a list per row, keeps this fast).
    counts = np.array([len(text.split(delimiter)) for text in texts],
                      dtype=np.int64)
    if (counts != len(columns)).any():
        i = int(np.flatnonzero(counts != len(columns))[0])
        raise TrackFormatError(
            f'expected {len(columns)} fields ('
            f'{", ".join(name or "-" for name in columns)}), got '
            f'{counts[i]}', path, int(line[i]))
    glue = ' ' if delimiter is None else delimiter
    tokens = glue.join(texts).split(delimiter)
    out: Dict[str, np.ndarray] = {}
    for k, name in enumerate(columns):
        if name is None:
            continue
        column = tokens[k::len(columns)]
        if name in text_columns:
            out[name] = np.array([t.strip().strip('"') for t in column],
                                 dtype=str)
            continue
        try:
            out[name] = np.array(column, dtype=np.float64)
        except ValueError:
            for number, token in zip(line, column):
                try:
                    float(token)
                except ValueError:
                    raise TrackFormatError(
                        f'{name} {token.strip()!r} is not a number', path,
                        int(number)) from None
    return out, line


def integer_ids(values: np.ndarray, what: str, path: str,
                line: np.ndarray) -> np.ndarray:
    r"""Integer-valued numbers as :obj:`int64`.

    Args:
        values (np.ndarray): Parsed ids, shape :obj:`[R]` (float64).
        what (str): Column name, for error messages.
        path (str): The file, for error messages.
        line (np.ndarray): Line number of each value, shape :obj:`[R]`.

    Returns:
        np.ndarray: The ids, shape :obj:`[R]` (int64).

    Raises:
        TrackFormatError: Naming the first line whose id is not a finite
            integer.
    """
    bad = ~np.isfinite(values) | (values != np.round(values))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TrackFormatError(f'{what} {values[i]:g} is not an integer',
                               path, int(line[i]))
    return values.astype(np.int64)


def hold_out_by_time(tracks: Tracks, val_fraction: float
                     ) -> Tuple[Tracks, Tracks]:
    r"""Splits a table at a frame: the first :obj:`1 - val_fraction` of its
    distinct frames (rounded up) for training, the rest for validation.

    Rows are cut at the boundary, so a window of either part never overlaps
    the other part in time; windows that would cross the boundary are lost.

    Args:
        tracks (Tracks): The table.
        val_fraction (float): Share of the distinct frames held out, in
            :obj:`(0, 1)`.

    Returns:
        Tuple[Tracks, Tracks]: The training and the validation rows.
    """
    if not 0 < val_fraction < 1:
        raise ValueError(f'val_fraction must be in (0, 1) (got '
                         f'{val_fraction})')
    frames = np.unique(tracks.frame)
    if len(frames) == 0:
        return tracks, tracks
    cut = min(math.ceil((1 - val_fraction) * len(frames)), len(frames) - 1)
    late = tracks.frame >= frames[cut]
    return (tracks.subset(np.flatnonzero(~late)),
            tracks.subset(np.flatnonzero(late)))


def split_by_time(tables: DomainTables, split: str,
                  val_fraction: float) -> DomainTables:
    r"""The training (:obj:`split="train"`) or validation
    (:obj:`split="val"`) part of every table, by :func:`hold_out_by_time`;
    empty parts are dropped."""
    if split not in ('train', 'val'):
        raise ValueError(f'split must be "train" or "val" (got {split!r})')
    part = int(split == 'val')
    out = []
    for domain, tracks in tables:
        held = hold_out_by_time(tracks, val_fraction)[part]
        if len(held):
            out.append((domain, held))
    return out


class LeaveOneDomainOut:
    r"""Mixin for datasets whose constructor takes :obj:`target`: with a
    target domain, :obj:`split="test"` is every window of that domain and
    :obj:`"train"`/:obj:`"val"` are the other domains split by
    :func:`hold_out_by_time` (see :meth:`leave_one_out_tables`)."""

    @classmethod
    def leave_one_domain_out(cls, target: str, root: str, **kwargs
                             ) -> Tuple[TrajectoryDataset, TrajectoryDataset,
                                        TrajectoryDataset]:
        r"""The leave-one-domain-out protocol.

        Args:
            target (str): The unseen domain.
            root (str): The dataset root.
            **kwargs: Further constructor options.

        Returns:
            Tuple: :obj:`(source_train, source_val, target_test)`.
        """
        return tuple(cls(root, split=split, target=target, **kwargs)
                     for split in ('train', 'val', 'test'))

    @staticmethod
    def check_target(target: Optional[str], domains: Sequence[str]) -> None:
        r"""Raises :class:`ValueError` unless :obj:`target` is :obj:`None` or
        one of :obj:`domains`."""
        if target is not None and target not in domains:
            raise ValueError(f'unknown target domain {target!r} (domains: '
                             f'{sorted(domains)})')

    @staticmethod
    def leave_one_out_tables(tables: DomainTables, target: str, split: str,
                             val_fraction: float) -> DomainTables:
        r"""The tables of :obj:`split` under the leave-one-domain-out
        protocol with unseen domain :obj:`target`."""
        if split == 'test':
            return [(d, t) for d, t in tables if d == target]
        return split_by_time([(d, t) for d, t in tables if d != target],
                             split, val_fraction)


def resample_tracks(tracks: Tracks, source_dt: float, dt: float) -> Tracks:
    r"""Resamples every agent to a regular time grid by linear interpolation.

    The time of a row is :obj:`frame * source_dt`. The grid is every multiple
    of :obj:`dt` (aligned to frame 0); an agent gets a row at each grid time
    between two of its samples at most :obj:`dt` apart (larger gaps are not
    bridged), with x and y linearly interpolated. Resampled rows keep the
    file's frame unit (frame :obj:`k * dt / source_dt`) and the line of the
    sample at or before them.

    Args:
        tracks (Tracks): A validated table, frames in the file's unit.
        source_dt (float): Seconds per unit of the frame column.
        dt (float): Seconds between two resampled frames.

    Returns:
        Tracks: The resampled table, with :obj:`dt` set to :obj:`dt`.
    """
    if source_dt <= 0 or dt <= 0:
        raise ValueError(f'need source_dt > 0 and dt > 0 (got {source_dt}, '
                         f'{dt})')
    ratio = dt / source_dt
    if abs(ratio - round(ratio)) < 1e-9 * max(ratio, 1.0):
        ratio = float(round(ratio))
    frame, agent, xy, line = [], [], [], []
    order = np.lexsort((tracks.frame, tracks.agent))
    ids, starts = np.unique(tracks.agent[order], return_index=True)
    for a, rows in zip(ids, np.split(order, starts[1:])):
        f = tracks.frame[rows]
        breaks = np.flatnonzero(np.diff(f) * source_dt > dt * (1 + 1e-9))
        for seg in np.split(np.arange(len(rows)), breaks + 1):
            fs = f[seg]
            first, last = math.ceil(fs[0] / ratio - 1e-9), math.floor(
                fs[-1] / ratio + 1e-9)
            if last < first:
                continue
            grid = np.arange(first, last + 1) * ratio
            grid = np.clip(grid, fs[0], fs[-1])
            seg_rows = rows[seg]
            frame.append(grid)
            agent.append(np.full(len(grid), a, dtype=np.int64))
            xy.append(np.stack([np.interp(grid, fs, tracks.xy[seg_rows, 0]),
                                np.interp(grid, fs, tracks.xy[seg_rows, 1])],
                               axis=1))
            before = np.searchsorted(fs, grid + 1e-9 * ratio, side='right') - 1
            line.append(tracks.line[seg_rows[before]])
    if not frame:
        raise TrackFormatError(f'no agent has samples at most {dt} s apart '
                               f'(source_dt {source_dt}); TrackFiles only '
                               'resamples to a coarser or equal step',
                               tracks.source)
    return Tracks(np.concatenate(frame), np.concatenate(agent),
                  np.concatenate(xy), dt, tracks.unit, tracks.source,
                  tracks.agent_type, tracks.team, np.concatenate(line),
                  tracks.default_type)


def default_relations(units_per_meter: float = 1.0,
                      group_pairs: Optional[Sequence[Tuple[str, str]]] = None
                      ) -> Tuple[RelationRule, ...]:
    r"""The default relations: neighbours within 3 m (Trajectron++'s
    pedestrian attention radius) and walking groups (mean distance at most
    2 m, mean velocities at most 0.5 m/s apart).

    Args:
        units_per_meter (float): Data units per meter (e.g. pixels per
            meter), to convert the radii.
        group_pairs (Sequence[Tuple[str, str]], optional): The node-type
            pairs groups relate; all pairs if :obj:`None`.

    Returns:
        Tuple[RelationRule, ...]: A :class:`~metatra_pyg.data.NeighborRelation`
        and a :class:`~metatra_pyg.data.GroupRelation`.
    """
    return (NeighborRelation(3.0 * units_per_meter),
            GroupRelation(2.0 * units_per_meter, 0.5 * units_per_meter,
                          pairs=group_pairs))


class TrackFiles(LeaveOneDomainOut, TrajectoryDataset):
    r"""Scene graphs from users' own track files, one domain per file.

    Each file has one row per agent and annotated frame; :obj:`columns`
    names its fields. Agent ids must be integers. Rows are validated
    (non-finite values, duplicate (frame, agent) rows) and, when
    :obj:`source_dt` is given, resampled to :obj:`dt` by
    :func:`resample_tracks`; then windows are cut with the Social-GAN rule
    (:func:`~metatra_pyg.data.sliding_windows`; note that it pairs
    consecutive *annotated* frames, so the file's frames should be evenly
    spaced). Errors name the file and line.

    Splits: without :obj:`target`, :obj:`"test"` is every window of every
    file (to evaluate a trained model on the recordings), and
    :obj:`"train"`/:obj:`"val"` split each file by
    :func:`hold_out_by_time` (to train on them; these overlap
    :obj:`"test"`). With :obj:`target`, the leave-one-domain-out protocol
    (:meth:`leave_one_domain_out`).

    Args:
        root (str): Folder of the files (relative :obj:`files` are resolved
            against it) and of :obj:`processed/`.
        files (Sequence[str]): The track files (:obj:`.gz` ones are
            decompressed).
        dt (float): Seconds between the frames of a window.
        unit (str): Unit of x and y, e.g. :obj:`"m"`.
        columns (Sequence[str or None]): Name of every field: :obj:`"frame"`,
            :obj:`"agent"`, :obj:`"x"`, :obj:`"y"` (each once), optionally
            :obj:`"class"`; :obj:`None` skips a field.
        delimiter (str, optional): Field separator; :obj:`None` splits on
            whitespace.
        header (bool): Whether each file's first line is a header.
        domain_of (Mapping or Callable, optional): Domain of each file, as a
            mapping from the entries of :obj:`files` or a function of the
            entry; defaults to the file stem (:obj:`"plaza"` for
            :obj:`"plaza.csv.gz"`).
        classes (Mapping[str, str], optional): Node type of each label of the
            :obj:`"class"` column (required with that column; other labels
            are errors). Without a class column, every agent is a
            :obj:`"pedestrian"`.
        source_dt (float, optional): Seconds per unit of the frame column;
            if given, the tracks are resampled to :obj:`dt`. Without it,
            consecutive annotated frames are taken to be :obj:`dt` apart.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        target (str, optional): Unseen domain of the leave-one-domain-out
            protocol.
        val_fraction (float): Share of each file's frames held out for
            validation.
        min_agents (int): Fewest agents of a kept window.
        relations (Sequence[RelationRule], optional): Relation rules;
            defaults to :func:`default_relations` (only for :obj:`unit="m"`).
        processed_dir, transform, pre_transform, pre_filter, force_reload:
            See :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    def __init__(self, root: str, files: Sequence[str], dt: float, unit: str,
                 columns: Sequence[Optional[str]] = ('frame', 'agent', 'x',
                                                     'y'),
                 delimiter: Optional[str] = None, header: bool = False,
                 domain_of: Optional[Union[Mapping[str, str],
                                           Callable[[str], str]]] = None,
                 classes: Optional[Mapping[str, str]] = None,
                 source_dt: Optional[float] = None, obs_len: int = 8,
                 pred_len: int = 12, split: str = 'test',
                 target: Optional[str] = None, val_fraction: float = 0.2,
                 min_agents: int = 1,
                 relations: Optional[Sequence[RelationRule]] = None,
                 processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        self.columns = tuple(columns)
        for name in self.columns:
            if name is not None and name not in TRACK_COLUMNS:
                raise ValueError(f'unknown column {name!r} (known: '
                                 f'{TRACK_COLUMNS}, or None to skip)')
        for name in TRACK_COLUMNS[:4]:
            if self.columns.count(name) != 1:
                raise ValueError(f'columns must name {name!r} exactly once '
                                 f'(got {self.columns})')
        if ('class' in self.columns) != (classes is not None):
            raise ValueError('a "class" column and the classes mapping go '
                             'together')
        if relations is None and unit != 'm':
            raise ValueError(f'give relations (with radii in {unit!r}); the '
                             'default relations are in meters')
        if not files:
            raise ValueError('files is empty')
        self.files = list(files)
        self.dt = float(dt)
        self.unit = unit
        self.delimiter = delimiter
        self.header = header
        self.classes = dict(classes) if classes is not None else None
        self.source_dt = source_dt
        self.val_fraction = val_fraction
        self.relations = tuple(relations or default_relations())
        self.file_domains = {f: self._domain(f, domain_of)
                             for f in self.files}
        self.check_target(target, list(self.file_domains.values()))
        self.target = target
        self._root = osp.expanduser(root)
        self.sha256 = {f: sha256_of(self._path(f)) if osp.isfile(
            self._path(f)) else None for f in self.files}
        super().__init__(root, split, obs_len, pred_len, min_agents,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload)

    @staticmethod
    def _domain(file: str, domain_of) -> str:
        if domain_of is None:
            name = osp.basename(file)
            return name[:-3].rsplit('.', 1)[0] if name.endswith(
                '.gz') else osp.splitext(name)[0]
        if callable(domain_of):
            return str(domain_of(file))
        if file not in domain_of:
            raise ValueError(f'domain_of has no domain for {file!r}')
        return str(domain_of[file])

    def _path(self, file: str) -> str:
        return osp.join(self._root, file)

    @property
    def raw_dir(self) -> str:
        return self.root

    @property
    def raw_file_names(self) -> List[str]:
        return self.files

    @property
    def checksums(self) -> Dict[str, str]:
        # Files are the user's own: their hashes only key the cache.
        return {}

    @property
    def schema(self) -> SceneSchema:
        node_types = (sorted(set(self.classes.values()))
                      if self.classes is not None else ['pedestrian'])
        return SceneSchema(node_types, self.relations)

    @property
    def config(self) -> str:
        return (f'{super().config}-{self.dt}-{self.unit}-{self.columns}-'
                f'{self.delimiter!r}-{self.header}-'
                f'{sorted((self.classes or {}).items())}-'
                f'{self.source_dt}-{self.target}-{self.val_fraction}-'
                f'{sorted(self.file_domains.items())}-'
                f'{sorted(self.sha256.items())}')

    @property
    def processed_file_names(self) -> List[str]:
        protocol = 'files' if self.target is None else f'loo-{self.target}'
        return [f'{protocol}_{name}' for name in super().processed_file_names]

    def download(self) -> None:
        for f in self.files:
            if not osp.isfile(self._path(f)):
                raise TrackFormatError('file is missing', self._path(f))

    def read_file(self, file: str) -> Tracks:
        r"""The validated (and, with :obj:`source_dt`, resampled) table of
        one file."""
        path = self._path(file)
        lines = read_lines(path)
        if self.header:
            lines = lines[1:]
        cols, line = parse_table(lines, path, self.columns, self.delimiter,
                                 text_columns=('class',))
        agent = integer_ids(cols['agent'], 'agent id', path, line)
        agent_type = ({} if self.classes is None else
                      self._agent_types(cols['class'], agent, path, line))
        tracks = Tracks(cols['frame'], agent,
                        np.stack([cols['x'], cols['y']], axis=1), self.dt,
                        self.unit, path, agent_type=agent_type,
                        line=line).validate()
        if self.source_dt is not None:
            tracks = resample_tracks(tracks, self.source_dt, self.dt)
        return tracks

    def _agent_types(self, label: np.ndarray, agent: np.ndarray, path: str,
                     line: np.ndarray) -> Dict[int, str]:
        agent_type: Dict[int, str] = {}
        first_label: Dict[int, str] = {}
        for a, lab, number in zip(agent.tolist(), label.tolist(),
                                  line.tolist()):
            if lab not in self.classes:
                raise TrackFormatError(
                    f'class {lab!r} is not in classes '
                    f'{sorted(self.classes)}', path, number)
            if first_label.setdefault(a, lab) != lab:
                raise TrackFormatError(
                    f'agent {a} changes class from {first_label[a]!r} to '
                    f'{lab!r}', path, number)
            agent_type[a] = self.classes[lab]
        return agent_type

    def read_tracks(self) -> DomainTables:
        tables = [(self.file_domains[f], self.read_file(f))
                  for f in self.files]
        if self.target is not None:
            return self.leave_one_out_tables(tables, self.target, self.split,
                                             self.val_fraction)
        if self.split == 'test':
            return tables
        return split_by_time(tables, self.split, self.val_fraction)
