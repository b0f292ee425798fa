"""
The layering rules of docs/development.md, checked on the imports of the package and bench/.

Every module of ``exo_pneumatic`` and every script of ``bench/`` is parsed with ``ast``
(imports inside functions included, so an import no test executes is checked too) and each
import is resolved to a module of the package, of ``bench/``, or a third-party top-level name.
Whether a third-party module is ROS is told by where it comes from (:class:`RosIndex`), never
by its name: a package of the ament index of a prefix on ``AMENT_PREFIX_PATH``, a module that an
installed distribution registering an ament package provides (the PyPI ROS wheels), or a
module installed under an ament prefix other than the interpreter's own (a system ROS).  The
rules:

* ``model/``, ``plant/``, ``control/``, ``sim/`` and ``wire/`` import no ROS, not even inside a
  function, but for ``wire/msgdefs.py``'s ``ament_index_python`` inside a function
  (:data:`ROS_INSIDE_FUNCTIONS`); a third-party module they import must be installed here, so
  that where it comes from can be told; ``model/`` imports only the standard library, numpy,
  scipy and itself;
* a layer imports only the layers the import-direction table of docs/development.md allows
  (:data:`ALLOWED`, checked against that table): nothing imports upwards, nothing of the
  package imports ``bench/``, ``wire/`` nothing above ``model/``;
* the live view (``live/``, optional) is imported only inside a function of
  ``ros/stack_options.py`` (:data:`LIVE_IMPORTERS`; bench/ may import it as it likes);
* every module of ``wire/``, the packages ``exo_pneumatic.ros``, ``exo_pneumatic.runtime`` and
  ``exo_pneumatic.live``, ``runtime/discovery.py`` and ``runtime/rejections.py`` import no ROS
  at module level, nor does anything they import at module level (the whole chain, parent
  packages included); neither does any module of ``bag/`` but ``bag/record_node.py``, which is
  also the only one that imports ``runtime/`` at module level, so the bag tools run without
  rclpy;
* no module imports itself again through others, at module level or inside a function (no
  import cycle);
* ``executables.py`` imports nothing; ``cli.py`` imports nothing of the package but
  ``executables.py`` (the executables through ``importlib``); ``paper/`` imports matplotlib only
  in ``figures.py`` and only inside a function;
* no module takes a name starting with ``_`` from another module (package or bench), neither
  as ``from x import _y`` nor as ``x._y`` on an imported module;
* inside the package a name is imported from its module, never through a subpackage's
  exports (``from exo_pneumatic.model import solve`` outside ``model/__init__.py``);
* every module sits in a layer (a module added at the top of the package fails) and is named
  in the layout table of docs/development.md.

The checker itself is tested on violations planted in a temporary tree
(:func:`test_checker_finds_planted_violations`).
"""

import ast
import collections
from collections.abc import Iterable
from collections.abc import Sequence
import importlib
import importlib.machinery
import importlib.metadata
import inspect
import os
import re
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'exo_pneumatic'
BENCH = 'bench'
DEVELOPMENT_MD = os.path.join(REPO, 'docs', 'development.md')

TOP_MODULES = {'__init__', '__main__', 'cli', 'executables'}
"""The modules at the top of the package (layer ``top``); ``__init__`` is the root."""
ALLOWED = {
    'model': {'model'},
    'plant': {'model', 'plant'},
    'control': {'model', 'control'},
    'sim': {'model', 'plant', 'control', 'sim'},
    'wire': {'model', 'wire'},
    'runtime': {'model', 'wire', 'runtime'},
    'ros': {'model', 'plant', 'control', 'wire', 'runtime', 'live', 'ros'},
    'live': {'model', 'control', 'wire', 'runtime', 'live'},
    'session': {'model', 'plant', 'control', 'sim', 'wire', 'runtime', 'ros', 'bag', 'session'},
    'paper': {'model', 'paper'},
    'bag': {'wire', 'runtime', 'bag'},
    'calibration': {'model', 'control', 'wire', 'runtime', 'ros', 'calibration'},
    'top': {'top'},
    'bench': {'model', 'plant', 'control', 'sim', 'wire', 'runtime', 'ros', 'live', 'session',
              'paper', 'bag', 'calibration', 'top', 'bench'},
}
"""The layers each layer may import (the root package, for ``__version__``, is always allowed)."""
ROS_FREE = ('model', 'plant', 'control', 'sim', 'wire')
ROS_INSIDE_FUNCTIONS = {'exo_pneumatic.wire.msgdefs': {'ament_index_python'}}
"""
The ROS modules a module of a ROS-free layer may import inside a function: the message
definitions are read from the installed interfaces through the ament index, no rclpy.
"""
MODEL_THIRD_PARTY = {'numpy', 'scipy'}
ROS_FREE_AT_MODULE_LEVEL = ('exo_pneumatic.ros', 'exo_pneumatic.runtime', 'exo_pneumatic.live',
                            'exo_pneumatic.runtime.discovery', 'exo_pneumatic.runtime.rejections')
"""
Modules that import without rclpy, and so must everything they import at module level (and
every module of ``wire/``).
"""
ROS_AT_MODULE_LEVEL_IN_BAG = {'exo_pneumatic.bag.record_node'}
"""The one module of ``bag/`` that may pull ROS, or ``runtime/``, in at module level."""
LIVE_IMPORTERS = {'exo_pneumatic.ros.stack_options'}
"""The modules that may import the live view (``live/``), inside a function only."""
CLI_IMPORTS = {'exo_pneumatic.executables'}
LAZY_ONLY = {'paper': ('matplotlib', {'exo_pneumatic.paper.figures'})}
"""Per layer: a third-party module imported only inside functions of the named modules."""

KNOWN_PRIVATE_IMPORTS: frozenset[tuple[str, str, str]] = frozenset()
"""
Private names one module may take from another, (importer, module, name): none.  An entry
added while a name waits for its public spelling must still occur (a stale one fails).
"""

AMENT_PACKAGES_DIR = os.path.join('share', 'ament_index', 'resource_index', 'packages')


