r"""Compact copies of checkpoints: float16 or int8 weights (per-row
scales), optionally without the training-only submodules."""
import torch

from metatra_pyg.engine.checkpoint import (load_checkpoint, model_class,
                                           save_checkpoint, state_prefixes)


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
    prefixes = state_prefixes(ckpt.get('inference_only'))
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
