"""The base class of every trajectory dataset of the library."""
import fcntl
import hashlib
import os
import os.path as osp
import tempfile
from collections import defaultdict
from typing import Callable, Dict, List, Optional, Tuple

import torch
from torch import Tensor
from torch_geometric.data import HeteroData, InMemoryDataset

from metatra_pyg.data import (SceneBuilder, SceneSchema, TrackFormatError,
                              Tracks, scenes_from_tracks)

#: Bump when the processed scene layout changes, so old caches are rebuilt.
PROCESSED_VERSION = 2


def sha256_of(path: str) -> str:
    r"""The hex sha256 of a file."""
    digest = hashlib.sha256()
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            digest.update(chunk)
    return digest.hexdigest()


def verify_checksums(folder: str, checksums: Dict[str, str]) -> None:
    r"""Raises :class:`TrackFormatError` naming the first file under
    :obj:`folder` that is missing or whose sha256 differs."""
    for name, expected in checksums.items():
        path = osp.join(folder, name)
        if not osp.isfile(path):
            raise TrackFormatError('file is missing', path)
        actual = sha256_of(path)
        if actual != expected:
            raise TrackFormatError(
                f'sha256 mismatch: expected {expected}, got {actual}', path)


def is_writable(folder: str) -> bool:
    r"""Whether :obj:`folder` (or its nearest existing parent) is meant to
    be written to: it has a write permission bit and a file can really be
    created in it. Checks both, since root may write to a folder whose
    write bits are off (e.g. a read-only copy of staged data), and
    :func:`os.access` says yes to root regardless."""
    folder = osp.abspath(folder)
    while not osp.isdir(folder):
        folder = osp.dirname(folder)
    if not os.stat(folder).st_mode & 0o222:
        return False
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def default_cache_dir() -> str:
    r"""Where processed files go when a dataset's root is read-only:
    :obj:`$METATRA_CACHE`, else :obj:`~/.cache/metatra-pyg`."""
    return os.environ.get('METATRA_CACHE',
                          osp.join(osp.expanduser('~'), '.cache',
                                   'metatra-pyg'))


