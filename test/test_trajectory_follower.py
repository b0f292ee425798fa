"""
``/exo/joint_trajectory`` in closed loop over ROS 2 topics (in-process, lockstep).

The plant, the drives, the mode manager and the trajectory follower of ``bringup.Stack``;
trajectories are sent as a lab user would, and the tracking error is measured in the plant
(``/joint_states`` position against the trajectory the follower planned, at the same
simulated time).  The bounds asserted are documented in docs/drive.md (Trajectories).
"""

import math
import time

from builtin_interfaces.msg import Duration
from exo_pneumatic.control import trajectory
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.trajectory_node import TrajectoryFollower
from exo_pneumatic.runtime import spinning
from exo_pneumatic.wire import topics
import numpy as np
from probe import Probe
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from test_modes import command
from test_modes import make_stack
from test_modes import PATIENT
from test_modes import ROBOT
from test_modes import series
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

PERIOD_S = 0.005
SETTINGS = DriveSettings()
V_MAX = SETTINGS.robot_max_velocity_rad_s
A_MAX = SETTINGS.robot_max_acceleration_rad_s2
STIFFNESS_NM_PER_RAD = SETTINGS.robot_stiffness_nm_per_rad
SETTLE_S = 1.0
"""The tracking error is measured from the start to this long after the last point."""
DYNAMIC_MARGIN_RAD = 0.02
"""What the lag model leaves out: the pneumatic lines' own lag, the set position's stepping."""
MOTION_BOUND_RAD = 0.01
"""A refused trajectory moves no joint further than this."""


def duration(time_s):
    sec = math.floor(time_s)
    return Duration(sec=int(sec), nanosec=int(round((time_s - sec) * 1e9)))


def trajectory_msg(names, points, velocities=None, stamp_s=None):
    """Return a JointTrajectory: ``points`` = [(time_s, [positions])]."""
    msg = JointTrajectory(joint_names=list(names))
    if stamp_s is not None:
        msg.header.stamp.sec = int(math.floor(stamp_s))
        msg.header.stamp.nanosec = int(round((stamp_s - math.floor(stamp_s)) * 1e9))
    for k, (time_s, positions) in enumerate(points):
        point = JointTrajectoryPoint(positions=[float(p) for p in positions],
                                     time_from_start=duration(time_s))
        if velocities is not None:
            point.velocities = [float(v) for v in velocities[k]]
        msg.points.append(point)
    return msg


def start(context, joints, mode=ROBOT, extra=None):
    """Return (stack, probe, send): a settled stack recording joint commands."""
    subscriptions = {topics.JOINT_COMMAND: JointState}
    subscriptions.update(extra or {})
    stack, probe = make_stack(context, joints, mode=mode, subscriptions=subscriptions)
    pub = probe.publisher(JointTrajectory, topics.JOINT_TRAJECTORY)
    assert stack.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    assert stack.run_for(5.0)  # brake released, robot stiffness reached
    assert stack.follower.mode == mode
    return stack, probe, pub.publish


def lag_bound_rad(peak_velocity_rad_s, joint):
    """
    Return the tracking error the drives' dynamics allow at ``peak_velocity_rad_s``.

    * The drive's set position moves towards its command at ``sqrt(2 a e)`` (it decelerates
      into every goal at ``robot_max_acceleration_rad_s2``): it lags a command moving at v by
      ``v^2 / (2 a)``.
    * The command reaches the drive one period after it was sampled: ``v T``.
    * The joint lags its set position by what the air spring needs to carry the viscous
      friction at v: ``c v / K``.
    * And ``DYNAMIC_MARGIN_RAD`` for the lines' pressure dynamics and the residual of the
      gravity compensation.
    """
    v = peak_velocity_rad_s
    viscous = default_spec(joint).viscous_nms_per_rad
    return (v * v / (2.0 * A_MAX) + v * PERIOD_S + viscous * v / STIFFNESS_NM_PER_RAD
            + DYNAMIC_MARGIN_RAD)


