r"""One training run on a leave-one-domain-out fold: the glue shared by the
``metatra-pyg train`` command, the multi-process MGTP entry point and the
benchmarks.

A run config is a JSON-able dict with the sections

* ``backbone``: :obj:`"MetaTra"` (Dual-TT + CVAE) or :obj:`"LSTMCVAE"`;
* ``model``: keyword arguments of the backbone other than the types and
  lengths, which come from the data;
* ``train``: fields of :class:`~metatra_pyg.engine.train.TrainConfig` (ERM);
* ``mgtp``: fields of :class:`~metatra_pyg.meta.MGTPConfig` (meta-learning);
* ``augment``: ``rotate`` (random rotation of training scenes, on by
  default), ``flip`` and ``scale`` (``[low, high]``, or
  :obj:`"source_speeds"` for a range set from the source domains' speeds
  alone, :func:`source_speed_ratio`; see
  :func:`metatra_pyg.data.transforms.augmentation`).

The method (``erm`` or ``mgtp``) picks which of ``train`` / ``mgtp`` is used.
A run config file may start from another one: with an ``"extends"`` entry
(a path relative to the file's folder) its sections update that file's key
by key (:func:`read_config`), so a variant of a recipe names only what
differs, e.g. ``{"extends": "recipe_current.json", "model": {"scale":
25.0}}``.
"""
import copy
import json
import os.path as osp
from importlib import resources
from typing import Dict, Optional, Tuple

import torch
from torch_geometric.loader import DataLoader

from metatra_pyg.engine.checkpoint import (TrainingProtocol, load_checkpoint,
                                           load_weights, model_entry)
from metatra_pyg.data.transforms import SOURCE_SPEEDS, augmentation
from metatra_pyg.datasets import registry
from metatra_pyg.device import resolve_device
from metatra_pyg.meta.config import MGTPConfig
from metatra_pyg.meta.mgtp import train_mgtp
from metatra_pyg.models import registry as model_registry
from metatra_pyg.engine.train import TrainConfig, seed_everything, train

METHODS = ('erm', 'mgtp')

#: The package's run config (``metatra_pyg/configs/default.json``): the
#: recipe of the ETH-UCY benchmark (``benchmarks/recipe.py`` chose it on
#: source validation): heading-frame inputs with edge features, the
#: best-of-20 variety term, KL weight 0.1, a decoder that corrects a
#: constant-velocity extrapolation, rotation and scale augmentation, and 10
#: epochs. MGTP runs serial Adam with the outer step averaging the
#: paths, because the paper's literal rule barely trains at affordable
#: budgets (see :mod:`metatra_pyg.meta.mgtp` and
#: ``benchmarks/mgtp_variants.py``).
DEFAULT_CONFIG: Dict = json.loads(
    resources.files('metatra_pyg').joinpath('configs', 'default.json')
    .read_text())


def update_config(base: Dict, override: Dict) -> Dict:
    r"""A copy of the run config sections :obj:`base` updated section by
    section, key by key, with :obj:`override`. A different ``backbone``
    replaces the ``model`` section instead of updating it. Nothing is
    validated (see :func:`merge_config`)."""
    config = copy.deepcopy(base)
    override = copy.deepcopy(override)
    if 'backbone' in override:
        if override['backbone'] != config.get('backbone',
                                              DEFAULT_CONFIG['backbone']):
            config['model'] = {}
        config['backbone'] = override.pop('backbone')
    for section, values in override.items():
        if isinstance(values, dict) and isinstance(config.get(section), dict):
            config[section].update(values)
        else:
            config[section] = values
    return config


def merge_config(override: Optional[Dict] = None) -> Dict:
    r""":obj:`DEFAULT_CONFIG` updated section by section with
    :obj:`override` (:func:`update_config`); unknown sections or keys
    raise."""
    override = override or {}
    for section in override:
        if section not in DEFAULT_CONFIG:
            raise KeyError(f'unknown config section {section!r}; expected '
                           f'{sorted(DEFAULT_CONFIG)}')
    config = update_config(DEFAULT_CONFIG, override)
    TrainConfig(**config['train'])  # validates the keys
    MGTPConfig(**config['mgtp'])
    augmentation(config['augment'])
    return config


def with_budget(config: Dict, method: str, seconds: float) -> Dict:
    r"""A copy of :obj:`config` whose :obj:`method` (:obj:`"erm"` or
    :obj:`"mgtp"`) stops after :obj:`seconds` of training CPU time (see
    :func:`metatra_pyg.engine.train.cpu_seconds`): the way to compare methods
    at equal compute."""
    if method not in METHODS:
        raise ValueError(f'method must be one of {METHODS} (got {method!r})')
    section = 'train' if method == 'erm' else 'mgtp'
    config = copy.deepcopy(config)
    config[section]['max_seconds'] = float(seconds)
    return config


#: The entry of a run config that names the run config file it updates.
EXTENDS = 'extends'
#: The most run configs an ``"extends"`` chain may hold.
MAX_EXTENDS = 32


