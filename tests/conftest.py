import os
import os.path as osp

import pytest

from metatra_pyg.datasets import SyntheticCrowds


@pytest.fixture(scope='session')
def data_root() -> str:
    """The staged real data (``$METATRA_DATA``); tests using it are skipped
    when it is not set, and fail when it is set but missing. They are
    marked ``data`` (see :func:`pytest_collection_modifyitems`)."""
    root = os.environ.get('METATRA_DATA')
    if not root:
        pytest.skip('METATRA_DATA is not set')
    assert osp.isdir(root), f'METATRA_DATA={root} is not a folder'
    return root


def pytest_collection_modifyitems(config, items):
    # Every test that reads the staged real data (through data_root, also
    # via another fixture) carries the "data" marker: -m "not data" leaves
    # them all out.
    for item in items:
        if 'data_root' in getattr(item, 'fixturenames', ()):
            item.add_marker(pytest.mark.data)


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    # Processed caches of read-only roots go to a per-session temp folder.
    monkeypatch.setenv('METATRA_CACHE',
                       str(tmp_path_factory.getbasetemp() / 'cache'))


#: Small leave-one-domain-out split of the synthetic crowds: four source
#: domains, the target domain 'plaza'.
CROWDS = dict(frames_per_split={'train': 60, 'val': 30, 'test': 30},
              obs_len=4, pred_len=3)
TARGET = 'plaza'


@pytest.fixture(scope='session')
def crowds_kwargs():
    r"""The keyword arguments of :obj:`crowds`."""
    return dict(CROWDS)


@pytest.fixture(scope='session')
def crowds_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp('crowds'))


@pytest.fixture(scope='session')
def crowds(crowds_root, crowds_kwargs):
    r"""(source_train, source_val, target_test) of the fold 'plaza'."""
    return SyntheticCrowds.leave_one_domain_out(TARGET, crowds_root,
                                                **crowds_kwargs)
