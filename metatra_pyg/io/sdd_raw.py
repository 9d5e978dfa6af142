r"""The raw Stanford Drone Dataset annotations (OpenTraj's copy):
:obj:`annotations.txt(.gz)` per video, read at 2.5 fps
(:func:`read_raw_annotations`), the per-video scales of
:obj:`estimated_scales.yaml` (:func:`read_estimated_scales`), and the gzip
encoding of the staged files (:func:`gzip_like_gnu`).

Coordinates are image pixels (x right, y down, origin at the top-left corner
of the video's reference image) unless a scale is given.
"""
import struct
import zlib
from typing import Dict, Optional

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.text import integer_ids, parse_table, read_lines

#: Video frames per 2.5 fps step, and seconds per step.
FRAMES_PER_STEP = 12
DT = 0.4

#: Node type of each raw SDD label.
AGENT_CLASSES = {'Pedestrian': 'pedestrian', 'Biker': 'cyclist',
                 'Skater': 'cyclist', 'Cart': 'vehicle', 'Car': 'vehicle',
                 'Bus': 'vehicle'}
AGENT_NODE_TYPES = ('pedestrian', 'cyclist', 'vehicle')
#: A raw track's k-th gap-free segment gets agent id
#: ``track_id * SEGMENT_ID_BASE + k``.
SEGMENT_ID_BASE = 1000


def gzip_like_gnu(data: bytes) -> bytes:
    r"""The bytes :obj:`gzip -9 -n` writes for :obj:`data` (zlib level 9,
    memory level 9, no name, mtime 0, OS Unix); this reproduces the staged
    annotation files byte for byte."""
    deflate = zlib.compressobj(9, zlib.DEFLATED, -zlib.MAX_WBITS, 9)
    body = deflate.compress(data) + deflate.flush()
    return (b'\x1f\x8b\x08\x00\x00\x00\x00\x00\x02\x03' + body +
            struct.pack('<II', zlib.crc32(data), len(data) & 0xffffffff))


def read_estimated_scales(path: str) -> Dict[str, float]:
    r"""The meters-per-pixel :obj:`scale` of every video in OpenTraj's
    :obj:`estimated_scales.yaml` (``location:`` / indented ``videoK:`` /
    further indented ``scale: v`` and ``certainty: c``), parsed without a
    YAML dependency.

    Returns:
        Dict[str, float]: Scale per :obj:`"location/videoK"`.
    """
    scales: Dict[str, float] = {}
    location = video = None
    for number, text in read_lines(path):
        if text.lstrip().startswith('#'):
            continue
        indent = len(text) - len(text.lstrip(' '))
        key, colon, value = text.strip().partition(':')
        value = value.strip()
        if not colon:
            raise TrackFormatError(f'expected "key:" or "key: value", got '
                                   f'{text.strip()!r}', path, number)
        if indent == 0 and not value:
            location, video = key, None
        elif location is not None and not value:
            video = f'{location}/{key}'
        elif video is not None and key in ('scale', 'certainty'):
            try:
                number_value = float(value)
            except ValueError:
                raise TrackFormatError(f'{key} {value!r} is not a number',
                                       path, number) from None
            if key == 'scale':
                scales[video] = number_value
        else:
            raise TrackFormatError(f'unexpected line {text.strip()!r}', path,
                                   number)
    return scales


def read_raw_annotations(path: str,
                         meters_per_pixel: Optional[float] = None) -> Tracks:
    r"""One raw SDD :obj:`annotations.txt(.gz)` as a 2.5 fps table.

    Rows are :obj:`track_id xmin ymin xmax ymax frame lost occluded
    generated "label"`. Kept: frames that are multiples of 12 (aligned to
    frame 0) with :obj:`lost` 0; positions are box centres. Each track is cut
    at gaps (consecutive kept frames more than 12 apart) into segments; the
    k-th segment of track :obj:`t` is agent :obj:`t * SEGMENT_ID_BASE + k`.
    Node types follow :obj:`AGENT_CLASSES`.

    Args:
        path (str): The annotation file.
        meters_per_pixel (float, optional): Scale to meters; pixels if
            :obj:`None`.

    Returns:
        Tracks: The validated table (:obj:`dt` 0.4 s).

    Raises:
        TrackFormatError: On a malformed row, an unknown label, a track whose
            label changes, a duplicate row, or more than
            :obj:`SEGMENT_ID_BASE` segments, naming the line.
    """
    cols, line = parse_table(
        read_lines(path), path, ('track', 'xmin', 'ymin', 'xmax', 'ymax',
                                 'frame', 'lost', None, None, 'label'),
        text_columns=('label',))
    track = integer_ids(cols['track'], 'track_id', path, line)
    frame = integer_ids(cols['frame'], 'frame', path, line)
    label_of: Dict[int, str] = {}
    for t, label, number in zip(track.tolist(), cols['label'].tolist(),
                                line.tolist()):
        if label not in AGENT_CLASSES:
            raise TrackFormatError(f'unknown label {label!r} (known: '
                                   f'{sorted(AGENT_CLASSES)})', path, number)
        if label_of.setdefault(t, label) != label:
            raise TrackFormatError(f'track {t} changes label from '
                                   f'{label_of[t]!r} to {label!r}', path,
                                   number)
    keep = np.flatnonzero((frame % FRAMES_PER_STEP == 0) &
                          (cols['lost'] == 0))
    centre = np.stack([cols['xmin'] + cols['xmax'],
                       cols['ymin'] + cols['ymax']], axis=1)[keep] / 2
    if meters_per_pixel is not None:
        centre = centre * meters_per_pixel
    tracks = Tracks(frame[keep], track[keep], centre, DT,
                    'px' if meters_per_pixel is None else 'm', path,
                    line=line[keep]).validate()
    # Number the gap-free segments of every track.
    order = np.lexsort((tracks.frame, tracks.agent))
    agent, step = tracks.agent[order], np.diff(tracks.frame[order])
    new_track = np.r_[True, agent[1:] != agent[:-1]]
    new_segment = new_track | np.r_[True, step != FRAMES_PER_STEP]
    seg_count = np.cumsum(new_segment)
    segment = seg_count - np.maximum.accumulate(
        np.where(new_track, seg_count, 0))
    if (segment >= SEGMENT_ID_BASE).any():
        i = int(np.flatnonzero(segment >= SEGMENT_ID_BASE)[0])
        raise TrackFormatError(f'track {agent[i]} has more than '
                               f'{SEGMENT_ID_BASE} segments', path,
                               int(tracks.line[order[i]]))
    seg_id = np.empty_like(tracks.agent)
    seg_id[order] = agent * SEGMENT_ID_BASE + segment
    agent_type = {int(s): AGENT_CLASSES[label_of[int(s) // SEGMENT_ID_BASE]]
                  for s in np.unique(seg_id)}
    return Tracks(tracks.frame, seg_id, tracks.xy, DT, tracks.unit, path,
                  agent_type=agent_type, line=tracks.line)
