r"""Processed caches never run code and are rebuilt when they are not
exactly what the options and raw files would give (issue 12)."""
import glob
import json
import os
import os.path as osp
import pickle
import subprocess
import sys

import pytest
import torch

from metatra_pyg.cli import main
from metatra_pyg.datasets import TrackFiles
from metatra_pyg.datasets.cache import CACHE_FORMAT


class Payload:
    r"""Unpickling it (with :obj:`weights_only=False`) creates
    :obj:`marker`: a stand-in for any code."""
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, 'w'))


def plant(path, marker, as_torch=True):
    if as_torch:  # a torch zip file, as PyG writes
        torch.save(Payload(marker), str(path))
    else:  # a bare pickle
        with open(path, 'wb') as f:
            pickle.dump(Payload(marker), f)


def write_hall(root, frames=30, agents=2):
    # Straight walkers, frames 10 apart at 0.4 s.
    rows = [f'{10 * f}\t{a}\t{0.3 * f + a:.3f}\t{a:.1f}'
            for f in range(frames) for a in range(agents)]
    (root / 'hall.txt').write_text('\n'.join(rows) + '\n')


def hall(root, **kwargs):
    return TrackFiles(str(root), files=['hall.txt'], **kwargs)


def notices(capfd):
    return [line for line in capfd.readouterr().err.splitlines()
            if 'rebuilding' in line]


def test_payload_is_live(tmp_path):
    # The planted files of these tests do run code when PyG's fallback
    # (weights_only=False) loads them.
    plant(tmp_path / 'probe.pt', tmp_path / 'probe')
    torch.load(str(tmp_path / 'probe.pt'), weights_only=False)
    assert (tmp_path / 'probe').exists()


@pytest.mark.parametrize('as_torch', [True, False])
def test_planted_processed_files_never_run(tmp_path, capfd, as_torch):
    write_hall(tmp_path)
    first = hall(tmp_path)
    path = first.processed_paths[0]
    marker = tmp_path / 'marker'
    for name in ('pre_transform.pt', 'pre_filter.pt'):
        plant(osp.join(first.processed_dir, name), marker, as_torch)
    plant(path, marker, as_torch)
    capfd.readouterr()

    again = hall(tmp_path)
    assert not marker.exists()
    (line, ) = notices(capfd)
    assert line.startswith(path) and 'weights_only=True' in line
    assert ('refused it' in line) == as_torch  # else: not a torch file
    assert len(again) == len(first)
    assert torch.equal(again[0]['pedestrian'].x, first[0]['pedestrian'].x)
    # The rebuilt file is a plain weights-only cache.
    assert torch.load(path, weights_only=True)['format'] == CACHE_FORMAT

    # Loading a planted file by hand is a one-line error, never code.
    plant(path, marker, as_torch)
    with pytest.raises(ValueError, match='weights_only=True') as e:
        again.load(path)
    assert str(e.value).startswith(path) and '\n' not in str(e.value)
    assert not marker.exists()


