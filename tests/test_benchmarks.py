r"""The benchmarks are a package whose modules import (``python -m
benchmarks.<name>``), and the committed checkpoints keep to the contents and
size budget of ``benchmarks/README.md``."""
import argparse
import glob
import json
import importlib
import os
import os.path as osp
import shutil

import pytest
import torch

from metatra_pyg.apps.experiment import read_config

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
BENCHMARKS = osp.join(ROOT, 'benchmarks')
CHECKPOINTS = sorted(glob.glob(osp.join(BENCHMARKS, 'checkpoints', '*')))
MiB = 1 << 20
#: The budget of benchmarks/README.md.
PER_BENCHMARK = 20 * MiB
PER_CHECKPOINT = 1.5 * MiB
#: The top-level keys of a weights-only ERM or MGTP checkpoint.
ERM_KEYS = {'model', 'state_dict', 'extra', 'history', 'train_config',
            'epoch', 'weights_dtype', 'weight_scales', 'inference_only'}
MGTP_KEYS = {'model', 'state_dict', 'extra', 'history', 'mgtp_config',
             'outer_step', 'weights_dtype', 'weight_scales',
             'inference_only'}


def test_a_spec_extends_another(tmp_path):
    learned = importlib.import_module('benchmarks.learned')

    def write(name, spec):
        with open(tmp_path / name, 'w') as f:
            json.dump(spec, f)
        return str(tmp_path / name)

    write('a.json', {'seeds': [0, 1, 2], 'budget_cpu_seconds': 240,
                     'base': {'train': {'epochs': 10, 'lr': 0.002}},
                     'arms': {'erm': {'method': 'erm'},
                              'ml': {'method': 'mgtp'}}})
    spec = learned.load_spec(write('b.json', {
        'extends': 'a.json', 'seeds': [0], 'base': {'train': {'epochs': 30}},
        'arms': {'ml': {'method': 'mgtp', 'mgtp': {'paths': 4}}}}))
    assert spec == {'seeds': [0], 'budget_cpu_seconds': 240,
                    'base': {'train': {'epochs': 30, 'lr': 0.002}},
                    'arms': {'erm': {'method': 'erm'},
                             'ml': {'method': 'mgtp', 'mgtp': {'paths': 4}}}}
    write('a.json', {'extends': 'b.json', 'arms': {}})
    with pytest.raises(ValueError, match='which extends it back'):
        learned.load_spec(str(tmp_path / 'b.json'))
    with pytest.raises(FileNotFoundError, match='extends .*c.json: no such'):
        learned.load_spec(write('d.json', {'extends': 'c.json'}))


@pytest.mark.parametrize('name', sorted(
    f[:-3] for f in os.listdir(BENCHMARKS)
    if f.endswith('.py') and f != '__init__.py'))
def test_every_benchmark_imports_as_a_module(name):
    module = importlib.import_module(f'benchmarks.{name}')
    assert module.__doc__  # what it measures and its command line


def test_no_benchmark_imports_another_by_file_name():
    for path in glob.glob(osp.join(BENCHMARKS, '*.py')):
        with open(path) as f:
            lines = [line for line in f if line.startswith(('from ',
                                                            'import '))]
        local = [line for line in lines
                 if line.split()[1].split('.')[0] in
                 {osp.basename(p)[:-3] for p in
                  glob.glob(osp.join(BENCHMARKS, '*.py'))}]
        assert not local, (path, local)


def test_committed_checkpoints_keep_to_the_size_budget():
    assert CHECKPOINTS
    for folder in CHECKPOINTS:
        sizes = [osp.getsize(p) for p in glob.glob(osp.join(folder, '*.pt'))]
        assert sizes and max(sizes) <= PER_CHECKPOINT, folder
        assert sum(sizes) <= PER_BENCHMARK, folder


@pytest.mark.slow  # reads every committed checkpoint (about 20 s on 2 cores)
def test_readme_size_table_is_current():
    # The table of benchmarks/README.md is what benchmarks.checkpoint_sizes
    # prints for the committed checkpoints.
    sizes = importlib.import_module('benchmarks.checkpoint_sizes')
    table = sizes.markdown([sizes.benchmark_row(f) for f in
                            sizes.committed_folders(osp.join(BENCHMARKS,
                                                             'checkpoints'))])
    with open(osp.join(BENCHMARKS, 'README.md')) as f:
        assert table in f.read()


def test_committed_checkpoints_are_weights_only():
    for path in glob.glob(osp.join(BENCHMARKS, 'checkpoints', '*', '*.pt')):
        payload = torch.load(path, map_location='cpu', weights_only=True,
                             mmap=True)
        keys = set(payload)
        assert keys <= ERM_KEYS or keys <= MGTP_KEYS, (path, sorted(keys))
        assert {'model', 'state_dict', 'extra'} <= keys, path
        assert all(torch.is_tensor(v)
                   for v in payload['state_dict'].values()), path