class TrajectoryDataset(InMemoryDataset):
    r"""Windows of a trajectory dataset as scene graphs (see
    :mod:`metatra_pyg.data.scene` for the layout).

    Subclasses define :obj:`raw_file_names`, :obj:`download`,
    :obj:`checksums` (sha256 per raw file, verified before processing),
    :obj:`schema`, :obj:`config` (everything that changes the processed
    scenes), :meth:`read_tracks` and the classmethod :meth:`domain_tables`.

    Args:
        root (str): Dataset folder holding :obj:`raw/` (and, if writable,
            :obj:`processed/`).
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        min_agents (int): Fewest agents of a kept window.
        processed_dir (str, optional): Where to cache processed scenes;
            defaults to :obj:`root/processed`, or to a folder under
            :func:`default_cache_dir` when :obj:`root` is not writable.
        transform, pre_transform, pre_filter, force_reload: As in
            :class:`torch_geometric.data.InMemoryDataset`.
        even_spacing (bool): Drop windows whose frames are not evenly spaced
            (see :func:`~metatra_pyg.data.sliding_windows`); :obj:`False`
            keeps the Social-GAN rule.
    """
    splits = ('train', 'val', 'test')
    #: Folder of the raw files under :obj:`root` (PyG's :obj:`"raw"`), or
    #: :obj:`None` for datasets whose published layout puts them in
    #: :obj:`root` itself.
    raw_folder: Optional[str] = 'raw'

    def __init__(self, root: str, split: str, obs_len: int, pred_len: int,
                 min_agents: int = 2, processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False,
                 even_spacing: bool = False) -> None:
        if split not in self.splits:
            raise ValueError(f'split must be one of {self.splits} '
                             f'(got {split!r})')
        self.split = split
        self.obs_len = obs_len
        self.pred_len = pred_len
        self.min_agents = min_agents
        self.even_spacing = even_spacing
        root = osp.expanduser(root)
        if processed_dir is None and not is_writable(root):
            key = hashlib.sha256(osp.abspath(root).encode()).hexdigest()[:12]
            processed_dir = osp.join(default_cache_dir(),
                                     type(self).__name__.lower(), key)
        self._processed_dir = processed_dir
        super().__init__(root, transform, pre_transform, pre_filter,
                         force_reload=force_reload)
        self.load(self.processed_paths[0], data_cls=HeteroData)

    # -- what subclasses define -------------------------------------------
    @property
    def schema(self) -> SceneSchema:
        raise NotImplementedError

    @property
    def checksums(self) -> Dict[str, str]:
        raise NotImplementedError

    @property
    def config(self) -> str:
        r"""A string naming every option that changes the processed
        scenes; subclasses extend it."""
        # Even spacing is named only when on, so Social-GAN caches keep
        # their keys.
        return (f'v{PROCESSED_VERSION}-{self.split}-{self.obs_len}-'
                f'{self.pred_len}-{self.min_agents}-{self.schema.relations}'
                + ('-even' if self.even_spacing else ''))

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        r"""The :obj:`(domain, tracks)` tables of this split."""
        raise NotImplementedError

    @classmethod
    def domain_tables(cls, root: str, **options) -> List[Tuple[str, Tracks]]:
        r"""Every raw table of the dataset at :obj:`root`, tagged by domain
        and not split (for per-domain statistics, see
        :func:`metatra_pyg.stats.domain_statistics`); nothing is processed
        or cached.

        Args:
            root (str): The dataset root, as for the constructor.
            **options: Reading options of the subclass (e.g. :obj:`unit`,
                :obj:`dt`).

        Returns:
            List[Tuple[str, Tracks]]: :obj:`(domain, tracks)` pairs; several
            tables may share a domain.
        """
        raise NotImplementedError

    # -- shared behaviour --------------------------------------------------
    @property
    def raw_dir(self) -> str:
        if self.raw_folder is None:
            return self.root
        return osp.join(self.root, self.raw_folder)

    @property
    def processed_dir(self) -> str:
        return self._processed_dir or osp.join(self.root, 'processed')

    @property
    def processed_file_names(self) -> List[str]:
        key = hashlib.sha256(self.config.encode()).hexdigest()[:12]
        return [f'{self.split}_{key}.pt']

    @property
    def builder(self) -> SceneBuilder:
        return SceneBuilder(self.schema, self.obs_len, self.pred_len)

    def _process(self) -> None:
        # Several processes (parallel benchmark runs) may open the same
        # dataset at once: one processes, the others wait and then load.
        os.makedirs(self.processed_dir, exist_ok=True)
        with open(osp.join(self.processed_dir, '.lock'), 'w') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            super()._process()

    def process(self) -> None:
        verify_checksums(self.raw_dir, self.checksums)
        builder = self.builder
        data_list = []
        for domain, tracks in self.read_tracks():
            data_list += scenes_from_tracks(tracks, builder, domain,
                                            self.min_agents,
                                            even_spacing=self.even_spacing)
        if self.pre_filter is not None:
            data_list = [d for d in data_list if self.pre_filter(d)]
        if self.pre_transform is not None:
            data_list = [self.pre_transform(d) for d in data_list]
        if not data_list:
            raise TrackFormatError(f'no window of {self.obs_len}+'
                                   f'{self.pred_len} steps with at least '
                                   f'{self.min_agents} agents', self.raw_dir)
        self.save(data_list, self.processed_paths[0])

    @property
    def domain_of_scene(self) -> List[str]:
        r"""The domain of every scene, in dataset order."""
        domains = self._data.domain
        domains = [domains] if isinstance(domains, str) else list(domains)
        return [domains[i] for i in self.indices()]

    @property
    def domains(self) -> List[str]:
        r"""The sorted distinct domains of the scenes."""
        return sorted(set(self.domain_of_scene))

    def domain_indices(self) -> Dict[str, Tensor]:
        r"""Scene indices per domain, for drawing per-domain tasks."""
        out: Dict[str, List[int]] = defaultdict(list)
        for i, d in enumerate(self.domain_of_scene):
            out[d].append(i)
        return {d: torch.tensor(v) for d, v in sorted(out.items())}

    def num_agents(self) -> int:
        r"""Total number of agents over all scenes and node types."""
        types = self.schema.node_types
        if self._indices is None:
            return sum(int(self._data[nt].x.size(0)) for nt in types)
        return sum(int(self[i][nt].x.size(0)) for i in range(len(self))
                   for nt in types)

    def __repr__(self) -> str:
        return (f'{type(self).__name__}({len(self)}, split={self.split!r}, '
                f'domains={self.domains})')
