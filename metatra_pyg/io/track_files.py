r"""Track files, users' own trajectory tables: :class:`TrackFileFormat`
reads one, a delimited text file (optionally gzip-compressed) with one row
per agent and annotated frame: frame number (or time), agent id, x, y and
optionally an agent-class label. It finds the layout (header or not,
delimiter) from the file's first line, and resamples the tracks to the
protocol's step by :func:`~metatra_pyg.data.resample.resample_tracks` when
their seconds per frame are known. :func:`list_track_files` finds the track
files of a folder. The readers of
:class:`~metatra_pyg.datasets.track_files.TrackFiles` and of
:func:`metatra_pyg.apps.predict.predict_tracks`.
"""
import gzip
import os
import os.path as osp
import sys
import zlib
from dataclasses import dataclass, field, replace
from typing import (Dict, List, Mapping, Optional, Sequence, Set, Tuple,
                    Union)

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.data.resample import resample_tracks
from metatra_pyg.io.text import integer_ids, parse_table, read_lines

#: Column names :class:`TrackFileFormat` understands (in a header:
#: case-insensitive, double quotes stripped). :obj:`"time"` is the frame
#: column in seconds.
TRACK_COLUMNS = ('frame', 'time', 'agent', 'x', 'y', 'class')
#: The fields of a file without a header, by their number.
HEADERLESS_COLUMNS = {4: ('frame', 'agent', 'x', 'y'),
                      5: ('frame', 'agent', 'x', 'y', 'class')}
#: File name endings :meth:`TrackFiles.domain_tables` takes for track files.
TRACK_FILE_SUFFIXES = ('.txt', '.csv', '.tsv', '.txt.gz', '.csv.gz',
                       '.tsv.gz')
#: :class:`TrackFileFormat`'s :obj:`delimiter` and :obj:`header` (and
#: :obj:`columns` as :obj:`None`): found from each file's first line.
AUTO = 'auto'
_BOM = '\ufeff'

#: The largest coordinate magnitude of a track file: float64 keeps
#: positions up to it to better than a millimetre before the scene origin
#: is removed (e.g. projected coordinates of 10^6 m).
MAX_COORDINATE = 1e12


