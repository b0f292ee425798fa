"""
The ROS 2 nodes of the exoskeleton, and the stack that composes them in one process.

The nodes (``drive_node.JointDrive``, ``plant_node.SimPlant``, ``mode_manager_node.ModeManager``,
``trajectory_node.TrajectoryFollower``, ``robot_description``) are thin wrappers around
``control`` and ``plant``; ``drive_parameters`` is the drive's parameter schema,
``diagnostics`` its ``/diagnostics`` status; ``bringup.Stack`` composes them in one process,
``stack_options`` holds the command-line options that ``bringup``, ``session`` and
``calibrate`` share; ``driver_template`` is a hardware driver over a lab's I/O class,
``simulated_board`` the plant behind that interface.  What the nodes run on (spin loop,
parameter declaration, QoS, graph checks) is :mod:`exo_pneumatic.runtime`, what they send
:mod:`exo_pneumatic.wire`.

The names below are imported on first use, so that importing one module of this package (or
the package, which imports no ROS) does not import every node.
"""

import importlib
from typing import Any

_EXPORTS = {
    'JointDrive': 'drive_node',
    'ModeManager': 'mode_manager_node',
    'SimPlant': 'plant_node',
    'Stack': 'bringup',
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Return an exported name, importing its module on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError('module {!r} has no attribute {!r}'.format(__name__, name))
    return getattr(importlib.import_module('{}.{}'.format(__name__, module)), name)


def __dir__() -> list[str]:
    """List the exported names with the module's own."""
    return sorted(set(globals()) | set(__all__))
