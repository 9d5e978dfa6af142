r"""The package's layering (docs/architecture.md): every import of a
:mod:`metatra_pyg` module goes down the layer table below, there is no
import circle, and every module imports on its own.

The import graph is read from the source with :mod:`ast` (nothing is
executed): :obj:`import` and :obj:`from ... import` statements anywhere in
a module (also inside functions), relative ones resolved, and
:func:`importlib.import_module` calls with a literal name.
"""
import ast
import json
import os
import os.path as osp
import subprocess
import sys
from typing import Dict, List, Optional, Set, Tuple

import pytest

from metatra_pyg import MOVED_MODULES

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
PACKAGE = 'metatra_pyg'

#: The layers, lowest first, with the layers each may import besides its
#: own. A layer may only name layers listed before it. Every layer but the
#: base is a folder of the package, named like the layer; the modules of
#: the package root are the base, and ``benchmarks`` (outside the package)
#: sits on top.
LAYERS: Dict[str, Set[str]] = {
    'base': set(),
    'data': {'base'},
    'io': {'base', 'data'},
    'datasets': {'base', 'data', 'io'},
    'nn': {'base', 'data'},
    'models': {'base', 'data', 'nn'},
    'analysis': {'base', 'data'},
    'engine': {'base', 'data', 'nn', 'models', 'analysis'},
    'meta': {'base', 'data', 'nn', 'models', 'analysis', 'engine'},
    'apps': {'base', 'data', 'io', 'datasets', 'nn', 'models', 'analysis',
             'engine', 'meta'},
    'cli': {'base', 'data', 'io', 'datasets', 'nn', 'models', 'analysis',
            'engine', 'meta', 'apps'},
    'benchmarks': {'base', 'data', 'io', 'datasets', 'nn', 'models',
                   'analysis', 'engine', 'meta', 'apps', 'cli'},
}

#: The folders read: the package and the benchmarks.
TOP_FOLDERS = (PACKAGE, 'benchmarks')


def module_files() -> Dict[str, str]:
    r"""Module name -> source file of every module of the package."""
    modules = {}
    for top in TOP_FOLDERS:
        modules.update(_module_files(top))
    return modules


def _module_files(top: str) -> Dict[str, str]:
    modules = {}
    for folder, dirs, files in os.walk(osp.join(ROOT, top)):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__')
        for name in sorted(files):
            if not name.endswith('.py'):
                continue
            path = osp.join(folder, name)
            parts = osp.relpath(path, ROOT)[:-3].split(os.sep)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            modules['.'.join(parts)] = path
    return modules


MODULES = module_files()


def layer_of(module: str) -> Optional[str]:
    r"""The layer of a module, from its folder: the first folder under the
    package, :obj:`"base"` for the package root and its modules,
    :obj:`"benchmarks"` for the benchmarks; :obj:`None` for a folder of the
    package that is no layer."""
    parts = module.split('.')
    if parts[0] == 'benchmarks':
        return 'benchmarks'
    if len(parts) == 1 or MODULES.get(module, '').endswith(
            f'{PACKAGE}{os.sep}{parts[1]}.py'):
        return 'base'
    return parts[1] if parts[1] in LAYERS else None


def _known(name: str) -> Optional[str]:
    # The longest prefix of a dotted name that is a module of the package.
    parts = name.split('.')
    for n in range(len(parts), 0, -1):
        if '.'.join(parts[:n]) in MODULES:
            return '.'.join(parts[:n])
    return None


def imported_names(module: str) -> List[Tuple[str, int]]:
    r"""Every dotted name :obj:`module` imports (relative imports made
    absolute; ``from pkg import name`` gives ``pkg`` and ``pkg.name``;
    constant :func:`importlib.import_module` calls too), with its line."""
    path = MODULES[module]
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    package = module if path.endswith('__init__.py') else \
        module.rpartition('.')[0]
    found: List[Tuple[str, int]] = []
    for node in ast.walk(tree):
        names: List[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - node.level + 1]
                source = '.'.join(base + ([node.module] if node.module
                                          else []))
            else:
                source = node.module or ''
            names = [source] + [f'{source}.{alias.name}'
                                for alias in node.names]
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and getattr(node.func, 'attr', getattr(node.func, 'id', None))
              == 'import_module'):
            names = [node.args[0].value]
        found += [(name, node.lineno) for name in names]
    return found


