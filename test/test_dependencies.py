"""
package.xml and setup.py declare every third-party module the package's code imports.

The imports are read from the source with ``ast`` (every ``import x`` / ``from x import y``,
also those inside functions), so an import a test never executes is still checked.
"""

import ast
import glob
import importlib.metadata
import importlib.util
import os
import runpy
import sys
import xml.etree.ElementTree as ET

import exo_pneumatic
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
import pytest
import setuptools

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'exo_pneumatic'
ROS_EXTRA = 'ros'

# Top-level import name -> (rosdep key for package.xml, requirement in setup.py). The ROS
# packages come from the PyPI wheels of the `ros` extra: rclpy's wheel brings the interfaces
# and ament_index_python it depends on, ros-jazzy-common-interfaces the message packages.
# None: no PyPI wheel exists, so a venv cannot import it.
DEPENDENCIES = {
    'rclpy': ('rclpy', 'ros-jazzy-rclpy'),
    'builtin_interfaces': ('builtin_interfaces', 'ros-jazzy-rclpy'),
    'rcl_interfaces': ('rcl_interfaces', 'ros-jazzy-rclpy'),
    'rosgraph_msgs': ('rosgraph_msgs', 'ros-jazzy-rclpy'),
    'ament_index_python': ('ament_index_python', 'ros-jazzy-rclpy'),
    'std_msgs': ('std_msgs', 'ros-jazzy-common-interfaces'),
    'std_srvs': ('std_srvs', 'ros-jazzy-common-interfaces'),
    'sensor_msgs': ('sensor_msgs', 'ros-jazzy-common-interfaces'),
    'diagnostic_msgs': ('diagnostic_msgs', 'ros-jazzy-common-interfaces'),
    'trajectory_msgs': ('trajectory_msgs', 'ros-jazzy-common-interfaces'),
    'geometry_msgs': ('geometry_msgs', 'ros-jazzy-common-interfaces'),
    'rosidl_runtime_py': ('rosidl_runtime_py', None),
    'numpy': ('python3-numpy', 'numpy'),
    'scipy': ('python3-scipy', 'scipy'),
    'yaml': ('python3-yaml', 'PyYAML'),
    'mcap': ('python3-mcap', 'mcap'),
    'zstandard': ('python3-zstandard', 'zstandard'),
    'matplotlib': ('python3-matplotlib', 'matplotlib'),
    'mcap_ros2': ('python3-mcap-ros2-support', 'mcap-ros2-support'),
    'rosbags': ('python3-rosbags', 'rosbags'),
    'foxglove': ('python3-foxglove-sdk-pip', 'foxglove-sdk'),
}


