r"""The Stanford Drone Dataset (SDD): the TrajNet pedestrian split
(:class:`SDD`, read by :mod:`metatra_pyg.io.trajnet`) and the raw all-agent
annotations (:class:`SDDAllAgents`, read by :mod:`metatra_pyg.io.sdd_raw`).

Both use 2.5 fps (:obj:`dt = 0.4` s, every 12th 30 fps video frame), image
coordinates (x right, y down, origin at the top-left corner of the scene's
reference image) and the 8 campus locations as domains (:func:`location_of`).
See :obj:`datasets/sdd/README.md` for sources, license and the root layout.
"""
import os
import os.path as osp
from typing import Any, Dict, List, Optional, Sequence, Tuple

from torch_geometric.data import download_url

from metatra_pyg.data import (RelationRule, SceneSchema, TrackFormatError,
                              Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.splits import (DomainTables, check_target,
                                         leave_one_out_tables, split_by_time)
from metatra_pyg.datasets.track_files import default_relations
from metatra_pyg.io.integrity import load_checksums
from metatra_pyg.io.sdd_raw import (AGENT_NODE_TYPES, gzip_like_gnu,
                                    read_estimated_scales,
                                    read_raw_annotations)
from metatra_pyg.io.trajnet import (TRAJNET_SCENES, read_trajnet_meters,
                                    read_trajnet_pixels, write_trajnet_pixels)

#: SocialVAE commit holding the TrajNet split in meters and ``H_SDD.txt``.
SOCIALVAE_URL = ('https://raw.githubusercontent.com/xupei0610/SocialVAE/'
                 'eb23cbae562bac2c2dcf0d81529e6ab2ac280962/data/sdd')
#: OpenTraj commit holding the raw SDD annotations and their scales.
OPENTRAJ_URL = ('https://raw.githubusercontent.com/crowdbotp/OpenTraj/'
                '97ec1d5e1b579f26febeaa9083705952deac338a/datasets/SDD')

#: Pixels per meter used to convert the default relation radii (SDD's
#: meters-per-pixel ratios have a median of 0.0395 over its 54 scenes).
NOMINAL_PIXELS_PER_METER = 25.0

LOCATIONS = ('bookstore', 'coupa', 'deathCircle', 'gates', 'hyang', 'little',
             'nexus', 'quad')

TRAJNET_PIXELS = 'sdd_trajnet_pixels.csv.gz'
HOMOGRAPHY_FILE = 'H_SDD.txt'

RAW_DIR = 'raw_annotations_partial'
SCALES_FILE = 'estimated_scales.yaml'
#: The raw videos staged (23 of 60; bookstore and coupa are missing), as
#: ``location/videoK``, split by video: test = the videos of TrajNet test
#: scenes, val = the highest-numbered remaining video of every location with
#: at least two remaining, train = the rest.
RAW_VIDEO_SPLITS = {
    'train': ('deathCircle/video2', 'gates/video4', 'gates/video5',
              'gates/video6', 'gates/video7', 'hyang/video7', 'hyang/video9',
              'hyang/video12', 'hyang/video13', 'nexus/video3',
              'nexus/video4'),
    'val': ('deathCircle/video4', 'gates/video8', 'hyang/video14',
            'nexus/video10'),
    'test': ('gates/video2', 'hyang/video8', 'little/video0', 'nexus/video5',
             'quad/video0', 'quad/video1', 'quad/video2', 'quad/video3'),
}
#: sha256 of every file the two datasets read, relative to the root.
SHA256 = load_checksums('sdd')


def location_of(scene: str) -> str:
    r"""The location (domain) of a scene id or raw video: :obj:`"coupa_0"`
    and :obj:`"coupa/video0"` are in :obj:`"coupa"`."""
    location = scene.split('/')[0].rsplit('_', 1)[0]
    if location not in LOCATIONS:
        raise ValueError(f'{scene!r} is not at an SDD location {LOCATIONS}')
    return location


class _SDDBase(TrajectoryDataset):
    r"""Options and protocols both SDD datasets share (see :class:`SDD`).

    Subclasses define :obj:`parts` (the standard split: part name to the
    scene ids or videos in it), :obj:`part_of_split` (the part each split is
    read from, and whether the split is that part's
    :func:`~metatra_pyg.datasets.splits.hold_out_by_time` share) and
    :meth:`read_scenes`.
    """
    raw_folder = None  # the files lie in root itself
    data_folder = 'sdd'
    units = ('px', 'm')
    parts: Dict[str, Tuple[str, ...]]
    part_of_split: Dict[str, Tuple[str, bool]]
    #: The locations, i.e. the targets of :meth:`leave_one_domain_out`.
    FOLDS: Tuple[str, ...]
    #: The node-type pairs of the default group relation (:obj:`None`: all).
    group_pairs: Optional[Tuple[Tuple[str, str], ...]] = None
    #: Name of the protocol without :obj:`target`, in processed file names.
    standard_protocol: str
    default_options = {'min_agents': 1}

    def __init__(self, root: Optional[str] = None, split: str = 'train', *,
                 unit: str = 'px', val_fraction: float = 0.2,
                 recordings: Optional[Sequence[str]] = None,
                 **options: Any) -> None:
        options = self.resolve_options(options)
        if unit not in self.units:
            raise ValueError(f'unit must be one of {self.units} (got '
                             f'{unit!r})')
        every = [name for names in self.parts.values() for name in names]
        unknown = sorted(set(recordings or ()) - set(every))
        if unknown:
            raise ValueError(f'unknown recordings {unknown} (known: '
                             f'{every})')
        check_target(options['target'], self.FOLDS)
        self.unit = unit
        self.val_fraction = val_fraction
        self.subset = (None if recordings is None else
                       tuple(sorted(set(recordings))))
        # An empty sequence of relations means the defaults too.
        options['relations'] = options['relations'] or None
        super().__init__(root, split, **options)

    @property
    def default_relation_rules(self) -> Tuple[RelationRule, ...]:
        r"""Neighbours within 3 m and groups
        (:func:`~metatra_pyg.datasets.track_files.default_relations`),
        the radii in :obj:`unit` (25 px/m for pixels)."""
        return default_relations(
            1.0 if self.unit == 'm' else NOMINAL_PIXELS_PER_METER,
            self.group_pairs)

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(self.node_types, self.relations)

    @property
    def checksums(self) -> Dict[str, str]:
        return {name: SHA256[name] for name in self.raw_file_names}

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'unit': self.unit,
                'target': self.target, 'val_fraction': self.val_fraction,
                'subset': self.subset}

    @property
    def processed_file_names(self) -> List[str]:
        protocol = (self.standard_protocol if self.target is None else
                    f'loo-{self.target}')
        return [f'{protocol}_{self.unit}_{name}'
                for name in super().processed_file_names]

    def read_tracks(self) -> DomainTables:
        if self.target is None:
            return self.split_tables(self.raw_dir, self.split, self.unit,
                                     self.val_fraction, self.subset)
        in_target = self.split == 'test'
        tables = self.read_part_tables([
            (part, name) for part, names in self.parts.items()
            for name in names if (location_of(name) == self.target) ==
            in_target])
        return leave_one_out_tables(tables, self.target, self.split,
                                    self.val_fraction)

    def read_part_tables(self, names: Sequence[Tuple[str, str]]
                         ) -> DomainTables:
        r"""The :obj:`(location, tracks)` tables of :obj:`(part, scene)`
        pairs, leaving out scenes outside :obj:`subset`."""
        return self.located_tables(self.raw_dir, self.unit, [
            (part, name) for part, name in names
            if self.subset is None or name in self.subset])

    @classmethod
    def split_tables(cls, root: str, split: str, unit: str = 'px',
                     val_fraction: float = 0.2,
                     subset: Optional[Sequence[str]] = None
                     ) -> DomainTables:
        r"""The :obj:`(location, tracks)` tables of :obj:`split` of the
        standard protocol (:obj:`target=None`: TrajNet for :class:`SDD`,
        by video for :class:`SDDAllAgents`), leaving out scenes outside
        :obj:`subset`; nothing is processed or cached."""
        if unit not in cls.units:
            raise ValueError(f'unit must be one of {cls.units} (got '
                             f'{unit!r})')
        part, by_time = cls.part_of_split[split]
        tables = cls.located_tables(osp.expanduser(root), unit, [
            (part, name) for name in cls.parts[part]
            if subset is None or name in subset])
        if by_time:
            return split_by_time(tables, split, val_fraction)
        return tables

    @classmethod
    def domain_tables(cls, root: str, unit: str = 'px') -> DomainTables:
        r"""Every scene or video of every part of :obj:`parts` (TrajNet train
        and test; the raw videos) in :obj:`unit`, tagged by location."""
        if unit not in cls.units:
            raise ValueError(f'unit must be one of {cls.units} (got '
                             f'{unit!r})')
        return cls.located_tables(osp.expanduser(root), unit, [
            (part, name) for part, names in cls.parts.items()
            for name in names])

    @classmethod
    def located_tables(cls, root: str, unit: str,
                       names: Sequence[Tuple[str, str]]) -> DomainTables:
        r"""The :obj:`(location, tracks)` tables of :obj:`(part, scene)`
        pairs (see :meth:`read_scenes`)."""
        return [(location_of(name), tracks) for (_, name), tracks in
                zip(names, cls.read_scenes(root, unit, names))]

    @classmethod
    def read_scenes(cls, root: str, unit: str,
                    names: Sequence[Tuple[str, str]]) -> List[Tracks]:
        r"""The tables, in :obj:`unit`, of :obj:`(part, scene)` pairs under
        :obj:`root`."""
        raise NotImplementedError


