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
"""
import os.path as osp
import re
from dataclasses import replace
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np
from torch_geometric.data import download_url

from metatra_pyg.data import (GroupRelation, NeighborRelation, SceneSchema,
                              TrackFormatError, Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset, verify_checksums
from metatra_pyg.datasets.tables import (DomainTables, integer_ids,
                                         parse_table, read_lines)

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

#: sha256 of every raw file, relative to :obj:`raw/`.
SHA256: Dict[str, str] = {
    'all_data/biwi_eth.txt':
    'cf8d3fd342a15f409ebc2a1fc76b91a0f06390bd21f1e11410f3859331ab082b',
    'all_data/biwi_hotel.txt':
    '9caa771bb9153d6b809dd0916b6f86761b641e6bbb15e766c1de3133fbbb7fcf',
    'all_data/crowds_zara01.txt':
    '1147a1962a09abfb86f28c6cddcac862e095a0cf129b3016385b69eacdd09d85',
    'all_data/crowds_zara02.txt':
    '8a649d0f8c9ae75c87c4d23a85f892786b0aa30266e996c7be03e69dafff22ff',
    'all_data/crowds_zara03.txt':
    '16b3e899932c4baacd07f45013d5b921f90bc5a29eb2b0fe42f4d7c904ac3108',
    'all_data/students001.txt':
    'a6d87f278d94136fe39b8be91555487a29ac77259ae403b9dba2d5c18caf7b5b',
    'all_data/students003.txt':
    'e25798b660634330aa89f8bb259425de720e84d0873902726c1d1f4ccff21d6c',
    'all_data/uni_examples.txt':
    '61f432c0ab3070ed0ef150fbeabcd7baf839cab5495a46e6105bd747f0a092a7',
    'train/biwi_eth_train.txt':
    '7905d1337f8466c3ebcd80e8264158209370e939774a371d215491256128407e',
    'train/biwi_hotel_train.txt':
    'f3f485043273e3d972efd73770df0021ec7d3d5135f60d2e2ca5809f68d6f104',
    'train/crowds_zara01_train.txt':
    '5b2ff1a334f4b3e8595e0ee898874b1795561db7bde97e90cbc4a1382c8c3d56',
    'train/crowds_zara02_train.txt':
    '9fd606341135d7d211c3af259c9eb2c25e4c7035efc43d3007ceeef6f954b247',
    'train/crowds_zara03_train.txt':
    'd38a0a6cd1e24adadbb3b15cac97b747e5c6ace2c59d457d805f38a4d91d5a03',
    'train/students001_train.txt':
    'f41a0a63301e1c15104205c4a1540db477ddc3330ee2801a976d7b9fc238a63e',
    'train/students003_train.txt':
    '85fe6324e9a0b94acb21617eb0331f543fe5ebf0caee1e253794bca554f35daf',
    'train/uni_examples_train.txt':
    '06866bea5c2f589094473371e9fb6b653c7af95e5f748434bc1024544c5e1c7a',
    'val/biwi_eth_val.txt':
    'ed19f8ee52e024788658d70060c1452b991aa506b78ea649c74f79e075ad20b9',
    'val/biwi_hotel_val.txt':
    '5c6026c5c6feb81295187e2e063d86197344428811ac2ae98a45bdfb5dfa79ed',
    'val/crowds_zara01_val.txt':
    'd5212e4e3289aa44365e5ce34a476ef2a4208c89bd6a29204ece097c7f33c157',
    'val/crowds_zara02_val.txt':
    '361949e5655814680e1185bdd23344932f7b6ccc0d7120c34b523495d0fc69f8',
    'val/crowds_zara03_val.txt':
    '60d464e21fd3851fab146ec3b35d0db4155b3c057f4b46050336eac59314f0f5',
    'val/students001_val.txt':
    'dc8f3147820e80642903041b017292eb03ea5df81ffd2974b47a725d8ffeb394',
    'val/students003_val.txt':
    'b7aa6dcedba0e9036272dc363e2a25e6bb80d7485d75dcb3fff918ce01b10e24',
    'val/uni_examples_val.txt':
    '436dfa865ffab37957e928e227a1b6cc836ab0e6b7652abbf5d06cdf5638dee4',
}

#: Where :meth:`ETHUCY.download` fetches the raw files from (the
#: Trajectron++ repository, which holds the Social-GAN files unchanged).
RAW_URL = ('https://raw.githubusercontent.com/StanfordASL/'
           'Trajectron-plus-plus/1031c7bd1a444273af378c1ec1dcca907ba59830/'
           'experiments/pedestrians/raw/raw')

_SCENE_FILE = re.compile(r'^(?P<scene>.+?)(_train|_val)?\.txt$')


def read_social_gan_txt(path: str, dt: float = 0.4) -> Tracks:
    r"""Reads a Social-GAN trajectory file.

    Each non-blank line is one row :obj:`frame ped_id x y`, separated by tabs
    or spaces; :obj:`frame` and :obj:`ped_id` may be printed as integers or
    floats (:obj:`780`, :obj:`1.0`), :obj:`x` and :obj:`y` are in meters.

    Args:
        path (str): The text file.
        dt (float): Seconds between consecutive annotated frames (0.4 s,
            i.e. every 10th video frame at 25 fps, for ETH-UCY).

    Returns:
        Tracks: The validated table, with :obj:`R` rows (:obj:`xy` of shape
        :obj:`[R, 2]`), :obj:`unit="m"`, :obj:`source=path` and the 1-based
        line of every row.

    Raises:
        TrackFormatError: Naming :obj:`path` and, where it applies, the line:
            the file is missing or holds no rows, a line does not have four
            fields, a field is not a number, a :obj:`ped_id` is not a whole
            number, a value is NaN or infinite, or a (frame, ped_id) pair
            occurs twice.
    """
    cols, line = parse_table(read_lines(path), path,
                             ('frame', 'ped_id', 'x', 'y'))
    if len(line) == 0:
        raise TrackFormatError('no rows', path)
    agent = integer_ids(cols['ped_id'], 'ped_id', path, line)
    xy = np.stack([cols['x'], cols['y']], axis=1)
    return Tracks(cols['frame'], agent, xy, dt, 'm', path,
                  line=line).validate()


def _check_choice(name: str, value: str, choices: Tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f'{name} must be one of {choices} (got {value!r})')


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
        fold (str): One of :obj:`FOLDS`.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.

    Returns:
        List[str]: For :obj:`"test"` the whole files of the held-out scenes,
        otherwise the :obj:`_train` or :obj:`_val` files of all other scenes,
        sorted by scene.
    """
    _check_choice('fold', fold, FOLDS)
    _check_choice('split', split, TrajectoryDataset.splits)
    held_out = [s for s, d in SCENE_DOMAIN.items() if d == fold]
    if split == 'test':
        return [f'all_data/{s}.txt' for s in held_out]
    return [f'{split}/{s}_{split}.txt' for s in SCENE_DOMAIN
            if s not in held_out]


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
    graph's :obj:`origin` of shape :obj:`[1, 2]`) and two relations:
    :obj:`("pedestrian", "neighbor", "pedestrian")` (within
    :obj:`neighbor_radius` at a frame) and
    :obj:`("pedestrian", "group", "pedestrian")` (walking together, see
    :class:`~metatra_pyg.data.GroupRelation`). The graph attribute
    :obj:`domain` is the file's domain (the fold it is the test set of, or
    :obj:`"zara3"` / :obj:`"uni_examples"`; see
    :mod:`metatra_pyg.datasets.eth_ucy`) and :obj:`source` the file's name.

    Args:
        root (str): Folder holding :obj:`raw/{all_data,train,val}/*.txt`;
            missing files are downloaded.
        fold (str): The held-out domain, one of :obj:`FOLDS`.
        split (str): :obj:`"train"`, :obj:`"val"` (the other scenes' early
            and late frames) or :obj:`"test"` (the held-out scenes' files).
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        min_agents (int): Fewest pedestrians of a kept window.
        neighbor_radius (float): Meters within which pedestrians are
            neighbors.
        group_radius (float): Largest mean distance (m) of two pedestrians
            walking together.
        group_velocity_tolerance (float): Largest difference (m/s) of their
            mean velocities.
        processed_dir, transform, pre_transform, pre_filter, force_reload:
            See :class:`~metatra_pyg.datasets.TrajectoryDataset`.
        even_spacing (bool): Drop the windows that span a time gap (frames
            more than 10 apart where nobody is present); :obj:`False` (the
            default) keeps them, exactly as Social-GAN does.
    """
    FOLDS = FOLDS

    def __init__(self, root: str, fold: str, split: str, obs_len: int = 8,
                 pred_len: int = 12, min_agents: int = 2,
                 neighbor_radius: float = 3.0, group_radius: float = 2.0,
                 group_velocity_tolerance: float = 0.5,
                 processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False,
                 even_spacing: bool = False) -> None:
        _check_choice('fold', fold, FOLDS)
        self.fold = fold
        self._schema = SceneSchema(
            node_types=('pedestrian', ),
            relations=(NeighborRelation(neighbor_radius, name='neighbor'),
                       GroupRelation(group_radius, group_velocity_tolerance,
                                     name='group')))
        super().__init__(root, split, obs_len, pred_len, min_agents,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload, even_spacing)

    @classmethod
    def domain_tables(cls, root: str) -> DomainTables:
        r"""The 8 whole recordings (:obj:`raw/all_data/*.txt`, checksums
        verified) with their domains: :obj:`"univ"` has two tables."""
        raw_dir = osp.join(osp.expanduser(root), 'raw')
        names = [f'all_data/{scene}.txt' for scene in SCENE_DOMAIN]
        verify_checksums(raw_dir, {name: SHA256[name] for name in names})
        return read_scene_files(raw_dir, names)

    @classmethod
    def leave_one_domain_out(cls, target: str, root: str, **kwargs: Any
                             ) -> Tuple['ETHUCY', 'ETHUCY', 'ETHUCY']:
        r"""The :obj:`(source_train, source_val, target_test)` datasets of
        the fold that holds out :obj:`target`; :obj:`kwargs` go to every
        one of them."""
        return tuple(cls(root, target, split, **kwargs)
                     for split in ('train', 'val', 'test'))

    @classmethod
    def test_split(cls, target: str, root: str, **kwargs: Any) -> 'ETHUCY':
        r"""The :obj:`target_test` dataset of :meth:`leave_one_domain_out`
        alone, without building or caching the source splits."""
        return cls(root, target, 'test', **kwargs)

    @property
    def schema(self) -> SceneSchema:
        return self._schema

    @property
    def checksums(self) -> Dict[str, str]:
        return {name: SHA256[name] for name in self.raw_file_names}

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'fold': self.fold}

    @property
    def raw_file_names(self) -> List[str]:
        return fold_files(self.fold, self.split)

    def download(self) -> None:
        for name in self.raw_file_names:
            download_url(f'{RAW_URL}/{name}',
                         osp.join(self.raw_dir, osp.dirname(name)))

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        return read_scene_files(self.raw_dir, self.raw_file_names)
