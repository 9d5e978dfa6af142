r"""The TrajNet split of the Stanford Drone Dataset: its scene files in
meters (SocialVAE's :obj:`trajnet_m/<split>/<scene>.txt`), the scene scales
of :obj:`H_SDD.txt`, and the table in pixels derived from both
(:obj:`sdd_trajnet_pixels.csv.gz`). Every TrajNet track is 20 rows, 12 video
frames (0.4 s) apart.
"""
import gzip
import os.path as osp
from typing import Dict, Tuple

import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.sdd_raw import DT, FRAMES_PER_STEP
from metatra_pyg.io.text import integer_ids, parse_table, read_lines

#: Rows of every TrajNet track (8 observed + 12 predicted steps).
TRAJNET_TRACK_LEN = 20

#: TrajNet scene ids per split (30 train, 17 test scenes).
TRAJNET_SCENES = {
    'train': ('bookstore_0', 'bookstore_1', 'bookstore_2', 'bookstore_3',
              'coupa_3', 'deathCircle_0', 'deathCircle_1', 'deathCircle_2',
              'deathCircle_3', 'deathCircle_4', 'gates_0', 'gates_1',
              'gates_3', 'gates_4', 'gates_5', 'gates_6', 'gates_7',
              'gates_8', 'hyang_4', 'hyang_5', 'hyang_6', 'hyang_7',
              'hyang_9', 'nexus_0', 'nexus_1', 'nexus_3', 'nexus_4',
              'nexus_7', 'nexus_8', 'nexus_9'),
    'test': ('coupa_0', 'coupa_1', 'gates_2', 'hyang_0', 'hyang_1',
             'hyang_3', 'hyang_8', 'little_0', 'little_1', 'little_2',
             'little_3', 'nexus_5', 'nexus_6', 'quad_0', 'quad_1', 'quad_2',
             'quad_3'),
}
TRAJNET_PIXELS_HEADER = 'split,sceneId,frame,trackId,x,y'


def read_pixel_ratios(path: str) -> Dict[str, float]:
    r"""The meters-per-pixel :obj:`Ratio` of every scene in :obj:`H_SDD.txt`
    (tab-separated with a header; the row with :obj:`Version` :obj:`A`).

    Returns:
        Dict[str, float]: Ratio per scene id, e.g. :obj:`"gates_0"`.
    """
    lines = read_lines(path)
    header = lines[0][1].split('\t') if lines else []
    if header[:1] != ['File'] or header[-1:] != ['Ratio'] or (
            'Version' not in header):
        raise TrackFormatError('expected a header File ... Version ... Ratio',
                               path, 1)
    version = header.index('Version')
    ratios = {}
    for number, text in lines[1:]:
        fields = text.split('\t')
        if len(fields) != len(header):
            raise TrackFormatError(f'expected {len(header)} tab-separated '
                                   f'fields, got {len(fields)}', path, number)
        if fields[version] != 'A':
            continue
        try:
            ratio = float(fields[-1])
        except ValueError:
            ratio = float('nan')
        if not ratio > 0:
            raise TrackFormatError(f'Ratio {fields[-1]!r} is not a positive '
                                   'number', path, number)
        ratios[osp.splitext(fields[0])[0]] = ratio
    return ratios


def _check_trajnet_tracks(tracks: Tracks) -> Tracks:
    # Every TrajNet track has 20 rows, 12 frames apart.
    tracks.validate()
    order = np.lexsort((tracks.frame, tracks.agent))
    agent, frame = tracks.agent[order], tracks.frame[order]
    ids, starts, counts = np.unique(agent, return_index=True,
                                    return_counts=True)
    step = np.diff(frame)
    inner = np.ones(len(step), dtype=bool)
    inner[starts[1:] - 1] = False
    bad = set(agent[1:][inner & (step != FRAMES_PER_STEP)].tolist())
    bad |= set(ids[counts != TRAJNET_TRACK_LEN].tolist())
    if bad:
        a = min(bad)
        rows = order[agent == a]
        raise TrackFormatError(
            f'track {a} has {len(rows)} rows at frames '
            f'{frame[agent == a].astype(int).tolist()}; TrajNet tracks have '
            f'{TRAJNET_TRACK_LEN} rows {FRAMES_PER_STEP} frames apart',
            tracks.source, int(tracks.line[rows].min()))
    return tracks