class RosIndex:
    """
    Where third-party modules come from, and so which of them are ROS.

    :param path: the import path searched for modules and distributions (default
        ``sys.path``).
    :param ament_prefixes: the ament prefixes (default ``AMENT_PREFIX_PATH``).
    :param own_prefixes: the interpreter's own prefixes, where a module is not ROS for being
        there (default ``sys.prefix`` and ``sys.base_prefix``; a venv made by ``exo.sh`` is
        also an ament prefix, holding numpy beside the ROS wheels).
    """

    def __init__(self, path: Sequence[str] | None = None,
                 ament_prefixes: Sequence[str] | None = None,
                 own_prefixes: Sequence[str] | None = None) -> None:
        self.path = list(sys.path if path is None else path)
        if ament_prefixes is None:
            ament_prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
        self.ament_prefixes = [os.path.realpath(p) for p in ament_prefixes if p]
        if own_prefixes is None:
            own_prefixes = [sys.prefix, sys.base_prefix]
        self.own_prefixes = {os.path.realpath(p) for p in own_prefixes}
        self.ament_packages: dict[str, str] = {}
        for prefix in self.ament_prefixes:
            directory = os.path.join(prefix, AMENT_PACKAGES_DIR)
            if os.path.isdir(directory):
                for name in os.listdir(directory):
                    self.ament_packages.setdefault(name, prefix)
        self._ros_distributions: dict[str, list[str]] | None = None

    def ros_distributions(self) -> dict[str, list[str]]:
        """
        Return ``{top-level module: [distribution]}`` of the ament-registering distributions.

        Such a distribution's files include the ament index marker of a package
        (``share/ament_index/resource_index/packages/<name>``), as the PyPI ROS wheels' do.
        """
        if self._ros_distributions is None:
            found: dict[str, list[str]] = {}
            marker = AMENT_PACKAGES_DIR.replace(os.sep, '/') + '/'
            for dist in importlib.metadata.distributions(path=self.path):
                files = dist.files or []
                if not any(marker in str(f).replace('\\', '/') for f in files):
                    continue
                for module in _top_level_modules(dist, files):
                    found.setdefault(module, []).append(dist.metadata['Name'])
            self._ros_distributions = found
        return self._ros_distributions

    def location(self, name: str) -> str | None:
        """Return where the top-level module ``name`` is installed, or None if it is not."""
        spec = importlib.machinery.PathFinder.find_spec(name, self.path)
        if spec is None:
            return None
        if spec.origin not in (None, 'namespace'):
            return str(spec.origin)
        locations = list(spec.submodule_search_locations or [])
        return locations[0] if locations else name

    def installed(self, name: str) -> bool:
        """Return True if the top-level module ``name`` can be imported here."""
        return name in sys.builtin_module_names or self.location(name) is not None

    def ros_origin(self, name: str) -> str | None:
        """
        Return why the top-level module ``name`` is ROS, or None if it is not (or unknown).

        :param name: a top-level module name, e.g. ``rclpy``.
        :returns: a text naming the ament package, distribution or prefix it comes from.
        """
        if name in self.ament_packages:
            return 'the ament package {} of {}'.format(name, self.ament_packages[name])
        dists = self.ros_distributions().get(name)
        if dists:
            return 'installed by {}, which registers an ament package'.format(
                ', '.join(sorted(dists)))
        location = self.location(name)
        if location is not None:
            real = os.path.realpath(location)
            for prefix in self.ament_prefixes:
                if prefix not in self.own_prefixes and real.startswith(prefix + os.sep):
                    return 'installed under the ament prefix {}'.format(prefix)
        return None


def _top_level_modules(dist: importlib.metadata.Distribution,
                       files: Iterable[importlib.metadata.PackagePath]) -> set[str]:
    """Return the top-level modules a distribution installs (``top_level.txt``, or its files)."""
    declared = dist.read_text('top_level.txt')
    if declared:
        return set(declared.split())
    modules = set()
    for f in files:
        parts = f.parts
        if not parts or parts[0] == '..' or parts[0].endswith(('.dist-info', '.egg-info')):
            continue
        if len(parts) == 1 and f.suffix == '.py':
            modules.add(f.stem)
        elif len(parts) > 1 and f.suffix == '.py':
            modules.add(parts[0])
    return modules


def _packages(modules: Iterable[str]) -> set[str]:
    modules = set(modules)
    return {m for m in modules if any(other.startswith(m + '.') for other in modules)}


def read_modules(root: str, prefix: str) -> dict[str, str]:
    """
    Return ``{dotted name: source}`` of every ``.py`` file under ``root``.

    :param root: a directory.
    :param prefix: the dotted name of ``root`` (``exo_pneumatic``, ``bench``).
    """
    modules = {}
    for directory, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__' and not d.startswith('.'))
        for name in sorted(files):
            if not name.endswith('.py'):
                continue
            path = os.path.join(directory, name)
            parts = [prefix] + os.path.relpath(path, root)[:-3].split(os.sep)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            with open(path, encoding='utf-8') as stream:
                modules['.'.join(parts)] = stream.read()
    return modules


def package_modules(root: str = os.path.join(REPO, PACKAGE)) -> dict[str, str]:
    """Return ``{dotted name: source}`` of every module of the package."""
    return read_modules(root, PACKAGE)


def bench_modules(root: str = os.path.join(REPO, BENCH)) -> dict[str, str]:
    """Return ``{bench.<script>: source}`` of every script of ``bench/`` (not a package)."""
    return {name: source for name, source in read_modules(root, BENCH).items()
            if name != BENCH}


def layer_of(module: str, packages: set[str]) -> str | None:
    """
    Return the layer of a module: its subpackage, ``top``, ``root`` or ``bench``.

    :param module: a dotted module name.
    :param packages: the dotted names that are packages (have an ``__init__``).
    :returns: the layer name, or None for a module outside every layer.
    """
    parts = module.split('.')
    if parts[0] == BENCH:
        return BENCH
    if len(parts) == 1:
        return 'root'
    if '.'.join(parts[:2]) in packages:
        return parts[1]
    return 'top' if parts[1] in TOP_MODULES else None


