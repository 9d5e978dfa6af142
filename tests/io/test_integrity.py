import json
import os
import os.path as osp
import re

import pytest

from metatra_pyg.data import TrackFormatError
from metatra_pyg.io import integrity
from metatra_pyg.io.integrity import load_checksums, verify_checksums

TABLES = osp.join(osp.dirname(integrity.__file__), 'checksums')


def test_every_table_is_package_data_of_sha256_hex():
    names = sorted(f[:-5] for f in os.listdir(TABLES) if f.endswith('.json'))
    assert names == ['eth_ucy', 'metrica_games', 'metrica_staged',
                     'nba_clips', 'nba_staged', 'sdd']
    for name in names:
        table = load_checksums(name)
        assert table and all(re.fullmatch('[0-9a-f]{64}', h)
                             for h in table.values())
    with open(osp.join(osp.dirname(TABLES), '..', '..',
                       'pyproject.toml')) as f:
        assert 'io/checksums/*.json' in f.read()


def test_load_checksums_keeps_file_order_and_gives_a_fresh_dict():
    table = load_checksums('eth_ucy')
    with open(osp.join(TABLES, 'eth_ucy.json')) as f:
        assert list(table) == list(json.load(f))
    table.clear()
    assert len(load_checksums('eth_ucy')) == 24


def test_verify_checksums_names_the_file(tmp_path):
    (tmp_path / 'a.txt').write_text('a')
    digest = integrity.sha256_of(str(tmp_path / 'a.txt'))
    verify_checksums(str(tmp_path), {'a.txt': digest})
    with pytest.raises(TrackFormatError, match='a.txt: sha256 mismatch'):
        verify_checksums(str(tmp_path), {'a.txt': '0' * 64})
    with pytest.raises(TrackFormatError, match='b.txt: file is missing'):
        verify_checksums(str(tmp_path), {'b.txt': digest})