def tracking(probe, plan_origin, joint):
    """Return (rms, max, lag bound) of plant position minus trajectory, for ``joint``."""
    origin_s, plan = plan_origin
    j = plan.joint_names.index(joint)
    t, q = series(probe, joint, since_s=origin_s)
    window = t <= origin_s + plan.duration_s + SETTLE_S
    assert t[window][-1] >= origin_s + plan.duration_s + SETTLE_S - 2 * PERIOD_S
    reference = np.array([plan.positions_at(x - origin_s)[j] for x in t[window]])
    error = q[window] - reference
    return (float(np.sqrt(np.mean(error ** 2))), float(np.max(np.abs(error))),
            lag_bound_rad(plan.peak_velocities_rad_s()[j], joint))


def commands_of(probe, joint, since_s=0.0):
    """Return the positions the follower (or anyone) commanded for ``joint``, in order."""
    return series(probe, joint, topic=topics.JOINT_COMMAND, since_s=since_s)[1]


def run_and_measure(context, joints, points):
    stack, probe, send = start(context, joints)
    follower = stack.follower
    try:
        send(trajectory_msg(joints, points))
        assert stack.spin_until(lambda: follower.started == 1, 5.0), follower.rejections.counts
        plan_origin = follower.last_started
        origin_s, plan = plan_origin
        assert stack.run_for(plan.duration_s + SETTLE_S + 0.1)
        assert follower.completed == 1 and follower.running is None
        assert follower.rejections.counts == {}
        figures = {joint: tracking(probe, plan_origin, joint) for joint in joints}
        for joint in joints:
            assert stack.drives[joint].rejections.counts == {}
            # One command per control period, ending exactly on the last point.
            c = commands_of(probe, joint)
            assert abs(c.size - plan.duration_s / PERIOD_S) <= 2
            assert c[-1] == points[-1][1][joints.index(joint)]
        return figures, plan
    finally:
        stack.shutdown()


def report(name, figures, plan):
    for j, (joint, (rms, worst, bound)) in enumerate(figures.items()):
        print('{} {}: peak {:.3f} rad/s, {:.3f} rad/s^2; tracking error RMS {:.4f} rad, max '
              '{:.4f} rad (bound {:.4f} rad)'.format(
                  name, joint, plan.peak_velocities_rad_s()[j],
                  plan.peak_accelerations_rad_s2()[j], rms, worst, bound))


def test_robot_follows_a_trajectory_on_right_j5(ros_context):
    # Up 0.5 rad, down to -0.3 rad, back to 0: peak 0.56 rad/s, 0.97 rad/s^2.
    points = [(2.0, [0.5]), (4.0, [-0.3]), (5.5, [0.0])]
    figures, plan = run_and_measure(ros_context, ['right_j5'], points)
    report('right_j5', figures, plan)
    rms, worst, bound = figures['right_j5']
    assert worst <= bound
    assert rms <= 0.5 * bound


@pytest.mark.slow
def test_robot_follows_a_trajectory_on_two_joints(ros_context):
    joints = ['right_j3', 'right_j5']
    points = [(2.5, [0.4, -0.4]), (5.0, [0.0, 0.3])]
    figures, plan = run_and_measure(ros_context, joints, points)
    report('two joints', figures, plan)
    for joint in joints:
        rms, worst, bound = figures[joint]
        assert worst <= bound, joint
        assert rms <= 0.5 * bound, joint


def test_robot_follows_a_hermite_trajectory(ros_context):
    # Through 0.3 rad at 0.3 rad/s without stopping, then to rest at 0.5 rad.
    stack, probe, send = start(ros_context, ['right_j5'])
    follower = stack.follower
    try:
        send(trajectory_msg(['right_j5'], [(1.5, [0.3]), (2.5, [0.5])],
                            velocities=[[0.3], [0.0]]))
        assert stack.spin_until(lambda: follower.started == 1, 5.0), follower.rejections.counts
        plan_origin = follower.last_started
        assert plan_origin[1].hermite
        assert stack.run_for(plan_origin[1].duration_s + SETTLE_S + 0.1)
        rms, worst, bound = tracking(probe, plan_origin, 'right_j5')
        report('hermite', {'right_j5': (rms, worst, bound)}, plan_origin[1])
        assert worst <= bound
    finally:
        stack.shutdown()


