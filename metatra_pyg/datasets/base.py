r"""The base class of every trajectory dataset of the library.

Processed scenes are cached in one file per dataset and split (see
:meth:`TrajectoryDataset.save`). Unlike PyG's
:class:`~torch_geometric.data.InMemoryDataset`, a cache is only ever read
with :obj:`torch.load(weights_only=True)`, so a planted file cannot run
code, and it is only reused when it records the options
(:attr:`TrajectoryDataset.config`) and the sha256 of the raw files it was
built from; any other file (stale, truncated, empty, refused) is rebuilt
with a one-line notice on stderr. Caches are written atomically.
"""
import dataclasses
import hashlib
import json
import os
import os.path as osp
import pickle
import re
import sys
import tempfile
import urllib.error
import warnings
from collections import defaultdict
from typing import (Any, Callable, Dict, List, Mapping, Optional, Sequence,
                    Tuple)

import numpy as np
import torch
from filelock import FileLock
from torch import Tensor
from torch_geometric.data import HeteroData, InMemoryDataset
from tqdm import tqdm

from metatra_pyg.atomic import atomic_save, remove_temp_files
from metatra_pyg.data import (SceneBuilder, SceneGraph, SceneSchema,
                              TrackFormatError, Tracks, scenes_from_tracks)
from metatra_pyg.datasets.cache_format import decode_scenes, encode_scenes
from metatra_pyg.datasets.splits import SPLITS
from metatra_pyg.io.integrity import file_sha256, verify_checksums

#: Bump when the processed scene layout changes, so old caches are rebuilt
#: (3: scene origins in float64).
PROCESSED_VERSION = 3
#: Marks the cache files of :meth:`TrajectoryDataset.save`; bump when what
#: they hold besides the scenes changes (2: compact integer tensors, see
#: :func:`compact_integers`; 3: positions, edges and slices stored once, see
#: :mod:`metatra_pyg.datasets.cache_format`).
CACHE_FORMAT = 'metatra-pyg processed scenes 3'

#: The integer types a cache stores int64 tensors in, smallest first.
_COMPACT_DTYPES = (torch.int8, torch.int16, torch.int32)


def compact_integers(tree: Dict[Any, Any], path: Tuple = ()
                     ) -> Tuple[Dict[Any, Any], List[Tuple]]:
    r"""The nested dict of tensors :obj:`tree` (a collated
    :meth:`~torch_geometric.data.HeteroData.to_dict`) with every int64
    tensor stored in the smallest integer type that holds its values (edge
    indices are per scene, so int16 or int8 mostly: a quarter to an eighth
    of the bytes), and the key paths of those tensors;
    :func:`restore_integers` gives back the int64 tensors, bit for bit."""
    out, compacted = {}, []
    for key, value in tree.items():
        where = (*path, key)
        if isinstance(value, dict):
            out[key], inner = compact_integers(value, where)
            compacted += inner
            continue
        if isinstance(value, Tensor) and value.dtype == torch.int64 and \
                value.numel():
            low, high = int(value.min()), int(value.max())
            dtype = next((d for d in _COMPACT_DTYPES
                          if torch.iinfo(d).min <= low and
                          high <= torch.iinfo(d).max), None)
            if dtype is not None:
                value = value.to(dtype)
                compacted.append(where)
        out[key] = value
    return out, compacted


def restore_integers(tree: Dict[Any, Any],
                     compacted: Sequence[Tuple]) -> Dict[Any, Any]:
    r"""The int64 tensors of :func:`compact_integers` back in
    :obj:`tree` (in place, which it returns).

    Raises:
        KeyError: When a key path is not in :obj:`tree` (a malformed
            cache).
    """
    for where in compacted:
        node = tree
        for key in where[:-1]:
            node = node[key]
        node[where[-1]] = node[where[-1]].long()
    return tree


def _jsonable(obj: Any) -> Any:
    # The non-JSON types that dataset options hold.
    if isinstance(obj, np.generic):
        return obj.item()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name)
                for f in dataclasses.fields(obj)}
    if hasattr(obj, 'to_dict'):
        return obj.to_dict()
    if isinstance(obj, Mapping):
        return dict(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f'dataset option {obj!r} of type {type(obj).__name__} '
                    'is not JSON-able')


def options_json(options: Mapping[str, Any]) -> str:
    r"""The canonical JSON text of processing options
    (:obj:`json.dumps(..., sort_keys=True)`; dataclasses, relation rules,
    mappings and numpy scalars are converted)."""
    return json.dumps(options, sort_keys=True, default=_jsonable)


def _callable_repr(obj: Optional[Callable]) -> str:
    # PyG's key of a pre_transform / pre_filter: its repr without addresses.
    if obj is None:
        return 'None'
    return re.sub('(<.*?)\\s.*(>)', r'\1\2', str(obj))


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    text = text[0] if text else ''
    if len(text) > 120:
        text = text[:117] + '...'
    return f'{type(error).__name__}: {text}' if text else \
        type(error).__name__


