"""
The discovery range of the contexts initialised in a block: ``ROS_AUTOMATIC_DISCOVERY_RANGE``.

No rclpy: the spin loop's executables (a session on a private graph) and the nodes' ``--help``
(discovery off) both set it around ``rclpy.init``.
"""

from collections.abc import Iterator
import contextlib
import os

DISCOVERY_RANGE_VARIABLE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
"""The environment variable rcl reads the discovery range from."""


@contextlib.contextmanager
def discovery_range(value: str | None) -> Iterator[None]:
    """
    Set ``ROS_AUTOMATIC_DISCOVERY_RANGE`` to ``value`` (None: leave it) for the block.

    rcl reads it at ``rclpy.init``: a context initialised inside keeps it, and the process
    (a test calling a ``main``, the children it starts later) is left as it was.  With ``OFF``
    the nodes of one process still discover one another, and no other process.
    """
    previous = os.environ.get(DISCOVERY_RANGE_VARIABLE)
    if value is not None:
        os.environ[DISCOVERY_RANGE_VARIABLE] = value
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(DISCOVERY_RANGE_VARIABLE, None)
        else:
            os.environ[DISCOVERY_RANGE_VARIABLE] = previous
