import glob
import os
import os.path as osp

import pytest
import torch

from metatra_pyg.engine.checkpoint import (checkpoint_weights,
                                           load_checkpoint, load_model,
                                           model_entry, model_from_entry,
                                           save_checkpoint)
from metatra_pyg.engine.export import export_checkpoint, quantize_rows
from metatra_pyg.engine.resumable import ResumableRun
from metatra_pyg.models import MetaTra
from metatra_pyg.apps.predict import checkpoint_protocol

COMMITTED = sorted(glob.glob(osp.join(
    osp.dirname(__file__), '..', 'benchmarks', 'checkpoints', '*', '*.pt')))


def test_round_trip_and_errors(tmp_path):
    model = MetaTra(['pedestrian'], [['pedestrian', 'neighbor',
                                      'pedestrian']], hidden_channels=8,
                    latent_dim=4, heads=2)
    path = str(tmp_path / 'a' / 'best.pt')
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict()}, path)
    assert not glob.glob(path + '.tmp*')  # written atomically
    again = load_model(path)
    for a, b in zip(model.state_dict().values(), again.state_dict().values()):
        assert torch.equal(a, b)
    assert not again.training
    with pytest.raises(FileNotFoundError, match='no such checkpoint'):
        load_checkpoint(str(tmp_path / 'missing.pt'))
    (tmp_path / 'junk.pt').write_bytes(b'not a checkpoint')
    with pytest.raises(ValueError, match='not a readable checkpoint'):
        load_checkpoint(str(tmp_path / 'junk.pt'))
    with pytest.raises(ValueError, match='unknown model class'):
        model_from_entry({'class': 'Nope', 'config': {}})


@pytest.mark.slow
@pytest.mark.skipif(not COMMITTED, reason='no committed checkpoints')
def test_committed_checkpoints_load_and_carry_their_protocol():
    for path in COMMITTED:
        model = load_model(path)
        protocol = checkpoint_protocol(path)
        assert protocol.schema.metadata()[0] == model.config['node_types']
        assert [list(et) for et in protocol.schema.edge_types] == \
            model.config['edge_types']


def test_resume_removes_leftovers_of_killed_checkpoint_writes(tmp_path):
    model = torch.nn.Linear(2, 2)
    model.config = {}
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    run = ResumableRun(str(tmp_path), model, optimizer, 'config', {},
                       'epoch', 'epoch')
    dead = tmp_path / 'last.pt.tmp999999999'  # no such process
    dead.write_bytes(b'half')
    (tmp_path / 'best.pt.tmp999999998').write_bytes(b'half')
    live = tmp_path / f'last.pt.tmp{os.getppid()}'  # still running
    live.write_bytes(b'being written')
    other = tmp_path / 'notes.tmp1'
    other.write_bytes(b'not ours')
    assert run.resume() == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [live.name,
                                                          other.name,
                                                          'run.lock']


def test_a_run_folder_is_trained_by_one_run_at_a_time(tmp_path):
    def run():
        model = torch.nn.Linear(2, 2)
        model.config = {}
        optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
        return ResumableRun(str(tmp_path), model, optimizer, 'config', {},
                            'epoch', 'epoch')
    first = run()
    assert first.resume() == 0
    first.record(0, {'loss': 1.0})
    with pytest.raises(RuntimeError, match='another process'):
        run().resume()  # its own lock file handle: as another process
    first.finish()
    assert run().resume() == 1  # free again, and resumes after epoch 0


def test_failed_write_keeps_the_old_checkpoint(tmp_path):
    path = str(tmp_path / 'last.pt')
    save_checkpoint({'step': 1}, path)
    with pytest.raises(Exception):
        save_checkpoint({'step': 2, 'bad': lambda: None}, path)  # unpicklable
    assert load_checkpoint(path) == {'step': 1}
    assert glob.glob(path + '*') == [path]


@pytest.mark.parametrize('content, match', [
    (b'', 'the file is empty'),
    (b'\x80\x02random bytes', 'not a readable checkpoint'),
    (b'{"model": 1}', 'not a readable checkpoint'),
    ('tensor', 'holds a Tensor, not a dict'),
    ({'a': 1}, 'not a model checkpoint of metatra-pyg'),
    ({'model': {'class': 'MetaTra', 'config': {'bogus': 1}},
      'state_dict': {}}, 'stored config does not build MetaTra'),
])
def test_bad_checkpoints_are_one_line_errors(tmp_path, content, match):
    path = tmp_path / 'bad.pt'
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(torch.zeros(2) if content == 'tensor' else content,
                   str(path))
    with pytest.raises(ValueError, match=match) as e:
        load_model(str(path))
    assert str(e.value).startswith(str(path)) and '\n' not in str(e.value)
    with pytest.raises(IsADirectoryError, match='is a folder'):
        load_model(str(tmp_path))


def small_metatra(hidden_channels):
    torch.manual_seed(0)
    return MetaTra(['pedestrian'], [['pedestrian', 'neighbor',
                                     'pedestrian']],
                   hidden_channels=hidden_channels, latent_dim=4, heads=2)


