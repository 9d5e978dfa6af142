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


def test_predict_command_bad_input(tmp_path, checkpoint):
    bad = tmp_path / 'bad.csv'
    bad.write_text('frame,agent,x\n0,1,0.0\n')
    with pytest.raises(TrackFormatError, match='bad.csv:1: header'):
        main(['predict', '--checkpoint', checkpoint, '--input', str(bad),
              '--output', str(tmp_path / 'p.csv')])


def test_plot_command_checkpoint(tmp_path, checkpoint):
    out = tmp_path / 'png'
    main(['plot', '--checkpoint', checkpoint, '--dataset', 'synthetic',
          '--fold', 'plaza', '--root', str(tmp_path / 'syn'), '--num', '2',
          '--k', '3', '--out', str(out), '--threads', '1'])
    names = sorted(p.name for p in out.iterdir())
    assert len(names) == 2 and names[0].startswith('plaza_00000')
    assert_pngs([str(out / n) for n in names])


def test_plot_command_errors(tmp_path, checkpoint):
    with pytest.raises(SystemExit, match='exactly one'):
        main(['plot', '--checkpoint', checkpoint, '--baseline', 'cvm-s',
              '--fold', 'eth', '--out', str(tmp_path)])
    with pytest.raises(SystemExit, match='--index 10000 is outside'):
        main(['plot', '--checkpoint', checkpoint, '--dataset', 'synthetic',
              '--fold', 'plaza', '--root', str(tmp_path / 'syn'),
              '--index', '10000', '--out', str(tmp_path / 'png')])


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
