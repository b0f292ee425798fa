"""
``-h`` and ``--help`` of every executable: the usage, exit status 0, no node, no file.

Each executable of :data:`exo_pneumatic.executables.EXECUTABLES` runs as
``python -m exo_pneumatic <name> --help`` (and ``-h``) in a subprocess with the tests' ROS
environment (:func:`lab_graph.ros_env`), in an empty temporary directory that is also its
``HOME`` (so that a log file under ``~/.ros/log`` or a cache under ``~/.cache`` would show).
It must exit 0 within :data:`HELP_BOUND_S`, print a usage with the options, the ROS parameters
it takes (or that it takes none) and an example, and leave the directory empty.  The node
executables list their parameters as the node declares them (built with discovery off by
``exo_pneumatic/runtime/node_help.py``).

While it runs, an observer node in the test process (its own Context, the tests' domain and
discovery) polls ``get_node_names_and_namespaces()``: no new node may appear.  A node that
lives for a tenth of a second, as the help's does, is gone before discovery would show it
(measured: never seen), so for the node executables the help is also run with its node held
for :data:`HOLD_S` while the parameters are listed (:data:`HELD`; the four at once, their holds
overlapping), and the same held help with the discovery left on, alone, is the control: the
observer must see that one.
"""

import os
import re
import subprocess
import sys
import time

from exo_pneumatic.executables import EXECUTABLES
from lab_graph import ros_env
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

NODES = ('driver_template', 'joint_drive', 'mode_manager', 'sim_plant', 'trajectory_follower')
"""The executables that run one node; their help lists its declared parameters."""

HELP_BOUND_S = 30.0
"""Longest a ``--help`` may take, wall s (measured 0.2-1.1 s on two shared cores)."""

HOLD_S = 4.0
"""
How long the held help keeps its node, s: discovery shows the control 0.35-2.3 s after its
start (measured, two shared cores; a held second would miss it now and then).
"""

TAIL_S = 0.3
"""The observer keeps looking this long after the child has exited, s."""

OBSERVER = 'help_test_observer'

HELD = """
import sys
import time

from exo_pneumatic.runtime import node_help

lines = node_help.parameter_lines


def held(node):
    time.sleep({hold_s})
    return lines(node)


node_help.parameter_lines = held
if {visible}:
    import contextlib

    from exo_pneumatic.runtime import discovery

    # The help's discovery OFF is never set: the node is visible.
    discovery.discovery_range = lambda value: contextlib.nullcontext()
from exo_pneumatic.cli import main
sys.exit(main(sys.argv[1:]))
"""
"""A child that runs ``exo-pneumatic <args>`` with the help's node held for ``hold_s``."""


@pytest.fixture(scope='module')
def observer():
    """Yield a node on a private context that watches the graph of the tests' domain."""
    context = Context()
    rclpy.init(context=context)
    node = Node(OBSERVER, context=context)
    try:
        time.sleep(0.5)  # discovery of what already runs
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def node_names(node):
    """Return the full names of the nodes ``node`` sees, itself left out."""
    return {'{}/{}'.format(ns.rstrip('/'), name)
            for name, ns in node.get_node_names_and_namespaces() if name != OBSERVER}


def run_watched(observer, command, directory):
    """
    Run ``command`` in ``directory`` (also its HOME) while ``observer`` watches the graph.

    :returns: ``(returncode, output, seconds, nodes that appeared)``.
    """
    (result,), appeared = run_all_watched(observer, [(command, directory)])
    return result + (appeared,)