def exported(tmp_path, model, *dtype):
    # A float32 checkpoint of model for fold 'x' and its export_checkpoint.
    src, dst = str(tmp_path / 'best.pt'), str(tmp_path / 'exported.pt')
    save_checkpoint({'model': model_entry(model), 'extra': {'fold': 'x'},
                     'state_dict': model.state_dict()}, src)
    export_checkpoint(src, dst, *dtype)
    return src, dst


def test_half_precision_export_loads_as_float32(tmp_path):
    model = small_metatra(8)
    src, dst = exported(tmp_path, model)
    ckpt = load_checkpoint(dst)
    assert ckpt['weights_dtype'] == 'float16'
    assert ckpt['extra'] == {'fold': 'x'}
    assert all(v.dtype == torch.float16 for v in ckpt['state_dict'].values()
               if v.is_floating_point())
    assert os.path.getsize(dst) < 0.7 * os.path.getsize(src)
    half = load_model(dst)
    for a, b in zip(model.state_dict().values(), half.state_dict().values()):
        assert b.dtype == a.dtype
        assert torch.allclose(a, b, atol=1e-3, rtol=1e-3)


def test_quantize_rows_bounds_the_error_per_row():
    torch.manual_seed(0)
    w = torch.randn(5, 3, 4) * torch.tensor([1e-3, 1., 10., 0., 2.]).view(
        5, 1, 1)
    q, scale = quantize_rows(w)
    assert q.dtype == torch.int8 and scale.dtype == torch.float16
    assert scale.shape == (5, 1, 1) and q.abs().max() <= 127
    back = q.float() * scale.float()
    assert torch.all((back - w).abs() <= 0.51 * scale.float() + 1e-3 *
                     w.abs().amax(dim=(1, 2), keepdim=True))
    assert torch.equal(back[3], torch.zeros(3, 4))  # an all-zero row


def test_int8_export_loads_as_float32_and_continues_training(tmp_path):
    # int8 weights with per-row scales: a quarter of the float32 file, the
    # loaded model within the quantization step of the original, and a
    # warm start (experiment.load_initial_weights) reads the same weights.
    model = small_metatra(32)
    src, dst = exported(tmp_path, model, torch.int8)
    ckpt = load_checkpoint(dst)
    assert ckpt['weights_dtype'] == 'int8'
    assert set(ckpt['weight_scales']) == {
        k for k, v in model.state_dict().items() if v.dim() >= 2}
    assert {v.dtype for v in ckpt['state_dict'].values()} <= {
        torch.int8, torch.float16, torch.int64}
    assert os.path.getsize(dst) < 0.35 * os.path.getsize(src)
    loaded = load_model(dst)
    for (key, a), b in zip(model.state_dict().items(),
                           loaded.state_dict().values()):
        assert b.dtype == a.dtype
        step = a.abs().max() / 127 if a.dim() >= 2 else 1e-3 * a.abs().max()
        assert (a - b).abs().max() <= step + 1e-6, key
    assert torch.equal(checkpoint_weights(ckpt)[key], b)
    from metatra_pyg.apps.experiment import load_initial_weights
    fresh = small_metatra(32)
    load_initial_weights(fresh, dst, 'x')
    assert all(torch.equal(a, b) for a, b in zip(
        loaded.state_dict().values(), fresh.state_dict().values()))


def test_inference_only_export_predicts_like_a_full_one(tmp_path):
    # The training-only submodules are left out (a quarter of the weights),
    # the loaded model's other weights equal those of the full export, and
    # a warm start from it is refused in one line.
    model = small_metatra(32)
    src, full = exported(tmp_path, model, torch.int8)
    slim = str(tmp_path / 'slim.pt')
    export_checkpoint(src, slim, torch.int8, inference_only=True)
    ckpt = load_checkpoint(slim)
    assert ckpt['inference_only'] == ['future_encoder', 'cvae.posterior']
    kept = {k for k in model.state_dict()
            if not k.startswith(('future_encoder.', 'cvae.posterior.'))}
    assert set(ckpt['state_dict']) == kept
    assert set(ckpt['weight_scales']) <= kept
    assert os.path.getsize(slim) < 0.85 * os.path.getsize(full)
    a, b = load_model(full).state_dict(), load_model(slim).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in kept)
    again = str(tmp_path / 'again.pt')  # exporting it again keeps the list
    export_checkpoint(slim, again, torch.float16, inference_only=True)
    assert load_checkpoint(again)['inference_only'] == ckpt['inference_only']
    from metatra_pyg.apps.experiment import load_initial_weights
    with pytest.raises(ValueError, match='inference-only checkpoint'):
        load_initial_weights(small_metatra(32), slim, 'x')
    del ckpt['state_dict']['decoder.stages.0.encoder.bias_ih']  # not listed
    broken = str(tmp_path / 'broken.pt')
    save_checkpoint(ckpt, broken)
    with pytest.raises(ValueError, match='do not fit.*decoder.stages.0'):
        load_model(broken)
