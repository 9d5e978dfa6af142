import pytest
import torch

from metatra_pyg.device import (device_generator, module_device,
                                optional_device, resolve_device)
from metatra_pyg.models.baselines import ConstantVelocity

CUDA = torch.cuda.is_available()


@pytest.mark.parametrize('name', ['cpu', 'CPU', ' cpu ', None,
                                  torch.device('cpu')])
def test_cpu_names(name):
    assert resolve_device(name) == torch.device('cpu')


def test_auto_is_a_gpu_when_there_is_one():
    assert resolve_device('auto').type == ('cuda' if CUDA else 'cpu')


@pytest.mark.parametrize('name', ['tpu', 'cuda:x', 'cpu:0', 'gpu', '',
                                  'cuda:-1'])
def test_unknown_names_are_one_line_errors(name):
    with pytest.raises(ValueError, match='expected one of cpu, cuda, auto '
                       'or cuda:N') as e:
        resolve_device(name)
    assert '\n' not in str(e.value)


@pytest.mark.skipif(CUDA, reason='needs a machine without CUDA')
@pytest.mark.parametrize('name', ['cuda', 'cuda:0', 'CUDA:1'])
def test_cuda_without_cuda_is_an_error(name):
    with pytest.raises(ValueError, match='CUDA is not available'):
        resolve_device(name)


@pytest.mark.skipif(not CUDA, reason='needs CUDA')
def test_cuda_beyond_the_gpus_is_an_error():
    with pytest.raises(ValueError, match='GPU'):
        resolve_device(f'cuda:{torch.cuda.device_count()}')
    assert resolve_device('cuda:0') == torch.device('cuda', 0)


def test_module_device_and_generator():
    assert module_device(torch.nn.Linear(2, 2)) == torch.device('cpu')
    assert module_device(ConstantVelocity(12)) == torch.device('cpu')
    assert module_device(object()) == torch.device('cpu')
    assert optional_device(None, torch.nn.Linear(2, 2)).type == 'cpu'
    a = torch.randn(3, generator=device_generator(torch.device('cpu'), 4))
    b = torch.randn(3, generator=torch.Generator().manual_seed(4))
    assert torch.equal(a, b)  # the CPU stream of before
