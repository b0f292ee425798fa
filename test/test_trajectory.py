"""
The trajectory module without ROS: validation, interpolation, the drives' limits.

Every refusal must name its cause; the interpolant must pass through the implicit start and
every waypoint at its time, with the velocities given (Hermite) or zero at the end (clamped
spline); the exact peaks must agree with a dense numerical differentiation.
"""

import math

from exo_pneumatic.control import trajectory
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.trajectory import JointRange
from exo_pneumatic.control.trajectory import make_waypoints
from exo_pneumatic.control.trajectory import MotionLimits
from exo_pneumatic.control.trajectory import plan
from exo_pneumatic.control.trajectory import Trajectory
from exo_pneumatic.control.trajectory import TrajectoryError
from exo_pneumatic.model.joints import default_spec
import numpy as np
import pytest

RANGES = {name: JointRange(default_spec(name).lower_rad, default_spec(name).upper_rad)
          for name in ('right_j3', 'right_j5')}
J5_UPPER_RAD = RANGES['right_j5'].upper_rad


def waypoints(names=('right_j5',), times=(2.0,), positions=((0.5,),), velocities=None):
    velocities = velocities if velocities is not None else [[] for _ in times]
    return make_waypoints(list(names), list(times), [list(p) for p in positions],
                          [list(v) for v in velocities], RANGES)


def dense(plan_, duration_s, step_s=1e-4):
    """Return times, positions, velocities and accelerations by finite differences."""
    t = np.arange(0.0, duration_s + step_s / 2.0, step_s)
    q = np.array([plan_.positions_at(x) for x in t])
    v = np.diff(q, axis=0) / step_s
    a = np.diff(v, axis=0) / step_s
    return t, q, v, a


def test_defaults_are_the_drives():
    settings = DriveSettings()
    assert MotionLimits().max_velocity_rad_s == settings.robot_max_velocity_rad_s
    assert MotionLimits().max_acceleration_rad_s2 == settings.robot_max_acceleration_rad_s2


@pytest.mark.parametrize('kwargs, cause, words', [
    ({'names': ()}, trajectory.NO_JOINTS, ''),
    ({'names': ('right_j5', 'left_j9'), 'positions': ((0.1, 0.1),)},
     trajectory.UNKNOWN_JOINT, "'left_j9'"),
    ({'names': ('right_j5', 'right_j5'), 'positions': ((0.1, 0.2),)},
     trajectory.DUPLICATE_JOINT, 'right_j5'),
    ({'times': (), 'positions': ()}, trajectory.NO_POINTS, ''),
    ({'positions': ((0.1, 0.2),)}, trajectory.SIZE_MISMATCH, '2 positions for 1 joints'),
    ({'times': (1.0, 2.0), 'positions': ((0.1,),)}, trajectory.SIZE_MISMATCH, '2 times'),
    ({'times': (1.0, 2.0), 'positions': ((0.1,), (0.2,)), 'velocities': ((0.1,), ())},
     trajectory.SIZE_MISMATCH, 'every joint of every point or for none'),
    ({'positions': ((math.nan,),)}, trajectory.NOT_FINITE, 'positions of point 0'),
    ({'times': (math.inf,)}, trajectory.NOT_FINITE, 'time_from_start'),
    ({'velocities': ((math.nan,),)}, trajectory.NOT_FINITE, 'velocities'),
    ({'times': (0.0,)}, trajectory.TIMES_NOT_INCREASING, '(the start)'),
    ({'times': (-1.0,)}, trajectory.TIMES_NOT_INCREASING, 'point 0'),
    ({'times': (1.0, 1.0), 'positions': ((0.1,), (0.2,))},
     trajectory.TIMES_NOT_INCREASING, 'point 1 at 1 s after 1 s'),
    ({'times': (2.0, 1.0), 'positions': ((0.1,), (0.2,))},
     trajectory.TIMES_NOT_INCREASING, 'point 1'),
    ({'positions': ((J5_UPPER_RAD + 0.01,),)}, trajectory.TARGET_OUTSIDE_RANGE, 'right_j5'),
    ({'velocities': ((0.1,),)}, trajectory.ENDS_MOVING, 'right_j5 at 0.1 rad/s'),
])
def test_invalid_requests_are_refused_naming_the_reason(kwargs, cause, words):
    with pytest.raises(TrajectoryError) as caught:
        waypoints(**kwargs)
    assert caught.value.cause == cause
    assert words in caught.value.detail, caught.value.detail
    assert isinstance(caught.value, ValueError) and cause in str(caught.value)


