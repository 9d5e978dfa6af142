r"""The base class of every trajectory dataset of the library.

Processed scenes are cached in one file per dataset and split (see
:meth:`TrajectoryDataset.save` and :mod:`metatra_pyg.datasets.cache`). Unlike
PyG's :class:`~torch_geometric.data.InMemoryDataset`, a cache is only ever read
with :obj:`torch.load(weights_only=True)`, so a planted file cannot run code,
and it is only reused when it records the options
(:attr:`TrajectoryDataset.config`) and the sha256 of the raw files it was built
from; any other file (stale, truncated, empty, refused) is rebuilt with a
one-line notice on stderr. Caches are written atomically.
"""
import hashlib
import inspect
import os
import os.path as osp
import re
import sys
import urllib.error
from collections import defaultdict
from typing import (Any, Callable, Dict, List, Mapping, Optional, Sequence,
                    Tuple)

import torch
from filelock import FileLock
from torch import Tensor
from torch_geometric.data import HeteroData, InMemoryDataset
from tqdm import tqdm

from metatra_pyg.atomic import remove_temp_files
from metatra_pyg.data import (RelationRule, SceneBuilder, SceneGraph,
                              SceneSchema, TrackFormatError, Tracks,
                              relation_rules, scenes_from_tracks)
from metatra_pyg.datasets.cache import (CACHE_FORMAT, StaleCacheError,
                                        default_cache_dir, default_data_root,
                                        in_staged_data, is_writable,
                                        options_json, read_cache,
                                        read_cache_file, write_cache)
from metatra_pyg.datasets.splits import SPLITS
from metatra_pyg.io.integrity import file_sha256, verify_checksums

#: Bump when the processed scene layout changes, so old caches are rebuilt
#: (3: scene origins in float64).
PROCESSED_VERSION = 3


def _callable_repr(obj: Optional[Callable]) -> str:
    # PyG's key of a pre_transform / pre_filter: its repr without addresses.
    return 'None' if obj is None else re.sub('(<.*?)\\s.*(>)', r'\1\2',
                                             str(obj))


