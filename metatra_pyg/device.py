r"""Which device a command runs on: :func:`resolve_device` turns a name
(``cpu``, ``cuda``, ``cuda:N`` or ``auto``) into a :class:`torch.device`,
with a one-line error for a name torch does not know or a GPU that is not
there, and :func:`module_device` says where a model's weights are."""
from typing import Optional, Union

import torch

#: The device names :func:`resolve_device` takes (besides ``cuda:N``).
DEVICE_NAMES = ('cpu', 'cuda', 'auto')


def resolve_device(name: Union[str, torch.device, None]) -> torch.device:
    r"""The device of :obj:`name`.

    Args:
        name (str or torch.device, optional): :obj:`"cpu"`, :obj:`"cuda"`
            (the current GPU), :obj:`"cuda:N"`, or :obj:`"auto"` (the GPU
            when CUDA is available, else the CPU); :obj:`None` is the CPU.

    Raises:
        ValueError: In one line, for another name, or a CUDA device when
            CUDA is not available or the machine has fewer GPUs.
    """
    if name is None:
        return torch.device('cpu')
    if isinstance(name, torch.device):
        name = str(name)
    text = name.strip().lower()
    if text == 'auto':
        text = 'cuda' if torch.cuda.is_available() else 'cpu'
    kind, _, index = text.partition(':')
    if kind not in ('cpu', 'cuda') or (index and not index.isdigit()) or (
            kind == 'cpu' and index):
        raise ValueError(f'device {name!r}: expected one of '
                         f'{", ".join(DEVICE_NAMES)} or cuda:N')
    if kind == 'cpu':
        return torch.device('cpu')
    if not torch.cuda.is_available():
        why = ('this torch build has no CUDA' if torch.version.cuda is None
               else 'no GPU is visible')
        raise ValueError(f'device {name!r}: CUDA is not available ({why});'
                         f' use cpu')
    count = torch.cuda.device_count()
    if index and int(index) >= count:
        raise ValueError(f'device {name!r}: this machine has {count} GPU(s)'
                         f' (cuda:0 to cuda:{count - 1})')
    return torch.device('cuda', int(index) if index else
                        torch.cuda.current_device())


def module_device(module: object) -> torch.device:
    r"""The device of the first parameter (or buffer) of :obj:`module`; the
    CPU for anything without (e.g. the baselines)."""
    if isinstance(module, torch.nn.Module):
        for tensor in module.parameters():
            return tensor.device
        for tensor in module.buffers():
            return tensor.device
    return torch.device('cpu')


def device_generator(device: torch.device, seed: int) -> torch.Generator:
    r"""A random generator on :obj:`device` seeded with :obj:`seed` (CUDA
    sampling needs a CUDA generator; its stream differs from the CPU's)."""
    return torch.Generator(device=device).manual_seed(seed)


def optional_device(name: Optional[Union[str, torch.device]],
                    module: object) -> torch.device:
    r""":func:`resolve_device` of :obj:`name`, or the device of
    :obj:`module` (:func:`module_device`) when :obj:`name` is
    :obj:`None`."""
    return module_device(module) if name is None else resolve_device(name)
