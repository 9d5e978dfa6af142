r"""ETH-UCY in the Social-GAN layout, with its leave-one-scene-out folds.

The data are the 24 Social-GAN text files of the eight ETH (BIWI) and UCY
scenes: for each scene the whole recording (:obj:`raw/all_data/`), its earlier
frames (:obj:`raw/train/<scene>_train.txt`) and its later frames
(:obj:`raw/val/<scene>_val.txt`). A fold holds one or two scenes out: its test
split is the held-out scenes' whole files, its train and val splits are the
:obj:`_train` and :obj:`_val` files of all other scenes.

Domains follow the folds: a file's domain is the fold it is the test set of
(:obj:`biwi_eth` is :obj:`"eth"`, :obj:`biwi_hotel` is :obj:`"hotel"`,
:obj:`students001` and :obj:`students003` are :obj:`"univ"`,
:obj:`crowds_zara01` is :obj:`"zara1"`, :obj:`crowds_zara02` is
:obj:`"zara2"`). The two scenes that are never held out keep their own names,
:obj:`"zara3"` (:obj:`crowds_zara03`) and :obj:`"uni_examples"`; they are
filmed at the same places as zara and univ, and the standard protocol trains
on them in every fold.

**All scenes** (protocol :data:`ALL_SCENES`, :obj:`target=None`): no scene is
held out; the train split is the :obj:`_train` files of all eight scenes and
both the val and the test split are their :obj:`_val` files. It trains the
model to use on one's own pedestrian data; its test figures are in-domain and
measured on the windows that selected the model, so they are no benchmark.

**The eth scale of MID's files.** MID's ``process_data.py`` (Gu et al., CVPR
2022; repository Gutianpei/MID) multiplies the positions of the eth fold's
test scene by 0.6 before it writes its processed files, and MID's evaluation
divides its eth errors by 0.6 afterwards, so MID reports meters, measured on
a scene that was shrunk on input (its walkers look 0.6 times as fast).
:obj:`eth_test_scale` reproduces the input half of the convention
(``ETHUCY(root, 'test', target='eth', eth_test_scale=0.6)``): the eth test
scene's positions are multiplied by it when the file is read, so the model
sees the scaled scene, the relations are computed on it and the errors come
out in the scaled unit (the scenes' :obj:`unit` is :obj:`"0.6 m"`); divide
them by 0.6 to get MID's figures. Every other split
and fold ignores it (``leave_one_domain_out(fold, root, eth_test_scale=0.6)``
is MID's convention on every fold). The library's own figures use 1
(meters).
"""
import math
import os.path as osp
import re
from dataclasses import replace
from typing import Any, Dict, List, Optional, Sequence, Tuple

from torch_geometric.data import download_url

from metatra_pyg.data import (GroupRelation, NeighborRelation, RelationRule,
                              SceneSchema)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.splits import (SPLITS, DomainTables,
                                         protocol_domains)
from metatra_pyg.io.integrity import load_checksums, verify_checksums
from metatra_pyg.io.social_gan import read_social_gan_txt

#: The domain of each scene (see the module docstring).
SCENE_DOMAIN: Dict[str, str] = {
    'biwi_eth': 'eth',
    'biwi_hotel': 'hotel',
    'crowds_zara01': 'zara1',
    'crowds_zara02': 'zara2',
    'crowds_zara03': 'zara3',
    'students001': 'univ',
    'students003': 'univ',
    'uni_examples': 'uni_examples',
}

#: The leave-one-scene-out folds, named by their held-out domain.
FOLDS: Tuple[str, ...] = ('eth', 'hotel', 'univ', 'zara1', 'zara2')

#: The protocol without a held-out scene (:obj:`target=None`, see the
#: module docstring).
ALL_SCENES = 'all'

#: sha256 of every raw file, relative to :obj:`raw/`.
SHA256: Dict[str, str] = load_checksums('eth_ucy')

#: The relations of every scene: neighbours within 3 m at a frame, and
#: pedestrians walking together (mean distance at most 2 m, mean velocities
#: at most 0.5 m/s apart).
RELATIONS: Tuple[RelationRule, ...] = (
    NeighborRelation(3.0, name='neighbor'),
    GroupRelation(2.0, 0.5, name='group'))

#: Where :meth:`ETHUCY.download` fetches the raw files from (the
#: Trajectron++ repository, which holds the Social-GAN files unchanged).
RAW_URL = ('https://raw.githubusercontent.com/StanfordASL/'
           'Trajectron-plus-plus/1031c7bd1a444273af378c1ec1dcca907ba59830/'
           'experiments/pedestrians/raw/raw')

