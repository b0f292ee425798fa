"""
Test-wide ROS environment: loopback-only discovery and a test-specific domain id.

Set before any rclpy context is initialised (rcl reads them at init), so in-process nodes and
the subprocesses the tests start never talk to a lab graph on the network.

A test not marked ``slow`` may not start a child process of this interpreter or of its
environment (``python``, an executable of the package, colcon, check_urdf): ``-m "not slow"``
then runs no subprocess test (:func:`pytest_runtest_protocol`).
"""

import os
import subprocess
import sys

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
# One domain per pytest process (1..100, all valid with the default port mapping), unless the
# caller pins one: concurrent runs on one machine then do not see each other's topics.
os.environ['ROS_DOMAIN_ID'] = os.environ.get('EXO_TEST_DOMAIN_ID', str(1 + os.getpid() % 100))


@pytest.fixture
def ros_context():
    """Yield a private, initialised rclpy Context, shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def is_own_child(args):
    """
    Return True if ``args`` starts this interpreter or a program of its environment.

    A program of its environment is one in ``sys.prefix/bin`` (the venv's), or colcon and
    the package's dispatcher wherever they are.

    :param args: a command: a sequence whose first item is the program, or a string.
    """
    program = args if isinstance(args, (str, bytes, os.PathLike)) else next(iter(args), '')
    program = os.fsdecode(program).split()[0] if program else ''
    if not program:
        return False
    path = os.path.realpath(program) if os.sep in program else program
    return (path in (os.path.realpath(sys.executable), sys.executable)
            or path.startswith(os.path.realpath(os.path.join(sys.prefix, 'bin')) + os.sep)
            or os.path.basename(path) in ('exo-pneumatic', 'colcon'))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Fail a test that is not marked ``slow`` if it starts a child process of its own."""
    if item.get_closest_marker('slow') is not None:
        yield
        return
    real = subprocess.Popen.__init__

    def guarded(self, args, *more, **kwargs):
        if is_own_child(args):
            raise AssertionError('{} starts a subprocess ({}): mark it @pytest.mark.slow'.format(
                item.nodeid, args if isinstance(args, str) else ' '.join(map(str, args))))
        real(self, args, *more, **kwargs)

    subprocess.Popen.__init__ = guarded
    try:
        yield
    finally:
        subprocess.Popen.__init__ = real
