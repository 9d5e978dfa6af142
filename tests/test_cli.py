import json
import os
import os.path as osp

import numpy as np
import pytest
import torch

from metatra_pyg.engine.checkpoint import (load_checkpoint, model_entry,
                                           save_checkpoint)
from metatra_pyg.apps.predict import TrainingProtocol
from metatra_pyg.cli import main
from metatra_pyg.data import TrackFormatError
from metatra_pyg.datasets.synthetic import SCHEMA
from metatra_pyg.models import MetaTra

SMALL = {'train': 30, 'val': 30, 'test': 30}
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture
def checkpoint(tmp_path):
    torch.manual_seed(0)
    model = MetaTra(*SCHEMA.metadata(), obs_len=8, pred_len=12,
                    hidden_channels=8, latent_dim=4, heads=1, num_layers=1)
    path = str(tmp_path / 'run' / 'best.pt')
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict(),
                     'extra': {'dataset': 'synthetic',
                               'options': {'frames_per_split': SMALL},
                               'protocol': TrainingProtocol(
                                   SCHEMA, 0.4, 'm').to_dict()}},
                    path)
    return path


@pytest.fixture
def tracks_csv(tmp_path):
    # Two straight walkers over frames 0, 5, ..., 50.
    path = tmp_path / 'tracks.csv'
    rows = [f'{5 * i},{a},{0.4 * i + a},{-0.2 * i}'
            for i in range(11) for a in (1, 2)]
    path.write_text('frame,agent,x,y\n' + '\n'.join(rows) + '\n')
    return str(path)


def assert_pngs(paths):
    assert paths
    for path in paths:
        with open(path, 'rb') as f:
            assert f.read(8) == PNG_MAGIC


def test_predict_command(tmp_path, checkpoint, tracks_csv):
    out = str(tmp_path / 'pred.csv')
    main(['predict', '--checkpoint', checkpoint, '--input', tracks_csv,
          '--output', out, '--k', '4', '--threads', '1'])
    with open(out) as f:
        assert f.readline().strip() == ('window_start,agent,sample,step,'
                                        'frame,x,y')
    table = np.loadtxt(out, delimiter=',', skiprows=1)
    assert table.shape == (4 * 2 * 12, 7)
    assert set(table[:, 0]) == {15.0}
    np.testing.assert_array_equal(table[:, 4], 50 + 5 * table[:, 3])
    assert set(table[:, 1]) == {1, 2}
    assert np.isfinite(table).all()

    main(['predict', '--checkpoint', checkpoint, '--input', tracks_csv,
          '--output', out, '--k', '1', '--all-windows', '--threads', '1',
          '--overwrite'])
    table = np.loadtxt(out, delimiter=',', skiprows=1)
    assert sorted(set(table[:, 0])) == [0.0, 5.0, 10.0, 15.0]


