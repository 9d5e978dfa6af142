"""Metrica Sports tracking (soccer, the NBA -> soccer transfer target): the
sample games in the CSV pair format (:mod:`metatra_pyg.io.metrica_csv`) and
the FIFA EPTS text + XML metadata format (:mod:`metatra_pyg.io.epts`).

Coordinates are in meters on the 105 x 68 m pitch. A ``NaN`` position means
the player is not on the pitch (or the ball is not tracked): that agent has
**no row** at that frame, so a window keeps only agents present at all of
its frames. Tracks are split by period (and at frame gaps), resampled from
25 fps to :obj:`dt` (see
:func:`~metatra_pyg.data.resample.resample_tracks`), and windowed inside
each segment. The domain of a scene is its game; each game is split by time:
the first 70% / next 10% / last 20% of its frame range are train / val /
test (:func:`~metatra_pyg.datasets.splits.hold_out_by_frame_range`).
"""
import os.path as osp
from typing import Dict, List, Tuple

from torch_geometric.data import download_url

from metatra_pyg.data import Tracks
from metatra_pyg.data.resample import resample_tracks
from metatra_pyg.datasets.splits import DomainTables, hold_out_by_frame_range
from metatra_pyg.datasets.sports import SportsDataset
from metatra_pyg.io.epts import read_metrica_epts
from metatra_pyg.io.integrity import load_checksums
from metatra_pyg.io.metrica_csv import read_metrica_csv

SAMPLE_DATA_COMMIT = 'e706dd506b360d69d9d123d5b8026e7294b13996'
SAMPLE_DATA_URL = ('https://raw.githubusercontent.com/metrica-sports/'
                   f'sample-data/{SAMPLE_DATA_COMMIT}/data')
#: The tracking files of each sample game, relative to the dataset root (the
#: repository's ``data/`` folder): the home and away CSV, or the EPTS
#: tracking text and its metadata.
GAMES = {
    f'Sample_Game_{k}': tuple(
        f'Sample_Game_{k}/Sample_Game_{k}_RawTrackingData_{side}_Team.csv'
        for side in ('Home', 'Away'))
    for k in (1, 2)
}
GAMES['Sample_Game_3'] = ('Sample_Game_3/Sample_Game_3_tracking.txt',
                          'Sample_Game_3/Sample_Game_3_metadata.xml')
#: sha256 of the game files known here. The tracking files themselves (4 MiB
#: and more) were not available to hash, so they are not verified.
GAME_FILE_SHA256 = load_checksums('metrica_games')
#: sha256 of the staged files that are not game files (event data and the
#: kloppy test excerpts of both tracking formats).
STAGED_SHA256 = load_checksums('metrica_staged')
KLOPPY_VERSION = '3.19.1'
KLOPPY_FILES_URL = ('https://raw.githubusercontent.com/PySport/kloppy/'
                    f'{KLOPPY_VERSION}/kloppy/tests/files')
#: The kloppy EPTS test excerpt as one pseudo-game, relative to the staged
#: ``metrica/`` folder: 2 x 50 frames at 25 fps (frames 450-499 of period 1
#: and 650-699 of period 2), 22 players and the ball.
EXCERPTS = {'kloppy_epts_excerpt': (
    'kloppy_test_excerpts/epts_metrica_tracking.txt',
    'kloppy_test_excerpts/epts_metrica_metadata.xml')}


