"""
Torque and stiffness of the pneumatic drive from its chamber pressures (paper eq. 2-18).

Each line (a, b) is either open to the atmosphere (pressure ``p_atm``, no stiffness, eq. 11,
12, 17, 18) or closed with a pressure ``p0`` trapped at the set position.  A closed chamber
follows ``p V^n = C`` (eq. 3, generalised by the polytropic exponent ``n`` and a dead volume per
line through :attr:`DriveGeometry.column_a_m` / :attr:`DriveGeometry.column_b_m`)::

    p_a = p_a0 (col_a / (col_a - x))^n        (eq. 6)
    p_b = p_b0 (col_b / (col_b + x))^n        (eq. 9)
    Q_p = (p_a - p_b) (s1 + s2) r             (eq. 2, 7, 10)
    K   = dQ_p/dq = K_a + K_b,   K_a = n p_a (s1 + s2) r^2 / (col_a - x),
                                 K_b = n p_b (s1 + s2) r^2 / (col_b + x)

with ``x = q r`` (eq. 13).  Both stiffness terms are magnitudes (>= 0): the paper's printed
eq. 14-16 carry inconsistent signs (eq. 15 and 16 are negative, eq. 14 subtracts them), while
the derivative of eq. 2 with eq. 7 and 10 adds two positive terms.

Every function accepts floats or numpy arrays (broadcast together) and returns a float when all
inputs are scalars; the scalar path is plain float arithmetic.  Invalid inputs raise
``ValueError`` naming the input.  The functions a drive calls every control cycle check valid
Python floats inline first (the same arithmetic as the general path) and leave everything else,
errors included, to the general path.
"""

from __future__ import annotations

import math
from typing import Any
from typing import overload
from typing import TypeAlias

from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
import numpy as np
import numpy.typing as npt

_FAST_TYPES = (float, int, np.float64)
_INF = math.inf

FloatArray: TypeAlias = npt.NDArray[np.float64]
"""An array of floats (float64)."""
FloatOrArray: TypeAlias = float | FloatArray
"""What the functions return: a float when every input is a scalar, else an array."""

# The validators take anything (the errors they raise are part of the API) and the functions'
# scalar fast paths dispatch on type(), which mypy does not narrow on: their implementations
# take these inputs as Any, and @overload states what the callers may pass.


def _as_array(name: str, value: Any) -> FloatArray:
    try:
        if value is None or isinstance(value, (str, bytes)):
            raise TypeError(name)
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError('{} must be a number or an array of numbers, got {!r}'.format(
            name, value)) from None


def _pressure(name: str, value: Any) -> FloatOrArray:
    """Return a validated absolute pressure (float or float array), Pa."""
    if type(value) in _FAST_TYPES:
        if 0.0 <= value < _INF:
            return value
        if value != value or value == _INF:
            raise ValueError('{} must be finite, got {!r}'.format(name, value))
        raise ValueError('{} must be >= 0 Pa (absolute pressure), got {!r}'.format(name, value))
    arr = _as_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise ValueError('{} must be finite, got {!r}'.format(name, value))
    if np.any(arr < 0.0):
        raise ValueError('{} must be >= 0 Pa (absolute pressure), got min {!r}'.format(
            name, float(np.min(arr))))
    return arr


def _deviation(value: Any, geometry: DriveGeometry, name: str = 'x_m') -> FloatOrArray:
    """Return a validated piston deviation strictly inside the stroke, m."""
    lo = geometry.x_min_m
    hi = geometry.x_max_m
    if type(value) in _FAST_TYPES:
        if lo < value < hi:
            return value
        if value != value:
            raise ValueError('{} must be finite, got {!r}'.format(name, value))
        raise ValueError('{} must lie strictly inside the stroke ({}, {}) m, got {!r}'.format(
            name, lo, hi, value))
    arr = _as_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise ValueError('{} must be finite, got {!r}'.format(name, value))
    if np.any(arr <= lo) or np.any(arr >= hi):
        raise ValueError('{} must lie strictly inside the stroke ({}, {}) m, got range '
                         '[{!r}, {!r}]'.format(name, lo, hi, float(np.min(arr)),
                                               float(np.max(arr))))
    return arr