def test_planted_cache_of_read_only_root_under_evaluate(
        tmp_path, monkeypatch, capfd):
    # `metatra-pyg evaluate` of a read-only folder of track files caches in
    # $METATRA_CACHE; planted files there run nothing.
    cache = tmp_path / 'cache'
    monkeypatch.setenv('METATRA_CACHE', str(cache))
    root = tmp_path / 'mine'
    root.mkdir()
    for name, speed in (('plaza', 0.3), ('station', 0.5)):
        rows = [f'{10 * f}\t{a}\t{speed * f:.3f}\t{a:.1f}'
                for a in range(3) for f in range(120)]
        (root / f'{name}.txt').write_text('\n'.join(rows) + '\n')
    root.chmod(0o555)
    try:
        args = ['evaluate', '--dataset', 'files', '--root', str(root),
                '--dt', '0.4', '--unit', 'm', '--baseline', 'cv', '--json']
        main(args + [str(tmp_path / 'a.json')])
        assert not osp.exists(root / 'processed')
        files = glob.glob(str(cache / '**' / '*.pt'), recursive=True)
        assert files
        marker = tmp_path / 'marker'
        for path in files:
            plant(path, marker)
        for folder in {osp.dirname(p) for p in files}:
            for name in ('pre_transform.pt', 'pre_filter.pt'):
                plant(osp.join(folder, name), marker, as_torch=False)
        capfd.readouterr()
        main(args + [str(tmp_path / 'b.json')])
    finally:
        root.chmod(0o755)
    assert not marker.exists()
    assert len(notices(capfd)) == len(files)
    a, b = (json.loads((tmp_path / f'{n}.json').read_text())
            for n in 'ab')
    for fold in a['folds']:
        for key in ('num_windows', 'num_agents', 'minADE', 'minFDE'):
            assert a['folds'][fold][key] == b['folds'][fold][key]


