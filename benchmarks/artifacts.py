r"""The benchmark checkpoints outside the working tree: a manifest, release
archives, fetching and verification.

``benchmarks/artifacts.json`` lists every checkpoint of
``benchmarks/checkpoints/<benchmark>/<fold>_s<seed>.pt``, committed now or
before: its benchmark, fold, seed, file (relative to
``benchmarks/checkpoints``), size, sha256, the git commit that holds it and
the release archive it is packed in (``<benchmark>.tar``). The working tree
keeps only a few of them (``tests/test_artifacts.py`` holds the budget);
the others are fetched when needed::

    python -m benchmarks.artifacts manifest        # (re)write the manifest
    python -m benchmarks.artifacts manifest --add BENCHMARK ...   # + study
    python -m benchmarks.artifacts pack OUT        # OUT/<benchmark>.tar
    python -m benchmarks.artifacts fetch [BENCHMARK ...] [--source URL|DIR]
    python -m benchmarks.artifacts verify          # what is present

``fetch`` takes the archives from :obj:`--source` (default
:obj:`$METATRA_ARTIFACTS`: a URL base such as ``https://.../releases/...``
or ``file:///...``, or a folder, holding what ``pack`` wrote); without a
source it extracts each file from the git commit that last held it
(``git show <commit>:<path>``, offline; a shallow clone lacks the commits).
Every file is checked against its sha256 before it is written. A study's
checkpoints that never enter git (``manifest --add``) have no commit
(:obj:`null`): only their release archive holds them.
"""
import argparse
import hashlib
import io
import json
import os
import os.path as osp
import re
import subprocess
import sys
import tarfile
import tempfile
import urllib.parse
import urllib.request
from typing import Dict, Iterable, List, Optional

from metatra_pyg.atomic import atomic_write
from metatra_pyg.io.integrity import sha256_of

HERE = osp.dirname(osp.abspath(__file__))
REPO = osp.dirname(HERE)
CHECKPOINTS = osp.join(HERE, 'checkpoints')
MANIFEST = osp.join(HERE, 'artifacts.json')
#: The environment variable naming where the release archives are.
SOURCE_VARIABLE = 'METATRA_ARTIFACTS'
#: The path of the checkpoints in the repository (git paths use '/').
GIT_PREFIX = 'benchmarks/checkpoints/'
_FILE = re.compile(r'^(?P<benchmark>[^/]+)/(?P<fold>.+)_s(?P<seed>\d+)\.pt$')
HOW_TO_GET = (f'python -m benchmarks.artifacts fetch <benchmark> (from '
              f'${SOURCE_VARIABLE}, a URL base or folder of the release '
              f'archives; without it, from the git commit named in '
              f'benchmarks/artifacts.json, which a full clone holds)')


class ArtifactError(RuntimeError):
    r"""A checkpoint that cannot be fetched or does not match the
    manifest."""


def _git(*args: str) -> bytes:
    res = subprocess.run(['git', *args], cwd=REPO, capture_output=True)
    if res.returncode:
        raise ArtifactError(f'git {" ".join(args)}: '
                            f'{res.stderr.decode().strip().splitlines()[-1]}')
    return res.stdout


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def tracked_checkpoints() -> List[str]:
    r"""The checkpoint files tracked by git, relative to
    ``benchmarks/checkpoints``."""
    out = _git('ls-files', '-z', '--', GIT_PREFIX).decode()
    return sorted(p[len(GIT_PREFIX):] for p in out.split('\0')
                  if p.endswith('.pt'))


def last_commits(files: Iterable[str]) -> Dict[str, str]:
    r"""The commit that last changed each of :obj:`files` (tracked, so that
    commit holds their current content)."""
    wanted = set(files)
    found: Dict[str, str] = {}
    commit = None
    log = _git('log', '--format=%x01%H', '--name-only', '--', GIT_PREFIX)
    for line in log.decode().splitlines():
        if line.startswith('\x01'):
            commit = line[1:]
        elif line.startswith(GIT_PREFIX):
            name = line[len(GIT_PREFIX):]
            if name in wanted and name not in found:
                found[name] = commit
    return found


def entry_of(file: str, commit: Optional[str]) -> Dict:
    r"""The manifest entry of a checkpoint present in the tree."""
    match = _FILE.match(file)
    if match is None:
        raise ArtifactError(f'{file}: not named <benchmark>/<fold>_s<seed>.pt')
    path = osp.join(CHECKPOINTS, file)
    return {'benchmark': match['benchmark'], 'fold': match['fold'],
            'seed': int(match['seed']), 'file': file,
            'size': osp.getsize(path), 'sha256': sha256_of(path),
            'commit': commit, 'archive': f'{match["benchmark"]}.tar'}


def read_manifest(path: str = MANIFEST) -> List[Dict]:
    r"""The entries of the manifest (none if it does not exist)."""
    if not osp.exists(path):
        return []
    with open(path) as f:
        return json.load(f)['files']