_SCENE_FILE = re.compile(r'^(?P<scene>.+?)(_train|_val)?\.txt$')


def scene_of(file_name: str) -> str:
    r"""The scene of a raw file name, e.g. :obj:`"biwi_eth"` for
    :obj:`"train/biwi_eth_train.txt"`."""
    match = _SCENE_FILE.match(osp.basename(file_name))
    if match is None or match['scene'] not in SCENE_DOMAIN:
        raise ValueError(f'{file_name!r} is not an ETH-UCY file')
    return match['scene']


def fold_files(fold: str, split: str) -> List[str]:
    r"""The raw files of a fold's split, relative to :obj:`raw/`.

    Args:
        fold (str, optional): One of :obj:`FOLDS`, or :obj:`None` for the
            :data:`ALL_SCENES` protocol.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.

    Returns:
        List[str]: For :obj:`"test"` the whole files of the held-out scenes,
        otherwise the :obj:`_train` or :obj:`_val` files of all other scenes,
        sorted by scene; without a fold the :obj:`_train` files of every
        scene for :obj:`"train"` and their :obj:`_val` files otherwise.
    """
    _check_choice('split', split, SPLITS)
    if fold is None:
        part = 'train' if split == 'train' else 'val'
        return [f'{part}/{s}_{part}.txt' for s in SCENE_DOMAIN]
    _check_choice('fold', fold, FOLDS)
    domains = protocol_domains(list(dict.fromkeys(SCENE_DOMAIN.values())),
                               fold, split)
    scenes = [s for s, d in SCENE_DOMAIN.items() if d in domains]
    if split == 'test':
        return [f'all_data/{s}.txt' for s in scenes]
    return [f'{split}/{s}_{split}.txt' for s in scenes]


def _check_choice(name: str, value: str, choices: Sequence[str]) -> None:
    if value not in choices:
        raise ValueError(f'{name} must be one of {tuple(choices)} (got '
                         f'{value!r})')


def read_scene_files(raw_dir: str, names: List[str]) -> DomainTables:
    r"""The :obj:`(domain, tracks)` table of each raw file :obj:`names`
    (relative to :obj:`raw_dir`); a table's :obj:`source` is the file's
    base name."""
    return [(SCENE_DOMAIN[scene_of(name)],
             replace(read_social_gan_txt(osp.join(raw_dir, name)),
                     source=osp.basename(name))) for name in names]


