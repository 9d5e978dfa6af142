r"""``metatra-pyg predict`` never replaces its input or the checkpoint, nor
an existing output without ``--overwrite`` (issue 12)."""
import os
import subprocess
import sys

import pytest
import torch

from metatra_pyg.engine.checkpoint import model_entry, save_checkpoint
from metatra_pyg.cli import main
from metatra_pyg.datasets.synthetic import SCHEMA
from metatra_pyg.models import MetaTra
from metatra_pyg.apps.predict import TrainingProtocol, check_output_path


@pytest.fixture
def files(tmp_path):
    r"""A tiny checkpoint and a tracks CSV, with their bytes."""
    torch.manual_seed(0)
    model = MetaTra(*SCHEMA.metadata(), obs_len=8, pred_len=12,
                    hidden_channels=8, latent_dim=4, heads=1, num_layers=1)
    checkpoint = tmp_path / 'best.pt'
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict(),
                     'extra': {'protocol': TrainingProtocol(
                         SCHEMA, 0.4, 'm').to_dict()}}, str(checkpoint))
    tracks = tmp_path / 'tracks.csv'
    rows = [f'{10 * i},{a},{0.4 * i + a},0.0' for i in range(10)
            for a in (1, 2)]
    tracks.write_text('frame,agent,x,y\n' + '\n'.join(rows) + '\n')
    return {'checkpoint': checkpoint, 'input': tracks,
            'bytes': {p: p.read_bytes() for p in (checkpoint, tracks)}}


def predict(files, output, *extra):
    return main(['predict', '--checkpoint', str(files['checkpoint']),
                 '--input', str(files['input']), '--output', str(output),
                 '--k', '2', '--threads', '1', *extra])


def assert_refused(files, output, capsys, match, *extra):
    with pytest.raises(SystemExit) as e:
        predict(files, output, *extra)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('error: ')
    assert match in err
    for path, raw in files['bytes'].items():
        assert path.read_bytes() == raw


@pytest.mark.parametrize('which', ['input', 'checkpoint'])
@pytest.mark.parametrize('how', ['same', 'relative', 'symlink', 'hardlink'])
def test_output_is_never_the_input_or_checkpoint(tmp_path, files, capsys,
                                                 monkeypatch, which, how):
    target = files[which]
    if how == 'same':
        output = target
    elif how == 'relative':
        (tmp_path / 'sub').mkdir()
        monkeypatch.chdir(tmp_path / 'sub')
        output = os.path.join('..', target.name)
    elif how == 'symlink':
        output = tmp_path / 'link.csv'
        output.symlink_to(target)
    else:
        output = tmp_path / 'hard.csv'
        os.link(target, output)
    for extra in ((), ('--overwrite', )):
        assert_refused(files, output, capsys,
                       f'same file as --{which} {target}', *extra)


def test_existing_output_needs_overwrite(tmp_path, files, capsys):
    output = tmp_path / 'pred.csv'
    output.write_text('keep me\n')
    assert_refused(files, output, capsys, 'exists; pass --overwrite')
    assert output.read_text() == 'keep me\n'
    predict(files, output, '--overwrite')
    assert output.read_text().startswith('window_start,agent,sample')
    assert [p.name for p in tmp_path.iterdir() if '.tmp' in p.name] == []
    capsys.readouterr()
    assert_refused(files, tmp_path, capsys, 'is a folder', '--overwrite')


def test_check_output_path(tmp_path):
    a = tmp_path / 'a.csv'
    a.write_text('x')
    check_output_path(str(tmp_path / 'new.csv'), {'the input': str(a)})
    with pytest.raises(ValueError, match='same file as the input'):
        check_output_path(str(a), {'the input': str(a)}, overwrite=True)
    check_output_path(str(a), overwrite=True)


@pytest.mark.slow
def test_refusal_from_the_command_line(files):
    # The real entry point: exit code 2, one line, no traceback.
    proc = subprocess.run(
        [sys.executable, '-m', 'metatra_pyg.cli', 'predict', '--checkpoint',
         str(files['checkpoint']), '--input', str(files['input']),
         '--output', str(files['input'])], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count('\n') == 1 and 'Traceback' not in proc.stderr
    assert 'same file as --input' in proc.stderr
    for path, raw in files['bytes'].items():
        assert path.read_bytes() == raw
