r"""Tutorial: the MGTP meta-learner around a backbone of your own.

:func:`~metatra_pyg.meta.train_mgtp` trains any module with the small
protocol of :class:`~metatra_pyg.meta.MetaLearnable`: a :obj:`loss(batch)`
that depends on the weights only through the registered parameters (MGTP
evaluates it under substituted parameters, twice differentiable for the
second-order update), a :obj:`sample(batch, k, generator)` for validation
and a :obj:`config` dict. Here the backbone is a small relation-attention
regressor, meta-trained on the synthetic crowds with one domain held out
(MetaMix needs the latent hooks of :class:`~metatra_pyg.meta.LatentModel`,
so it is off)::

    python examples/mgtp_own_backbone.py --out runs/mgtp_tutorial
"""
import argparse
from typing import Dict, Optional

import torch
from torch import Tensor
from torch_geometric.data import HeteroData

from metatra_pyg.datasets import SyntheticCrowds
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.meta import MGTPConfig, train_mgtp
from metatra_pyg.nn import RelationAttention


class RelationRegressor(torch.nn.Module):
    r"""Observed displacements -> relation attention -> future positions
    relative to the last observed one (one deterministic future).

    Args:
        metadata: Node and edge types of the scenes.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
        hidden (int): Hidden size.
    """
    def __init__(self, metadata, obs_len: int, pred_len: int,
                 hidden: int = 16) -> None:
        super().__init__()
        self.config = dict(obs_len=obs_len, pred_len=pred_len,
                           hidden=hidden)
        self.node_types = metadata[0]
        self.pred_len = pred_len
        self.embed = torch.nn.Linear(2 * obs_len, hidden)
        self.conv = RelationAttention(hidden, hidden, metadata, heads=2)
        self.head = torch.nn.Linear(2 * hidden, 2 * pred_len)

    def forward(self, batch: HeteroData) -> Dict[str, Tensor]:
        h = {nt: torch.tanh(self.embed(batch[nt].x[..., 2:].flatten(1)))
             for nt in self.node_types}
        mixed = self.conv(h, batch.edge_index_dict)
        return {nt: batch[nt].x[:, -1:, :2] + self.head(torch.cat(
            [h[nt], mixed[nt]], -1)).view(-1, self.pred_len, 2).cumsum(1)
            for nt in self.node_types}

    def loss(self, batch: HeteroData) -> Tensor:
        out = self(batch)
        return torch.stack([((out[nt] - batch[nt].y)**2).sum(-1).mean()
                            for nt in self.node_types]).mean()

    def sample(self, batch: HeteroData, k: int,
               generator: Optional[torch.Generator] = None
               ) -> Dict[str, Tensor]:
        return {nt: y.expand(k, -1, -1, -1) for nt, y in self(batch).items()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--out', default='runs/mgtp_tutorial')
    p.add_argument('--outer-steps', type=int, default=20)
    p.add_argument('--tiny', action='store_true',
                   help='fewer frames and two outer steps')
    args = p.parse_args()
    frames = {'train': 60, 'val': 30, 'test': 30} if args.tiny else {
        'train': 300, 'val': 100, 'test': 100}
    splits = SyntheticCrowds.leave_one_domain_out(
        'plaza', obs_len=4, pred_len=3, frames_per_split=frames)
    train_set, val_set, test_set = splits
    torch.manual_seed(0)
    model = RelationRegressor(train_set.schema.metadata(), 4, 3)
    config = MGTPConfig(outer_steps=2 if args.tiny else args.outer_steps,
                        paths=2, serial_steps=2, batch_size=4,
                        serial_optimizer='adam', outer_lr=1.0,
                        metamix='off', val_every=1, val_k=1, threads=1,
                        progress=False)
    history = train_mgtp(model, train_set, val_set, config, args.out)
    res = evaluate(model, test_set, k=1, progress=False)
    print(f'{len(history["steps"])} outer steps; on the held-out plaza: '
          f'ADE {res["minADE"]:.3f} / FDE {res["minFDE"]:.3f} m')


if __name__ == '__main__':
    main()