def run_all_watched(observer, runs):
    """
    Run every ``(command, directory)`` of ``runs`` at once while ``observer`` watches the graph.

    Each runs in its own directory, also its HOME; ``seconds`` is from the start of them all
    to its exit, and a child still running after :data:`HELP_BOUND_S` is killed.

    :returns: ``([(returncode, output, seconds)] in the order of runs, the nodes that
        appeared while any of them ran)``; returncode None for a killed child.
    """
    before = node_names(observer)
    start = time.monotonic()
    children = []
    try:
        for command, directory in runs:
            env = ros_env(HOME=directory)
            for name in ('ROS_HOME', 'ROS_LOG_DIR', 'XDG_CACHE_HOME', 'XDG_CONFIG_HOME',
                         'MPLCONFIGDIR'):
                env.pop(name, None)
            children.append(subprocess.Popen(command, cwd=directory, env=env,
                                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                             text=True))
        appeared = set()
        exited = [None] * len(children)
        while None in exited and time.monotonic() - start < HELP_BOUND_S:
            appeared |= node_names(observer) - before
            for i, child in enumerate(children):
                if exited[i] is None and child.poll() is not None:
                    exited[i] = time.monotonic() - start
            time.sleep(0.01)
        results = []
        for child, seconds in zip(children, exited):
            if seconds is None:
                child.kill()
                results.append((None, child.communicate()[0], time.monotonic() - start))
            else:
                results.append((child.returncode, child.communicate(timeout=10.0)[0], seconds))
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.communicate()
    tail = time.monotonic() + TAIL_S
    while time.monotonic() < tail:
        appeared |= node_names(observer) - before
        time.sleep(0.01)
    return results, appeared


def held_command(name, visible):
    return [sys.executable, '-c', HELD.format(hold_s=HOLD_S, visible=visible), name, '--help']


@pytest.mark.slow
@pytest.mark.parametrize('flag', ['--help', '-h'])
@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_help_prints_the_usage_and_touches_nothing(name, flag, tmp_path, observer):
    directory = str(tmp_path)
    status, output, seconds, appeared = run_watched(
        observer, [sys.executable, '-m', 'exo_pneumatic', name, flag], directory)
    print('{} {}: {:.2f} s, {} lines'.format(name, flag, seconds, len(output.splitlines())))
    assert status == 0, output
    assert seconds < HELP_BOUND_S
    assert 'usage:' in output, output
    assert 'ROS parameters' in output, output  # the ones it takes, or that it takes none
    assert re.search(r'(?im)^examples?:', output), output
    if name in NODES:
        assert 'ROS parameters (name = default' in output, output
        assert re.search(r'(?m)^  use_sim_time = False$', output), output  # from the node
    assert os.listdir(directory) == [], 'the help wrote {}'.format(os.listdir(directory))
    assert not appeared, 'nodes in the graph during {} {}: {}'.format(name, flag, appeared)


@pytest.fixture(scope='module')
def held_helps(observer, tmp_path_factory):
    """
    Run the held help of every node executable at once, discovery off, while ``observer`` watches.

    Each child holds its node for :data:`HOLD_S` once it is built, the holds overlapping: the
    observer watches for the nodes together for as long as it watched for one.

    :returns: ``({name: (returncode, output, seconds, its empty directory)}, the nodes that
        appeared)``.
    """
    directories = [str(tmp_path_factory.mktemp('held_' + name)) for name in NODES]
    results, appeared = run_all_watched(
        observer, [(held_command(name, visible=False), directory)
                   for name, directory in zip(NODES, directories)])
    return ({name: result + (directory,)
             for name, result, directory in zip(NODES, results, directories)}, appeared)


@pytest.mark.slow
@pytest.mark.parametrize('name', NODES)
def test_a_held_help_node_stays_out_of_the_graph(name, held_helps):
    results, appeared = held_helps
    status, output, seconds, directory = results[name]
    assert status == 0, output
    assert seconds >= HOLD_S
    assert 'ROS parameters (name = default' in output, output
    assert not appeared, 'nodes in the graph during the held helps of {}: {}'.format(
        ', '.join(NODES), appeared)
    assert os.listdir(directory) == []


@pytest.mark.slow
def test_the_observer_sees_a_held_help_node_with_discovery_on(tmp_path, observer):
    # The control of the test above: the same child, the discovery left as the tests have it.
    status, output, _, appeared = run_watched(
        observer, held_command('mode_manager', visible=True), str(tmp_path))
    assert status == 0, output
    assert '/mode_manager' in appeared, appeared
