"""
The ISO 6358 flow of one orifice, in plain floats: the plant's valves and the drives' model.

ISO 6358 gives the mass flow through a valve seat of sonic conductance ``C`` and critical
pressure ratio ``b`` from the upstream and downstream pressures, ``r = p_down / p_up``:
choked (``r <= b``) ``m = C p_up rho0 sqrt(T0 / T_up)``, subsonic
``m = C p_up rho0 sqrt(T0 / T_up) sqrt(1 - ((r - b) / (1 - b))^2)``, linearised above
:data:`LINEAR_RATIO` (see :mod:`exo_pneumatic.plant.valves`, which holds the array form, the
orifices and the reference density).  The simulated plant integrates it; a drive uses its
shape to learn how fast each of its valves moves a line (:mod:`exo_pneumatic.control`).
"""

from __future__ import annotations

import math

LINEAR_RATIO = 0.999
"""Pressure ratio above which the orifice flow is linearised (laminar form)."""
_LAMINAR = 1.0 / (1.0 - LINEAR_RATIO)


def orifice_flow(p1_pa: float, p2_pa: float, coefficient: float, critical_ratio: float,
                 inv_span: float) -> float:
    """
    Return the ISO 6358 flow from side 1 to side 2 of one orifice, in plain floats.

    :func:`exo_pneumatic.plant.valves.orifice_flows` for floats at the default linear ratio,
    operation for operation (so both give the same result to the bit): the plant's step when
    few lines flow, and the shape of a valve's flow the drives learn
    (:func:`exo_pneumatic.control.command_path.flow_shape`).

    :param p1_pa: pressure on side 1, Pa absolute.
    :param p2_pa: pressure on side 2, Pa absolute (the higher of both > 0).
    :param coefficient: flow per Pa of upstream pressure (0: no flow).
    :param critical_ratio: critical pressure ratio b.
    :param inv_span: ``1 / (1 - b)``.
    :returns: the flow, positive from 1 to 2.
    """
    if p1_pa >= p2_pa:
        p_hi, ratio = p1_pa, p2_pa / p1_pa
    else:
        p_hi, ratio = p2_pa, p1_pa / p2_pa
    span = ratio if ratio > critical_ratio else critical_ratio
    if span > LINEAR_RATIO:
        span = LINEAR_RATIO
    span = (span - critical_ratio) * inv_span
    subsonic = math.sqrt(1.0 - span * span)
    laminar = (1.0 - ratio) * _LAMINAR
    if laminar > 1.0:
        laminar = 1.0
    return math.copysign(p_hi, p1_pa - p2_pa) * coefficient * subsonic * laminar
