r"""Golden checks: a small committed window set on which every shipped model
(``metatra_pyg/weights``) and freshly initialised seeded models have their
minADE20 / minFDE20 pinned, so that a change to the forward maths fails CI
(``tests/test_golden.py``) even when it keeps every shape.

The window set (``tests/golden/windows.pt``) holds :data:`PER_SET` test
windows (evenly spaced among the small ones) of each shipped model's own
test split (the five ETH-UCY folds, NBA by game, SDD TrajNet); it is built
from the staged data once and committed. The pins
(``tests/golden/pins.json``) are the figures of :func:`score` on it::

    METATRA_DATA=../shared/data python -m benchmarks.golden windows
    python -m benchmarks.golden pin      # after a deliberate change
    python -m benchmarks.golden check    # what the test does

A new decoder or model variant joins the checks by an entry of
:data:`FRESH` and a re-pin.
"""
import argparse
import json
import os.path as osp
import sys
from typing import Dict, List

import torch
from torch_geometric.loader import DataLoader

from metatra_pyg.data import SceneGraph, SceneSchema
from metatra_pyg.datasets import registry
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.models import MetaTra
from metatra_pyg.apps.predict import load_model
from metatra_pyg.apps.pretrained import available_models, package_manifest

HERE = osp.dirname(osp.abspath(__file__))
GOLDEN = osp.join(osp.dirname(HERE), 'tests', 'golden')
WINDOWS = osp.join(GOLDEN, 'windows.pt')
PINS = osp.join(GOLDEN, 'pins.json')
#: Test windows per shipped model, chosen among those with at most
#: :data:`MAX_AGENTS` agents (NBA's windows all have 11).
PER_SET = 4
MAX_AGENTS = 12
#: The agreement a pin asks for (in the data's unit).
TOLERANCE = 1e-4
#: The evaluation of every pin (that of the committed benchmark figures).
EVAL = {'k': 20, 'batch_size': 256, 'reduction': 'agent', 'seed': 0}
#: Freshly initialised models, built under :obj:`torch.manual_seed(seed)`
#: with the node and edge types and lengths of the window set
#: :obj:`windows` and the constructor options :obj:`model`, and scored
#: untrained (besides their figures, their training loss on the same
#: windows is pinned). Add the pin of a new decoder here, e.g.
#: :obj:`{"name": "metatra_modes", ..., "model": {..., "decoder": "modes"}}`.
FRESH: List[Dict] = [
    {'name': 'metatra_cvae', 'windows': 'eth_ucy/zara1', 'seed': 0,
     'model': {'hidden_channels': 32, 'latent_dim': 8, 'heads': 2,
               'num_layers': 1, 'zeta': 0.1, 'variety_k': 20,
               'input_frame': 'heading', 'edge_features': True,
               'extrapolation': 'velocity'}},
    {'name': 'metatra_modes', 'windows': 'eth_ucy/zara1', 'seed': 0,
     'model': {'hidden_channels': 32, 'heads': 2, 'num_layers': 1,
               'input_frame': 'heading', 'edge_features': True,
               'decoder': 'modes', 'heading': 'last_moving'}},
    {'name': 'metatra_flow', 'windows': 'eth_ucy/zara1', 'seed': 0,
     'model': {'hidden_channels': 32, 'heads': 2, 'num_layers': 1,
               'input_frame': 'heading', 'edge_features': True,
               'decoder': 'flow', 'heading': 'last_moving'}},
]


def shipped_models() -> Dict:
    r"""The models of the package's own manifest, by name."""
    return available_models([package_manifest()])


class WindowSet(list):
    r"""A few scenes of one test split, with the attributes that
    :func:`~metatra_pyg.analysis.evaluation.evaluate` reads of a dataset.

    Args:
        scenes (List[SceneGraph]): The windows.
        schema (SceneSchema): Their node types and relation rules.
        obs_len (int): Observed steps.
        pred_len (int): Predicted steps.
    """
    def __init__(self, scenes: List[SceneGraph], schema: SceneSchema,
                 obs_len: int, pred_len: int) -> None:
        super().__init__(scenes)
        self.schema = schema
        self.obs_len, self.pred_len = obs_len, pred_len


