r"""Scene transforms (PyG ``transform`` callables)."""
import math
from typing import Optional

import torch
from torch_geometric.data import HeteroData


class RandomRotation:
    r"""Rotates a scene about its origin by a uniformly drawn angle.

    Positions and displacements in :obj:`x` and the future :obj:`y` of every
    node type turn together; distances, and so the relations, are unchanged,
    and :obj:`origin` stays, so only the training view changes. Meant as a
    training-time augmentation.

    Args:
        max_degrees (float): Angles are drawn from
            :obj:`[-max_degrees, max_degrees]`.
        generator (torch.Generator, optional): Source of the angles (the
            global RNG if :obj:`None`).
    """
    def __init__(self, max_degrees: float = 180.0,
                 generator: Optional[torch.Generator] = None) -> None:
        self.max_degrees = max_degrees
        self.generator = generator

    def __call__(self, data: HeteroData) -> HeteroData:
        data = data.clone()
        u = torch.rand(1, generator=self.generator).item() * 2 - 1
        angle = math.radians(self.max_degrees) * u
        c, s = math.cos(angle), math.sin(angle)
        rot = torch.tensor([[c, s], [-s, c]])  # row vectors: v @ rot
        for nt in data.node_types:
            store = data[nt]
            x = store.x
            store.x = torch.cat([x[..., :2] @ rot, x[..., 2:4] @ rot,
                                 x[..., 4:]], dim=-1)
            store.y = store.y @ rot
        return data

    def __repr__(self) -> str:
        return f'{self.__class__.__name__}(max_degrees={self.max_degrees})'