class Metrica(SportsDataset):
    r"""Metrica Sports' sample games (anonymized soccer tracking) as scene
    graphs with the node and relation types of :class:`~metatra_pyg.datasets.
    nba.NBA` (``player``, ``ball``; ``teammate``, ``opponent``, ``ball``),
    resampled to the NBA protocol's :obj:`dt`.

    See the module docstring for the formats, the handling of ``NaN`` and the
    split by time. The constructor is
    :class:`~metatra_pyg.datasets.sports.SportsDataset`'s: :obj:`root` is
    the sample-data repository's ``data/`` folder (or a folder with the same
    layout, see :data:`GAMES`), :obj:`domains` are games (all three if
    :obj:`None`), :obj:`target` is the held-out game (:obj:`"test"` is then
    all of it, :obj:`"train"` / :obj:`"val"` those parts of the other
    games), :obj:`split_fractions` the fractions of each game's frame range
    in train, val and test.
    """
    #: game -> its two tracking files, relative to :obj:`root`
    GAMES: Dict[str, Tuple[str, str]] = GAMES
    FOLDS = tuple(GAMES)
    data_folder = 'metrica'
    #: sha256 of the files of :data:`GAMES`, where known
    SHA256: Dict[str, str] = GAME_FILE_SHA256

    @property
    def raw_file_names(self) -> List[str]:
        return [f for g in self.selected_domains for f in self.GAMES[g]]

    @property
    def checksums(self) -> Dict[str, str]:
        return {f: self.SHA256[f] for f in self.raw_file_names
                if f in self.SHA256}

    def file_url(self, name: str) -> str:
        r"""Where :meth:`download` fetches the raw file :obj:`name`."""
        return f'{SAMPLE_DATA_URL}/{name}'

    def download(self) -> None:
        for name in self.raw_file_names:
            download_url(self.file_url(name),
                         osp.join(self.raw_dir, osp.dirname(name)))

    @classmethod
    def read_game(cls, root: str, game: str) -> List[Tracks]:
        r"""The per-period tables of :obj:`game` under :obj:`root` (see
        :func:`~metatra_pyg.io.metrica_csv.read_metrica_csv` and
        :func:`~metatra_pyg.io.epts.read_metrica_epts`)."""
        first, second = (osp.join(osp.expanduser(root), f)
                         for f in cls.GAMES[game])
        if first.endswith('.csv'):
            return read_metrica_csv(first, second)
        return read_metrica_epts(first, second)

    @classmethod
    def domain_tables(cls, root: str, dt: float = 0.4) -> DomainTables:
        r"""Every period of every game of :attr:`GAMES` under :obj:`root`,
        resampled to :obj:`dt` (one table per gap-free segment), tagged by
        game."""
        return [(game, t) for game in cls.GAMES
                for period in cls.read_game(root, game)
                for t in resample_tracks(period, dt)]

    def read_tracks(self) -> DomainTables:
        out = []
        for game in self.selected_domains:
            periods = [t for t in self.read_game(self.raw_dir, game)
                       if len(t)]
            if not periods:
                continue
            part = None if self.whole_domains else self.split
            out += [(game, t) for period in hold_out_by_frame_range(
                        periods, part, self.cuts)
                    for t in resample_tracks(period, self.dt)]
        return out


class MetricaExcerpt(Metrica):
    r"""The Metrica tracking that is staged when the sample games are not:
    kloppy's EPTS test excerpt (:data:`EXCERPTS`), one pseudo-game of two
    2-s segments, as :class:`Metrica` scenes (same node and relation types,
    resampled to :obj:`dt`). :obj:`root` is the staged ``metrica/`` folder
    (or any folder with ``kloppy_test_excerpts/`` in it); a missing file is
    fetched from kloppy's repository at version :data:`KLOPPY_VERSION` and
    checked against its sha256.

    An excerpt, not a benchmark: at :obj:`dt` = 0.2 s each segment has 10
    steps, so a protocol of 3 observed + 5 predicted steps gives 6 windows
    (3 per segment); the NBA protocol (5 + 10 steps of 0.4 s, 6 s) gives
    none. Use it as a transfer target (:obj:`target="kloppy_epts_excerpt"`,
    split :obj:`"test"`: all of it).

    .. statistics:

    **Statistics** (default options, obs_len=3, pred_len=5, dt=0.2;
    edges at the last observed frame; written by
    ``python -m benchmarks.dataset_tables``):

    .. list-table::
        :header-rows: 1

        * - protocol
          - fold
          - split
          - #windows
          - #player
          - #ball
          - #player-teammate-player edges
          - #player-opponent-player edges
          - #player-ball_link-ball edges
          - #ball-ball_link-player edges
        * - loo
          - kloppy_epts_excerpt
          - test
          - 6
          - 114
          - 6
          - 972
          - 1,080
          - 114
          - 114

    .. end statistics
    """
    GAMES = EXCERPTS
    FOLDS = tuple(EXCERPTS)
    SHA256 = {f: STAGED_SHA256[f] for files in EXCERPTS.values()
              for f in files}

    def file_url(self, name: str) -> str:
        return f'{KLOPPY_FILES_URL}/{osp.basename(name)}'
