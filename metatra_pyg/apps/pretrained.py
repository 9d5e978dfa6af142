r"""Pretrained models by name: :obj:`"eth_ucy/zara1"` instead of a
checkpoint path (``metatra-pyg predict --checkpoint eth_ucy/zara1``).

A *model manifest* is a JSON file ``{"models": [entry, ...]}``; every entry
names a checkpoint with the keys

* ``name`` (e.g. ``"eth_ucy/zara1"``), ``dataset``, ``fold`` (the held-out
  domain), ``protocol`` (e.g. ``"loo"``): what it is;
* ``sha256``: the checksum of the checkpoint file, verified before every
  use;
* exactly one of ``file`` (a path relative to the manifest) or ``url``
  (fetched once into :func:`model_cache_dir` with
  :func:`torch_geometric.data.download_url`, kept only if its checksum is
  right);
* optionally ``size`` (bytes) and anything else (kept in
  :obj:`PretrainedModel.info`, e.g. where the model came from).

The package ships one manifest (``metatra_pyg/weights/manifest.json``) with
the ETH-UCY models of the committed benchmark, one per fold (see
``benchmarks/pretrained.py`` for how they were picked); the manifests named
in :obj:`$METATRA_MODELS` (paths separated by :obj:`os.pathsep`) add
models hosted elsewhere.
"""
import json
import os
import os.path as osp
import re
import urllib.error
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Dict, List, Optional, Sequence

from torch_geometric.data import download_url

from metatra_pyg.atomic import special_file_kind, temp_path
from metatra_pyg.datasets.cache import default_cache_dir
from metatra_pyg.io.integrity import sha256_of

#: The environment variable naming extra manifests.
MANIFESTS_VARIABLE = 'METATRA_MODELS'
#: The keys every manifest entry has (besides one of ``file``, ``url``).
REQUIRED_KEYS = ('name', 'dataset', 'fold', 'protocol', 'sha256')
_NAME = re.compile(r'^[A-Za-z0-9_.-]+(/[A-Za-z0-9_.-]+)+$')
_SHA256 = re.compile(r'^[0-9a-f]{64}$')
_CHECKPOINT_SUFFIXES = ('.pt', '.pth', '.ckpt', '.bin')


class UnknownModelError(ValueError):
    r"""A name that looks like a model name but is in no manifest."""


@dataclass(frozen=True)
class PretrainedModel:
    r"""One entry of a model manifest.

    Args:
        name (str): The name, e.g. :obj:`"eth_ucy/zara1"`.
        dataset (str): The dataset it was trained on.
        fold (str): The held-out domain of :obj:`protocol`.
        protocol (str): The split protocol, e.g. :obj:`"loo"`.
        sha256 (str): Checksum of the checkpoint file.
        manifest (str): The manifest that declares it.
        file (str, optional): The checkpoint (absolute path).
        url (str, optional): Where to fetch it from.
        size (int, optional): Its size in bytes.
        info (Dict): The entry's other keys.
    """
    name: str
    dataset: str
    fold: str
    protocol: str
    sha256: str
    manifest: str
    file: Optional[str] = None
    url: Optional[str] = None
    size: Optional[int] = None
    info: Dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def location(self) -> str:
        r"""The file or URL."""
        return self.file if self.file is not None else self.url


def package_manifest() -> str:
    r"""The manifest shipped with the package."""
    return str(resources.files('metatra_pyg').joinpath('weights',
                                                       'manifest.json'))


def model_cache_dir() -> str:
    r"""Where fetched models go: :obj:`models/` in
    :func:`~metatra_pyg.datasets.cache.default_cache_dir`
    (:obj:`$METATRA_CACHE`, else :obj:`~/.cache/metatra-pyg`)."""
    return osp.join(default_cache_dir(), 'models')


