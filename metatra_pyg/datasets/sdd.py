r"""The Stanford Drone Dataset (SDD): the TrajNet pedestrian split
(:class:`SDD`) and the raw all-agent annotations (:class:`SDDAllAgents`).

Both use 2.5 fps (:obj:`dt = 0.4` s, every 12th 30 fps video frame), image
coordinates (x right, y down, origin at the top-left corner of the scene's
reference image) and the 8 campus locations as domains (:func:`location_of`).
See :obj:`datasets/sdd/README.md` for sources, license and the root layout.
"""
import gzip
import os
import os.path as osp
import struct
import zlib
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from torch_geometric.data import download_url

from metatra_pyg.data import (RelationRule, SceneSchema, TrackFormatError,
                              Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.tables import (DomainTables, LeaveOneDomainOut,
                                         integer_ids, parse_table, read_lines,
                                         split_by_time)
from metatra_pyg.datasets.track_files import default_relations

#: SocialVAE commit holding the TrajNet split in meters and ``H_SDD.txt``.
SOCIALVAE_URL = ('https://raw.githubusercontent.com/xupei0610/SocialVAE/'
                 'eb23cbae562bac2c2dcf0d81529e6ab2ac280962/data/sdd')
#: OpenTraj commit holding the raw SDD annotations and their scales.
OPENTRAJ_URL = ('https://raw.githubusercontent.com/crowdbotp/OpenTraj/'
                '97ec1d5e1b579f26febeaa9083705952deac338a/datasets/SDD')

#: Video frames per 2.5 fps step, and seconds per step.
FRAMES_PER_STEP = 12
DT = 0.4
#: Rows of every TrajNet track (8 observed + 12 predicted steps).
TRAJNET_TRACK_LEN = 20
#: Pixels per meter used to convert the default relation radii (SDD's
#: meters-per-pixel ratios have a median of 0.0395 over its 54 scenes).
NOMINAL_PIXELS_PER_METER = 25.0

LOCATIONS = ('bookstore', 'coupa', 'deathCircle', 'gates', 'hyang', 'little',
             'nexus', 'quad')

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
TRAJNET_PIXELS = 'sdd_trajnet_pixels.csv.gz'
TRAJNET_PIXELS_HEADER = 'split,sceneId,frame,trackId,x,y'
HOMOGRAPHY_FILE = 'H_SDD.txt'

RAW_DIR = 'raw_annotations_partial'
SCALES_FILE = 'estimated_scales.yaml'
#: The raw videos staged (23 of 60; bookstore and coupa are missing), as
#: ``location/videoK``, split by video: test = the videos of TrajNet test
#: scenes, val = the highest-numbered remaining video of every location with
#: at least two remaining, train = the rest.
RAW_VIDEO_SPLITS = {
    'train': ('deathCircle/video2', 'gates/video4', 'gates/video5',
              'gates/video6', 'gates/video7', 'hyang/video7', 'hyang/video9',
              'hyang/video12', 'hyang/video13', 'nexus/video3',
              'nexus/video4'),
    'val': ('deathCircle/video4', 'gates/video8', 'hyang/video14',
            'nexus/video10'),
    'test': ('gates/video2', 'hyang/video8', 'little/video0', 'nexus/video5',
             'quad/video0', 'quad/video1', 'quad/video2', 'quad/video3'),
}
#: Node type of each raw SDD label.
AGENT_CLASSES = {'Pedestrian': 'pedestrian', 'Biker': 'cyclist',
                 'Skater': 'cyclist', 'Cart': 'vehicle', 'Car': 'vehicle',
                 'Bus': 'vehicle'}
AGENT_NODE_TYPES = ('pedestrian', 'cyclist', 'vehicle')
#: A raw track's k-th gap-free segment gets agent id
#: ``track_id * SEGMENT_ID_BASE + k``.
SEGMENT_ID_BASE = 1000

#: sha256 of every file the two datasets read, relative to the root.
SHA256 = {
    'H_SDD.txt':
        '5c485db905a9c7f502d5a6a4bcd2ba76d6a8cfca2ae1ac9f5e9d1deb81784242',
    'raw_annotations_partial/deathCircle/video2/annotations.txt.gz':
        '3a39b0e7017c2116bf94ec304dd1e91b9a2131636f6388c2582dc18f7df0e1a2',
    'raw_annotations_partial/deathCircle/video4/annotations.txt.gz':
        '673d34fbd86e373eb6e3b7f47294800f9c906eff565a7d04ccacfd7a5eada66e',
    'raw_annotations_partial/estimated_scales.yaml':
        '98094e3fbec85fc02c1b46936258de318b34e6fb53e792934036a459cca3c406',
    'raw_annotations_partial/gates/video2/annotations.txt.gz':
        '686185221dbbf0c746f15b6d35aac9a003e4e792eaa485868aa92eedba86deea',
    'raw_annotations_partial/gates/video4/annotations.txt.gz':
        'b610000d97ede9ae262542d08420447374d9dabc29b9e621bb79114c07516592',
    'raw_annotations_partial/gates/video5/annotations.txt.gz':
        'e10c0aeb0fbb8a48b7b109022ba423958475cbeade6d70cf142dd31eb8c313ad',
    'raw_annotations_partial/gates/video6/annotations.txt.gz':
        '2bce393eb35240698efd86c612a6f814e2f49d95fd959ab323eb9d12ec80ca9b',
    'raw_annotations_partial/gates/video7/annotations.txt.gz':
        '4ce511bdd9747a6649933bfda9878615f374f15d9660b08b806ff9d1337ad2f1',
    'raw_annotations_partial/gates/video8/annotations.txt.gz':
        '3542907dd978c825003161368a46363c0e05e429be131f9636f47a386ec93390',
    'raw_annotations_partial/hyang/video12/annotations.txt.gz':
        '1c33d46925cb80c04b8b90fbb97c8935a6a83b15d6d7b3a44fb059fb5dc673c0',
    'raw_annotations_partial/hyang/video13/annotations.txt.gz':
        'b62dbf75b7f6c941e1bc53a1c3b76dfe5f97ddf939e0b5af5450de3e70b84990',
    'raw_annotations_partial/hyang/video14/annotations.txt.gz':
        '95e476926b1f3a2dd78adf8df4e58a9fa87235532a7975197a62c963b8ad65e0',
    'raw_annotations_partial/hyang/video7/annotations.txt.gz':
        '6df1dd2f6dd6911f759f132929b32019b61203ef61dd0728f14bd1745b143171',
    'raw_annotations_partial/hyang/video8/annotations.txt.gz':
        'bc1a2d81970b6fe0bb9782f0ff2c37eb71cd505666b4bd034cc751976258047d',
    'raw_annotations_partial/hyang/video9/annotations.txt.gz':
        'fbdeb4812c8e7d435084ac67168fde2439e9447a24cdc0dd7fe97c8a79f2dfdb',
    'raw_annotations_partial/little/video0/annotations.txt.gz':
        '6d962542a336e3d0a12113ef005b62eed3c19c89efb4305cd3a7441b31c4634c',
    'raw_annotations_partial/nexus/video10/annotations.txt.gz':
        'f024d37601e832d06476a772f7a53a96b98e7302f347530f76d013abe3435061',
    'raw_annotations_partial/nexus/video3/annotations.txt.gz':
        'c5471f35e0cb738b0f85cbc28e61af1dd088538c8b057f5a8529af7131a65c41',
    'raw_annotations_partial/nexus/video4/annotations.txt.gz':
        'c3c4d51e029603cf70869fb9b3cabce761f34fde41391b6fcace0800cba08402',
    'raw_annotations_partial/nexus/video5/annotations.txt.gz':
        '25070fd05ae70849660890bd7a119aca51c0b72738b2fb9c20a623d30ab92438',
    'raw_annotations_partial/quad/video0/annotations.txt.gz':
        'd134f080ca3c2403279d27e08ccfcbb1a4a3d8b71a6a8880f65b42dd3f52d945',
    'raw_annotations_partial/quad/video1/annotations.txt.gz':
        'c6de8df9e59061101cbadcb7e396300814c6956d686c034cd9c027b7ef2f9301',
    'raw_annotations_partial/quad/video2/annotations.txt.gz':
        '229fb5b8633209173094dbc72012f57f0223ea2500249cd00495358986dbb641',
    'raw_annotations_partial/quad/video3/annotations.txt.gz':
        '11633ef6b96f9bfeff1c54af8092122cc7f73ab757226fd46d51762968145331',
    'sdd_trajnet_pixels.csv.gz':
        '9cc26f64af524615160d26abda7791fdb2db14b4a46042b905d8bdd67816d2fd',
    'trajnet_m/test/coupa_0.txt':
        '4621c6475d6b4562b553bed5a049462302f1536d2b8fd856b1f000205469fabb',
    'trajnet_m/test/coupa_1.txt':
        '9f85b1a33c78dbcbd9e2144730b9ed931f17c02fce524618f3daffd148f37f22',
    'trajnet_m/test/gates_2.txt':
        'c5efaf1a2d6dad7d9b09db78c9802c452dc9367b9c010cb0557af1602abdc954',
    'trajnet_m/test/hyang_0.txt':
        '3cb7eaa77a8cee1f68bde6f9426141023d97ed69f04ad42ab047d2af28c5eb78',
    'trajnet_m/test/hyang_1.txt':
        'a0d8f80007fb116f30f456a65c2b6d30be55e0dded8fbb300e4409a4ca73796e',
    'trajnet_m/test/hyang_3.txt':
        '279ec158408307767bcce452b66fb026609fbae91c3dff4c834eb6b61a46b843',
    'trajnet_m/test/hyang_8.txt':
        '6c6bf0e1b91f25e09c19aa252147edbeb4831f0a1a0e40e34159970606c39d24',
    'trajnet_m/test/little_0.txt':
        'b05abf3009811312b9d784a68c427aa909664e41140e22735fd5ff9d00e3f91c',
    'trajnet_m/test/little_1.txt':
        'eea513b5cfc22cfc06a9f4de4fb187b6bb4f2a8b528c2f902d2a05859e0159f1',
    'trajnet_m/test/little_2.txt':
        '6c4cf4c1b28c281719e20b507939153d0e94d3f3bda32fdb5009d8019ec4fc38',
    'trajnet_m/test/little_3.txt':
        'ec159998303aafe13b1fc2367bc15833cc91f32cf63bac33efd16fc1ce9be45a',
    'trajnet_m/test/nexus_5.txt':
        'b76dac779934a4b7a583992d081da1fc38c3bcc03b99586e7bc10da08206ccc1',
    'trajnet_m/test/nexus_6.txt':
        '04c06b05900ec2ca4e2710493477727ac3d15b425124924fbfcf650531bf3ef4',
    'trajnet_m/test/quad_0.txt':
        'f03067d336ff2b04ed4323fdd3d94090f677829b8e76187499ca621bf51c3870',
    'trajnet_m/test/quad_1.txt':
        '643011d85568af46096117e8eec31b3872477ab945eb448911e6556d985a05c4',
    'trajnet_m/test/quad_2.txt':
        'fee629c61dfeb12b3089b12afd030260a025d35f8fe68806e03c691baa8151f5',
    'trajnet_m/test/quad_3.txt':
        'c5d99e472e30c16f29968d4ce50c24dee1b4f852f47e9773dbfd8bce8f5f7311',
    'trajnet_m/train/bookstore_0.txt':
        'f522187446a36eb7ac929bf51a931787917be1a5cbd3adad4709cd5e7bcd21b4',
    'trajnet_m/train/bookstore_1.txt':
        'c7c2e145c49d78fcbb6eb4535a75c67b503f9be19379ba83f4bd14333114bc61',
    'trajnet_m/train/bookstore_2.txt':
        '0b8d6383c7b40ad6c33889b7f4a5ac8321b0804ffc2b032fa9532c2652f6075d',
    'trajnet_m/train/bookstore_3.txt':
        '18065be9993379e31724082a08ae22333e11e514c3a2bf19867ff0036d2c82fc',
    'trajnet_m/train/coupa_3.txt':
        '805376b9094956983b0808f248e330535d607bc810e358599fd38e781b987e72',
    'trajnet_m/train/deathCircle_0.txt':
        '2ba3d9bfd119a220a012ff50fdf2a056fbdb92ea67a03eb621064ce13e6270b9',
    'trajnet_m/train/deathCircle_1.txt':
        'c00dfb8e3ba47425ea0fbe477f546ea5376632e1b05270e0b603259a609757b5',
    'trajnet_m/train/deathCircle_2.txt':
        '35a04c8cdd3d1c9b5e1baa55ac54417060dc7904b37a686840c4dfb7aafd11de',
    'trajnet_m/train/deathCircle_3.txt':
        '2960b79965d196f38dbb0f2793fd6881af83268fa405dd55d635e81c60c92e2c',
    'trajnet_m/train/deathCircle_4.txt':
        'ddb7c35de1e2b2fbd373345c8ebb9b7e65569f164995739e16b284838038367d',
    'trajnet_m/train/gates_0.txt':
        'af9b4eead9d9f4e17b85936893ca6db0c46e2a3f695ef4ce28e4580d7a28b48a',
    'trajnet_m/train/gates_1.txt':
        'a95d05cb4f389a2650abeb6d07d7002bf858c345b5e8baf2f30d1feac13e43fe',
    'trajnet_m/train/gates_3.txt':
        '333b3db4991d7a7ac1f48aa41419ee3bce0acc5f342acf99a9eb12d3b8dcc94e',
    'trajnet_m/train/gates_4.txt':
        '6a837c176c16dd1161b0e7bede28d85f90423a8dd7ea6ea3d1c474280ad455e8',
    'trajnet_m/train/gates_5.txt':
        '4948ae45b717c91dc3f5e0674a09ce2e9f5a1278a73e3d1191a6120e7787e984',
    'trajnet_m/train/gates_6.txt':
        '52890fab6fa3b4c2e1000fecf1cb3dcb51b2d91c07c972cc27b27f127e1e77bc',
    'trajnet_m/train/gates_7.txt':
        'a45a3f218e55e888ebe89a872f7653e5160f0e4e2cc24d028dd3c035a1d8d1db',
    'trajnet_m/train/gates_8.txt':
        'c849a3850044a9fa5649af9ca5ad8c5e82be49b4baf28cccb3abb7db7b34ca30',
    'trajnet_m/train/hyang_4.txt':
        '5168cba63405d27f02f2b2417e78d1c3766e97f9a31fa48b7a711b68fcd2010d',
    'trajnet_m/train/hyang_5.txt':
        '3732d7b28337d44a4987a7487796f060450cf28168ed3c8c45b601ab2c1026ac',
    'trajnet_m/train/hyang_6.txt':
        'd81c94c75fef8248efe83ea8863e49bbea9a43b2c18e1273020a97c185826c15',
    'trajnet_m/train/hyang_7.txt':
        'b988fcb8873f4c8289abef8145e96dbe275eaf090740d78dc6df734863abfacf',
    'trajnet_m/train/hyang_9.txt':
        '10670dd480ce98affd06a9109b3203ade99f6b654f1a65612cf40bf5b71f7a11',
    'trajnet_m/train/nexus_0.txt':
        'f9338eccb9a0c46b5be7095b6e727957b1ead39cb6c4196c7610e057002e938a',
    'trajnet_m/train/nexus_1.txt':
        '83138417f47cf1acdd34161cb4da5848c82bac5b108612deffe7d365af17d454',
    'trajnet_m/train/nexus_3.txt':
        'a7f529ba37788f1d417cd21593e53262588004609c73d5de7f248f83074c5757',
    'trajnet_m/train/nexus_4.txt':
        '3321a2d6476643a2b5ea7ff48c99ac61deb300fcff2969ba32b159d2c26eaa01',
    'trajnet_m/train/nexus_7.txt':
        'e8aa91d3d56a3e83c0474d7654d83e10dde324c4dc564284d0edc7ffb73f4bf8',
    'trajnet_m/train/nexus_8.txt':
        '3f6eccbb794d3b07c514c0962d7224a76e7abc49bece293bc3f9e4b01a7e4e73',
    'trajnet_m/train/nexus_9.txt':
        'd647b64d106f63264c37d9340fe1512480d3d5c88cd67e9e45d492affa66b7f3',
}


def location_of(scene: str) -> str:
    r"""The location (domain) of a scene id or raw video: :obj:`"coupa_0"`
    and :obj:`"coupa/video0"` are in :obj:`"coupa"`."""
    location = scene.split('/')[0].rsplit('_', 1)[0]
    if location not in LOCATIONS:
        raise ValueError(f'{scene!r} is not at an SDD location {LOCATIONS}')
    return location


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


class _SDDBase(LeaveOneDomainOut, TrajectoryDataset):
    r"""Options and protocols both SDD datasets share (see :class:`SDD`).

    Subclasses define :obj:`parts` (the standard split: part name to the
    scene ids or videos in it), :obj:`part_of_split` (the part each split is
    read from, and whether the split is that part's
    :func:`~metatra_pyg.datasets.tables.hold_out_by_time` share) and
    :meth:`read_scenes`.
    """
    raw_folder = None  # the files lie in root itself
    units = ('px', 'm')
    parts: Dict[str, Tuple[str, ...]]
    part_of_split: Dict[str, Tuple[str, bool]]
    #: The locations, i.e. the targets of :meth:`leave_one_domain_out`.
    FOLDS: Tuple[str, ...]
    #: The node-type pairs of the default group relation (:obj:`None`: all).
    group_pairs: Optional[Tuple[Tuple[str, str], ...]] = None
    #: Name of the protocol without :obj:`target`, in processed file names.
    standard_protocol: str

    def __init__(self, root: str, split: str, unit: str, obs_len: int,
                 pred_len: int, min_agents: int, target: Optional[str],
                 val_fraction: float, subset: Optional[Sequence[str]],
                 relations: Optional[Sequence[RelationRule]],
                 processed_dir: Optional[str], transform: Optional[Callable],
                 pre_transform: Optional[Callable],
                 pre_filter: Optional[Callable], force_reload: bool) -> None:
        if unit not in self.units:
            raise ValueError(f'unit must be one of {self.units} (got '
                             f'{unit!r})')
        every = [name for names in self.parts.values() for name in names]
        unknown = sorted(set(subset or ()) - set(every))
        if unknown:
            raise ValueError(f'unknown scenes {unknown} (known: {every})')
        self.check_target(target, self.FOLDS)
        self.unit = unit
        self.target = target
        self.val_fraction = val_fraction
        self.subset = None if subset is None else tuple(sorted(set(subset)))
        self.relations = tuple(relations or default_relations(
            1.0 if unit == 'm' else NOMINAL_PIXELS_PER_METER,
            self.group_pairs))
        super().__init__(root, split, obs_len, pred_len, min_agents,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload)

    @property
    def checksums(self) -> Dict[str, str]:
        return {name: SHA256[name] for name in self.raw_file_names}

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'unit': self.unit,
                'target': self.target, 'val_fraction': self.val_fraction,
                'subset': self.subset}

    @property
    def processed_file_names(self) -> List[str]:
        protocol = (self.standard_protocol if self.target is None else
                    f'loo-{self.target}')
        return [f'{protocol}_{self.unit}_{name}'
                for name in super().processed_file_names]

    def read_tracks(self) -> DomainTables:
        if self.target is None:
            return self.split_tables(self.raw_dir, self.split, self.unit,
                                     self.val_fraction, self.subset)
        in_target = self.split == 'test'
        tables = self.read_part_tables([
            (part, name) for part, names in self.parts.items()
            for name in names if (location_of(name) == self.target) ==
            in_target])
        return self.leave_one_out_tables(tables, self.target, self.split,
                                         self.val_fraction)

    def read_part_tables(self, names: Sequence[Tuple[str, str]]
                         ) -> DomainTables:
        r"""The :obj:`(location, tracks)` tables of :obj:`(part, scene)`
        pairs, leaving out scenes outside :obj:`subset`."""
        return self.located_tables(self.raw_dir, self.unit, [
            (part, name) for part, name in names
            if self.subset is None or name in self.subset])

    @classmethod
    def split_tables(cls, root: str, split: str, unit: str = 'px',
                     val_fraction: float = 0.2,
                     subset: Optional[Sequence[str]] = None
                     ) -> DomainTables:
        r"""The :obj:`(location, tracks)` tables of :obj:`split` of the
        standard protocol (:obj:`target=None`: TrajNet for :class:`SDD`,
        by video for :class:`SDDAllAgents`), leaving out scenes outside
        :obj:`subset`; nothing is processed or cached."""
        if unit not in cls.units:
            raise ValueError(f'unit must be one of {cls.units} (got '
                             f'{unit!r})')
        part, by_time = cls.part_of_split[split]
        tables = cls.located_tables(osp.expanduser(root), unit, [
            (part, name) for name in cls.parts[part]
            if subset is None or name in subset])
        if by_time:
            return split_by_time(tables, split, val_fraction)
        return tables

    @classmethod
    def domain_tables(cls, root: str, unit: str = 'px') -> DomainTables:
        r"""Every scene or video of every part of :obj:`parts` (TrajNet train
        and test; the raw videos) in :obj:`unit`, tagged by location."""
        if unit not in cls.units:
            raise ValueError(f'unit must be one of {cls.units} (got '
                             f'{unit!r})')
        return cls.located_tables(osp.expanduser(root), unit, [
            (part, name) for part, names in cls.parts.items()
            for name in names])

    @classmethod
    def located_tables(cls, root: str, unit: str,
                       names: Sequence[Tuple[str, str]]) -> DomainTables:
        r"""The :obj:`(location, tracks)` tables of :obj:`(part, scene)`
        pairs (see :meth:`read_scenes`)."""
        return [(location_of(name), tracks) for (_, name), tracks in
                zip(names, cls.read_scenes(root, unit, names))]

    @classmethod
    def read_scenes(cls, root: str, unit: str,
                    names: Sequence[Tuple[str, str]]) -> List[Tracks]:
        r"""The tables, in :obj:`unit`, of :obj:`(part, scene)` pairs under
        :obj:`root`."""
        raise NotImplementedError