def _valid_scalars(pa_pa: Any, pb_pa: Any, x_m: Any, geometry: DriveGeometry, a_open: bool,
                   b_open: bool) -> bool:
    """
    Return True for Python floats that are valid as they stand (the scalar fast path).

    A valid deviation lies strictly inside the stroke; a valid pressure of a closed line is
    finite and >= 0 (an open line's pressure is not used).
    """
    return (type(x_m) is float and geometry.x_min_m < x_m < geometry.x_max_m
            and (a_open or (type(pa_pa) is float and 0.0 <= pa_pa < _INF))
            and (b_open or (type(pb_pa) is float and 0.0 <= pb_pa < _INF)))


def _out(value: FloatOrArray) -> FloatOrArray:
    """Return a float for a scalar (or 0-d) result, the array otherwise."""
    if type(value) is np.ndarray and value.ndim > 0:
        return value
    return float(value)


def _ratio_a(x: FloatOrArray, geometry: DriveGeometry) -> FloatOrArray:
    col = geometry.column_a_m
    n = geometry.polytropic_n
    if n == 1.0:
        return col / (col - x)
    return (col / (col - x)) ** n


def _ratio_b(x: FloatOrArray, geometry: DriveGeometry) -> FloatOrArray:
    col = geometry.column_b_m
    n = geometry.polytropic_n
    if n == 1.0:
        return col / (col + x)
    return (col / (col + x)) ** n


@overload
def closed_pressure_a_pa(p0_pa: float, x_m: float, geometry: DriveGeometry = ...) -> float:
    ...


@overload
def closed_pressure_a_pa(p0_pa: npt.ArrayLike, x_m: npt.ArrayLike,
                         geometry: DriveGeometry = ...) -> FloatOrArray:
    ...


def closed_pressure_a_pa(p0_pa: Any, x_m: Any,
                         geometry: DriveGeometry = PAPER_GEOMETRY) -> FloatOrArray:
    """
    Return the pressure of closed chamber a after a deviation (eq. 6), Pa absolute.

    :param p0_pa: pressure trapped at the set position, Pa absolute (>= 0).
    :param x_m: piston deviation from the set position, m (chamber a shrinks as x grows).
    :param geometry: the drive geometry.
    :returns: ``p0 (col_a / (col_a - x))^n``.
    :raises ValueError: on a negative or non-finite pressure or x outside the stroke.
    """
    if (type(p0_pa) is float and type(x_m) is float and 0.0 <= p0_pa < _INF
            and geometry.x_min_m < x_m < geometry.x_max_m):
        col = geometry.column_a_m
        n = geometry.polytropic_n
        return p0_pa * (col / (col - x_m) if n == 1.0 else (col / (col - x_m)) ** n)
    p0 = _pressure('p0_pa', p0_pa)
    x = _deviation(x_m, geometry)
    return _out(p0 * _ratio_a(x, geometry))


@overload
def closed_pressure_b_pa(p0_pa: float, x_m: float, geometry: DriveGeometry = ...) -> float:
    ...


@overload
def closed_pressure_b_pa(p0_pa: npt.ArrayLike, x_m: npt.ArrayLike,
                         geometry: DriveGeometry = ...) -> FloatOrArray:
    ...


def closed_pressure_b_pa(p0_pa: Any, x_m: Any,
                         geometry: DriveGeometry = PAPER_GEOMETRY) -> FloatOrArray:
    """
    Return the pressure of closed chamber b after a deviation (eq. 9), Pa absolute.

    :param p0_pa: pressure trapped at the set position, Pa absolute (>= 0).
    :param x_m: piston deviation from the set position, m (chamber b grows as x grows).
    :param geometry: the drive geometry.
    :returns: ``p0 (col_b / (col_b + x))^n``.
    :raises ValueError: on a negative or non-finite pressure or x outside the stroke.
    """
    if (type(p0_pa) is float and type(x_m) is float and 0.0 <= p0_pa < _INF
            and geometry.x_min_m < x_m < geometry.x_max_m):
        col = geometry.column_b_m
        n = geometry.polytropic_n
        return p0_pa * (col / (col + x_m) if n == 1.0 else (col / (col + x_m)) ** n)
    p0 = _pressure('p0_pa', p0_pa)
    x = _deviation(x_m, geometry)
    return _out(p0 * _ratio_b(x, geometry))


