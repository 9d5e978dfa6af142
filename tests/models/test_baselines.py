import math

import numpy as np
import torch
from torch_geometric.loader import DataLoader

from metatra_pyg.data import (NeighborRelation, SceneBuilder, SceneSchema,
                              Tracks, scenes_from_tracks)
from metatra_pyg.models.baselines import CVMS, ConstantVelocity

SCHEMA = SceneSchema(('pedestrian', ), (NeighborRelation(2.0), ))


def straight_batch():
    rows = [(f, a, 0.3 * f, 0.1 * a * f) for a in range(3) for f in range(20)]
    r = np.array(rows, dtype=float)
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'line')
    scenes = scenes_from_tracks(tracks, SceneBuilder(SCHEMA, 8, 12), 'd')
    return next(iter(DataLoader(scenes, batch_size=10)))


def test_constant_velocity_is_exact_on_straight_lines():
    batch = straight_batch()
    pred = ConstantVelocity(12).sample(batch, 1)['pedestrian']
    assert pred.shape == (1, 3, 12, 2)
    assert torch.allclose(pred[0], batch['pedestrian'].y, atol=1e-5)


def test_cvms_heading_noise():
    batch = straight_batch()
    gen = torch.Generator().manual_seed(0)
    pred = CVMS(12, 25.0).sample(batch, 2000, generator=gen)['pedestrian']
    assert pred.shape == (2000, 3, 12, 2)
    x = batch['pedestrian'].x
    step = pred[:, :, 0] - x[None, :, -1, :2]
    # Speed is kept, heading spread is ~25 degrees.
    assert torch.allclose(step.norm(dim=-1),
                          x[:, -1, 2:4].norm(dim=-1).expand(2000, -1),
                          atol=1e-5)
    heading = torch.atan2(step[..., 1], step[..., 0]) - torch.atan2(
        x[:, -1, 3], x[:, -1, 2])
    assert abs(math.degrees(heading.std().item()) - 25.0) < 1.5
    again = CVMS(12).sample(batch, 2000,
                            torch.Generator().manual_seed(0))['pedestrian']
    assert torch.equal(pred, again)