def _unpickler_error(error: BaseException) -> str:
    # The gist of torch's long weights-only message, e.g. "Unsupported
    # operand 149".
    text = str(error)
    if 'WeightsUnpickler error:' in text:
        rest = text.split('WeightsUnpickler error:', 1)[1].split('\n')
        rest = [line.strip() for line in rest if line.strip()]
        if rest:
            return rest[0][:120]
    return _one_line(error)


class StaleCacheError(Exception):
    r"""A processed file that must not be used: unreadable, refused by
    :obj:`torch.load(weights_only=True)`, not a cache of this library, or
    built from other options or raw files. The message says which, in a
    few words."""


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
    r"""Where processed files go when a dataset's root is under
    :obj:`$METATRA_DATA` or read-only: :obj:`$METATRA_CACHE`, else
    :obj:`~/.cache/metatra-pyg`."""
    return os.environ.get('METATRA_CACHE',
                          osp.join(osp.expanduser('~'), '.cache',
                                   'metatra-pyg'))


#: The environment variable naming the folder of the staged datasets.
DATA_VARIABLE = 'METATRA_DATA'


def in_staged_data(root: str) -> bool:
    r"""Whether :obj:`root` lies under :obj:`$METATRA_DATA`, the staged
    data, which is never written to (root may write to it whatever its
    write bits say)."""
    staged = os.environ.get(DATA_VARIABLE)
    if not staged:
        return False
    staged, root = osp.realpath(staged), osp.realpath(root)
    return root == staged or root.startswith(staged + os.sep)


def default_data_root(folder: str) -> str:
    r"""Where a dataset is found without a :obj:`root`:
    :obj:`$METATRA_DATA/<folder>` when :obj:`$METATRA_DATA` is set, else
    :obj:`datasets/<folder>` under :func:`default_cache_dir`; never the
    current directory."""
    base = os.environ.get(DATA_VARIABLE) or osp.join(default_cache_dir(),
                                                     'datasets')
    return osp.join(base, folder)


