r"""Checkpoints that survive a killed job and load with
``torch.load(weights_only=True)``.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts:
``model`` (class name + constructor config), ``state_dict``, and whatever
training state the caller adds. Writes go to a temporary file in the same
folder that is renamed into place (:func:`atomic_save`), so a kill never
leaves a truncated checkpoint; the temporary files a kill leaves behind are
removed when the run resumes (:func:`remove_temp_files`). These file helpers
live in :mod:`metatra_pyg.atomic` and are re-exported here.
"""
import os
import pickle
import re
import warnings
from typing import Any, Dict, Mapping, Tuple

import torch

# Re-exported: the atomic file helpers were defined here first.
from metatra_pyg.atomic import (atomic_save, atomic_write,  # noqa: F401
                                remove_temp_files, temp_path)
from metatra_pyg.engine.protocol import TrainingProtocol
from metatra_pyg.models import registry


def save_checkpoint(obj: Dict[str, Any], path: str) -> None:
    r"""Atomically writes :obj:`obj` to :obj:`path` (see
    :func:`atomic_save`)."""
    atomic_save(obj, path)


def _gist(error: BaseException) -> str:
    # One short line of an error of torch.load: the reason after torch's
    # long "WeightsUnpickler error:" preamble, else the first line that is
    # not torch's advice (to load with weights_only=False, or to allow
    # globals).
    text = re.sub(r'\x1b\[[0-9;]*m', '', str(error))
    if 'WeightsUnpickler error:' in text:
        text = text.split('WeightsUnpickler error:', 1)[1]
    lines = [line.strip() for line in text.splitlines() if line.strip()
             and 'weights_only' not in line
             and not line.strip().startswith('Weights only load failed')]
    text = lines[0] if lines else type(error).__name__
    text = text.split('. Please ')[0]  # torch's advice to allow globals
    return text if len(text) <= 120 else text[:117] + '...'


def _refused(error: BaseException) -> bool:
    # Whether torch.load(weights_only=True) refused a global (a class or
    # function the pickle references), rather than failed to read the file.
    return isinstance(error, pickle.UnpicklingError) and \
        'global' in str(error).lower()


#: Edge types renamed since checkpoints were written, old -> new: the
#: sports relation of players and ball was named "ball", like the node
#: type. :func:`load_checkpoint` renames them in what it reads.
RENAMED_EDGE_TYPES: Dict[Tuple[str, str, str], Tuple[str, str, str]] = {
    ('player', 'ball', 'ball'): ('player', 'ball_link', 'ball'),
    ('ball', 'ball', 'player'): ('ball', 'ball_link', 'player'),
}


def _renamed_rule(rule: Dict[str, Any]) -> Dict[str, Any]:
    # A relation rule's dict with its name renamed when all the edge types
    # of its pairs were renamed (rules of merged relations too).
    rule = dict(rule)
    if 'rules' in rule:
        rule['rules'] = [_renamed_rule(r) for r in rule['rules']]
    types = [(s, rule.get('name'), d) for s, d in rule.get('pairs') or ()]
    if types and all(tuple(et) in RENAMED_EDGE_TYPES for et in types):
        rule['name'] = RENAMED_EDGE_TYPES[tuple(types[0])][1]
    return rule


def _renamed_keys(state: Mapping[str, Any]) -> Dict[str, Any]:
    # State dict keys whose parts name a renamed edge type ("a__r__b").
    names = {'__'.join(old): '__'.join(new)
             for old, new in RENAMED_EDGE_TYPES.items()}
    return {'.'.join(names.get(part, part) for part in key.split('.')):
            value for key, value in state.items()}


