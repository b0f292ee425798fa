"""
Joint trajectories without ROS: validation, interpolation and the drives' motion limits.

A trajectory request names some joints and gives waypoints, each with positions, optionally
velocities, and a time from the start.  The follower adds an *implicit first point* at
``t = 0``: where the joints' commands are when the trajectory starts (position, and the
velocity of a trajectory it replaces), so the commanded position never jumps.  Between the
points:

* velocities given for every point: a cubic Hermite spline through positions *and*
  velocities (:class:`scipy.interpolate.CubicHermiteSpline`);
* no velocities at all: a cubic spline through the positions, its velocity at the start that
  of the implicit point and zero at the end (clamped,
  :class:`scipy.interpolate.CubicSpline`).

A trajectory is refused, with a :class:`TrajectoryError` naming the reason (its ``cause`` is a
short, stable key for :class:`exo_pneumatic.runtime.rejections.RejectionLog`), when its joints are
unknown or repeated, its sizes do not match, a number is not finite, its times do not
strictly increase from 0, a target or the interpolated path leaves a joint's range, it does
not end at rest, or its peak velocity or acceleration exceeds what the drives do
(``robot_max_velocity_rad_s``, ``robot_max_acceleration_rad_s2``).  The peaks are exact: on
each cubic segment the velocity is a quadratic and the acceleration a line, so their extremes
are at the segment ends or at the velocity's vertex.

Only numpy and scipy: no rclpy, no messages.
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Sequence
import dataclasses
import math
from typing import Optional

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicHermiteSpline
from scipy.interpolate import CubicSpline

FloatArray = NDArray[np.float64]

DEFAULT_MAX_VELOCITY_RAD_S = 0.6
"""The drives' default ``robot_max_velocity_rad_s`` (``DriveSettings``), rad/s."""

DEFAULT_MAX_ACCELERATION_RAD_S2 = 2.0
"""The drives' default ``robot_max_acceleration_rad_s2`` (``DriveSettings``), rad/s^2."""

REST_VELOCITY_RAD_S = 1e-9
"""A last point's velocity at most this large counts as at rest, rad/s."""

RELATIVE_TOLERANCE = 1e-9
"""Limits are met within this relative margin (rounding of the spline coefficients)."""

# The causes of a refusal (TrajectoryError.cause): short, stable keys.
NO_JOINTS = 'no joint names'
NO_POINTS = 'no points'
UNKNOWN_JOINT = 'unknown joint'
DUPLICATE_JOINT = 'duplicate joint'
SIZE_MISMATCH = 'sizes do not match'
NOT_FINITE = 'not finite'
TIMES_NOT_INCREASING = 'times not strictly increasing'
TARGET_OUTSIDE_RANGE = 'target outside the joint limits'
PATH_OUTSIDE_RANGE = 'interpolated path outside the joint limits'
ENDS_MOVING = 'last point not at rest'
VELOCITY_LIMIT = 'peak velocity above robot_max_velocity_rad_s'
ACCELERATION_LIMIT = 'peak acceleration above robot_max_acceleration_rad_s2'


class TrajectoryError(ValueError):
    """
    A refused trajectory.

    :param cause: the kind of problem, one of this module's cause constants.
    :param detail: what exactly was wrong (joint, point, value).
    """

    def __init__(self, cause: str, detail: str = '') -> None:
        super().__init__('{} ({})'.format(cause, detail) if detail else cause)
        self.cause = cause
        self.detail = detail


@dataclasses.dataclass(frozen=True)
class JointRange:
    """
    A joint's range of motion.

    :param lower_rad: lower end, rad.
    :param upper_rad: upper end, rad.
    """

    lower_rad: float
    upper_rad: float

    def clamp(self, position_rad: float) -> float:
        """Return ``position_rad`` clamped to the range, rad."""
        return min(max(position_rad, self.lower_rad), self.upper_rad)


@dataclasses.dataclass(frozen=True)
class MotionLimits:
    """
    What the drives' set positions can do in robot_in_charge.

    :param max_velocity_rad_s: ``robot_max_velocity_rad_s``, rad/s (> 0).
    :param max_acceleration_rad_s2: ``robot_max_acceleration_rad_s2``, rad/s^2 (0: the drive
        has no deceleration ramp, and no acceleration is refused).
    """

    max_velocity_rad_s: float = DEFAULT_MAX_VELOCITY_RAD_S
    max_acceleration_rad_s2: float = DEFAULT_MAX_ACCELERATION_RAD_S2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_velocity_rad_s) and self.max_velocity_rad_s > 0.0):
            raise ValueError('max_velocity_rad_s must be finite and > 0, got {!r}'.format(
                self.max_velocity_rad_s))
        if not (math.isfinite(self.max_acceleration_rad_s2)
                and self.max_acceleration_rad_s2 >= 0.0):
            raise ValueError('max_acceleration_rad_s2 must be finite and >= 0, got {!r}'.format(
                self.max_acceleration_rad_s2))


