"""
The layering rules of docs/development.md, checked on the package's imports.

Every module of ``exo_pneumatic`` is parsed with ``ast`` (imports inside functions included, so
an import no test executes is checked too) and each import is resolved to a module of the
package or a third-party top-level name:

* ``model/``, ``plant/``, ``control/`` and ``sim/`` import no rclpy and no ROS interface
  package; ``model/`` imports only the standard library, numpy, scipy and itself;
* a layer imports only the layers below it (:data:`ALLOWED`): ``plant/`` and ``control/``
  import ``model/`` but not each other, ``ros/`` nothing of ``sim/``, ``session/``, ``paper/``
  or ``bag/``, nothing imports upwards;
* no module takes a name starting with ``_`` from another module of the package, neither as
  ``from x import _y`` nor as ``x._y`` on an imported module;
* every module sits in a layer (a module added at the top of the package fails) and is named
  in the layout table of docs/development.md.

The checker itself is tested on planted violations (:func:`test_checker_finds_planted_violations`).
"""

import ast
import importlib
import inspect
import os
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'exo_pneumatic'
DEVELOPMENT_MD = os.path.join(REPO, 'docs', 'development.md')

TOP_MODULES = {'__init__', '__main__', 'cli', 'executables'}
"""The modules at the top of the package (layer ``top``); ``__init__`` is the root."""
ALLOWED = {
    'model': {'model'},
    'plant': {'model', 'plant'},
    'control': {'model', 'control'},
    'sim': {'model', 'plant', 'control', 'sim'},
    'ros': {'model', 'plant', 'control', 'ros'},
    'session': {'model', 'plant', 'control', 'sim', 'ros', 'bag', 'session'},
    'paper': {'model', 'paper'},
    'bag': {'bag', 'ros'},
    'calibration': {'model', 'control', 'ros', 'calibration'},
    'top': {'top'},
}
"""The layers each layer may import (the root package, for ``__version__``, is always allowed)."""
ROS_FREE = ('model', 'plant', 'control', 'sim')
MODEL_THIRD_PARTY = {'numpy', 'scipy'}
ROS_NAMES = {'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'ament_index_python',
             'rosgraph_msgs', 'rosidl_runtime_py'}
ROS_SUFFIXES = ('_msgs', '_srvs', '_interfaces')

KNOWN_PRIVATE_IMPORTS = frozenset()
"""
Private names one module may take from another, (importer, module, name): none.  An entry
added while a name waits for its public spelling must still occur (a stale one fails).
"""


def _packages(modules):
    return {m for m in modules if any(other.startswith(m + '.') for other in modules)}


def is_ros(name):
    """Return True for rclpy and the ROS interface packages (a top-level module name)."""
    return name in ROS_NAMES or name.endswith(ROS_SUFFIXES)


def package_modules(root=os.path.join(REPO, PACKAGE)):
    """Return ``{dotted name: source}`` of every module of the package."""
    modules = {}
    for directory, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__' and not d.startswith('.'))
        for name in sorted(files):
            if not name.endswith('.py'):
                continue
            path = os.path.join(directory, name)
            parts = os.path.relpath(path, os.path.dirname(root))[:-3].split(os.sep)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            with open(path, encoding='utf-8') as stream:
                modules['.'.join(parts)] = stream.read()
    return modules


def layer_of(module, packages):
    """
    Return the layer of a module of the package: its subpackage, or ``top``.

    :param module: a dotted module name.
    :param packages: the dotted names that are packages (have an ``__init__``).
    :returns: the layer name, or None for a module outside every layer.
    """
    parts = module.split('.')
    if len(parts) == 1:
        return 'root'
    if '.'.join(parts[:2]) in packages:
        return parts[1]
    return 'top' if parts[1] in TOP_MODULES else None


