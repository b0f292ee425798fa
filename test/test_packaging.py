"""
Packaging: colcon builds the layout ``ros2 run`` needs; pip puts no bare names on PATH.

The colcon build runs in a scratch workspace holding a copy of the package's sources, never in
the repository, so no build/, install/ or log/ is left behind there.
"""

import importlib.metadata
import os
import shutil
import subprocess
import sys
import sysconfig

from exo_pneumatic.executables import EXECUTABLES
from exo_pneumatic.executables import PREFIXED_ENTRY
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'exo_pneumatic'
# What colcon needs of the package; config/ is optional only while it has no file.
SOURCES = ['package.xml', 'setup.py', 'setup.cfg', 'resource', 'config', 'urdf', 'launch',
           PACKAGE]
# Installed to share/exo_pneumatic/ as they are: (directory, file) pairs.
SHARED_FILES = [('urdf', 'exo_pneumatic.urdf'), ('launch', 'exo.launch.py')]
BUILD_TIMEOUT_S = 240
RUN_TIMEOUT_S = 60
# The executable to start from the install tree, the first whose module is installed; the
# dispatcher (always there) is the last resort.
RUN_PREFERENCE = ['paper', 'bag']


def _copy_sources(dest):
    """Copy the package's sources (no caches, no egg-info) from the repository to ``dest``."""
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for name in SOURCES:
        src = os.path.join(REPO, name)
        if name == 'config' and not os.path.isdir(src):
            continue
        if os.path.isdir(src):
            shutil.copytree(src, os.path.join(dest, name), ignore=ignore)
        else:
            shutil.copy2(src, os.path.join(dest, name))


def _colcon_command():
    """Return this interpreter's colcon (the venv's, or a lab's on PATH) as an argv prefix."""
    script = os.path.join(sys.prefix, 'bin', 'colcon')
    if os.access(script, os.X_OK):
        return [script]
    found = shutil.which('colcon')
    if found is None:
        pytest.skip('colcon is not installed (rosdep key python3-colcon-common-extensions)')
    return [found]


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Build a copy of the package with ``colcon build``; return the workspace directory."""
    ws = tmp_path_factory.mktemp('colcon_ws')
    pkg = ws / 'src' / PACKAGE
    pkg.mkdir(parents=True)
    _copy_sources(str(pkg))
    env = dict(os.environ)
    env['COLCON_HOME'] = str(ws / 'colcon_home')  # no user defaults or mixins
    env.pop('COLCON_DEFAULTS_FILE', None)
    cmd = _colcon_command() + [
        '--log-base', 'log', 'build', '--base-paths', 'src', '--build-base', 'build',
        '--install-base', 'install']
    result = subprocess.run(cmd, cwd=str(ws), env=env, stdin=subprocess.DEVNULL,
                            capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert result.returncode == 0, 'colcon build failed:\n{}\n{}'.format(
        result.stdout, result.stderr)
    return ws


def _prefix(ws):
    """Return the package's install prefix in workspace ``ws``."""
    return os.path.join(str(ws), 'install', PACKAGE)


def _site_packages(ws):
    """Return the install tree's site-packages directory (``lib/python3.*/site-packages``)."""
    lib = os.path.join(_prefix(ws), 'lib')
    found = [os.path.join(lib, d, 'site-packages') for d in sorted(os.listdir(lib))
             if d.startswith('python3') and os.path.isdir(os.path.join(lib, d, 'site-packages'))]
    assert len(found) == 1, 'expected one lib/python3.*/site-packages in {}, got {}'.format(
        lib, found)
    return found[0]


def _installed_module(ws, target):
    """Tell whether the module of entry point ``target`` ('pkg.mod:func') was installed."""
    base = os.path.join(_site_packages(ws), *target.split(':')[0].split('.'))
    return os.path.isfile(base + '.py') or os.path.isfile(os.path.join(base, '__init__.py'))


def _install_env(ws):
    """Return the environment ``source install/setup.bash`` would give, over the venv."""
    env = dict(os.environ)
    env['PYTHONPATH'] = _site_packages(ws)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([_prefix(ws), sys.prefix])
    return env


def _venv_distribution():
    """
    Return the distribution pip installed into the venv's site-packages.

    ``importlib.metadata.distribution`` would also see an ``exo_pneumatic.egg-info`` that a
    build left in the working directory (it is on ``sys.path`` under ``python -m pytest``).
    """
    paths = sorted({sysconfig.get_paths()['purelib'], sysconfig.get_paths()['platlib']})
    dists = list(importlib.metadata.distributions(name=PACKAGE, path=paths))
    assert len(dists) == 1, 'expected exo_pneumatic installed once in {}, got {}'.format(
        paths, [str(getattr(d, '_path', d)) for d in dists])
    return dists[0]


@pytest.mark.slow
def test_colcon_installs_every_executable(workspace):
    lib = os.path.join(_prefix(workspace), 'lib', PACKAGE)
    for name in sorted(EXECUTABLES) + [PREFIXED_ENTRY]:
        path = os.path.join(lib, name)
        assert os.path.isfile(path), 'not installed: {}'.format(path)
        assert os.access(path, os.X_OK), 'not executable: {}'.format(path)


