"""
The ISO 6358 orifice flow model of the plant's valves (and leaks).

The valve codes 0 closed, 1 supply, 2 vacuum, 3 atmosphere are defined in
:mod:`exo_pneumatic.model.valve_codes` (the drive sends them too) and re-exported here.

The flow through an open valve follows ISO 6358 with a sonic conductance ``C`` (m^3/(s Pa)) and
a critical pressure ratio ``b``; ``r = p_down / p_up``::

    choked,   r <= b:  m = C p_up rho0 sqrt(T0 / T_up)
    subsonic, r >  b:  m = C p_up rho0 sqrt(T0 / T_up) sqrt(1 - ((r - b) / (1 - b))^2)

with rho0 = 1.185 kg/m^3 at T0 = 293.15 K.  The subsonic branch has an infinite slope
``dm/dp_down`` at ``r -> 1``, which makes an explicit integrator chatter around equal
pressures; above ``linear_ratio`` (default 0.999) the flow is therefore replaced by the laminar
linear form ``m(r) = m(linear_ratio) (1 - r) / (1 - linear_ratio)``, continuous at
``linear_ratio`` and zero at ``r = 1``.  Its slope is finite (about 53 times the choked flow
per unit ratio at b = 0.3), so a chamber approaches a reservoir exponentially.
"""

from __future__ import annotations

import dataclasses
import math
from typing import overload
from typing import TypeAlias

from exo_pneumatic.model.checks import finite
from exo_pneumatic.model.orifice import LINEAR_RATIO
from exo_pneumatic.model.orifice import orifice_flow
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.model.valve_codes import validate_code
from exo_pneumatic.model.valve_codes import VALVE_NAMES
import numpy as np
import numpy.typing as npt

RHO0_KG_M3 = 1.185
"""ISO 6358 reference density of air, kg/m^3."""
T0_K = 293.15
"""ISO 6358 reference temperature, K."""
_P_FLOOR_PA = 1e-300

FloatArray: TypeAlias = npt.NDArray[np.float64]
"""An array of floats (float64)."""


def flow_coefficient(sonic_conductance_m3_s_pa: npt.ArrayLike,
                     t_up_k: float = T0_K) -> np.float64 | FloatArray:
    """
    Return ``C rho0 sqrt(T0 / T_up)``: the choked mass flow per Pa of upstream pressure.

    :param sonic_conductance_m3_s_pa: sonic conductance C, m^3/(s Pa) (scalar or array).
    :param t_up_k: upstream gas temperature, K.
    :returns: kg/(s Pa) (a numpy scalar for a scalar conductance).
    """
    return np.asarray(sonic_conductance_m3_s_pa, dtype=float) * RHO0_KG_M3 * math.sqrt(
        T0_K / t_up_k)


def orifice_flows(p1_pa: FloatArray, p2_pa: FloatArray, coefficient: FloatArray,
                  critical_ratio: FloatArray, inv_span: FloatArray,
                  linear_ratio: float = LINEAR_RATIO) -> FloatArray:
    """
    Return the ISO 6358 flow from side 1 to side 2 of orifices, arrays in, one array out.

    The equation of the module docstring, and the one place it is written for arrays; the
    plant calls it at every step when many lines flow, so it avoids branches and temporaries:
    the ratio is clipped into ``[b, linear_ratio]`` for the square root (1 when choked) and the
    laminar factor ``min(1, (1 - r) / (1 - linear_ratio))`` does the linearisation.
    :func:`exo_pneumatic.model.orifice.orifice_flow` is the same, operation for operation, for
    floats (the drives' flow model uses it too, so it is in the model layer).

    :param p1_pa: pressure on side 1, Pa absolute (the higher of both > 0).
    :param p2_pa: pressure on side 2, Pa absolute.
    :param coefficient: flow per Pa of upstream pressure, ``C rho0 sqrt(T0 / T_up)`` for kg/s
        (see :func:`flow_coefficient`) or that times any factor (the plant's ``R T dt``).
    :param critical_ratio: critical pressure ratio b, in [0, linear_ratio).
    :param inv_span: ``1 / (1 - b)``.
    :param linear_ratio: ratio above which the flow is linear in the pressure difference.
    :returns: the flow, positive from 1 to 2 (the shape of the inputs broadcast together; the
        coefficient, the ratios and ``inv_span`` must not broadcast the pressures further).
    """
    p_hi = np.maximum(p1_pa, p2_pa)
    ratio = np.minimum(p1_pa, p2_pa)
    ratio /= p_hi
    span = np.maximum(ratio, critical_ratio)
    np.minimum(span, linear_ratio, out=span)
    span -= critical_ratio
    span *= inv_span
    span *= span
    subsonic = np.subtract(1.0, span, out=span)
    np.sqrt(subsonic, out=subsonic)
    laminar = np.subtract(1.0, ratio, out=ratio)
    laminar *= 1.0 / (1.0 - linear_ratio)
    np.minimum(laminar, 1.0, out=laminar)
    flow = np.copysign(p_hi, p1_pa - p2_pa)
    flow *= coefficient
    flow *= subsonic
    flow *= laminar
    return flow


