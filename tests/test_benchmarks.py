r"""The benchmarks are a package whose modules import (``python -m
benchmarks.<name>``), and the committed checkpoints keep to the contents and
size budget of ``benchmarks/README.md``."""
import glob
import importlib
import os
import os.path as osp

import pytest
import torch

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
BENCHMARKS = osp.join(ROOT, 'benchmarks')
CHECKPOINTS = sorted(glob.glob(osp.join(BENCHMARKS, 'checkpoints', '*')))
MiB = 1 << 20
#: The budget of benchmarks/README.md.
PER_BENCHMARK = 20 * MiB
PER_CHECKPOINT = 1.5 * MiB
#: The top-level keys of a weights-only ERM or MGTP checkpoint.
ERM_KEYS = {'model', 'state_dict', 'extra', 'history', 'train_config',
            'epoch', 'weights_dtype'}
MGTP_KEYS = {'model', 'state_dict', 'extra', 'history', 'mgtp_config',
             'outer_step'}


@pytest.mark.parametrize('name', sorted(
    f[:-3] for f in os.listdir(BENCHMARKS)
    if f.endswith('.py') and f != '__init__.py'))
def test_every_benchmark_imports_as_a_module(name):
    module = importlib.import_module(f'benchmarks.{name}')
    assert module.__doc__  # what it measures and its command line


def test_no_benchmark_imports_another_by_file_name():
    for path in glob.glob(osp.join(BENCHMARKS, '*.py')):
        with open(path) as f:
            lines = [line for line in f if line.startswith(('from ',
                                                            'import '))]
        local = [line for line in lines
                 if line.split()[1].split('.')[0] in
                 {osp.basename(p)[:-3] for p in
                  glob.glob(osp.join(BENCHMARKS, '*.py'))}]
        assert not local, (path, local)


def test_committed_checkpoints_keep_to_the_size_budget():
    assert CHECKPOINTS
    for folder in CHECKPOINTS:
        sizes = [osp.getsize(p) for p in glob.glob(osp.join(folder, '*.pt'))]
        assert sizes and max(sizes) <= PER_CHECKPOINT, folder
        assert sum(sizes) <= PER_BENCHMARK, folder


@pytest.mark.slow  # reads all 161 checkpoints (about 13 s on 2 cores)
def test_committed_checkpoints_are_weights_only():
    for path in glob.glob(osp.join(BENCHMARKS, 'checkpoints', '*', '*.pt')):
        payload = torch.load(path, map_location='cpu', weights_only=True,
                             mmap=True)
        keys = set(payload)
        assert keys <= ERM_KEYS or keys <= MGTP_KEYS, (path, sorted(keys))
        assert {'model', 'state_dict', 'extra'} <= keys, path
        assert all(torch.is_tensor(v)
                   for v in payload['state_dict'].values()), path