def read_trajnet_meters(path: str) -> Tracks:
    r"""One TrajNet scene file in meters (:obj:`frame trackId x y`,
    space-separated, no header).

    Returns:
        Tracks: The validated table (unit :obj:`"m"`, :obj:`dt` 0.4 s).

    Raises:
        TrackFormatError: On a malformed row, a duplicate row or a track that
            is not 20 rows 12 frames apart, naming the line.
    """
    cols, line = parse_table(read_lines(path), path,
                             ('frame', 'agent', 'x', 'y'))
    agent = integer_ids(cols['agent'], 'trackId', path, line)
    return _check_trajnet_tracks(Tracks(
        cols['frame'], agent, np.stack([cols['x'], cols['y']], axis=1), DT,
        'm', path, line=line))


def read_trajnet_pixels(path: str) -> Dict[Tuple[str, str], Tracks]:
    r"""The TrajNet split in pixels (:obj:`sdd_trajnet_pixels.csv.gz`,
    header :obj:`split,sceneId,frame,trackId,x,y`).

    Returns:
        Dict[Tuple[str, str], Tracks]: The validated table of every
        :obj:`(split, scene id)`, in file order; a table's :obj:`source` is
        :obj:`"<path>#<scene id>"`.
    """
    lines = read_lines(path)
    if not lines or lines[0][1].strip() != TRAJNET_PIXELS_HEADER:
        raise TrackFormatError(f'expected the header {TRAJNET_PIXELS_HEADER}',
                               path, 1)
    cols, line = parse_table(lines[1:], path, TRAJNET_PIXELS_HEADER.split(','),
                             ',', text_columns=('split', 'sceneId'))
    key = np.char.add(np.char.add(cols['split'], '/'), cols['sceneId'])
    names, first, inverse = np.unique(key, return_index=True,
                                      return_inverse=True)
    agent = integer_ids(cols['trackId'], 'trackId', path, line)
    xy = np.stack([cols['x'], cols['y']], axis=1)
    tables = {}
    for k in np.argsort(first):
        split, scene = str(names[k]).split('/', 1)
        if scene not in TRAJNET_SCENES.get(split, ()):
            raise TrackFormatError(f'{split!r}/{scene!r} is not a TrajNet '
                                   'scene', path, int(line[first[k]]))
        rows = np.flatnonzero(inverse == k)
        tables[split, scene] = _check_trajnet_tracks(Tracks(
            cols['frame'][rows], agent[rows], xy[rows], DT, 'px',
            f'{path}#{scene}', line=line[rows]))
    return tables


def write_trajnet_pixels(trajnet_dir: str, homography_path: str,
                         out_path: str) -> None:
    r"""Derives :obj:`sdd_trajnet_pixels.csv.gz` from the TrajNet files in
    meters: :obj:`x_px = x_m / Ratio_A(scene)` (likewise y), rounded to
    0.01 px; rows by split (train, test), scene id, then source order;
    gzip level 9 with mtime 0, as the staged file.

    Args:
        trajnet_dir (str): Folder with :obj:`{train,test}/<scene>.txt`.
        homography_path (str): :obj:`H_SDD.txt`.
        out_path (str): The :obj:`.csv.gz` to write.
    """
    ratios = read_pixel_ratios(homography_path)
    out = [TRAJNET_PIXELS_HEADER]
    for split, scenes in TRAJNET_SCENES.items():
        for scene in sorted(scenes):
            path = osp.join(trajnet_dir, split, f'{scene}.txt')
            if scene not in ratios:
                raise TrackFormatError(f'no Ratio for scene {scene}',
                                       homography_path)
            cols, line = parse_table(read_lines(path), path,
                                     ('frame', 'agent', 'x', 'y'))
            frame = integer_ids(cols['frame'], 'frame', path, line)
            agent = integer_ids(cols['agent'], 'trackId', path, line)
            x, y = cols['x'] / ratios[scene], cols['y'] / ratios[scene]
            out += [f'{split},{scene},{f},{a},{u:.2f},{v:.2f}'
                    for f, a, u, v in zip(frame.tolist(), agent.tolist(),
                                          x.tolist(), y.tolist())]
    with open(out_path, 'wb') as f, gzip.GzipFile(
            osp.basename(out_path)[:-3], 'wb', 9, f, mtime=0) as gz:
        gz.write(('\n'.join(out) + '\n').encode())
