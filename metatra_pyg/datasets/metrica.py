"""Metrica Sports tracking (soccer, the NBA -> soccer transfer target): the
sample games in the CSV pair format (:mod:`metatra_pyg.io.metrica_csv`) and
the FIFA EPTS text + XML metadata format (:mod:`metatra_pyg.io.epts`).

Coordinates are in meters on the 105 x 68 m pitch. A ``NaN`` position means
the player is not on the pitch (or the ball is not tracked): that agent has
**no row** at that frame, so a window keeps only agents present at all of
its frames. Tracks are split by period (and at frame gaps), resampled from
25 fps to :obj:`dt` (see
:func:`~metatra_pyg.datasets.resample.resample_tracks`), and windowed inside
each segment. The domain of a scene is its game; each game is split by time:
the first 70% / next 10% / last 20% of its frame range are train / val /
test (:func:`~metatra_pyg.datasets.splits.hold_out_by_frame_range`).
"""
import os.path as osp
from typing import Dict, List

from torch_geometric.data import download_url

from metatra_pyg.data import Tracks
from metatra_pyg.datasets.resample import resample_tracks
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
    FOLDS = tuple(GAMES)

    @property
    def raw_file_names(self) -> List[str]:
        return [f for g in self.selected_domains for f in GAMES[g]]

    @property
    def checksums(self) -> Dict[str, str]:
        return {f: GAME_FILE_SHA256[f] for f in self.raw_file_names
                if f in GAME_FILE_SHA256}

    def download(self) -> None:
        for name in self.raw_file_names:
            download_url(f'{SAMPLE_DATA_URL}/{name}',
                         osp.join(self.raw_dir, osp.dirname(name)))

    @staticmethod
    def read_game(root: str, game: str) -> List[Tracks]:
        r"""The per-period tables of :obj:`game` under :obj:`root` (see
        :func:`~metatra_pyg.io.metrica_csv.read_metrica_csv` and
        :func:`~metatra_pyg.io.epts.read_metrica_epts`)."""
        first, second = (osp.join(osp.expanduser(root), f)
                         for f in GAMES[game])
        if first.endswith('.csv'):
            return read_metrica_csv(first, second)
        return read_metrica_epts(first, second)

    @classmethod
    def domain_tables(cls, root: str, dt: float = 0.4) -> DomainTables:
        r"""Every period of every game of :data:`GAMES` under :obj:`root`,
        resampled to :obj:`dt` (one table per gap-free segment), tagged by
        game."""
        return [(game, t) for game in GAMES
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