def resolve_extends(config: Dict, folder: str, where: str,
                    chain: Tuple[str, ...] = ()) -> Dict:
    r"""The run config sections :obj:`config` with its ``"extends"`` entry
    resolved: the sections of that file (a path relative to
    :obj:`folder`, read with :func:`read_config`, itself possibly extending
    another) updated with :obj:`config`'s (:func:`update_config`). Errors
    name :obj:`where`, e.g. ``"a.json: extends b.json: no such file"``;
    :obj:`chain` holds the files already on the way, so that a cycle is an
    error instead of a recursion."""
    config = dict(config)
    parent = config.pop(EXTENDS, None)
    if parent is None:
        return config
    if not isinstance(parent, str) or not parent:
        raise ValueError(f'{where}: "{EXTENDS}" must be the path of a run '
                         f'config file, not {json.dumps(parent)}')
    path = osp.normpath(osp.join(folder, parent))
    if len(chain) >= MAX_EXTENDS:
        raise ValueError(f'{chain[0]}: more than {MAX_EXTENDS} run configs '
                         f'extend one another in a row; merge some of them')
    if osp.realpath(path) in chain:
        raise ValueError(f'{where}: extends {path}, which extends it back')
    base = read_config(path, f'{where}: extends {path}', chain)
    return update_config(base, config)


def read_config(path: str, where: Optional[str] = None,
                chain: Tuple[str, ...] = ()) -> Dict:
    r"""The sections of the JSON run config file :obj:`path` before the
    defaults (:func:`merge_config` adds them and validates), with its
    ``"extends"`` chain resolved (:func:`resolve_extends`). A byte-order
    mark and CRLF line ends are fine. Errors are one line naming
    :obj:`where` (default: the path), or for bad JSON the file, line and
    column."""
    where = where or path
    if osp.isdir(path):
        raise IsADirectoryError(f'{where}: is a folder, not a JSON file')
    if not osp.isfile(path):
        raise FileNotFoundError(f'{where}: no such file')
    try:
        with open(path, encoding='utf-8-sig') as f:
            text = f.read()
    except UnicodeDecodeError:
        raise ValueError(f'{where}: not UTF-8 text') from None
    try:
        config = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f'{path}:{e.lineno}:{e.colno}: not valid JSON '
                         f'({e.msg})') from None
    except RecursionError:
        raise ValueError(f'{where}: JSON nested too deeply') from None
    if not isinstance(config, dict):
        raise ValueError(f'{where}: a run config is a JSON object of the '
                         f'sections {", ".join(sorted(DEFAULT_CONFIG))}, '
                         f'not a {type(config).__name__}')
    return resolve_extends(config, osp.dirname(path), where,
                           (*chain, osp.realpath(path)))


def load_config(path: Optional[str]) -> Dict:
    r"""Reads a JSON run config file (:func:`read_config`) onto the
    defaults, or the defaults when :obj:`path` is :obj:`None`."""
    if path is None:
        return merge_config()
    return merge_config(read_config(path))


def build_model(config: Dict, dataset) -> torch.nn.Module:
    r"""The backbone of :obj:`config` for the scenes of :obj:`dataset`
    (:func:`metatra_pyg.models.registry.build`)."""
    model_registry.model_class(config['backbone'], 'backbone')
    return model_registry.build(config['backbone'], dataset.schema,
                                obs_len=dataset.obs_len,
                                pred_len=dataset.pred_len, **config['model'])


def source_speed_ratio(train_set) -> float:
    r"""The ratio of the fastest to the slowest source domain's mean speed:
    the mean length of the observed steps of every agent of every training
    scene of a domain (all node types), read from the training scenes
    only."""
    speeds = []
    for index in train_set.domain_indices().values():
        loader = DataLoader(train_set.index_select(index), batch_size=512)
        total, count = 0.0, 0
        for batch in loader:
            for nt in batch.node_types:
                pos = batch[nt].x[..., :2]
                step = (pos[:, 1:] - pos[:, :-1]).norm(dim=-1)
                total, count = total + step.sum().item(), count + step.numel()
        speeds.append(total / max(count, 1))
    if not speeds or min(speeds) <= 0:
        raise ValueError('the source domains have no moving agents to set '
                         'the augmentation range from')
    return max(speeds) / min(speeds)


def hold_out_source(train_set, val_set, domain: str) -> Tuple:
    r"""The training scenes of every source domain but :obj:`domain`, and
    the validation scenes of :obj:`domain` alone (leave-one-source-domain-out
    model selection)."""
    train_parts = train_set.domain_indices()
    val_parts = val_set.domain_indices()
    if domain not in train_parts or domain not in val_parts:
        raise ValueError(f'{domain!r} is not a source domain of this fold '
                         f'(sources: {sorted(train_parts)})')
    keep = torch.cat([idx for d, idx in train_parts.items() if d != domain])
    return train_set[keep.sort().values], val_set[val_parts[domain]]


