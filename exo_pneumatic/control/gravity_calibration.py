"""
Gravity calibration without ROS: the set points, the settle detection and the fit.

A joint held at rest by its drive carries its segment's gravity with the pneumatic torque
alone (``Q_p + Q_g = 0`` up to friction, eq. 19 without the patient), so the static torque
read from the line pressures at several angles gives the gravity model of
:mod:`exo_pneumatic.model.gravity`:

``Q_p(theta) = m g l cos(theta - horizontal) = a cos(theta) + b sin(theta)``

with ``a = m g l cos(horizontal)`` and ``b = m g l sin(horizontal)``: a linear least-squares
problem on the basis ``(cos theta, sin theta)`` (:func:`fit_gravity`).  Each set point is
approached from both sides (:func:`approach_sequence`), so a Coulomb friction torque enters
the data once with each sign and averages out of the fit; what remains of it is the residual.

:class:`SettleDetector` decides when a joint has come to rest: its position stayed within a
band for a time (on the stamps of the measurements, so it works in lockstep and in real
time), or it gives up after a timeout.
"""

from __future__ import annotations

from collections import deque
import dataclasses
import math

from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.joints import G_M_S2
import numpy as np
import numpy.typing as npt

MIN_POINTS = 4
"""Fewest samples a fit takes (two unknowns, and a residual that means something)."""

MIN_SPAN_RAD = 0.1
"""Smallest spread of the sampled angles a fit takes, rad (J1, J2 span 0.26 rad)."""


class CalibrationError(ValueError):
    """A calibration that cannot give a trustworthy gravity model (nothing is written)."""


