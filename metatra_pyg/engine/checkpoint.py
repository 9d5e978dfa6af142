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
import importlib
import json
import math
import os
import pickle
import re
import warnings
from dataclasses import dataclass
from typing import (Any, Callable, Dict, Mapping, Optional, Sequence, Tuple)

from filelock import FileLock, Timeout
import torch

# Re-exported: the atomic file helpers were defined here first.
from metatra_pyg.atomic import (atomic_save, atomic_write,  # noqa: F401
                                remove_temp_files, temp_path)
from metatra_pyg.data import SceneSchema

#: Where model classes named in checkpoints are looked up.
MODEL_MODULES = ('metatra_pyg.models', )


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
    r"""The class a :func:`model_entry` names, looked up in
    :data:`MODEL_MODULES`."""
    for name in MODEL_MODULES:
        module = importlib.import_module(name)
        if hasattr(module, entry['class']):
            return getattr(module, entry['class'])
    raise ValueError(f'unknown model class {entry["class"]!r}')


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


def _prefixes(submodules) -> tuple:
    # The state_dict key prefixes of submodules named by dotted names.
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
    omitted = _prefixes(ckpt.get('inference_only'))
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


def quantize_rows(weight: torch.Tensor) -> tuple:
    r"""Symmetric int8 quantization per row (first axis) of a weight of at
    least two dimensions.

    Returns:
        (Tensor, Tensor): :obj:`q` (int8, :obj:`weight`'s shape, in
        :obj:`[-127, 127]`) and :obj:`scale` (float16, shape
        :obj:`[rows, 1, ...]`) with :obj:`weight ~ q * scale`, the error of
        an entry at most half its row's scale (plus the float16 rounding of
        the scale).
    """
    w = weight.detach().float()
    dims = tuple(range(1, w.dim()))
    scale = (w.abs().amax(dim=dims, keepdim=True) / 127).half()
    safe = scale.float().clamp_min(torch.finfo(torch.float32).tiny)
    q = (w / safe).round().clamp(-127, 127).to(torch.int8)
    return q, scale


@dataclass(frozen=True)
class TrainingProtocol:
    r"""What scenes of new tracks must share with a model's training data.

    Training stores it in the checkpoint (:obj:`extra['protocol']`, see
    :func:`~metatra_pyg.apps.experiment.train_fold`), so a checkpoint alone
    says how to turn a user's tracks into scenes
    (:func:`~metatra_pyg.apps.predict.predict_tracks`).

    Args:
        schema (SceneSchema): Node types and relation rules.
        dt (float): Seconds per step.
        unit (str): Unit of the coordinates.
    """
    schema: SceneSchema
    dt: float
    unit: str

    @classmethod
    def of(cls, dataset) -> 'TrainingProtocol':
        r"""The protocol of a :class:`~metatra_pyg.datasets.TrajectoryDataset`
        (its schema and the step and unit of its scenes)."""
        first = dataset[0]
        return cls(dataset.schema, float(first.dt), first.unit)

    def to_dict(self) -> Dict:
        r"""A JSON-able dict (see :meth:`from_dict`)."""
        return {'schema': self.schema.to_dict(), 'dt': self.dt,
                'unit': self.unit}

    @classmethod
    def from_dict(cls, entry: Mapping) -> 'TrainingProtocol':
        return cls(SceneSchema.from_dict(entry['schema']), float(entry['dt']),
                   entry['unit'])


def checkpoint_protocol(path: str) -> TrainingProtocol:
    r"""The training protocol stored in a checkpoint."""
    extra = load_checkpoint(path).get('extra', {})
    if 'protocol' not in extra:
        raise ValueError(f'{path}: the checkpoint does not store its '
                         'training protocol (schema, dt, unit); pass it '
                         'explicitly')
    return TrainingProtocol.from_dict(extra['protocol'])