class ModuleImports(ast.NodeVisitor):
    """
    The package-internal imports of one module and the private names it takes.

    :param module: the module's dotted name.
    :param is_package: the module is a package's ``__init__``.
    :param known: the dotted names of every module of the package.
    """

    def __init__(self, module, is_package, known):
        self.module = module
        self.package = module if is_package else module.rpartition('.')[0]
        self.known = known
        self.internal = []  # (imported module, line)
        self.third_party = []  # (top-level name, line)
        self.private = []  # (module, name, line)
        self.aliases = {}  # local name -> imported module of the package

    def _resolve(self, node):
        if node.level == 0:
            return node.module
        base = self.package.split('.')
        base = base[:len(base) - node.level + 1]
        return '.'.join(base + ([node.module] if node.module else []))

    def visit_Import(self, node):  # noqa: N802
        for alias in node.names:
            if alias.name.split('.')[0] != PACKAGE:
                self.third_party.append((alias.name.split('.')[0], node.lineno))
                continue
            self.internal.append((alias.name, node.lineno))
            if alias.asname:
                self.aliases[alias.asname] = alias.name
            else:
                self.aliases[PACKAGE] = PACKAGE

    def visit_ImportFrom(self, node):  # noqa: N802
        source = self._resolve(node)
        if source.split('.')[0] != PACKAGE:
            self.third_party.append((source.split('.')[0], node.lineno))
            return
        for alias in node.names:
            target = '{}.{}'.format(source, alias.name)
            if target in self.known:
                self.internal.append((target, node.lineno))
                self.aliases[alias.asname or alias.name] = target
            else:
                self.internal.append((source, node.lineno))
                if _private(alias.name) and source != self.module:
                    self.private.append((source, alias.name, node.lineno))

    def visit_Attribute(self, node):  # noqa: N802
        owner = self._dotted(node.value)
        if owner is not None and owner != self.module and _private(node.attr):
            self.private.append((owner, node.attr, node.lineno))
        self.generic_visit(node)

    def _dotted(self, node):
        """Return the package module an expression names (``x``, ``x.y``), else None."""
        if isinstance(node, ast.Name):
            return self.aliases.get(node.id)
        if isinstance(node, ast.Attribute):
            owner = self._dotted(node.value)
            if owner is not None and '{}.{}'.format(owner, node.attr) in self.known:
                return '{}.{}'.format(owner, node.attr)
        return None


def _private(name):
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def violations(modules, packages=None, known_private=frozenset()):
    """
    Return the broken rules, one text each, for a set of modules.

    :param modules: ``{dotted name: source}`` (see :func:`package_modules`).
    :param packages: the dotted names that are packages (default: those whose source is a
        package's ``__init__``, i.e. that prefix another module).
    :param known_private: (importer, module, name) triples to tolerate.
    :returns: a list of texts, empty when every rule holds.
    """
    known = set(modules)
    if packages is None:
        packages = _packages(known)
    problems = []
    for module, source in sorted(modules.items()):
        layer = layer_of(module, packages)
        if layer is None:
            problems.append('{}: in no layer (move it into one of the subpackages {})'.format(
                module, ', '.join(sorted(set(ALLOWED) - {'top'}))))
            continue
        visitor = ModuleImports(module, module in packages, known)
        visitor.visit(ast.parse(source, module))
        if layer == 'root':
            problems += ['{}:{}: the root package imports {}'.format(module, line, target)
                         for target, line in visitor.internal]
            continue
        for target, line in visitor.internal:
            target_layer = layer_of(target, packages)
            if target_layer != 'root' and target_layer not in ALLOWED[layer]:
                problems.append('{}:{}: {} imports {} ({})'.format(
                    module, line, layer, target_layer, target))
        for name, line in visitor.third_party:
            if layer in ROS_FREE and is_ros(name):
                problems.append('{}:{}: {} imports ROS ({})'.format(module, line, layer, name))
            elif layer == 'model' and name != '__future__' and not (
                    name in sys.stdlib_module_names or name in MODEL_THIRD_PARTY):
                problems.append('{}:{}: model imports {} (only the standard library, '
                                'numpy and scipy)'.format(module, line, name))
        for owner, name, line in visitor.private:
            if (module, owner, name) not in known_private:
                problems.append('{}:{}: takes the private {}.{}'.format(
                    module, line, owner, name))
    return problems


def private_imports(modules):
    """Return every (importer, module, name) private import of ``modules``."""
    known = set(modules)
    packages = _packages(known)
    found = set()
    for module, source in modules.items():
        visitor = ModuleImports(module, module in packages, known)
        visitor.visit(ast.parse(source, module))
        found |= {(module, owner, name) for owner, name, _ in visitor.private}
    return found


def test_the_package_keeps_its_layers():
    problems = violations(package_modules(), known_private=KNOWN_PRIVATE_IMPORTS)
    assert not problems, 'layering rules broken (docs/development.md):\n' + '\n'.join(problems)


def test_known_private_imports_are_not_stale():
    stale = KNOWN_PRIVATE_IMPORTS - private_imports(package_modules())
    assert not stale, 'remove from KNOWN_PRIVATE_IMPORTS: {}'.format(sorted(stale))