BAD = [
    ('times not strictly increasing', ['right_j5'], [(1.0, [0.2]), (1.0, [0.3])]),
    ('not finite', ['right_j5'], [(2.0, [math.nan])]),
    ('unknown joint', ['right_j5', 'left_j5'], [(2.0, [0.2, 0.2])]),
    ('duplicate joint', ['right_j5', 'right_j5'], [(2.0, [0.2, 0.2])]),
    ('sizes do not match', ['right_j5'], [(2.0, [0.2, 0.3])]),
    ('target outside the joint limits', ['right_j5'], [(3.0, [1.5])]),
    ('peak velocity above robot_max_velocity_rad_s', ['right_j5'], [(1.0, [0.5])]),
    ('peak acceleration above robot_max_acceleration_rad_s2', ['right_j5'], [(0.4, [0.1])]),
]


def test_bad_trajectories_are_refused_and_nothing_moves(ros_context, capfd):
    joint = 'right_j5'
    stack, probe, send = start(ros_context, [joint])
    follower = stack.follower
    try:
        q0 = probe.joint_position(joint)
        t0 = stack.plant.plant.time_s
        capfd.readouterr()
        for cause, names, points in BAD:
            key = 'joint_trajectory: ' + cause
            send(trajectory_msg(names, points))
            assert stack.spin_until(lambda: follower.rejections.counts.get(key) == 1, 5.0), (
                cause, follower.rejections.counts)
            assert stack.run_for(0.1)
        # Stamped 30 s ahead: beyond max_start_delay_s (10 s).
        send(trajectory_msg([joint], [(2.0, [0.3])], stamp_s=t0 + 30.0))
        assert stack.spin_until(lambda: follower.rejections.counts.get(
            'joint_trajectory: start too far in the future') == 1, 5.0)
        assert stack.run_for(1.0)
        err = capfd.readouterr().err
        for cause, _, _ in BAD:
            assert 'rejected: joint_trajectory: ' + cause in err, cause
        assert "'left_j5'" in err and '1.5000 rad outside [-1.3090, 1.3090]' in err
        assert follower.started == 0 and follower.pending is None
        assert len(follower.rejections.counts) == len(BAD) + 1
        assert commands_of(probe, joint).size == 0  # nothing was commanded
        _, q = series(probe, joint, since_s=t0)
        assert np.max(np.abs(q - q0)) < MOTION_BOUND_RAD
    finally:
        stack.shutdown()


def test_trajectories_are_refused_in_patient_in_charge(ros_context):
    joint = 'right_j5'
    stack, probe, send = start(ros_context, [joint], mode=PATIENT)
    follower = stack.follower
    try:
        q0 = probe.joint_position(joint)
        t0 = stack.plant.plant.time_s
        send(trajectory_msg([joint], [(2.0, [q0 - 0.4])]))
        key = 'joint_trajectory: not in a commanded mode'
        assert stack.spin_until(lambda: follower.rejections.counts.get(key) == 1, 5.0)
        assert stack.run_for(2.5)
        assert follower.started == 0 and commands_of(probe, joint).size == 0
        assert stack.drives[joint].rejections.counts == {}
        _, q = series(probe, joint, since_s=t0)
        assert np.max(np.abs(q - q0)) < MOTION_BOUND_RAD
    finally:
        stack.shutdown()


