import os
import os.path as osp

import pytest


@pytest.fixture(scope='session')
def data_root() -> str:
    """The staged real data (``$METATRA_DATA``); tests using it are skipped
    when it is not set, and fail when it is set but missing."""
    root = os.environ.get('METATRA_DATA')
    if not root:
        pytest.skip('METATRA_DATA is not set')
    assert osp.isdir(root), f'METATRA_DATA={root} is not a folder'
    return root


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    # Processed caches of read-only roots go to a per-session temp folder.
    monkeypatch.setenv('METATRA_CACHE',
                       str(tmp_path_factory.getbasetemp() / 'cache'))