def layout_table(text):
    """
    Return the module paths a Markdown table names, row by row.

    A row names ``exo_pneumatic/<dir>/`` (or a file in it) in its first cell and the modules
    of that directory as `` `name.py` `` anywhere in the row.

    :param text: the Markdown page.
    :returns: a set of repository paths such as ``exo_pneumatic/model/geometry.py``.
    """
    named = set()
    for line in text.splitlines():
        cells = line.split('|')
        if len(cells) < 3 or '`{}/'.format(PACKAGE) not in cells[1]:
            continue
        first = cells[1].strip().strip('`').split('`')[0]
        directory = first if first.endswith('/') else os.path.dirname(first) + '/'
        for token in line.split('`'):
            if token.endswith('.py'):
                named.add(token if token.startswith(PACKAGE + '/') else directory + token)
    return named


def test_every_module_is_in_the_layout_table():
    with open(DEVELOPMENT_MD, encoding='utf-8') as stream:
        named = layout_table(stream.read())
    modules = package_modules()
    packages = _packages(modules)
    paths = {'/'.join(m.split('.')) + ('/__init__.py' if m in packages else '.py')
             for m in modules}
    missing = sorted(p for p in paths if not p.endswith('__init__.py') and p not in named)
    assert not missing, 'the layout table of docs/development.md lacks {}'.format(
        ', '.join(missing))
    stale = sorted(named - paths)
    assert not stale, 'the layout table of docs/development.md names {}'.format(
        ', '.join(stale))


@pytest.mark.parametrize('layer', ['model', 'plant', 'control', 'sim', 'ros', 'session',
                                   'paper'])
def test_subpackages_export_their_public_names(layer):
    package = importlib.import_module('{}.{}'.format(PACKAGE, layer))
    assert package.__all__, layer
    for name in package.__all__:
        value = getattr(package, name)
        if inspect.isclass(value) or inspect.isfunction(value):
            assert value.__module__.startswith(package.__name__ + '.'), name


BASE = {
    'exo_pneumatic': '',
    'exo_pneumatic.model': '',
    'exo_pneumatic.model.geometry': 'import math\n',
    'exo_pneumatic.model.chamber': 'from exo_pneumatic.model import geometry\n',
    'exo_pneumatic.plant': '',
    'exo_pneumatic.plant.valves': 'import numpy as np\n',
    'exo_pneumatic.control': '',
    'exo_pneumatic.control.drive_control': 'def f():\n    return 1\n',
    'exo_pneumatic.ros': '',
    'exo_pneumatic.ros.topics': 'JOINT_STATES = 1\n',
    'exo_pneumatic.session': '',
    'exo_pneumatic.session.session': 'from exo_pneumatic.ros import topics\n',
    'exo_pneumatic.bag': '',
    'exo_pneumatic.bag.writer': 'from exo_pneumatic import __version__\n',
    'exo_pneumatic.cli': 'from exo_pneumatic.executables import EXECUTABLES\n',
    'exo_pneumatic.executables': 'EXECUTABLES = {}\n',
}


@pytest.mark.parametrize('module, source, expected', [
    ('exo_pneumatic.model.geometry', 'def f():\n    import rclpy\n', 'model imports ROS'),
    ('exo_pneumatic.plant.valves', 'from sensor_msgs.msg import JointState\n',
     'plant imports ROS'),
    ('exo_pneumatic.control.drive_control', 'import rcl_interfaces.msg\n',
     'control imports ROS'),
    ('exo_pneumatic.model.geometry', 'import yaml\n', 'model imports yaml'),
    ('exo_pneumatic.control.drive_control', 'from exo_pneumatic.plant import valves\n',
     'control imports plant'),
    ('exo_pneumatic.plant.valves', 'from exo_pneumatic.control.drive_control import f\n',
     'plant imports control'),
    ('exo_pneumatic.model.geometry', 'def f():\n    from exo_pneumatic.ros import topics\n',
     'model imports ros'),
    ('exo_pneumatic.ros.topics', 'import exo_pneumatic.session.session\n',
     'ros imports session'),
    ('exo_pneumatic.ros.topics', 'from exo_pneumatic.bag import writer\n', 'ros imports bag'),
    ('exo_pneumatic.model.chamber', 'from exo_pneumatic.model.geometry import _check\n',
     'takes the private exo_pneumatic.model.geometry._check'),
    ('exo_pneumatic.model.chamber', 'from exo_pneumatic.model import geometry as g\n'
     'x = g._check\n', 'takes the private exo_pneumatic.model.geometry._check'),
    ('exo_pneumatic.model.chamber', 'import exo_pneumatic.model.geometry\n'
     'x = exo_pneumatic.model.geometry._check\n',
     'takes the private exo_pneumatic.model.geometry._check'),
    ('exo_pneumatic.stray', 'X = 1\n', 'in no layer'),
])
def test_checker_finds_planted_violations(module, source, expected):
    assert violations(BASE) == []
    planted = dict(BASE, **{module: source})
    problems = violations(planted)
    assert any(expected in problem for problem in problems), problems