def _entry(raw: Any, index: int, path: str) -> PretrainedModel:
    where = f'{path}: model {index + 1}'
    if not isinstance(raw, dict):
        raise ValueError(f'{where} is not a JSON object')
    if isinstance(raw.get('name'), str):
        where += f' ({raw["name"]})'
    for key in REQUIRED_KEYS:
        if not isinstance(raw.get(key), str) or not raw[key]:
            raise ValueError(f'{where}: needs "{key}" (a non-empty string)')
    if not _NAME.match(raw['name']):
        raise ValueError(f'{where}: name {raw["name"]!r} must look like '
                         f'"dataset/model" (letters, digits, _ . -)')
    if not _SHA256.match(raw['sha256']):
        raise ValueError(f'{where}: "sha256" must be 64 lowercase hex '
                         f'digits')
    sources = [k for k in ('file', 'url') if k in raw]
    if len(sources) != 1 or not isinstance(raw[sources[0]], str):
        raise ValueError(f'{where}: needs exactly one of "file" and "url" '
                         f'(a string)')
    size = raw.get('size')
    if size is not None and (isinstance(size, bool) or
                             not isinstance(size, int) or size < 0):
        raise ValueError(f'{where}: "size" must be a number of bytes')
    file = raw.get('file')
    if file is not None:
        file = osp.normpath(osp.join(osp.dirname(osp.abspath(path)), file))
    known = set(REQUIRED_KEYS) | {'file', 'url', 'size'}
    return PretrainedModel(
        raw['name'], raw['dataset'], raw['fold'], raw['protocol'],
        raw['sha256'], path, file, raw.get('url'), size,
        {k: v for k, v in raw.items() if k not in known})


def read_manifest(path: str) -> List[PretrainedModel]:
    r"""The models of the manifest :obj:`path`.

    Raises:
        ValueError: In one line naming :obj:`path` (and the entry), if it
            is missing, not JSON, not a manifest, or an entry lacks a key,
            has a malformed one, or repeats a name.
    """
    if not osp.isfile(path):
        raise ValueError(f'{path}: no such model manifest')
    try:
        with open(path, encoding='utf-8') as f:
            data = json.load(f)
    except json.JSONDecodeError as e:
        raise ValueError(f'{path}:{e.lineno}:{e.colno}: not valid JSON '
                         f'({e.msg})') from None
    except UnicodeDecodeError:
        raise ValueError(f'{path}: not UTF-8 text') from None
    if not isinstance(data, dict) or not isinstance(data.get('models'),
                                                    list):
        raise ValueError(f'{path}: a model manifest is a JSON object with '
                         f'a list "models"')
    models = [_entry(raw, i, path) for i, raw in enumerate(data['models'])]
    _check_unique(models)
    return models


def _check_unique(models: Sequence[PretrainedModel]) -> None:
    seen: Dict[str, PretrainedModel] = {}
    for model in models:
        if model.name in seen:
            raise ValueError(f'{model.manifest}: the model name '
                             f'{model.name!r} is also declared in '
                             f'{seen[model.name].manifest}')
        seen[model.name] = model


def manifest_paths() -> List[str]:
    r"""The package's manifest and those of :obj:`$METATRA_MODELS`."""
    extra = os.environ.get(MANIFESTS_VARIABLE, '')
    return [package_manifest()] + [p for p in extra.split(os.pathsep) if p]


def available_models(manifests: Optional[Sequence[str]] = None
                     ) -> Dict[str, PretrainedModel]:
    r"""The models of :obj:`manifests` (default: :func:`manifest_paths`)
    by name, in manifest order; a name declared twice raises
    :class:`ValueError`."""
    models = [m for path in (manifest_paths() if manifests is None
                             else manifests) for m in read_manifest(path)]
    _check_unique(models)
    return {m.name: m for m in models}