class ModuleImports(ast.NodeVisitor):
    """
    The imports of one module: of the package (or bench/), third-party, and private names.

    :param module: the module's dotted name.
    :param is_package: the module is a package's ``__init__``.
    :param known: the dotted names of every module checked.
    """

    def __init__(self, module: str, is_package: bool, known: set[str]) -> None:
        self.module = module
        self.package = module if is_package else module.rpartition('.')[0]
        self.known = known
        # bench/ scripts import each other by their bare names (bench/ is on sys.path)
        self.siblings = ({m.split('.', 1)[1] for m in known if m.startswith(BENCH + '.')}
                         if module.startswith(BENCH + '.') else set())
        self.internal: list[tuple[str, int, bool]] = []  # (imported module, line, top level)
        self.third_party: list[tuple[str, int, bool]] = []  # (top-level name, line, top level)
        self.private: list[tuple[str, str, int]] = []  # (module, name, line)
        self.through_exports: list[tuple[str, str, int]] = []  # (package, name, line)
        self.aliases: dict[str, str] = {}  # local name -> imported module
        self.imported: set[str] = set()  # every local name an import binds
        # private attributes taken of an object (x._name, x not self, cls or a module), and
        # the private names this module defines itself: its own classes may share them
        self.object_private: list[tuple[str, str, int]] = []  # (expression, name, line)
        self.defined: set[str] = set()
        self.type_only: set[int] = set()  # lines of the imports under `if TYPE_CHECKING:`
        self._depth = 0
        self._type_checking = False

    def _canonical(self, name: str) -> str:
        return '{}.{}'.format(BENCH, name) if name.split('.')[0] in self.siblings else name

    def _ours(self, name: str) -> bool:
        return name.split('.')[0] in (PACKAGE, BENCH)

    def _resolve(self, node: ast.ImportFrom) -> str:
        if node.level == 0:
            return self._canonical(node.module or '')
        base = self.package.split('.')
        base = base[:len(base) - node.level + 1]
        return '.'.join(base + ([node.module] if node.module else []))

    def _scope(self, node: ast.AST) -> None:
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    def visit_FunctionDef(  # noqa: N802
            self, node: ast.FunctionDef | ast.AsyncFunctionDef) -> None:
        self.defined.add(node.name)
        self._scope(node)

    visit_AsyncFunctionDef = visit_FunctionDef  # noqa: N815

    def visit_ClassDef(self, node: ast.ClassDef) -> None:  # noqa: N802
        self.defined.add(node.name)
        for child in node.body:
            targets = (child.targets if isinstance(child, ast.Assign) else
                       [child.target] if isinstance(child, ast.AnnAssign) else [])
            self.defined.update(t.id for t in targets if isinstance(t, ast.Name))
        self.generic_visit(node)

    def visit_If(self, node: ast.If) -> None:  # noqa: N802
        # `if TYPE_CHECKING:` imports are for the type checker only: never run, like a lazy one
        test = node.test
        if (isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING') or (
                isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING'):
            self._depth += 1
            self._type_checking = True
            for child in node.body:
                self.visit(child)
            self._type_checking = False
            self._depth -= 1
            for child in node.orelse:
                self.visit(child)
        else:
            self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:  # noqa: N802
        top = self._depth == 0
        if self._type_checking:
            self.type_only.add(node.lineno)
        for alias in node.names:
            self.imported.add(alias.asname or alias.name.split('.')[0])
            name = self._canonical(alias.name)
            if not self._ours(name):
                self.third_party.append((name.split('.')[0], node.lineno, top))
                continue
            self.internal.append((name, node.lineno, top))
            if alias.asname:
                self.aliases[alias.asname] = name
            else:
                first = alias.name.split('.')[0]
                self.aliases[first] = self._canonical(first)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:  # noqa: N802
        top = self._depth == 0
        if self._type_checking:
            self.type_only.add(node.lineno)
        source = self._resolve(node)
        self.imported.update(alias.asname or alias.name for alias in node.names)
        if not self._ours(source):
            self.third_party.append((source.split('.')[0], node.lineno, top))
            return
        for alias in node.names:
            target = '{}.{}'.format(source, alias.name)
            if target in self.known:
                self.internal.append((target, node.lineno, top))
                self.aliases[alias.asname or alias.name] = target
                continue
            self.internal.append((source, node.lineno, top))
            if _private(alias.name) and source != self.module:
                self.private.append((source, alias.name, node.lineno))
            elif (source.count('.') == 1 and source.startswith(PACKAGE + '.')
                  and source != self.module and alias.name != '*'):
                self.through_exports.append((source, alias.name, node.lineno))

    def visit_Attribute(self, node: ast.Attribute) -> None:  # noqa: N802
        owner = self._dotted(node.value)
        if isinstance(node.ctx, ast.Store):
            self.defined.add(node.attr)
        if owner is not None and owner != self.module and _private(node.attr):
            self.private.append((owner, node.attr, node.lineno))
        elif (owner is None and _private(node.attr) and node.attr not in NAMEDTUPLE_API
              and not (isinstance(node.value, ast.Name)
                       and node.value.id in {'self', 'cls'} | self.imported)):
            self.object_private.append((ast.unparse(node.value), node.attr, node.lineno))
        self.generic_visit(node)

    def foreign_private(self) -> list[tuple[str, str, int]]:
        """Return the private attributes taken of objects that this module does not define."""
        return [entry for entry in self.object_private if entry[1] not in self.defined]

    def _dotted(self, node: ast.expr) -> str | None:
        """Return the module an expression names (``x``, ``x.y``), else None."""
        if isinstance(node, ast.Name):
            return self.aliases.get(node.id)
        if isinstance(node, ast.Attribute):
            owner = self._dotted(node.value)
            if owner is not None and '{}.{}'.format(owner, node.attr) in self.known:
                return '{}.{}'.format(owner, node.attr)
        return None


NAMEDTUPLE_API = frozenset({'_replace', '_asdict', '_fields', '_make', '_field_defaults'})
"""The public methods of a named tuple, spelled with an underscore."""


def _private(name: str) -> bool:
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def _parents(module: str) -> list[str]:
    parts = module.split('.')
    return ['.'.join(parts[:k]) for k in range(1, len(parts))]


def module_level_ros(module: str, visitors: dict[str, ModuleImports],
                     index: RosIndex) -> list[str]:
    """
    Return the chains by which importing ``module`` imports ROS, one text each.

    Follows every import made at module level (and the parent packages Python imports first)
    through the package; a third-party module is ROS if :meth:`RosIndex.ros_origin` says so.

    :param module: a dotted module name of the package.
    :param visitors: the parsed imports of every module.
    :param index: where third-party modules come from.
    """
    found = []
    seen = set()
    todo = collections.deque([(module, (module,))])
    while todo:
        current, chain = todo.popleft()
        if current in seen or current not in visitors:
            continue
        seen.add(current)
        visitor = visitors[current]
        for name, line, top in visitor.third_party:
            origin = index.ros_origin(name) if top else None
            if origin:
                found.append('{}:{}: imports {} ({})'.format(
                    ' -> '.join(chain), line, name, origin))
        for target, _, top in visitor.internal:
            if top:
                for step in _parents(target) + [target]:
                    todo.append((step, chain + (step,)))
        for parent in _parents(current):
            todo.append((parent, chain + (parent,)))
    return found


def violations(modules: dict[str, str], packages: set[str] | None = None,
               known_private: frozenset[tuple[str, str, str]] = frozenset(),
               index: RosIndex | None = None) -> list[str]:
    """
    Return the broken rules, one text each, for a set of modules.

    :param modules: ``{dotted name: source}`` (see :func:`package_modules`,
        :func:`bench_modules`).
    :param packages: the dotted names that are packages (default: those that prefix another
        module).
    :param known_private: (importer, module, name) triples to tolerate.
    :param index: where third-party modules come from (default: this interpreter's).
    :returns: a list of texts, empty when every rule holds.
    """
    if index is None:
        index = RosIndex()
    known = set(modules)
    if packages is None:
        packages = _packages(m for m in known if not m.startswith(BENCH + '.'))
    problems = []
    visitors = {}
    for module, source in sorted(modules.items()):
        visitor = ModuleImports(module, module in packages, known)
        visitor.visit(ast.parse(source, module))
        visitors[module] = visitor
    for module, visitor in sorted(visitors.items()):
        layer = layer_of(module, packages)
        if layer is None:
            problems.append('{}: in no layer (move it into one of the subpackages {})'.format(
                module, ', '.join(sorted(set(ALLOWED) - {'top', BENCH}))))
            continue
        if layer == 'root':
            problems += ['{}:{}: the root package imports {}'.format(module, line, target)
                         for target, line, _ in visitor.internal]
            continue
        for target, line, top in visitor.internal:
            target_layer = layer_of(target, packages)
            if target_layer != 'root' and target_layer not in ALLOWED[layer]:
                problems.append('{}:{}: {} imports {} ({})'.format(
                    module, line, layer, target_layer, target))
            if target_layer == 'live' and layer not in ('live', BENCH):
                if module not in LIVE_IMPORTERS:
                    problems.append('{}:{}: imports the live view ({}) outside {} (it is '
                                    'optional)'.format(module, line, target,
                                                       ', '.join(sorted(LIVE_IMPORTERS))))
                elif top:
                    problems.append('{}:{}: imports the live view ({}) at module level (only '
                                    'inside a function)'.format(module, line, target))
            if (layer == 'bag' and target_layer == 'runtime' and top
                    and module not in ROS_AT_MODULE_LEVEL_IN_BAG):
                problems.append('{}:{}: imports {} at module level (only {} does, so the bag '
                                'tools run without rclpy)'.format(
                                    module, line, target,
                                    ', '.join(sorted(ROS_AT_MODULE_LEVEL_IN_BAG))))
        for name, line, top in visitor.third_party:
            if name in sys.stdlib_module_names or name == '__future__':
                continue
            if layer in ROS_FREE and not (
                    not top and name in ROS_INSIDE_FUNCTIONS.get(module, ())):
                origin = index.ros_origin(name)
                if origin:
                    problems.append('{}:{}: {} imports ROS ({}: {})'.format(
                        module, line, layer, name, origin))
                elif not index.installed(name):
                    problems.append(
                        '{}:{}: {} imports {}, which is not installed here, so whether it '
                        'is ROS cannot be told'.format(module, line, layer, name))
            if layer == 'model' and name not in MODEL_THIRD_PARTY:
                problems.append('{}:{}: model imports {} (only the standard library, '
                                'numpy and scipy)'.format(module, line, name))
            if layer in LAZY_ONLY and name == LAZY_ONLY[layer][0]:
                if module not in LAZY_ONLY[layer][1]:
                    problems.append('{}:{}: {} imports {} outside {}'.format(
                        module, line, layer, name, ', '.join(sorted(LAZY_ONLY[layer][1]))))
                elif top:
                    problems.append('{}:{}: imports {} at module level (only inside a '
                                    'function)'.format(module, line, name))
        for owner, name, line in visitor.private:
            if (module, owner, name) not in known_private:
                problems.append('{}:{}: takes the private {}.{}'.format(
                    module, line, owner, name))
        for expression, name, line in visitor.foreign_private():
            problems.append('{}:{}: takes the private attribute {} of {}, which the module '
                            'does not define'.format(module, line, name, expression))
        for owner, name, line in visitor.through_exports:
            if owner not in packages or not module.startswith(PACKAGE + '.'):
                continue  # bench/ is a user of the subpackages' exports, like any script
            problems.append('{}:{}: imports {} through the exports of {} (import it '
                            'from its module)'.format(module, line, name, owner))
        if module == PACKAGE + '.cli':
            problems += ['{}:{}: imports {} (cli.py reaches the executables through '
                         'importlib)'.format(module, line, target)
                         for target, line, _ in visitor.internal
                         if target not in CLI_IMPORTS and layer_of(target, packages) != 'root']
        if module == PACKAGE + '.executables':
            problems += ['{}:{}: imports {} (setup.py reads executables.py before the package '
                         'is installed)'.format(module, line, name)
                         for name, line, _ in visitor.third_party + visitor.internal]
    checked = [m for m in ROS_FREE_AT_MODULE_LEVEL if m in visitors]
    checked += [m for m in visitors if layer_of(m, packages) == 'wire']
    checked += [m for m in visitors if layer_of(m, packages) == 'bag'
                and m not in ROS_AT_MODULE_LEVEL_IN_BAG]
    for module in checked:
        problems += ['{}: ROS at module level: {}'.format(module, chain)
                     for chain in module_level_ros(module, visitors, index)]
    problems += import_cycles(visitors)
    return problems


def import_cycles(visitors: dict[str, ModuleImports]) -> list[str]:
    """
    Return the import cycles among the modules, one text each (``a -> b -> a``).

    Every import that runs counts, at module level or inside a function: a cycle that only a
    lazy import closes still ties the two modules together.  An import under ``if
    TYPE_CHECKING:`` never runs (a helper of a node naming the node's class in an annotation
    is no cycle; the layer rules still count it).  The parent packages Python imports first
    do not count (a package's ``__init__`` importing its modules is no cycle).

    :param visitors: the parsed imports of every module.
    """
    edges = {module: sorted({target for target, line, _ in visitor.internal
                             if target in visitors and target != module
                             and line not in visitor.type_only})
             for module, visitor in visitors.items()}
    found = []
    done: set[str] = set()
    for start in sorted(edges):
        if start in done:
            continue
        # the shortest way back to start, breadth first
        previous: dict[str, str] = {}
        todo = collections.deque([start])
        while todo:
            current = todo.popleft()
            if start in edges[current]:
                chain = [start]
                while current != start:
                    chain.append(current)
                    current = previous[current]
                chain = [start] + chain[:0:-1] + [start]
                found.append('import cycle: {}'.format(' -> '.join(chain)))
                done.update(chain)
                break
            for target in edges[current]:
                if target not in previous and target != start:
                    previous[target] = current
                    todo.append(target)
    return found


def private_imports(modules: dict[str, str]) -> set[tuple[str, str, str]]:
    """Return every (importer, module, name) private import of ``modules``."""
    known = set(modules)
    packages = _packages(m for m in known if not m.startswith(BENCH + '.'))
    found = set()
    for module, source in modules.items():
        visitor = ModuleImports(module, module in packages, known)
        visitor.visit(ast.parse(source, module))
        found |= {(module, owner, name) for owner, name, _ in visitor.private}
    return found


def checked_modules() -> dict[str, str]:
    """Return the package's modules and bench/'s scripts."""
    return dict(package_modules(), **bench_modules())


def test_the_package_and_bench_keep_their_layers():
    problems = violations(checked_modules(), known_private=KNOWN_PRIVATE_IMPORTS)
    assert not problems, 'layering rules broken (docs/development.md):\n' + '\n'.join(problems)


def test_known_private_imports_are_not_stale():
    stale = KNOWN_PRIVATE_IMPORTS - private_imports(checked_modules())
    assert not stale, 'remove from KNOWN_PRIVATE_IMPORTS: {}'.format(sorted(stale))


def test_the_index_tells_ros_by_where_it_comes_from():
    # rclpy is ROS here whichever way it is installed (PyPI wheels or a system ROS), numpy
    # and PyYAML are not, though the venv of exo.sh is itself an ament prefix.
    pytest.importorskip('rclpy')
    index = RosIndex()
    assert index.ros_origin('rclpy')
    assert index.ros_origin('std_msgs')
    for name in ('numpy', 'scipy', 'yaml', 'pytest'):
        assert index.installed(name), name
        assert index.ros_origin(name) is None, (name, index.ros_origin(name))


def layout_table(text: str) -> set[str]:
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


def direction_table(text: str) -> dict[str, set[str]]:
    """
    Return the import-direction table of docs/development.md as ``{layer: layers}``.

    The table follows the heading ``## Layering rules``; a row's first cell names the layer
    (`` `model/` ``, ``top``, `` `bench/` ``), its second the layers it may import besides
    itself, as `` `x/` `` or ``top``, or "every layer".

    :param text: the Markdown page.
    """
    section = text.split('## Layering rules', 1)[1].split('\n## ', 1)[0]
    table: dict[str, set[str]] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.split('|')]
        if len(cells) < 4 or not cells[1] or set(cells[1]) <= set('-: '):
            continue
        layer = re.match(r'`?(\w+)', cells[1])
        if layer is None or layer.group(1) == 'layer':
            continue
        name = layer.group(1)
        if 'every layer' in cells[2]:
            allowed = set(ALLOWED) | {name}
        else:
            allowed = set(re.findall(r'`(\w+)/`', cells[2])) | {name}
            if re.search(r'(^|[^`\w])top\b', cells[2]):
                allowed.add('top')
        table[name] = allowed
    return table