def write_manifest(entries: List[Dict], path: str = MANIFEST) -> None:
    doc = {'about': 'benchmarks/checkpoints/<file>, in the tree or not; '
           'python -m benchmarks.artifacts',
           'how_to_get': HOW_TO_GET,
           'files': sorted(entries, key=lambda e: e['file'])}
    text = json.dumps(doc, indent=1) + '\n'
    atomic_write(path, lambda f: f.write(text.encode()))


def study_checkpoints(benchmarks: Iterable[str]) -> List[str]:
    r"""The checkpoint files present under ``benchmarks/checkpoints/<b>/``
    of :obj:`benchmarks`, relative to ``benchmarks/checkpoints``."""
    files = []
    for benchmark in benchmarks:
        folder = osp.join(CHECKPOINTS, benchmark)
        if not osp.isdir(folder):
            raise ArtifactError(f'{folder}: no such checkpoint folder')
        files += [f'{benchmark}/{name}' for name in sorted(os.listdir(folder))
                  if name.endswith('.pt')]
    return files


def build_manifest(studies: Iterable[str] = ()) -> List[Dict]:
    r"""Every tracked checkpoint (with the commit that holds its content),
    the checkpoints present of the benchmarks :obj:`studies` that stay out
    of git (commit :obj:`None`), plus the entries of the current manifest
    that have left the tree."""
    tracked = tracked_checkpoints()
    commits = last_commits(tracked)
    entries = {f: entry_of(f, commits[f]) for f in tracked}
    for f in study_checkpoints(studies):
        entries.setdefault(f, entry_of(f, None))
    for old in read_manifest():
        entries.setdefault(old['file'], old)
    return list(entries.values())


def by_benchmark(entries: List[Dict]) -> Dict[str, List[Dict]]:
    out: Dict[str, List[Dict]] = {}
    for e in entries:
        out.setdefault(e['benchmark'], []).append(e)
    return out


def local_state(entry: Dict, root: str = CHECKPOINTS) -> str:
    r""":obj:`"ok"`, :obj:`"missing"` or :obj:`"mismatch"` for the local
    copy of :obj:`entry` under :obj:`root`."""
    path = osp.join(root, entry['file'])
    if not osp.exists(path):
        return 'missing'
    if osp.getsize(path) != entry['size'] or sha256_of(path) != entry[
            'sha256']:
        return 'mismatch'
    return 'ok'


def missing(benchmark: str, root: str = CHECKPOINTS) -> List[Dict]:
    r"""The manifest entries of :obj:`benchmark` not present (or not
    matching) under :obj:`root`."""
    return [e for e in by_benchmark(read_manifest()).get(benchmark, [])
            if local_state(e, root) != 'ok']


def missing_line(benchmark: str, absent: List[Dict], total: int) -> str:
    r"""One line: what is missing of a benchmark and how to get it."""
    return (f'{benchmark}: {len(absent)} of {total} checkpoints are not in '
            f'benchmarks/checkpoints; get them with python -m '
            f'benchmarks.artifacts fetch {benchmark} (from '
            f'${SOURCE_VARIABLE}, else from git history)')


def _checked(entry: Dict, data: bytes, where: str) -> bytes:
    if len(data) != entry['size'] or sha256_bytes(data) != entry['sha256']:
        raise ArtifactError(f'{where}: {entry["file"]} does not match its '
                            f'sha256 in benchmarks/artifacts.json')
    return data


def from_git(entry: Dict) -> bytes:
    r"""The content of :obj:`entry` from the commit that holds it,
    verified."""
    if entry['commit'] is None:
        raise ArtifactError(
            f'{entry["file"]}: never committed; only the release archive '
            f'{entry["archive"]} holds it (set ${SOURCE_VARIABLE})')
    try:
        data = _git('show', f'{entry["commit"]}:{GIT_PREFIX}{entry["file"]}')
    except ArtifactError as e:
        raise ArtifactError(
            f'{entry["file"]}: commit {entry["commit"][:12]} is not in this '
            f'clone (shallow?); set ${SOURCE_VARIABLE} to the release '
            f'archives or run git fetch --unshallow ({e})') from None
    return _checked(entry, data, f'commit {entry["commit"][:12]}')


def _open_archive(source: str, archive: str, tmp: str) -> str:
    # A local path of the archive: in a folder, or downloaded from a URL.
    scheme = urllib.parse.urlparse(source).scheme
    if len(scheme) <= 1:  # a folder (or a Windows drive letter)
        path = osp.join(source, archive)
        if not osp.exists(path):
            raise ArtifactError(f'{path}: no such archive')
        return path
    url = source.rstrip('/') + '/' + archive
    path = osp.join(tmp, archive)
    try:
        with urllib.request.urlopen(url) as r, open(path, 'wb') as f:
            while chunk := r.read(1 << 20):
                f.write(chunk)
    except OSError as e:
        raise ArtifactError(f'{url}: {e}') from None
    return path


