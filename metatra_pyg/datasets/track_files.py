r"""Users' own track files as a dataset: :class:`TrackFiles` reads a list
of them (:class:`~metatra_pyg.io.track_files.TrackFileFormat`), one domain
per file, cuts windows of evenly spaced frames (see
:func:`~metatra_pyg.data.sliding_windows`) and builds one scene graph per
window.
"""
import os.path as osp
from typing import (Any, Callable, Dict, List, Mapping, Optional, Sequence,
                    Tuple, Union)

from metatra_pyg.data import (GroupRelation, NeighborRelation, RelationRule,
                              SceneSchema, TrackFormatError)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.splits import (DomainTables, check_target,
                                         leave_one_out_tables, split_by_time)
from metatra_pyg.io.track_files import (AUTO, TrackFileFormat,
                                        list_track_files)

DomainOf = Union[Mapping[str, str], Callable[[str], str], None]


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


def file_domains(files: Sequence[str],
                 domain_of: DomainOf = None) -> Dict[str, str]:
    r"""The domain of every file (:func:`domain_of_file`).

    Raises:
        TrackFormatError: When two files have the same stem and no
            :obj:`domain_of` says their domains (e.g. :obj:`plaza.txt` and
            :obj:`plaza.csv`, which would silently become one domain).
    """
    out: Dict[str, str] = {}
    for f in files:
        domain = domain_of_file(f, domain_of)
        other = next((g for g, d in out.items() if d == domain), None)
        if domain_of is None and other is not None:
            raise TrackFormatError(
                f'{other} and {osp.basename(f)} have the same stem, the '
                f'domain name {domain!r}; rename one (or read them with '
                f'domain_of)', f)
        out[f] = domain
    return out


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


