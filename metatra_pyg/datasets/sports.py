"""Team-sport tracking (basketball, soccer): what the sport datasets share.

* :data:`SPORTS_SCHEMA`: node types ``player`` and ``ball``; relations
  ``teammate`` and ``opponent`` (:class:`~metatra_pyg.data.TeamRelation`
  over every pair of players on the court or pitch) and ``ball`` (every
  player to the ball and the ball to every player, as two edge types).
* tables are resampled with
  :func:`~metatra_pyg.data.resample.resample_tracks` (one table per
  gap-free segment), so that the windows of a dataset never span a gap, a
  clip boundary or a half-time break.
* :class:`SportsDataset`: the dataset base of the sports with domains (a
  home team, a game): domain selection and the leave-one-domain-out
  protocol (:func:`~metatra_pyg.datasets.splits.protocol_domains`).
"""
import math
from typing import Any, Dict, Optional, Sequence, Tuple, Union

from metatra_pyg.data import (NeighborRelation, SceneSchema,
                              TeamRelation)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.splits import protocol_domains, split_bounds

#: Node and relation types of every sports scene; the relation of players
#: and ball is :obj:`"ball_link"`, a name apart from the node type
#: :obj:`"ball"` (checkpoints of its old name, :obj:`"ball"`, load
#: renamed: :data:`metatra_pyg.engine.checkpoint.RENAMED_EDGE_TYPES`).
SPORTS_SCHEMA = SceneSchema(
    node_types=('player', 'ball'),
    relations=(
        TeamRelation('teammate', same=True, pairs=[('player', 'player')]),
        TeamRelation('opponent', same=False, pairs=[('player', 'player')]),
        NeighborRelation(math.inf, 'ball_link',
                         pairs=[('player', 'ball'), ('ball', 'player')]),
    ))


class SportsDataset(TrajectoryDataset):
    r"""Base of the sports datasets whose scenes come from named domains
    (home teams, games), each split into train / val / test (by game or by
    time, as the subclass documents).

    Without :obj:`target`, a split holds that part of every domain in
    :obj:`domains`. With :obj:`target` (the leave-one-domain-out protocol,
    see :meth:`leave_one_domain_out`), :obj:`"test"` holds *every* scene of
    the target domain and :obj:`"train"` / :obj:`"val"` those parts of the
    other domains. Raw files are read from :obj:`root` itself, in the
    source's own layout. Subclasses set :obj:`FOLDS`, their domains (the
    targets of :meth:`leave_one_domain_out`).

    Args:
        root (str, optional): Folder holding the source files.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        domains (str or Sequence[str], optional): The domains to keep (all of
            :obj:`FOLDS` if :obj:`None`); not with :obj:`target`.
        dt (float): Seconds per step the tracks are resampled to.
        split_fractions (Sequence[float]): Train, val and test fractions.
        **options: The shared options of
            :class:`~metatra_pyg.datasets.TrajectoryDataset`: here
            :obj:`target` is the held-out domain, :obj:`obs_len` and
            :obj:`pred_len` default to 5 and 10 (the NBA protocol) and
            :obj:`relations` to those of :data:`SPORTS_SCHEMA`.
    """
    raw_folder = None  # the files lie in root itself
    FOLDS: Tuple[str, ...] = ()
    node_types = SPORTS_SCHEMA.node_types
    default_options = {'obs_len': 5, 'pred_len': 10}
    default_relation_rules = SPORTS_SCHEMA.relations

    def __init__(self, root: Optional[str] = None, split: str = 'train', *,
                 domains: Union[str, Sequence[str], None] = None,
                 dt: float = 0.4,
                 split_fractions: Sequence[float] = (0.7, 0.1, 0.2),
                 **options: Any) -> None:
        options = self.resolve_options(options)
        target = options['target']
        if target is not None and domains is not None:
            raise ValueError('give domains or target, not both')
        if isinstance(domains, str):
            domains = (domains, )
        domains = self.FOLDS if domains is None else tuple(domains)
        unknown = sorted(set(domains) - set(self.FOLDS))
        if unknown or not domains:
            raise ValueError(f'domains must be a non-empty subset of '
                             f'{self.FOLDS} (got {domains})')
        if not dt > 0:
            raise ValueError(f'dt must be positive (got {dt})')
        self.selected_domains = tuple(sorted(set(
            protocol_domains(domains, target, split))))
        self.dt = float(dt)
        self.split_fractions = tuple(float(f) for f in split_fractions)
        self.cuts = split_bounds(self.split_fractions)
        super().__init__(root, split, **options)

    @property
    def whole_domains(self) -> bool:
        r"""Whether this split holds every scene of its domains (the target
        side of the leave-one-domain-out protocol)."""
        return self.target is not None and self.split == 'test'

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(self.node_types, self.relations)

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'dt': self.dt,
                'domains': self.selected_domains, 'target': self.target,
                'split_fractions': self.split_fractions}