def test_allowed_is_the_table_of_development_md():
    with open(DEVELOPMENT_MD, encoding='utf-8') as stream:
        table = direction_table(stream.read())
    assert table == ALLOWED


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


@pytest.mark.parametrize('layer', ['model', 'plant', 'control', 'sim', 'runtime', 'ros',
                                   'session', 'paper'])
def test_subpackages_export_their_public_names(layer):
    package = importlib.import_module('{}.{}'.format(PACKAGE, layer))
    assert package.__all__, layer
    for name in package.__all__:
        value = getattr(package, name)
        if inspect.isclass(value) or inspect.isfunction(value):
            assert value.__module__.startswith(package.__name__ + '.'), name


BASE = {
    'exo_pneumatic/__init__.py': '__version__ = "0"\n',
    'exo_pneumatic/model/__init__.py': 'from exo_pneumatic.model.geometry import f\n',
    'exo_pneumatic/model/geometry.py': 'import math\n\n\ndef f():\n    return math.pi\n',
    'exo_pneumatic/model/chamber.py': 'from exo_pneumatic.model import geometry\n',
    'exo_pneumatic/plant/__init__.py': '',
    'exo_pneumatic/plant/valves.py': 'import numpy as np\n',
    'exo_pneumatic/control/__init__.py': '',
    'exo_pneumatic/control/drive_control.py': 'import plainlib\n\n\ndef f():\n    return 1\n',
    'exo_pneumatic/wire/__init__.py': '',
    'exo_pneumatic/wire/topics.py': 'JOINT_STATES = 1\n',
    'exo_pneumatic/wire/cdr.py': 'import struct\n\nfrom exo_pneumatic.model import geometry\n',
    'exo_pneumatic/wire/msgdefs.py': 'def find():\n    import ament_index_python\n',
    'exo_pneumatic/runtime/__init__.py': 'import importlib\n',
    'exo_pneumatic/runtime/spinning.py': 'from exo_pneumatic.runtime import node_help\n'
                                         'from exo_pneumatic.runtime import discovery\n'
                                         'import rosthing\n',
    'exo_pneumatic/runtime/node_help.py': 'from exo_pneumatic.runtime import discovery\n',
    'exo_pneumatic/runtime/discovery.py': 'import os\n',
    'exo_pneumatic/runtime/raw_topics.py': 'from exo_pneumatic.wire import cdr\n'
                                          'import rosthing\n',
    'exo_pneumatic/ros/__init__.py': 'import importlib\n',
    'exo_pneumatic/ros/node.py': 'import rosthing\nfrom exo_pneumatic.runtime import spinning\n',
    'exo_pneumatic/ros/stack_options.py': 'def start():\n'
                                          '    from exo_pneumatic.live import view\n',
    'exo_pneumatic/live/__init__.py': '',
    'exo_pneumatic/live/view.py': 'import foxglove\nfrom exo_pneumatic.runtime import spinning\n',
    'exo_pneumatic/session/__init__.py': '',
    'exo_pneumatic/session/session.py': 'from exo_pneumatic.wire import topics\n',
    'exo_pneumatic/paper/__init__.py': '',
    'exo_pneumatic/paper/figures.py': 'def draw():\n    import matplotlib\n',
    'exo_pneumatic/bag/__init__.py': '',
    'exo_pneumatic/bag/writer.py': 'from exo_pneumatic import __version__\n'
                                   'from exo_pneumatic.wire import msgdefs\n',
    'exo_pneumatic/bag/record_node.py': 'import rosthing\n\n'
                                        'from exo_pneumatic.runtime import spinning\n',
    'exo_pneumatic/cli.py': 'import importlib\n'
                            'from exo_pneumatic.executables import EXECUTABLES\n',
    'exo_pneumatic/executables.py': 'EXECUTABLES = {}\n',
    'bench/run.py': 'from exo_pneumatic.ros import node\n\n\ndef fmt(x):\n    return x\n',
    'bench/results_table.py': 'import run\n\nx = run.fmt(1)\n',
}
"""A package that keeps every rule, as files (path: source)."""


