"""
Declared parameters with descriptors and ranges, shared by the nodes.

rclpy rejects a set outside a declared range by itself; these helpers keep the ranges, units
and defaults of the geometry and the per-joint data in one place.  Per-joint data lives under
the joint's name (``right_j5.lower_rad``), so one parameter file (``config/exo_pneumatic.yaml``,
``/**`` section) serves the plant and every drive.
"""

from collections.abc import Iterable
import dataclasses
from typing import Any
from typing import TypeVar

from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JointSpec
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

BIG = 1e12

Value = TypeVar('Value')
"""The type of a parameter: the type of its default."""

# field -> (description, low, high) of DriveGeometry, declared as geometry.<field>.
GEOMETRY_FIELDS = {
    's1_m2': ('piston area s1, m^2', 1e-7, 1.0),
    's2_m2': ('piston area s2, m^2', 1e-7, 1.0),
    'reel_radius_m': ('reel radius r, m', 1e-4, 1.0),
    'length_m': ('cylinder length L, m', 1e-3, 10.0),
    'x0_m': ('piston position X0 at the stroke centre, m', 1e-4, 10.0),
    'p_atm_pa': ('atmospheric pressure, Pa absolute', 5e4, 1.2e5),
    'polytropic_n': ('polytropic exponent n (1 isothermal, 1.4 adiabatic)', 1.0, 1.67),
    'dead_volume_a_m3': ('dead volume of line a, m^3', 0.0, 1e-2),
    'dead_volume_b_m3': ('dead volume of line b, m^3', 0.0, 1e-2),
}

# field -> (description, low, high) of JointSpec, declared as <joint>.<field>.
JOINT_FIELDS = {
    'lower_rad': ('lower end of the range of motion, rad', -3.2, 3.2),
    'upper_rad': ('upper end of the range of motion, rad', -3.2, 3.2),
    'stroke_centre_rad': ('joint angle with the pistons at X0, rad', -3.2, 3.2),
    'set_position_rad': ('initial set position, rad', -3.2, 3.2),
    'mass_kg': ('segment mass of the gravity model, kg', 0.0, 50.0),
    'com_m': ('centre-of-mass distance of the gravity model, m', 0.0, 2.0),
    'horizontal_rad': ('joint angle at which the segment is horizontal, rad', -3.2, 3.2),
    'inertia_kgm2': ('joint inertia, kg m^2', 1e-5, 10.0),
    'viscous_nms_per_rad': ('viscous friction, N m s/rad', 0.0, 100.0),
    'coulomb_nm': ('Coulomb friction, N m', 0.0, 100.0),
}


def descriptor(description: str, low: float | None = None, high: float | None = None,
               read_only: bool = False, integer: bool = False) -> ParameterDescriptor:
    """Return a ParameterDescriptor with an optional inclusive range."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None and high is not None:
        if integer:
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            desc.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return desc


def declare(node: Node, name: str, default: Value, description: str, low: float | None = None,
            high: float | None = None, read_only: bool = False) -> Value:
    """
    Declare one parameter with a descriptor and return its value.

    :param node: the node.
    :param name: parameter name.
    :param default: default value (its type is the parameter's type).
    :param description: what it is, with units.
    :param low: inclusive lower bound (numbers only).
    :param high: inclusive upper bound (numbers only).
    """
    integer = isinstance(default, int) and not isinstance(default, bool)
    param = node.declare_parameter(
        name, default, descriptor(description, low, high, read_only, integer))
    value: Value = param.value
    return value


def declare_geometry(node: Node, prefix: str = 'geometry.') -> DriveGeometry:
    """
    Declare ``geometry.*`` and return the :class:`DriveGeometry`.

    :raises ValueError: when the values are inconsistent (e.g. X0 >= L).
    """
    base = DriveGeometry()
    values: dict[str, float] = {}
    for field, (text, low, high) in GEOMETRY_FIELDS.items():
        values[field] = float(declare(node, prefix + field, float(getattr(base, field)), text,
                                      low, high, read_only=True))
    return DriveGeometry(**values)


def declare_joint(node: Node, joint: str, fields: Iterable[str] | None = None) -> JointSpec:
    """
    Declare ``<joint>.<field>`` for the given fields and return the :class:`JointSpec`.

    :param joint: joint name; its defaults come from
        :func:`exo_pneumatic.model.joints.default_spec`.
    :param fields: the fields to declare (default all); the others keep their defaults.
    :raises ValueError: for an unknown joint or inconsistent values.
    """
    base = default_spec(joint)
    values: dict[str, Any] = {}  # JointSpec fields (floats), for dataclasses.replace
    for field in fields or JOINT_FIELDS:
        text, low, high = JOINT_FIELDS[field]
        values[field] = float(declare(node, '{}.{}'.format(joint, field),
                                      float(getattr(base, field)), text, low, high,
                                      read_only=True))
    return dataclasses.replace(base, **values) if values else base


__all__ = ['declare', 'declare_geometry', 'declare_joint', 'descriptor', 'JointSpec']
