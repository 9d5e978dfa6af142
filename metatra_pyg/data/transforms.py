r"""Scene transforms (PyG :class:`~torch_geometric.transforms.BaseTransform`
subclasses): training-time augmentations of scene graphs, and
:class:`TimeExpand`, which stores the time-expanded per-frame relations of a
scene once so that no forward pass rebuilds them.

Each one maps the positions and displacements in :obj:`x` (columns 0-3) and
the future :obj:`y` of every node type by the same linear map about the
scene origin; :obj:`origin` stays, so only the training view changes. The
relations were computed from the unmapped positions: rotations and flips keep
all distances, :class:`RandomScale` changes them (a neighbourhood radius then
holds in the unscaled scene).

* :class:`RandomRotation`: a uniform angle;
* :class:`RandomFlip`: a mirror image about the x axis with probability
  :obj:`p` (turns left-hand into right-hand traffic);
* :class:`RandomScale`: a factor drawn log-uniformly from :obj:`[low,
  high]`; at a fixed step length it scales speeds too, so it stands in for
  domains whose agents walk faster or slower (ETH-UCY's eth scene: 2.3 m/s
  on average against 0.6-1.4 m/s in the other scenes).

:func:`augmentation` chains them from a config dict (:class:`SceneMaps`).
"""
import copy
import math
from typing import Dict, List, Optional, Sequence

import torch
from torch import Tensor
from torch_geometric.data import HeteroData
from torch_geometric.transforms import BaseTransform

from metatra_pyg.data.scene import (TIME_EDGE_INDEX, SceneGraph,
                                    time_edge_index_dict)


class TimeExpand(BaseTransform):
    r"""Stores every edge type's per-frame relation on agent-frame nodes
    (node :obj:`(i, t)` is :obj:`i * T + t`, see
    :func:`~metatra_pyg.data.time_expanded_edge_index`) as
    :obj:`time_edge_index` :obj:`[2, E']`, which
    :class:`~metatra_pyg.nn.DualTT` and :class:`~metatra_pyg.models.MetaTra`
    then read instead of expanding :obj:`frame_edge_index` and
    :obj:`frame_edge_time` on every call.

    Returns a :class:`~metatra_pyg.data.SceneGraph` (a plain
    :class:`HeteroData` is converted, sharing its tensors), whose batching
    offsets :obj:`time_edge_index` by :obj:`N * T` per scene, so it may be a
    dataset's :obj:`transform` or :obj:`pre_transform` and also applies to a
    batch.
    """
    def forward(self, data: HeteroData) -> SceneGraph:
        if not isinstance(data, SceneGraph):
            data = SceneGraph.from_dict(data.to_dict())
        for edge_type, index in time_edge_index_dict(data).items():
            data[edge_type][TIME_EDGE_INDEX] = index
        return data


class LinearSceneMap(BaseTransform):
    r"""Base class: applies the :obj:`[2, 2]` matrix of :meth:`matrix`
    (acting on row vectors) to every node type's positions, displacements
    and future."""
    def __init__(self, generator: Optional[torch.Generator] = None) -> None:
        self.generator = generator

    def uniform(self) -> float:
        r"""A draw from :obj:`U(0, 1)` of the transform's generator."""
        return torch.rand(1, generator=self.generator).item()

    def matrix(self) -> Optional[Tensor]:
        r"""The map of one scene; :obj:`None` leaves it unchanged."""
        raise NotImplementedError

    def forward(self, data: HeteroData) -> HeteroData:
        return apply_maps(data, [self.matrix()])


def apply_maps(data: HeteroData, matrices: List[Optional[Tensor]]
               ) -> HeteroData:
    r"""A copy of :obj:`data` with the :obj:`[2, 2]` maps applied one after
    another (:obj:`None` entries skipped) to every node type's positions,
    displacements (:obj:`x[..., :4]`) and future :obj:`y`.

    The copy is shallow: new :obj:`x` and :obj:`y` tensors replace the old
    ones in the copy's node stores, and the rest (edges, ids) is shared, not
    copied, so the input scene is left as it was."""
    matrices = [mat for mat in matrices if mat is not None]
    if not matrices:
        return data
    data = copy.copy(data)
    for nt in data.node_types:
        store = data[nt]
        x, y = store.x, store.y
        for mat in matrices:
            x = torch.cat([x[..., :2] @ mat, x[..., 2:4] @ mat, x[..., 4:]],
                          dim=-1)
            y = y @ mat
        store.x, store.y = x, y
    return data


