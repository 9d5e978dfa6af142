r"""Raw-file integrity: sha256 of files, checks against the published
checksum tables, and the tables themselves.

The checksum tables are package data, one JSON object per table (relative
path to hex sha256, in the order the datasets read the files) under
:obj:`metatra_pyg/io/checksums/`, read by :func:`load_checksums`.
"""
import hashlib
import json
import os
import os.path as osp
from functools import lru_cache
from importlib import resources
from typing import Dict, Mapping, Tuple

from metatra_pyg.data import TrackFormatError


def sha256_of(path: str) -> str:
    r"""The hex sha256 of a file."""
    digest = hashlib.sha256()
    with open(path, 'rb') as f:
        for chunk in iter(lambda: f.read(1 << 20), b''):
            digest.update(chunk)
    return digest.hexdigest()


_SHA256_MEMO: Dict[Tuple, str] = {}


def file_sha256(path: str) -> str:
    r"""The hex sha256 of a file, remembered for as long as the file's
    inode, size and modification time stay the same (a dataset's three
    splits hash the same raw files)."""
    st = os.stat(path)
    key = (osp.abspath(path), st.st_dev, st.st_ino, st.st_size,
           st.st_mtime_ns)
    if key not in _SHA256_MEMO:
        _SHA256_MEMO[key] = sha256_of(path)
    return _SHA256_MEMO[key]


def verify_checksums(folder: str, checksums: Mapping[str, str]) -> None:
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


@lru_cache(maxsize=None)
def _checksum_table(name: str) -> Tuple[Tuple[str, str], ...]:
    text = resources.files(__package__).joinpath(
        'checksums', f'{name}.json').read_text(encoding='utf-8')
    return tuple(json.loads(text).items())


def load_checksums(name: str) -> Dict[str, str]:
    r"""The checksum table :obj:`checksums/<name>.json` of the package.

    Args:
        name (str): The table, e.g. :obj:`"eth_ucy"` or :obj:`"nba_clips"`.

    Returns:
        Dict[str, str]: A fresh dict, relative path to hex sha256, in file
        order.
    """
    return dict(_checksum_table(name))
