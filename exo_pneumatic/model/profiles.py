"""
The pressure profiles A, B and C of the paper (section 3, Figures 3-6), at x = 0.

Ten points per profile, the torque rising from 0 to ``torque_max_nm`` (11.3 N m).  The rule
(paper section 3, made exact):

- Phase 1, points 1-5: the chamber states are fixed and the pressures change linearly between
  the endpoints the paper gives, in 4 equal steps:

  - A: line a open; line b closed, ``p_b`` from ``p_atm`` (100 kPa) to 0.
  - B: line a closed at ``p_atm``; line b closed, ``p_b`` from ``p_atm`` to 0.
  - C: line a closed at 200 kPa; line b closed, ``p_b`` from 200 kPa to ``p_atm``.

  The torque therefore rises linearly from 0 to ``p_atm (s1 + s2) r`` = 4.8928 N m (the
  paper's "5 N m") in every profile.
- Phase 2, points 6-10: the torque rises linearly from the point-5 torque to
  ``torque_max_nm`` at point 10 in 5 equal steps; line a is closed and its pressure ``p_a``
  rises (linearly too):

  - A: line b closed at 0 (full vacuum): ``p_a = Q / c``.
  - B: line b open: ``p_a = p_atm + Q / c``.
  - C: line b closed at 200 kPa: ``p_a = 200 kPa + Q / c``.

  with ``c = (s1 + s2) r`` = 4.8928e-5 N m / Pa.

The least stiffness of every profile is at point 5 (A: 0, B: 2.505, C: 7.515 N m / rad).
"""

from __future__ import annotations

from collections.abc import Iterable
import dataclasses
import math
from typing import overload

from exo_pneumatic.model import chamber
from exo_pneumatic.model.chamber import FloatOrArray
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
import numpy.typing as npt

PROFILE_NAMES = ('A', 'B', 'C')
"""The paper's three profiles."""

TORQUE_MAX_NM = 11.3
"""Torque at point 10 of every profile (paper Figure 6), N m."""

PROFILE_C_HIGH_PA = 200e3
"""The above-atmospheric pressure of profile C, Pa absolute."""

N_POINTS = 10
PHASE1_POINTS = 5


@dataclasses.dataclass(frozen=True)
class ProfilePoint:
    """
    One point of a pressure profile, evaluated at the set position (x = 0).

    :param point: point number, 1..10.
    :param a_open: line a open to the atmosphere.
    :param b_open: line b open to the atmosphere.
    :param pa_pa: pressure of line a, Pa absolute (``p_atm`` when open).
    :param pb_pa: pressure of line b, Pa absolute (``p_atm`` when open).
    :param torque_nm: drive torque ``Q_p``, N m.
    :param stiffness_nm_per_rad: joint stiffness ``K``, N m / rad.
    """

    point: int
    a_open: bool
    b_open: bool
    pa_pa: float
    pb_pa: float
    torque_nm: float
    stiffness_nm_per_rad: float

    @property
    def phase(self) -> int:
        """Return the phase of the profile this point belongs to (1 or 2)."""
        return 1 if self.point <= PHASE1_POINTS else 2

    @overload
    def torque_at_nm(self, x_m: float, geometry: DriveGeometry = ...) -> float:
        ...

    @overload
    def torque_at_nm(self, x_m: npt.ArrayLike, geometry: DriveGeometry = ...) -> FloatOrArray:
        ...

    def torque_at_nm(self, x_m: npt.ArrayLike,
                     geometry: DriveGeometry = PAPER_GEOMETRY) -> FloatOrArray:
        """
        Return ``Q_p`` after a piston deviation from this point (Figure 7), N m.

        :param x_m: piston deviation(s), m.
        :param geometry: the geometry the profile was computed for.
        """
        return chamber.torque_nm(self.pa_pa, self.pb_pa, x_m, geometry, self.a_open,
                                 self.b_open)

    @overload
    def stiffness_at_nm_per_rad(self, x_m: float, geometry: DriveGeometry = ...) -> float:
        ...

    @overload
    def stiffness_at_nm_per_rad(self, x_m: npt.ArrayLike,
                                geometry: DriveGeometry = ...) -> FloatOrArray:
        ...

    def stiffness_at_nm_per_rad(self, x_m: npt.ArrayLike,
                                geometry: DriveGeometry = PAPER_GEOMETRY) -> FloatOrArray:
        """
        Return ``K`` after a piston deviation from this point, N m / rad.

        :param x_m: piston deviation(s), m.
        :param geometry: the geometry the profile was computed for.
        """
        return chamber.stiffness_nm_per_rad(self.pa_pa, self.pb_pa, x_m, geometry, self.a_open,
                                            self.b_open)