def test_a_valid_request_is_kept_as_arrays():
    w = waypoints(names=('right_j3', 'right_j5'), times=(1.0, 2.5),
                  positions=((0.1, 0.2), (0.3, -0.4)))
    assert w.joint_names == ('right_j3', 'right_j5')
    assert w.positions_rad.shape == (2, 2) and w.velocities_rad_s is None
    assert w.duration_s == 2.5


def test_the_clamped_spline_passes_the_start_and_every_waypoint_at_its_time():
    w = waypoints(names=('right_j3', 'right_j5'), times=(1.0, 2.5, 4.0),
                  positions=((0.3, 0.5), (0.1, -0.3), (0.2, 0.0)))
    start = [0.05, -0.1]
    p = Trajectory(w, start)
    assert not p.hermite
    np.testing.assert_allclose(p.positions_at(0.0), start, atol=1e-12)
    for time_s, expected in zip(w.times_s, w.positions_rad):
        np.testing.assert_allclose(p.positions_at(time_s), expected, atol=1e-12)
    # At rest at both ends (clamped), exactly the last point after the end.
    np.testing.assert_allclose(p.velocities_at(1e-9), [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(p.velocities_at(4.0 - 1e-9), [0.0, 0.0], atol=1e-6)
    assert list(p.positions_at(10.0)) == [0.2, 0.0]
    assert list(p.positions_at(-1.0)) == pytest.approx(start)


def test_the_start_velocity_of_a_replaced_trajectory_is_kept():
    p = Trajectory(waypoints(), [0.1], [0.3])
    assert p.velocities_at(0.0)[0] == pytest.approx(0.3)
    assert p.velocities_at(1e-6)[0] == pytest.approx(0.3, abs=1e-5)


def test_the_hermite_spline_has_the_velocities_given_at_the_waypoints():
    w = waypoints(times=(1.0, 2.0, 3.0), positions=((0.2,), (0.5,), (0.4,)),
                  velocities=((0.1,), (-0.1,), (0.0,)))
    p = Trajectory(w, [0.0])
    assert p.hermite
    for time_s, position, velocity in zip(w.times_s, w.positions_rad, w.velocities_rad_s):
        assert p.positions_at(time_s)[0] == pytest.approx(position[0], abs=1e-12)
        assert p.velocities_at(time_s - 1e-9)[0] == pytest.approx(velocity[0], abs=1e-6)
    # The spline would not have these velocities: the Hermite does use them.
    spline = Trajectory(waypoints(times=(1.0, 2.0, 3.0), positions=((0.2,), (0.5,), (0.4,))),
                        [0.0])
    assert abs(spline.velocities_at(1.0)[0] - 0.1) > 0.1


def test_exact_peaks_agree_with_finite_differences():
    w = waypoints(names=('right_j3', 'right_j5'), times=(1.0, 2.5, 4.0),
                  positions=((0.3, 0.5), (0.1, -0.3), (0.2, 0.0)))
    p = Trajectory(w, [0.05, -0.1], [0.1, 0.0])
    _, q, v, a = dense(p, 4.0)
    np.testing.assert_allclose(p.peak_velocities_rad_s(), np.max(np.abs(v), axis=0),
                               rtol=2e-3)
    np.testing.assert_allclose(p.peak_accelerations_rad_s2(), np.max(np.abs(a), axis=0),
                               rtol=2e-3)
    low, high = p.position_bounds_rad()
    np.testing.assert_allclose(low, np.min(q, axis=0), atol=1e-9)
    np.testing.assert_allclose(high, np.max(q, axis=0), atol=1e-9)
    # The spline overshoots the waypoints here: the bounds see it.
    assert high[1] > 0.5


def test_a_single_point_from_rest_is_the_classic_cubic():
    # q(t) = 3 d (t/T)^2 - 2 d (t/T)^3: peak speed 1.5 d / T, peak acceleration 6 d / T^2.
    p = plan(waypoints(times=(2.0,), positions=((0.5,),)), [0.0], None, RANGES, MotionLimits())
    assert p.peak_velocities_rad_s()[0] == pytest.approx(1.5 * 0.5 / 2.0)
    assert p.peak_accelerations_rad_s2()[0] == pytest.approx(6.0 * 0.5 / 4.0)
    assert p.positions_at(1.0)[0] == pytest.approx(0.25)


def test_the_velocity_limit_refuses_what_the_drives_cannot_follow():
    # 0.5 rad from rest: 1.5 d / T = 0.625 rad/s in 1.2 s (refused), 0.577 rad/s in 1.3 s
    # (6 d / T^2 = 1.78 rad/s^2: accepted).
    limits = MotionLimits(max_velocity_rad_s=0.6, max_acceleration_rad_s2=2.0)
    with pytest.raises(TrajectoryError) as caught:
        plan(waypoints(times=(1.2,)), [0.0], None, RANGES, limits)
    assert caught.value.cause == trajectory.VELOCITY_LIMIT
    assert caught.value.detail == 'right_j5 0.625 rad/s > 0.600 rad/s'
    plan(waypoints(times=(1.3,)), [0.0], None, RANGES, limits)
    # The velocities a Hermite is given count too.
    with pytest.raises(TrajectoryError) as caught:
        plan(waypoints(times=(2.0, 4.0), positions=((0.5,), (0.6,)),
                       velocities=((0.7,), (0.0,))), [0.0], None, RANGES, limits)
    assert caught.value.cause == trajectory.VELOCITY_LIMIT


def test_acceleration_limit_and_zero_meaning_unbounded():
    # 0.1 rad in 0.4 s: 0.375 rad/s (fine) but 3.75 rad/s^2 (> 2).
    w = waypoints(times=(0.4,), positions=((0.1,),))
    with pytest.raises(TrajectoryError) as caught:
        plan(w, [0.0], None, RANGES, MotionLimits())
    assert caught.value.cause == trajectory.ACCELERATION_LIMIT
    assert '3.750 rad/s^2 > 2.000' in caught.value.detail
    plan(w, [0.0], None, RANGES, MotionLimits(max_acceleration_rad_s2=0.0))


def test_a_path_that_overshoots_the_range_is_refused():
    # Both waypoints inside the range; the spline between them reaches 1.32 rad, past the
    # upper end (1.309 rad).
    w = waypoints(times=(1.0, 2.0), positions=((1.25,), (1.0,)))
    with pytest.raises(TrajectoryError) as caught:
        plan(w, [0.0], None, RANGES, MotionLimits(max_velocity_rad_s=5.0,
                                                  max_acceleration_rad_s2=0.0))
    assert caught.value.cause == trajectory.PATH_OUTSIDE_RANGE
    assert 'right_j5' in caught.value.detail


def test_the_start_must_be_finite_and_sized():
    with pytest.raises(ValueError):
        Trajectory(waypoints(), [0.0, 0.1])
    with pytest.raises(ValueError):
        Trajectory(waypoints(), [math.nan])


@pytest.mark.parametrize('velocity, acceleration', [(0.0, 1.0), (math.inf, 1.0),
                                                    (0.6, -1.0), (0.6, math.nan)])
def test_motion_limits_are_validated(velocity, acceleration):
    with pytest.raises(ValueError):
        MotionLimits(velocity, acceleration)