def from_archives(entries: List[Dict], source: str) -> Dict[str, bytes]:
    r"""The contents of :obj:`entries` from the archives under
    :obj:`source` (a URL base or folder), verified."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for archive in sorted({e['archive'] for e in entries}):
            path = _open_archive(source, archive, tmp)
            with tarfile.open(path) as tar:
                for e in entries:
                    if e['archive'] != archive:
                        continue
                    try:
                        member = tar.extractfile(e['file'])
                    except KeyError:
                        member = None
                    if member is None:
                        raise ArtifactError(f'{archive}: no {e["file"]}')
                    out[e['file']] = _checked(e, member.read(), archive)
    return out


def fetch(benchmarks: Optional[List[str]] = None,
          source: Optional[str] = None, root: str = CHECKPOINTS) -> int:
    r"""Writes the missing checkpoints of :obj:`benchmarks` (default:
    all) under :obj:`root`; returns how many were written.

    Args:
        benchmarks (List[str], optional): Benchmark names of the manifest.
        source (str, optional): A URL base or folder of the archives of
            :func:`pack`; default :obj:`$METATRA_ARTIFACTS`, and without
            it the git commits of the manifest.
        root (str): Where the checkpoint folders are.
    """
    groups = by_benchmark(read_manifest())
    unknown = sorted(set(benchmarks or ()) - set(groups))
    if unknown:
        raise ArtifactError(f'not in benchmarks/artifacts.json: '
                            f'{", ".join(unknown)}')
    todo = [e for b in benchmarks or sorted(groups) for e in groups[b]
            if local_state(e, root) != 'ok']
    source = source or os.environ.get(SOURCE_VARIABLE)
    if source:
        contents = from_archives(todo, source)
    else:
        contents = {e['file']: from_git(e) for e in todo}
    for file, data in contents.items():
        atomic_write(osp.join(root, file), lambda f, d=data: f.write(d))
    return len(contents)


def pack(out: str, benchmarks: Optional[List[str]] = None,
         root: str = CHECKPOINTS) -> List[str]:
    r"""Writes :obj:`out/<benchmark>.tar` for every benchmark of the
    manifest (or those named), from the files under :obj:`root` where they
    match, else from git; returns the archives written."""
    groups = by_benchmark(read_manifest())
    written = []
    for benchmark in benchmarks or sorted(groups):
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode='w') as tar:
            for e in sorted(groups[benchmark], key=lambda e: e['file']):
                if local_state(e, root) == 'ok':
                    with open(osp.join(root, e['file']), 'rb') as f:
                        data = f.read()
                else:
                    data = from_git(e)
                info = tarfile.TarInfo(e['file'])
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
        path = osp.join(out, f'{benchmark}.tar')
        atomic_write(path, lambda f: f.write(buf.getvalue()))
        written.append(path)
    return written


def verify(root: str = CHECKPOINTS) -> Dict[str, List[str]]:
    r"""The files of the manifest by state under :obj:`root`
    (:obj:`"ok"`, :obj:`"missing"`, :obj:`"mismatch"`), and the
    checkpoints present that the manifest lacks (:obj:`"unknown"`)."""
    entries = read_manifest()
    states: Dict[str, List[str]] = {'ok': [], 'missing': [], 'mismatch': [],
                                    'unknown': []}
    for e in entries:
        states[local_state(e, root)].append(e['file'])
    known = {e['file'] for e in entries}
    for folder, _, files in os.walk(root):
        for name in files:
            rel = osp.relpath(osp.join(folder, name), root)
            rel = rel.replace(os.sep, '/')
            if name.endswith('.pt') and rel not in known:
                states['unknown'].append(rel)
    return states


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = p.add_subparsers(dest='command', required=True)
    mf = sub.add_parser('manifest', help='(re)write benchmarks/artifacts.json')
    mf.add_argument('--add', nargs='+', default=[], metavar='BENCHMARK',
                    help='also list the present checkpoints of these '
                    'benchmarks, which stay out of git')
    pk = sub.add_parser('pack', help='write <benchmark>.tar archives')
    pk.add_argument('out')
    pk.add_argument('benchmarks', nargs='*')
    ft = sub.add_parser('fetch', help='get missing checkpoints')
    ft.add_argument('benchmarks', nargs='*')
    ft.add_argument('--source', help=f'URL base or folder of the archives '
                    f'(default ${SOURCE_VARIABLE}; without it, git)')
    sub.add_parser('verify', help='check the checkpoints present')
    args = p.parse_args()
    try:
        if args.command == 'manifest':
            entries = build_manifest(args.add)
            write_manifest(entries)
            print(f'{len(entries)} checkpoints in {MANIFEST}')
        elif args.command == 'pack':
            for path in pack(args.out, args.benchmarks or None):
                print(path)
        elif args.command == 'fetch':
            print(f'{fetch(args.benchmarks or None, args.source)} '
                  f'checkpoints written')
        else:
            states = verify()
            print(', '.join(f'{len(v)} {k}' for k, v in states.items()))
            for k in ('mismatch', 'unknown'):
                for file in states[k]:
                    print(f'{k}: {file}')
            if states['mismatch']:
                sys.exit(1)
    except ArtifactError as e:
        sys.exit(f'error: {e}')


if __name__ == '__main__':
    main()