def export_checkpoint(src: str, dst: str,
                      dtype: torch.dtype = torch.float16,
                      inference_only: bool = False) -> None:
    r"""Writes a compact copy of checkpoint :obj:`src` to :obj:`dst`: the
    same entries with the floating-point weights stored as :obj:`dtype`.
    Half precision halves a committed benchmark's size; :obj:`torch.int8`
    quarters it: every weight of two or more dimensions is stored as int8
    with a float16 scale per row (:func:`quantize_rows`, the scales under
    :obj:`weight_scales`), the other floating-point entries (biases, norms)
    as float16. :func:`load_model` turns them back into the model's float32
    parameters, so figures computed from :obj:`dst` reproduce exactly from
    :obj:`dst`; they differ from those of :obj:`src` by the rounding of the
    weights.

    With :obj:`inference_only`, the submodules that the model class names in
    :obj:`training_only` (e.g. the posterior encoder of
    :class:`~metatra_pyg.models.MetaTra`, a quarter of its weights) are left
    out and listed under :obj:`inference_only`: the copy predicts and
    encodes exactly as a full one, but it cannot start a training run
    (:func:`~metatra_pyg.apps.experiment.load_initial_weights` refuses it)."""
    ckpt = load_checkpoint(src)
    if inference_only and not ckpt.get('inference_only'):
        ckpt['inference_only'] = list(getattr(model_class(ckpt['model']),
                                              'training_only', ()))
    prefixes = _prefixes(ckpt.get('inference_only'))
    state, scales = {}, {}
    for key, value in ckpt['state_dict'].items():
        if prefixes and key.startswith(prefixes):
            continue
        if not value.is_floating_point():
            state[key] = value
        elif dtype == torch.int8 and value.dim() >= 2:
            state[key], scales[key] = quantize_rows(value)
        elif dtype == torch.int8:
            state[key] = value.to(torch.float16)
        else:
            state[key] = value.to(dtype)
    ckpt['state_dict'] = state
    if scales:
        ckpt['weight_scales'] = scales
    ckpt['weights_dtype'] = str(dtype).replace('torch.', '')
    save_checkpoint(ckpt, dst)


def _limit(value: Any) -> float:
    # A limit of a training config, 0 (or None) meaning none.
    return math.inf if not value else float(value)


def grown_limits(stored: Any, config: Dict[str, Any],
                 extendable: Sequence[str], where: str) -> Optional[str]:
    r"""What grew from the training config :obj:`stored` of a checkpoint
    to :obj:`config` (e.g. :obj:`"epochs 10 -> 20"`), or :obj:`None` when
    they are the same.

    Raises:
        ValueError: Naming :obj:`where`, when they differ otherwise than by
            a larger value of the limits :obj:`extendable` (0 meaning
            none).
    """
    if stored == config:
        return None
    stored = stored if isinstance(stored, dict) else {}
    keys = sorted(set(stored) | set(config))
    changed = [k for k in keys if stored.get(k) != config.get(k)]
    bad = [k for k in changed if k not in extendable or
           _limit(config.get(k)) < _limit(stored.get(k))]
    if bad:
        grow = (f'only a larger {" or ".join(extendable)} extends a run; '
                if extendable else '')
        diff = ', '.join(f'{k} {stored.get(k)!r} -> {config.get(k)!r}'
                         for k in bad)
        raise ValueError(f'{where} was written with another training config '
                         f'({diff}); {grow}use a new output folder')
    return ', '.join(f'{k} {stored.get(k)} -> {config.get(k)}'
                     for k in changed)


