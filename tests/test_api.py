r"""The Python API as the README writes it: lazy top-level exports, model
names accepted by :func:`metatra_pyg.apps.predict.load_model` and
:meth:`from_pretrained`, and dataset roots that default like the command
line's."""
import os.path as osp
import subprocess
import sys

import pytest

import metatra_pyg
from metatra_pyg.datasets import (ETHUCY, SyntheticCrowds, TrajectoryDataset,
                                  registry)
from metatra_pyg.models import LSTMCVAE, MetaTra
from metatra_pyg.apps.predict import load_model
from metatra_pyg.apps.pretrained import UnknownModelError

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))


def test_import_is_cheap():
    code = ('import sys, metatra_pyg; '
            'print(sorted(m for m in ("torch", "torch_geometric", "numpy") '
            'if m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, text=True,
                         capture_output=True, check=True).stdout
    assert out.strip() == '[]'


@pytest.mark.parametrize('name', sorted(metatra_pyg.LAZY_EXPORTS))
def test_every_lazy_export_resolves(name):
    module = __import__(metatra_pyg.LAZY_EXPORTS[name], fromlist=[name])
    assert getattr(metatra_pyg, name) is getattr(module, name)
    assert name in dir(metatra_pyg)


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match='no_such_name'):
        metatra_pyg.no_such_name


def test_load_model_and_from_pretrained_take_names():
    model = load_model('eth_ucy/eth')
    assert isinstance(model, MetaTra) and not model.training
    again = MetaTra.from_pretrained('eth_ucy/eth')
    for (k, a), b in zip(model.state_dict().items(),
                         again.state_dict().values()):
        assert (a == b).all(), k
    with pytest.raises(ValueError, match='not a LSTMCVAE'):
        LSTMCVAE.from_pretrained('eth_ucy/eth')
    with pytest.raises(UnknownModelError, match='eth_ucy/nope'):
        load_model('eth_ucy/nope')


def test_dataset_root_defaults_like_the_command_line(tmp_path, monkeypatch):
    monkeypatch.setenv('METATRA_DATA', str(tmp_path / 'data'))
    assert ETHUCY.default_root() == str(tmp_path / 'data' / 'eth_ucy')
    assert registry.default_root('sdd_all') == str(tmp_path / 'data' / 'sdd')
    monkeypatch.delenv('METATRA_DATA')
    monkeypatch.setenv('METATRA_CACHE', str(tmp_path / 'cache'))
    assert ETHUCY.default_root() == str(tmp_path / 'cache' / 'datasets' /
                                        'eth_ucy')
    data = SyntheticCrowds(split='test', target='erratic',
                           frames_per_split={'train': 40, 'val': 40,
                                             'test': 40})
    assert data.root == str(tmp_path / 'cache' / 'datasets' / 'synthetic')
    assert osp.isdir(data.processed_dir) and len(data) > 0


def test_every_registered_dataset_names_its_folder():
    for name in registry.DATASETS:
        assert registry.dataset_class(name).data_folder, name
    with pytest.raises(ValueError, match='TrajectoryDataset has no '
                       'data_folder; give its root'):
        TrajectoryDataset.default_root()