def imported_modules(source, filename='<source>'):
    """
    Return the top-level names of the absolute imports in ``source``.

    :param source: Python source text.
    :param filename: the name to report in a ``SyntaxError``.
    :returns: a set of names, e.g. ``{'numpy', 'os'}`` for ``import numpy.linalg, os``.
    """
    names = set()
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            names.update(alias.name.partition('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.partition('.')[0])
    return names


def package_sources():
    """Return the paths of every .py file of the package, relative to the repository."""
    pattern = os.path.join(REPO, PACKAGE, '**', '*.py')
    return sorted(os.path.relpath(p, REPO) for p in glob.glob(pattern, recursive=True))


def third_party_imports():
    """Return {top-level module: [files importing it]} for every non-stdlib, non-own import."""
    found = {}
    for path in package_sources():
        with open(os.path.join(REPO, path), encoding='utf-8') as f:
            names = imported_modules(f.read(), path)
        for name in sorted(names - set(sys.stdlib_module_names) - {PACKAGE}):
            found.setdefault(name, []).append(path)
    return found


def runtime_depends():
    """Return the keys package.xml declares as <exec_depend> or <depend>."""
    root = ET.parse(os.path.join(REPO, 'package.xml')).getroot()
    return {el.text.strip() for tag in ('exec_depend', 'depend') for el in root.iter(tag)}


def setup_kwargs(monkeypatch):
    """
    Return the keyword arguments setup.py passes to ``setup()`` (as for ``setup.py egg_info``).

    setup.py runs with ``setuptools.setup`` replaced by a recorder, so computed values are read
    as setup() receives them.
    """
    recorded = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kwargs: recorded.update(kwargs))
    monkeypatch.setattr(sys, 'argv', ['setup.py', 'egg_info'])
    monkeypatch.chdir(REPO)
    runpy.run_path(os.path.join(REPO, 'setup.py'), run_name='__main__')
    assert recorded, 'setup.py did not call setup()'
    return recorded


def setup_requirements(monkeypatch):
    """Return setup.py's requirements as ``{extra or '': [Requirement, ...]}``."""
    kwargs = setup_kwargs(monkeypatch)
    groups = {'': kwargs.get('install_requires', [])}
    groups.update(kwargs.get('extras_require', {}))
    return {extra: [Requirement(r) for r in reqs] for extra, reqs in groups.items()}


def requirement_closure(name, extras=()):
    """
    Return the canonical names of distribution ``name`` and all it requires, as installed.

    :param name: a distribution name.
    :param extras: the extras of ``name`` that are asked for.
    :returns: a set of canonical distribution names; the uninstalled ones are included but
        not followed.
    """
    seen = set()
    todo = [(name, tuple(extras))]
    while todo:
        dist, wanted = todo.pop()
        key = canonicalize_name(dist)
        if key in seen:
            continue
        seen.add(key)
        try:
            requires = importlib.metadata.requires(dist) or []
        except importlib.metadata.PackageNotFoundError:
            continue
        for spec in requires:
            req = Requirement(spec)
            if req.marker is None or any(req.marker.evaluate({'extra': e})
                                         for e in wanted + ('',)):
                todo.append((req.name, tuple(req.extras)))
    return seen


def test_imported_modules_reads_absolute_top_level_names():
    source = '\n'.join([
        'import os',
        'import numpy.linalg as la, yaml',
        'from rclpy.node import Node',
        'from . import geometry',
        'from .bag import writer',
        'from exo_pneumatic import cli',
        'def f():',
        '    import mcap.writer',
    ])
    assert imported_modules(source) == {'os', 'numpy', 'yaml', 'rclpy', 'exo_pneumatic', 'mcap'}


def test_every_package_module_is_scanned():
    sources = package_sources()
    assert os.path.join(PACKAGE, 'model', 'geometry.py') in sources
    assert os.path.join(PACKAGE, 'cli.py') in sources
    assert len(sources) == len(glob.glob(os.path.join(REPO, PACKAGE, '**', '*.py'),
                                         recursive=True))


def test_every_third_party_import_is_in_the_table():
    unmapped = {m: files for m, files in third_party_imports().items() if m not in DEPENDENCIES}
    assert not unmapped, (
        'imports with no rosdep key / PyPI requirement: {}; add each to DEPENDENCIES in '
        'test/test_dependencies.py and declare it in package.xml (<exec_depend>) and '
        'setup.py'.format(unmapped))


def test_package_xml_declares_every_import():
    declared = runtime_depends()
    missing = {m: (DEPENDENCIES[m][0], files) for m, files in third_party_imports().items()
               if m in DEPENDENCIES and DEPENDENCIES[m][0] not in declared}
    assert not missing, 'package.xml lacks <exec_depend> for (module: (key, files)) {}'.format(
        missing)


def test_setup_py_requires_every_import(monkeypatch):
    declared = {canonicalize_name(r.name)
                for reqs in setup_requirements(monkeypatch).values() for r in reqs}
    missing = {}
    for module, files in third_party_imports().items():
        if module not in DEPENDENCIES:
            continue
        requirement = DEPENDENCIES[module][1]
        if requirement is None or canonicalize_name(requirement) not in declared:
            missing[module] = (requirement, files)
    assert not missing, (
        'setup.py (install_requires or an extra) lacks, as (module: (requirement, files)): {}; '
        'None means no PyPI wheel exists, so the venv cannot import the module'.format(missing))


def test_install_requires_pulls_no_ros_wheel(monkeypatch):
    groups = setup_requirements(monkeypatch)
    ros = [str(r) for r in groups[''] if canonicalize_name(r.name).startswith('ros-')]
    assert ros == [], 'PyPI ROS wheels belong in the {!r} extra: {}'.format(ROS_EXTRA, ros)
    ros_extra = {canonicalize_name(r.name) for r in groups.get(ROS_EXTRA, [])}
    assert {'ros-jazzy-rclpy', 'ros-jazzy-common-interfaces'} <= ros_extra


def test_table_requirements_provide_the_imports(monkeypatch):
    # The table's claim checked against the venv: the requirement (with the extras setup.py
    # asks for) installs the distribution that provides the module.
    requested = {canonicalize_name(r.name): tuple(r.extras)
                 for reqs in setup_requirements(monkeypatch).values() for r in reqs}
    providers = importlib.metadata.packages_distributions()
    wrong = {}
    for module in third_party_imports():
        if module not in DEPENDENCIES or DEPENDENCIES[module][1] is None:
            continue
        requirement = DEPENDENCIES[module][1]
        if importlib.util.find_spec(module) is None:
            wrong[module] = 'not importable here ({} not installed?)'.format(requirement)
            continue
        dists = {canonicalize_name(d) for d in providers.get(module, [])}
        if not dists:
            continue  # importable without metadata, e.g. from a system ROS install
        closure = requirement_closure(requirement, requested.get(canonicalize_name(requirement),
                                                                 ()))
        if not dists & closure:
            wrong[module] = 'provided by {}, which {} does not install'.format(
                sorted(dists), requirement)
    assert not wrong, wrong


def test_package_xml_format_3_ament_python():
    root = ET.parse(os.path.join(REPO, 'package.xml')).getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    assert [el.text for el in root.iter('build_type')] == ['ament_python']
    assert root.find('export/build_type') is not None
    for tag in ('description', 'maintainer', 'license'):
        assert (root.findtext(tag) or '').strip(), 'package.xml has no <{}>'.format(tag)
    test_depends = {el.text.strip() for el in root.iter('test_depend')}
    assert {'python3-pytest', 'ament_flake8', 'ament_pep257'} <= test_depends


@pytest.mark.parametrize('tag', ['exec_depend', 'depend', 'test_depend'])
def test_package_xml_declares_no_key_twice(tag):
    root = ET.parse(os.path.join(REPO, 'package.xml')).getroot()
    keys = [el.text.strip() for el in root.iter(tag)]
    assert len(keys) == len(set(keys)), keys


def test_versions_agree(monkeypatch):
    kwargs = setup_kwargs(monkeypatch)
    xml_version = ET.parse(os.path.join(REPO, 'package.xml')).getroot().findtext('version')
    assert kwargs['name'] == PACKAGE
    assert kwargs['version'] == xml_version == exo_pneumatic.__version__