class TrackFiles(TrajectoryDataset):
    r"""Scene graphs from users' own track files, one domain per file.

    Each file is read by :class:`TrackFileFormat` (layout found from its
    first line unless given; agent ids must be integers; rows validated:
    non-finite values, duplicate (frame, agent) rows). When its seconds per
    frame are known (:obj:`source_dt` or a :obj:`time` column) it is
    resampled to :obj:`dt` by
    :func:`~metatra_pyg.data.resample.resample_tracks` (cut at gaps,
    never interpolated across a missing row); then windows are cut with the
    Social-GAN rule of ETH-UCY (:func:`~metatra_pyg.data.sliding_windows`:
    :obj:`obs_len + pred_len` consecutive distinct frames, the agents
    present at all of them, at least :obj:`min_agents` of them, 2 by
    default), except that by default (:obj:`even_spacing=True`) windows
    whose frames are not evenly spaced, i.e. that span a time gap in which
    nobody is present, are dropped. Errors name the file and line.

    The constructor follows the datasets' keyword contract (see
    :class:`~metatra_pyg.datasets.TrajectoryDataset`), except that
    :obj:`split` defaults to :obj:`"test"`, every window of every file.

    Splits: without :obj:`target`, :obj:`"test"` is every window of every
    file (to evaluate a trained model on the recordings), and
    :obj:`"train"`/:obj:`"val"` split each file by
    :func:`~metatra_pyg.datasets.splits.split_by_time` before resampling
    (to train on them; these overlap
    :obj:`"test"`). With :obj:`target`, the leave-one-domain-out protocol
    (:meth:`leave_one_domain_out`).

    Args:
        root (str, optional): Folder of the files (relative :obj:`files`
            are resolved against it) and of :obj:`processed/`.
        files (Sequence[str], optional): The track files (:obj:`.gz` ones
            are decompressed); every track file of :obj:`root`
            (:func:`list_track_files`) by default.
        dt (float): Seconds between the frames of a window.
            (default: :obj:`0.4`)
        unit (str): Unit of x and y. (default: :obj:`"m"`)
        columns (Sequence[str or None], optional): Name of every field
            (:data:`TRACK_COLUMNS`; :obj:`None` skips a field); by default
            from each file's header or number of fields
            (:class:`TrackFileFormat`).
        delimiter (str, optional): Field separator; :obj:`None` splits on
            whitespace; :data:`AUTO` finds it from each file's first line.
        header (bool or str): Whether each file's first line is a header;
            :data:`AUTO` finds it.
        domain_of (Mapping or Callable, optional): Domain of each file, as a
            mapping from the entries of :obj:`files` or a function of the
            entry; defaults to the file stem (:obj:`"plaza"` for
            :obj:`"plaza.csv.gz"`).
        classes (Mapping[str, str], optional): Node type of each label of the
            :obj:`"class"` column (required with that column; other labels
            are errors). Without a class column, every agent is a
            :obj:`"pedestrian"`.
        source_dt (float, optional): Seconds per unit of the frame column;
            if given (or with a :obj:`time` column), the tracks are
            resampled to :obj:`dt`. Without it, consecutive annotated frames
            are taken to be :obj:`dt` apart (integer frames more than 1
            apart only; see :class:`TrackFileFormat`).
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
            (default: :obj:`"test"`)
        val_fraction (float): Share of each file's frames held out for
            validation.
        **options: The shared options of
            :class:`~metatra_pyg.datasets.TrajectoryDataset`: here
            :obj:`target` is the unseen domain of the leave-one-domain-out
            protocol, :obj:`min_agents` is 2 (the Social-GAN rule, as for
            ETH-UCY), :obj:`even_spacing` defaults to :obj:`True` and
            :obj:`relations` to :func:`default_relations` (only for
            :obj:`unit="m"`).
    """
    raw_folder = None  # the files lie in root itself
    data_folder = 'files'
    default_options = {'even_spacing': True}
    default_relation_rules = default_relations()

    def __init__(self, root: Optional[str] = None, split: str = 'test', *,
                 files: Optional[Sequence[str]] = None,
                 dt: float = 0.4, unit: str = 'm',
                 columns: Optional[Sequence[Optional[str]]] = None,
                 delimiter: Optional[str] = AUTO,
                 header: Union[bool, str] = AUTO,
                 domain_of: DomainOf = None,
                 classes: Optional[Mapping[str, str]] = None,
                 source_dt: Optional[float] = None,
                 val_fraction: float = 0.2, **options: Any) -> None:
        options = self.resolve_options(options)
        self.format = TrackFileFormat(dt, unit, columns, delimiter, header,
                                      classes, source_dt)
        if options['relations'] is None and unit != 'm':
            raise ValueError(f'give relations (with radii in {unit!r}); the '
                             'default relations are in meters')
        root = self.default_root() if root is None else root
        self.files = (list_track_files(root, self.format) if files is None
                      else list(files))
        if not self.files:
            raise ValueError('files is empty')
        self.val_fraction = val_fraction
        self.file_domains = file_domains(self.files, domain_of)
        check_target(options['target'], list(self.file_domains.values()))
        self._root = osp.expanduser(root)
        # An empty sequence of relations means the defaults too.
        options['relations'] = options['relations'] or None
        super().__init__(root, split, **options)

    @classmethod
    def domain_tables(cls, root: str, files: Optional[Sequence[str]] = None,
                      domain_of: DomainOf = None,
                      **format_options) -> DomainTables:
        r"""The tables of every file at :obj:`dt` (resampled as
        :class:`TrackFiles` does, one table per gap-free segment), tagged by
        domain.

        Args:
            root (str): Folder of the files.
            files (Sequence[str], optional): The files; by default the track
                files of :obj:`root` (:func:`list_track_files`).
            domain_of (Mapping or Callable, optional): As for
                :class:`TrackFiles`.
            **format_options: The fields of :class:`TrackFileFormat`
                (:obj:`dt` and :obj:`unit` are required).
        """
        root = osp.expanduser(root)
        fmt = TrackFileFormat(**format_options)
        files = list_track_files(root, fmt) if files is None else files
        domains = file_domains(files, domain_of)
        return [(domains[f], t) for f in files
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
            tables = leave_one_out_tables(tables, self.target, self.split,
                                          self.val_fraction)
        elif self.split != 'test':
            tables = split_by_time(tables, self.split, self.val_fraction)
        return [(domain, t) for domain, tracks in tables
                for t in self.format.to_protocol(tracks)]