def test_predict_command_bad_input(tmp_path, checkpoint, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('frame,agent,x\n0,1,0.0\n')
    argv = ['predict', '--checkpoint', checkpoint, '--input', str(bad),
            '--output', str(tmp_path / 'p.csv')]
    with pytest.raises(SystemExit) as e:  # one line, exit code 1
        main(argv)
    assert e.value.code == 1
    assert capsys.readouterr().err == f'error: {bad}:1: header ' \
        "'frame,agent,x': name 'y' exactly once\n"
    with pytest.raises(TrackFormatError, match='bad.csv:1: header'):
        main(argv + ['--debug'])  # the traceback


def test_plot_command_checkpoint(tmp_path, checkpoint):
    out = tmp_path / 'png'
    main(['plot', '--checkpoint', checkpoint, '--dataset', 'synthetic',
          '--fold', 'plaza', '--root', str(tmp_path / 'syn'), '--num', '2',
          '--k', '3', '--out', str(out), '--threads', '1'])
    names = sorted(p.name for p in out.iterdir())
    assert len(names) == 2 and names[0].startswith('plaza_00000')
    assert_pngs([str(out / n) for n in names])


def test_plot_command_errors(tmp_path, checkpoint, capsys):
    with pytest.raises(SystemExit) as e:
        main(['plot', '--checkpoint', checkpoint, '--baseline', 'cvm-s',
              '--fold', 'eth', '--out', str(tmp_path)])
    assert e.value.code == 2 and 'exactly one' in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(['plot', '--checkpoint', checkpoint, '--dataset', 'synthetic',
              '--fold', 'plaza', '--root', str(tmp_path / 'syn'),
              '--index', '10000', '--out', str(tmp_path / 'png')])
    assert e.value.code == 2
    assert '--index 10000 is outside' in capsys.readouterr().err


def test_plot_command_baseline(tmp_path, data_root):
    out = tmp_path / 'png'
    main(['plot', '--baseline', 'cvm-s', '--dataset', 'eth_ucy', '--fold',
          'eth', '--root', osp.join(data_root, 'eth_ucy'), '--index', '3',
          '--out', str(out), '--threads', '1'])
    assert_pngs([str(out / 'eth_00003.png')])


def write_track_files(root):
    # Two recordings of straight walkers; frames 10 apart, 0.4 s.
    for name, speed in (('plaza', 0.3), ('station', 0.5)):
        rows = [f'{10 * f}\t{a}\t{speed * (f - 10 * a):.3f}\t{a:.1f}'
                for a in range(12) for f in range(10 * a, 10 * a + 80)]
        (root / f'{name}.txt').write_text('\n'.join(rows) + '\n')


def test_evaluate_and_stats_on_your_own_files(tmp_path):
    root = tmp_path / 'mine'
    root.mkdir()
    write_track_files(root)
    out = tmp_path / 'cv.json'
    main(['evaluate', '--dataset', 'files', '--root', str(root), '--dt',
          '0.4', '--unit', 'm', '--baseline', 'cv', '--json', str(out)])
    result = json.loads(out.read_text())
    assert set(result['folds']) == {'plaza', 'station'}
    for fold in result['folds'].values():
        # Straight lines at constant speed: constant velocity is exact.
        assert fold['minADE'] < 1e-4 and fold['num_windows'] > 0
        assert fold['protocol']['dt'] == 0.4
    main(['stats', '--dataset', 'files', '--root', str(root), '--dt', '0.4',
          '--unit', 'm', '--out', str(tmp_path / 'stats')])
    stats = json.loads((tmp_path / 'stats' / 'files_stats.json').read_text())
    assert stats['station']['speed'] == pytest.approx(0.5 / 0.4, rel=1e-3)


def test_evaluate_csv_beside_json(tmp_path, capsys):
    root = tmp_path / 'mine'
    root.mkdir()
    write_track_files(root)
    out_json, out_csv = tmp_path / 'cv.json', tmp_path / 'cv.csv'
    argv = ['evaluate', '--dataset', 'files', '--root', str(root), '--dt',
            '0.4', '--unit', 'm', '--baseline', 'cv', '--json',
            str(out_json), '--csv', str(out_csv)]
    main(argv)
    result = json.loads(out_json.read_text())
    lines = out_csv.read_text().splitlines()
    assert lines[0] == ('fold,windows,agents,minADE,minFDE,k,unit,reduction,'
                        'protocol')
    rows = [line.split(',') for line in lines[1:]]
    assert [r[0] for r in rows] == ['plaza', 'station', 'average']
    for row in rows[:2]:
        res = result['folds'][row[0]]
        assert int(row[1]) == res['num_windows']
        assert int(row[2]) == res['num_agents']
        assert float(row[3]) == pytest.approx(res['minADE'], rel=1e-9)
        assert row[5:] == ['1', 'm', 'agent', 'loo']
    assert int(rows[2][1]) == sum(int(r[1]) for r in rows[:2])
    assert float(rows[2][4]) == pytest.approx(result['average']['minFDE'],
                                              rel=1e-9)
    # Both files exist now: refused without --overwrite, nothing changed.
    before = out_json.read_bytes(), out_csv.read_bytes()
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert capsys.readouterr().err.startswith(
        f'error: --json: the output {out_json} exists; pass --overwrite')
    assert (out_json.read_bytes(), out_csv.read_bytes()) == before
    main(argv[:-2] + ['--fold', 'plaza', '--overwrite'])
    assert 'station' not in json.loads(out_json.read_text())['folds']
    assert out_csv.read_bytes() == before[1]  # no --csv this time
    # Neither --json nor --csv: a table on stdout, a line per fold.
    capsys.readouterr()
    main(argv[:-4])
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == ['plaza', 'station',
                                                 'average']
    assert 'minADE1 ' in out[2] and '{' not in ''.join(out)


# -- pretrained models, devices, the run config, data-parallel training ------
ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))


