"""
The exoskeleton's twelve joints and their per-joint data (no ROS).

Two arms, ``left`` and ``right``, each with J1, J2 (clavicle), J3, J4 (shoulder) and J5, J6
(elbow).  Ranges of motion are the paper's (section 2): J1 15 deg, J2 15 deg, J3 120 deg,
J4 120 deg, J5 150 deg, J6 135 deg, centred on the stroke centre (piston at X0) at 0 rad.

The segment masses and inertias are illustrative values for the simulated arm, not
measurements of the prototype: every one is a parameter (see ``config/exo_pneumatic.yaml``).
Each joint's gravity model is independent of the other joints' angles (a documented
simplification of the arm's coupled statics).
"""

from __future__ import annotations

from collections.abc import Iterable
import dataclasses
import math

from exo_pneumatic.model.checks import finite_fields

ARMS = ('left', 'right')
RANGE_DEG = {1: 15.0, 2: 15.0, 3: 120.0, 4: 120.0, 5: 150.0, 6: 135.0}
"""Range of motion per joint number, deg (paper section 2)."""

# Gravity torque amplitude m g l (N m), inertia (kg m^2) per joint number: a plausible arm.
_GRAVITY_AMPLITUDE_NM = {1: 1.0, 2: 1.0, 3: 4.0, 4: 1.5, 5: 2.0, 6: 0.5}
_INERTIA_KGM2 = {1: 0.02, 2: 0.02, 3: 0.12, 4: 0.12, 5: 0.04, 6: 0.04}
_COM_M = {1: 0.10, 2: 0.10, 3: 0.25, 4: 0.25, 5: 0.15, 6: 0.05}
G_M_S2 = 9.80665

JOINT_NAMES: tuple[str, ...] = tuple('{}_j{}'.format(arm, k) for arm in ARMS for k in range(1, 7))
"""All twelve joint names, ``left_j1`` ... ``right_j6``."""


@dataclasses.dataclass(frozen=True)
class JointSpec:
    """
    Per-joint data shared by the drive and the simulated plant.

    :param name: joint name, e.g. ``right_j5``.
    :param lower_rad: lower end of the range of motion, rad.
    :param upper_rad: upper end of the range of motion, rad.
    :param stroke_centre_rad: joint angle at which the pistons sit at X0, rad.
    :param set_position_rad: initial set position (where the chambers are trapped), rad.
    :param mass_kg: segment mass for the gravity model, kg.
    :param com_m: distance of the centre of mass from the joint axis, m.
    :param horizontal_rad: joint angle at which the segment is horizontal, rad.
    :param inertia_kgm2: joint inertia seen at the joint (segment, transmission), kg m^2.
    :param viscous_nms_per_rad: viscous friction, N m s/rad.
    :param coulomb_nm: Coulomb friction, N m.
    """

    name: str
    lower_rad: float
    upper_rad: float
    stroke_centre_rad: float = 0.0
    set_position_rad: float = 0.0
    mass_kg: float = 2.0
    com_m: float = 0.25493
    horizontal_rad: float = 0.0
    inertia_kgm2: float = 0.05
    viscous_nms_per_rad: float = 0.3
    coulomb_nm: float = 0.05

    def __post_init__(self) -> None:
        validate_joint_name(self.name)
        prefix = self.name + '.'
        finite_fields(self, (f.name for f in dataclasses.fields(self) if f.name != 'name'),
                      prefix)
        if not self.lower_rad < self.upper_rad:
            raise ValueError('{}: lower_rad ({}) must be < upper_rad ({})'.format(
                self.name, self.lower_rad, self.upper_rad))
        if not self.lower_rad <= self.set_position_rad <= self.upper_rad:
            raise ValueError('{}: set_position_rad {} outside the range [{}, {}]'.format(
                self.name, self.set_position_rad, self.lower_rad, self.upper_rad))
        finite_fields(self, ('mass_kg', 'com_m', 'viscous_nms_per_rad', 'coulomb_nm'), prefix,
                      minimum=0.0)
        finite_fields(self, ('inertia_kgm2',), prefix, minimum=0.0, open_min=True)

    def clamp(self, position_rad: float) -> float:
        """Return ``position_rad`` limited to the range of motion."""
        return min(max(position_rad, self.lower_rad), self.upper_rad)


def validate_joint_name(name: str) -> str:
    """
    Return ``name`` if it is one of the twelve joints.

    :raises ValueError: naming the allowed joints otherwise.
    """
    if name not in JOINT_NAMES:
        raise ValueError('unknown joint {!r}; joints are {}'.format(name, ', '.join(JOINT_NAMES)))
    return name


def default_spec(name: str) -> JointSpec:
    """
    Return the default :class:`JointSpec` of joint ``name``.

    :param name: one of :data:`JOINT_NAMES`.
    """
    validate_joint_name(name)
    k = int(name[-1])
    half = math.radians(RANGE_DEG[k]) / 2.0
    com = _COM_M[k]
    return JointSpec(name=name, lower_rad=-half, upper_rad=half,
                     mass_kg=_GRAVITY_AMPLITUDE_NM[k] / (G_M_S2 * com), com_m=com,
                     inertia_kgm2=_INERTIA_KGM2[k])


def arm_joints(arms: Iterable[str]) -> tuple[str, ...]:
    """
    Return the joint names of the given arms, in table order.

    :param arms: iterable of ``'left'`` / ``'right'``.
    :raises ValueError: for an unknown arm.
    """
    arms = tuple(arms)
    for arm in arms:
        if arm not in ARMS:
            raise ValueError('unknown arm {!r}; arms are {}'.format(arm, ', '.join(ARMS)))
    return tuple(name for name in JOINT_NAMES if name.split('_')[0] in arms)