@overload
def line_pressures_pa(pa0_pa: float | None, pb0_pa: float | None, x_m: float = ...,
                      geometry: DriveGeometry = ..., a_open: bool = ...,
                      b_open: bool = ...) -> tuple[float, float]:
    ...


@overload
def line_pressures_pa(pa0_pa: npt.ArrayLike | None, pb0_pa: npt.ArrayLike | None,
                      x_m: npt.ArrayLike = ..., geometry: DriveGeometry = ..., a_open: bool = ...,
                      b_open: bool = ...) -> tuple[FloatOrArray, FloatOrArray]:
    ...


def line_pressures_pa(pa0_pa: Any, pb0_pa: Any, x_m: Any = 0.0,
                      geometry: DriveGeometry = PAPER_GEOMETRY, a_open: bool = False,
                      b_open: bool = False) -> tuple[FloatOrArray, FloatOrArray]:
    """
    Return the line pressures ``(p_a, p_b)`` at deviation x, Pa absolute.

    An open line sits at ``p_atm`` (its trapped pressure is ignored and may be ``None``).

    :param pa0_pa: pressure trapped in line a at the set position, Pa absolute.
    :param pb0_pa: pressure trapped in line b at the set position, Pa absolute.
    :param x_m: piston deviation from the set position, m.
    :param geometry: the drive geometry.
    :param a_open: line a open to the atmosphere.
    :param b_open: line b open to the atmosphere.
    :raises ValueError: on invalid pressures or deviation.
    """
    x = _deviation(x_m, geometry)
    if a_open:
        pa = geometry.p_atm_pa + 0.0 * x
    else:
        pa = _pressure('pa0_pa', pa0_pa) * _ratio_a(x, geometry)
    if b_open:
        pb = geometry.p_atm_pa + 0.0 * x
    else:
        pb = _pressure('pb0_pa', pb0_pa) * _ratio_b(x, geometry)
    return _out(pa), _out(pb)


@overload
def torque_nm(pa0_pa: float | None, pb0_pa: float | None, x_m: float = ...,
              geometry: DriveGeometry = ..., a_open: bool = ..., b_open: bool = ...) -> float:
    ...


@overload
def torque_nm(pa0_pa: npt.ArrayLike | None, pb0_pa: npt.ArrayLike | None, x_m: npt.ArrayLike = ...,
              geometry: DriveGeometry = ..., a_open: bool = ...,
              b_open: bool = ...) -> FloatOrArray:
    ...


def torque_nm(pa0_pa: Any, pb0_pa: Any, x_m: Any = 0.0, geometry: DriveGeometry = PAPER_GEOMETRY,
              a_open: bool = False, b_open: bool = False) -> FloatOrArray:
    """
    Return the drive torque ``Q_p = Q_pa - Q_pb`` at deviation x (eq. 2, 7, 10-12), N m.

    ``Q_p`` is the resistive torque: the patient supplies ``Q_p`` to hold the joint; the
    torque the drive exerts on the joint in +q is ``-Q_p``.

    :param pa0_pa: pressure trapped in line a at the set position, Pa absolute (ignored when
        ``a_open``).
    :param pb0_pa: pressure trapped in line b at the set position, Pa absolute (ignored when
        ``b_open``).
    :param x_m: piston deviation ``x = q r`` from the set position, m.
    :param geometry: the drive geometry.
    :param a_open: line a open to the atmosphere (``p_a = p_atm``).
    :param b_open: line b open to the atmosphere (``p_b = p_atm``).
    :raises ValueError: on invalid pressures or deviation.
    """
    if _valid_scalars(pa0_pa, pb0_pa, x_m, geometry, a_open, b_open):
        pa = geometry.p_atm_pa + 0.0 * x_m if a_open else pa0_pa * _ratio_a(x_m, geometry)
        pb = geometry.p_atm_pa + 0.0 * x_m if b_open else pb0_pa * _ratio_b(x_m, geometry)
        return (pa - pb) * geometry.torque_per_pa
    pa, pb = line_pressures_pa(pa0_pa, pb0_pa, x_m, geometry, a_open, b_open)
    return _out((pa - pb) * geometry.torque_per_pa)


