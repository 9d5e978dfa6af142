import gzip

import numpy as np
import pytest

from metatra_pyg.data import TrackFormatError
from metatra_pyg.io.text import integer_ids, parse_table, read_lines


def test_read_lines_plain_gzip_crlf_and_blank(tmp_path):
    text = '1 2\r\n\r\n3 4\n'
    (tmp_path / 'a.txt').write_bytes(text.encode())
    (tmp_path / 'a.txt.gz').write_bytes(gzip.compress(text.encode()))
    for name in ('a.txt', 'a.txt.gz'):
        assert read_lines(str(tmp_path / name)) == [(1, '1 2'), (3, '3 4')]


def test_read_lines_names_where_a_truncated_gzip_stops(tmp_path):
    path = tmp_path / 'a.txt.gz'
    path.write_bytes(gzip.compress(
        ''.join(f'{i} {i}\n' for i in range(5000)).encode()))
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(TrackFormatError, match='truncated') as e:
        read_lines(str(path))
    assert e.value.path == str(path) and e.value.line > 1000
    with pytest.raises(TrackFormatError, match='file is missing'):
        read_lines(str(tmp_path / 'gone.txt'))


def test_parse_table_and_integer_ids():
    lines = [(1, '0 7 1.5 a'), (4, '10 8 2.5 "b"')]
    cols, line = parse_table(lines, 'f.txt', ('frame', 'agent', 'x', 'tag'),
                             text_columns=('tag', ))
    assert cols['x'].tolist() == [1.5, 2.5] and line.tolist() == [1, 4]
    assert cols['tag'].tolist() == ['a', 'b']
    assert integer_ids(cols['agent'], 'id', 'f.txt', line).tolist() == [7, 8]
    with pytest.raises(TrackFormatError, match='f.txt:4: id 8.5 is not an'):
        integer_ids(np.array([7.0, 8.5]), 'id', 'f.txt', line)
    with pytest.raises(TrackFormatError, match='f.txt:4: expected 4 fields'):
        parse_table(lines[:1] + [(4, '10 8 2.5')], 'f.txt',
                    ('frame', 'agent', 'x', 'tag'))
    with pytest.raises(TrackFormatError, match="f.txt:4: x 'y' is not a"):
        parse_table([(1, '0 1'), (4, '0 y')], 'f.txt', ('frame', 'x'))