def build_windows() -> Dict[str, Dict]:
    r""":data:`PER_SET` evenly spaced test windows of every shipped model's
    test split, from the staged data, as :meth:`HeteroData.to_dict`
    dicts with the split's schema and lengths."""
    out = {}
    for name, entry in shipped_models().items():
        test = registry.protocol_test_split(
            entry.dataset, registry.default_root(entry.dataset),
            entry.protocol, registry.fold_of(entry.fold, entry.protocol))
        small = [i for i in range(len(test))
                 if test[i].num_nodes <= MAX_AGENTS]
        n = len(small)
        picks = sorted({small[round(i * (n - 1) / (PER_SET - 1))]
                        for i in range(PER_SET)})
        scenes = []
        for i in picks:
            # clones: a window's tensors are views of the whole split's
            scene = {key: {k: v.clone() if torch.is_tensor(v) else v
                           for k, v in store.items()}
                     for key, store in test[i].to_dict().items()}
            store = scene['_global_store']
            store['source'] = osp.basename(store['source'])
            scenes.append(scene)
        out[name] = {'schema': test.schema.to_dict(),
                     'obs_len': test.obs_len, 'pred_len': test.pred_len,
                     'scenes': scenes}
    return out


def load_windows(path: str = WINDOWS) -> Dict[str, WindowSet]:
    r"""The committed window sets, by shipped model name."""
    raw = torch.load(path, weights_only=True)
    return {name: WindowSet([SceneGraph.from_dict(d) for d in w['scenes']],
                            SceneSchema.from_dict(w['schema']),
                            w['obs_len'], w['pred_len'])
            for name, w in raw.items()}


def fresh_model(spec: Dict, windows: WindowSet) -> MetaTra:
    r"""The seeded, untrained model of a :data:`FRESH` entry."""
    torch.manual_seed(spec['seed'])
    return MetaTra(*windows.schema.metadata(), obs_len=windows.obs_len,
                   pred_len=windows.pred_len, **spec['model'])


def _figures(model, scenes: WindowSet) -> Dict[str, float]:
    res = evaluate(model.eval(), scenes, progress=False, **EVAL)
    return {'minADE': res['minADE'], 'minFDE': res['minFDE']}


def score(windows: Dict[str, WindowSet]) -> Dict[str, Dict]:
    r"""The figures to pin: every shipped model on its own windows, every
    :data:`FRESH` model on its windows (and its training loss there)."""
    pins: Dict[str, Dict] = {'models': {}, 'fresh': {}}
    for name in shipped_models():
        pins['models'][name] = _figures(load_model(name), windows[name])
    for spec in FRESH:
        scenes = windows[spec['windows']]
        model = fresh_model(spec, scenes)
        figures = _figures(model, scenes)
        model.train()
        torch.manual_seed(spec['seed'])
        batch = next(iter(DataLoader(scenes, batch_size=len(scenes))))
        with torch.no_grad():
            figures['loss'] = float(model.loss(batch))
        pins['fresh'][spec['name']] = figures
    return pins


def differences(pins: Dict, figures: Dict,
                tolerance: float = TOLERANCE) -> List[str]:
    r"""One line per pinned figure that :obj:`figures` misses or moves by
    more than :obj:`tolerance`, and per figure that has no pin."""
    out = []
    for group in ('models', 'fresh'):
        for name in sorted(set(pins[group]) | set(figures[group])):
            got, want = figures[group].get(name), pins[group].get(name)
            if got is None or want is None:
                out.append(f'{group} {name}: '
                           f'{"not scored" if got is None else "no pin"}')
                continue
            for key, value in want.items():
                if abs(got[key] - value) > tolerance:
                    out.append(f'{group} {name} {key}: {got[key]:.6f} '
                               f'(pinned {value:.6f})')
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('command', choices=['windows', 'pin', 'check'])
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.command == 'windows':
        torch.save(build_windows(), WINDOWS)
        print(f'{WINDOWS}: {osp.getsize(WINDOWS):,} bytes')
        return
    figures = score(load_windows())
    if args.command == 'pin':
        with open(PINS, 'w') as f:
            json.dump(figures, f, indent=1)
            f.write('\n')
        print(json.dumps(figures, indent=1))
        return
    with open(PINS) as f:
        diff = differences(json.load(f), figures)
    print('\n'.join(diff) or 'every pin holds')
    sys.exit(1 if diff else 0)


if __name__ == '__main__':
    main()
