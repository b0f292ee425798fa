"""
What the nodes run on: the process runtime of every executable that joins the ROS graph.

``spinning`` is the spin loop and the clean stop on signals, ``discovery`` the discovery range
of a context, ``node_help`` the ``--help`` of the node executables, ``node_parameters`` the
declaration of parameters with descriptors and ranges, ``package_data`` the package's data
files, ``qos`` the QoS profiles (built from the contract), ``endpoints`` the endpoints
created from a contract entry, ``authority`` the one-authority-per-topic checks of the graph,
``flood_guard`` a subscription that pauses while it floods, ``raw_topics`` the decoding of raw
subscriptions (the codecs of :mod:`exo_pneumatic.wire`, ``rclpy.serialization`` as fallback),
``rejections`` the rate-limited logs of rejected input.  It knows no node of the stack: the
nodes (:mod:`exo_pneumatic.ros`), the recorder (:mod:`exo_pneumatic.bag.record_node`), the live
view, the session and the calibration build on it.

The names below are imported on first use, so that the rclpy-free modules (``discovery``,
``rejections``) import without rclpy.
"""

import importlib

_EXPORTS = {
    'RejectionLog': 'rejections',
    'COMMAND_QOS': 'qos',
    'LATCHED_QOS': 'qos',
    'SENSOR_QOS': 'qos',
    'STATE_QOS': 'qos',
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> object:
    """Return an exported name, importing its module on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError('module {!r} has no attribute {!r}'.format(__name__, name))
    return getattr(importlib.import_module('{}.{}'.format(__name__, module)), name)


def __dir__() -> list[str]:
    """List the exported names with the module's own."""
    return sorted(set(globals()) | set(__all__))