def _write(root, files):
    for path, source in files.items():
        full = os.path.join(str(root), path)
        os.makedirs(os.path.dirname(full), exist_ok=True)
        with open(full, 'w', encoding='utf-8') as stream:
            stream.write(source)


@pytest.fixture(scope='module')
def planted_index(tmp_path_factory):
    """
    Return a :class:`RosIndex` over a temporary install: an ament prefix, a site directory.

    ``tf2_ros`` is a package of the prefix's ament index (not importable); ``message_filters``
    is installed under the prefix's ``lib/``; ``rosthing`` and ``launch_ros`` are installed by
    distributions that register an ament package (like the PyPI ROS wheels), one declaring
    its top-level module, one not; ``plainlib`` by a distribution that does not.
    ``rosbag2_py`` is nowhere.  The interpreter's path follows (numpy, rclpy), but not its
    ament prefixes.
    """
    tmp_path = tmp_path_factory.mktemp('install')
    prefix = tmp_path / 'ament'
    site = tmp_path / 'site'
    prefix_site = prefix / 'lib' / 'python3' / 'site-packages'
    marker = '../../../share/ament_index/resource_index/packages/{},,\n'
    _write(tmp_path, {
        'ament/share/ament_index/resource_index/packages/tf2_ros': '',
        'ament/lib/python3/site-packages/message_filters/__init__.py': '',
        'site/rosthing/__init__.py': '',
        'site/ros_rosthing-1.0.dist-info/METADATA': 'Name: ros-rosthing\nVersion: 1.0\n',
        'site/ros_rosthing-1.0.dist-info/top_level.txt': 'rosthing\n',
        'site/ros_rosthing-1.0.dist-info/RECORD': 'rosthing/__init__.py,,\n'
                                                  + marker.format('rosthing'),
        'site/launch_ros/__init__.py': '',
        'site/ros_launch_ros-1.0.dist-info/METADATA': 'Name: ros-launch-ros\nVersion: 1.0\n',
        'site/ros_launch_ros-1.0.dist-info/RECORD': 'launch_ros/__init__.py,,\n'
                                                    + marker.format('launch_ros'),
        'site/plainlib/__init__.py': '',
        'site/plainlib-1.0.dist-info/METADATA': 'Name: plainlib\nVersion: 1.0\n',
        'site/plainlib-1.0.dist-info/RECORD': 'plainlib/__init__.py,,\n',
    })
    return RosIndex(path=[str(site), str(prefix_site)] + sys.path, ament_prefixes=[str(prefix)],
                    own_prefixes=[str(tmp_path / 'own')])