@dataclasses.dataclass(frozen=True)
class Waypoints:
    """
    A validated request: the points after the implicit start, per joint.

    :param joint_names: the joints, in the order of the columns.
    :param times_s: time of each point from the start, s, shape ``(n,)``, strictly increasing
        and > 0.
    :param positions_rad: shape ``(n, joints)``, rad.
    :param velocities_rad_s: shape ``(n, joints)``, rad/s, or None (a clamped cubic spline).
    """

    joint_names: tuple[str, ...]
    times_s: FloatArray
    positions_rad: FloatArray
    velocities_rad_s: Optional[FloatArray]

    @property
    def duration_s(self) -> float:
        """Return the time of the last point, s."""
        return float(self.times_s[-1])


def make_waypoints(joint_names: Sequence[str], times_s: Sequence[float],
                   positions_rad: Sequence[Sequence[float]],
                   velocities_rad_s: Sequence[Sequence[float]],
                   ranges: Mapping[str, JointRange]) -> Waypoints:
    """
    Validate a request (everything that does not depend on where the joints are).

    :param joint_names: the joints of the request.
    :param times_s: each point's time from the start, s.
    :param positions_rad: each point's positions, one per joint, rad.
    :param velocities_rad_s: each point's velocities: empty for every point (a cubic spline)
        or one per joint for every point (a cubic Hermite), rad/s.
    :param ranges: the known joints and their ranges.
    :raises TrajectoryError: naming the first problem found.
    """
    names = tuple(joint_names)
    if not names:
        raise TrajectoryError(NO_JOINTS)
    for name in names:
        if name not in ranges:
            raise TrajectoryError(UNKNOWN_JOINT, '{!r}; joints are {}'.format(
                name, ', '.join(ranges)))
        if names.count(name) > 1:
            raise TrajectoryError(DUPLICATE_JOINT, name)
    n = len(times_s)
    if n == 0:
        raise TrajectoryError(NO_POINTS)
    if len(positions_rad) != n or len(velocities_rad_s) != n:
        raise TrajectoryError(SIZE_MISMATCH, '{} times, {} position lists, {} velocity '
                              'lists'.format(n, len(positions_rad), len(velocities_rad_s)))
    m = len(names)
    for k, point in enumerate(positions_rad):
        if len(point) != m:
            raise TrajectoryError(SIZE_MISMATCH, 'point {}: {} positions for {} joints'.format(
                k, len(point), m))
    given = [len(point) for point in velocities_rad_s]
    hermite = any(given)
    if hermite and any(size != m for size in given):
        raise TrajectoryError(SIZE_MISMATCH, 'velocities must be given for every joint of '
                              'every point or for none; got {} per point for {} '
                              'joints'.format(given, m))
    times = np.array(times_s, dtype=float)
    positions = np.array(positions_rad, dtype=float).reshape(n, m)
    velocities = np.array(velocities_rad_s, dtype=float).reshape(n, m) if hermite else None
    for what, values in (('time_from_start', times), ('positions', positions),
                         ('velocities', velocities)):
        if values is not None and not np.all(np.isfinite(values)):
            bad = np.argwhere(~np.isfinite(values))[0]
            raise TrajectoryError(NOT_FINITE, '{} of point {}: {!r}'.format(
                what, int(bad[0]), float(values[tuple(bad)])))
    steps = np.diff(np.concatenate(([0.0], times)))
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        before = 0.0 if k == 0 else float(times[k - 1])
        raise TrajectoryError(TIMES_NOT_INCREASING, 'point {} at {:g} s after {:g} s{}'.format(
            k, float(times[k]), before, ' (the start)' if k == 0 else ''))
    for j, name in enumerate(names):
        limits = ranges[name]
        column = positions[:, j]
        outside = (column < limits.lower_rad) | (column > limits.upper_rad)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise TrajectoryError(TARGET_OUTSIDE_RANGE, '{} point {}: {:.4f} rad outside '
                                  '[{:.4f}, {:.4f}]'.format(name, k, float(column[k]),
                                                            limits.lower_rad, limits.upper_rad))
    if velocities is not None and np.any(np.abs(velocities[-1]) > REST_VELOCITY_RAD_S):
        j = int(np.argmax(np.abs(velocities[-1])))
        raise TrajectoryError(ENDS_MOVING, '{} at {:g} rad/s at the last point'.format(
            names[j], float(velocities[-1, j])))
    return Waypoints(names, times, positions, velocities)