@dataclasses.dataclass(frozen=True)
class GravityFit:
    """
    The gravity model fitted to one joint's static torques.

    :param peak_torque_nm: ``m g l``, the gravity torque amplitude, N m (>= 0).
    :param horizontal_rad: joint angle at which the segment is horizontal, rad, in (-pi, pi].
    :param residual_rms_nm: RMS of the measured minus the fitted torque, N m.
    :param residual_max_nm: largest magnitude of that difference, N m.
    :param points: number of samples fitted.
    :param span_rad: spread of the sampled angles, rad.
    """

    peak_torque_nm: float
    horizontal_rad: float
    residual_rms_nm: float
    residual_max_nm: float
    points: int
    span_rad: float

    def mass_kg(self, com_m: float, g_m_s2: float = G_M_S2) -> float:
        """
        Return the segment mass ``m = peak / (g l)`` for the drive's centre-of-mass distance.

        :param com_m: ``l``, the ``com_m`` the drive uses, m (> 0).
        :param g_m_s2: gravitational acceleration, m/s^2.
        :raises ValueError: for a non-positive or non-finite ``com_m``.
        """
        if not (math.isfinite(com_m) and com_m > 0.0):
            raise ValueError('com_m must be finite and > 0, got {!r}'.format(com_m))
        return self.peak_torque_nm / (g_m_s2 * com_m)

    def compensation_nm(self, theta_rad: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Return the fitted ``m g l cos(theta - horizontal)`` at ``theta_rad``, N m."""
        theta = np.asarray(theta_rad, dtype=float)
        return self.peak_torque_nm * np.cos(theta - self.horizontal_rad)


def fit_gravity(theta_rad: npt.ArrayLike, torque_nm: npt.ArrayLike,
                max_residual_nm: float = 0.1, min_points: int = MIN_POINTS,
                min_span_rad: float = MIN_SPAN_RAD) -> GravityFit:
    """
    Fit ``torque = m g l cos(theta - horizontal)`` by linear least squares.

    :param theta_rad: joint angles at rest, rad.
    :param torque_nm: the static pneumatic torques measured there, N m (the drive's
        compensation: ``-Q_g``).
    :param max_residual_nm: the largest RMS residual accepted, N m (> 0).
    :param min_points: the fewest samples accepted (>= 3).
    :param min_span_rad: the smallest spread of the angles accepted, rad (> 0).
    :returns: the :class:`GravityFit`.
    :raises CalibrationError: on mismatched or non-finite data, too few samples, angles too
        close together, or a residual above ``max_residual_nm``.
    """
    if not (math.isfinite(max_residual_nm) and max_residual_nm > 0.0):
        raise ValueError('max_residual_nm must be finite and > 0, got {!r}'.format(
            max_residual_nm))
    if min_points < 3:
        raise ValueError('min_points must be >= 3, got {!r}'.format(min_points))
    theta = np.asarray(theta_rad, dtype=float).ravel()
    torque = np.asarray(torque_nm, dtype=float).ravel()
    if theta.shape != torque.shape:
        raise CalibrationError('{} angles but {} torques'.format(theta.size, torque.size))
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(torque))):
        raise CalibrationError('the samples hold non-finite values')
    if theta.size < min_points:
        raise CalibrationError('too few points: {} (at least {})'.format(
            theta.size, min_points))
    span = float(np.ptp(theta))
    if span < min_span_rad:
        raise CalibrationError('the angles span {:.3f} rad, less than {:.3f} rad: the fit '
                               'cannot tell amplitude from offset'.format(span, min_span_rad))
    basis = np.column_stack((np.cos(theta), np.sin(theta)))
    (a, b), *_ = np.linalg.lstsq(basis, torque, rcond=None)
    residual = torque - basis @ np.array([a, b])
    fit = GravityFit(peak_torque_nm=float(math.hypot(a, b)),
                     horizontal_rad=float(math.atan2(b, a)),
                     residual_rms_nm=float(np.sqrt(np.mean(residual * residual))),
                     residual_max_nm=float(np.max(np.abs(residual))),
                     points=int(theta.size), span_rad=span)
    if fit.residual_rms_nm > max_residual_nm:
        raise CalibrationError('the fit does not explain the data: RMS residual {:.3f} N m '
                               '(largest {:.3f} N m) above {:.3f} N m'.format(
                                   fit.residual_rms_nm, fit.residual_max_nm, max_residual_nm))
    return fit


def set_points(lower_rad: float, upper_rad: float, count: int,
               margin_rad: float) -> list[float]:
    """
    Return ``count`` evenly spaced set points across a range, ``margin_rad`` from its ends.

    :param lower_rad: lower end of the range of motion, rad.
    :param upper_rad: upper end, rad (> lower).
    :param count: number of set points (>= 2).
    :param margin_rad: distance kept from each end, rad (>= 0, less than half the range).
    :raises ValueError: on an empty range, too few points or too wide a margin.
    """
    if not (math.isfinite(lower_rad) and math.isfinite(upper_rad) and lower_rad < upper_rad):
        raise ValueError('need a finite range lower < upper, got [{!r}, {!r}]'.format(
            lower_rad, upper_rad))
    if count < 2:
        raise ValueError('need at least 2 set points, got {!r}'.format(count))
    if not (math.isfinite(margin_rad) and 0.0 <= 2.0 * margin_rad < upper_rad - lower_rad):
        raise ValueError('margin {!r} rad leaves nothing of the range [{:.3f}, {:.3f}]'.format(
            margin_rad, lower_rad, upper_rad))
    return [float(v) for v in np.linspace(lower_rad + margin_rad, upper_rad - margin_rad,
                                          count)]


def approach_sequence(points_rad: list[float], approach_rad: float, lower_rad: float,
                      upper_rad: float) -> list[tuple[float, float]]:
    """
    Return the moves ``(via, set point)``: every set point from below, then from above.

    The joint goes to ``via`` first (``approach_rad`` below, then above the set point, kept
    inside the range), then to the set point, where it is sampled.

    :param points_rad: the set points, rad.
    :param approach_rad: how far beyond a set point the approach starts, rad (> 0).
    :param lower_rad: lower end of the range, rad.
    :param upper_rad: upper end of the range, rad.
    :raises ValueError: for a non-positive ``approach_rad``.
    """
    if not (math.isfinite(approach_rad) and approach_rad > 0.0):
        raise ValueError('approach_rad must be finite and > 0, got {!r}'.format(approach_rad))
    moves = []
    for point in points_rad:
        for side in (-1.0, 1.0):
            via = min(max(point + side * approach_rad, lower_rad), upper_rad)
            moves.append((via, point))
    return moves


@dataclasses.dataclass(frozen=True)
class SettleConfig:
    """
    When a joint counts as settled.

    :param tolerance_rad: the position must stay within a band this wide, rad (> 0) ...
    :param window_s: ... for this long (measurement time), s (> 0) ...
    :param smoothing_s: ... the positions averaged over consecutive stretches this long (an
        encoder's noise and steps are no motion), s (> 0).
    :param timeout_s: give up after this long without settling (from the first sample), s
        (> window).
    """

    tolerance_rad: float = 0.003
    window_s: float = 1.0
    timeout_s: float = 15.0
    smoothing_s: float = 0.05

    def __post_init__(self) -> None:
        finite_fields(self, ('tolerance_rad', 'window_s', 'timeout_s', 'smoothing_s'),
                      minimum=0.0, open_min=True)
        if not self.timeout_s > self.window_s:
            raise ValueError('timeout_s ({}) must be longer than window_s ({})'.format(
                self.timeout_s, self.window_s))


@dataclasses.dataclass(frozen=True)
class RestSample:
    """
    A joint at rest: the means over the settle window.

    :param position_rad: mean joint angle, rad.
    :param torque_nm: mean static pneumatic torque, N m.
    :param torque_spread_nm: largest minus smallest torque in the window, N m.
    :param settle_time_s: measurement time from the start of the wait to the rest, s.
    """

    position_rad: float
    torque_nm: float
    torque_spread_nm: float
    settle_time_s: float


class SettleDetector:
    """
    Feed it ``(time, position, torque)`` samples; it says when the joint is at rest.

    The joint is at rest once its position, averaged over stretches of ``smoothing_s``, has
    stayed within ``tolerance_rad`` (largest minus smallest average) over the last
    ``window_s`` of samples; it has timed out when ``timeout_s`` has passed since the first
    sample without that.

    :param config: the :class:`SettleConfig`.
    """

    def __init__(self, config: SettleConfig = SettleConfig()) -> None:
        self.config = config
        self._samples: deque[tuple[float, float, float]] = deque()
        self._start_s: float | None = None
        self.rest: RestSample | None = None

    def add(self, time_s: float, position_rad: float, torque_nm: float) -> RestSample | None:
        """
        Take one sample; return the :class:`RestSample` once settled, else None.

        :param time_s: the sample's time (its stamp), s.
        :param position_rad: joint angle, rad.
        :param torque_nm: static pneumatic torque, N m.
        """
        if self.rest is not None:
            return self.rest
        if not (math.isfinite(time_s) and math.isfinite(position_rad)
                and math.isfinite(torque_nm)):
            return None
        if self._start_s is None:
            self._start_s = time_s
        samples = self._samples
        samples.append((time_s, position_rad, torque_nm))
        window = self.config.window_s
        while len(samples) > 1 and samples[1][0] <= time_s - window:
            samples.popleft()
        if time_s - samples[0][0] < window - 1e-9:
            return None
        positions = [s[1] for s in samples]
        if self._band(samples) > self.config.tolerance_rad:
            return None
        torques = [s[2] for s in samples]
        self.rest = RestSample(position_rad=float(np.mean(positions)),
                               torque_nm=float(np.mean(torques)),
                               torque_spread_nm=max(torques) - min(torques),
                               settle_time_s=time_s - self._start_s)
        return self.rest

    def timed_out(self, time_s: float) -> bool:
        """Return True when ``timeout_s`` has passed since the first sample, unsettled."""
        return (self.rest is None and self._start_s is not None
                and time_s - self._start_s > self.config.timeout_s)

    @property
    def started_s(self) -> float | None:
        """Return the time of the first sample, s (None before it)."""
        return self._start_s

    @property
    def band_rad(self) -> float:
        """Return the position band (largest minus smallest) of the current window, rad."""
        if not self._samples:
            return math.nan
        return self._band(self._samples)

    def _band(self, samples: deque[tuple[float, float, float]]) -> float:
        """Return the band of the positions averaged over stretches of ``smoothing_s``."""
        times = np.array([s[0] for s in samples])
        positions = np.array([s[1] for s in samples])
        stretch = np.floor((times - times[0]) / self.config.smoothing_s)
        means = [float(np.mean(positions[stretch == k])) for k in np.unique(stretch)]
        return max(means) - min(means)