class SDD(_SDDBase):
    r"""The TrajNet pedestrian split of the Stanford Drone Dataset, 8 + 12
    steps at 2.5 fps, as scene graphs (see :mod:`metatra_pyg.data.scene`).

    TrajNet has 30 train and 17 test scenes (:obj:`TRAJNET_SCENES`); every
    track is 20 rows long. Windows are cut per scene with the Social-GAN rule
    (:func:`~metatra_pyg.data.sliding_windows`); the domain of a scene is its
    location. Node type :obj:`"pedestrian"`; relations
    :func:`~metatra_pyg.datasets.track_files.default_relations` (neighbours
    within 3 m, groups), with radii converted at 25 px/m for pixels.

    Protocols:

    * :obj:`target=None` (TrajNet): :obj:`"test"` is the TrajNet test
      split; :obj:`"train"` / :obj:`"val"` are the TrajNet train scenes, each
      cut in time: its first 80% of distinct frames for training, the last
      20% for validation
      (:func:`~metatra_pyg.datasets.tables.hold_out_by_time`),
    * :obj:`target="coupa"` etc. (leave one location out,
      :meth:`leave_one_domain_out`): all 47 scenes pooled; :obj:`"test"` is
      every window of the target location, :obj:`"train"` / :obj:`"val"` the
      other locations' scenes cut in time as above.

    Args:
        root (str): Folder with :obj:`trajnet_m/{train,test}/<scene>.txt`,
            :obj:`H_SDD.txt` and :obj:`sdd_trajnet_pixels.csv.gz` (filled by
            :meth:`download`); e.g. :obj:`$METATRA_DATA/sdd`.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        unit (str): :obj:`"px"` (read from the pixel table) or :obj:`"m"`
            (from the TrajNet files).
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps (:obj:`obs_len + pred_len <= 20`).
        min_agents (int): Fewest pedestrians of a kept window (1, as PECNet
            and Y-net count single pedestrians).
        target (str, optional): Unseen location of the leave-one-out
            protocol.
        val_fraction (float): Share of each scene's frames held out for
            validation.
        scenes (Sequence[str], optional): Only these scene ids (e.g. for
            quick runs); all by default.
        relations (Sequence[RelationRule], optional): Relation rules, radii
            in :obj:`unit`.
        processed_dir, transform, pre_transform, pre_filter, force_reload:
            See :class:`~metatra_pyg.datasets.TrajectoryDataset`.
    """
    parts = TRAJNET_SCENES
    FOLDS = LOCATIONS
    part_of_split = {'train': ('train', True), 'val': ('train', True),
                     'test': ('test', False)}
    standard_protocol = 'trajnet'

    def __init__(self, root: str, split: str, unit: str = 'px',
                 obs_len: int = 8, pred_len: int = 12, min_agents: int = 1,
                 target: Optional[str] = None, val_fraction: float = 0.2,
                 scenes: Optional[Sequence[str]] = None,
                 relations: Optional[Sequence[RelationRule]] = None,
                 processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        super().__init__(root, split, unit, obs_len, pred_len, min_agents,
                         target, val_fraction, scenes, relations,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload)

    @property
    def raw_file_names(self) -> List[str]:
        return [f'trajnet_m/{split}/{scene}.txt'
                for split, scenes in TRAJNET_SCENES.items()
                for scene in scenes] + [HOMOGRAPHY_FILE, TRAJNET_PIXELS]

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(('pedestrian',), self.relations)

    def download(self) -> None:
        r"""Fetches the TrajNet files and :obj:`H_SDD.txt` from SocialVAE and
        derives the pixel table (:func:`write_trajnet_pixels`)."""
        trajnet_dir = osp.join(self.raw_dir, 'trajnet_m')
        for split, scenes in TRAJNET_SCENES.items():
            for scene in scenes:
                download_url(f'{SOCIALVAE_URL}/{split}/{scene}.txt',
                             osp.join(trajnet_dir, split))
        download_url(f'{SOCIALVAE_URL}/{HOMOGRAPHY_FILE}', self.raw_dir)
        write_trajnet_pixels(trajnet_dir,
                             osp.join(self.raw_dir, HOMOGRAPHY_FILE),
                             osp.join(self.raw_dir, TRAJNET_PIXELS))

    @classmethod
    def read_scenes(cls, root: str, unit: str,
                    names: Sequence[Tuple[str, str]]) -> List[Tracks]:
        if unit == 'px':
            pixels = read_trajnet_pixels(osp.join(root, TRAJNET_PIXELS))
            return [pixels[name] for name in names]
        return [read_trajnet_meters(osp.join(root, 'trajnet_m', part,
                                             f'{scene}.txt'))
                for part, scene in names]


class SDDAllAgents(_SDDBase):
    r"""All agent classes of the raw SDD annotations (the 23 staged videos
    of :obj:`RAW_VIDEO_SPLITS`, 6 locations: deathCircle, gates, hyang,
    little, nexus, quad), 8 + 12 steps at 2.5 fps, as scene graphs.

    Each video is read with :func:`read_raw_annotations` (every 12th frame
    aligned to frame 0, box centres, :obj:`lost` rows dropped, tracks cut at
    gaps). Node types :obj:`"pedestrian"` (Pedestrian), :obj:`"cyclist"`
    (Biker, Skater) and :obj:`"vehicle"` (Cart, Car, Bus); relations
    :func:`~metatra_pyg.datasets.track_files.default_relations`: neighbours
    between every pair of types (9 edge types) and groups within each type
    (3 edge types). Windows are cut per video with the Social-GAN rule.

    Protocols: :obj:`target=None` splits by video (:obj:`RAW_VIDEO_SPLITS`);
    :obj:`target="gates"` etc. (:meth:`leave_one_domain_out`): the target
    location's videos are the test split, the other videos, each cut in time
    (first 80% / last 20% of its frames), the train and val splits.

    Args:
        root (str): Folder with :obj:`raw_annotations_partial/<location>/
            video<k>/annotations.txt.gz` and
            :obj:`raw_annotations_partial/estimated_scales.yaml` (filled by
            :meth:`download`); e.g. :obj:`$METATRA_DATA/sdd`.
        unit (str): :obj:`"px"`, or :obj:`"m"` with each video's scale from
            :obj:`estimated_scales.yaml`.
        videos (Sequence[str], optional): Only these videos
            (:obj:`"location/videoK"`); all 23 by default.
        Other arguments: See :class:`SDD`.
    """
    parts = RAW_VIDEO_SPLITS
    FOLDS = tuple(sorted({location_of(video) for videos in
                          RAW_VIDEO_SPLITS.values() for video in videos}))
    part_of_split = {split: (split, False) for split in RAW_VIDEO_SPLITS}
    standard_protocol = 'videos'
    group_pairs = tuple((t, t) for t in AGENT_NODE_TYPES)

    def __init__(self, root: str, split: str, unit: str = 'px',
                 obs_len: int = 8, pred_len: int = 12, min_agents: int = 1,
                 target: Optional[str] = None, val_fraction: float = 0.2,
                 videos: Optional[Sequence[str]] = None,
                 relations: Optional[Sequence[RelationRule]] = None,
                 processed_dir: Optional[str] = None,
                 transform: Optional[Callable] = None,
                 pre_transform: Optional[Callable] = None,
                 pre_filter: Optional[Callable] = None,
                 force_reload: bool = False) -> None:
        super().__init__(root, split, unit, obs_len, pred_len, min_agents,
                         target, val_fraction, videos, relations,
                         processed_dir, transform, pre_transform, pre_filter,
                         force_reload)

    @property
    def raw_file_names(self) -> List[str]:
        return [f'{RAW_DIR}/{video}/annotations.txt.gz'
                for videos in RAW_VIDEO_SPLITS.values()
                for video in videos] + [f'{RAW_DIR}/{SCALES_FILE}']

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(AGENT_NODE_TYPES, self.relations)

    def download(self) -> None:
        r"""Fetches the 23 annotation files and the scales from OpenTraj and
        gzips the annotations as :func:`gzip_like_gnu` (byte-identical to
        the checksummed files)."""
        folder = osp.join(self.raw_dir, RAW_DIR)
        for videos in RAW_VIDEO_SPLITS.values():
            for video in videos:
                text = download_url(f'{OPENTRAJ_URL}/{video}/annotations.txt',
                                    osp.join(folder, video))
                with open(text, 'rb') as f:
                    data = f.read()
                with open(f'{text}.gz', 'wb') as f:
                    f.write(gzip_like_gnu(data))
                os.remove(text)
        download_url(f'{OPENTRAJ_URL}/{SCALES_FILE}', folder)

    @classmethod
    def read_scenes(cls, root: str, unit: str,
                    names: Sequence[Tuple[str, str]]) -> List[Tracks]:
        scales_path = osp.join(root, RAW_DIR, SCALES_FILE)
        scales = read_estimated_scales(scales_path) if unit == 'm' else {}
        for _, video in names:
            if unit == 'm' and video not in scales:
                raise TrackFormatError(f'no scale for {video}', scales_path)
        return [read_raw_annotations(
            osp.join(root, RAW_DIR, video, 'annotations.txt.gz'),
            scales.get(video)) for _, video in names]