class ResumableRun:
    r"""The checkpoints of a training run that can be killed and resumed:
    :obj:`last.pt` after every step (weights, optimizer, RNG state,
    history), :obj:`best.pt` whenever the validation minADE improves, and
    :obj:`history.json` (the records so far) after every step and at the
    end. Shared by ERM and MGTP training. From
    :meth:`resume` to :meth:`finish` the writing process holds the folder's
    :obj:`run.lock`: a second process resuming the same folder meanwhile
    gets :obj:`RuntimeError` instead of training it twice.

    Args:
        out_dir (str): The run folder.
        model (torch.nn.Module): The model being trained.
        optimizer (torch.optim.Optimizer): Its optimizer.
        config_key (str): Checkpoint key of the training config.
        config (Dict): The training config (JSON-able); resuming a run of
            another config raises :obj:`ValueError`.
        step_key (str): Checkpoint key of the last finished step.
        step_name (str): What a step is (:obj:`"epoch"`, :obj:`"step"`):
            the history lists :obj:`<step_name>s` and
            :obj:`best_<step_name>`.
        extra (Dict, optional): JSON-able facts stored in the checkpoints.
        scheduler (optional): A learning-rate scheduler to checkpoint.
        is_main (bool): Whether this process writes (one of several
            distributed processes writes).
        share (Callable, optional): Gives every process the main process's
            value (e.g.
            :meth:`~metatra_pyg.engine.work_groups.WorkGroup.share`): then
            only the main process reads :obj:`last.pt` on resume and sends it
            to the others. By default every process reads it.
        extendable (Sequence[str]): Limits of :obj:`config` (e.g. the
            number of epochs, the CPU budget; 0 meaning none) that may grow
            on resume, so that a finished run can be extended; after
            :meth:`resume`, :obj:`extended` says what grew (else
            :obj:`None`). Any other difference raises :obj:`ValueError`.
    """
    def __init__(self, out_dir: str, model: torch.nn.Module, optimizer,
                 config_key: str, config: Dict[str, Any], step_key: str,
                 step_name: str, extra: Optional[Dict] = None,
                 scheduler=None, is_main: bool = True,
                 share: Optional[Callable[[Any], Any]] = None,
                 extendable: Sequence[str] = ()) -> None:
        self.out_dir = out_dir
        self.model, self.optimizer, self.scheduler = model, optimizer, \
            scheduler
        self.config_key, self.config, self.step_key = config_key, config, \
            step_key
        self.extra = dict(extra or {})
        self.is_main = is_main
        self.share = share
        self.extendable = tuple(extendable)
        self.extended: Optional[str] = None
        self.last_path = os.path.join(out_dir, 'last.pt')
        self.best_path = os.path.join(out_dir, 'best.pt')
        self.steps, self.best = f'{step_name}s', f'best_{step_name}'
        self.history: Dict[str, Any] = {self.steps: [], self.best: None,
                                        'best_val_minADE': None}
        self._lock: Optional[FileLock] = None

    def _claim(self) -> None:
        r"""Holds the run folder's :obj:`run.lock` until :meth:`finish` (or
        the end of the process), so that two processes never train the same
        folder at once."""
        self._lock = FileLock(os.path.join(self.out_dir, 'run.lock'))
        try:
            self._lock.acquire(timeout=0)
        except Timeout:
            self._lock = None
            raise RuntimeError(
                f'{self.out_dir} is being trained by another process (its '
                f'run.lock is held); wait for it or use another output '
                f'folder') from None

    def resume(self) -> int:
        r"""Loads :obj:`last.pt` when there is one and returns the index of
        the next step (0 for a new run). The temporary files of checkpoint
        writes that a kill interrupted are removed first."""
        if self.is_main:
            self._claim()
            for path in (self.last_path, self.best_path):
                remove_temp_files(path)
        read = self.share is None or self.is_main
        ckpt = (load_checkpoint(self.last_path) if read and
                os.path.isfile(self.last_path) else None)
        if self.share is not None:
            ckpt = self.share(ckpt)
        if ckpt is None:
            return 0
        self.extended = grown_limits(ckpt.get(self.config_key), self.config,
                                     self.extendable, self.last_path)
        self.model.load_state_dict(ckpt['state_dict'])
        self.optimizer.load_state_dict(ckpt['optimizer'])
        if self.scheduler is not None:
            self.scheduler.load_state_dict(ckpt['scheduler'])
        torch.set_rng_state(ckpt['rng_state'])
        self.history = json.loads(ckpt['history'])
        return ckpt[self.step_key] + 1

    def _entry(self, step: int) -> Dict[str, Any]:
        return {'model': model_entry(self.model),
                'state_dict': {k: v.cpu() for k, v in
                               self.model.state_dict().items()},
                self.config_key: self.config, self.step_key: step,
                'extra': self.extra, 'history': json.dumps(self.history)}

    def record(self, step: int, record: Dict[str, Any],
               val: Optional[Dict] = None) -> None:
        r"""Adds the record of finished step :obj:`step` (0-based) with its
        validation figures, if any; writes :obj:`best.pt` on a new best and
        :obj:`last.pt` always."""
        if val is not None:
            record['val_minADE'], record['val_minFDE'] = (val['minADE'],
                                                          val['minFDE'])
            best = self.history['best_val_minADE']
            if best is None or val['minADE'] < best:
                self.history[self.best] = step + 1
                self.history['best_val_minADE'] = val['minADE']
                if self.is_main:
                    save_checkpoint(self._entry(step), self.best_path)
        self.history[self.steps].append(record)
        if self.is_main:
            self._write_history()
            ckpt = self._entry(step)
            ckpt.update(optimizer=self.optimizer.state_dict(),
                        rng_state=torch.get_rng_state())
            if self.scheduler is not None:
                ckpt['scheduler'] = self.scheduler.state_dict()
            save_checkpoint(ckpt, self.last_path)

    def _write_history(self) -> None:
        text = json.dumps(self.history, indent=1).encode()
        atomic_write(os.path.join(self.out_dir, 'history.json'),
                     lambda f: f.write(text))

    def finish(self) -> Dict[str, Any]:
        r"""Writes :obj:`history.json` and returns the history."""
        if self.is_main:
            self._write_history()
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        return self.history