def _planted(tmp_path, changes):
    files = dict(BASE)
    for path, source in changes.items():
        if source is None:
            del files[path]
        else:
            files[path] = source
    root = tmp_path / 'tree'
    _write(root, files)
    return dict(package_modules(str(root / PACKAGE)), **bench_modules(str(root / BENCH)))


def test_planted_index_tells_each_origin(planted_index):
    assert 'ament package tf2_ros' in planted_index.ros_origin('tf2_ros')
    assert 'ament prefix' in planted_index.ros_origin('message_filters')
    assert 'ros-rosthing' in planted_index.ros_origin('rosthing')
    assert 'ros-launch-ros' in planted_index.ros_origin('launch_ros')
    assert planted_index.ros_origin('plainlib') is None
    assert planted_index.installed('plainlib')
    assert planted_index.ros_origin('rosbag2_py') is None
    assert not planted_index.installed('rosbag2_py')


def test_the_planted_base_keeps_every_rule(tmp_path, planted_index):
    assert violations(_planted(tmp_path, {}), index=planted_index) == []


DRIVE = 'exo_pneumatic/control/drive_control.py'
GEOMETRY = 'exo_pneumatic/model/geometry.py'
VALVES = 'exo_pneumatic/plant/valves.py'
TOPICS = 'exo_pneumatic/wire/topics.py'
CDR = 'exo_pneumatic/wire/cdr.py'
MSGDEFS = 'exo_pneumatic/wire/msgdefs.py'
NODE = 'exo_pneumatic/ros/node.py'
SPINNING = 'exo_pneumatic/runtime/spinning.py'


