r"""The statistics tables of the dataset classes' docstrings (PyG style):
per protocol, fold and split, the windows, agents per node type and edges
per edge type (last observed frame) of the default options.

    METATRA_DATA=../shared/data python -m benchmarks.dataset_tables [--write]

prints every table (``--write`` puts them into the docstrings, between the
``.. statistics:`` and ``.. end statistics`` comments);
``tests/test_dataset_tables.py`` checks that the docstrings hold the
tables of the staged data. Only the classes of :data:`TABLES` have one: the
others are in :data:`NO_TABLE`, with the reason.
"""
import argparse
import inspect
import re
import sys
from typing import Dict, List, Optional, Tuple

from metatra_pyg.datasets import registry

#: class name -> (registered dataset name, [(protocol, fold, splits,
#: options)]). Computing these takes about a minute on 2 cores.
TABLES: Dict[str, Tuple[str, List[Tuple[str, Optional[str], Tuple[str, ...],
                                        Dict]]]] = {
    'ETHUCY': ('eth_ucy', [('loo', fold, ('train', 'val', 'test'), {})
                           for fold in ('eth', 'hotel', 'univ', 'zara1',
                                        'zara2')]
               + [('all', None, ('train', 'val', 'test'), {})]),
    'SDD': ('sdd', [('trajnet', None, ('train', 'val', 'test'), {})]),
    'SyntheticCrowds': ('synthetic', [
        ('loo', 'plaza', ('train', 'val', 'test'), {})]),
    'MetricaExcerpt': ('metrica_excerpt', [
        ('loo', 'kloppy_epts_excerpt', ('test', ),
         {'obs_len': 3, 'pred_len': 5, 'dt': 0.2})]),
}
#: The dataset classes without a table, and why.
NO_TABLE: Dict[str, str] = {
    'NBA': 'processing the splits of its 5 folds and of the split by game '
    'takes several minutes',
    'SDDAllAgents': 'processing the raw annotations of its splits takes '
    'minutes',
    'SDD (leave one location out)': 'the 8 folds take minutes; the TrajNet '
    'split has a table',
    'Metrica': 'the sample games are not staged',
    'NBAArrays': 'users bring the arrays; none are staged',
    'TrackFiles': 'your own files: there is no fixed data',
}
START, END = '.. statistics:', '.. end statistics'


def split_row(dataset) -> Dict:
    r"""The windows, agents per node type and edges per edge type of one
    processed split (:meth:`~metatra_pyg.datasets.TrajectoryDataset.sizes`)."""
    agents, edges = dataset.sizes()
    return {'windows': len(dataset), 'agents': agents,
            'edges': {et[1] if len(agents) == 1 else '-'.join(et): n
                      for et, n in edges.items()}}


def table(class_name: str) -> str:
    r"""The reStructuredText statistics table of a class of
    :data:`TABLES`."""
    name, specs = TABLES[class_name]
    root = registry.default_root(name)
    cls = registry.dataset_class(name)
    rows = []
    for protocol, fold, splits, options in specs:
        target = registry.fold_of(fold, protocol) if fold else None
        for split in splits:
            row = split_row(cls(root, split, target=target, **options))
            rows.append([protocol, fold or '-', split,
                         f'{row["windows"]:,}'] +
                        [f'{n:,}' for n in row['agents'].values()] +
                        [f'{n:,}' for n in row['edges'].values()])
            agents, edges = list(row['agents']), list(row['edges'])
    header = (['protocol', 'fold', 'split', '#windows'] +
              [f'#{nt}' for nt in agents] + [f'#{e} edges' for e in edges])
    opts = {k: v for _, _, _, o in specs for k, v in o.items()}
    lines = [START, '', '**Statistics** (default options'
             + (''.join(f', {k}={v}' for k, v in opts.items()))
             + ';', 'edges at the last observed frame; written by',
             '``python -m benchmarks.dataset_tables``):', '',
             '.. list-table::', '    :header-rows: 1', '']
    for cells in [header] + rows:
        lines += [f'    * - {cells[0]}'] + [f'      - {c}' for c in cells[1:]]
    return '\n'.join(lines + ['', END])


def docstring_table(cls) -> Optional[str]:
    r"""The statistics block of a class's docstring (dedented), if any."""
    doc = inspect.cleandoc(cls.__doc__ or '')
    match = re.search(re.escape(START) + r'.*?' + re.escape(END), doc, re.S)
    return match.group(0) if match else None


def write(class_name: str, text: str) -> None:
    r"""Puts :obj:`text` into the class's docstring, replacing its block,
    else before its :obj:`Args:` (or at its end)."""
    cls = registry.dataset_class(TABLES[class_name][0])
    path = inspect.getsourcefile(cls)
    with open(path) as f:
        source = f.read()
    begin = source.index('r"""', source.index(f'class {class_name}(')) + 4
    end = source.index('"""', begin)
    doc = source[begin:end]
    indented = '\n'.join(('    ' + line) if line else ''
                         for line in text.splitlines()) + '\n'
    old = re.search(r'    ' + re.escape(START) + r'.*?' + re.escape(END)
                    + r'\n', doc, re.S)
    if old:
        doc = doc[:old.start()] + indented + doc[old.end():]
    elif '\n    Args:\n' in doc:
        at = doc.index('\n    Args:\n') + 1
        doc = doc[:at] + indented + '\n' + doc[at:]
    else:
        doc = doc.rstrip(' ') + '\n' + indented + '    '
    with open(path, 'w') as f:
        f.write(source[:begin] + doc + source[end:])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('classes', nargs='*', default=sorted(TABLES))
    p.add_argument('--write', action='store_true',
                   help='write the tables into the docstrings')
    args = p.parse_args()
    unknown = set(args.classes) - set(TABLES)
    if unknown:
        sys.exit(f'no table for {sorted(unknown)} (see NO_TABLE)')
    for name in args.classes:
        text = table(name)
        print(f'{name}:\n{text}\n')
        if args.write:
            write(name, text)


if __name__ == '__main__':
    main()
