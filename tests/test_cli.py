import json
import os.path as osp

import numpy as np
import pytest
import torch

from metatra_pyg.checkpoint import model_entry, save_checkpoint
from metatra_pyg.predict import TrainingProtocol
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
        "'frame,agent,x' must name the columns frame,agent,x,y once each, " \
        'plus optionally class\n'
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
    # Neither --json nor --csv: the JSON goes to stdout.
    capsys.readouterr()
    main(argv[:-4] + ['--fold', 'station'])
    assert json.loads(capsys.readouterr().out)['folds']['station']