def test_assist_as_needed_follows_a_trajectory_and_stiffens_as_the_arm_lags(ros_context):
    joint = 'right_j5'
    stack, probe, send = start(ros_context, [joint], mode='assist_as_needed')
    follower = stack.follower
    drive = stack.drives[joint]
    try:
        k_before = drive.controller.assist_stiffness_nm_per_rad
        send(trajectory_msg([joint], [(2.0, [0.5])]))
        assert stack.spin_until(lambda: follower.started == 1, 5.0), follower.rejections.counts
        peak = k_before
        for _ in range(60):
            assert stack.run_for(0.1)
            peak = max(peak, drive.controller.assist_stiffness_nm_per_rad)
        assert follower.completed == 1 and follower.rejections.counts == {}
        assert commands_of(probe, joint)[-1] == 0.5
        assert drive.state == 'ok: assist_as_needed'
        # the passive arm lagged the moving command: the drive stiffened, and brought it there
        print('assist_as_needed trajectory: stiffness {:.2f} -> peak {:.2f} -> {:.2f} N m/rad, '
              'final error {:.3f} rad'.format(
                  k_before, peak, drive.controller.assist_stiffness_nm_per_rad,
                  0.5 - probe.joint_position(joint)))
        assert peak > k_before + 2.0
        assert abs(probe.joint_position(joint) - 0.5) < 0.1
    finally:
        stack.shutdown()


def test_a_new_trajectory_replaces_the_running_one_without_a_jump(ros_context):
    joint = 'right_j5'
    stack, probe, send = start(ros_context, [joint])
    follower = stack.follower
    try:
        send(trajectory_msg([joint], [(3.0, [0.6])]))
        assert stack.spin_until(lambda: follower.started == 1, 5.0)
        first = follower.last_started
        assert stack.run_for(1.5)  # mid-way: 0.3 rad, 0.3 rad/s
        send(trajectory_msg([joint], [(3.0, [-0.2])]))
        assert stack.spin_until(lambda: follower.started == 2, 5.0), follower.rejections.counts
        second = follower.last_started
        assert stack.run_for(3.0 + SETTLE_S)
        assert follower.completed == 1 and follower.rejections.counts == {}
        # The second starts where and as fast as the first was at its start.
        at = second[0] - first[0]
        assert 1.4 < at < 1.6
        assert second[1].start_positions_rad[0] == first[1].positions_at(at)[0]
        assert second[1].start_velocities_rad_s[0] == first[1].velocities_at(at)[0]
        assert abs(second[1].start_velocities_rad_s[0]) > 0.25
        # No jump in what was commanded: never more than the drives' speed in one period.
        c = commands_of(probe, joint)
        steps = np.abs(np.diff(c))
        print('replacement: commanded steps up to {:.5f} rad per period'.format(steps.max()))
        assert steps.max() <= V_MAX * PERIOD_S * (1.0 + 1e-6)
        # nor in its rate: the velocity is continuous through the replacement
        assert np.max(np.abs(np.diff(steps))) < 0.05 * V_MAX * PERIOD_S
        assert c[-1] == -0.2
        rms, worst, bound = tracking(probe, second, joint)
        assert worst <= bound
    finally:
        stack.shutdown()


def test_stamps_stops_and_direct_commands(ros_context):
    joint = 'right_j5'
    stack, probe, send = start(ros_context, [joint],
                               extra={topics.joint_topic(joint, 'set_position'): Float64})
    follower = stack.follower
    try:
        # Stamped 0.5 s ahead: waits, then starts from where the command is.
        now_s = stack.plant.plant.time_s
        send(trajectory_msg([joint], [(2.0, [0.4])], stamp_s=now_s + 0.5))
        assert stack.spin_until(lambda: follower.pending is not None, 5.0)
        assert stack.run_for(0.3)
        assert follower.started == 0 and commands_of(probe, joint).size == 0
        assert stack.spin_until(lambda: follower.started == 1, 5.0)
        assert abs(follower.last_started[0] - (now_s + 0.5)) < 1e-6
        # No points: it stops where its command is, the drive comes to rest there.
        assert stack.run_for(1.0)
        send(JointTrajectory(joint_names=[joint]))
        assert stack.spin_until(lambda: follower.running is None, 5.0)
        assert follower.stopped == 1
        assert stack.run_for(1.0)
        c = commands_of(probe, joint)
        assert 0.1 < c[-1] < 0.35
        assert stack.drives[joint].controller.command_rad == c[-1]
        # Idle: a direct command works, and the follower publishes nothing.
        sent = c.size
        command(probe, {joint: -0.2})
        assert stack.run_for(2.5)
        c = commands_of(probe, joint)
        assert c.size == sent + 1 and c[-1] == -0.2
        assert abs(probe.joint_position(joint) + 0.2) < 0.05
        # A trajectory sent now starts from that command (not from the follower's last one).
        send(trajectory_msg([joint], [(2.0, [0.0])]))
        assert stack.spin_until(lambda: follower.started == 2, 5.0)
        assert follower.last_started[1].start_positions_rad[0] == -0.2
        # A direct command during a trajectory takes the joint over: the trajectory ends.
        assert stack.run_for(0.5)
        command(probe, {joint: -0.3})
        assert stack.spin_until(lambda: follower.stopped == 2, 5.0)
        assert stack.run_for(1.5)
        assert stack.drives[joint].controller.command_rad == -0.3
        assert commands_of(probe, joint)[-1] == -0.3
        assert follower.rejections.counts == {}
    finally:
        stack.shutdown()