class Trajectory:
    """
    The interpolated trajectory from the implicit start through the waypoints.

    :param waypoints: the validated request.
    :param start_positions_rad: the implicit first point (t = 0), one per joint, rad.
    :param start_velocities_rad_s: its velocities, rad/s (default zero: from rest).
    :raises ValueError: for a start of the wrong size or not finite.
    """

    def __init__(self, waypoints: Waypoints, start_positions_rad: Sequence[float],
                 start_velocities_rad_s: Optional[Sequence[float]] = None) -> None:
        m = len(waypoints.joint_names)
        start = np.array(start_positions_rad, dtype=float).reshape(-1)
        velocity = (np.zeros(m) if start_velocities_rad_s is None
                    else np.array(start_velocities_rad_s, dtype=float).reshape(-1))
        if start.size != m or velocity.size != m:
            raise ValueError('the start needs {} positions and velocities, got {} and '
                             '{}'.format(m, start.size, velocity.size))
        if not (np.all(np.isfinite(start)) and np.all(np.isfinite(velocity))):
            raise ValueError('the start must be finite, got {} and {}'.format(start, velocity))
        self.waypoints = waypoints
        self.joint_names = waypoints.joint_names
        self.knots_s: FloatArray = np.concatenate(([0.0], waypoints.times_s))
        self.duration_s = waypoints.duration_s
        self.start_positions_rad: FloatArray = start
        self.start_velocities_rad_s: FloatArray = velocity
        knots_rad = np.vstack((start, waypoints.positions_rad))
        if waypoints.velocities_rad_s is not None:
            self.hermite = True
            self._spline = CubicHermiteSpline(
                self.knots_s, knots_rad, np.vstack((velocity, waypoints.velocities_rad_s)))
        else:
            self.hermite = False
            self._spline = CubicSpline(self.knots_s, knots_rad,
                                       bc_type=((1, velocity), (1, np.zeros(m))))
        # p(s) = c0 s^3 + c1 s^2 + c2 s + c3 on each segment, s from its start: (4, seg, m).
        self._coefficients: FloatArray = np.asarray(self._spline.c, dtype=float)
        self._lengths_s: FloatArray = np.diff(self.knots_s)[:, np.newaxis]

    def positions_at(self, time_s: float) -> FloatArray:
        """
        Return the positions at ``time_s`` from the start, rad.

        Before the start: the start; from the last point's time on: its positions, exactly.
        """
        if time_s >= self.duration_s:
            return np.array(self.waypoints.positions_rad[-1])
        return np.asarray(self._spline(max(time_s, 0.0)), dtype=float)

    def velocities_at(self, time_s: float) -> FloatArray:
        """Return the velocities at ``time_s`` from the start (zero after the end), rad/s."""
        if time_s >= self.duration_s:
            return np.zeros(len(self.joint_names))
        if time_s <= 0.0:
            return np.array(self.start_velocities_rad_s)
        return np.asarray(self._spline(time_s, 1), dtype=float)

    def peak_velocities_rad_s(self) -> FloatArray:
        """Return each joint's largest speed over the trajectory, rad/s (exact)."""
        c0, c1, c2, _ = self._coefficients
        h = self._lengths_s
        # v(s) = 3 c0 s^2 + 2 c1 s + c2: extremes at the ends or at the vertex.
        candidates = [np.abs(c2), np.abs(3.0 * c0 * h * h + 2.0 * c1 * h + c2)]
        with np.errstate(divide='ignore', invalid='ignore'):
            vertex = np.where(c0 != 0.0, -c1 / (3.0 * c0), -1.0)
        inside = (vertex > 0.0) & (vertex < h)
        candidates.append(np.where(inside, np.abs(
            3.0 * c0 * vertex * vertex + 2.0 * c1 * vertex + c2), 0.0))
        return np.asarray(np.max(np.max(candidates, axis=0), axis=0), dtype=float)

    def peak_accelerations_rad_s2(self) -> FloatArray:
        """Return each joint's largest acceleration magnitude, rad/s^2 (exact)."""
        c0, c1, _, _ = self._coefficients
        h = self._lengths_s
        # a(s) = 6 c0 s + 2 c1: a line, extremes at the ends.
        peak = np.maximum(np.abs(2.0 * c1), np.abs(6.0 * c0 * h + 2.0 * c1))
        return np.asarray(np.max(peak, axis=0), dtype=float)

    def position_bounds_rad(self) -> tuple[FloatArray, FloatArray]:
        """Return each joint's lowest and highest position over the trajectory, rad (exact)."""
        c0, c1, c2, c3 = self._coefficients
        h = self._lengths_s
        values = [c3, ((c0 * h + c1) * h + c2) * h + c3]
        # p'(s) = 3 c0 s^2 + 2 c1 s + c2 = 0 inside the segment.
        a = 3.0 * c0
        b = 2.0 * c1
        discriminant = b * b - 4.0 * a * c2
        root = np.sqrt(np.maximum(discriminant, 0.0))
        with np.errstate(divide='ignore', invalid='ignore'):
            linear = np.where(b != 0.0, -c2 / b, -1.0)
            roots = [np.where(a != 0.0, (-b + root) / (2.0 * a), linear),
                     np.where(a != 0.0, (-b - root) / (2.0 * a), -1.0)]
        for s in roots:
            valid = (s > 0.0) & (s < h) & ((a == 0.0) | (discriminant >= 0.0))
            s = np.where(valid, s, 0.0)
            values.append(np.where(valid, ((c0 * s + c1) * s + c2) * s + c3, c3))
        stacked = np.array(values)
        return (np.asarray(np.min(stacked, axis=(0, 1)), dtype=float),
                np.asarray(np.max(stacked, axis=(0, 1)), dtype=float))