@overload
def stiffness_nm_per_rad(pa0_pa: float | None, pb0_pa: float | None, x_m: float = ...,
                         geometry: DriveGeometry = ..., a_open: bool = ...,
                         b_open: bool = ...) -> float:
    ...


@overload
def stiffness_nm_per_rad(pa0_pa: npt.ArrayLike | None, pb0_pa: npt.ArrayLike | None,
                         x_m: npt.ArrayLike = ..., geometry: DriveGeometry = ...,
                         a_open: bool = ..., b_open: bool = ...) -> FloatOrArray:
    ...


def stiffness_nm_per_rad(pa0_pa: Any, pb0_pa: Any, x_m: Any = 0.0,
                         geometry: DriveGeometry = PAPER_GEOMETRY, a_open: bool = False,
                         b_open: bool = False) -> FloatOrArray:
    """
    Return the joint stiffness ``K = dQ_p/dq = K_a + K_b`` at deviation x, N m / rad (>= 0).

    :param pa0_pa: pressure trapped in line a at the set position, Pa absolute (ignored when
        ``a_open``).
    :param pb0_pa: pressure trapped in line b at the set position, Pa absolute (ignored when
        ``b_open``).
    :param x_m: piston deviation ``x = q r`` from the set position, m.
    :param geometry: the drive geometry.
    :param a_open: line a open (``K_a = 0``, eq. 17).
    :param b_open: line b open (``K_b = 0``, eq. 18).
    :raises ValueError: on invalid pressures or deviation.
    """
    if _valid_scalars(pa0_pa, pb0_pa, x_m, geometry, a_open, b_open):
        k = 0.0 * x_m
        if not a_open:
            k = k + pa0_pa * _ratio_a(x_m, geometry) / (geometry.column_a_m - x_m)
        if not b_open:
            k = k + pb0_pa * _ratio_b(x_m, geometry) / (geometry.column_b_m + x_m)
        return k * (geometry.polytropic_n * geometry.torque_per_pa * geometry.reel_radius_m)
    x = _deviation(x_m, geometry)
    k = 0.0 * x
    if not a_open:
        pa = _pressure('pa0_pa', pa0_pa) * _ratio_a(x, geometry)
        k = k + pa / (geometry.column_a_m - x)
    if not b_open:
        pb = _pressure('pb0_pa', pb0_pa) * _ratio_b(x, geometry)
        k = k + pb / (geometry.column_b_m + x)
    return _out(k * (geometry.polytropic_n * geometry.torque_per_pa * geometry.reel_radius_m))


@overload
def torque_at_pressures_nm(pa_pa: float, pb_pa: float, geometry: DriveGeometry = ...) -> float:
    ...


@overload
def torque_at_pressures_nm(pa_pa: npt.ArrayLike, pb_pa: npt.ArrayLike,
                           geometry: DriveGeometry = ...) -> FloatOrArray:
    ...


def torque_at_pressures_nm(pa_pa: Any, pb_pa: Any,
                           geometry: DriveGeometry = PAPER_GEOMETRY) -> FloatOrArray:
    """
    Return ``Q_p = (p_a - p_b) (s1 + s2) r`` from the current line pressures, N m.

    This is what a drive publishes from its pressure sensors; an open line simply reads
    ``p_atm``.

    :param pa_pa: current pressure of line a, Pa absolute.
    :param pb_pa: current pressure of line b, Pa absolute.
    :param geometry: the drive geometry.
    :raises ValueError: on a negative or non-finite pressure.
    """
    if (type(pa_pa) is float and type(pb_pa) is float and 0.0 <= pa_pa < _INF
            and 0.0 <= pb_pa < _INF):
        return (pa_pa - pb_pa) * geometry.torque_per_pa
    pa = _pressure('pa_pa', pa_pa)
    pb = _pressure('pb_pa', pb_pa)
    return _out((pa - pb) * geometry.torque_per_pa)