def renamed_edge_types(ckpt: Dict[str, Any]) -> Dict[str, Any]:
    r"""A loaded checkpoint with the edge types of
    :data:`RENAMED_EDGE_TYPES` renamed: in the model config, the weights
    (and their int8 scales) and the training protocol's schema; other
    checkpoints are returned as they are."""
    entry = ckpt.get('model')
    config = entry.get('config') if isinstance(entry, dict) else None
    edge_types = config.get('edge_types') if isinstance(config, dict) \
        else None
    if not isinstance(edge_types, (list, tuple)) or not any(
            tuple(et) in RENAMED_EDGE_TYPES for et in edge_types
            if isinstance(et, (list, tuple))):
        return ckpt
    ckpt = dict(ckpt)
    ckpt['model'] = {**entry, 'config': {**config, 'edge_types': [
        list(RENAMED_EDGE_TYPES.get(tuple(et), et)) for et in edge_types]}}
    for key in ('state_dict', 'weight_scales'):
        if isinstance(ckpt.get(key), dict):
            ckpt[key] = _renamed_keys(ckpt[key])
    extra = ckpt.get('extra')
    schema = (extra.get('protocol') or {}).get('schema') \
        if isinstance(extra, dict) else None
    if isinstance(schema, dict) and 'relations' in schema:
        ckpt['extra'] = {**extra, 'protocol': {
            **extra['protocol'], 'schema': {
                **schema, 'relations': [_renamed_rule(r) for r in
                                        schema['relations']]}}}
    return ckpt


def load_checkpoint(path: str) -> Dict[str, Any]:
    r"""Reads a checkpoint with :obj:`weights_only=True`; edge types
    renamed since it was written get their new names
    (:func:`renamed_edge_types`).

    Raises:
        FileNotFoundError: If :obj:`path` does not exist.
        IsADirectoryError: If :obj:`path` is a folder.
        ValueError: In one line naming :obj:`path`, if the file is empty,
            unreadable (e.g. truncated, or not a torch file), holds objects
            that :obj:`weights_only=True` refuses (:obj:`"refused: it
            holds objects other than tensors"`), or is not a dict.
    """
    if os.path.isdir(path):
        raise IsADirectoryError(f'{path}: is a folder, not a checkpoint '
                                f'file')
    if not os.path.isfile(path):
        raise FileNotFoundError(f'{path}: no such checkpoint')
    if os.path.getsize(path) == 0:
        raise ValueError(f'{path}: not a readable checkpoint (the file is '
                         f'empty)')
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            ckpt = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as e:  # one line, never torch's advice to load with
        if _refused(e):     # weights_only=False
            raise ValueError(f'{path}: refused: it holds objects other than '
                             f'tensors and plain data ({_gist(e)})') from e
        raise ValueError(f'{path}: not a readable checkpoint (truncated, or '
                         f'not a torch file: {_gist(e)})') from e
    if not isinstance(ckpt, dict):
        raise ValueError(f'{path}: not a readable checkpoint (it holds a '
                         f'{type(ckpt).__name__}, not a dict)')
    return renamed_edge_types(ckpt)


def model_entry(model: torch.nn.Module) -> Dict[str, Any]:
    r"""What a checkpoint stores to rebuild :obj:`model`: its class name and
    constructor config (:obj:`model.config`)."""
    return {'class': type(model).__name__, 'config': dict(model.config)}


def model_class(entry: Dict[str, Any]) -> type:
    r"""The class a :func:`model_entry` names
    (:func:`metatra_pyg.models.registry.model_class`)."""
    return registry.model_class(entry['class'], 'model class')


#: The most parameters (and buffer entries) a model may have: 10^8, 400 MB
#: of float32, 500 times the package's models. A config past it (e.g. a
#: hidden size of 10^6 in a checkpoint) is an error before anything is
#: allocated.
MAX_MODEL_PARAMETERS = 10**8


def check_model_size(model_cls: type, config: Dict[str, Any]) -> int:
    r"""The parameters and buffer entries of :obj:`model_cls(**config)`,
    counted on the meta device (nothing is allocated).

    Raises:
        ValueError: Past :data:`MAX_MODEL_PARAMETERS`, or when the config
            does not build the model (e.g. a hidden size of 0).
        TypeError: When the config has arguments the class does not take.
    """
    try:
        with torch.device('meta'), warnings.catch_warnings():
            warnings.simplefilter('ignore')  # e.g. zero-element tensors
            model = model_cls(**config)
    except (ValueError, ArithmeticError, RuntimeError) as e:
        raise ValueError(f'the config does not build {model_cls.__name__} '
                         f'({_gist(e)})') from e
    size = sum(t.numel() for t in (*model.parameters(), *model.buffers()))
    if size > MAX_MODEL_PARAMETERS:
        raise ValueError(f'the config makes a {model_cls.__name__} of '
                         f'{size:.3g} parameters, more than the limit of '
                         f'{MAX_MODEL_PARAMETERS:.0e}')
    return size