def _make_point(point: int, a_open: bool, b_open: bool, pa: float, pb: float,
                geometry: DriveGeometry) -> ProfilePoint:
    p_atm = geometry.p_atm_pa
    pa = p_atm if a_open else pa
    pb = p_atm if b_open else pb
    return ProfilePoint(
        point=point, a_open=a_open, b_open=b_open, pa_pa=float(pa), pb_pa=float(pb),
        torque_nm=chamber.torque_nm(pa, pb, 0.0, geometry, a_open, b_open),
        stiffness_nm_per_rad=chamber.stiffness_nm_per_rad(pa, pb, 0.0, geometry, a_open,
                                                          b_open))


def _phase1(name: str, p_atm: float) -> tuple[bool, float, float, float]:
    """Return (a_open, pa, pb_start, pb_end) of phase 1."""
    if name == 'A':
        return True, p_atm, p_atm, 0.0
    if name == 'B':
        return False, p_atm, p_atm, 0.0
    return False, PROFILE_C_HIGH_PA, PROFILE_C_HIGH_PA, p_atm


def _phase2(name: str, p_atm: float) -> tuple[bool, float, float]:
    """Return (b_open, pb, pa offset so that pa = offset + Q / c) of phase 2."""
    if name == 'A':
        return False, 0.0, 0.0
    if name == 'B':
        return True, p_atm, p_atm
    return False, PROFILE_C_HIGH_PA, PROFILE_C_HIGH_PA


def profile(name: str, geometry: DriveGeometry = PAPER_GEOMETRY,
            torque_max_nm: float = TORQUE_MAX_NM) -> tuple[ProfilePoint, ...]:
    """
    Return the ten points of profile ``name`` (see the module docstring for the rule).

    :param name: ``'A'``, ``'B'`` or ``'C'`` (case-insensitive).
    :param geometry: the drive geometry (the torque and stiffness depend on it).
    :param torque_max_nm: torque at point 10, N m (>= the point-5 torque).
    :returns: tuple of 10 :class:`ProfilePoint`, points 1..10.
    :raises ValueError: on an unknown name or an invalid ``torque_max_nm``.
    """
    key = name.upper() if isinstance(name, str) else name
    if key not in PROFILE_NAMES:
        raise ValueError('name must be one of {}, got {!r}'.format(PROFILE_NAMES, name))
    if isinstance(torque_max_nm, bool) or not isinstance(torque_max_nm, (int, float)) or \
            not math.isfinite(torque_max_nm):
        raise ValueError('torque_max_nm must be a finite number, got {!r}'.format(
            torque_max_nm))
    p_atm = geometry.p_atm_pa
    c = geometry.torque_per_pa
    points = []
    a_open, pa1, pb_start, pb_end = _phase1(key, p_atm)
    for i in range(PHASE1_POINTS):
        pb = pb_start + (pb_end - pb_start) * i / (PHASE1_POINTS - 1)
        points.append(_make_point(i + 1, a_open, False, pa1, pb, geometry))
    q5 = points[-1].torque_nm
    if torque_max_nm < q5:
        raise ValueError('torque_max_nm must be >= the point-5 torque {:.4f} N m, got {!r}'
                         .format(q5, torque_max_nm))
    b_open, pb2, pa_offset = _phase2(key, p_atm)
    n2 = N_POINTS - PHASE1_POINTS
    for k in range(1, n2 + 1):
        q = torque_max_nm if k == n2 else q5 + (torque_max_nm - q5) * k / n2
        points.append(_make_point(PHASE1_POINTS + k, False, b_open, pa_offset + q / c, pb2,
                                  geometry))
    return tuple(points)


def all_profiles(geometry: DriveGeometry = PAPER_GEOMETRY, torque_max_nm: float = TORQUE_MAX_NM
                 ) -> dict[str, tuple[ProfilePoint, ...]]:
    """
    Return ``{'A': profile('A'), 'B': ..., 'C': ...}``.

    :param geometry: the drive geometry.
    :param torque_max_nm: torque at point 10, N m.
    """
    return {name: profile(name, geometry, torque_max_nm) for name in PROFILE_NAMES}


def min_stiffness_point(points: Iterable[ProfilePoint]) -> ProfilePoint:
    """
    Return the point of least stiffness of a profile (the first one on a tie).

    :param points: a profile, as returned by :func:`profile`.
    """
    return min(points, key=lambda p: p.stiffness_nm_per_rad)
