r"""Every ```python block of the README and of the documentation pages
runs as written from an empty folder; on the documentation pages, a block
whose every :obj:`print` line ends in a ``# comment`` prints exactly those
comments (the README's comments describe; ``tests/test_docs.py`` checks
the output of its layer example)."""
import contextlib
import glob
import io
import os.path as osp
import re

import pytest

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
PAGES = ['README.md'] + sorted(
    osp.relpath(p, ROOT) for p in glob.glob(osp.join(ROOT, 'docs', '*.md')))
#: Names whose blocks read the staged data (skipped without it; slow, as
#: they process a fold's splits).
STAGED = re.compile(r'\b(ETHUCY|SDD|SDDAllAgents|NBA|Metrica)\b')


def blocks():
    for page in PAGES:
        with open(osp.join(ROOT, page)) as f:
            text = f.read()
        for match in re.finditer(r'^```python\n(.*?)^```', text, re.S | re.M):
            line = text[:match.start()].count('\n') + 1
            code = match.group(1)
            marks = [pytest.mark.slow, pytest.mark.data] \
                if STAGED.search(code) else []
            yield pytest.param(page, line, code, id=f'{page}:{line}',
                               marks=marks)


BLOCKS = list(blocks())


def test_the_pages_have_blocks():
    assert {b.values[0] for b in BLOCKS} >= {'README.md',
                                             'docs/quickstart.md'}


@pytest.mark.parametrize('page,line,code', BLOCKS)
def test_block_runs_from_an_empty_folder(page, line, code, tmp_path,
                                         monkeypatch, request):
    if STAGED.search(code):
        monkeypatch.setenv('METATRA_DATA',
                           request.getfixturevalue('data_root'))
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, f'{page}:{line}', 'exec'), {})
    prints = [ln for ln in code.splitlines() if ln.startswith('print(')]
    if page.startswith('docs') and prints and all('# ' in ln
                                                  for ln in prints):
        expected = [ln.split('# ')[-1] for ln in prints]
        assert out.getvalue().splitlines() == expected
