"""
Test-wide ROS environment: loopback-only discovery and a test-specific domain id.

Set before any rclpy context is initialised (rcl reads them at init), so in-process nodes and
the subprocesses the tests start never talk to a lab graph on the network.
"""

import os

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