def check_limits(trajectory: Trajectory, ranges: Mapping[str, JointRange],
                 limits: MotionLimits) -> None:
    """
    Refuse a trajectory the drives cannot follow or that leaves a joint's range.

    :raises TrajectoryError: naming the joint and the figure.
    """
    names = trajectory.joint_names
    low, high = trajectory.position_bounds_rad()
    for j, name in enumerate(names):
        span = ranges[name]
        margin = RELATIVE_TOLERANCE * (span.upper_rad - span.lower_rad)
        if low[j] < span.lower_rad - margin or high[j] > span.upper_rad + margin:
            raise TrajectoryError(PATH_OUTSIDE_RANGE, '{} reaches [{:.4f}, {:.4f}] rad, range '
                                  '[{:.4f}, {:.4f}]'.format(name, low[j], high[j],
                                                            span.lower_rad, span.upper_rad))
    speed = trajectory.peak_velocities_rad_s()
    allowed = limits.max_velocity_rad_s * (1.0 + RELATIVE_TOLERANCE)
    if np.any(speed > allowed):
        j = int(np.argmax(speed))
        raise TrajectoryError(VELOCITY_LIMIT, '{} {:.3f} rad/s > {:.3f} rad/s'.format(
            names[j], speed[j], limits.max_velocity_rad_s))
    if limits.max_acceleration_rad_s2 > 0.0:
        acceleration = trajectory.peak_accelerations_rad_s2()
        allowed = limits.max_acceleration_rad_s2 * (1.0 + RELATIVE_TOLERANCE)
        if np.any(acceleration > allowed):
            j = int(np.argmax(acceleration))
            raise TrajectoryError(ACCELERATION_LIMIT, '{} {:.3f} rad/s^2 > {:.3f} '
                                  'rad/s^2'.format(names[j], acceleration[j],
                                                   limits.max_acceleration_rad_s2))


def plan(waypoints: Waypoints, start_positions_rad: Sequence[float],
         start_velocities_rad_s: Optional[Sequence[float]], ranges: Mapping[str, JointRange],
         limits: MotionLimits) -> Trajectory:
    """
    Return the trajectory from the implicit start through ``waypoints``, checked.

    :param waypoints: from :func:`make_waypoints`.
    :param start_positions_rad: where the joints' commands are at the start, rad.
    :param start_velocities_rad_s: their velocities then (None: at rest), rad/s.
    :param ranges: the joints' ranges.
    :param limits: the drives' limits.
    :raises TrajectoryError: when the drives cannot follow it or it leaves a range.
    """
    trajectory = Trajectory(waypoints, start_positions_rad, start_velocities_rad_s)
    check_limits(trajectory, ranges, limits)
    return trajectory