def signed_flow_kg_s(p1_pa: npt.ArrayLike, p2_pa: npt.ArrayLike,
                     coefficient_kg_s_pa: npt.ArrayLike, critical_ratio: npt.ArrayLike,
                     linear_ratio: float = LINEAR_RATIO) -> np.float64 | FloatArray:
    """
    Vectorised ISO 6358 mass flow from side 1 to side 2 (negative when it flows from 2 to 1).

    All inputs broadcast (numpy arrays or floats); :func:`orifice_flows` computes it, with both
    pressures floored at 1e-300 Pa (no flow between two vacua).

    :param p1_pa: pressure on side 1, Pa absolute (>= 0).
    :param p2_pa: pressure on side 2, Pa absolute (>= 0).
    :param coefficient_kg_s_pa: ``C rho0 sqrt(T0 / T_up)`` (see :func:`flow_coefficient`).
    :param critical_ratio: critical pressure ratio b, in [0, linear_ratio).
    :param linear_ratio: ratio above which the flow is linear in the pressure difference.
    :returns: mass flow, kg/s, positive from 1 to 2 (a numpy scalar for scalar inputs).
    """
    p1, p2, coefficient, b = np.broadcast_arrays(
        np.maximum(np.asarray(p1_pa, dtype=float), _P_FLOOR_PA),
        np.maximum(np.asarray(p2_pa, dtype=float), _P_FLOOR_PA),
        np.asarray(coefficient_kg_s_pa, dtype=float), np.asarray(critical_ratio, dtype=float))
    if p1.ndim == 0:  # orifice_flows works in place, on arrays
        return orifice_flows(p1.reshape(1), p2.reshape(1), coefficient.reshape(1),
                             b.reshape(1), 1.0 / (1.0 - b.reshape(1)), linear_ratio)[0]
    return orifice_flows(p1, p2, coefficient, b, 1.0 / (1.0 - b), linear_ratio)


