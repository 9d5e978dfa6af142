r"""Users' own track files as a dataset.

A track file is a delimited text file (optionally gzip-compressed) with one
row per agent and annotated frame: frame number, agent id, x, y and
optionally an agent-class label. :class:`TrackFileFormat` says how to read
one (and, with :obj:`source_dt`, resamples it to the protocol's step by
:func:`~metatra_pyg.datasets.tables.resample_tracks`); :class:`TrackFiles`
reads a list of them, one domain per file, cuts windows of evenly spaced
frames (see :func:`~metatra_pyg.data.sliding_windows`) and builds one scene
graph per window.
"""
import os
import os.path as osp
from dataclasses import dataclass, field
from typing import (Any, Callable, Dict, List, Mapping, Optional, Sequence,
                    Tuple, Union)

import numpy as np

from metatra_pyg.data import (GroupRelation, NeighborRelation, RelationRule,
                              SceneSchema, TrackFormatError, Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.tables import (DomainTables, LeaveOneDomainOut,
                                         integer_ids, parse_table, read_lines,
                                         resample_tracks, split_by_time)

#: Column names :class:`TrackFileFormat` understands.
TRACK_COLUMNS = ('frame', 'agent', 'x', 'y', 'class')
#: File name endings :meth:`TrackFiles.domain_tables` takes for track files.
TRACK_FILE_SUFFIXES = ('.txt', '.csv', '.tsv', '.txt.gz', '.csv.gz',
                       '.tsv.gz')

DomainOf = Union[Mapping[str, str], Callable[[str], str], None]


@dataclass
class TrackFileFormat:
    r"""How to read a track file (see :class:`TrackFiles` for the fields).

    Args:
        dt (float): Seconds between the frames of a window.
        unit (str): Unit of x and y, e.g. :obj:`"m"`.
        columns (Sequence[str or None]): Name of every field:
            :obj:`"frame"`, :obj:`"agent"`, :obj:`"x"`, :obj:`"y"` (each
            once), optionally :obj:`"class"`; :obj:`None` skips a field.
        delimiter (str, optional): Field separator; :obj:`None` splits on
            whitespace.
        header (bool): Whether each file's first line is a header.
        classes (Mapping[str, str], optional): Node type of each label of the
            :obj:`"class"` column (required with that column).
        source_dt (float, optional): Seconds per unit of the frame column; if
            given, tables are resampled to :obj:`dt`.
    """
    dt: float
    unit: str
    columns: Sequence[Optional[str]] = ('frame', 'agent', 'x', 'y')
    delimiter: Optional[str] = None
    header: bool = False
    classes: Optional[Mapping[str, str]] = None
    source_dt: Optional[float] = None
    node_types: List[str] = field(init=False)

    def __post_init__(self) -> None:
        self.columns = tuple(self.columns)
        for name in self.columns:
            if name is not None and name not in TRACK_COLUMNS:
                raise ValueError(f'unknown column {name!r} (known: '
                                 f'{TRACK_COLUMNS}, or None to skip)')
        for name in TRACK_COLUMNS[:4]:
            if self.columns.count(name) != 1:
                raise ValueError(f'columns must name {name!r} exactly once '
                                 f'(got {self.columns})')
        if ('class' in self.columns) != (self.classes is not None):
            raise ValueError('a "class" column and the classes mapping go '
                             'together')
        if not self.dt > 0 or not (self.source_dt is None
                                   or self.source_dt > 0):
            raise ValueError(f'dt and source_dt must be positive (got '
                             f'{self.dt}, {self.source_dt})')
        self.dt = float(self.dt)
        if self.classes is not None:
            self.classes = dict(sorted(self.classes.items()))
        self.node_types = (sorted(set(self.classes.values()))
                           if self.classes is not None else ['pedestrian'])

    def read(self, path: str) -> Tracks:
        r"""The validated table of one file, :obj:`R` rows (:obj:`xy` of
        shape :obj:`[R, 2]`), frames as in the file.

        Without :obj:`source_dt`, consecutive annotated frames are taken to
        be :obj:`dt` apart (:obj:`Tracks.dt` is :obj:`dt`); with it, the
        file's step is its smallest distance between consecutive distinct
        frames, and :obj:`Tracks.dt` is that step times :obj:`source_dt`.

        Raises:
            TrackFormatError: Naming the file and line: a missing file, a
                truncated gzip stream, a row with the wrong number of fields,
                a bad number or agent id, an unknown or changing class, a
                non-finite value or a duplicate row.
        """
        lines = read_lines(path)
        if self.header:
            lines = lines[1:]
        cols, line = parse_table(lines, path, self.columns, self.delimiter,
                                 text_columns=('class', ))
        agent = integer_ids(cols['agent'], 'agent id', path, line)
        agent_type = ({} if self.classes is None else
                      self._agent_types(cols['class'], agent, path, line))
        dt = self.dt
        if self.source_dt is not None:
            dt = self.frame_step(cols['frame']) * self.source_dt
        return Tracks(cols['frame'], agent,
                      np.stack([cols['x'], cols['y']], axis=1), dt,
                      self.unit, path, agent_type=agent_type,
                      line=line).validate()

    @staticmethod
    def frame_step(frame: np.ndarray) -> float:
        r"""The smallest distance between consecutive distinct frames of
        :obj:`frame` (:obj:`[R]`), or 1 for fewer than two frames."""
        steps = np.diff(np.unique(frame))
        return float(steps.min()) if steps.size else 1.0

    def to_protocol(self, tracks: Tracks) -> List[Tracks]:
        r""":obj:`tracks` (as :meth:`read` returns it) at :obj:`dt`: resampled
        to one table per gap-free segment with :obj:`source_dt`, else
        unchanged."""
        if self.source_dt is None:
            return [tracks]
        return resample_tracks(tracks, self.dt, tracks.dt / self.source_dt)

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


def domain_of_file(file: str, domain_of: DomainOf = None) -> str:
    r"""The domain of a track file: :obj:`domain_of[file]` or
    :obj:`domain_of(file)`, else the file stem (:obj:`"plaza"` for
    :obj:`"plaza.csv.gz"`)."""
    if domain_of is None:
        name = osp.basename(file)
        return name[:-3].rsplit('.', 1)[0] if name.endswith(
            '.gz') else osp.splitext(name)[0]
    if callable(domain_of):
        return str(domain_of(file))
    if file not in domain_of:
        raise ValueError(f'domain_of has no domain for {file!r}')
    return str(domain_of[file])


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


def list_track_files(root: str) -> List[str]:
    r"""The files of :obj:`root` ending in one of
    :data:`TRACK_FILE_SUFFIXES`, sorted; raises :class:`TrackFormatError`
    if there is none."""
    root = osp.expanduser(root)
    files = sorted(f for f in os.listdir(root)
                   if f.endswith(TRACK_FILE_SUFFIXES))
    if not files:
        raise TrackFormatError(f'no track files (ending in '
                               f'{", ".join(TRACK_FILE_SUFFIXES)})', root)
    return files


class TrackFiles(LeaveOneDomainOut, TrajectoryDataset):
    r"""Scene graphs from users' own track files, one domain per file.

    Each file has one row per agent and annotated frame; :obj:`columns`
    names its fields. Agent ids must be integers. Rows are validated
    (non-finite values, duplicate (frame, agent) rows) and, when
    :obj:`source_dt` is given, resampled to :obj:`dt` by
    :func:`~metatra_pyg.datasets.tables.resample_tracks` (cut at gaps,
    never interpolated across a missing row); then windows are cut with the
    Social-GAN rule (:func:`~metatra_pyg.data.sliding_windows`), which pairs
    consecutive *annotated* frames, so by default
    (:obj:`even_spacing=True`) windows whose frames are not evenly spaced,
    i.e. that span a time gap in which nobody is present, are dropped.
    Errors name the file and line.

    Splits: without :obj:`target`, :obj:`"test"` is every window of every
    file (to evaluate a trained model on the recordings), and
    :obj:`"train"`/:obj:`"val"` split each file by
    :func:`~metatra_pyg.datasets.tables.hold_out_by_time` before resampling
    (to train on them; these overlap
    :obj:`"test"`). With :obj:`target`, the leave-one-domain-out protocol
    (:meth:`leave_one_domain_out`).

    Args:
        root (str): Folder of the files (relative :obj:`files` are resolved
            against it) and of :obj:`processed/`.
        files (Sequence[str], optional): The track files (:obj:`.gz` ones
            are decompressed); every track file of :obj:`root`
            (:func:`list_track_files`) by default.
        dt (float): Seconds between the frames of a window.
            (default: :obj:`0.4`)
        unit (str): Unit of x and y. (default: :obj:`"m"`)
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
        even_spacing (bool): Drop windows whose frames are not evenly
            spaced (see :func:`~metatra_pyg.data.sliding_windows`).
        processed_dir, transform, pre_transform, pre_filter, force_reload:
            See :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    raw_folder = None  # the files lie in root itself

    def __init__(self, root: str, files: Optional[Sequence[str]] = None,
                 dt: float = 0.4, unit: str = 'm',
                 columns: Sequence[Optional[str]] = ('frame', 'agent', 'x',
                                                     'y'),
                 delimiter: Optional[str] = None, header: bool = False,
                 domain_of: DomainOf = None,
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
                 force_reload: bool = False,
                 even_spacing: bool = True) -> None:
        self.format = TrackFileFormat(dt, unit, columns, delimiter, header,
                                      classes, source_dt)
        if relations is None and unit != 'm':
            raise ValueError(f'give relations (with radii in {unit!r}); the '
                             'default relations are in meters')
        self.files = list_track_files(root) if files is None else list(files)
        if not self.files:
            raise ValueError('files is empty')
        self.val_fraction = val_fraction
        self.relations = tuple(relations or default_relations())
        self.file_domains = {f: domain_of_file(f, domain_of)
                             for f in self.files}
        self.check_target(target, list(self.file_domains.values()))
        self.target = target
        self._root = osp.expanduser(root)
        super().__init__(root, split, obs_len, pred_len, min_agents,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload, even_spacing)

    @classmethod
    def domain_tables(cls, root: str, files: Optional[Sequence[str]] = None,
                      domain_of: DomainOf = None,
                      **format_options) -> DomainTables:
        r"""The tables of every file at :obj:`dt` (resampled as
        :class:`TrackFiles` does, one table per gap-free segment), tagged by
        domain.

        Args:
            root (str): Folder of the files.
            files (Sequence[str], optional): The files; by default every file
                in :obj:`root` ending in one of :data:`TRACK_FILE_SUFFIXES`.
            domain_of (Mapping or Callable, optional): As for
                :class:`TrackFiles`.
            **format_options: The fields of :class:`TrackFileFormat`
                (:obj:`dt` and :obj:`unit` are required).
        """
        root = osp.expanduser(root)
        fmt = TrackFileFormat(**format_options)
        files = list_track_files(root) if files is None else files
        return [(domain_of_file(f, domain_of), t) for f in files
                for t in fmt.to_protocol(fmt.read(osp.join(root, f)))]

    def _path(self, file: str) -> str:
        return osp.join(self._root, file)

    @property
    def raw_file_names(self) -> List[str]:
        return self.files

    @property
    def checksums(self) -> Dict[str, str]:
        # Files are the user's own: their hashes only key the cache.
        return {}

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(self.format.node_types, self.relations)

    def processing_options(self) -> Dict[str, Any]:
        # The files' sha256 are checked as those of raw files.
        return {**super().processing_options(), 'format': self.format,
                'target': self.target, 'val_fraction': self.val_fraction,
                'files': self.files, 'domains': self.file_domains}

    @property
    def processed_file_names(self) -> List[str]:
        protocol = 'files' if self.target is None else f'loo-{self.target}'
        return [f'{protocol}_{name}' for name in super().processed_file_names]

    def download(self) -> None:
        for f in self.files:
            if not osp.isfile(self._path(f)):
                raise TrackFormatError('file is missing', self._path(f))

    def read_tracks(self) -> DomainTables:
        tables = [(self.file_domains[f], self.format.read(self._path(f)))
                  for f in self.files]
        if self.target is not None:
            tables = self.leave_one_out_tables(tables, self.target,
                                               self.split, self.val_fraction)
        elif self.split != 'test':
            tables = split_by_time(tables, self.split, self.val_fraction)
        return [(domain, t) for domain, tracks in tables
                for t in self.format.to_protocol(tracks)]
