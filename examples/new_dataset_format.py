r"""Tutorial: a dataset class for a new raw format.

A dataset class is thin: it names its raw files, reads them into
:class:`~metatra_pyg.data.Tracks` tables tagged by domain, and says which
domains each split reads; its constructor declares only :obj:`root`,
:obj:`split` and options of its own, and passes the options every dataset
takes (:obj:`**options`) on. :class:`~metatra_pyg.datasets.TrajectoryDataset`
does the rest (the shared options, Social-GAN windows, scene graphs with the
relation rules of its schema, a cache keyed by every option, checksums, the
leave-one-domain-out protocol). The format here is JSON lines, one object
``{"t": frame, "id": agent, "x": ..., "y": ...}`` per row and one file per
domain; the script writes two such files, builds the fold that holds out
``lobby`` and scores constant velocity on it::

    python examples/new_dataset_format.py --root data/jsonl_demo
"""
import argparse
import json
import os
import os.path as osp
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from metatra_pyg.data import NeighborRelation, SceneSchema, Tracks
from metatra_pyg.datasets import TrajectoryDataset
from metatra_pyg.datasets.splits import hold_out_by_time, protocol_domains
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.models import ConstantVelocity

DT = 0.4  # seconds between rows of a file


def read_jsonl(path: str) -> Tracks:
    r"""One JSON-lines file as a table (in meters, :data:`DT` apart)."""
    rows = [json.loads(line) for line in open(path) if line.strip()]
    return Tracks(frame=[r['t'] for r in rows], agent=[r['id'] for r in rows],
                  xy=[[r['x'], r['y']] for r in rows], dt=DT, unit='m',
                  source=osp.basename(path)).validate()


class JSONLinesCrowds(TrajectoryDataset):
    r"""Pedestrian tracks stored as JSON lines, one file per domain.

    Args:
        root (str, optional): Folder holding :obj:`raw/<domain>.jsonl`.
        split (str): :obj:`"train"`, :obj:`"val"` (the last 20 % of each
            source file) or :obj:`"test"` (the whole target file).
        **options: The options every dataset takes (:obj:`target`, the
            held-out domain; :obj:`obs_len`, :obj:`pred_len`,
            :obj:`relations`, ...; see
            :class:`~metatra_pyg.datasets.TrajectoryDataset`).
    """
    FOLDS = ('hall', 'lobby')
    data_folder = 'jsonl_demo'
    node_types = ('pedestrian', )
    default_relation_rules = (NeighborRelation(3.0, 'neighbor'), )

    def __init__(self, root: Optional[str] = None, split: str = 'train',
                 **options: Any) -> None:
        options = self.resolve_options(options)  # defaults, unknown names
        self.split_domains = protocol_domains(self.FOLDS, options['target'],
                                              split)
        super().__init__(root, split, **options)

    @property
    def schema(self) -> SceneSchema:
        return SceneSchema(self.node_types, self.relations)

    @property
    def raw_file_names(self) -> List[str]:
        return [f'{d}.jsonl' for d in self.FOLDS]

    @property
    def checksums(self) -> Dict[str, str]:
        return {}  # your own files: nothing published to check against

    def download(self) -> None:
        raise FileNotFoundError(f'put {", ".join(self.raw_file_names)} in '
                                f'{self.raw_dir}')

    def processing_options(self) -> Dict[str, Any]:
        return {**super().processing_options(), 'target': self.target}

    def read_tracks(self) -> List[Tuple[str, Tracks]]:
        tables = dict(self.domain_tables(self.root))
        if self.split == 'test':
            return [(d, tables[d]) for d in self.split_domains]
        part = 0 if self.split == 'train' else 1
        return [(d, hold_out_by_time(tables[d], 0.2)[part])
                for d in self.split_domains]

    @classmethod
    def domain_tables(cls, root: str) -> List[Tuple[str, Tracks]]:
        raw = osp.join(osp.expanduser(root), 'raw')
        return [(d, read_jsonl(osp.join(raw, f'{d}.jsonl')))
                for d in cls.FOLDS]


def write_demo_files(raw_dir: str, frames: int = 150) -> None:
    r"""Two domains of walkers crossing a room at different speeds."""
    os.makedirs(raw_dir, exist_ok=True)
    rng = np.random.default_rng(0)
    for domain, speed in [('hall', 0.5), ('lobby', 0.3)]:
        with open(osp.join(raw_dir, f'{domain}.jsonl'), 'w') as f:
            for agent in range(6):
                start, vel = rng.uniform(0, 6, 2), rng.normal(0, speed, 2)
                for t in range(frames):
                    x, y = start + t * vel + rng.normal(0, 0.02, 2)
                    f.write(json.dumps({'t': t, 'id': agent, 'x': x,
                                        'y': y}) + '\n')


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--root', default='data/jsonl_demo')
    args = p.parse_args()
    write_demo_files(osp.join(args.root, 'raw'))
    train, val, test = JSONLinesCrowds.leave_one_domain_out('lobby',
                                                            args.root)
    print(f'{len(train)} train, {len(val)} val, {len(test)} test windows')
    res = evaluate(ConstantVelocity(12), test, k=1, progress=False)
    print(f'constant velocity on lobby: ADE {res["minADE"]:.3f} / '
          f'FDE {res["minFDE"]:.3f} m')


if __name__ == '__main__':
    main()