def fetch(model: PretrainedModel, log: bool = True) -> str:
    r"""The local checkpoint of :obj:`model`, its checksum verified: the
    shipped file, or the cached download of its URL (fetched when missing
    or damaged; a download with the wrong checksum is deleted).

    Raises:
        ValueError: In one line naming the model, when the file is missing,
            the download fails, or the checksum does not match.
    """
    what = f'model {model.name} ({model.manifest})'
    if model.file is not None:
        if not osp.isfile(model.file):
            raise ValueError(f'{what}: its file {model.file} is missing')
        found = sha256_of(model.file)
        if found != model.sha256:
            raise ValueError(f'{what}: {model.file} has sha256 {found}, not '
                             f'{model.sha256}; refusing it')
        return model.file
    folder = osp.join(model_cache_dir(), model.sha256)
    filename = osp.basename(model.url.split('?')[0].rstrip('/')) or 'model'
    path = osp.join(folder, filename)
    if osp.isfile(path) and sha256_of(path) == model.sha256:
        return path
    source = model.url[len('file://'):] if model.url.startswith(
        'file://') else None
    kind = special_file_kind(source) if source else None
    if kind is not None:  # reading a FIFO would wait for a writer forever
        raise ValueError(f'{what}: {model.url} is {kind}, not a regular '
                         f'file')
    partial = temp_path(path)
    try:
        download_url(model.url, folder, log=log,
                     filename=osp.basename(partial))
    except (urllib.error.URLError, OSError, ValueError) as e:
        if osp.exists(partial):
            os.remove(partial)
        reason = getattr(e, 'reason', None) or e
        raise ValueError(f'{what}: download of {model.url} failed '
                         f'({reason})') from e
    found = sha256_of(partial)
    if found != model.sha256:
        os.remove(partial)
        raise ValueError(f'{what}: the download of {model.url} has sha256 '
                         f'{found}, not {model.sha256}; refusing it (not '
                         f'kept)')
    os.replace(partial, path)
    return path


def looks_like_model_name(text: str) -> bool:
    r"""Whether :obj:`text` has the form of a model name
    (:obj:`"dataset/model"`, no checkpoint suffix)."""
    return bool(_NAME.match(text)) and not text.lower().endswith(
        _CHECKPOINT_SUFFIXES)


def checkpoint_path(name_or_path: str,
                    manifests: Optional[Sequence[str]] = None) -> str:
    r"""The checkpoint file of a path or a model name.

    An existing file is itself; a model name of :func:`available_models`
    is its verified local file (:func:`fetch`); anything else that is not
    a model name is returned as it is (a path, whose errors
    :func:`~metatra_pyg.engine.checkpoint.load_checkpoint` reports).

    Raises:
        UnknownModelError: For a name of the form :obj:`"dataset/model"`
            that is neither a file nor a known model.
        ValueError: From :func:`read_manifest` and :func:`fetch`.
    """
    if osp.exists(name_or_path) or not looks_like_model_name(name_or_path):
        return name_or_path
    models = available_models(manifests)
    if name_or_path in models:
        return fetch(models[name_or_path])
    raise UnknownModelError(
        f'{name_or_path!r} is neither a checkpoint file nor a known model '
        f'name (metatra-pyg models lists them: {", ".join(models)})')


def format_size(size: Optional[int]) -> str:
    r"""A size in bytes as a short text (:obj:`"651 KiB"`); :obj:`"?"` if
    unknown."""
    if size is None:
        return '?'
    if size < 1024:
        return f'{size} B'
    if size < 1024 ** 2:
        return f'{size / 1024:.1f} KiB'
    return f'{size / 1024 ** 2:.1f} MiB'


def intended_use(model: PretrainedModel) -> str:
    r"""What a model is for, from its protocol: a leave-one-domain-out
    model for its held-out domain, ETH-UCY's :obj:`"all"` model for one's
    own pedestrian data, a standard split's model for its dataset."""
    if model.protocol == 'loo':
        return f'unseen {model.fold} (never trained on it)'
    if (model.dataset, model.protocol) == ('eth_ucy', 'all'):
        return 'your own pedestrian data (all ETH-UCY scenes)'
    return f'{model.dataset} ({model.protocol} split, in-domain)'


def models_table(models: Sequence[PretrainedModel]) -> str:
    r"""The text table of ``metatra-pyg models``: name, dataset, fold,
    protocol, size, sha256, where the checkpoint is and what it is for
    (:func:`intended_use`)."""
    rows = [('name', 'dataset', 'fold', 'protocol', 'size', 'sha256',
             'file or url', 'use')]
    for m in models:
        size = m.size
        if size is None and m.file is not None and osp.isfile(m.file):
            size = osp.getsize(m.file)
        rows.append((m.name, m.dataset, m.fold, m.protocol,
                     format_size(size), m.sha256, m.location,
                     intended_use(m)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return '\n'.join('  '.join(c.ljust(w) for c, w in zip(r, widths))
                     + '  ' + r[-1] for r in rows)
