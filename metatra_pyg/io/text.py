r"""Delimited text as the readers take it: :func:`read_lines` (plain or gzip
text, errors located at a line), :func:`parse_table` (named columns) and
:func:`integer_ids`."""
import gzip
import os.path as osp
import zlib
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from metatra_pyg.atomic import special_file_kind
from metatra_pyg.data import TrackFormatError

#: The most text (decompressed) :func:`read_lines` reads from one file:
#: 256 MiB, eight times the largest staged track table, so that a small
#: gzip file that expands to gigabytes is an error, not a full memory.
MAX_TEXT_BYTES = 256 * 2**20

#: The largest magnitude of an integer id that float64 columns (and the
#: prediction CSV) keep exactly: :math:`2^{53}`.
MAX_EXACT_INTEGER = 2**53


def read_lines(path: str, max_bytes: Optional[int] = None
               ) -> List[Tuple[int, str]]:
    r"""The non-blank lines of a text file, gzip-compressed when its name
    ends in :obj:`.gz`.

    Args:
        path (str): The file.
        max_bytes (int, optional): The most (decompressed) text to read
            (default: :data:`MAX_TEXT_BYTES`).

    Returns:
        List[Tuple[int, str]]: :obj:`(line number, text)` pairs (1-based,
        without the line break; CRLF and LF both work).

    Raises:
        TrackFormatError: If the file is missing or not a regular file (a
            FIFO, a device), the gzip stream is truncated or corrupt, a
            line is not UTF-8, or there is more than :obj:`max_bytes` of
            text; the error names the line where reading stopped.
    """
    if osp.isdir(path):
        raise TrackFormatError('is a folder, not a file', path)
    kind = special_file_kind(path)
    if kind is not None:
        raise TrackFormatError(f'is {kind}, not a regular file', path)
    if not osp.isfile(path):
        raise TrackFormatError('file is missing', path)
    opener = gzip.open if path.endswith('.gz') else open
    max_bytes = MAX_TEXT_BYTES if max_bytes is None else max_bytes
    lines: List[Tuple[int, str]] = []
    number, size = 0, 0
    try:
        with opener(path, 'rt', encoding='utf-8', newline=None) as f:
            for number, text in enumerate(f, start=1):
                size += len(text)
                if size > max_bytes:
                    raise TrackFormatError(
                        f'more than {max_bytes / 2**20:g} MiB of text '
                        f'(decompressed); split the file', path, number)
                text = text.rstrip('\n')
                if text.strip():
                    lines.append((number, text))
    except (EOFError, gzip.BadGzipFile, zlib.error) as e:
        raise TrackFormatError(f'gzip stream is truncated or corrupt ({e})',
                               path, number + 1) from e
    except UnicodeDecodeError as e:
        # Text mode decodes ahead of the line it returns: find the line.
        raise TrackFormatError(f'not UTF-8 text ({e.reason})', path,
                               _undecodable_line(path, opener)
                               or number + 1) from e
    return lines


def _undecodable_line(path: str, opener) -> Optional[int]:
    # The 1-based number of the first line of the file that is not UTF-8.
    try:
        with opener(path, 'rb') as f:
            data = f.read()
    except (OSError, EOFError, zlib.error):
        return None
    for number, line in enumerate(data.splitlines(), start=1):
        try:
            line.decode('utf-8')
        except UnicodeDecodeError:
            return number
    return None


def parse_table(lines: Sequence[Tuple[int, str]], path: str,
                columns: Sequence[Optional[str]],
                delimiter: Optional[str] = None,
                text_columns: Sequence[str] = ()
                ) -> Tuple[Dict[str, np.ndarray], np.ndarray]:
    r"""Splits lines into named columns.

    Args:
        lines (Sequence[Tuple[int, str]]): :obj:`(line number, text)` pairs,
            as :func:`read_lines` returns them.
        path (str): The file, for error messages.
        columns (Sequence[str or None]): The name of every field of a row, in
            order; :obj:`None` skips a field.
        delimiter (str, optional): Field separator; :obj:`None` splits on
            any run of whitespace.
        text_columns (Sequence[str]): Named columns kept as strings (with
            surrounding spaces and double quotes stripped); all other named
            columns must be numbers.

    Returns:
        Tuple[Dict[str, np.ndarray], np.ndarray]: Each named column, shape
        :obj:`[R]` (float64, or str for :obj:`text_columns`), and the line
        number of each row, shape :obj:`[R]`.

    Raises:
        TrackFormatError: On a row with the wrong number of fields or a
            field that is not a number, naming the line.
    """
    texts = [text for _, text in lines]
    line = np.array([number for number, _ in lines], dtype=np.int64)
    # Count the fields of every row first, then split all rows at once (one
    # flat list of strings, not a list per row, keeps this fast).
    counts = np.array([len(text.split(delimiter)) for text in texts],
                      dtype=np.int64)
    if (counts != len(columns)).any():
        i = int(np.flatnonzero(counts != len(columns))[0])
        raise TrackFormatError(
            f'expected {len(columns)} fields ('
            f'{", ".join(name or "-" for name in columns)}), got '
            f'{counts[i]}', path, int(line[i]))
    glue = ' ' if delimiter is None else delimiter
    tokens = glue.join(texts).split(delimiter)
    out: Dict[str, np.ndarray] = {}
    for k, name in enumerate(columns):
        if name is None:
            continue
        column = tokens[k::len(columns)]
        if name in text_columns:
            out[name] = np.array([t.strip().strip('"') for t in column],
                                 dtype=str)
            continue
        try:
            if '_' in ''.join(column):  # float() reads 1_6 as 16
                raise ValueError
            out[name] = np.array(column, dtype=np.float64)
        except ValueError:
            for number, token in zip(line, column):
                try:
                    if '_' in token:
                        raise ValueError
                    float(token)
                except ValueError:
                    raise TrackFormatError(
                        f'{name} {token.strip()!r} is not a number', path,
                        int(number)) from None
    return out, line


def integer_ids(values: np.ndarray, what: str, path: str,
                line: np.ndarray) -> np.ndarray:
    r"""Integer-valued numbers as :obj:`int64`.

    Args:
        values (np.ndarray): Parsed ids, shape :obj:`[R]` (float64).
        what (str): Column name, for error messages.
        path (str): The file, for error messages.
        line (np.ndarray): Line number of each value, shape :obj:`[R]`.

    Returns:
        np.ndarray: The ids, shape :obj:`[R]` (int64).

    Raises:
        TrackFormatError: Naming the first line whose id is not a finite
            integer, or is larger in magnitude than
            :data:`MAX_EXACT_INTEGER` (it would not be written back
            exactly).
    """
    bad = ~np.isfinite(values) | (values != np.round(values))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TrackFormatError(f'{what} {values[i]:g} is not an integer',
                               path, int(line[i]))
    large = np.abs(values) > MAX_EXACT_INTEGER
    if large.any():
        i = int(np.flatnonzero(large)[0])
        raise TrackFormatError(
            f'{what} {values[i]:g} is larger than 2^53, the largest integer '
            f'kept exactly', path, int(line[i]))
    return values.astype(np.int64)