def model_from_entry(entry: Dict[str, Any]) -> torch.nn.Module:
    r"""Rebuilds a model from :func:`model_entry` (a fresh initialisation;
    :func:`load_model` adds the stored weights), after
    :func:`check_model_size`."""
    cls = model_class(entry)
    check_model_size(cls, entry['config'])
    return cls(**entry['config'])


def state_prefixes(submodules) -> tuple:
    r"""The :obj:`state_dict` key prefixes of the submodules named by the
    dotted names :obj:`submodules`."""
    return tuple(f'{name}.' for name in submodules or ())


def load_model(path: str) -> torch.nn.Module:
    r"""The model stored in a checkpoint, with its weights, in eval mode.

    Raises:
        ValueError: In one line naming :obj:`path`, besides the errors of
            :func:`load_checkpoint`, when the file is not a model checkpoint
            of this library (no :obj:`model` or :obj:`state_dict` entry), or
            its config or weights do not build the model.
    """
    ckpt = load_checkpoint(path)
    entry = ckpt.get('model')
    if not isinstance(entry, dict) or not isinstance(
            entry.get('class'), str) or not isinstance(
                entry.get('config'), dict) or not isinstance(
                    ckpt.get('state_dict'), dict):
        raise ValueError(f'{path}: not a model checkpoint of metatra-pyg '
                         f'(it needs the entries "model" with "class" and '
                         f'"config", and "state_dict")')
    try:
        model = model_from_entry(entry)
    except TypeError as e:
        raise ValueError(f'{path}: the stored config does not build '
                         f'{entry["class"]} ({_gist(e)})') from e
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from e
    try:
        load_weights(model, ckpt)
    except (RuntimeError, TypeError, KeyError) as e:
        raise ValueError(f'{path}: the stored weights do not fit '
                         f'{entry["class"]} ({_gist(e)})') from e
    return model.eval()


def load_weights(model: torch.nn.Module, ckpt: Mapping[str, Any]) -> None:
    r"""Loads the weights of a loaded checkpoint into :obj:`model`
    (:func:`checkpoint_weights`). An inference-only checkpoint (see
    :func:`export_checkpoint`) may lack exactly the submodules it names
    under :obj:`inference_only`; they keep :obj:`model`'s values.

    Raises:
        RuntimeError: When a weight is missing (outside those submodules),
            unexpected or of another shape.
    """
    omitted = state_prefixes(ckpt.get('inference_only'))
    missing, unexpected = model.load_state_dict(checkpoint_weights(ckpt),
                                                strict=not omitted)
    missing = [key for key in missing if not key.startswith(omitted)]
    if missing or unexpected:
        raise RuntimeError(f'missing weights {missing[:3]}, unexpected '
                           f'weights {unexpected[:3]}')


def checkpoint_weights(ckpt: Mapping[str, Any]) -> Dict[str, torch.Tensor]:
    r"""The :obj:`state_dict` of a loaded checkpoint, with the int8 weights
    of an :func:`export_checkpoint` to :obj:`torch.int8` multiplied back by
    their per-row scales (float32); other entries as stored (loading them
    into a model casts float16 to its dtype).

    Raises:
        KeyError: When a scale names no weight.
    """
    state = dict(ckpt['state_dict'])
    for key, scale in (ckpt.get('weight_scales') or {}).items():
        state[key] = state[key].float() * scale.float()
    return state


def checkpoint_protocol(path: str) -> TrainingProtocol:
    r"""The training protocol stored in a checkpoint."""
    extra = load_checkpoint(path).get('extra', {})
    if 'protocol' not in extra:
        raise ValueError(f'{path}: the checkpoint does not store its '
                         'training protocol (schema, dt, unit); pass it '
                         'explicitly')
    return TrainingProtocol.from_dict(extra['protocol'])