@dataclass
class TrackFileFormat:
    r"""How to read a track file: the one reader of :class:`TrackFiles` and
    :func:`metatra_pyg.apps.predict.predict_tracks`.

    A track file is UTF-8 text (with or without a byte order mark;
    :obj:`.gz` files are decompressed) with one row per agent and annotated
    frame. By default the layout is found from its first non-blank line:

    * the **delimiter** is :obj:`","` if that line holds a comma, else any
      run of whitespace (spaces, tabs);
    * it is a **header** if one of its fields is a column name of
      :data:`TRACK_COLUMNS`; then it names the columns (each of
      :obj:`frame` or :obj:`time`, :obj:`agent`, :obj:`x`, :obj:`y` once,
      :obj:`class` optionally; any other name is an error);
    * without a header, 4 fields are :obj:`frame agent x y` and 5 fields
      :obj:`frame agent x y class`.

    **Time.** A :obj:`time` column is in seconds; a :obj:`frame` column is
    in frame units, :obj:`source_dt` seconds each. When the seconds are
    known (a :obj:`time` column or :obj:`source_dt`), :meth:`to_protocol`
    resamples the table to :obj:`dt`. Otherwise the frames must be integer
    ids more than 1 apart (annotated every few frames, like ETH-UCY's every
    10th), and consecutive annotated frames are taken to be :obj:`dt`
    apart; frames 1 apart or fractional frames are an error asking for
    :obj:`source_dt`, rather than being read as :obj:`dt` steps silently.

    Args:
        dt (float): Seconds between the frames of a window.
        unit (str): Unit of x and y, e.g. :obj:`"m"`.
        columns (Sequence[str or None], optional): Name of every field
            (:data:`TRACK_COLUMNS`; :obj:`None` skips a field); by default
            from the header or the number of fields.
        delimiter (str, optional): Field separator; :obj:`None` splits on
            whitespace; :data:`AUTO` (the default) finds it.
        header (bool or str): Whether each file's first line is a header;
            :data:`AUTO` (the default) finds it.
        classes (Mapping[str, str], optional): Node type of each label of a
            :obj:`class` column (a file with that column needs it).
        source_dt (float, optional): Seconds per unit of the frame column.
        default_type (str, optional): Node type of every agent of a file
            without a class column (:obj:`None`: such a file is an error).
    """
    dt: float
    unit: str
    columns: Optional[Sequence[Optional[str]]] = None
    delimiter: Optional[str] = AUTO
    header: Union[bool, str] = AUTO
    classes: Optional[Mapping[str, str]] = None
    source_dt: Optional[float] = None
    default_type: Optional[str] = 'pedestrian'
    node_types: List[str] = field(init=False)

    def __post_init__(self) -> None:
        if self.columns is not None:
            self.columns = tuple(self.columns)
            self._check_columns(self.columns, 'columns')
            if 'class' in self.columns and self.classes is None:
                raise ValueError('a "class" column needs classes (the node '
                                 'type of each label)')
        if self.header not in (True, False, AUTO):
            raise ValueError(f'header must be True, False or {AUTO!r} (got '
                             f'{self.header!r})')
        if self.delimiter == '':
            raise ValueError('delimiter is empty (None splits on '
                             'whitespace)')
        if not self.dt > 0 or not (self.source_dt is None
                                   or self.source_dt > 0):
            raise ValueError(f'dt and source_dt must be positive (got '
                             f'{self.dt}, {self.source_dt})')
        self.dt = float(self.dt)
        if self.classes is not None:
            if not self.classes:
                raise ValueError('classes is empty')
            self.classes = dict(sorted(self.classes.items()))
        types = set(self.classes.values()) if self.classes else set()
        if self.default_type is not None and not self.classes:
            types.add(self.default_type)
        if not types:
            raise ValueError('give classes or a default_type')
        self.node_types = sorted(types)

    @staticmethod
    def _check_columns(columns: Sequence[Optional[str]], where: str,
                       path: Optional[str] = None,
                       line: Optional[int] = None) -> None:
        def fail(message):
            if path is None:
                raise ValueError(f'{where}: {message}')
            raise TrackFormatError(f'{where}: {message}', path, line)
        for name in columns:
            if name is not None and name not in TRACK_COLUMNS:
                fail(f'unknown column {name!r} (known: '
                     f'{", ".join(TRACK_COLUMNS)})')
        if columns.count('frame') + columns.count('time') != 1:
            fail('name exactly one of "frame" or "time"')
        for name in ('agent', 'x', 'y'):
            if columns.count(name) != 1:
                fail(f'name {name!r} exactly once')
        if columns.count('class') > 1:
            fail('name "class" at most once')

    def layout(self, lines: Sequence[Tuple[int, str]], path: str
               ) -> Tuple[Tuple[Optional[str], ...], Optional[str], bool]:
        r"""The :obj:`(columns, delimiter, header)` of a file from its
        lines (as :func:`~metatra_pyg.io.text.read_lines` returns
        them, the byte order mark removed), as the class docstring says."""
        number, first = lines[0]
        delimiter = self.delimiter
        if delimiter == AUTO:
            delimiter = ',' if ',' in first else None
        names = [f.strip().strip('"').strip().lower()
                 for f in first.split(delimiter)]
        header = self.header
        if header == AUTO:
            header = any(n in TRACK_COLUMNS for n in names)
        columns = self.columns
        if columns is None and header:
            columns = tuple(names)
            self._check_columns(columns, f'header {first.strip()!r}', path,
                                number)
        elif columns is None:
            if len(names) not in HEADERLESS_COLUMNS:
                raise TrackFormatError(
                    f'{len(names)} fields and no header; a file without '
                    f'a header has 4 (frame agent x y) or 5 (frame agent x '
                    f'y class) fields', path, number)
            columns = HEADERLESS_COLUMNS[len(names)]
        return tuple(columns), delimiter, bool(header)

    def read(self, path: str) -> Tracks:
        r"""The validated table of one file, :obj:`R` rows (:obj:`xy` of
        shape :obj:`[R, 2]`), frames as in the file.

        When the seconds per frame unit are known (:obj:`source_dt` or a
        :obj:`time` column), :obj:`Tracks.frame_seconds` holds them and
        :obj:`Tracks.dt` is the file's step (its smallest distance between
        consecutive distinct frames) in seconds; otherwise
        :obj:`Tracks.dt` is :obj:`dt` (see the class docstring).

        Raises:
            TrackFormatError: Naming the file and line: a missing or empty
                file, a truncated gzip stream, text that is not UTF-8, a
                bad header, a row with the wrong number of fields, a bad
                number or agent id (not an integer, or past 2^53), a
                coordinate past :data:`MAX_COORDINATE`, a class column
                without :obj:`classes`,
                an unknown or changing class, a missing class column without
                :obj:`default_type`, frames 1 apart or fractional without
                :obj:`source_dt`, a non-finite value or a duplicate row.
        """
        lines = read_lines(path)
        if lines and lines[0][1].startswith(_BOM):
            lines[0] = (lines[0][0], lines[0][1][len(_BOM):])
            if not lines[0][1].strip():
                lines = lines[1:]
        if not lines:
            raise TrackFormatError('file is empty', path)
        columns, delimiter, header = self.layout(lines, path)
        if header:
            lines = lines[1:]
        if not lines:
            raise TrackFormatError('no rows after the header', path)
        frame_column = 'time' if 'time' in columns else 'frame'
        cols, line = parse_table(lines, path, columns, delimiter,
                                 text_columns=('class', ))
        agent = integer_ids(cols['agent'], 'agent id', path, line)
        for name in ('x', 'y'):
            value = cols[name]
            far = np.isfinite(value) & (np.abs(value) > MAX_COORDINATE)
            if far.any():
                i = int(np.flatnonzero(far)[0])
                raise TrackFormatError(
                    f'{name} {value[i]:g} is farther than '
                    f'{MAX_COORDINATE:g} from 0 (move the origin of the '
                    f'coordinates nearer)', path, int(line[i]))
        agent_type = self._agent_types(cols.get('class'), agent, path, line)
        frame = cols[frame_column]
        frame_seconds = self.source_dt
        if frame_seconds is None and frame_column == 'time':
            frame_seconds = 1.0
        if frame_seconds is None:
            self._check_frame_ids(frame, path, line)
            dt = self.dt
        else:
            dt = self.frame_step(frame) * frame_seconds
        return Tracks(frame, agent, np.stack([cols['x'], cols['y']], axis=1),
                      dt, self.unit, path, agent_type=agent_type, line=line,
                      default_type=self.default_type or self.node_types[0],
                      frame_seconds=frame_seconds).validate()

    def _check_frame_ids(self, frame: np.ndarray, path: str,
                         line: np.ndarray) -> None:
        # Without the seconds per frame unit, frames must be integer ids
        # annotated every few frames (ETH-UCY: every 10th), whose step is
        # taken as dt; consecutive ids or fractional values (times?) would
        # be read as dt steps silently.
        fractional = np.isfinite(frame) & (frame != np.round(frame))
        if fractional.any():
            i = int(np.flatnonzero(fractional)[0])
            raise TrackFormatError(
                f'frame {frame[i]:g} is not an integer frame id; if the '
                f'column is in seconds, name it "time" in the header or '
                f'give --source-dt 1 (source_dt)', path, int(line[i]))
        if self.frame_step(frame) == 1:
            raise TrackFormatError(
                f'frames are 1 apart: give the seconds per frame '
                f'(--source-dt, source_dt; e.g. 0.1 at 10 Hz) to resample '
                f'them to steps of {self.dt:g} s, or --source-dt '
                f'{self.dt:g} if they are already that far apart', path)

    @staticmethod
    def frame_step(frame: np.ndarray) -> float:
        r"""The smallest distance between consecutive distinct frames of
        :obj:`frame` (:obj:`[R]`), or 1 for fewer than two frames."""
        steps = np.diff(np.unique(frame))
        return float(steps.min()) if steps.size else 1.0

    def to_protocol(self, tracks: Tracks,
                    align_last: bool = False) -> List[Tracks]:
        r""":obj:`tracks` (as :meth:`read` returns it) at :obj:`dt`.

        With :obj:`tracks.frame_seconds` known, resampled by
        :func:`~metatra_pyg.data.resample.resample_tracks` to one table
        per gap-free segment whose grid starts at the segment's first frame
        (:obj:`align_last=False`) or ends at its last frame
        (:obj:`align_last=True`, to predict from the latest positions);
        otherwise unchanged.
        """
        if tracks.frame_seconds is None or len(tracks) == 0:
            return [tracks]
        frame_step = tracks.dt / tracks.frame_seconds
        if not align_last:
            return resample_tracks(tracks, self.dt, frame_step)
        mirrored = replace(tracks, frame=-tracks.frame)
        return [replace(t, frame=-t.frame) for t in reversed(
            resample_tracks(mirrored, self.dt, frame_step))]

    def _agent_types(self, label: Optional[np.ndarray], agent: np.ndarray,
                     path: str, line: np.ndarray) -> Dict[int, str]:
        if label is None:
            if self.default_type not in self.node_types:
                raise TrackFormatError(
                    f'no class column; give one, with the node types '
                    f'{", ".join(self.node_types)}', path)
            return {}
        if self.classes is None:
            raise TrackFormatError(
                'the file has a class column; give the node type of each '
                'label (classes, --class-map label=type,...)', path,
                int(line[0]))
        agent_type: Dict[int, str] = {}
        first_label: Dict[int, str] = {}
        for a, lab, number in zip(agent.tolist(), label.tolist(),
                                  line.tolist()):
            if lab not in self.classes:
                raise TrackFormatError(
                    f'class {lab!r} is not in classes '
                    f'{sorted(self.classes)}', path, number)
            if first_label.setdefault(a, lab) != lab:
                raise TrackFormatError(
                    f'agent {a} changes class from {first_label[a]!r} to '
                    f'{lab!r}', path, number)
            agent_type[a] = self.classes[lab]
        return agent_type


