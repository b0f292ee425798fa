"""
The executables table, the prefixed dispatcher and the console_scripts setup.py derives.

``exo-pneumatic <exe>`` / ``python -m exo_pneumatic <exe>`` in a venv, ``ros2 run exo_pneumatic
<exe>`` after ``colcon build``: both start the ``main`` the table names.
"""

import ast
import os
import re
import runpy
import subprocess
import sys
import types

from exo_pneumatic import cli
from exo_pneumatic.executables import EXECUTABLES
from exo_pneumatic.executables import PREFIXED_ENTRY
import pytest
import setuptools

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DISPATCHER_TARGET = 'exo_pneumatic.cli:main'
# setup.py commands of a classic install (colcon runs egg_info, build, install, or develop
# with --symlink-install) and of a wheel build (pip, editable or not).
CLASSIC_COMMANDS = ['egg_info', 'build', 'install', 'develop']
WHEEL_COMMANDS = ['bdist_wheel', 'editable_wheel', 'dist_info']
RUN_TIMEOUT_S = 60


def setup_kwargs(monkeypatch, command):
    """
    Run setup.py as ``setup.py <command>`` with ``setuptools.setup`` replaced by a recorder.

    :param monkeypatch: the pytest fixture, which undoes the replacement afterwards.
    :param command: the setup.py command to put in ``sys.argv``.
    :returns: the keyword arguments setup.py passed to ``setup()``.
    """
    recorded = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kwargs: recorded.update(kwargs))
    monkeypatch.setattr(sys, 'argv', ['setup.py', command])
    monkeypatch.chdir(REPO)
    runpy.run_path(os.path.join(REPO, 'setup.py'), run_name='__main__')
    assert recorded, 'setup.py did not call setup()'
    return recorded


def console_scripts(kwargs):
    """Return setup()'s console_scripts as a {name: 'module:function'} dict."""
    scripts = {}
    for spec in kwargs['entry_points']['console_scripts']:
        name, _, target = spec.partition('=')
        assert name.strip() not in scripts, 'console script declared twice: ' + spec
        scripts[name.strip()] = target.strip()
    return scripts


def _dispatch(*args):
    return subprocess.run([sys.executable, '-m', 'exo_pneumatic'] + list(args), cwd=REPO,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S)


def _listed_executables(usage_text):
    """Return the names listed under ``executables:`` in the usage text."""
    lines = usage_text.splitlines()
    assert 'executables:' in lines, usage_text
    return [line.strip() for line in lines[lines.index('executables:') + 1:] if line.strip()]


def test_table_structure():
    assert PREFIXED_ENTRY == 'exo-pneumatic'
    assert isinstance(EXECUTABLES, dict) and EXECUTABLES
    assert PREFIXED_ENTRY not in EXECUTABLES
    for name, target in EXECUTABLES.items():
        # A ros2 run name: no dash, nothing that needs quoting.
        assert re.fullmatch(r'[a-z][a-z0-9_]*', name), name
        assert re.fullmatch(r'exo_pneumatic(\.[a-z_][a-z0-9_]*)+:[a-z_][a-z0-9_]*', target), (
            '{}: {!r} is not exo_pneumatic.<module>:<function>'.format(name, target))


def test_executables_module_imports_nothing():
    # setup.py reads it with runpy before the package (or any dependency) is installed.
    path = os.path.join(REPO, 'exo_pneumatic', 'executables.py')
    with open(path, encoding='utf-8') as f:
        tree = ast.parse(f.read(), path)
    imports = [node.lineno for node in ast.walk(tree)
               if isinstance(node, (ast.Import, ast.ImportFrom))]
    assert imports == [], 'executables.py imports on lines {}'.format(imports)


@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_resolve_returns_the_tables_main(name):
    module_name, func_name = EXECUTABLES[name].split(':')
    try:
        main = cli.resolve(name)
    except ModuleNotFoundError as exc:
        if not (module_name + '.').startswith('{}.'.format(exc.name)):
            raise  # the module exists but one of its imports does not
        pytest.fail('executable {!r}: its module {} does not exist'.format(name, module_name))
    assert callable(main)
    assert main is getattr(sys.modules[module_name], func_name)


def test_resolve_unknown_name_raises_key_error():
    with pytest.raises(KeyError):
        cli.resolve('no_such_executable')


@pytest.mark.slow
def test_help_lists_every_executable():
    result = _dispatch('--help')
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('usage: exo-pneumatic <executable>'), result.stdout
    assert sorted(_listed_executables(result.stdout)) == sorted(EXECUTABLES)


@pytest.mark.parametrize('argv', [[], ['-h'], ['--help'], ['help']])
def test_main_without_executable_prints_usage(argv, capsys):
    assert cli.main(argv) == 0
    assert sorted(_listed_executables(capsys.readouterr().out)) == sorted(EXECUTABLES)


@pytest.mark.slow
def test_unknown_executable_exits_2_with_message():
    result = _dispatch('no_such_executable', '--help')
    assert result.returncode == 2
    assert "exo-pneumatic: unknown executable 'no_such_executable'" in result.stderr
    assert sorted(_listed_executables(result.stderr)) == sorted(EXECUTABLES)
    assert result.stdout == ''


@pytest.mark.parametrize('returned, status', [(None, 0), (0, 0), (3, 3)])
def test_dispatch_runs_main_with_argv_of_the_executable(monkeypatch, returned, status):
    seen = []

    def fake_main():
        seen.append(list(sys.argv))
        return returned

    module = types.ModuleType('exo_pneumatic_fake_exe')
    module.main = fake_main
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(cli.EXECUTABLES, 'fake_exe', module.__name__ + ':main')
    monkeypatch.setattr(sys, 'argv', ['exo-pneumatic'])
    args = ['--ros-args', '-r', '__node:=other', '-p', 'x:=1']
    assert cli.main(['fake_exe'] + args) == status
    assert seen == [['fake_exe'] + args]


@pytest.mark.parametrize('command', CLASSIC_COMMANDS)
def test_classic_install_declares_every_executable(monkeypatch, command):
    expected = dict(EXECUTABLES)
    expected[PREFIXED_ENTRY] = DISPATCHER_TARGET
    assert console_scripts(setup_kwargs(monkeypatch, command)) == expected


@pytest.mark.parametrize('command', WHEEL_COMMANDS)
def test_wheel_build_declares_only_the_dispatcher(monkeypatch, command):
    scripts = console_scripts(setup_kwargs(monkeypatch, command))
    assert scripts == {PREFIXED_ENTRY: DISPATCHER_TARGET}