@pytest.mark.parametrize('changes, expected', [
    ({GEOMETRY: 'def f():\n    import rosthing\n'}, 'model imports ROS (rosthing'),
    ({VALVES: 'from tf2_ros import Buffer\n'}, 'plant imports ROS (tf2_ros: the ament package'),
    ({DRIVE: 'import launch_ros.actions\n'}, 'control imports ROS (launch_ros: installed by'),
    ({DRIVE: 'import message_filters\n'}, 'control imports ROS (message_filters: installed '
                                          'under the ament prefix'),
    ({DRIVE: 'import rosbag2_py\n'}, 'control imports rosbag2_py, which is not installed'),
    ({'exo_pneumatic/sim/__init__.py': '', 'exo_pneumatic/sim/loop.py': 'import rosthing\n'},
     'sim imports ROS (rosthing'),
    ({GEOMETRY: 'import plainlib\n'}, 'model imports plainlib'),
    ({DRIVE: 'from exo_pneumatic.plant import valves\n'}, 'control imports plant'),
    ({VALVES: 'from exo_pneumatic.control.drive_control import f\n'}, 'plant imports control'),
    ({GEOMETRY: 'def f():\n    from exo_pneumatic.wire import topics\n'}, 'model imports wire'),
    ({NODE: 'import exo_pneumatic.session.session\n'}, 'ros imports session'),
    ({NODE: 'from exo_pneumatic.bag import writer\n'}, 'ros imports bag'),
    ({'exo_pneumatic/paper/figures.py': 'from exo_pneumatic.wire import topics\n'},
     'paper imports wire'),
    ({'exo_pneumatic/bag/writer.py': 'from exo_pneumatic.session import session\n'},
     'bag imports session'),
    ({'exo_pneumatic/bag/writer.py': 'def f():\n    from exo_pneumatic.ros import node\n'},
     'bag imports ros'),
    # the wire format: no rclpy, not even lazily, nothing above model/
    ({CDR: 'def f():\n    import rosthing\n'}, 'wire imports ROS (rosthing'),
    ({MSGDEFS: 'import ament_index_python\n'}, 'wire imports'),
    ({TOPICS: 'def f():\n    import tf2_ros\n'}, 'wire imports ROS (tf2_ros'),
    ({TOPICS: 'from exo_pneumatic.control.drive_control import f\n'}, 'wire imports control'),
    ({CDR: 'def f():\n    from exo_pneumatic.runtime import spinning\n'}, 'wire imports runtime'),
    ({CDR: 'from exo_pneumatic.ros import node\n'}, 'wire imports ros'),
    # the runtime knows no node; the live view is optional
    ({SPINNING: 'from exo_pneumatic.ros import node\n'}, 'runtime imports ros'),
    ({'exo_pneumatic/live/view.py': 'from exo_pneumatic.ros import node\n'}, 'live imports ros'),
    ({'exo_pneumatic/session/session.py': 'def f():\n    from exo_pneumatic.live import view\n'},
     'session imports live'),
    ({NODE: 'def f():\n    from exo_pneumatic.live import view\n'},
     'exo_pneumatic.ros.node:2: imports the live view (exo_pneumatic.live.view) outside '
     'exo_pneumatic.ros.stack_options'),
    ({'exo_pneumatic/ros/stack_options.py': 'from exo_pneumatic.live import view\n'},
     'imports the live view (exo_pneumatic.live.view) at module level'),
    # only the recorder node of bag/ takes the runtime (and so rclpy) at module level
    ({'exo_pneumatic/bag/reader.py': 'from exo_pneumatic.runtime import discovery\n'},
     'exo_pneumatic.bag.reader:1: imports exo_pneumatic.runtime.discovery at module level'),
    # import cycles, a lazy import closing one included
    ({'exo_pneumatic/runtime/node_help.py': 'def f():\n'
                                            '    from exo_pneumatic.runtime import spinning\n'},
     'import cycle: exo_pneumatic.runtime.node_help -> exo_pneumatic.runtime.spinning -> '
     'exo_pneumatic.runtime.node_help'),
    ({'exo_pneumatic/wire/topics.py': 'from exo_pneumatic.wire import cdr\n',
      CDR: 'from exo_pneumatic.wire import msgdefs\n',
      MSGDEFS: 'def f():\n    from exo_pneumatic.wire import topics\n'},
     'import cycle: exo_pneumatic.wire.cdr -> exo_pneumatic.wire.msgdefs -> '
     'exo_pneumatic.wire.topics -> exo_pneumatic.wire.cdr'),
    ({DRIVE: 'import bench.run\n'}, 'control imports bench'),
    ({'exo_pneumatic/model/chamber.py': 'from exo_pneumatic.model.geometry import _check\n'},
     'takes the private exo_pneumatic.model.geometry._check'),
    ({'exo_pneumatic/model/chamber.py': 'from exo_pneumatic.model import geometry as g\n'
                                        'x = g._check\n'},
     'takes the private exo_pneumatic.model.geometry._check'),
    ({'exo_pneumatic/model/chamber.py': 'import exo_pneumatic.model.geometry\n'
                                        'x = exo_pneumatic.model.geometry._check\n'},
     'takes the private exo_pneumatic.model.geometry._check'),
    ({'bench/results_table.py': 'import run\n\nx = run._fmt(1)\n'},
     'bench.results_table:3: takes the private bench.run._fmt'),
    ({'bench/results_table.py': 'from run import _fmt\n'}, 'takes the private bench.run._fmt'),
    ({'bench/run.py': 'from exo_pneumatic.model import geometry\nx = geometry._f\n'},
     'bench.run:2: takes the private exo_pneumatic.model.geometry._f'),
    ({'bench/soak.py': 'def count(drive):\n    return drive._pub_valves\n'},
     'bench.soak:2: takes the private attribute _pub_valves of drive'),
    ({'exo_pneumatic/model/chamber.py': 'def f(stack):\n    stack.plant._timer.cancel()\n'},
     'takes the private attribute _timer of stack.plant'),
    ({'exo_pneumatic/model/chamber.py': 'from exo_pneumatic.model import f\n'},
     'imports f through the exports of exo_pneumatic.model'),
    ({'exo_pneumatic/session/session.py': 'from exo_pneumatic.model import f\n'},
     'imports f through the exports of exo_pneumatic.model'),
    ({TOPICS: 'import rosthing\n'}, 'exo_pneumatic.wire.topics: ROS at module level'),
    ({CDR: 'from exo_pneumatic.ros import node\n'},
     'exo_pneumatic.wire.cdr -> exo_pneumatic.ros.node:1: imports rosthing'),
    ({'exo_pneumatic/wire/__init__.py': 'from exo_pneumatic.ros.node import x\n'},
     'exo_pneumatic.wire.topics -> exo_pneumatic.wire -> exo_pneumatic.ros.node'),
    ({'exo_pneumatic/ros/__init__.py': 'from exo_pneumatic.ros.node import x\n'},
     'exo_pneumatic.ros: ROS at module level: exo_pneumatic.ros -> exo_pneumatic.ros.node'),
    ({'exo_pneumatic/runtime/discovery.py': 'from exo_pneumatic.runtime import spinning\n'},
     'exo_pneumatic.runtime.discovery -> exo_pneumatic.runtime.spinning:3: imports rosthing'),
    ({'exo_pneumatic/live/__init__.py': 'from exo_pneumatic.live import view\n'},
     'exo_pneumatic.live: ROS at module level: exo_pneumatic.live -> exo_pneumatic.live.view'),
    ({'exo_pneumatic/bag/writer.py': 'from exo_pneumatic.ros import node\n'},
     'exo_pneumatic.bag.writer: ROS at module level'),
    ({'exo_pneumatic/bag/reader.py': 'import tf2_ros\n'},
     'exo_pneumatic.bag.reader: ROS at module level'),
    ({'exo_pneumatic/paper/figures.py': 'import matplotlib\n'},
     'imports matplotlib at module level'),
    ({'exo_pneumatic/paper/figures.py': 'import typing\nif typing.TYPE_CHECKING:\n    pass\n'
                                        'else:\n    import matplotlib\n'},
     'imports matplotlib at module level'),
    ({'exo_pneumatic/paper/cli.py': 'def f():\n    import matplotlib.pyplot\n'},
     'paper imports matplotlib outside exo_pneumatic.paper.figures'),
    ({'exo_pneumatic/executables.py': 'import os\n'}, 'exo_pneumatic.executables:1: imports os'),
    ({'exo_pneumatic/cli.py': 'from exo_pneumatic.model import geometry\n'},
     'cli.py reaches the executables through importlib'),
    ({'exo_pneumatic/__init__.py': 'from exo_pneumatic.model import geometry\n'},
     'the root package imports'),
    ({'exo_pneumatic/stray.py': 'X = 1\n'}, 'in no layer'),
])
def test_checker_finds_planted_violations(tmp_path, planted_index, changes, expected):
    problems = violations(_planted(tmp_path, changes), index=planted_index)
    assert any(expected in problem for problem in problems), problems