class TrajectoryDataset(InMemoryDataset):
    r"""Windows of a trajectory dataset as scene graphs (see
    :mod:`metatra_pyg.data.scene` for the layout).

    Subclasses define :obj:`raw_file_names`, :obj:`download`,
    :obj:`checksums` (sha256 per raw file, verified before processing),
    :obj:`schema`, :meth:`processing_options` (everything else that changes
    the processed scenes), :meth:`read_tracks` and the classmethod
    :meth:`domain_tables`.

    Every dataset class takes one constructor contract,
    :obj:`Cls(root, split="train", *, target=None, obs_len=..., pred_len=...,
    relations=None, transform=None, pre_transform=None, force_reload=False,
    **dataset_options)`: :obj:`target` is the unseen domain of the
    leave-one-domain-out protocol (:meth:`leave_one_domain_out`, with the
    split rules of :mod:`metatra_pyg.datasets.splits`), :obj:`relations` the
    relation rules (the dataset's defaults if :obj:`None`), and the
    keyword-only :obj:`dataset_options` the dataset's own (e.g. :obj:`unit`,
    :obj:`dt`, :obj:`min_agents`, :obj:`processed_dir`, :obj:`pre_filter`).

    The processed file is named after a hash of :attr:`config` and also
    records :attr:`config` and the sha256 of every raw file; it is read with
    :obj:`torch.load(weights_only=True)` only, and rebuilt (with a one-line
    notice on stderr) when it is unreadable, refused or stale.

    Args:
        root (str, optional): Dataset folder holding :obj:`raw/` (and, if
            writable, :obj:`processed/`); by default
            :meth:`default_root`, as for the command line.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        min_agents (int): Fewest agents of a kept window.
        processed_dir (str, optional): Where to cache processed scenes;
            defaults to :obj:`root/processed`, or to a folder under
            :func:`default_cache_dir` when :obj:`root` is not writable.
        transform, pre_transform, pre_filter, force_reload: As in
            :class:`torch_geometric.data.InMemoryDataset`; the repr (without
            addresses) of :obj:`pre_transform` and :obj:`pre_filter` is part
            of :attr:`config`, so changing them rebuilds the cache.
        even_spacing (bool): Drop windows whose frames are not evenly spaced
            (see :func:`~metatra_pyg.data.sliding_windows`); :obj:`False`
            keeps the Social-GAN rule.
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

    def __init__(self, root: Optional[str], split: str, obs_len: int,
                 pred_len: int, min_agents: int = 2,
                 processed_dir: Optional[str] = None,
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
        root = osp.expanduser(self.default_root() if root is None else root)
        if processed_dir is None and (in_staged_data(root)
                                      or not is_writable(root)):
            key = hashlib.sha256(osp.abspath(root).encode()).hexdigest()[:12]
            processed_dir = osp.join(default_cache_dir(),
                                     type(self).__name__.lower(), key)
        self._processed_dir = processed_dir
        self._cache_record: Optional[Dict[str, Any]] = None
        self._cache_entry: Optional[Dict[str, Any]] = None
        self._progress = False  # show a bar while processing
        super().__init__(root, transform, pre_transform, pre_filter,
                         force_reload=force_reload)
        if self._cache_entry is None:  # _process did not run
            self.load(self.processed_paths[0], data_cls=SceneGraph)
        else:
            self._use(self._cache_entry, SceneGraph)
            self._cache_entry = None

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

    def _download(self) -> None:
        # PyG's, with a one-line error saying where the files go when the
        # download fails (e.g. offline).
        try:
            super()._download()
        except urllib.error.URLError as e:
            missing = [name for name in self.raw_file_names
                       if not osp.isfile(osp.join(self.raw_dir, name))]
            shown = ', '.join(missing[:3]) + (
                f' and {len(missing) - 3} more' if len(missing) > 3 else '')
            raise OSError(f'{self.raw_dir}: download failed ({e.reason}); '
                          f'without network, put the raw files there '
                          f'({shown}; see python -m pydoc '
                          f'{type(self).__module__})') from e

    def _process(self) -> None:
        # Replaces PyG's Dataset._process, which unpickles pre_transform.pt
        # and pre_filter.pt with weights_only=False; these files are
        # neither read nor written here (the transforms are in the config).
        # Several processes (parallel benchmark runs) may open the same
        # dataset at once: one processes, the others wait and then load.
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
                    self._cache_entry = self._read_cache(path, record)
                    return
                except StaleCacheError as e:
                    print(f'{path}: {e}; rebuilding it', file=sys.stderr)
            log = self.log and 'PYTEST_CURRENT_TEST' not in os.environ
            self._progress = log
            if log:
                print(f'Processing the {self.split} split of '
                      f'{type(self).__name__}...', file=sys.stderr)
            self.process()
            try:
                self._cache_entry = self._read_cache(path, record)
            except StaleCacheError as e:  # pragma: no cover
                raise RuntimeError(f'{path}: the file just written does not '
                                   f'read back: {e}') from e
            if log:
                print('Done!', file=sys.stderr)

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
        record = self._cache_record or self.cache_record()
        tree, compacted = compact_integers(encode_scenes(data.to_dict(),
                                                         slices, tracks))
        atomic_save({**record, 'data': tree, 'compacted': compacted}, path)

    @staticmethod
    def _read_payload(path: str) -> Dict[str, Any]:
        # The file's dict, loaded with weights_only=True only.
        if osp.isfile(path) and osp.getsize(path) == 0:
            raise StaleCacheError('the file is empty')
        try:
            with warnings.catch_warnings():  # e.g. on the pickle protocol
                warnings.simplefilter('ignore')
                payload = torch.load(path, map_location='cpu',
                                     weights_only=True)
        except pickle.UnpicklingError as e:
            gist = _unpickler_error(e)
            if 'global' in gist.lower():  # e.g. "Unsupported global: ..."
                raise StaleCacheError(
                    'torch.load(weights_only=True) refused it (it holds '
                    'objects other than tensors and plain data)') from None
            raise StaleCacheError(f'the file is unreadable, e.g. truncated '
                                  f'(torch.load(weights_only=True): '
                                  f'{gist})') from None
        except Exception as e:
            raise StaleCacheError(f'the file is unreadable, e.g. truncated '
                                  f'({_one_line(e)})') from None
        if not isinstance(payload, dict) or payload.get(
                'format') != CACHE_FORMAT:
            raise StaleCacheError(f'it is not a cache of the format '
                                  f'{CACHE_FORMAT!r}')
        if not isinstance(payload.get('data'), dict):
            raise StaleCacheError('it lacks the scenes')
        try:
            payload['data'], payload['slices'] = decode_scenes(
                restore_integers(payload['data'],
                                 payload.get('compacted', ())))
        except Exception as e:  # e.g. KeyError, zlib.error
            raise StaleCacheError(f'its scenes are malformed '
                                  f'({_one_line(e)})') from None
        return payload

    def _read_cache(self, path: str,
                    record: Mapping[str, Any]) -> Dict[str, Any]:
        # The file's dict if it is a valid cache of `record`, else raises
        # StaleCacheError.
        payload = self._read_payload(path)
        if payload.get('config') != record['config']:
            raise StaleCacheError('it was built with other options')
        raw = payload.get('raw_sha256')
        expected = record['raw_sha256']
        if raw != expected:
            raw = raw if isinstance(raw, dict) else {}
            changed = sorted(n for n in set(raw) | set(expected)
                             if raw.get(n) != expected.get(n))
            raise StaleCacheError(f'it was built from other raw files '
                                  f'({", ".join(map(str, changed[:3]))})')
        try:  # a well-formed header over malformed scenes
            return {**payload, 'data': SceneGraph.from_dict(payload['data'])}
        except Exception as e:
            raise StaleCacheError(f'its scenes are malformed '
                                  f'({_one_line(e)})') from None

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
            payload = self._read_payload(path)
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