def _first_line(path: str) -> Tuple[int, str]:
    # The (number, text) of the first non-blank line of a track file, the
    # byte order mark removed, reading no further.
    opener = gzip.open if path.endswith('.gz') else open
    try:
        with opener(path, 'rt', encoding='utf-8', newline=None) as f:
            for number, text in enumerate(f, start=1):
                text = text.rstrip('\n').lstrip(_BOM) if number == 1 else \
                    text.rstrip('\n')
                if text.strip():
                    return number, text
    except (OSError, EOFError, UnicodeDecodeError, zlib.error) as e:
        raise TrackFormatError(f'unreadable ({type(e).__name__})', path) \
            from None
    raise TrackFormatError('empty', path)


#: The notices of skipped files :func:`list_track_files` has printed.
_NOTICES: Set[str] = set()


def list_track_files(root: str,
                     fmt: Optional[TrackFileFormat] = None) -> List[str]:
    r"""The track files of :obj:`root`, sorted: the files ending in one of
    :data:`TRACK_FILE_SUFFIXES` whose first line :obj:`fmt` reads as a
    track file's (:meth:`TrackFileFormat.layout`; e.g. an id map with 2
    fields is not). Every other file is skipped, with one notice on stderr
    naming them, printed once per process (folders and hidden files
    silently).

    Raises:
        TrackFormatError: If :obj:`root` is not a folder or holds no track
            file.
    """
    root = osp.expanduser(root)
    if not osp.isdir(root):
        raise TrackFormatError('no such folder' if not osp.exists(root)
                               else 'is a file, not a folder of track '
                               'files (give its folder as --root and the '
                               'file with --files)', root)
    fmt = fmt or TrackFileFormat(0.4, 'm')
    files, skipped = [], []
    for name in sorted(os.listdir(root)):
        path = osp.join(root, name)
        if name.startswith('.') or not osp.isfile(path):
            continue
        if not name.endswith(TRACK_FILE_SUFFIXES):
            skipped.append(name)
            continue
        try:
            fmt.layout([_first_line(path)], path)
        except TrackFormatError as e:
            skipped.append(f'{name} ({e.message})')
            continue
        files.append(name)
    notice = (f'{root}: skipped {len(skipped)} file(s) that are not track '
              f'files: {"; ".join(skipped)} (select files with --files)')
    if skipped and notice not in _NOTICES:
        _NOTICES.add(notice)  # once per process (folds list the root too)
        print(notice, file=sys.stderr)
    if not files:
        raise TrackFormatError(f'no track files (ending in '
                               f'{", ".join(TRACK_FILE_SUFFIXES)})', root)
    return files