def load_initial_weights(model: torch.nn.Module, path: str,
                         fold: str) -> None:
    r"""Loads the weights of checkpoint :obj:`path` into :obj:`model`,
    after checking that it holds the same model and was trained without the
    domain :obj:`fold`."""
    ckpt = load_checkpoint(path)
    if ckpt.get('inference_only'):
        raise ValueError(f'{path} is an inference-only checkpoint (it lacks '
                         f'{", ".join(ckpt["inference_only"])}); start from '
                         f'a full one')
    if ckpt['model'] != model_entry(model):
        raise ValueError(f'{path} holds {ckpt["model"]["class"]} with '
                         f'another config than the run\'s '
                         f'{type(model).__name__}')
    held_out = ckpt.get('extra', {}).get('fold')
    if held_out != fold:
        raise ValueError(f'{path} was trained for fold {held_out!r}, not '
                         f'{fold!r}: its training may have seen the target')
    load_weights(model, ckpt)


def train_fold(dataset: str, root: str, fold: str, out_dir: str,
               config: Dict, method: str = 'erm', seed: int = 0,
               threads: int = 2, options: Optional[Dict] = None,
               progress: bool = True, device: str = 'cpu',
               paths=None, init: Optional[str] = None,
               validation_domain: Optional[str] = None,
               shards=None) -> Dict:
    r"""Trains the configured backbone on the source domains of
    :obj:`fold` with ERM or MGTP (selecting on the source validation split)
    and returns the training history. Resumes when :obj:`out_dir` holds a
    checkpoint of the same run.

    Args:
        dataset (str): A name of :mod:`metatra_pyg.datasets.registry`.
        root (str): The dataset root.
        fold (str): The held-out target domain (never read here).
        out_dir (str): The run folder.
        config (Dict): A run config (:func:`merge_config`).
        method (str): :obj:`"erm"` or :obj:`"mgtp"`.
        seed (int): Seed of initialisation, shuffling/tasks and sampling.
        threads (int): torch CPU threads.
        options (Dict, optional): Dataset constructor options.
        progress (bool): Show progress bars.
        device (str): Where to train (:obj:`"cpu"`, :obj:`"cuda"`,
            :obj:`"cuda:N"`, :obj:`"auto"`; see
            :func:`~metatra_pyg.device.resolve_device`).
        paths (optional): The MGTP paths of this process (a
            :class:`~metatra_pyg.meta.PathGroup`; a
            :class:`~metatra_pyg.engine.work_groups.DistributedPaths` in a
            multi-process run, whose :meth:`broadcast` first gives every
            process rank 0's initial weights).
        init (str, optional): A checkpoint whose weights replace the fresh
            initialisation (e.g. an ERM run to continue with MGTP); it must
            hold the same model class and config, and it must come from a
            run on the same fold (its held-out domain is checked).
        validation_domain (str, optional): Leave-one-source-domain-out
            selection (DomainBed's "leave-one-domain-out"): this source
            domain is removed from the training scenes, and only its
            validation scenes validate; :obj:`None` validates on every
            source domain's validation split.
        shards (optional): The ERM data shards of this process (a
            :class:`~metatra_pyg.engine.work_groups.DistributedShards` in a
            data-parallel run, see :func:`~metatra_pyg.engine.train.train`).
    """
    if method not in METHODS:
        raise ValueError(f'method must be one of {METHODS} (got {method!r})')
    options = dict(options or {})
    cls = registry.dataset_class(dataset)
    train_set, val_set, _ = cls.leave_one_domain_out(fold, root, **options)
    if validation_domain is not None:
        train_set, val_set = hold_out_source(train_set, val_set,
                                             validation_domain)
    ratio = (source_speed_ratio(train_set)
             if config['augment'].get('scale') == SOURCE_SPEEDS else 1.0)
    train_set.transform = augmentation(config['augment'], ratio)
    seed_everything(seed)
    model = build_model(config, train_set)
    if init is not None:
        load_initial_weights(model, init, fold)
    model = model.to(resolve_device(device))
    extra = {'dataset': dataset, 'fold': fold, 'options': options,
             'method': method, 'config': json.dumps(config),
             'source_domains': train_set.domains,
             'protocol': TrainingProtocol.of(train_set).to_dict(),
             **({'speed_ratio': ratio}
                if config['augment'].get('scale') == SOURCE_SPEEDS else {}),
             **({'validation_domain': validation_domain}
                if validation_domain is not None else {}),
             **({'init': init} if init is not None else {})}
    if method == 'erm':
        train_config = TrainConfig(**{**config['train'], 'seed': seed,
                                      'threads': threads,
                                      'progress': progress})
        return train(model, train_set, val_set, train_config, out_dir, extra,
                     shards=shards)
    mgtp_config = MGTPConfig(**{**config['mgtp'], 'seed': seed,
                                'threads': threads, 'progress': progress})
    if paths is not None:  # every process starts from rank 0's weights
        paths.broadcast(model)
    return train_mgtp(model, train_set, val_set, mgtp_config, out_dir,
                      extra, paths)