@pytest.mark.parametrize('damage, reason', [
    (lambda raw: b'', 'the file is empty'),
    (lambda raw: raw[:len(raw) // 2], 'unreadable, e.g. truncated'),
    (lambda raw: b'\0' * 100, 'unreadable, e.g. truncated'),
])
def test_damaged_cache_is_rebuilt(tmp_path, capfd, damage, reason):
    write_hall(tmp_path)
    first = hall(tmp_path)
    path = first.processed_paths[0]
    with open(path, 'rb') as f:
        raw = f.read()
    with open(path, 'wb') as f:
        f.write(damage(raw))
    capfd.readouterr()
    again = hall(tmp_path)
    (line, ) = notices(capfd)
    assert line.startswith(path) and reason in line
    assert len(again) == len(first)
    with open(path, 'rb') as f:
        assert f.read() == raw  # rebuilt identically
    hall(tmp_path)  # and reused from now on
    assert not notices(capfd)


def test_stale_config_is_rebuilt(tmp_path, capfd):
    write_hall(tmp_path)
    short = hall(tmp_path, obs_len=4, pred_len=4)
    full = hall(tmp_path)
    assert len(short) != len(full)
    # Another configuration's file under this configuration's name.
    os.replace(short.processed_paths[0], full.processed_paths[0])
    capfd.readouterr()
    again = hall(tmp_path)
    (line, ) = notices(capfd)
    assert 'built with other options' in line
    assert len(again) == len(full)
    assert again[0]['pedestrian'].x.size(1) == 8


def test_config_names_every_option(tmp_path):
    write_hall(tmp_path)
    dataset = hall(tmp_path, val_fraction=0.25)
    config = json.loads(dataset.config)
    assert config['val_fraction'] == 0.25 and config['files'] == ['hall.txt']
    (neighbor, group) = config['schema']['relations']
    assert neighbor['radius'] > 0 and 'velocity_tolerance' in group
    assert config['pre_transform'] == 'None'
    assert dataset.config == json.dumps(config, sort_keys=True)


def test_raw_file_change_and_old_format_are_rebuilt(tmp_path, capfd):
    write_hall(tmp_path, frames=30)
    first = hall(tmp_path)
    path = first.processed_paths[0]
    write_hall(tmp_path, frames=31)
    capfd.readouterr()
    assert len(hall(tmp_path)) == len(first) + 1
    (line, ) = notices(capfd)
    assert 'built from other raw files (hall.txt)' in line
    # PyG's own layout (no record of options and raw files).
    data, slices = first.collate([first[i] for i in range(len(first))])
    torch.save((data.to_dict(), slices), path)
    hall(tmp_path)
    (line, ) = notices(capfd)
    assert 'not a cache of the format' in line


def test_failed_write_keeps_the_old_cache(tmp_path, monkeypatch, capfd):
    write_hall(tmp_path)
    first = hall(tmp_path)
    path = first.processed_paths[0]
    with open(path, 'rb') as f:
        raw = f.read()

    def crash(obj, f, *args, **kwargs):
        f.write(b'PK\3\4 half a file')
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, 'save', crash)
    with pytest.raises(KeyboardInterrupt):
        hall(tmp_path, force_reload=True)
    monkeypatch.undo()
    with open(path, 'rb') as f:
        assert f.read() == raw
    assert glob.glob(path + '*') == [path]
    capfd.readouterr()
    hall(tmp_path)
    assert not notices(capfd)


KILLED_WRITE = r'''
import os, signal, sys, torch
from metatra_pyg.datasets import TrackFiles

def killed(obj, f, *args, **kwargs):
    f.write(b'PK\3\4 half a file')
    f.flush()
    os.kill(os.getpid(), signal.SIGKILL)

torch.save = killed
TrackFiles(sys.argv[1], files=['hall.txt'], force_reload=True)
'''


@pytest.mark.slow
@pytest.mark.skipif(os.name != 'posix', reason='SIGKILL')
def test_killed_write_leaves_no_partial_cache(tmp_path, capfd):
    write_hall(tmp_path)
    first = hall(tmp_path)
    path = first.processed_paths[0]
    with open(path, 'rb') as f:
        raw = f.read()
    proc = subprocess.run([sys.executable, '-c', KILLED_WRITE,
                           str(tmp_path)], capture_output=True)
    assert proc.returncode == -9
    (leftover, ) = glob.glob(path + '.tmp*')  # the killed write
    with open(path, 'rb') as f:
        assert f.read() == raw  # the cache is whole
    capfd.readouterr()
    assert len(hall(tmp_path)) == len(first)
    assert not notices(capfd)
    assert not osp.exists(leftover)  # cleaned up


def test_caches_are_compact_and_load_bit_identical(tmp_path, capfd,
                                                   monkeypatch):
    # Integer tensors (edge indices, frame indices, ids) are stored in the
    # smallest integer type: the cache is smaller, the scenes the same.
    import metatra_pyg.datasets.cache as cache
    from metatra_pyg.datasets.cache import compact_integers, restore_integers
    for folder in ('ref', 'compact'):
        (tmp_path / folder).mkdir()
        write_hall(tmp_path / folder, frames=40, agents=6)
    with monkeypatch.context() as m:  # a cache of int64 tensors
        m.setattr(cache, 'compact_integers', lambda tree: (tree, []))
        ref = hall(tmp_path / 'ref')
        scenes = [ref[i] for i in range(len(ref))]
    built = hall(tmp_path / 'compact')
    assert osp.getsize(built.processed_paths[0]) < 0.6 * osp.getsize(
        ref.processed_paths[0])
    payload = torch.load(built.processed_paths[0], weights_only=True)
    stored = payload['data']['scenes'][('pedestrian', 'group', 'pedestrian')]
    assert stored['edge_index'].dtype == torch.int8
    assert payload['compacted']
    loaded = hall(tmp_path / 'compact')  # read back from the cache
    assert 'rebuilding' not in capfd.readouterr().err

    def same(x, y):
        if isinstance(x, dict):  # the file paths differ, all else not
            return x.keys() == y.keys() and all(
                same(x[k], y[k]) for k in x if k != 'source')
        if torch.is_tensor(x):
            return x.dtype == y.dtype and torch.equal(x, y)
        return x == y

    assert len(loaded) == len(scenes) > 0
    assert all(same(a.to_dict(), loaded[i].to_dict())
               for i, a in enumerate(scenes))
    tree = {'a': {'i': torch.tensor([0, 40000])}, 'b': torch.tensor([-3])}
    small, where = compact_integers(tree)
    assert small['a']['i'].dtype == torch.int32
    assert small['b'].dtype == torch.int8
    back = restore_integers(small, where)
    assert back['a']['i'].dtype == torch.int64
    assert back['a']['i'].tolist() == [0, 40000]
