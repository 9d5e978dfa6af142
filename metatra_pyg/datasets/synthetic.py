r"""Built-in synthetic multi-domain crowds as a dataset, the offline default
data: :class:`SyntheticCrowds` simulates every domain
(:mod:`~metatra_pyg.datasets.crowd_simulation`) and builds the same windows
and scenes as the real datasets.
"""
from types import MappingProxyType
from typing import (Any, Dict, List, Mapping, Optional, Sequence, Tuple,
                    Union)

from metatra_pyg.data import (GroupRelation, NeighborRelation, SceneSchema,
                              Tracks)
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.datasets.crowd_simulation import (DOMAINS, GENERATOR_VERSION,
                                                   CrowdParams,
                                                   generate_domain,
                                                   resolve_domains)
from metatra_pyg.datasets.splits import protocol_domains

#: Simulated frames of each domain, per split, by default.
FRAMES_PER_SPLIT: Mapping[str, int] = MappingProxyType(
    {'train': 600, 'val': 150, 'test': 200})

#: The scene schema, the one of ETH-UCY: pedestrians, neighbours within 3 m
#: and walking groups.
SCHEMA = SceneSchema(('pedestrian', ), (NeighborRelation(3.0, 'neighbor'),
                                        GroupRelation(2.0, 0.5, 'group')))


class SyntheticCrowds(TrajectoryDataset):
    r"""Windows of the built-in synthetic crowds (see
    :data:`~metatra_pyg.datasets.crowd_simulation.DOMAINS`), one domain per
    crowd, as scene graphs with the ETH-UCY schema.

    Nothing is downloaded: :meth:`read_tracks` simulates each domain with
    :func:`~metatra_pyg.datasets.crowd_simulation.generate_domain`. The splits
    are independent simulations (split :obj:`k` of :obj:`splits` uses generator
    seed :obj:`3 * seed + k`), so they never share a window.

    .. statistics:

    **Statistics** (default options;
    edges at the last observed frame; written by
    ``python -m benchmarks.dataset_tables``):

    .. list-table::
        :header-rows: 1

        * - protocol
          - fold
          - split
          - #windows
          - #pedestrian
          - #neighbor edges
          - #group edges
        * - loo
          - plaza
          - train
          - 2,199
          - 31,529
          - 148,022
          - 90,742
        * - loo
          - plaza
          - val
          - 481
          - 7,728
          - 42,282
          - 22,442
        * - loo
          - plaza
          - test
          - 181
          - 1,595
          - 2,026
          - 1,034

    .. end statistics

    Args:
        root (str, optional): Folder for the processed scenes.
        split (str): :obj:`"train"`, :obj:`"val"` or :obj:`"test"`.
        domains (Sequence[str or CrowdParams], optional): The domains, by
            name of :data:`~metatra_pyg.datasets.crowd_simulation.DOMAINS` or
            as parameters; all built-in domains if :obj:`None`.
        frames_per_split (Mapping[str, int]): Simulated frames of each
            domain, per split.
        seed (int): Base seed of the simulations.
        **options: The shared options of
            :class:`~metatra_pyg.datasets.TrajectoryDataset`: here
            :obj:`target` is the held-out domain (a name of
            :obj:`domains`): :obj:`"test"` is then that domain alone,
            :obj:`"train"` / :obj:`"val"` the other domains; without it,
            every split simulates every domain. :obj:`relations` default to
            those of :data:`SCHEMA`.
    """
    #: The built-in target domains of :meth:`leave_one_domain_out`.
    FOLDS: Tuple[str, ...] = tuple(DOMAINS)
    data_folder = 'synthetic'
    generated = True
    default_relation_rules = SCHEMA.relations

    def __init__(self, root: Optional[str] = None, split: str = 'train', *,
                 domains: Optional[Sequence[Union[str, CrowdParams]]] = None,
                 frames_per_split: Mapping[str, int] = FRAMES_PER_SPLIT,
                 seed: int = 0, **options: Any) -> None:
        options = self.resolve_options(options)
        params = resolve_domains(domains)
        kept = protocol_domains([p.name for p in params], options['target'],
                                split)
        self.domain_params = [p for p in params if p.name in kept]
        missing = set(self.splits) - set(frames_per_split)
        if missing:
            raise ValueError(f'frames_per_split lacks the splits '
                             f'{sorted(missing)}')
        self.frames_per_split = dict(frames_per_split)
        self.seed = seed
        super().__init__(root, split, **options)

    @property
    def raw_file_names(self) -> List[str]:
        return []

    @property
    def checksums(self) -> Dict[str, str]:
        return {}

    def download(self) -> None:
        r"""Does nothing: the crowds are simulated, not downloaded."""

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(SCHEMA.node_types, self.relations)

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(),
                'generator_version': GENERATOR_VERSION, 'seed': self.seed,
                'num_frames': self.frames_per_split[self.split],
                'domains': list(self.domain_params)}

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        seed = len(self.splits) * self.seed + self.splits.index(self.split)
        return self.domain_tables(self.root, self.domain_params,
                                  self.frames_per_split[self.split], seed)

    @classmethod
    def domain_tables(cls, root: str,
                      domains: Optional[Sequence[Union[str,
                                                       CrowdParams]]] = None,
                      num_frames: int = FRAMES_PER_SPLIT['test'],
                      seed: int = 0) -> List[Tuple[str, Tracks]]:
        r"""One simulated table per domain
        (:func:`~metatra_pyg.datasets.crowd_simulation.generate_domain` with
        generator seed :obj:`seed`); :obj:`root` is not used, as nothing is
        read."""
        return [(p.name, generate_domain(p, num_frames, seed))
                for p in resolve_domains(domains)]