def test_checker_allows_what_the_rules_allow(tmp_path, planted_index):
    # lazy ROS imports outside the rclpy-free modules (and the runtime, in bag/), a package's
    # own exports, bench/ importing any layer (the live view too) and its siblings' public
    # names, imports for the type checker only (a cycle they close too)
    modules = _planted(tmp_path, {
        'exo_pneumatic/bag/reader.py': 'def read():\n    import rosthing\n'
                                       '    from exo_pneumatic.runtime import spinning\n',
        'exo_pneumatic/bag/tables.py': 'from exo_pneumatic.wire import cdr\n',
        'bench/live_client.py': 'from exo_pneumatic.live import view\n',
        'exo_pneumatic/model/__init__.py': 'from exo_pneumatic.model.geometry import f\n',
        'exo_pneumatic/ros/bringup.py': 'from exo_pneumatic.ros import node\nimport rosthing\n',
        'exo_pneumatic/paper/figures.py': 'from typing import TYPE_CHECKING\n'
                                          'if TYPE_CHECKING:\n    import matplotlib\n',
        # an annotation naming the class of the module that imports this one: no cycle
        'exo_pneumatic/runtime/node_help.py': 'from typing import TYPE_CHECKING\n'
                                              'if TYPE_CHECKING:\n'
                                              '    from exo_pneumatic.runtime import spinning\n',
        'bench/results_table.py': 'import run\nfrom exo_pneumatic.session import session\n'
                                  'x = run.fmt(1)\n',
        # a module's own classes share their private names; a named tuple's _replace is public
        'exo_pneumatic/model/chamber.py': 'import os\n\n\nclass A:\n    _size = 1\n\n'
                                          '    def same(self, other):\n'
                                          '        self._x = other._x + other._size\n'
                                          '        return other._derive(), os._exit\n\n'
                                          '    def _derive(self):\n'
                                          '        return self._x._replace(a=1)\n',
    })
    assert violations(modules, index=planted_index) == []