def test_models_lists_the_shipped_models(capsys, monkeypatch):
    from metatra_pyg.apps.pretrained import MANIFESTS_VARIABLE, sha256_of
    monkeypatch.delenv(MANIFESTS_VARIABLE, raising=False)
    main(['models'])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:6] == ['name', 'dataset', 'fold', 'protocol',
                                    'size', 'sha256']
    rows = {line.split()[0]: line.split() for line in lines[1:]}
    assert list(rows) == ['eth_ucy/eth', 'eth_ucy/hotel', 'eth_ucy/univ',
                          'eth_ucy/zara1', 'eth_ucy/zara2', 'eth_ucy/all',
                          'nba/games', 'sdd/trajnet']
    assert rows['sdd/trajnet'][1:4] == ['sdd', 'trajnet', 'trajnet']
    name, dataset, fold, protocol, size, unit, sha, path = rows[
        'eth_ucy/zara1'][:8]
    assert ' '.join(rows['eth_ucy/zara1'][8:]) == \
        'unseen zara1 (never trained on it)'
    assert (dataset, fold, protocol, unit) == ('eth_ucy', 'zara1', 'loo',
                                               'KiB')
    assert sha == sha256_of(path) and path.endswith('eth_ucy_zara1.pt')


def test_predict_and_evaluate_with_a_model_name(tmp_path, tracks_csv,
                                                capsys):
    out = tmp_path / 'pred.csv'
    main(['predict', '--checkpoint', 'eth_ucy/zara1', '--input', tracks_csv,
          '--output', str(out), '--k', '2', '--device', 'cpu'])
    table = np.loadtxt(out, delimiter=',', skiprows=1)
    assert table.shape == (2 * 2 * 12, 7) and np.isfinite(table).all()
    # A pretrained model scores any dataset with its protocol's schema.
    mine = tmp_path / 'mine'
    mine.mkdir()
    rows = [f'{10 * f}\t{a}\t{0.4 * f:.3f}\t{a:.1f}'
            for a in range(3) for f in range(60)]
    (mine / 'plaza.txt').write_text('\n'.join(rows) + '\n')
    main(['evaluate', '--checkpoint', 'eth_ucy/zara1', '--dataset', 'files',
          '--root', str(mine), '--dt', '0.4', '--unit', 'm', '--k', '2',
          '--device', 'cpu', '--json', str(tmp_path / 'r.json')])
    result = json.loads((tmp_path / 'r.json').read_text())
    assert result['checkpoint'].endswith('eth_ucy_zara1.pt')
    assert np.isfinite(result['folds']['plaza']['minADE'])


def test_evaluate_on_the_cpu_device_is_the_default(crowds):
    from metatra_pyg.models.baselines import CVMS
    from metatra_pyg.analysis.evaluation import evaluate
    test = crowds[2]
    a = evaluate(CVMS(3), test, progress=False)
    b = evaluate(CVMS(3), test, progress=False, device='cpu')
    assert (a['minADE'], a['minFDE']) == (b['minADE'], b['minFDE'])


def published_recipe():
    # The run config of the README's CVAE row (the default decoder), as its
    # JSON records it.
    with open(osp.join(ROOT, 'benchmarks', 'results',
                       'eth_ucy_dualtt_cvae.json')) as f:
        return json.load(f)['config']


def test_train_defaults_are_the_published_recipe(capsys):
    from metatra_pyg.cli.run_config import effective_config
    from metatra_pyg.apps.experiment import merge_config
    main(['train', '--print-config'])
    config = json.loads(capsys.readouterr().out)
    assert config == effective_config(merge_config(published_recipe()))
    for section, values in published_recipe().items():
        if isinstance(values, dict):
            assert values.items() <= config[section].items(), section
    # The README's words about the recipe.
    model, train = config['model'], config['train']
    assert (model['hidden_channels'], model['num_layers'],
            model['latent_dim'], model['variety_k'], model['input_frame'],
            model['edge_features'], model['zeta'], model['extrapolation']
            ) == (64, 1, 16, 20, 'heading', True, 0.1, 'velocity')
    assert (train['lr'], train['lr_step'], train['lr_gamma'],
            train['batch_size'], train['grad_clip'], train['epochs'],
            train['max_seconds']) == (1e-3, 5, 0.5, 32, 1.0, 10, 0.0)
    assert config['augment'] == {'rotate': True, 'flip': False,
                                 'scale': [0.7, 2.0]}
    with open(osp.join(ROOT, 'benchmarks', 'README.md')) as f:
        readme = f.read()
    assert ('Adam 1e-3 halved every 5 epochs, 32-scene batches, gradients\n'
            '  clipped at 1.0') in readme
    assert '**Budget: 10 epochs per run on one thread' in readme