@overload
def stiffness_at_pressures_nm_per_rad(pa_pa: float | None, pb_pa: float | None, x_m: float = ...,
                                      geometry: DriveGeometry = ..., a_open: bool = ...,
                                      b_open: bool = ...) -> float:
    ...


@overload
def stiffness_at_pressures_nm_per_rad(pa_pa: npt.ArrayLike | None, pb_pa: npt.ArrayLike | None,
                                      x_m: npt.ArrayLike = ..., geometry: DriveGeometry = ...,
                                      a_open: bool = ..., b_open: bool = ...) -> FloatOrArray:
    ...


def stiffness_at_pressures_nm_per_rad(pa_pa: Any, pb_pa: Any, x_m: Any = 0.0,
                                      geometry: DriveGeometry = PAPER_GEOMETRY,
                                      a_open: bool = False,
                                      b_open: bool = False) -> FloatOrArray:
    """
    Return ``K`` from the current line pressures at the current deviation x, N m / rad.

    ``K_a = n p_a (s1 + s2) r^2 / (col_a - x)``, ``K_b = n p_b (s1 + s2) r^2 / (col_b + x)``,
    an open line contributing 0.

    :param pa_pa: current pressure of line a, Pa absolute (ignored when ``a_open``).
    :param pb_pa: current pressure of line b, Pa absolute (ignored when ``b_open``).
    :param x_m: current piston deviation from the set position, m.
    :param geometry: the drive geometry.
    :param a_open: line a open to the atmosphere.
    :param b_open: line b open to the atmosphere.
    :raises ValueError: on invalid pressures or deviation.
    """
    if _valid_scalars(pa_pa, pb_pa, x_m, geometry, a_open, b_open):
        k = 0.0 * x_m
        if not a_open:
            k = k + pa_pa / (geometry.column_a_m - x_m)
        if not b_open:
            k = k + pb_pa / (geometry.column_b_m + x_m)
        return k * (geometry.polytropic_n * geometry.torque_per_pa * geometry.reel_radius_m)
    x = _deviation(x_m, geometry)
    k = 0.0 * x
    if not a_open:
        k = k + _pressure('pa_pa', pa_pa) / (geometry.column_a_m - x)
    if not b_open:
        k = k + _pressure('pb_pa', pb_pa) / (geometry.column_b_m + x)
    return _out(k * (geometry.polytropic_n * geometry.torque_per_pa * geometry.reel_radius_m))


@overload
def trapped_pressures_pa(pa_pa: float, pb_pa: float, x_m: float,
                         geometry: DriveGeometry = ...) -> tuple[float, float]:
    ...


@overload
def trapped_pressures_pa(pa_pa: npt.ArrayLike, pb_pa: npt.ArrayLike, x_m: npt.ArrayLike,
                         geometry: DriveGeometry = ...) -> tuple[FloatOrArray, FloatOrArray]:
    ...


def trapped_pressures_pa(pa_pa: Any, pb_pa: Any, x_m: Any, geometry: DriveGeometry = PAPER_GEOMETRY
                         ) -> tuple[FloatOrArray, FloatOrArray]:
    """
    Return the set-position pressures ``(p_a0, p_b0)`` that give these pressures at x, Pa.

    The inverse of eq. 6 and 9: ``p_a0 = p_a ((col_a - x) / col_a)^n``,
    ``p_b0 = p_b ((col_b + x) / col_b)^n``.

    :param pa_pa: current pressure of closed line a, Pa absolute.
    :param pb_pa: current pressure of closed line b, Pa absolute.
    :param x_m: current piston deviation from the set position, m.
    :param geometry: the drive geometry.
    :raises ValueError: on invalid pressures or deviation.
    """
    pa = _pressure('pa_pa', pa_pa)
    pb = _pressure('pb_pa', pb_pa)
    x = _deviation(x_m, geometry)
    return _out(pa / _ratio_a(x, geometry)), _out(pb / _ratio_b(x, geometry))