def run_module(module, argv, monkeypatch):
    monkeypatch.setattr('sys.argv', ['prog', *argv])
    try:
        module.main()
    except SystemExit as e:
        return e.code
    return 0


@pytest.mark.slow  # trains and scores two tiny runs (about 10 s)
def test_learned_benchmark_on_another_dataset(tmp_path, monkeypatch):
    # benchmarks.learned on the synthetic crowds with typed and with merged
    # relations: results and checkpoints named after the dataset, the
    # dataset options recorded, and benchmarks.reproduce re-scores them.
    learned = importlib.import_module('benchmarks.learned')
    reproduce = importlib.import_module('benchmarks.reproduce')
    for module in (learned, reproduce):
        monkeypatch.setattr(module, 'HERE', str(tmp_path))
    monkeypatch.setenv('METATRA_DATA', str(tmp_path / 'data'))
    monkeypatch.chdir(tmp_path)
    with open(osp.join(ROOT, 'metatra_pyg', 'configs', 'default.json')) as f:
        config = json.load(f)
    config['train'].update(epochs=1, max_seconds=0.0)
    config['model'].update(hidden_channels=8, latent_dim=4, variety_k=2)
    with open(tmp_path / 'tiny.json', 'w') as f:
        json.dump(config, f)
    frames = {'frames_per_split': {'train': 40, 'val': 30, 'test': 30}}
    transfer = ['--transfer', 'synthetic', '--transfer-options',
                json.dumps({'frames_per_split': {
                    'train': 10, 'val': 10, 'test': 20}})]
    for name, options in (('typed', frames),
                          ('merged', {**frames, 'relations': 'merged'})):
        assert run_module(learned, [
            '--dataset', 'synthetic', '--folds', 'plaza', '--seeds', '0',
            '--config', str(tmp_path / 'tiny.json'), '--name', name,
            '--options', json.dumps(options)]
            + (transfer if name == 'typed' else []), monkeypatch) == 0
        with open(tmp_path / 'results' / f'synthetic_{name}.json') as f:
            summary = json.load(f)
        assert summary['dataset'] == 'synthetic'
        assert summary['split_protocol'] == 'loo'
        assert summary['dataset_options'] == options
        assert set(summary['folds']) == {'plaza'}
        ckpt = tmp_path / 'checkpoints' / f'synthetic_{name}' / 'plaza_s0.pt'
        edge_types = torch.load(ckpt, weights_only=True)['model']['config'][
            'edge_types']
        assert ('interacts' in str(edge_types)) == (name == 'merged')
    # A committed benchmark re-exported in a coarser format once its run
    # folders are gone: int8, inference-only, figures re-scored from the
    # new files (the float32 ones kept); a finer format is not made up.
    merged = ['--dataset', 'synthetic', '--folds', 'plaza', '--seeds', '0',
              '--config', str(tmp_path / 'tiny.json'), '--name', 'merged',
              '--options', json.dumps({**frames, 'relations': 'merged'}),
              '--no-train']
    shutil.rmtree(tmp_path / 'runs' / 'synthetic_merged')
    run_json = tmp_path / 'results' / 'synthetic_merged_runs' / 'plaza_s0.json'
    before = json.loads(run_json.read_text())
    assert run_module(learned, merged + [
        '--weights-dtype', 'int8', '--inference-only'], monkeypatch) == 0
    after = json.loads(run_json.read_text())
    assert after['weights_dtype'] == 'int8' and after['inference_only']
    assert after['minADE_float32'] == before['minADE']
    assert torch.load(ckpt, weights_only=True)['inference_only']
    assert run_module(learned, merged + ['--weights-dtype', 'float16'],
                      monkeypatch) == 0
    assert json.loads(run_json.read_text()) == after
    # The typed run was also scored zero-shot on every synthetic domain
    # (the options of --options updated by --transfer-options), next to
    # the baselines on the same windows; reproduce re-scores those too.
    with open(tmp_path / 'results' / 'synthetic_typed.json') as f:
        summary = json.load(f)
    domains = set(summary['transfer']['baselines'])
    assert 'plaza' in domains and len(domains) > 1
    assert summary['transfer']['dataset_options'] == {
        'frames_per_split': {'train': 10, 'val': 10, 'test': 20}}
    run = summary['folds']['plaza']['runs'][0]
    assert set(run['transfer']) == domains
    assert set(summary['folds']['plaza']['transfer']) == domains
    for figures in run['transfer'].values():
        # (no order between the two: a barely trained model may end closer
        # than it starts)
        assert 0 < figures['minADE'] < float('inf')
        assert 0 < figures['minFDE'] < float('inf')
        assert figures['num_windows'] > 0
    assert set(summary['transfer']['baselines']['plaza']) == {'cv', 'cvm-s'}
    assert run_module(reproduce, [], monkeypatch) == 0
    # benchmarks.rescore scores the committed checkpoints under other
    # dataset options, next to the baselines; reproduce checks its file
    # against the same checkpoints and fails on a changed figure.
    rescore = importlib.import_module('benchmarks.rescore')
    monkeypatch.setattr(rescore, 'HERE', str(tmp_path))
    shorter = {'frames_per_split': {'train': 40, 'val': 30, 'test': 24}}
    assert run_module(rescore, ['synthetic_typed', '--options',
                                json.dumps(shorter), '--suffix', 'short'],
                      monkeypatch) == 0
    path = tmp_path / 'results' / 'synthetic_typed_short.json'
    short = json.loads(path.read_text())
    assert short['checkpoints_of'] == 'synthetic_typed'
    assert short['dataset_options'] == shorter
    rescored = short['folds']['plaza']['runs'][0]
    assert rescored['source_minADE'] == run['minADE']
    assert rescored['num_windows'] < run['num_windows']
    assert set(short['folds']['plaza']['baselines']) == {'cv', 'cvm-s'}
    assert (tmp_path / 'results' / 'synthetic_typed_short.md').exists()
    assert run_module(reproduce, [str(path)], monkeypatch) == 0
    rescored['minADE'] += 0.01
    path.write_text(json.dumps(short))
    assert run_module(reproduce, [str(path)], monkeypatch) == 1
    # A transfer dataset that cannot be built stops before any training.
    code = run_module(learned, [
        '--dataset', 'synthetic', '--folds', 'plaza', '--seeds', '1',
        '--config', str(tmp_path / 'tiny.json'), '--name', 'bad',
        '--options', json.dumps(frames), '--transfer', 'synthetic',
        '--transfer-options', '{"obs_len": 500}'], monkeypatch)
    assert str(code).startswith('--transfer synthetic: ')
    assert not osp.exists(tmp_path / 'runs' / 'synthetic_bad')
    # A protocol the dataset does not have is a one-line usage error.
    assert run_module(learned, ['--dataset', 'synthetic', '--protocol',
                                'trajnet'], monkeypatch) == 2


