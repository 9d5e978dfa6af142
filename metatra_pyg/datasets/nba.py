"""NBA SportVU tracking: SocialVAE's clips by home team (:class:`NBA`), and
the GroupNet / LED array forms (:class:`NBAArrays`).

**SocialVAE clips** (:class:`NBA`). Four gzip CSV tables
``socialvae_clips_5home/{rebound,score}_{train,test}.csv.gz`` (read by
:mod:`metatra_pyg.io.socialvae_nba`, which states the format), for the clips
whose home team is CLE, GSW, SAS, OKC or NYK. Each clip is resampled to
:obj:`dt` by linear interpolation on the regular grid ``k * dt`` from its
first frame (see :func:`~metatra_pyg.data.resample.resample_tracks`),
and cut into windows of :obj:`obs_len + pred_len` steps inside the clip. The
domain of a scene is the home team. SocialVAE's own train/test folders split
clips, not games, and are ignored: the games of each home team are ranked by
the sha256 of their game id and the first 70% / next 10% / last 20%
(rounded) go to train / val / test, so no game is on two sides
(:func:`~metatra_pyg.datasets.splits.rank_split`).

**Arrays** (:class:`NBAArrays`). GroupNet's ``train.npy`` / ``test.npy`` and
LED's ``past.npy`` + ``future.npy`` (see :mod:`metatra_pyg.io.nba_arrays`),
converted to meters.
"""
import os
import os.path as osp
from dataclasses import replace
from typing import Any, Dict, List, Optional, Sequence, Tuple

from torch_geometric.data import download_url

from metatra_pyg.data import SceneSchema, Tracks
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.data.resample import resample_tracks
from metatra_pyg.datasets.splits import (DomainTables, rank_split,
                                         split_bounds)
from metatra_pyg.datasets.sports import SPORTS_SCHEMA, SportsDataset
from metatra_pyg.io.integrity import load_checksums
from metatra_pyg.io.nba_arrays import ARRAY_FORMATS, read_nba_arrays
from metatra_pyg.io.socialvae_nba import (SOCIALVAE_FRAME_STEP, NBAClip,
                                          check_sides, read_socialvae_clips,
                                          write_clip_tables)

#: The five home teams whose clips are staged (the domains of :class:`NBA`).
HOME_TEAMS = ('CLE', 'GSW', 'SAS', 'OKC', 'NYK')
SOCIALVAE_COMMIT = 'eb23cbae562bac2c2dcf0d81529e6ab2ac280962'
SOCIALVAE_ARCHIVE_URL = ('https://github.com/xupei0610/SocialVAE/archive/'
                         f'{SOCIALVAE_COMMIT}.zip')
#: Folder of the clip tables under the dataset root.
CLIP_FOLDER = 'socialvae_clips_5home'
#: sha256 of the clip tables, relative to the dataset root.
CLIP_TABLE_SHA256 = load_checksums('nba_clips')
#: sha256 of the staged files the datasets do not read (``games.json`` is
#: the game list used to check the clip names; the LED excerpt is a sample of
#: :class:`NBAArrays`' LED form).
STAGED_SHA256 = load_checksums('nba_staged')


def clip_tables(clip: NBAClip, dt: float) -> List[Tracks]:
    r"""The clip resampled to :obj:`dt` (see
    :func:`~metatra_pyg.data.resample.resample_tracks`), one table per
    gap-free segment, each with :obj:`source` the clip name."""
    return [replace(t, source=clip.name) for t in resample_tracks(
        clip.tracks, dt, SOCIALVAE_FRAME_STEP)]


class NBA(SportsDataset):
    r"""NBA SportVU clips of SocialVAE (2015-16 season) for the home-team
    domains CLE, GSW, SAS, OKC and NYK, as scene graphs (node types
    ``player``, ``ball``; relations ``teammate``, ``opponent``, ``ball``).

    See the module docstring for the format, the resampling and the split by
    game; at the default 5 + 10 steps of 0.4 s a window spans 5.6 s, which
    only ``score`` clips reach (``rebound`` clips last 2.3-5.3 s). The
    constructor is :class:`~metatra_pyg.datasets.sports.SportsDataset`'s:
    :obj:`domains` are home teams, :obj:`target` is the held-out home team
    (:obj:`"test"` is then every clip of it, :obj:`"train"` / :obj:`"val"`
    the games of the other four), :obj:`split_fractions` the fractions of
    each home team's games in train, val and test; :obj:`root` holds
    ``socialvae_clips_5home/`` (e.g. ``$METATRA_DATA/nba``).
    """
    FOLDS = HOME_TEAMS
    data_folder = 'nba'
    #: The protocol without :obj:`target`: the split by game.
    standard_protocol = 'games'

    @property
    def raw_file_names(self) -> List[str]:
        return list(CLIP_TABLE_SHA256)

    @property
    def checksums(self) -> Dict[str, str]:
        return CLIP_TABLE_SHA256

    def download(self) -> None:
        archive = download_url(SOCIALVAE_ARCHIVE_URL, self.raw_dir)
        write_clip_tables(archive, osp.join(self.raw_dir, CLIP_FOLDER),
                          HOME_TEAMS)
        os.remove(archive)

    @staticmethod
    def read_clips(root: str) -> List[NBAClip]:
        r"""Every clip of the four tables under :obj:`root` (all teams, all
        splits), after :func:`~metatra_pyg.io.socialvae_nba.check_sides`."""
        clips = [c for name in CLIP_TABLE_SHA256 for c in
                 read_socialvae_clips(osp.join(osp.expanduser(root), name))]
        check_sides(clips)
        return clips

    @classmethod
    def domain_tables(cls, root: str, dt: float = 0.4) -> DomainTables:
        r"""Every clip of the four tables, resampled to :obj:`dt` (one table
        per gap-free segment), tagged by home team."""
        return [(clip.home, tracks) for clip in cls.read_clips(root)
                for tracks in clip_tables(clip, dt)]

    @classmethod
    def split_tables(cls, root: str, split: str, dt: float = 0.4,
                     split_fractions: Sequence[float] = (0.7, 0.1, 0.2)
                     ) -> DomainTables:
        r"""The clips of the games in :obj:`split` of the split by game (the
        standard protocol, :obj:`target=None`), resampled to :obj:`dt`,
        tagged by home team; nothing is processed or cached."""
        return cls._tables(cls.read_clips(root), split, HOME_TEAMS, False,
                           split_bounds(split_fractions), dt)

    @staticmethod
    def _tables(clips: Sequence[NBAClip], split: str,
                domains: Sequence[str], whole_domains: bool,
                cuts: Tuple[float, float], dt: float) -> DomainTables:
        # The clips of the home teams in domains, all of them or those of
        # the games of split, resampled to dt.
        split_of = rank_split({c.game_id: c.home for c in clips}, cuts)
        out = []
        for clip in clips:
            if clip.home not in domains or not (
                    whole_domains or split_of[clip.game_id] == split):
                continue
            out += [(clip.home, t) for t in clip_tables(clip, dt)]
        return out

    def read_tracks(self) -> DomainTables:
        return self._tables(self.read_clips(self.raw_dir), self.split,
                            self.selected_domains, self.whole_domains,
                            self.cuts, self.dt)


