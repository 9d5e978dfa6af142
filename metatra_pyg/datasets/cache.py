r"""The cache of processed scenes: where it goes
(:func:`default_cache_dir`; never under the staged data,
:obj:`$METATRA_DATA`), its file format (:data:`CACHE_FORMAT`, read with
:obj:`torch.load(weights_only=True)` only, compact integer tensors) and
when a file is stale (:class:`StaleCacheError`: other options or raw files,
unreadable, refused)."""
import dataclasses
import json
import os
import os.path as osp
import pickle
import tempfile
import warnings
from typing import Any, Dict, List, Mapping, Sequence, Tuple

import numpy as np
import torch
from torch import Tensor

from metatra_pyg.atomic import atomic_save
from metatra_pyg.data import SceneGraph, Tracks
from metatra_pyg.datasets.cache_format import decode_scenes, encode_scenes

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


def read_cache_file(path: str) -> Dict[str, Any]:
    r"""The dict of the cache file :obj:`path`, loaded with
    :obj:`torch.load(weights_only=True)` only, its integers restored.

    Raises:
        StaleCacheError: When it is empty, unreadable, refused or not a
            cache of :data:`CACHE_FORMAT`.
    """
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
            restore_integers(payload['data'], payload.get('compacted', ())))
    except Exception as e:  # e.g. KeyError, zlib.error
        raise StaleCacheError(f'its scenes are malformed '
                              f'({_one_line(e)})') from None
    return payload


def read_cache(path: str, record: Mapping[str, Any]) -> Dict[str, Any]:
    r"""The dict of the cache file :obj:`path` with its scenes as a
    :class:`~metatra_pyg.data.SceneGraph`, if it is a cache of
    :obj:`record` (the same options and raw files).

    Raises:
        StaleCacheError: Otherwise, saying why in a few words.
    """
    payload = read_cache_file(path)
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


def write_cache(path: str, record: Mapping[str, Any], data: SceneGraph,
                slices: Dict[str, Any], tracks: Sequence[Tracks] = ()
                ) -> None:
    r"""Writes the collated scenes :obj:`data, slices` to :obj:`path`
    atomically, with :obj:`record` (:data:`CACHE_FORMAT`, the options and
    the raw files' sha256): a dict of plain types and tensors that
    :obj:`torch.load(weights_only=True)` reads; the scenes in the compact
    form of :mod:`~metatra_pyg.datasets.cache_format`, their positions as
    rows of :obj:`tracks` (the tables the windows were cut from) where
    these give them back."""
    tree, compacted = compact_integers(encode_scenes(data.to_dict(), slices,
                                                     tracks))
    atomic_save({**record, 'data': tree, 'compacted': compacted}, path)