def test_a_summary_of_unchanged_runs_keeps_its_commit(tmp_path, monkeypatch):
    # Collecting finished runs again must not stamp them with the commit of
    # the checkout that collected them; a new run rewrites the summary.
    learned = importlib.import_module('benchmarks.learned')
    monkeypatch.setattr(learned, 'markdown', lambda s: s['commit'] + '\n')

    def summary(commit, ade):
        return {'commit': commit, 'folds': {'eth': {'runs': [
            {'fold': 'eth', 'seed': 0, 'minADE': ade, 'minFDE': 1.0}]}}}

    out = str(tmp_path / 'eth_ucy_arm')
    assert learned.write_summary(out, summary('old', 0.5))['commit'] == 'old'
    assert learned.write_summary(out, summary('new', 0.5))['commit'] == 'old'
    with open(out + '.json') as f:
        assert json.load(f)['commit'] == 'old'
    assert learned.write_summary(out, summary('new', 0.4))['commit'] == 'new'
    with open(out + '.md') as f:
        assert f.read() == 'new\n'


def test_an_mgtp_summary_states_its_budget_from_any_run_config():
    # A run config that leaves MGTP's epoch cap out (the package default
    # does) still gets a summary, with the dataclass's default in its budget.
    learned = importlib.import_module('benchmarks.learned')
    config = learned.merge_config({'mgtp': {'outer_steps': 7}})
    assert 'epochs' not in config['mgtp']
    args = argparse.Namespace(
        run_config=config, folds=['plaza'], protocol='loo', seeds=[0],
        dataset='synthetic', name='ml', options={}, horizons=None,
        method='mgtp', threads=1, transfer=None, command='test')
    run = {'fold': 'plaza', 'seed': 0, 'minADE': 0.5, 'minFDE': 0.9,
           'protocol': {}, 'train_seconds': 60.0}
    summary = learned.summarize([run], args)
    assert summary['budget']['outer_steps'] == 7
    assert summary['budget']['epochs'] == 0.0
    assert summary['average']['minADE'] == 0.5