def test_the_follower_reads_the_drives_limits_and_ranges(ros_context):
    # Stack passes the drives' overrides of the shared parameters to the follower too.
    stack = Stack(context=ros_context, joints=['right_j5'], realtime=False, drive_params={
        'robot_max_velocity_rad_s': 0.4, 'right_j5.upper_rad': 1.0})
    try:
        follower = stack.follower
        drive = stack.drives['right_j5']
        assert follower.limits == trajectory.MotionLimits(0.4, A_MAX)
        for name in ('robot_max_velocity_rad_s', 'robot_max_acceleration_rad_s2'):
            assert follower.get_parameter(name).value == drive.get_parameter(name).value
        assert follower.ranges == {'right_j5': trajectory.JointRange(
            default_spec('right_j5').lower_rad, 1.0)}
        assert follower.joint_names == ('right_j5',)
    finally:
        stack.shutdown()


def test_on_the_wall_clock_the_follower_runs_on_a_timer(ros_context):
    # Alone, without plant or drives: the mode and a set position as the drives would send.
    follower = TrajectoryFollower(context=ros_context, parameter_overrides=[
        Parameter('joint_names', value=['right_j5'])])
    probe = Probe(ros_context, {topics.JOINT_COMMAND: JointState})
    executor = spinning.make_executor([follower, probe], context=ros_context)

    def spin_until(predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        return predicate()

    try:
        assert follower._timer is not None and follower._timer.is_canceled()
        probe.publish_mode(ROBOT)
        set_position = probe.publisher(Float64, topics.joint_topic('right_j5', 'set_position'))
        send = probe.publisher(JointTrajectory, topics.JOINT_TRAJECTORY).publish
        assert spin_until(lambda: follower.mode == ROBOT, 5.0)
        set_position.publish(Float64(data=0.1))
        assert spin_until(lambda: 'right_j5' in follower._set_position_data, 5.0)
        send(trajectory_msg(['right_j5'], [(0.6, [0.2])]))
        assert spin_until(lambda: follower.completed == 1, 5.0), follower.rejections.counts
        assert spin_until(lambda: follower._timer.is_canceled(), 1.0)
        assert follower.last_started[1].start_positions_rad[0] == 0.1
        # every command taken, the last one (the last point's position, exactly) too
        assert spin_until(lambda: len(probe.messages[topics.JOINT_COMMAND]) >= 114
                          and probe.last(topics.JOINT_COMMAND).position[0] == 0.2, 1.0)
        messages = [m for _, m in probe.messages[topics.JOINT_COMMAND]]
        stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                           for m in messages])
        # 0.6 s at 200 Hz of wall time (a loaded machine may skip a period or two).
        assert 114 <= len(messages) <= 121
        assert np.median(np.diff(stamps)) == pytest.approx(PERIOD_S, rel=0.1)
        assert messages[-1].position[0] == 0.2
    finally:
        executor.shutdown()
        probe.destroy_node()
        follower.destroy_node()
