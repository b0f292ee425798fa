"""
``launch/exo.launch.py``: it compiles, and it starts the processes bringup's layout asks for.

The ROS ``launch`` and ``launch_ros`` packages are not on PyPI, so the launch tests run only
where both import (a system ROS 2): ``launch.LaunchService`` runs the file against a scratch
install prefix whose ``exo_pneumatic`` executables are shell stubs that write their command line
to a file and exit, so every process, argument and parameter file the launch produces is
checked without starting a node.  Compiling and the colcon install of the file
(test/test_packaging.py) are checked everywhere.
"""

import ast
import os
import py_compile
import shutil
import stat
import sys
import tempfile

from exo_pneumatic.executables import EXECUTABLES
from exo_pneumatic.model.joints import arm_joints
import pytest
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAUNCH_FILE = os.path.join(REPO, 'launch', 'exo.launch.py')
PARAMS = os.path.join(REPO, 'config', 'exo_pneumatic.yaml')
PACKAGE = 'exo_pneumatic'
ARGUMENTS = {
    'plant': ('sim', ('sim', 'none')),
    'arms': ('both', ('both', 'left', 'right')),
    'realtime': ('true', ('true', 'false')),
    'params_file': (None, None),
    'namespace': ('', None),
    'separate_processes': ('false', ('true', 'false')),
    'record': ('false', ('true', 'false')),
    'bag_dir': ('', None),
    'autostart': ('true', ('true', 'false')),
    'log_level': ('info', ('debug', 'info', 'warn', 'error', 'fatal')),
}
STUB = """#!/bin/sh
# Record the command line, one argument per line, and exit.
out="$EXO_LAUNCH_ARGV_DIR/$(basename "$0").$$"
for arg in "$0" "$@"; do printf '%s\\n' "$arg"; done > "$out.tmp" && mv "$out.tmp" "$out"
"""


def test_launch_file_compiles(tmp_path):
    py_compile.compile(LAUNCH_FILE, cfile=str(tmp_path / 'exo.launch.pyc'), doraise=True)