def test_the_demo_model_is_the_pick_of_its_source_selection():
    # benchmarks/demo_recipe.py picks by source validation only; the demo
    # must run what it picked.
    from metatra_pyg.apps.demo import DEMO_MODEL
    with open(osp.join(BENCHMARKS, 'results', 'demo_recipe.json')) as f:
        summary = json.load(f)
    best = min(summary['arms'], key=lambda r: r['best_val_minADE'])
    assert summary['picked'] == best['arm']
    assert {k: DEMO_MODEL[k] for k in best['options']} == best['options']


def test_ablation_table_compares_every_seed_with_erm():
    # Per seed, the arm's average over the folds against ERM's of the same
    # seed (a seed without a run on every fold is left out of it), and the
    # source validation of the selected checkpoints, mean over all runs.
    ablation = importlib.import_module('benchmarks.ablation')

    def arm(name, runs):
        folds = {}
        for fold, ades in runs.items():
            folds[fold] = {
                'minADE': sum(ades.values()) / len(ades), 'minADE_std': 0.0,
                'minFDE': 1.0, 'minFDE_std': 0.0,
                'runs': [{'seed': seed, 'minADE': ade,
                          'best_val_minADE': ade / 2,
                          'train_cpu_seconds': 10.0}
                         for seed, ade in ades.items()]}
        return {'arm': name, 'folds': folds, 'average': {
            'minADE': 0.35, 'minADE_std': 0.0, 'minFDE': 1.0,
            'minFDE_std': 0.0}}

    erm = arm('erm', {'a': {0: 0.2, 1: 0.4}, 'b': {0: 0.4, 1: 0.4}})
    ml = arm('ml', {'a': {0: 0.36, 1: 0.3, 2: 0.1}, 'b': {0: 0.3, 1: 0.3}})
    assert ablation.seed_averages(ml) == pytest.approx({0: 0.33, 1: 0.3})
    rows = ablation.table([erm, ml], {}, str).splitlines()
    assert rows[0].split(' | ')[-3:-1] == ['per seed vs ERM (ADE)',
                                           'source val ADE']
    assert rows[2].split(' | ')[-3:-1] == ['+0.0 %, +0.0 %', '0.1750']
    # (source validation: the mean over all five runs, seed 2 included)
    assert rows[3].split(' | ')[-3:-1] == ['+10.0 %, -25.0 %', '0.1360']
    # The comparison names the commit that its arms' runs record.
    erm['commit'] = ml['commit'] = 'abc'
    assert ablation.runs_commit([erm, ml]) == 'abc'
    ml['commit'] = 'def'
    assert ablation.runs_commit([erm, ml]) == {'erm': 'abc', 'ml': 'def'}


def test_ablation_trains_only_the_named_arms():
    # --arms trains a subset of the spec; the other arms only collect their
    # finished runs, and an arm the spec does not have is a one-line error.
    from types import SimpleNamespace
    ablation = importlib.import_module('benchmarks.ablation')
    spec = {'seeds': [0], 'base': {}, 'budget_cpu_seconds': 0, 'arms': {
        'erm': {'method': 'erm'}, 'ml': {'method': 'mgtp'}}}
    args = SimpleNamespace(folds=['eth'], root='.', no_train=False,
                           arms=['ml'])
    runs = {a.arm: a.no_train for a in ablation.arms(spec, args, 'x')}
    assert runs == {'erm': True, 'ml': False}
    args.arms = None
    assert not any(a.no_train for a in ablation.arms(spec, args, 'x'))
    args.no_train = True
    assert all(a.no_train for a in ablation.arms(spec, args, 'x'))
    args.arms = ['ml', 'spt']
    with pytest.raises(SystemExit, match='--arms: spt not in the spec'):
        ablation.arms(spec, args, 'x')


@pytest.mark.parametrize('name', sorted(
    os.listdir(osp.join(BENCHMARKS, 'configs'))))
def test_committed_configs_load(name):
    # Every committed spec's arms and every run config merge onto the
    # defaults, with the "extends" of a spec's base or of a run config
    # resolved from the configs folder.
    learned = importlib.import_module('benchmarks.learned')
    path = osp.join(BENCHMARKS, 'configs', name)
    with open(path) as f:
        raw = json.load(f)
    if 'arms' not in raw:
        learned.load_config(path)
        return
    spec = learned.load_spec(path)
    for arm in spec['arms']:
        assert learned.arm_config(spec, arm)[0] in ('erm', 'mgtp')
    if 'extends' in raw['base']:  # the extended file, updated key by key
        parent = read_config(osp.join(BENCHMARKS, 'configs',
                                      raw['base']['extends']))
        assert 'extends' not in spec['base']
        for section, values in parent.items():
            if not isinstance(values, dict):  # the backbone
                assert spec['base'][section] == values
                continue
            for key, value in values.items():
                assert spec['base'][section][key] == raw['base'].get(
                    section, {}).get(key, value), (section, key)