class SceneMaps(BaseTransform):
    r"""Several :class:`LinearSceneMap` transforms in a row: each draws its
    map in turn and the maps are applied in that order, so the output
    equals that of :obj:`Compose(transforms)`, from one copy of the scene
    instead of one per map.

    Args:
        transforms (Sequence[LinearSceneMap]): The maps, first applied
            first.
    """
    def __init__(self, transforms: Sequence[LinearSceneMap]) -> None:
        self.transforms = list(transforms)

    def forward(self, data: HeteroData) -> HeteroData:
        return apply_maps(data, [t.matrix() for t in self.transforms])

    def __repr__(self) -> str:
        inner = ', '.join(repr(t) for t in self.transforms)
        return f'{self.__class__.__name__}([{inner}])'


class RandomRotation(LinearSceneMap):
    r"""Rotates a scene about its origin by a uniformly drawn angle.

    Args:
        max_degrees (float): Angles are drawn from
            :obj:`[-max_degrees, max_degrees]`.
        generator (torch.Generator, optional): Source of the angles (the
            global RNG if :obj:`None`).
    """
    def __init__(self, max_degrees: float = 180.0,
                 generator: Optional[torch.Generator] = None) -> None:
        super().__init__(generator)
        self.max_degrees = max_degrees

    def matrix(self) -> Tensor:
        angle = math.radians(self.max_degrees) * (self.uniform() * 2 - 1)
        c, s = math.cos(angle), math.sin(angle)
        return torch.tensor([[c, s], [-s, c]])

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}(max_degrees={self.max_degrees})'


class RandomFlip(LinearSceneMap):
    r"""Mirrors a scene about its x axis (:obj:`y -> -y`) with probability
    :obj:`p`.

    Args:
        p (float): Probability of a flip. (default: :obj:`0.5`)
        generator (torch.Generator, optional): Source of the draws.
    """
    def __init__(self, p: float = 0.5,
                 generator: Optional[torch.Generator] = None) -> None:
        super().__init__(generator)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f'p must be in [0, 1] (got {p})')
        self.p = p

    def matrix(self) -> Optional[Tensor]:
        if self.uniform() >= self.p:
            return None
        return torch.tensor([[1.0, 0.0], [0.0, -1.0]])

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}(p={self.p})'


class RandomScale(LinearSceneMap):
    r"""Scales a scene about its origin by a factor drawn log-uniformly from
    :obj:`[low, high]`.

    Args:
        low (float): Smallest factor (> 0).
        high (float): Largest factor (>= :obj:`low`).
        generator (torch.Generator, optional): Source of the draws.
    """
    def __init__(self, low: float, high: float,
                 generator: Optional[torch.Generator] = None) -> None:
        super().__init__(generator)
        if not 0.0 < low <= high:
            raise ValueError(f'need 0 < low <= high (got {low}, {high})')
        self.low, self.high = low, high

    def matrix(self) -> Tensor:
        lo, hi = math.log(self.low), math.log(self.high)
        factor = math.exp(lo + (hi - lo) * self.uniform())
        return torch.eye(2) * factor

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}({self.low}, {self.high})'


#: The ``scale`` value of an ``augment`` section that sets the range from
#: the source domains' speeds (see :func:`augmentation`).
SOURCE_SPEEDS = 'source_speeds'


def augmentation(config: Dict, speed_ratio: float = 1.0
                 ) -> Optional[BaseTransform]:
    r"""The training transform of an ``augment`` config section.

    Args:
        config (Dict): Keys ``rotate`` (bool), ``flip`` (bool) and ``scale``
            (``[low, high]``, :obj:`"source_speeds"` or ``None``); missing
            keys are off. :obj:`"source_speeds"` scales log-uniformly in
            :obj:`[1 / r, r]` with :obj:`r = speed_ratio`, the ratio of the
            fastest to the slowest source domain's mean speed (so that the
            scenes span the speed shift seen among the sources, in both
            directions).
        speed_ratio (float, optional): :obj:`r` of :obj:`"source_speeds"`
            (at least 1). (default: :obj:`1.0`)

    Returns:
        The transforms in the order scale, flip, rotation (a
        :class:`SceneMaps` when there are several), or :obj:`None` when all
        are off.
    """
    unknown = set(config) - {'rotate', 'flip', 'scale'}
    if unknown:
        raise KeyError(f'unknown augment keys {sorted(unknown)}; expected '
                       f'rotate, flip, scale')
    transforms: List[LinearSceneMap] = []
    scale = config.get('scale')
    if scale == SOURCE_SPEEDS:
        if not speed_ratio >= 1.0:
            raise ValueError(f'speed_ratio must be >= 1 (got {speed_ratio})')
        transforms.append(RandomScale(1.0 / speed_ratio, speed_ratio))
    elif isinstance(scale, str):
        raise ValueError(f'augment scale must be [low, high] or '
                         f'{SOURCE_SPEEDS!r} (got {scale!r})')
    elif scale:
        transforms.append(RandomScale(*scale))
    if config.get('flip'):
        transforms.append(RandomFlip())
    if config.get('rotate'):
        transforms.append(RandomRotation())
    if not transforms:
        return None
    return transforms[0] if len(transforms) == 1 else SceneMaps(transforms)
