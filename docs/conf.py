r"""Sphinx configuration of the metatra-pyg documentation (``make docs``).

Two pages are written when the build starts, so that they cannot drift:
the CLI reference (``_generated/cli.md``, from the command line's own
parser) and the results (``_generated/results.md``, the text of
``benchmarks/README.md`` with its links to files of the repository made
relative to the generated page).
"""
import os
import os.path as osp
import re
import sys

HERE = osp.dirname(osp.abspath(__file__))
sys.path.insert(0, osp.dirname(HERE))

import metatra_pyg  # noqa: E402

project = 'metatra-pyg'
author = 'The metatra-pyg contributors'
copyright = '2026, ' + author
release = version = metatra_pyg.__version__

extensions = ['sphinx.ext.autodoc', 'sphinx.ext.napoleon',
              'sphinx.ext.viewcode', 'myst_parser']
source_suffix = {'.rst': 'restructuredtext', '.md': 'markdown'}
exclude_patterns = ['_build', 'predictions', 'stats']
myst_heading_anchors = 3
autodoc_member_order = 'bysource'
autodoc_typehints = 'none'  # the docstrings give the types
napoleon_google_docstring = True
napoleon_numpy_docstring = False
html_theme = 'alabaster'
html_static_path = []


REPO = osp.dirname(HERE)
GENERATED = osp.join(HERE, '_generated')
_LINK = re.compile(r'(!?\[[^\]]*\])\(([^)\s]+)\)')


def _write(name: str, text: str) -> None:
    path = osp.join(GENERATED, name)
    os.makedirs(osp.dirname(path), exist_ok=True)
    if not osp.exists(path) or open(path).read() != text:
        with open(path, 'w') as f:
            f.write(text)


def generated_page(path: str) -> str:
    r"""Where the page of a markdown file of the repository is built: the
    benchmarks' README and result files under :obj:`GENERATED`, the files
    of ``docs/`` where they are."""
    rel = osp.relpath(path, REPO)
    if rel == osp.join('benchmarks', 'README.md'):
        return osp.join(GENERATED, 'results.md')
    if rel.startswith(osp.join('benchmarks', 'results') + os.sep):
        return osp.join(GENERATED, 'results', osp.basename(rel))
    if rel.startswith('docs' + os.sep):
        return path
    return ''


def repository_links(text: str, source: str) -> str:
    r"""The markdown links of the repository file :obj:`source` re-pointed
    from its generated page: pages to pages, other files to downloads,
    folders and pages outside the site to their repository path."""
    folder, page = osp.dirname(source), generated_page(source)

    def fix(match):
        label, target = match.groups()
        if re.match(r'^[a-z]+:|^#', target):
            return match.group(0)
        path, hash_, anchor = target.partition('#')
        full = osp.normpath(osp.join(folder, path))
        if full.endswith('.md'):
            full = generated_page(full) or full
        if osp.isdir(full) or not full.startswith(HERE):
            if full.endswith('.md') or osp.isdir(full):
                where = osp.relpath(full, REPO)
                return f'{label.lstrip("!")[1:-1]} (`{where}`)'
        return f'{label}({osp.relpath(full, osp.dirname(page))}' \
            f'{hash_}{anchor})'
    return _LINK.sub(fix, text)


def write_results(app) -> None:
    readme = osp.join(REPO, 'benchmarks', 'README.md')
    sources = [readme] + sorted(
        osp.join(REPO, 'benchmarks', 'results', f)
        for f in os.listdir(osp.join(REPO, 'benchmarks', 'results'))
        if f.endswith('.md'))
    for source in sources:
        with open(source) as f:
            text = repository_links(f.read(), source)
        if not text.startswith('# '):  # a page needs a title
            text = f'# {osp.basename(source)[:-3]}\n\n{text}'
        if source == readme:
            text += ('\n\n## Result files\n\n```{toctree}\n:maxdepth: 1\n'
                     ':glob:\n\nresults/*\n```\n')
        _write(osp.relpath(generated_page(source), GENERATED), text)


def write_cli_reference(app) -> None:
    from metatra_pyg.cli.parser import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and hasattr(
        a, '_name_parser_map'))
    lines = ['# Command line reference', '',
             'Every subcommand of `metatra-pyg`, with the help it prints '
             '(written from the parser when the documentation is built).',
             '', '```text', parser.format_help().rstrip(), '```', '']
    for name, p in sub.choices.items():
        lines += [f'## metatra-pyg {name}', '', '```text',
                  p.format_help().rstrip(), '```', '']
    _write('cli.md', '\n'.join(lines))


def setup(app):
    app.connect('builder-inited', write_cli_reference)
    app.connect('builder-inited', write_results)
