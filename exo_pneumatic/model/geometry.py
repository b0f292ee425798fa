"""
Drive geometry of one joint's pneumatic unit (paper section 2, Figure 2).

Two cylinders are cross-connected so that each chamber line (a, b) acts on the piston area
``s1 + s2``; the pistons drive a reel of radius ``r`` (eq. 13: ``x = q r``).  Chamber a has
length ``X0 - x`` and chamber b ``L - X0 + x`` (eq. 5, 8).  Pressures are absolute, in Pa.

Two generalisations beyond the paper, both off by default so the defaults reproduce it:
``polytropic_n`` (1.0 isothermal as in the paper, 1.4 adiabatic) and a dead volume per line
(piping, end caps), which lengthens the effective air column of that chamber.
"""

from __future__ import annotations

import dataclasses
import functools

from exo_pneumatic.model.checks import finite_fields

P_ATM_PA = 100e3
"""Atmospheric pressure used by the paper, Pa absolute."""

_DERIVED = ('area_m2', 'torque_per_pa', 'column_a_m', 'column_b_m', 'x_min_m', 'x_max_m')


@dataclasses.dataclass(frozen=True)
class DriveGeometry:
    """
    Geometry and gas law of one drive unit; SI units, paper values as defaults.

    :param s1_m2: piston area on one side, m^2 (paper: 804e-6).
    :param s2_m2: piston area on the other side, m^2 (paper: 725e-6).
    :param reel_radius_m: radius r of reel R1, m (paper: 0.032).
    :param length_m: cylinder length L, m (paper: 0.125).
    :param x0_m: piston position X0 at the set position, m (paper: 0.0625).
    :param p_atm_pa: atmospheric pressure, Pa absolute (paper: 100 kPa).
    :param polytropic_n: polytropic exponent n of ``p V^n = C`` (paper eq. 3: 1).
    :param dead_volume_a_m3: dead volume of line a (piping, end caps), m^3 (paper: 0).
    :param dead_volume_b_m3: dead volume of line b, m^3 (paper: 0).
    """

    s1_m2: float = 804e-6
    s2_m2: float = 725e-6
    reel_radius_m: float = 0.032
    length_m: float = 0.125
    x0_m: float = 0.0625
    p_atm_pa: float = P_ATM_PA
    polytropic_n: float = 1.0
    dead_volume_a_m3: float = 0.0
    dead_volume_b_m3: float = 0.0

    def __post_init__(self) -> None:
        finite_fields(self, ('s1_m2', 's2_m2', 'reel_radius_m', 'length_m', 'p_atm_pa'),
                      minimum=0.0, open_min=True)
        finite_fields(self, ('x0_m', 'polytropic_n'))
        finite_fields(self, ('dead_volume_a_m3', 'dead_volume_b_m3'), minimum=0.0)
        if not 0.0 < self.x0_m < self.length_m:
            raise ValueError('x0_m must lie strictly inside (0, length_m={}), got {!r}'.format(
                self.length_m, self.x0_m))
        if not 1.0 <= self.polytropic_n <= 1.67:
            raise ValueError('polytropic_n must be in [1.0, 1.67], got {!r}'.format(
                self.polytropic_n))
        self._derive()

    def _derive(self) -> None:
        # The derived properties are evaluated now, once (the geometry is immutable): every
        # control cycle reads them, and the geometry of a moving set position lives for one
        # cycle only.  Each is then a plain attribute of the instance.
        cls = type(self)
        for name in _DERIVED:
            self.__dict__[name] = getattr(cls, name).func(self)

    @functools.cached_property
    def area_m2(self) -> float:
        """Chamber area ``s1 + s2`` acting for each line, m^2."""
        return self.s1_m2 + self.s2_m2

    @functools.cached_property
    def torque_per_pa(self) -> float:
        """Joint torque per Pa of line pressure, ``(s1 + s2) r``, N m / Pa (eq. 7, 10-12)."""
        return self.area_m2 * self.reel_radius_m

    @functools.cached_property
    def column_a_m(self) -> float:
        """Effective air column of chamber a at the set position, ``X0 + V_dead,a / A``, m."""
        return self.x0_m + self.dead_volume_a_m3 / self.area_m2

    @functools.cached_property
    def column_b_m(self) -> float:
        """Effective air column of chamber b at the set position, ``L - X0 + V_dead,b / A``."""
        return self.length_m - self.x0_m + self.dead_volume_b_m3 / self.area_m2

    @functools.cached_property
    def x_min_m(self) -> float:
        """Smallest piston deviation before chamber b's piston reaches its end, m (< 0)."""
        return -(self.length_m - self.x0_m)

    @functools.cached_property
    def x_max_m(self) -> float:
        """Largest piston deviation before chamber a's piston reaches its end, m (> 0)."""
        return self.x0_m

    def volume_coefficients(self, stroke_centre_rad: float = 0.0
                            ) -> tuple[float, float, float, float]:
        """
        Return ``(slope_a, base_a, slope_b, base_b)``: the chamber volumes ``V = slope q + base``.

        The one definition of the volumes (eq. 5, 8 with the dead volumes): at the piston
        deviation ``x = (q - stroke_centre) r``, ``V_a = A (X0 - x) + V_dead,a`` and
        ``V_b = A (L - X0 + x) + V_dead,b``, ``A = s1 + s2``, written as linear functions of the
        joint angle ``q`` so that the plant evaluates them with two operations per step.

        :param stroke_centre_rad: joint angle at which the piston sits at X0, rad.
        :returns: m^3/rad, m^3, m^3/rad, m^3.
        """
        area = self.area_m2
        slope_a = -area * self.reel_radius_m
        slope_b = area * self.reel_radius_m
        return (slope_a, area * self.column_a_m - slope_a * stroke_centre_rad,
                slope_b, area * self.column_b_m - slope_b * stroke_centre_rad)

    def chamber_volumes_m3(self, position_rad: float,
                           stroke_centre_rad: float = 0.0) -> tuple[float, float]:
        """
        Return the chamber volumes ``(V_a, V_b)`` at a joint angle, m^3 (dead volumes included).

        :param position_rad: joint angle q, rad.
        :param stroke_centre_rad: joint angle at which the piston sits at X0, rad.
        :returns: ``slope q + base`` of :meth:`volume_coefficients` for both lines.
        """
        slope_a, base_a, slope_b, base_b = self.volume_coefficients(stroke_centre_rad)
        return slope_a * position_rad + base_a, slope_b * position_rad + base_b

    def shifted(self, x_set_m: float) -> DriveGeometry:
        """
        Return the geometry seen from a set position ``x_set_m`` off the stroke centre.

        A joint whose chambers are trapped at a piston position ``X0 - x_set`` rather than
        at ``X0`` has chamber lengths ``X0 - x_set`` and ``L - X0 + x_set``: the same model
        with ``x0_m`` replaced.

        :param x_set_m: piston offset of the set position from ``x0_m``, m (``q_set r``).
        :raises ValueError: when the set position lies outside the stroke.
        """
        if x_set_m == 0.0:
            return self
        if not self.x_min_m < x_set_m < self.x_max_m:
            raise ValueError('x_set_m must lie inside the stroke ({}, {}), got {!r}'.format(
                self.x_min_m, self.x_max_m, x_set_m))
        x0 = self.x0_m - x_set_m
        if type(x0) is not float or not 0.0 < x0 < self.length_m:
            return dataclasses.replace(self, x0_m=x0)  # validated (and rejected) as usual
        # Only X0 differs from this validated geometry, and it lies inside (0, L): copy the
        # fields rather than validate them all again (a moving set position shifts it every
        # control cycle).
        shifted = object.__new__(type(self))
        shifted.__dict__.update(self.__dict__)
        shifted.__dict__['x0_m'] = x0
        shifted._derive()
        return shifted


PAPER_GEOMETRY = DriveGeometry()
"""The drive of the paper: s1 = 804 mm^2, s2 = 725 mm^2, r = 32 mm, L = 125 mm, X0 = 62.5 mm."""