def imports_of(module: str) -> Dict[str, int]:
    r"""The package modules :obj:`module` imports, with the line of the
    first import of each."""
    found: Dict[str, int] = {}
    for name, line in imported_names(module):
        # "from pkg import name": name is a submodule only if one exists
        target = name if name in MODULES else _known(name)
        if target is not None and target != module:
            found.setdefault(target, line)
    return found


GRAPH = {module: imports_of(module) for module in MODULES}


def test_no_module_imports_a_moved_module_by_its_first_name():
    # MOVED_MODULES keeps old names importable for users; inside the package
    # and the benchmarks an old name would hide an import from the layers.
    for module, path in MODULES.items():
        for name, line in imported_names(module):
            old = next((o for o in MOVED_MODULES
                        if name == o or name.startswith(o + '.')), None)
            assert old is None, (f'{path}:{line} imports {old} '
                                 f'(now {MOVED_MODULES[old]})')


#: The most lines a module of the package may have.
MAX_MODULE_LINES = 500


def test_no_module_is_over_the_line_limit():
    # One concept per module: a longer one holds more than one.
    long = {}
    for module, path in MODULES.items():
        with open(path) as f:
            lines = sum(1 for _ in f)
        if module.startswith(PACKAGE) and lines > MAX_MODULE_LINES:
            long[path] = lines
    assert not long, f'modules over {MAX_MODULE_LINES} lines: {long}'


def test_layer_table_only_names_lower_layers():
    seen: Set[str] = set()
    for layer, allowed in LAYERS.items():
        assert allowed <= seen, (layer, allowed - seen)
        seen.add(layer)


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if layer_of(m) is None]
    assert not missing, (f'put these modules in the folder of a layer, or '
                         f'add their folder to LAYERS (and to '
                         f'docs/architecture.md): {missing}')
    folders = {osp.basename(osp.dirname(p)) for p in MODULES.values()
               if osp.dirname(osp.dirname(p)) == osp.join(ROOT, PACKAGE)}
    assert folders <= set(LAYERS), folders - set(LAYERS)
    assert layer_of('metatra_pyg.atomic') == 'base'
    assert layer_of('metatra_pyg.engine.train') == 'engine'


def test_the_graph_sees_known_imports():
    # The AST reading finds what the code does import (a guard against a
    # check that passes because it sees nothing).
    assert 'metatra_pyg.engine.train' in GRAPH['metatra_pyg.meta.mgtp']
    assert 'metatra_pyg.datasets.registry' in \
        GRAPH['metatra_pyg.apps.experiment']
    # in a function:
    assert 'metatra_pyg.analysis.viz' in GRAPH['metatra_pyg.apps.predict']
    assert 'metatra_pyg.data.relations' in GRAPH['metatra_pyg.data.scene']
    assert 'metatra_pyg.datasets.registry' in GRAPH['metatra_pyg.cli.checks']
    assert 'metatra_pyg.io.text' in GRAPH['metatra_pyg.io.trajnet']
    assert 'metatra_pyg.io.integrity' in GRAPH['metatra_pyg.datasets.base']


def test_every_import_goes_down_the_layers():
    upward = []
    for module, targets in GRAPH.items():
        layer = layer_of(module)
        for target, line in targets.items():
            other = layer_of(target)
            if other != layer and other not in LAYERS[layer]:
                upward.append(f'{MODULES[module]}:{line}: {module} ({layer}) '
                              f'imports {target} ({other})')
    assert not upward, 'imports against the layering:\n' + '\n'.join(upward)


def test_nothing_imports_the_cli():
    # Only the command line's own modules (and the benchmarks) import it.
    users = [m for m, targets in GRAPH.items()
             if layer_of(m) not in ('cli', 'benchmarks')
             and any(layer_of(t) == 'cli' for t in targets)]
    assert not users
    assert layer_of('metatra_pyg.cli.commands') == 'cli'


def _private(name: str) -> bool:
    return any(part.startswith('_') and not part.endswith('__')
               for part in name.split('.'))