class NBAArrays(TrajectoryDataset):
    r"""NBA scenes that users bring as GroupNet or LED arrays, as the same
    scene graphs as :class:`NBA` (one scene per array entry, at the format's
    own steps: GroupNet 5 + 10 at 0.4 s, LED 10 + 20 at 0.2 s).

    The files hold no game or team identities, so every scene has the domain
    :obj:`"nba"` and there is no leave-one-domain-out protocol
    (:obj:`target` must be :obj:`None`); ``team`` splits agents 0-4 / 5-9 as
    the arrays order them.

    Args:
        root (str, optional): Folder holding the files: GroupNet
            ``{split}.npy``; LED ``past.npy`` and ``future.npy`` (one split
            per folder, named by :obj:`split`).
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        fmt (str): :obj:`"groupnet"` or :obj:`"led"`.
        **options: The shared options of
            :class:`~metatra_pyg.datasets.TrajectoryDataset`, but
            :obj:`obs_len` and :obj:`pred_len` (the format's steps, fixed:
            :attr:`fixed_options`); :obj:`target` is always :obj:`None` (see
            above), :obj:`relations` default to those of
            :data:`~metatra_pyg.datasets.sports.SPORTS_SCHEMA`.
    """
    raw_folder = None  # the files lie in root itself
    data_folder = 'nba'
    domain = 'nba'
    node_types = SPORTS_SCHEMA.node_types
    fixed_options = ('obs_len', 'pred_len')
    default_relation_rules = SPORTS_SCHEMA.relations

    def __init__(self, root: Optional[str] = None, split: str = 'train', *,
                 fmt: str = 'groupnet', **options: Any) -> None:
        options = self.resolve_options(options)
        if options['target'] is not None:
            raise ValueError(f'{type(self).__name__} has the single domain '
                             f'{self.domain!r} (the arrays carry no team or '
                             f'game identities); use NBA.'
                             f'leave_one_domain_out for home-team domains')
        if fmt not in ARRAY_FORMATS:
            raise ValueError(f'fmt must be one of {sorted(ARRAY_FORMATS)} '
                             f'(got {fmt!r})')
        self.fmt = fmt
        spec = ARRAY_FORMATS[fmt]
        super().__init__(root, split, obs_len=spec.obs_len,
                         pred_len=spec.pred_len, **options)

    @property
    def raw_file_names(self) -> List[str]:
        return [f.format(split=self.split)
                for f in ARRAY_FORMATS[self.fmt].files]

    @property
    def checksums(self) -> Dict[str, str]:
        # Users' own files: no published checksums; shapes are checked.
        return {}

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(self.node_types, self.relations)

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'fmt': self.fmt}

    def download(self) -> None:
        raise FileNotFoundError(
            f'{", ".join(self.raw_paths)} not found. These arrays are not '
            f'downloadable here: obtain {ARRAY_FORMATS[self.fmt].where} and '
            f'put them at those paths.')

    def read_tracks(self) -> DomainTables:
        return [(self.domain, t)
                for t in read_nba_arrays(self.raw_paths, self.fmt)]

    @classmethod
    def domain_tables(cls, root: str, split: str = 'test',
                      fmt: str = 'groupnet') -> DomainTables:
        r"""Every scene of the :obj:`split` arrays under :obj:`root`, all in
        the domain :obj:`"nba"`."""
        if fmt not in ARRAY_FORMATS:
            raise ValueError(f'fmt must be one of {sorted(ARRAY_FORMATS)} '
                             f'(got {fmt!r})')
        paths = [osp.join(osp.expanduser(root), f.format(split=split))
                 for f in ARRAY_FORMATS[fmt].files]
        return [(cls.domain, t) for t in read_nba_arrays(paths, fmt)]
