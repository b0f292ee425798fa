"""
Inverse drive model: the chamber configuration giving a torque and a stiffness (beyond paper).

At the set position (x = 0), with ``c = (s1 + s2) r``, ``k = n c r`` and the air columns
``col_a``, ``col_b``, a torque ``Q`` needs ``p_a - p_b = Q / c`` and four families of
configuration remain:

- both lines open: ``Q = 0``, ``K = 0``;
- a open, b closed: ``p_b = p_atm - Q / c``, ``K = k p_b / col_b``;
- a closed, b open: ``p_a = p_atm + Q / c``, ``K = k p_a / col_a``;
- both closed: ``p_a = p_b + Q / c`` with ``p_b`` anywhere in its feasible interval, ``K``
  rising linearly with ``p_b`` (``K = k (p_a / col_a + p_b / col_b)``).

Every closed pressure must lie in ``[p_floor_pa, p_ceil_pa]`` (vacuum floor, supply ceiling).
:func:`solve` returns the configuration with ``Q`` exact and the stiffness nearest the
request (``K* = 0`` asks for the least), preferring fewer closed lines on a tie.  Pure float
arithmetic: cheap enough for a control loop.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TypeAlias

from exo_pneumatic.model import chamber
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
import numpy as np
import numpy.typing as npt

DEFAULT_FLOOR_PA = 0.0
"""Default vacuum floor, Pa absolute (full vacuum)."""

DEFAULT_CEIL_PA = 600e3
"""Default supply ceiling, Pa absolute."""

_TIE_NM_PER_RAD = 1e-9
_REL_SLACK = 1e-12

_Family: TypeAlias = tuple[bool, bool, float, float]
"""``(a_open, b_open, pb_lo, pb_hi)``: one family of configurations (see :func:`_candidates`)."""


class InfeasibleTorqueError(ValueError):
    """
    The requested torque lies outside what the pressure limits allow.

    :param torque_nm: the requested torque, N m.
    :param q_min_nm: the least feasible torque, N m.
    :param q_max_nm: the largest feasible torque, N m.
    :param p_floor_pa: the vacuum floor, Pa absolute.
    :param p_ceil_pa: the supply ceiling, Pa absolute.
    """

    def __init__(self, torque_nm: float, q_min_nm: float, q_max_nm: float, p_floor_pa: float,
                 p_ceil_pa: float) -> None:
        self.torque_nm = torque_nm
        self.q_min_nm = q_min_nm
        self.q_max_nm = q_max_nm
        super().__init__(
            'torque_nm={:g} N m is infeasible: the feasible torque range is [{:.4f}, {:.4f}] N m '
            'for p_floor_pa={:g}, p_ceil_pa={:g}'.format(
                torque_nm, q_min_nm, q_max_nm, p_floor_pa, p_ceil_pa))


@dataclasses.dataclass(frozen=True)
class ChamberConfig:
    """
    A chamber configuration at the set position and what it gives there.

    :param a_open: line a open to the atmosphere.
    :param pa0_pa: pressure to trap in line a, Pa absolute (``p_atm`` when open).
    :param b_open: line b open to the atmosphere.
    :param pb0_pa: pressure to trap in line b, Pa absolute (``p_atm`` when open).
    :param torque_nm: the torque ``Q_p`` at x = 0, N m.
    :param stiffness_nm_per_rad: the stiffness ``K`` at x = 0, N m / rad.
    """

    a_open: bool
    pa0_pa: float
    b_open: bool
    pb0_pa: float
    torque_nm: float
    stiffness_nm_per_rad: float

    @property
    def closed_lines(self) -> int:
        """Return the number of closed lines (0, 1 or 2)."""
        return (not self.a_open) + (not self.b_open)


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError('{} must be a number, got {!r}'.format(name, value))
    value = float(value)
    if not math.isfinite(value):
        raise ValueError('{} must be finite, got {!r}'.format(name, value))
    return value


def _limits(geometry: DriveGeometry, p_floor_pa: float, p_ceil_pa: float) -> tuple[float, float]:
    floor = _number('p_floor_pa', p_floor_pa)
    ceil = _number('p_ceil_pa', p_ceil_pa)
    p_atm = geometry.p_atm_pa
    if floor < 0.0:
        raise ValueError('p_floor_pa must be >= 0 Pa (absolute), got {!r}'.format(floor))
    if ceil <= floor:
        raise ValueError('p_ceil_pa must be > p_floor_pa={!r}, got {!r}'.format(floor, ceil))
    if floor > p_atm:
        raise ValueError('p_floor_pa must be <= p_atm={!r} Pa, got {!r}'.format(p_atm, floor))
    if ceil < p_atm:
        raise ValueError('p_ceil_pa must be >= p_atm={!r} Pa, got {!r}'.format(p_atm, ceil))
    return floor, ceil


def _clip(value: float, lo: float, hi: float) -> float:
    return lo if value < lo else hi if value > hi else value


def torque_range_nm(geometry: DriveGeometry = PAPER_GEOMETRY,
                    p_floor_pa: float = DEFAULT_FLOOR_PA,
                    p_ceil_pa: float = DEFAULT_CEIL_PA) -> tuple[float, float]:
    """
    Return the feasible torque range ``(q_min, q_max)`` at the set position, N m.

    ``q_max = (p_ceil - p_floor) (s1 + s2) r`` (a at the ceiling, b at the floor) and
    ``q_min = -q_max``.

    :param geometry: the drive geometry.
    :param p_floor_pa: vacuum floor, Pa absolute (0 <= floor <= p_atm).
    :param p_ceil_pa: supply ceiling, Pa absolute (>= p_atm, > floor).
    :raises ValueError: on invalid limits.
    """
    floor, ceil = _limits(geometry, p_floor_pa, p_ceil_pa)
    q_max = (ceil - floor) * geometry.torque_per_pa
    return -q_max, q_max


def _candidates(torque: float, geometry: DriveGeometry, floor: float, ceil: float
                ) -> list[_Family]:
    """
    Return the feasible families for ``torque`` at x = 0.

    Each entry is ``(a_open, b_open, pb_lo, pb_hi)``: for one closed line the interval of its
    pressure is a single point (``pb`` stands for the closed line's pressure), for both closed
    it is the interval of ``p_b``.
    """
    c = geometry.torque_per_pa
    p_atm = geometry.p_atm_pa
    d = torque / c
    slack = _REL_SLACK * ceil
    out = []
    if torque == 0.0:
        out.append((True, True, p_atm, p_atm))
    pb = p_atm - d
    if floor - slack <= pb <= ceil + slack:
        pb = _clip(pb, floor, ceil)
        out.append((True, False, pb, pb))
    pa = p_atm + d
    if floor - slack <= pa <= ceil + slack:
        pa = _clip(pa, floor, ceil)
        out.append((False, True, pa, pa))
    lo = max(floor, floor - d)
    hi = min(ceil, ceil - d)
    if lo <= hi + slack:
        out.append((False, False, lo, max(lo, hi)))
    return out


def _config(a_open: bool, b_open: bool, p_closed_or_pb: float, torque: float,
            geometry: DriveGeometry, floor: float, ceil: float) -> ChamberConfig:
    p_atm = geometry.p_atm_pa
    if a_open and b_open:
        pa, pb = p_atm, p_atm
    elif a_open:
        pa, pb = p_atm, p_closed_or_pb
    elif b_open:
        pa, pb = p_closed_or_pb, p_atm
    else:
        pb = p_closed_or_pb
        pa = _clip(pb + torque / geometry.torque_per_pa, floor, ceil)
    return ChamberConfig(
        a_open=a_open, pa0_pa=pa, b_open=b_open, pb0_pa=pb,
        torque_nm=chamber.torque_nm(pa, pb, 0.0, geometry, a_open, b_open),
        stiffness_nm_per_rad=chamber.stiffness_nm_per_rad(pa, pb, 0.0, geometry, a_open,
                                                          b_open))


def _feasible(torque_nm: float, geometry: DriveGeometry, p_floor_pa: float, p_ceil_pa: float
              ) -> tuple[float, float, float, list[_Family]]:
    floor, ceil = _limits(geometry, p_floor_pa, p_ceil_pa)
    torque = _number('torque_nm', torque_nm)
    q_max = (ceil - floor) * geometry.torque_per_pa
    families = _candidates(torque, geometry, floor, ceil)
    if abs(torque) > q_max * (1.0 + _REL_SLACK) or not families:
        raise InfeasibleTorqueError(torque, -q_max, q_max, floor, ceil)
    return torque, floor, ceil, families


def _family_stiffness(family: _Family, torque: float, geometry: DriveGeometry
                      ) -> tuple[float, float]:
    """Return ``(k_lo, k_hi)`` of a family at the ends of its pressure interval."""
    a_open, b_open, lo, hi = family
    k = geometry.polytropic_n * geometry.torque_per_pa * geometry.reel_radius_m
    if a_open and b_open:
        return 0.0, 0.0
    if a_open:
        return k * lo / geometry.column_b_m, k * hi / geometry.column_b_m
    if b_open:
        return k * lo / geometry.column_a_m, k * hi / geometry.column_a_m
    d = torque / geometry.torque_per_pa
    return (k * ((lo + d) / geometry.column_a_m + lo / geometry.column_b_m),
            k * ((hi + d) / geometry.column_a_m + hi / geometry.column_b_m))


def stiffness_range_nm_per_rad(torque_nm: float, geometry: DriveGeometry = PAPER_GEOMETRY,
                               p_floor_pa: float = DEFAULT_FLOOR_PA,
                               p_ceil_pa: float = DEFAULT_CEIL_PA) -> tuple[float, float]:
    """
    Return ``(k_min, k_max)`` over every feasible configuration giving ``torque_nm``.

    The achievable set is the union of up to three points and one interval, so not every
    value in between is reachable (e.g. just above ``(p_atm - p_floor) c`` the least stiffness
    jumps up, when line a can no longer stay open).

    :param torque_nm: the torque at the set position, N m.
    :param geometry: the drive geometry.
    :param p_floor_pa: vacuum floor, Pa absolute.
    :param p_ceil_pa: supply ceiling, Pa absolute.
    :raises InfeasibleTorqueError: when the torque is outside :func:`torque_range_nm`.
    :raises ValueError: on invalid inputs.
    """
    torque, _, _, families = _feasible(torque_nm, geometry, p_floor_pa, p_ceil_pa)
    ks = [k for family in families for k in _family_stiffness(family, torque, geometry)]
    return min(ks), max(ks)


def solve(torque_nm: float, stiffness_nm_per_rad: float = 0.0,
          geometry: DriveGeometry = PAPER_GEOMETRY, p_floor_pa: float = DEFAULT_FLOOR_PA,
          p_ceil_pa: float = DEFAULT_CEIL_PA) -> ChamberConfig:
    """
    Return the configuration giving ``torque_nm`` exactly and the stiffness nearest the request.

    Candidates (module docstring) are compared by ``|K - K*|``; a tie (within 1e-9 N m/rad)
    goes to the one with fewer closed lines.

    :param torque_nm: the torque Q* at the set position, N m.
    :param stiffness_nm_per_rad: the desired stiffness K* >= 0, N m / rad (0: the least).
    :param geometry: the drive geometry.
    :param p_floor_pa: vacuum floor, Pa absolute (0 <= floor <= p_atm).
    :param p_ceil_pa: supply ceiling, Pa absolute (>= p_atm, > floor).
    :returns: a :class:`ChamberConfig`.
    :raises InfeasibleTorqueError: when Q* is outside :func:`torque_range_nm`.
    :raises ValueError: on a non-finite input, a negative K* or invalid limits.
    """
    k_star = _number('stiffness_nm_per_rad', stiffness_nm_per_rad)
    if k_star < 0.0:
        raise ValueError('stiffness_nm_per_rad must be >= 0, got {!r}'.format(k_star))
    torque, floor, ceil, families = _feasible(torque_nm, geometry, p_floor_pa, p_ceil_pa)
    best = None
    best_err = math.inf
    for family in families:  # ordered by the number of closed lines
        a_open, b_open, lo, hi = family
        if a_open or b_open or hi == lo:
            p = lo
        else:
            k_lo, k_hi = _family_stiffness(family, torque, geometry)
            p = lo + (hi - lo) * _clip((k_star - k_lo) / (k_hi - k_lo), 0.0, 1.0)
        config = _config(a_open, b_open, p, torque, geometry, floor, ceil)
        err = abs(config.stiffness_nm_per_rad - k_star)
        if err < best_err - _TIE_NM_PER_RAD:
            best, best_err = config, err
    # _feasible returns at least one family and the first one always beats inf: never None
    return best  # type: ignore[return-value]


def envelope(geometry: DriveGeometry = PAPER_GEOMETRY, p_floor_pa: float = DEFAULT_FLOOR_PA,
             p_ceil_pa: float = DEFAULT_CEIL_PA,
             n_points: int = 121) -> dict[str, npt.NDArray[np.float64]]:
    """
    Return the achievable (torque, stiffness) envelope at the set position, as arrays.

    :param geometry: the drive geometry.
    :param p_floor_pa: vacuum floor, Pa absolute.
    :param p_ceil_pa: supply ceiling, Pa absolute.
    :param n_points: number of torques, equally spaced over :func:`torque_range_nm` (>= 2).
    :returns: dict of numpy arrays ``torque_nm``, ``stiffness_min_nm_per_rad`` and
        ``stiffness_max_nm_per_rad``.
    :raises ValueError: on invalid inputs.
    """
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 2:
        raise ValueError('n_points must be an integer >= 2, got {!r}'.format(n_points))
    q_min, q_max = torque_range_nm(geometry, p_floor_pa, p_ceil_pa)
    torques = np.linspace(q_min, q_max, n_points)
    if n_points % 2:
        torques[n_points // 2] = 0.0
    k_min = np.empty(n_points)
    k_max = np.empty(n_points)
    for i, q in enumerate(torques):
        k_min[i], k_max[i] = stiffness_range_nm_per_rad(float(q), geometry, p_floor_pa,
                                                        p_ceil_pa)
    return {'torque_nm': torques, 'stiffness_min_nm_per_rad': k_min,
            'stiffness_max_nm_per_rad': k_max}