def test_print_config_shows_the_overrides(tmp_path, capsys):
    path = tmp_path / 'c.json'
    path.write_text('{"model": {"hidden_channels": 8}}')
    main(['train', '--config', str(path), '--epochs', '3', '--max-seconds',
          '10', '--data-shards', '2', '--print-config'])
    config = json.loads(capsys.readouterr().out)
    assert config['model']['hidden_channels'] == 8
    assert config['model']['latent_dim'] == 16  # the rest: the defaults
    assert (config['train']['epochs'], config['train']['max_seconds'],
            config['train']['data_shards']) == (3, 10.0, 2)
    assert 'seed' not in config['train']  # --seed sets it
    # What it prints reads back as a run config, to the same effect.
    path.write_text(json.dumps(config))
    main(['train', '--config', str(path), '--print-config'])
    assert json.loads(capsys.readouterr().out) == config


TORCHRUN_CONFIG = {'model': {'hidden_channels': 8, 'latent_dim': 4,
                             'heads': 1},
                   'train': {'epochs': 1, 'batch_size': 4,
                             'max_seconds': 0}}


@pytest.mark.slow
def test_torchrun_train_equals_one_process(tmp_path):
    import subprocess
    import sys
    mine = tmp_path / 'mine'
    mine.mkdir()
    for name, speed in (('plaza', 0.3), ('station', 0.5), ('hall', 0.4)):
        rows = [f'{10 * f}\t{a}\t{speed * f + 0.01 * a * f:.3f}\t{a:.1f}'
                for a in range(3) for f in range(60)]
        (mine / f'{name}.txt').write_text('\n'.join(rows) + '\n')
    config = tmp_path / 'tiny.json'
    config.write_text(json.dumps(TORCHRUN_CONFIG))
    args = ['train', '--dataset', 'files', '--root', str(mine), '--dt',
            '0.4', '--unit', 'm', '--fold', 'plaza', '--obs-len', '4',
            '--pred-len', '3', '--config', str(config), '--threads', '1']
    main(args + ['--out', str(tmp_path / 'one'), '--data-shards', '2'])
    env = {**os.environ, 'OMP_NUM_THREADS': '1',
           'PYTHONPATH': os.pathsep.join([ROOT] + sys.path)}
    done = subprocess.run(
        [sys.executable, '-m', 'torch.distributed.run', '--standalone',
         '--nproc_per_node', '2', '-m', 'metatra_pyg.cli'] + args +
        ['--out', str(tmp_path / 'two')], env=env, capture_output=True,
        text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stderr.count('best epoch 1: source-val minADE') == 1
    one = load_checkpoint(str(tmp_path / 'one' / 'last.pt'))
    two = load_checkpoint(str(tmp_path / 'two' / 'last.pt'))
    assert two['train_config']['data_shards'] == 2
    assert one['train_config'] == two['train_config']
    for name, value in one['state_dict'].items():
        assert torch.allclose(two['state_dict'][name], value, atol=1e-6)


def save_tiny(path, extra, obs_len=8, pred_len=12):
    torch.manual_seed(0)
    model = MetaTra(*SCHEMA.metadata(), obs_len=obs_len, pred_len=pred_len,
                    hidden_channels=8, latent_dim=4, heads=1, num_layers=1)
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict(), 'extra': extra},
                    str(path))
    return str(path)