@dataclasses.dataclass(frozen=True)
class Orifice:
    """
    An ISO 6358 orifice (a valve seat, a leak): sonic conductance and critical ratio.

    :param sonic_conductance_m3_s_pa: sonic conductance C, m^3/(s Pa), >= 0 (0: no flow).
    :param critical_ratio: critical pressure ratio b, in [0, 1) (ISO 6358 default 0.3 here,
        a typical value for solenoid valves; 0.528 is the ideal nozzle).
    :param linear_ratio: pressure ratio above which the flow is linearised (see module doc),
        in (b, 1).
    """

    sonic_conductance_m3_s_pa: float
    critical_ratio: float = 0.3
    linear_ratio: float = LINEAR_RATIO

    def __post_init__(self) -> None:
        finite('sonic_conductance_m3_s_pa', self.sonic_conductance_m3_s_pa, minimum=0.0)
        finite('critical_ratio', self.critical_ratio, minimum=0.0, maximum=1.0, open_max=True)
        finite('linear_ratio', self.linear_ratio, minimum=self.critical_ratio, maximum=1.0,
               open_min=True, open_max=True)

    @overload
    def mass_flow_kg_s(self, p_up_pa: float, p_down_pa: float, t_up_k: float = ...) -> float:
        ...

    @overload
    def mass_flow_kg_s(self, p_up_pa: npt.ArrayLike, p_down_pa: npt.ArrayLike,
                       t_up_k: float = ...) -> float | FloatArray:
        ...

    def mass_flow_kg_s(self, p_up_pa: npt.ArrayLike, p_down_pa: npt.ArrayLike,
                       t_up_k: float = T0_K) -> float | FloatArray:
        """
        Return the mass flow from ``p_up_pa`` to ``p_down_pa``, kg/s (arrays broadcast).

        Signed: when ``p_down_pa`` is the higher pressure the flow reverses and is negative
        (then ``t_up_k`` is taken as the temperature of that side too).

        :param p_up_pa: upstream pressure, Pa absolute, >= 0.
        :param p_down_pa: downstream pressure, Pa absolute, >= 0.
        :param t_up_k: upstream gas temperature, K, > 0.
        :returns: mass flow, kg/s (float for scalar inputs, else an array).
        :raises ValueError: on negative or non-finite pressures or a non-positive temperature.
        """
        finite('t_up_k', t_up_k, minimum=0.0, open_min=True)
        p1 = np.asarray(p_up_pa, dtype=float)
        p2 = np.asarray(p_down_pa, dtype=float)
        for name, value in (('p_up_pa', p1), ('p_down_pa', p2)):
            if not np.all(np.isfinite(value)) or np.any(value < 0.0):
                raise ValueError('{} must be finite and >= 0, got {!r}'.format(name, value))
        flow = signed_flow_kg_s(p1, p2, flow_coefficient(self.sonic_conductance_m3_s_pa, t_up_k),
                                self.critical_ratio, self.linear_ratio)
        return float(flow) if flow.ndim == 0 else flow

    @overload
    def flow_kg_s(self, p1_pa: float, p2_pa: float, t_k: float = ...) -> float:
        ...

    @overload
    def flow_kg_s(self, p1_pa: npt.ArrayLike, p2_pa: npt.ArrayLike,
                  t_k: float = ...) -> float | FloatArray:
        ...

    def flow_kg_s(self, p1_pa: npt.ArrayLike, p2_pa: npt.ArrayLike,
                  t_k: float = T0_K) -> float | FloatArray:
        """
        Return the mass flow from side 1 to side 2, kg/s: + from 1 to 2, - from 2 to 1.

        :param p1_pa: pressure on side 1, Pa absolute.
        :param p2_pa: pressure on side 2, Pa absolute.
        :param t_k: gas temperature, K.
        :returns: mass flow, kg/s.
        """
        return self.mass_flow_kg_s(p1_pa, p2_pa, t_k)

    @overload
    def choked_flow_kg_s(self, p_up_pa: float, t_up_k: float = ...) -> float:
        ...

    @overload
    def choked_flow_kg_s(self, p_up_pa: FloatArray, t_up_k: float = ...) -> FloatArray:
        ...

    def choked_flow_kg_s(self, p_up_pa: float | FloatArray,
                         t_up_k: float = T0_K) -> float | FloatArray:
        """
        Return the choked mass flow ``C p_up rho0 sqrt(T0 / T_up)``, kg/s.

        :param p_up_pa: upstream pressure, Pa absolute.
        :param t_up_k: upstream gas temperature, K.
        :returns: mass flow, kg/s.
        """
        return self.sonic_conductance_m3_s_pa * p_up_pa * RHO0_KG_M3 * math.sqrt(T0_K / t_up_k)


__all__ = [
    'ATMOSPHERE', 'CLOSED', 'flow_coefficient', 'LINEAR_RATIO', 'Orifice', 'orifice_flow',
    'orifice_flows', 'RHO0_KG_M3', 'signed_flow_kg_s', 'SUPPLY', 'T0_K', 'VACUUM',
    'validate_code', 'VALVE_NAMES',
]
