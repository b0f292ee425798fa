"""
The simulated plant's parameters: the valve supply and each joint's mechanics (no ROS).

:class:`ValveSupply` holds the pressure sources and valve seats shared by every line,
:class:`JointPlantParams` one joint's mechanics; :func:`plant_params` makes the latter of a
joint's :class:`~exo_pneumatic.model.joints.JointSpec` (what the plant node and the closed loop
of :mod:`exo_pneumatic.sim` simulate).  See docs/plant.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any
from typing import Protocol

from exo_pneumatic.model.checks import finite
from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.plant.valves import LINEAR_RATIO
from exo_pneumatic.plant.valves import Orifice


class GravityTorque(Protocol):
    """
    What the plant needs of a segment's gravity model (:class:`GravityModel` is one).

    A model that also has ``peak_torque_nm`` and ``horizontal_rad`` and gives
    ``-peak_torque_nm cos(theta - horizontal_rad)`` is evaluated vectorised; any other is
    called joint by joint, at every step.
    """

    def torque_nm(self, theta_rad: float) -> float:
        """Return the resistive gravity torque at the joint angle ``theta_rad``, N m."""


@dataclasses.dataclass(frozen=True)
class ValveSupply:
    """
    Pressure sources and valve seats shared by every line (absolute pressures, Pa).

    The conductances give, for the paper's chamber ``(s1 + s2) X0 = 95.6 cm^3``: filling from
    600 kPa at ``R T C p_s rho0 / V = 0.63 MPa/s`` (about 3 kPa per 5 ms control period) while
    choked, emptying to full vacuum exponentially with ``tau = V / (R T C rho0) = 0.48 s``, and
    venting through the same seat as the vacuum valve.

    :param supply_pa: supply pressure, Pa (the ceiling, 600 kPa).
    :param vacuum_pa: vacuum pressure, Pa (0: the paper's full vacuum; the lab uses 5 kPa).
    :param atmosphere_pa: atmospheric pressure, Pa (paper: 100 kPa).
    :param temperature_k: gas temperature everywhere (isothermal supply and chambers), K.
    :param gas_constant_j_kg_k: specific gas constant of air, J/(kg K).
    :param supply_conductance_m3_s_pa: ISO 6358 sonic conductance of the supply valve.
    :param vacuum_conductance_m3_s_pa: sonic conductance of the vacuum valve.
    :param atmosphere_conductance_m3_s_pa: sonic conductance of the vent valve.
    :param supply_critical_ratio: critical ratio b of the supply valve.
    :param vacuum_critical_ratio: critical ratio b of the vacuum valve.
    :param atmosphere_critical_ratio: critical ratio b of the vent valve.
    """

    supply_pa: float = 600e3
    vacuum_pa: float = 0.0
    atmosphere_pa: float = 100e3
    temperature_k: float = 293.15
    gas_constant_j_kg_k: float = 287.0
    supply_conductance_m3_s_pa: float = 1.0e-9
    vacuum_conductance_m3_s_pa: float = 2.0e-9
    atmosphere_conductance_m3_s_pa: float = 2.0e-9
    supply_critical_ratio: float = 0.3
    vacuum_critical_ratio: float = 0.3
    atmosphere_critical_ratio: float = 0.3

    def __post_init__(self) -> None:
        finite_fields(self, ('supply_pa', 'vacuum_pa', 'atmosphere_pa'), minimum=0.0)
        finite_fields(self, ('temperature_k', 'gas_constant_j_kg_k'), minimum=0.0, open_min=True)
        lines = ('supply', 'vacuum', 'atmosphere')
        finite_fields(self, (line + '_conductance_m3_s_pa' for line in lines), minimum=0.0)
        for line in lines:
            check_critical_ratio(line + '_critical_ratio', getattr(self, line + '_critical_ratio'))

    @property
    def supply_orifice(self) -> Orifice:
        """Return the supply valve seat as an :class:`Orifice`."""
        return Orifice(self.supply_conductance_m3_s_pa, self.supply_critical_ratio)

    @property
    def vacuum_orifice(self) -> Orifice:
        """Return the vacuum valve seat as an :class:`Orifice`."""
        return Orifice(self.vacuum_conductance_m3_s_pa, self.vacuum_critical_ratio)

    @property
    def atmosphere_orifice(self) -> Orifice:
        """Return the vent valve seat as an :class:`Orifice`."""
        return Orifice(self.atmosphere_conductance_m3_s_pa, self.atmosphere_critical_ratio)


def check_critical_ratio(name: str, value: object) -> float:
    """
    Return a valid critical pressure ratio ``b`` of a valve seat or leak, in [0, linear ratio).

    :param name: name of the input, used in the error message.
    :param value: the ratio.
    :raises ValueError: naming the input otherwise.
    """
    return finite(name, value, minimum=0.0, maximum=LINEAR_RATIO, open_max=True)


@dataclasses.dataclass(frozen=True)
class JointPlantParams:
    """
    Mechanics of one simulated joint.

    The piston sits at ``geometry.x0_m`` when the joint angle equals ``stroke_centre_rad``.

    :param name: joint name (e.g. ``right_j5``).
    :param geometry: drive geometry (paper defaults; n and dead volumes from here).
    :param stroke_centre_rad: joint angle at which the piston is at X0, rad.
    :param lower_rad: lower hard stop, rad.
    :param upper_rad: upper hard stop, rad (> lower; the range must fit in the stroke).
    :param inertia_kgm2: inertia J of arm, transmission and pistons about the joint, kg m^2.
    :param viscous_nms_per_rad: viscous friction b, N m s/rad.
    :param coulomb_nm: Coulomb friction Fc, N m.
    :param coulomb_velocity_rad_s: velocity v_eps of the ``tanh`` regularisation, rad/s.
    :param gravity: gravity model of the driven segment.
    """

    name: str
    geometry: DriveGeometry = PAPER_GEOMETRY
    stroke_centre_rad: float = 0.0
    lower_rad: float = -0.5
    upper_rad: float = 0.5
    inertia_kgm2: float = 0.05
    viscous_nms_per_rad: float = 0.3
    coulomb_nm: float = 0.05
    coulomb_velocity_rad_s: float = 0.02
    gravity: GravityTorque = dataclasses.field(default_factory=GravityModel)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError('name must be a non-empty string, got {!r}'.format(self.name))
        if not isinstance(self.geometry, DriveGeometry):
            raise ValueError('geometry must be a DriveGeometry, got {!r}'.format(self.geometry))
        if not callable(getattr(self.gravity, 'torque_nm', None)):
            raise ValueError('gravity must have torque_nm(theta_rad), got {!r}'.format(
                self.gravity))
        finite_fields(self, ('stroke_centre_rad', 'lower_rad', 'upper_rad'))
        finite_fields(self, ('inertia_kgm2', 'coulomb_velocity_rad_s'), minimum=0.0,
                      open_min=True)
        finite_fields(self, ('viscous_nms_per_rad', 'coulomb_nm'), minimum=0.0)
        if not self.lower_rad < self.upper_rad:
            raise ValueError('lower_rad must be < upper_rad, got {!r} >= {!r} ({})'.format(
                self.lower_rad, self.upper_rad, self.name))
        r = self.geometry.reel_radius_m
        x_hi = (self.upper_rad - self.stroke_centre_rad) * r
        x_lo = (self.lower_rad - self.stroke_centre_rad) * r
        if not x_hi < self.geometry.x_max_m:
            raise ValueError(
                'upper_rad {!r} of {} puts the piston at x = {:.4g} m, beyond the stroke '
                'x_max_m = {:.4g} m'.format(
                    self.upper_rad, self.name, x_hi, self.geometry.x_max_m))
        if not x_lo > self.geometry.x_min_m:
            raise ValueError(
                'lower_rad {!r} of {} puts the piston at x = {:.4g} m, beyond the stroke '
                'x_min_m = {:.4g} m'.format(
                    self.lower_rad, self.name, x_lo, self.geometry.x_min_m))


def plant_params(spec: JointSpec, geometry: DriveGeometry, **overrides: Any) -> JointPlantParams:
    """
    Return the plant's :class:`JointPlantParams` of a joint's :class:`JointSpec`.

    :param spec: the joint.
    :param geometry: the drive geometry.
    :param overrides: JointPlantParams fields to replace (e.g. ``coulomb_nm=0.0``).
    """
    values: dict[str, Any] = {
        'name': spec.name, 'geometry': geometry, 'stroke_centre_rad': spec.stroke_centre_rad,
        'lower_rad': spec.lower_rad, 'upper_rad': spec.upper_rad,
        'inertia_kgm2': spec.inertia_kgm2, 'viscous_nms_per_rad': spec.viscous_nms_per_rad,
        'coulomb_nm': spec.coulomb_nm,
        'gravity': GravityModel(mass_kg=spec.mass_kg, com_m=spec.com_m,
                                horizontal_rad=spec.horizontal_rad)}
    values.update(overrides)
    return JointPlantParams(**values)