class TrajectoryDataset(InMemoryDataset):
    r"""Windows of a trajectory dataset as scene graphs (see
    :mod:`metatra_pyg.data.scene` for the layout).

    Subclasses define :obj:`raw_file_names`, :obj:`download`,
    :obj:`checksums` (sha256 per raw file, verified before processing),
    :obj:`schema`, :meth:`processing_options` (everything else that changes
    the processed scenes), :meth:`read_tracks` and the classmethod
    :meth:`domain_tables`.

    Every dataset class takes one constructor contract, declared once here:
    :obj:`Cls(root=None, split="train", *, <shared options>, <its own>)`. A
    subclass declares only :obj:`root`, :obj:`split` and its own options and
    passes the shared ones, :obj:`**options`, through :meth:`resolve_options`
    to :obj:`super().__init__(root, split, **options)`; its other defaults
    and the options it fixes are data (:attr:`default_options`,
    :attr:`fixed_options`). :obj:`inspect.signature(Cls)` (:obj:`help`, the
    docs, the command line) shows the whole contract with its defaults.

    The processed file is named after a hash of :attr:`config` and also
    records :attr:`config` and the sha256 of every raw file; it is read with
    :obj:`torch.load(weights_only=True)` only, and rebuilt (with a one-line
    notice on stderr) when it is unreadable, refused or stale.

    Args:
        root (str, optional): Dataset folder holding :obj:`raw/` (and, if
            writable, :obj:`processed/`); by default
            :meth:`default_root`, as for the command line.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        target (str, optional): The unseen domain of the
            leave-one-domain-out protocol (:meth:`leave_one_domain_out`, the
            rules of :mod:`~metatra_pyg.datasets.splits`); :obj:`None`: the
            dataset's standard protocol, where it has one.
        obs_len (int): Observed steps. (default: :obj:`8`)
        pred_len (int): Predicted steps. (default: :obj:`12`)
        relations (Sequence[RelationRule], optional): Relation rules, their
            dicts or :obj:`"merged"` (see
            :func:`~metatra_pyg.data.relation_rules`), in the unit of the
            positions; :attr:`default_relation_rules` if :obj:`None`.
        transform, pre_transform, pre_filter, force_reload: As in
            :class:`torch_geometric.data.InMemoryDataset`; the repr (without
            addresses) of :obj:`pre_transform` and :obj:`pre_filter` is part
            of :attr:`config`, so changing them rebuilds the cache.
        min_agents (int): Fewest agents of a kept window. (default: :obj:`2`)
        even_spacing (bool): Drop windows whose frames are not evenly spaced
            (see :func:`~metatra_pyg.data.sliding_windows`); :obj:`False`
            keeps the Social-GAN rule. (default: :obj:`False`)
        processed_dir (str, optional): Where to cache processed scenes;
            defaults to :obj:`root/processed`, or to a folder under
            :func:`default_cache_dir` when :obj:`root` is not writable.
    """
    splits = SPLITS
    #: Folder of the raw files under :obj:`root` (PyG's :obj:`"raw"`), or
    #: :obj:`None` for datasets whose published layout puts them in
    #: :obj:`root` itself.
    raw_folder: Optional[str] = 'raw'
    #: The dataset's folder under :obj:`$METATRA_DATA` (see
    #: :meth:`default_root`).
    data_folder: str = ''
    #: Whether the dataset writes its own raw files (a simulator): then its
    #: default root is in the cache, never under :obj:`$METATRA_DATA`.
    generated: bool = False
    #: The class's defaults of shared options, e.g. :obj:`{"min_agents": 1}`.
    default_options: Dict[str, Any] = {}
    #: The shared options its protocol fixes (passing one is an error).
    fixed_options: Tuple[str, ...] = ()
    #: The relation rules when :obj:`relations` is :obj:`None`.
    default_relation_rules: Sequence[RelationRule] = ()

    def __init__(self, root: Optional[str] = None, split: str = 'train', *,
                 target: Optional[str] = None, obs_len: int = 8,
                 pred_len: int = 12,
                 relations: Optional[Sequence[RelationRule]] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False, min_agents: int = 2,
                 even_spacing: bool = False,
                 processed_dir: Optional[str] = None) -> None:
        if split not in self.splits:
            raise ValueError(f'split must be one of {self.splits} '
                             f'(got {split!r})')
        self.split = split
        self.target = target
        self.relations = relation_rules(relations,
                                        self.default_relation_rules)
        self.obs_len = obs_len
        self.pred_len = pred_len
        self.min_agents = min_agents
        self.even_spacing = even_spacing
        root = osp.expanduser(self.default_root() if root is None else root)
        if processed_dir is None and (in_staged_data(root)
                                      or not is_writable(root)):
            key = hashlib.sha256(osp.abspath(root).encode()).hexdigest()[:12]
            processed_dir = osp.join(default_cache_dir(),
                                     type(self).__name__.lower(), key)
        self._processed_dir = processed_dir
        self._cache_record: Optional[Dict[str, Any]] = None
        self._progress = False  # show a bar while processing
        super().__init__(root, transform, pre_transform, pre_filter,
                         force_reload=force_reload)
        self.fetch_raw()
        self._use(self.prepare(), SceneGraph)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        # inspect.signature(cls): its own parameters, then the shared ones.
        super().__init_subclass__(**kwargs)
        unknown = (set(cls.default_options) | set(cls.fixed_options)) - set(
            TrajectoryDataset.shared_options())
        if unknown:
            raise TypeError(f'{cls.__name__}: {sorted(unknown)} are not '
                            f'shared options')
        if cls.__init__ is TrajectoryDataset.__init__ and (
                cls.default_options or cls.fixed_options):  # else ignored
            raise TypeError(f'{cls.__name__}: default_options and fixed_'
                            f'options need an __init__ that passes '
                            f'self.resolve_options(options) to super()')
        own = list(inspect.signature(cls.__init__).parameters.values())[1:]
        if own and own[-1].kind is inspect.Parameter.VAR_KEYWORD:
            own = own[:-1] + list(cls.shared_options().values())
        cls.__signature__ = inspect.Signature(own)

    @classmethod
    def shared_options(cls) -> Dict[str, inspect.Parameter]:
        r"""The shared options the class takes (the keyword-only parameters
        of :class:`TrajectoryDataset`, less :attr:`fixed_options`), with
        its defaults (:attr:`default_options`)."""
        params = inspect.signature(TrajectoryDataset.__init__).parameters
        return {name: p.replace(default=cls.default_options.get(name,
                                                                p.default))
                for name, p in params.items()
                if p.kind is p.KEYWORD_ONLY and name not in cls.fixed_options}

    @classmethod
    def resolve_options(cls, options: Mapping[str, Any]) -> Dict[str, Any]:
        r"""Every shared option of a constructor call: as given in
        :obj:`options`, else the class's default (:meth:`shared_options`).

        Raises:
            TypeError: For an unknown option (one line naming it and the
                class, as Python's).
            ValueError: For one of :attr:`fixed_options` (one line).
        """
        shared = cls.shared_options()
        for name in options:
            if name in cls.fixed_options:
                raise ValueError(f'{cls.__name__} takes no {name}: the '
                                 f'dataset fixes it (got '
                                 f'{options[name]!r})')
            if name not in shared:
                raise TypeError(f'{cls.__name__}() got an unexpected '
                                f'keyword argument {name!r}')
        return {name: options.get(name, p.default)
                for name, p in shared.items()}

    @classmethod
    def default_root(cls) -> str:
        r"""The root used when none is given:
        :func:`default_data_root` of :obj:`data_folder`.

        Raises:
            ValueError: If the class names no :obj:`data_folder`.
        """
        if not cls.data_folder:
            raise ValueError(f'{cls.__name__} has no data_folder; give its '
                             f'root')
        if cls.generated:  # never under the staged data
            return osp.join(default_cache_dir(), 'datasets', cls.data_folder)
        return default_data_root(cls.data_folder)

    # -- what subclasses define -------------------------------------------
    @property
    def schema(self) -> SceneSchema:
        raise NotImplementedError

    @property
    def checksums(self) -> Dict[str, str]:
        raise NotImplementedError

    def processing_options(self) -> Dict[str, Any]:
        r"""Every option that changes the processed scenes, as a JSON-able
        dict (see :func:`options_json`); subclasses add theirs to
        :obj:`super().processing_options()`. The raw files are not options:
        their sha256 are recorded and checked separately."""
        return {'dataset': type(self).__name__,
                'version': PROCESSED_VERSION, 'split': self.split,
                'obs_len': self.obs_len, 'pred_len': self.pred_len,
                'min_agents': self.min_agents,
                'even_spacing': self.even_spacing,
                'schema': self.schema.to_dict(),
                'pre_transform': _callable_repr(self.pre_transform),
                'pre_filter': _callable_repr(self.pre_filter)}

    @property
    def config(self) -> str:
        r"""The canonical JSON text of :meth:`processing_options`: it keys
        the processed file name and is recorded in the file."""
        return options_json(self.processing_options())

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        r"""The :obj:`(domain, tracks)` tables of this split."""
        raise NotImplementedError

    @classmethod
    def domain_tables(cls, root: str, **options) -> List[Tuple[str, Tracks]]:
        r"""Every raw table of the dataset at :obj:`root`, tagged by domain
        and not split (for per-domain statistics, see
        :func:`metatra_pyg.analysis.stats.domain_statistics`); nothing is
        processed or cached.

        Args:
            root (str): The dataset root, as for the constructor.
            **options: Reading options of the subclass (e.g. :obj:`unit`,
                :obj:`dt`).

        Returns:
            List[Tuple[str, Tracks]]: :obj:`(domain, tracks)` pairs; several
            tables may share a domain.
        """
        raise NotImplementedError

    # -- the leave-one-domain-out protocol ---------------------------------
    @classmethod
    def leave_one_domain_out(cls, target: Optional[str],
                             root: Optional[str] = None,
                             **kwargs: Any) -> Tuple['TrajectoryDataset',
                                                     'TrajectoryDataset',
                                                     'TrajectoryDataset']:
        r"""The :obj:`(source_train, source_val, target_test)` datasets of
        the fold that holds out :obj:`target` (:obj:`None`: the three splits
        of the dataset's standard protocol, where it has one).

        Args:
            target (str, optional): The unseen domain.
            root (str, optional): The dataset root (default:
                :meth:`default_root`).
            **kwargs: Further constructor options, given to every split.
        """
        return tuple(cls(root, split=split, target=target, **kwargs)
                     for split in SPLITS)

    @classmethod
    def test_split(cls, target: Optional[str], root: Optional[str] = None,
                   **kwargs: Any) -> 'TrajectoryDataset':
        r"""The test split of :meth:`leave_one_domain_out` alone, without
        building or caching the source splits."""
        return cls(root, split='test', target=target, **kwargs)

    # -- shared behaviour --------------------------------------------------
    @property
    def raw_dir(self) -> str:
        return (self.root if self.raw_folder is None
                else osp.join(self.root, self.raw_folder))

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

    def raw_sha256(self) -> Dict[str, Optional[str]]:
        r"""The sha256 of every raw file (:obj:`None` for a missing one),
        by its name in :obj:`raw_file_names`."""
        out: Dict[str, Optional[str]] = {}
        for name in self.raw_file_names:
            path = osp.join(self.raw_dir, name)
            out[name] = file_sha256(path) if osp.isfile(path) else None
        return out

    def cache_record(self) -> Dict[str, Any]:
        r"""What a processed file records besides the scenes: the
        :data:`CACHE_FORMAT`, :attr:`config` and :meth:`raw_sha256`."""
        return {'format': CACHE_FORMAT, 'config': self.config,
                'raw_sha256': self.raw_sha256()}

    @property
    def has_download(self) -> bool:
        r""":obj:`False`: this constructor calls :meth:`fetch_raw`."""
        return False

    @property
    def has_process(self) -> bool:
        r""":obj:`False`: this constructor calls :meth:`prepare`, which
        unpickles neither PyG's :obj:`pre_transform.pt` nor
        :obj:`pre_filter.pt` (the transforms are in the config)."""
        return False

    def fetch_raw(self) -> None:
        r"""Calls :meth:`download` when a raw file is missing.

        Raises:
            OSError: In one line saying where the files go, when the
                download fails (e.g. offline).
        """
        if all(osp.isfile(path) for path in self.raw_paths):
            return
        os.makedirs(self.raw_dir, exist_ok=True)
        try:
            self.download()
        except urllib.error.URLError as e:
            missing = [name for name in self.raw_file_names
                       if not osp.isfile(osp.join(self.raw_dir, name))]
            shown = ', '.join(missing[:3]) + (
                f' and {len(missing) - 3} more' if len(missing) > 3 else '')
            raise OSError(f'{self.raw_dir}: download failed ({e.reason}); '
                          f'without network, put the raw files there '
                          f'({shown}; see python -m pydoc '
                          f'{type(self).__module__})') from e

    def prepare(self) -> Dict[str, Any]:
        r"""The processed file of this split (:func:`~metatra_pyg.datasets.
        cache.read_cache`): the cached one if it is a cache of these
        options and raw files, else built by :meth:`process` (a stale file
        is rebuilt with a one-line notice on stderr). Several processes
        (parallel benchmark runs) may open the same dataset at once: one
        processes under the folder's lock, the others wait and then read
        its file."""
        os.makedirs(self.processed_dir, exist_ok=True)
        path = self.processed_paths[0]
        lock_path = osp.join(self.processed_dir, '.lock')
        if osp.islink(lock_path):  # never open a planted link (older
            os.remove(lock_path)   # filelock versions truncate the file)
        # A portable (also on Windows) exclusive lock, waited for.
        with FileLock(lock_path):
            # Every writer holds the lock: leftovers are of killed writes.
            remove_temp_files(path, all_writers=True)
            self._cache_record = record = self.cache_record()
            if not self.force_reload and osp.lexists(path):
                try:
                    return read_cache(path, record)
                except StaleCacheError as e:
                    print(f'{path}: {e}; rebuilding it', file=sys.stderr)
            log = self.log and 'PYTEST_CURRENT_TEST' not in os.environ
            self._progress = log
            if log:
                print(f'Processing the {self.split} split of '
                      f'{type(self).__name__}...', file=sys.stderr)
            self.process()
            try:
                entry = read_cache(path, record)
            except StaleCacheError as e:  # pragma: no cover
                raise RuntimeError(f'{path}: the file just written does not '
                                   f'read back: {e}') from e
            if log:
                print('Done!', file=sys.stderr)
            return entry

    def save(self, data_list: Sequence[HeteroData], path: str,
             tracks: Sequence[Tracks] = ()) -> None:
        r"""Writes :obj:`data_list` to :obj:`path` atomically (a temporary
        file in the same folder, then :func:`os.replace`), with
        :meth:`cache_record`: a dict of plain types and tensors that
        :obj:`torch.load(weights_only=True)` reads; the scenes in the
        compact form of :mod:`~metatra_pyg.datasets.cache_format`, their
        positions as rows of :obj:`tracks` (the tables the windows were
        cut from) where these give them back."""
        data, slices = self.collate(data_list)
        write_cache(path, self._cache_record or self.cache_record(), data,
                    slices, tracks)

    def _use(self, payload: Mapping[str, Any], data_cls) -> None:
        data = payload['data']
        self.data = data if isinstance(data, data_cls) else \
            data_cls.from_dict(data)
        self.slices = payload['slices']

    def load(self, path: str, data_cls=SceneGraph) -> None:
        r"""Loads the scenes of a processed file (see :meth:`save`) with
        :obj:`torch.load(weights_only=True)` only; unlike PyG, it never
        falls back to unpickling arbitrary objects. The recorded options and
        raw files are not checked (the constructor does that).

        Raises:
            ValueError: In one line naming the file, when it is unreadable,
                refused or not a cache of :data:`CACHE_FORMAT`.
        """
        try:
            payload = read_cache_file(path)
        except StaleCacheError as e:
            raise ValueError(f'{path}: {e}') from None
        self._use(payload, data_cls)

    def process(self) -> None:
        verify_checksums(self.raw_dir, self.checksums)
        builder = self.builder
        data_list = []
        tables = self.read_tracks()
        # A bar on stderr, in a terminal only (tqdm's disable=None).
        for domain, tracks in tqdm(tables, desc=f'{self.split} windows',
                                   unit='table', leave=False,
                                   disable=None if self._progress else True):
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
        self.save(data_list, self.processed_paths[0],
                  [t for _, t in tables])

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

    def sizes(self) -> Tuple[Dict[str, int], Dict[Tuple[str, ...], int]]:
        r"""The agents per node type and the edges (relations at the last
        observed frame) per edge type, over all scenes."""
        scenes = [self._data] if self._indices is None else \
            [self[i] for i in range(len(self))]
        agents = {nt: sum(int(s[nt].x.size(0)) for s in scenes)
                  for nt in self.schema.node_types}
        edges = {et: sum(int(s[et].edge_index.size(1)) for s in scenes)
                 for et in scenes[0].edge_types}
        return agents, edges

    def num_agents(self) -> int:
        r"""Total number of agents over all scenes and node types."""
        return sum(self.sizes()[0].values())

    def __repr__(self) -> str:
        return (f'{type(self).__name__}({len(self)}, split={self.split!r}, '
                f'domains={self.domains})')
