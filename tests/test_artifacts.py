r"""The weight budget of the working tree (``benchmarks/README.md``,
"Committed checkpoints"): every tracked checkpoint is described by
``benchmarks/artifacts.json``, no new checkpoint folder enters the tree, and
the tracked weights stay under a ceiling that only goes down; and
:mod:`benchmarks.artifacts` packs, fetches and verifies what left it."""
import os.path as osp
import shutil
import subprocess
import tarfile

import pytest

from benchmarks import artifacts

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
#: Bytes of all tracked weight files (benchmarks/checkpoints and the shipped
#: models of metatra_pyg/weights). 344.8 MB after issue 30's first removal
#: (113.1 MB), 339.1 MB when the CVAE row's checkpoints (9.6 MB) left and the
#: mode decoder's headline (5.6 MB) came, 233.5 MB after the second removal
#: (105.6 MB), 57.7 MB after the third (175.7 MB), 9.5 MB after the fourth
#: (48.2 MB), which left the headline and the round-trip benchmark; lower it
#: as folders leave the tree, never raise it. The target was 30 MB.
WEIGHT_CEILING = 9_600_000
#: The checkpoint folders that may still be tracked. Remove names as their
#: folders leave the tree; never add one (new checkpoints are released with
#: python -m benchmarks.artifacts pack, not committed).
TRACKED_FOLDERS = frozenset((
    'eth_ucy_dualtt_erm',
    'eth_ucy_long_budget_recipe_erm',
))
#: A small benchmark for the pack/fetch round trip (2 files, 0.6 MB).
SMALL = 'eth_ucy_long_budget_recipe_erm'


def git_files(*paths):
    try:
        out = subprocess.run(['git', 'ls-files', '-z', '--', *paths],
                             cwd=ROOT, capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip('not a git checkout')
    return [p for p in out.stdout.decode().split('\0') if p]


def test_every_tracked_checkpoint_is_in_the_manifest():
    entries = {e['file']: e for e in artifacts.read_manifest()}
    tracked = [p for p in git_files('benchmarks/checkpoints')
               if p.endswith('.pt')]
    assert tracked
    for path in tracked:
        entry = entries[path[len(artifacts.GIT_PREFIX):]]
        full = osp.join(ROOT, path)
        assert osp.getsize(full) == entry['size'], path
        assert artifacts.sha256_of(full) == entry['sha256'], path


def test_no_new_checkpoint_folder_enters_the_tree():
    folders = {p.split('/')[2] for p in git_files('benchmarks/checkpoints')
               if p.count('/') >= 3}
    assert folders, 'no checkpoint folder found'
    assert folders <= TRACKED_FOLDERS, sorted(folders - TRACKED_FOLDERS)


def test_tracked_weights_stay_under_the_ceiling():
    weights = [p for p in git_files('benchmarks/checkpoints',
                                    'metatra_pyg/weights')
               if p.endswith('.pt')]
    total = sum(osp.getsize(osp.join(ROOT, p)) for p in weights)
    assert total <= WEIGHT_CEILING, f'{total:,} bytes of tracked weights'


def test_manifest_describes_every_file_once():
    entries = artifacts.read_manifest()
    files = [e['file'] for e in entries]
    assert len(files) == len(set(files))
    for e in entries:
        assert e['file'] == f"{e['benchmark']}/{e['fold']}_s{e['seed']}.pt"
        assert e['archive'] == f"{e['benchmark']}.tar"
        assert len(e['sha256']) == 64
        assert e['commit'] is None or len(e['commit']) == 40


def test_pack_fetch_verify_round_trip(tmp_path, monkeypatch):
    archives = artifacts.pack(str(tmp_path / 'release'), [SMALL])
    assert [osp.basename(a) for a in archives] == [f'{SMALL}.tar']
    root = tmp_path / 'checkpoints'
    monkeypatch.setenv(artifacts.SOURCE_VARIABLE,
                       (tmp_path / 'release').as_uri())
    assert artifacts.fetch([SMALL], root=str(root)) == 2
    assert artifacts.missing(SMALL, str(root)) == []
    assert artifacts.fetch([SMALL], root=str(root)) == 0  # all present
    states = artifacts.verify(str(root))
    assert len(states['ok']) == 2 and not states['mismatch']
    (root / SMALL / 'eth_s0.pt').write_bytes(b'planted')
    (root / SMALL / 'extra_s9.pt').write_bytes(b'unknown')
    states = artifacts.verify(str(root))
    assert states['mismatch'] == [f'{SMALL}/eth_s0.pt']
    assert states['unknown'] == [f'{SMALL}/extra_s9.pt']


def test_fetch_refuses_a_file_that_does_not_match(tmp_path):
    release = tmp_path / 'release'
    artifacts.pack(str(release), [SMALL])
    with tarfile.open(release / f'{SMALL}.tar') as tar:
        tar.extractall(tmp_path / 'x', filter='data')
    planted = tmp_path / 'x' / SMALL / 'eth_s0.pt'
    data = bytearray(planted.read_bytes())
    data[-1] ^= 1  # one bit
    planted.write_bytes(bytes(data))
    with tarfile.open(release / f'{SMALL}.tar', 'w') as tar:
        tar.add(tmp_path / 'x' / SMALL, arcname=SMALL)
    root = tmp_path / 'checkpoints'
    with pytest.raises(artifacts.ArtifactError, match='sha256'):
        artifacts.fetch([SMALL], source=str(release), root=str(root))
    assert not (root / SMALL / 'eth_s0.pt').exists()


def test_offline_fetch_takes_a_removed_file_from_git(tmp_path):
    if shutil.which('git') is None:
        pytest.skip('no git')
    removed = [e for e in artifacts.read_manifest()
               if not osp.exists(osp.join(artifacts.CHECKPOINTS, e['file']))]
    assert removed, 'every checkpoint is in the tree'
    entry = removed[0]
    try:
        data = artifacts.from_git(entry)
    except artifacts.ArtifactError as e:
        pytest.skip(f'shallow clone: {e}')
    assert artifacts.sha256_bytes(data) == entry['sha256']
    line = artifacts.missing_line(entry['benchmark'],
                                  artifacts.missing(entry['benchmark']), 15)
    assert 'benchmarks.artifacts fetch ' + entry['benchmark'] in line
    assert '\n' not in line


def test_a_study_kept_out_of_git_is_listed_without_a_commit(
        tmp_path, monkeypatch):
    folder = tmp_path / 'eth_ucy_study'
    folder.mkdir()
    (folder / 'eth_s0.pt').write_bytes(b'weights')
    monkeypatch.setattr(artifacts, 'CHECKPOINTS', str(tmp_path))
    monkeypatch.setattr(artifacts, 'tracked_checkpoints', lambda: [])
    monkeypatch.setattr(artifacts, 'read_manifest', lambda: [])
    (entry, ) = artifacts.build_manifest(['eth_ucy_study'])
    assert entry['file'] == 'eth_ucy_study/eth_s0.pt'
    assert entry['commit'] is None
    assert entry['sha256'] == artifacts.sha256_bytes(b'weights')
    with pytest.raises(artifacts.ArtifactError, match='never committed'):
        artifacts.from_git(entry)
    with pytest.raises(artifacts.ArtifactError, match='no such checkpoint'):
        artifacts.build_manifest(['eth_ucy_none'])


def test_unknown_benchmark_is_a_one_line_error():
    with pytest.raises(artifacts.ArtifactError, match='not in benchmarks'):
        artifacts.fetch(['no_such_benchmark'])
