r"""Golden checks (:mod:`benchmarks.golden`): every shipped model and the
freshly initialised models of :data:`benchmarks.golden.FRESH` score their
pinned minADE20 / minFDE20 on the committed window set, and the shipped
models' manifest quotes the results JSON it names."""
import json
import os.path as osp

import pytest
import torch

from benchmarks import golden
from metatra_pyg.apps.predict import load_model
from metatra_pyg.apps.pretrained import package_manifest

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))


@pytest.fixture(scope='module')
def windows():
    return golden.load_windows()


@pytest.fixture(scope='module')
def pins():
    with open(golden.PINS) as f:
        return json.load(f)


def test_window_set_is_small_and_has_no_machine_paths(windows):
    assert osp.getsize(golden.WINDOWS) < 512 * 1024
    raw = torch.load(golden.WINDOWS, weights_only=True)
    for name, entry in raw.items():
        assert len(entry['scenes']) == golden.PER_SET, name
        for scene in entry['scenes']:
            for store in scene.values():
                for value in store.values():
                    if isinstance(value, str):
                        assert '/' not in value and '\\' not in value, value
    assert set(windows) == set(golden.shipped_models())


def test_every_pin_holds(windows, pins):
    figures = golden.score(windows)
    assert set(pins['models']) == set(golden.shipped_models())
    assert set(pins['fresh']) == {spec['name'] for spec in golden.FRESH}
    assert golden.differences(pins, figures) == []


def test_a_changed_weight_breaks_a_pin(windows, pins):
    # The pins see a change that keeps every shape.
    model = load_model('eth_ucy/zara1')
    with torch.no_grad():
        next(model.parameters()).mul_(1.01)
    figures = golden._figures(model, windows['eth_ucy/zara1'])
    want = pins['models']['eth_ucy/zara1']
    assert abs(figures['minADE'] - want['minADE']) > golden.TOLERANCE


def test_shipped_figures_are_those_of_their_results_json():
    with open(package_manifest()) as f:
        models = json.load(f)['models']
    for entry in models:
        with open(osp.join(ROOT, entry['benchmark'])) as f:
            summary = json.load(f)
        fold, _, seed = osp.basename(entry['source'])[:-3].rpartition('_s')
        run, = [r for r in summary['folds'][fold]['runs']
                if r['seed'] == int(seed)]
        assert entry['held_out_minADE20'] == run['minADE'], entry['name']
        assert entry['held_out_minFDE20'] == run['minFDE'], entry['name']
        assert entry['source_val_minADE20'] == run['best_val_minADE'], \
            entry['name']