class SDD(_SDDBase):
    r"""The TrajNet pedestrian split of the Stanford Drone Dataset, 8 + 12
    steps at 2.5 fps, as scene graphs (see :mod:`metatra_pyg.data.scene`).

    TrajNet has 30 train and 17 test scenes (:obj:`TRAJNET_SCENES`); every
    track is 20 rows long. Windows are cut per scene with the Social-GAN rule
    (:func:`~metatra_pyg.data.sliding_windows`); the domain of a scene is its
    location. Node type :obj:`"pedestrian"`; relations
    :func:`~metatra_pyg.datasets.track_files.default_relations` (neighbours
    within 3 m, groups), with radii converted at 25 px/m for pixels.

    Protocols:

    * :obj:`target=None` (TrajNet): :obj:`"test"` is the TrajNet test
      split; :obj:`"train"` / :obj:`"val"` are the TrajNet train scenes, each
      cut in time: its first 80% of distinct frames for training, the last
      20% for validation
      (:func:`~metatra_pyg.datasets.splits.hold_out_by_time`),
    * :obj:`target="coupa"` etc. (leave one location out,
      :meth:`leave_one_domain_out`): all 47 scenes pooled; :obj:`"test"` is
      every window of the target location, :obj:`"train"` / :obj:`"val"` the
      other locations' scenes cut in time as above.

    .. statistics:

    **Statistics** (default options;
    edges at the last observed frame; written by
    ``python -m benchmarks.dataset_tables``):

    .. list-table::
        :header-rows: 1

        * - protocol
          - fold
          - split
          - #windows
          - #pedestrian
          - #neighbor edges
          - #group edges
        * - trajnet
          - -
          - train
          - 4,280
          - 6,882
          - 1,964
          - 1,556
        * - trajnet
          - -
          - val
          - 970
          - 1,375
          - 200
          - 168
        * - trajnet
          - -
          - test
          - 1,999
          - 2,829
          - 766
          - 622

    .. end statistics

    Args:
        root (str, optional): Folder with
            :obj:`trajnet_m/{train,test}/<scene>.txt`, :obj:`H_SDD.txt` and
            :obj:`sdd_trajnet_pixels.csv.gz` (filled by :meth:`download`);
            e.g. :obj:`$METATRA_DATA/sdd`.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        unit (str): :obj:`"px"` (read from the pixel table) or :obj:`"m"`
            (from the TrajNet files).
        val_fraction (float): Share of each scene's frames held out for
            validation.
        recordings (Sequence[str], optional): Only these scene ids (e.g. for
            quick runs); all by default.
        **options: The shared options of
            :class:`~metatra_pyg.datasets.TrajectoryDataset`: here
            :obj:`target` is the unseen location of the leave-one-out
            protocol, :obj:`obs_len + pred_len <= 20`, the radii of
            :obj:`relations` are in :obj:`unit` and :obj:`min_agents`
            defaults to 1 (as PECNet and Y-net count single pedestrians).
    """
    parts = TRAJNET_SCENES
    FOLDS = LOCATIONS
    part_of_split = {'train': ('train', True), 'val': ('train', True),
                     'test': ('test', False)}
    standard_protocol = 'trajnet'
    node_types = ('pedestrian', )

    @property
    def raw_file_names(self) -> List[str]:
        return [f'trajnet_m/{split}/{scene}.txt'
                for split, scenes in TRAJNET_SCENES.items()
                for scene in scenes] + [HOMOGRAPHY_FILE, TRAJNET_PIXELS]

    def download(self) -> None:
        r"""Fetches the TrajNet files and :obj:`H_SDD.txt` from SocialVAE and
        derives the pixel table (:func:`write_trajnet_pixels`)."""
        trajnet_dir = osp.join(self.raw_dir, 'trajnet_m')
        for split, scenes in TRAJNET_SCENES.items():
            for scene in scenes:
                download_url(f'{SOCIALVAE_URL}/{split}/{scene}.txt',
                             osp.join(trajnet_dir, split))
        download_url(f'{SOCIALVAE_URL}/{HOMOGRAPHY_FILE}', self.raw_dir)
        write_trajnet_pixels(trajnet_dir,
                             osp.join(self.raw_dir, HOMOGRAPHY_FILE),
                             osp.join(self.raw_dir, TRAJNET_PIXELS))

    @classmethod
    def read_scenes(cls, root: str, unit: str,
                    names: Sequence[Tuple[str, str]]) -> List[Tracks]:
        if unit == 'px':
            pixels = read_trajnet_pixels(osp.join(root, TRAJNET_PIXELS))
            return [pixels[name] for name in names]
        return [read_trajnet_meters(osp.join(root, 'trajnet_m', part,
                                             f'{scene}.txt'))
                for part, scene in names]