class ETHUCY(TrajectoryDataset):
    r"""The ETH-UCY pedestrian datasets (Social-GAN version) as scene
    graphs, one leave-one-scene-out fold and split at a time.

    Each scene graph is one window of :obj:`obs_len + pred_len` consecutive
    annotated frames (0.4 s apart) of one file, with every pedestrian present
    at all of them (windows with fewer than :obj:`min_agents` pedestrians are
    dropped), exactly as Social-GAN's loader windows the files. It has the
    node type :obj:`"pedestrian"` (:obj:`x` of shape :obj:`[N, obs_len, 4]`,
    :obj:`y` of shape :obj:`[N, pred_len, 2]`, in meters relative to the
    graph's :obj:`origin` of shape :obj:`[1, 2]`) and, by default, the two
    relations of :data:`RELATIONS`:
    :obj:`("pedestrian", "neighbor", "pedestrian")` and
    :obj:`("pedestrian", "group", "pedestrian")` (see
    :class:`~metatra_pyg.data.GroupRelation`). The graph attribute
    :obj:`domain` is the file's domain (the fold it is the test set of, or
    :obj:`"zara3"` / :obj:`"uni_examples"`; see
    :mod:`metatra_pyg.datasets.eth_ucy`) and :obj:`source` the file's name.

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
        * - loo
          - eth
          - train
          - 2,785
          - 29,809
          - 171,434
          - 109,094
        * - loo
          - eth
          - val
          - 660
          - 5,349
          - 21,958
          - 14,096
        * - loo
          - eth
          - test
          - 70
          - 181
          - 194
          - 172
        * - loo
          - hotel
          - train
          - 2,594
          - 29,152
          - 170,612
          - 108,592
        * - loo
          - hotel
          - val
          - 621
          - 5,136
          - 21,728
          - 14,036
        * - loo
          - hotel
          - test
          - 301
          - 1,053
          - 1,248
          - 734
        * - loo
          - univ
          - train
          - 2,076
          - 9,231
          - 24,794
          - 12,916
        * - loo
          - univ
          - val
          - 530
          - 2,708
          - 7,198
          - 4,426
        * - loo
          - univ
          - test
          - 947
          - 24,334
          - 167,548
          - 108,564
        * - loo
          - zara1
          - train
          - 2,322
          - 28,010
          - 167,590
          - 106,682
        * - loo
          - zara1
          - val
          - 605
          - 5,118
          - 21,404
          - 13,606
        * - loo
          - zara1
          - test
          - 602
          - 2,253
          - 4,690
          - 3,172
        * - loo
          - zara2
          - train
          - 2,112
          - 25,507
          - 155,786
          - 101,718
        * - loo
          - zara2
          - val
          - 501
          - 4,173
          - 17,720
          - 11,458
        * - loo
          - zara2
          - test
          - 921
          - 5,833
          - 20,736
          - 10,518
        * - all
          - -
          - train
          - 2,825
          - 29,910
          - 171,516
          - 109,168
        * - all
          - -
          - val
          - 690
          - 5,429
          - 22,070
          - 14,194
        * - all
          - -
          - test
          - 690
          - 5,429
          - 22,070
          - 14,194

    .. end statistics

    Args:
        root (str, optional): Folder holding
            :obj:`raw/{all_data,train,val}/*.txt`; missing files are
            downloaded. (default: :obj:`$METATRA_DATA/eth_ucy`, see
            :meth:`default_root`)
        split (str): :obj:`"train"`, :obj:`"val"` (the other scenes' early
            and late frames) or :obj:`"test"` (the held-out scenes' files).
        eth_test_scale (float): Factor on the positions of the eth fold's
            test split (other folds and splits ignore it); 0.6 is MID's
            convention (see the module docstring). (default: :obj:`1.0`)
        **options: The shared options of
            :class:`~metatra_pyg.datasets.TrajectoryDataset`: here
            :obj:`target` is one of :obj:`FOLDS`, or :obj:`None` for the
            :data:`ALL_SCENES` protocol (every scene's :obj:`_train` files
            to train, their :obj:`_val` files to validate and test; see the
            module docstring); the radii of :obj:`relations` are in meters
            (:data:`RELATIONS` if :obj:`None`); :obj:`min_agents` counts
            pedestrians; :obj:`even_spacing=True` drops the windows that
            span a time gap (frames more than 10 apart where nobody is
            present), :obj:`False` keeps them, exactly as Social-GAN does.
    """
    FOLDS = FOLDS
    node_types = ('pedestrian', )
    standard_protocol = ALL_SCENES
    data_folder = 'eth_ucy'
    default_relation_rules = RELATIONS

    def __init__(self, root: Optional[str] = None, split: str = 'train', *,
                 eth_test_scale: float = 1.0, **options: Any) -> None:
        options = self.resolve_options(options)
        target = options['target']
        if target is not None:
            _check_choice('target', target, FOLDS)
        if (isinstance(eth_test_scale, bool)
                or not isinstance(eth_test_scale, (int, float))
                or not (eth_test_scale > 0
                        and math.isfinite(eth_test_scale))):
            raise ValueError(f'eth_test_scale must be a positive number '
                             f'(got {eth_test_scale!r})')
        #: The factor on the positions of this split's files.
        self.position_scale = (float(eth_test_scale)
                               if (split, target) == ('test', 'eth') else 1.0)
        super().__init__(root, split, **options)

    @classmethod
    def domain_tables(cls, root: str) -> DomainTables:
        r"""The 8 whole recordings (:obj:`raw/all_data/*.txt`, checksums
        verified) with their domains: :obj:`"univ"` has two tables."""
        raw_dir = osp.join(osp.expanduser(root), 'raw')
        names = [f'all_data/{scene}.txt' for scene in SCENE_DOMAIN]
        verify_checksums(raw_dir, {name: SHA256[name] for name in names})
        return read_scene_files(raw_dir, names)

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(self.node_types, self.relations)

    @property
    def checksums(self) -> Dict[str, str]:
        return {name: SHA256[name] for name in self.raw_file_names}

    def processing_options(self) -> Dict[str, Any]:
        options = {**super().processing_options(), 'target': self.target}
        if self.position_scale != 1.0:
            options['eth_test_scale'] = self.position_scale
        return options

    @property
    def raw_file_names(self) -> List[str]:
        return fold_files(self.target, self.split)

    def download(self) -> None:
        for name in self.raw_file_names:
            download_url(f'{RAW_URL}/{name}',
                         osp.join(self.raw_dir, osp.dirname(name)))

    def read_tracks(self) -> DomainTables:
        tables = read_scene_files(self.raw_dir, self.raw_file_names)
        if self.position_scale == 1.0:
            return tables
        # The unit says so: figures of the scaled scene are in its unit.
        scale = self.position_scale
        return [(domain, replace(tracks, xy=tracks.xy * scale,
                                 unit=f'{scale:g} {tracks.unit}'))
                for domain, tracks in tables]
