"""
Gravity of the driven segment and the patient's interaction torque (paper eq. 1, 19).

``Q_g(theta) = -m g l cos(theta - horizontal)`` is the resistive torque of gravity (the torque
the patient must supply against it); with the defaults (m = 2 kg, l = 0.25493 m, set position
horizontal) ``Q_g = -5.000 N m`` at ``theta = 0``, the paper's example.  In the low-dynamic
"patient in charge" case eq. 1 reduces to eq. 19: ``Q_h = Q_g + Q_p``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any
from typing import overload
from typing import TypeAlias

from exo_pneumatic.model import chamber
from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
import numpy as np
import numpy.typing as npt

TRANSPARENCY_Q_MAX_RAD = 0.436
"""Half-range of the joint deviation of the paper's Figures 7-9 (``x = 0.014 m``), rad."""

_FAST_TYPES = (float, int, np.float64)

FloatArray: TypeAlias = npt.NDArray[np.float64]
"""An array of floats (float64)."""
FloatOrArray: TypeAlias = float | FloatArray
"""What the methods return: a float for a scalar angle, else an array."""


def _angle(name: str, value: Any) -> tuple[FloatOrArray, bool]:
    if type(value) in _FAST_TYPES:
        if not math.isfinite(value):
            raise ValueError('{} must be finite, got {!r}'.format(name, value))
        return value, True
    try:
        if value is None or isinstance(value, (str, bytes)):
            raise TypeError(name)
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError('{} must be a number or an array of numbers, got {!r}'.format(
            name, value)) from None
    if not np.all(np.isfinite(arr)):
        raise ValueError('{} must be finite, got {!r}'.format(name, value))
    return arr, arr.ndim == 0


@dataclasses.dataclass(frozen=True)
class GravityModel:
    """
    Gravity of one driven segment as seen at its joint.

    :param mass_kg: segment mass m, kg (>= 0).
    :param com_m: distance l of the centre of mass from the joint axis, m (>= 0).
    :param horizontal_rad: joint angle at which the segment is horizontal (largest gravity
        torque), rad.
    :param g_m_s2: gravitational acceleration, m/s^2 (> 0).
    """

    mass_kg: float = 2.0
    com_m: float = 0.25493
    horizontal_rad: float = 0.0
    g_m_s2: float = 9.80665

    def __post_init__(self) -> None:
        finite_fields(self, ('mass_kg', 'com_m'), minimum=0.0)
        finite_fields(self, ('horizontal_rad',))
        finite_fields(self, ('g_m_s2',), minimum=0.0, open_min=True)

    @property
    def peak_torque_nm(self) -> float:
        """Return ``m g l``, the largest gravity torque magnitude, N m."""
        return self.mass_kg * self.g_m_s2 * self.com_m

    @overload
    def torque_nm(self, theta_rad: float) -> float:
        ...

    @overload
    def torque_nm(self, theta_rad: npt.ArrayLike) -> FloatOrArray:
        ...

    def torque_nm(self, theta_rad: npt.ArrayLike) -> FloatOrArray:
        """
        Return the resistive gravity torque ``Q_g = -m g l cos(theta - horizontal)``, N m.

        :param theta_rad: joint angle(s), rad (float or array).
        :raises ValueError: on a non-finite angle.
        """
        theta, scalar = _angle('theta_rad', theta_rad)
        if scalar:
            return -self.peak_torque_nm * math.cos(float(theta) - self.horizontal_rad)
        return -self.peak_torque_nm * np.cos(theta - self.horizontal_rad)

    @overload
    def stiffness_nm_per_rad(self, theta_rad: float) -> float:
        ...

    @overload
    def stiffness_nm_per_rad(self, theta_rad: npt.ArrayLike) -> FloatOrArray:
        ...

    def stiffness_nm_per_rad(self, theta_rad: npt.ArrayLike) -> FloatOrArray:
        """
        Return ``dQ_g/dtheta = m g l sin(theta - horizontal)``, N m / rad (may be negative).

        :param theta_rad: joint angle(s), rad (float or array).
        :raises ValueError: on a non-finite angle.
        """
        theta, scalar = _angle('theta_rad', theta_rad)
        if scalar:
            return self.peak_torque_nm * math.sin(float(theta) - self.horizontal_rad)
        return self.peak_torque_nm * np.sin(theta - self.horizontal_rad)

    @overload
    def compensation_nm(self, theta_rad: float) -> float:
        ...

    @overload
    def compensation_nm(self, theta_rad: npt.ArrayLike) -> FloatOrArray:
        ...

    def compensation_nm(self, theta_rad: npt.ArrayLike) -> FloatOrArray:
        """
        Return the drive torque ``-Q_g`` that cancels gravity at ``theta_rad``, N m.

        :param theta_rad: joint angle(s), rad (float or array).
        :raises ValueError: on a non-finite angle.
        """
        theta, scalar = _angle('theta_rad', theta_rad)
        if scalar:
            return self.peak_torque_nm * math.cos(float(theta) - self.horizontal_rad)
        return self.peak_torque_nm * np.cos(theta - self.horizontal_rad)