class SDDAllAgents(_SDDBase):
    r"""All agent classes of the raw SDD annotations (the 23 staged videos
    of :obj:`RAW_VIDEO_SPLITS`, 6 locations: deathCircle, gates, hyang,
    little, nexus, quad), 8 + 12 steps at 2.5 fps, as scene graphs.

    Each video is read with :func:`read_raw_annotations` (every 12th frame
    aligned to frame 0, box centres, :obj:`lost` rows dropped, tracks cut at
    gaps). Node types :obj:`"pedestrian"` (Pedestrian), :obj:`"cyclist"`
    (Biker, Skater) and :obj:`"vehicle"` (Cart, Car, Bus); relations
    :func:`~metatra_pyg.datasets.track_files.default_relations`: neighbours
    between every pair of types (9 edge types) and groups within each type
    (3 edge types). Windows are cut per video with the Social-GAN rule.

    Protocols: :obj:`target=None` splits by video (:obj:`RAW_VIDEO_SPLITS`);
    :obj:`target="gates"` etc. (:meth:`leave_one_domain_out`): the target
    location's videos are the test split, the other videos, each cut in time
    (first 80% / last 20% of its frames), the train and val splits.

    Args:
        root (str, optional): Folder with
            :obj:`raw_annotations_partial/<location>/video<k>/annotations.txt.gz`
            and :obj:`raw_annotations_partial/estimated_scales.yaml` (filled by
            :meth:`download`); e.g. :obj:`$METATRA_DATA/sdd`.
        unit (str): :obj:`"px"`, or :obj:`"m"` with each video's scale from
            :obj:`estimated_scales.yaml`.
        recordings (Sequence[str], optional): Only these videos
            (:obj:`"location/videoK"`); all 23 by default.
        Other arguments: See :class:`SDD`.
    """
    parts = RAW_VIDEO_SPLITS
    FOLDS = tuple(sorted({location_of(video) for videos in
                          RAW_VIDEO_SPLITS.values() for video in videos}))
    part_of_split = {split: (split, False) for split in RAW_VIDEO_SPLITS}
    standard_protocol = 'videos'
    node_types = AGENT_NODE_TYPES
    group_pairs = tuple((t, t) for t in AGENT_NODE_TYPES)

    @property
    def raw_file_names(self) -> List[str]:
        return [f'{RAW_DIR}/{video}/annotations.txt.gz'
                for videos in RAW_VIDEO_SPLITS.values()
                for video in videos] + [f'{RAW_DIR}/{SCALES_FILE}']

    def download(self) -> None:
        r"""Fetches the 23 annotation files and the scales from OpenTraj and
        gzips the annotations as :func:`gzip_like_gnu` (byte-identical to
        the checksummed files)."""
        folder = osp.join(self.raw_dir, RAW_DIR)
        for videos in RAW_VIDEO_SPLITS.values():
            for video in videos:
                text = download_url(f'{OPENTRAJ_URL}/{video}/annotations.txt',
                                    osp.join(folder, video))
                with open(text, 'rb') as f:
                    data = f.read()
                with open(f'{text}.gz', 'wb') as f:
                    f.write(gzip_like_gnu(data))
                os.remove(text)
        download_url(f'{OPENTRAJ_URL}/{SCALES_FILE}', folder)

    @classmethod
    def read_scenes(cls, root: str, unit: str,
                    names: Sequence[Tuple[str, str]]) -> List[Tracks]:
        scales_path = osp.join(root, RAW_DIR, SCALES_FILE)
        scales = read_estimated_scales(scales_path) if unit == 'm' else {}
        for _, video in names:
            if unit == 'm' and video not in scales:
                raise TrackFormatError(f'no scale for {video}', scales_path)
        return [read_raw_annotations(
            osp.join(root, RAW_DIR, video, 'annotations.txt.gz'),
            scales.get(video)) for _, video in names]