def test_launch_file_imports_only_launch_launch_ros_and_the_standard_library():
    # So that it loads wherever the package's modules move.
    with open(LAUNCH_FILE, encoding='utf-8') as f:
        tree = ast.parse(f.read(), LAUNCH_FILE)
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.partition('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module.partition('.')[0])
    assert names - set(sys.stdlib_module_names) == {'launch', 'launch_ros'}


@pytest.fixture
def launch_api():
    """
    Import launch_ros and launch, or skip.

    launch_ros first: without ROS, ``import launch`` from the repository's root would find
    its ``launch/`` directory as a namespace package.
    """
    pytest.importorskip('launch_ros')
    launch = pytest.importorskip('launch')
    assert hasattr(launch, 'LaunchService'), launch
    return launch


@pytest.fixture
def fake_prefix(tmp_path, monkeypatch):
    """
    Put a scratch install prefix of the package first on ``AMENT_PREFIX_PATH``.

    Its executables are stubs recording their command line into the returned directory.
    """
    prefix = tmp_path / 'install'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
    index.mkdir(parents=True)
    (index / PACKAGE).write_text('')
    config = prefix / 'share' / PACKAGE / 'config'
    config.mkdir(parents=True)
    shutil.copy2(PARAMS, str(config))
    lib = prefix / 'lib' / PACKAGE
    lib.mkdir(parents=True)
    for name in EXECUTABLES:
        stub = lib / name
        stub.write_text(STUB)
        stub.chmod(stub.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    argv_dir = tmp_path / 'argv'
    argv_dir.mkdir()
    monkeypatch.setenv('EXO_LAUNCH_ARGV_DIR', str(argv_dir))
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(
        [str(prefix)] + [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                         if p]))
    # launch_ros writes a node's dict parameters to temporary files: keep them here.
    params_dir = tmp_path / 'params'
    params_dir.mkdir()
    monkeypatch.setattr(tempfile, 'tempdir', str(params_dir))
    return {'prefix': prefix, 'argv': argv_dir}


def _launch(launch, arguments):
    """Run the launch file with ``arguments`` (dict) until its processes exit; return rc."""
    from launch.actions import IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    service = launch.LaunchService(argv=[], noninteractive=True)
    service.include_launch_description(IncludeLaunchDescription(
        PythonLaunchDescriptionSource(LAUNCH_FILE), launch_arguments=sorted(arguments.items())))
    return service.run(shutdown_when_idle=True)


def _started(fake):
    """Return the recorded command lines as [(executable, [arguments...]), ...], sorted."""
    runs = []
    for name in sorted(os.listdir(str(fake['argv']))):
        if name.endswith('.tmp'):
            continue
        with open(os.path.join(str(fake['argv']), name), encoding='utf-8') as f:
            argv = f.read().splitlines()
        assert argv[0] == os.path.join(str(fake['prefix']), 'lib', PACKAGE, name.split('.')[0])
        runs.append((os.path.basename(argv[0]), argv[1:]))
    return sorted(runs)


def _ros_args(argv):
    """
    Split a command line at ``--ros-args``: (plain arguments, ROS arguments as pairs).

    :returns: ``(plain, pairs)``, ``pairs`` a list of ``(flag, value)`` such as
        ``('-p', 'joint:=left_j1')``.
    """
    assert '--ros-args' in argv, argv
    plain = argv[:argv.index('--ros-args')]
    rest = [a for a in argv[argv.index('--ros-args'):] if a not in ('--ros-args', '--')]
    assert len(rest) % 2 == 0, rest
    return plain, list(zip(rest[0::2], rest[1::2]))


def _params_files(pairs):
    """Return the ``--params-file`` paths of ROS argument ``pairs``, in order."""
    return [value for flag, value in pairs if flag == '--params-file']


def _load(path):
    """Return the content of a parameter file launch_ros wrote for a node's dict."""
    with open(path, encoding='utf-8') as f:
        # launch_ros dumps a list parameter as a tuple (!!python/tuple).
        return yaml.load(f, Loader=yaml.FullLoader)


def _share_params(fake):
    return os.path.join(str(fake['prefix']), 'share', PACKAGE, 'config', 'exo_pneumatic.yaml')


def test_launch_arguments_their_defaults_and_choices(launch_api, fake_prefix):
    from launch.launch_context import LaunchContext
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    description = PythonLaunchDescriptionSource(LAUNCH_FILE).get_launch_description(
        LaunchContext())
    declared = {a.name: a for a in description.get_launch_arguments()}
    assert sorted(declared) == sorted(ARGUMENTS)
    context = LaunchContext()
    for name, (default, choices) in ARGUMENTS.items():
        if default is not None:
            value = ''.join(s.perform(context) for s in declared[name].default_value)
            assert value == default, name
        assert (tuple(declared[name].choices) if declared[name].choices else None) == choices
    text = launch_api.LaunchIntrospector().format_launch_description(description)
    assert 'OpaqueFunction' in text


def test_default_launch_is_one_bringup_process(launch_api, fake_prefix):
    assert _launch(launch_api, {}) == 0
    runs = _started(fake_prefix)
    assert [exe for exe, _ in runs] == ['bringup']
    plain, pairs = _ros_args(runs[0][1])
    assert plain == ['--arms', 'left', 'right']
    assert ('--log-level', 'info') in pairs
    assert not [p for p in pairs if p[0] == '-r'], 'no node name or namespace remapping'
    files = _params_files(pairs)
    # The package's file from share/ (so bringup loads no default of its own), then autostart.
    assert len(files) == 2 and files[0] == _share_params(fake_prefix)
    assert _load(files[1]) == {'/**': {'ros__parameters': {'autostart': True}}}


def test_bringup_options_follow_plant_arms_and_realtime(launch_api, fake_prefix, tmp_path):
    params = tmp_path / 'mine.yaml'
    shutil.copy2(PARAMS, str(params))
    assert _launch(launch_api, {'plant': 'none', 'arms': 'right', 'realtime': 'false',
                                'params_file': str(params), 'autostart': 'false',
                                'log_level': 'debug', 'namespace': 'lab'}) == 0
    runs = _started(fake_prefix)
    assert [exe for exe, _ in runs] == ['bringup']
    plain, pairs = _ros_args(runs[0][1])
    assert plain == ['--arms', 'right', '--fast', '--no-plant']
    assert ('--log-level', 'debug') in pairs and ('-r', '__ns:=/lab') in pairs
    files = _params_files(pairs)
    assert len(files) == 2 and files[0] == str(params)
    assert _load(files[1]) == {'/**': {'ros__parameters': {'autostart': False}}}


def _by_node(runs):
    """Return {node name: (executable, plain arguments, ROS argument pairs)}."""
    nodes = {}
    for exe, argv in runs:
        plain, pairs = _ros_args(argv)
        names = [v.split(':=', 1)[1] for f, v in pairs if f == '-r' and v.startswith('__node:=')]
        nodes[names[0] if names else exe] = (exe, plain, pairs)
    return nodes


@pytest.mark.parametrize('realtime', ['true', 'false'])
def test_separate_processes_one_per_node(launch_api, fake_prefix, realtime):
    assert _launch(launch_api, {'separate_processes': 'true', 'arms': 'left',
                                'realtime': realtime, 'namespace': 'lab',
                                'log_level': 'warn'}) == 0
    nodes = _by_node(_started(fake_prefix))
    joints = list(arm_joints(['left']))
    assert sorted(nodes) == sorted(['sim_plant', 'mode_manager'] + [j + '_drive' for j in joints])
    lockstep = realtime == 'false'
    for name, (exe, plain, pairs) in nodes.items():
        assert plain == [], name
        assert ('-r', '__ns:=/lab') in pairs and ('--log-level', 'warn') in pairs, name
        files = _params_files(pairs)
        assert len(files) == 2 and files[0] == _share_params(fake_prefix), name
        # The node's own parameters, keyed by its full name: no section of the parameter
        # file overrides them.
        content = _load(files[1])
        assert list(content) == ['/lab/' + name], name
        own = content['/lab/' + name]['ros__parameters']
        if name == 'sim_plant':
            assert exe == 'sim_plant'
            assert own == {'joint_names': tuple(joints), 'realtime': not lockstep}
        elif name == 'mode_manager':
            assert exe == 'mode_manager' and own == {'joint_names': tuple(joints)}
        else:
            joint = name[:-len('_drive')]
            assert exe == 'joint_drive'
            assert ('-p', 'joint:={}'.format(joint)) in pairs
            expected = {'autostart': True}
            if lockstep:
                expected.update({'use_sim_time': True, 'valve_keepalive_s': 0.0})
            assert own == expected, name


def test_separate_processes_without_plant_and_with_the_recorder(launch_api, fake_prefix,
                                                                tmp_path):
    bag_dir = str(tmp_path / 'bags' / 'run1')
    assert _launch(launch_api, {'separate_processes': 'true', 'plant': 'none',
                                'record': 'true', 'bag_dir': bag_dir}) == 0
    nodes = _by_node(_started(fake_prefix))
    assert 'sim_plant' not in nodes
    assert sorted(nodes) == sorted(['mode_manager', 'record']
                                   + [j + '_drive' for j in arm_joints(['left', 'right'])])
    exe, plain, pairs = nodes['record']
    assert plain == []
    files = _params_files(pairs)
    assert len(files) == 1
    assert _load(files[0]) == {'/**': {'ros__parameters': {'output': bag_dir}}}


def test_recorder_without_bag_dir_uses_its_default_output(launch_api, fake_prefix):
    assert _launch(launch_api, {'record': 'true'}) == 0
    runs = dict(_started(fake_prefix))
    assert sorted(runs) == ['bringup', 'record']
    _, pairs = _ros_args(runs['record'])
    assert pairs == [('--log-level', 'info')]


def test_a_missing_params_file_fails_the_launch(launch_api, fake_prefix, tmp_path):
    assert _launch(launch_api, {'params_file': str(tmp_path / 'missing.yaml')}) != 0
    assert _started(fake_prefix) == []