def test_benchmarks_use_public_names_only():
    # Neither a private name of the package (a leading underscore) is
    # imported, nor a private attribute read of anything but the
    # benchmarks' own objects (e.g. PyG's dataset._data).
    private = []
    for module, path in MODULES.items():
        if layer_of(module) != 'benchmarks':
            continue
        with open(path) as f:
            tree = ast.parse(f.read(), path)
        for node in ast.walk(tree):
            names: List[str] = []
            if isinstance(node, ast.ImportFrom) and (
                    node.module or '').startswith(PACKAGE):
                names = [node.module] + [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names
                         if a.name.startswith(PACKAGE)]
            elif isinstance(node, ast.Attribute) and not (
                    isinstance(node.value, ast.Name)
                    and node.value.id in ('self', 'cls')):
                names = [node.attr]
            private += [f'{path}:{node.lineno}: {name}' for name in names
                        if _private(name)]
    assert not private, 'private names in benchmarks:\n' + '\n'.join(
        private)


def test_no_import_circle():
    state: Dict[str, int] = {}  # 1: on the current path, 2: done
    path: List[str] = []

    def visit(module: str) -> Optional[List[str]]:
        state[module] = 1
        path.append(module)
        for target in sorted(GRAPH[module]):
            if state.get(target) == 1:
                return path[path.index(target):] + [target]
            if target not in state:
                circle = visit(target)
                if circle:
                    return circle
        path.pop()
        state[module] = 2
        return None

    for module in sorted(GRAPH):
        if module not in state:
            circle = visit(module)
            assert circle is None, 'import circle: ' + ' -> '.join(circle)


#: Imports every module after removing all of the package's modules from
#: sys.modules, so that each one imports on its own (third-party packages
#: stay loaded, which keeps it to one interpreter).
_IMPORT_EACH = r'''
import importlib, json, sys, traceback
failed = {}
for name in json.loads(sys.argv[1]):
    for loaded in [m for m in sys.modules
                   if m == 'metatra_pyg' or m.startswith('metatra_pyg.')]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
    except BaseException:
        failed[name] = traceback.format_exc(limit=-3)
print(json.dumps(failed))
'''


@pytest.mark.slow
def test_every_module_imports_on_its_own():
    env = dict(os.environ, MPLBACKEND='Agg',
               PYTHONPATH=os.pathsep.join(
                   [ROOT] + [p for p in [os.environ.get('PYTHONPATH')] if p]))
    done = subprocess.run(
        [sys.executable, '-c', _IMPORT_EACH,
         json.dumps(sorted(m for m in MODULES if m.startswith(PACKAGE)))],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    failed = json.loads(done.stdout.strip().splitlines()[-1])
    assert not failed, '\n'.join(f'{m}:\n{e}' for m, e in failed.items())


@pytest.mark.parametrize('old, new', [
    ('metatra_pyg.predict.TrainingProtocol',
     'metatra_pyg.engine.checkpoint.TrainingProtocol'),
    ('metatra_pyg.predict.checkpoint_protocol',
     'metatra_pyg.engine.checkpoint.checkpoint_protocol'),
    ('metatra_pyg.checkpoint.atomic_write', 'metatra_pyg.atomic.atomic_write'),
    ('metatra_pyg.meta.tasks.resolve_domain_groups',
     'metatra_pyg.data.domains.resolve_domain_groups'),
])
def test_moved_names_are_still_importable_from_their_old_module(old, new):
    import importlib
    get = [getattr(importlib.import_module(name.rpartition('.')[0]),
                   name.rpartition('.')[2]) for name in (old, new)]
    assert get[0] is get[1]


@pytest.mark.parametrize('old', sorted(MOVED_MODULES))
def test_moved_modules_keep_their_first_name(old):
    # One module object under both names, with the spec of its new one.
    import importlib
    module = importlib.import_module(old)
    assert module is importlib.import_module(MOVED_MODULES[old])
    assert module.__spec__.name == MOVED_MODULES[old]
    assert getattr(importlib.import_module(old.rpartition('.')[0]),
                   old.rpartition('.')[2]) is module
