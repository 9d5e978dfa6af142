r"""Tutorial: :class:`~metatra_pyg.nn.RelationAttention` and
:class:`~metatra_pyg.nn.DualTT` in your own model, on your own
:class:`~torch_geometric.data.HeteroData`.

A toy scene with two node types (pedestrians and cyclists) and three
relations; a model of your own encodes each agent's observed track with
Dual-TT, mixes the agents once more with a relation attention layer and
predicts the future displacements with a linear head, trained with Adam on
a squared error::

    python examples/own_model_dual_tt.py [--steps 100]
"""
import argparse
from typing import Dict, List, Tuple

import torch
from torch import Tensor
from torch_geometric.data import Batch, HeteroData

from metatra_pyg.nn import DualTT, RelationAttention

OBS, PRED, FEATURES = 8, 4, 4
EDGE_TYPES = [('ped', 'near', 'ped'), ('bike', 'near', 'ped'),
              ('ped', 'near', 'bike')]


def toy_scene(num_ped: int = 6, num_bike: int = 3) -> HeteroData:
    r"""Agents moving at constant velocities; :obj:`x` holds position and
    displacement per observed step, :obj:`y` the future displacements."""
    data = HeteroData()
    for nt, n, speed in [('ped', num_ped, 0.5), ('bike', num_bike, 1.5)]:
        start, vel = torch.randn(n, 2) * 3, torch.randn(n, 2) * speed
        t = torch.arange(OBS + PRED, dtype=torch.float).view(1, -1, 1)
        pos = start[:, None] + vel[:, None] * t
        step = torch.cat([torch.zeros(n, 1, 2), pos.diff(dim=1)], dim=1)
        data[nt].x = torch.cat([pos, step], dim=-1)[:, :OBS]
        data[nt].y = step[:, OBS:]
    for src, rel, dst in EDGE_TYPES:  # every pair closer than 4 m
        close = torch.cdist(data[src].x[:, -1, :2], data[dst].x[:, -1, :2])
        if src == dst:
            close.fill_diagonal_(float('inf'))
        data[src, rel, dst].edge_index = (close < 4).nonzero().t()
    return data


class MyPredictor(torch.nn.Module):
    r"""Dual-TT features, one more relation attention layer, a linear
    head.

    Args:
        metadata (Tuple[List[str], List[Tuple[str, str, str]]]): Node and
            edge types.
        hidden (int): Size of each Dual-TT path.
    """
    def __init__(self, metadata: Tuple[List[str], List[Tuple[str, str, str]]],
                 hidden: int = 16) -> None:
        super().__init__()
        self.encoder = DualTT(FEATURES, hidden, metadata, heads=2,
                              num_layers=1)
        self.mix = RelationAttention(2 * hidden, 2 * hidden, metadata,
                                     heads=2)
        self.head = torch.nn.Linear(4 * hidden, PRED * 2)

    def forward(self, data: HeteroData) -> Dict[str, Tensor]:
        h = self.encoder(data.x_dict, data.edge_index_dict)
        mixed = self.mix(h, data.edge_index_dict)
        return {nt: self.head(torch.cat([h[nt], mixed[nt]], -1)).view(
            -1, PRED, 2) for nt in h}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--steps', type=int, default=100)
    args = p.parse_args()
    torch.manual_seed(0)
    batch = Batch.from_data_list([toy_scene() for _ in range(8)])
    model = MyPredictor(batch.metadata())
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)

    def error() -> Tensor:
        return torch.stack([((out - batch[nt].y)**2).mean()
                            for nt, out in model(batch).items()]).mean()

    with torch.no_grad():
        first = float(error())
    for _ in range(args.steps):
        optimizer.zero_grad()
        loss = error()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        last = float(error())
    print(f'squared error {first:.3f} -> {last:.3f} after {args.steps} '
          f'steps')


if __name__ == '__main__':
    main()