def test_evaluate_checkpoint_warns_about_seen_domains_dt_and_unit(
        tmp_path, capsys):
    protocol = TrainingProtocol(SCHEMA, 0.4, 'm').to_dict()
    trained = save_tiny(tmp_path / 'plaza_seen.pt', {
        'dataset': 'synthetic', 'fold': 'corridor',
        'options': {'frames_per_split': SMALL},
        'source_domains': ['plaza', 'station'], 'protocol': protocol})
    argv = ['evaluate', '--checkpoint', trained, '--dataset', 'synthetic',
            '--root', str(tmp_path / 'syn'), '--k', '2']
    main(argv + ['--fold', 'plaza'])
    err = capsys.readouterr().err
    assert err.count('warning:') == 1
    assert 'warning: plaza: the test domain(s) plaza were in the training ' \
        'data of the checkpoint (synthetic, held out: corridor)' in err
    main(argv + ['--fold', 'corridor'])
    assert 'warning' not in capsys.readouterr().err
    # Your own files at another step and unit than the checkpoint's.
    root = tmp_path / 'mine'
    root.mkdir()
    write_track_files(root)
    main(['evaluate', '--checkpoint', trained, '--dataset', 'files',
          '--root', str(root), '--files', 'plaza.txt', '--dt', '0.5',
          '--k', '2'])
    err = capsys.readouterr().err
    assert 'warning: plaza: the test data has steps of 0.5 s, the ' \
        'checkpoint was trained on steps of 0.4 s' in err
    assert 'trained in' not in err and 'station' not in err


def test_evaluate_on_another_dataset_takes_the_models_windows(
        tmp_path, capsys):
    # A checkpoint of another dataset (a transfer) is scored on windows of
    # its own lengths and step unless flags say otherwise; lengths that do
    # not fit the model are a one-line error.
    protocol = TrainingProtocol(SCHEMA, 0.4, 'm').to_dict()
    trained = save_tiny(tmp_path / 'short.pt', {
        'dataset': 'synthetic', 'fold': 'corridor', 'options': {},
        'source_domains': ['station'], 'protocol': protocol},
        obs_len=4, pred_len=3)
    root = tmp_path / 'mine'
    root.mkdir()
    write_track_files(root)
    out = tmp_path / 'short.json'
    argv = ['evaluate', '--checkpoint', trained, '--dataset', 'files',
            '--root', str(root), '--k', '2']
    main(argv + ['--json', str(out)])
    assert 'warning' not in capsys.readouterr().err
    result = json.loads(out.read_text())
    assert {k: result['protocol'][k] for k in ('obs_len', 'pred_len', 'dt')} \
        == {'obs_len': 4, 'pred_len': 3, 'dt': 0.4}
    with pytest.raises(SystemExit):
        main(argv + ['--obs-len', '8'])
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == (
        'error: the model was built for obs_len=4, the test windows have '
        'obs_len=8; build them with obs_len=4')


def test_done_when_own_data(tmp_path, checkpoint, capsys):
    # A 10 Hz CSV with a header, predicted with a 0.4 s model; a folder
    # holding one file (and an id map) evaluated; stats not overwritten.
    rows = ''.join(f'{f},{a},{0.1 * f + a:.3f},{0.02 * f:.3f}\n'
                   for f in range(100) for a in (1, 2))
    mine = tmp_path / 'mine'
    mine.mkdir()
    (mine / 'hall.csv').write_text('frame,agent,x,y\n' + rows)
    (mine / 'ids.tsv').write_text('1\tanna\n2\tben\n')
    out = tmp_path / 'pred.csv'
    main(['predict', '--checkpoint', checkpoint, '--input',
          str(mine / 'hall.csv'), '--output', str(out), '--source-dt', '0.1',
          '--k', '2'])
    table = np.loadtxt(out, delimiter=',', skiprows=1)
    assert set(table[:, 0]) == {99 - 4 * 7}  # the window ends at frame 99
    assert table[:, 4].tolist()[:3] == [103, 107, 111]  # 4 frames a step
    capsys.readouterr()
    argv = ['evaluate', '--dataset', 'files', '--root', str(mine),
            '--source-dt', '0.1', '--baseline', 'cv', '--json',
            str(tmp_path / 'cv.json')]
    main(argv)
    err = capsys.readouterr().err
    assert err.count('skipped') == 1  # once, though the folds list it too
    assert 'skipped 1 file(s) that are not track files: ids.tsv' in err
    result = json.loads((tmp_path / 'cv.json').read_text())
    assert list(result['folds']) == ['hall']
    assert result['folds']['hall']['minADE'] < 1e-3
    stats = ['stats', '--dataset', 'files', '--root', str(mine),
             '--source-dt', '0.1', '--out', str(tmp_path / 'stats')]
    main(stats)
    with pytest.raises(SystemExit) as e:
        main(stats)
    assert e.value.code == 2
    assert 'files_stats.json exists; pass --overwrite' in \
        capsys.readouterr().err
    main(stats + ['--overwrite'])