@pytest.mark.slow
def test_colcon_installs_no_other_executable(workspace):
    lib = os.path.join(_prefix(workspace), 'lib', PACKAGE)
    assert sorted(os.listdir(lib)) == sorted(set(EXECUTABLES) | {PREFIXED_ENTRY})
    bin_dir = os.path.join(_prefix(workspace), 'bin')
    assert not os.path.isdir(bin_dir) or os.listdir(bin_dir) == [], (
        'executables installed on PATH: {}'.format(os.listdir(bin_dir)))


@pytest.mark.slow
def test_colcon_installs_ament_index_marker_and_package_xml(workspace):
    share = os.path.join(_prefix(workspace), 'share')
    marker = os.path.join(share, 'ament_index', 'resource_index', 'packages', PACKAGE)
    assert os.path.isfile(marker)
    with open(os.path.join(share, PACKAGE, 'package.xml'), 'rb') as installed, \
            open(os.path.join(REPO, 'package.xml'), 'rb') as source:
        assert installed.read() == source.read()


@pytest.mark.slow
def test_colcon_installs_every_config_yaml_and_the_layouts(workspace):
    config = os.path.join(REPO, 'config')
    yamls = sorted(f for f in (os.listdir(config) if os.path.isdir(config) else [])
                   if f.endswith('.yaml'))
    assert yamls, 'config/ holds no *.yaml to install'
    installed_dir = os.path.join(_prefix(workspace), 'share', PACKAGE, 'config')
    layouts = ['foxglove/exo_pneumatic_live.json', 'foxglove/exo_pneumatic_review.json',
               'plotjuggler/exo_pneumatic.xml']
    for directory in ('exercises', 'hardware'):
        layouts += sorted(directory + '/' + f for f in os.listdir(os.path.join(config, directory))
                          if f.endswith('.yaml'))
    installed = sorted(f for f in os.listdir(installed_dir)
                       if os.path.isfile(os.path.join(installed_dir, f)))
    assert installed == yamls
    assert sorted(d for d in os.listdir(installed_dir)
                  if os.path.isdir(os.path.join(installed_dir, d))) == [
        'exercises', 'foxglove', 'hardware', 'plotjuggler']
    for name in yamls + layouts:
        with open(os.path.join(installed_dir, name), 'rb') as installed_file, \
                open(os.path.join(config, name), 'rb') as source:
            assert installed_file.read() == source.read(), name


@pytest.mark.slow
def test_colcon_installs_the_urdf_and_the_launch_file(workspace):
    # Where `ros2 launch exo_pneumatic exo.launch.py` and the URDF's users look for them.
    share = os.path.join(_prefix(workspace), 'share', PACKAGE)
    for directory, name in SHARED_FILES:
        installed = os.path.join(share, directory, name)
        assert os.path.isfile(installed), 'not installed: {}'.format(installed)
        with open(installed, 'rb') as f, open(os.path.join(REPO, directory, name), 'rb') as g:
            assert f.read() == g.read(), installed


@pytest.mark.slow
def test_installed_executable_runs_from_install_tree(workspace):
    env = _install_env(workspace)
    # The install tree, not the repository (the venv's editable install), provides the package.
    probe = subprocess.run(
        [sys.executable, '-c', 'import exo_pneumatic; print(exo_pneumatic.__file__)'],
        cwd=str(workspace), env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=RUN_TIMEOUT_S)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.strip().startswith(_site_packages(workspace) + os.sep), probe.stdout

    names = [n for n in RUN_PREFERENCE if _installed_module(workspace, EXECUTABLES[n])]
    name = (names + [PREFIXED_ENTRY])[0]
    exe = os.path.join(_prefix(workspace), 'lib', PACKAGE, name)
    result = subprocess.run([exe, '--help'], cwd=str(workspace), env=env,
                            stdin=subprocess.DEVNULL, capture_output=True, text=True,
                            timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, '{} --help exited {}:\n{}\n{}'.format(
        name, result.returncode, result.stdout, result.stderr)
    assert name in result.stdout, '{} --help printed no usage:\n{}'.format(name, result.stdout)
    assert 'Traceback' not in result.stderr, result.stderr
    if name == PREFIXED_ENTRY:
        for exe_name in EXECUTABLES:
            assert '  ' + exe_name in result.stdout.splitlines()


def test_wheel_install_puts_only_the_prefixed_entry_on_path():
    scripts = sorted(ep.name for ep in _venv_distribution().entry_points
                     if ep.group == 'console_scripts')
    assert scripts == [PREFIXED_ENTRY]
    bin_dir = os.path.join(sys.prefix, 'bin')
    assert os.access(os.path.join(bin_dir, PREFIXED_ENTRY), os.X_OK)
    on_path = [name for name in EXECUTABLES if os.path.lexists(os.path.join(bin_dir, name))]
    assert on_path == [], 'bare executable names in {}: {}'.format(bin_dir, on_path)


def test_ros_wheels_are_only_an_extra():
    requirements = [Requirement(r) for r in _venv_distribution().requires or []]
    ros = [r for r in requirements if canonicalize_name(r.name).startswith('ros-')]
    plain = [str(r) for r in ros if r.marker is None or 'extra' not in str(r.marker)]
    assert plain == [], 'PyPI ROS wheels in install_requires: {}'.format(plain)
    in_ros_extra = {canonicalize_name(r.name) for r in ros
                    if r.marker.evaluate({'extra': 'ros'})}
    assert {'ros-jazzy-rclpy', 'ros-jazzy-common-interfaces'} <= in_ros_extra
