"""
The ROS 2 layer: the nodes and everything that touches rclpy, messages, QoS, topics or the wire.

The nodes (``drive_node.JointDrive``, ``plant_node.SimPlant``, ``mode_manager_node.ModeManager``)
are thin wrappers around ``control`` and ``plant``; ``bringup.Stack`` composes them in one
process, ``spinning`` runs them, ``drive_params`` is the drive's parameter schema, ``topics``,
``qos``, ``cdr``, ``raw_topics``, ``params``, ``diagnostics`` and ``rejections`` hold what they
share.

The names below are imported on first use, so that the rclpy-free modules (``topics``, ``cdr``,
``rejections``) import without rclpy.
"""

import importlib

_EXPORTS = {
    'JointDrive': 'drive_node',
    'ModeManager': 'mode_manager_node',
    'RejectionLog': 'rejections',
    'SimPlant': 'plant_node',
    'Stack': 'bringup',
    'COMMAND_QOS': 'qos',
    'LATCHED_QOS': 'qos',
    'SENSOR_QOS': 'qos',
    'STATE_QOS': 'qos',
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    """Return an exported name, importing its module on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError('module {!r} has no attribute {!r}'.format(__name__, name))
    return getattr(importlib.import_module('{}.{}'.format(__name__, module)), name)


def __dir__():
    """List the exported names with the module's own."""
    return sorted(set(globals()) | set(__all__))