DEFAULT_GRAVITY = GravityModel()
"""The paper's example segment: ``Q_g = -5.000 N m`` at the (horizontal) set position."""


@overload
def interaction_torque_nm(q_rad: float, gravity: GravityModel = ..., pa0_pa: float | None = ...,
                          pb0_pa: float | None = ..., theta_set_rad: float = ...,
                          geometry: DriveGeometry = ..., a_open: bool = ...,
                          b_open: bool = ...) -> float:
    ...


@overload
def interaction_torque_nm(q_rad: npt.ArrayLike, gravity: GravityModel = ...,
                          pa0_pa: npt.ArrayLike | None = ..., pb0_pa: npt.ArrayLike | None = ...,
                          theta_set_rad: npt.ArrayLike = ..., geometry: DriveGeometry = ...,
                          a_open: bool = ..., b_open: bool = ...) -> FloatOrArray:
    ...


def interaction_torque_nm(q_rad: npt.ArrayLike, gravity: GravityModel = DEFAULT_GRAVITY,
                          pa0_pa: npt.ArrayLike | None = None,
                          pb0_pa: npt.ArrayLike | None = None,
                          theta_set_rad: npt.ArrayLike = 0.0,
                          geometry: DriveGeometry = PAPER_GEOMETRY, a_open: bool = False,
                          b_open: bool = False) -> FloatOrArray:
    """
    Return the patient's torque ``Q_h = Q_g + Q_p`` (eq. 19) over deviations q, N m.

    The chambers are trapped at the set position ``theta_set_rad``; a deviation q moves the
    pistons by ``x = q r`` (eq. 13) and the segment to ``theta_set + q``.

    :param q_rad: deviation(s) from the set position, rad (float or array).
    :param gravity: the segment's :class:`GravityModel`.
    :param pa0_pa: pressure trapped in line a, Pa absolute (ignored when ``a_open``).
    :param pb0_pa: pressure trapped in line b, Pa absolute (ignored when ``b_open``).
    :param theta_set_rad: joint angle of the set position, rad.
    :param geometry: the drive geometry.
    :param a_open: line a open to the atmosphere.
    :param b_open: line b open to the atmosphere.
    :raises ValueError: on invalid inputs (e.g. q beyond the stroke).
    """
    q, _ = _angle('q_rad', q_rad)
    theta_set, _ = _angle('theta_set_rad', theta_set_rad)
    x = q * geometry.reel_radius_m
    q_p = chamber.torque_nm(pa0_pa, pb0_pa, x, geometry, a_open, b_open)
    q_g = gravity.torque_nm(theta_set + q)
    result = q_g + q_p
    if type(result) is np.ndarray and result.ndim > 0:
        return result
    return float(result)


def transparency(gravity: GravityModel = DEFAULT_GRAVITY, pa0_pa: float | None = None,
                 pb0_pa: float | None = None, theta_set_rad: float = 0.0,
                 geometry: DriveGeometry = PAPER_GEOMETRY, a_open: bool = False,
                 b_open: bool = False, q_max_rad: float = TRANSPARENCY_Q_MAX_RAD,
                 n_points: int = 201) -> dict[str, float]:
    """
    Return the transparency figure of merit of a chamber configuration against gravity.

    ``Q_h`` (eq. 19) is sampled on ``n_points`` equally spaced deviations over
    ``[-q_max_rad, q_max_rad]`` (endpoints included); lower is more transparent.

    :param gravity: the segment's :class:`GravityModel`.
    :param pa0_pa: pressure trapped in line a, Pa absolute (ignored when ``a_open``).
    :param pb0_pa: pressure trapped in line b, Pa absolute (ignored when ``b_open``).
    :param theta_set_rad: joint angle of the set position, rad.
    :param geometry: the drive geometry.
    :param a_open: line a open to the atmosphere.
    :param b_open: line b open to the atmosphere.
    :param q_max_rad: half-range of the deviation, rad (> 0; paper: 0.436).
    :param n_points: number of samples (>= 2).
    :returns: dict with ``rms_nm`` (RMS of ``Q_h``), ``max_abs_nm`` (max ``|Q_h|``),
        ``mean_nm`` (mean ``Q_h``) and ``q_max_rad``.
    :raises ValueError: on invalid inputs.
    """
    if not (isinstance(q_max_rad, (int, float)) and 0.0 < q_max_rad < math.inf):
        raise ValueError('q_max_rad must be a finite number > 0, got {!r}'.format(q_max_rad))
    if isinstance(n_points, bool) or not isinstance(n_points, int) or n_points < 2:
        raise ValueError('n_points must be an integer >= 2, got {!r}'.format(n_points))
    q = np.linspace(-q_max_rad, q_max_rad, n_points)
    q_h = interaction_torque_nm(q, gravity, pa0_pa, pb0_pa, theta_set_rad, geometry, a_open,
                                b_open)
    return {
        'rms_nm': float(np.sqrt(np.mean(q_h * q_h))),
        'max_abs_nm': float(np.max(np.abs(q_h))),
        'mean_nm': float(np.mean(q_h)),
        'q_max_rad': float(q_max_rad),
    }
