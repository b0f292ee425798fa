"""
The mode manager and the two modes, in closed loop over ROS 2 topics (in-process, lockstep).

Everything is requested the way a lab user would (``/exo/mode_request``,
``/exo/joint_command``, ``/exo/patient_target``) and measured in the plant (``/joint_states``:
position, and effort = the pneumatic torque acting; ``/exo/interaction_torque``).  The bounds
asserted are the ones documented in docs/session.md.
"""

import math
import time

from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.diagnostics import drive_status
from exo_pneumatic.ros.mode_manager_node import ModeManager
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.wire import topics
import numpy as np
from probe import Probe
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import String

PATIENT = 'patient_in_charge'
ROBOT = 'robot_in_charge'
ASSIST = 'assist_as_needed'
RATE_HZ = 200.0

MAX_TORQUE_STEP_NM = 0.6
"""
Bound on the per-cycle change of the plant's pneumatic torque through a switch, N m.

The drives bound their reference to ``max_torque_step_nm`` = 0.5 N m per cycle; the plant's
torque also moves with the valve flows within the cycle (measured up to 0.50 N m).
"""
MAX_SWITCH_EXCURSION_RAD = 0.05
"""Bound on the joint's excursion within SWITCH_WINDOW_S of a switch, rad."""
SWITCH_WINDOW_S = 4.0
REACH_TOLERANCE_RAD = 0.05
REACH_TIME_S = 3.0
"""A 0.5 rad step in robot_in_charge is within REACH_TOLERANCE_RAD after REACH_TIME_S."""
TRANSPARENCY_RATIO = 3.0
"""Interaction torque RMS, robot_in_charge over patient_in_charge, same patient motion."""


def make_stack(context, joints, mode=PATIENT, subscriptions=None, manager_params=None):
    """Return (stack, probe): plant, drives and mode manager starting in ``mode``."""
    stack = Stack(context=context, joints=joints, realtime=False,
                  drive_params={'initial_mode': mode},
                  manager_params=dict(manager_params or {}, initial_mode=mode))
    subs = {topics.MODE: String, topics.INTERACTION_TORQUE: JointState}
    subs.update(subscriptions or {})
    probe = Probe(context, subs)
    stack.add_node(probe)
    for topic, msg_type in ((topics.MODE_REQUEST, String), (topics.JOINT_COMMAND, JointState),
                            (topics.PATIENT_TARGET, JointState)):
        pub = probe.publisher(msg_type, topic)
        assert stack.spin_until(lambda: pub.get_subscription_count() > 0, 5.0), topic
    return stack, probe


def request(probe, mode):
    probe.publisher(String, topics.MODE_REQUEST).publish(String(data=mode))


def command(probe, positions):
    probe.publisher(JointState, topics.JOINT_COMMAND).publish(
        JointState(name=list(positions), position=[float(v) for v in positions.values()]))


def patient_target(probe, targets):
    probe.publisher(JointState, topics.PATIENT_TARGET).publish(
        JointState(name=list(targets), position=[float(v) for v in targets.values()]))


def latched_mode(probe):
    msg = probe.last(topics.MODE)
    return None if msg is None else msg.data


def series(probe, joint, field='position', topic=topics.JOINT_STATES, since_s=0.0):
    """Return (times, values) of ``field`` of ``joint`` per cycle since ``since_s``."""
    times = []
    values = []
    for t, msg in probe.messages.get(topic, []):
        if t < since_s:
            continue
        name = list(msg.name)
        if joint in name:
            times.append(t)
            values.append(getattr(msg, field)[name.index(joint)])
    return np.array(times), np.array(values)


def run_with_patient(stack, probe, duration_s, targets_of_time):
    """Run ``duration_s``, publishing ``targets_of_time(t)`` (from 0) every cycle."""
    plant = stack.plant.plant
    start = plant.time_s
    end = start + duration_s
    last = [None]

    def step():
        t = plant.time_s
        if t != last[0]:
            last[0] = t
            patient_target(probe, targets_of_time(t - start))
        return t >= end - 1e-9

    assert stack.spin_until(step, 30.0 + 20.0 * duration_s)


# -- the mode manager --------------------------------------------------------------------------


def test_valid_and_invalid_mode_requests(ros_context, capfd):
    stack, probe = make_stack(ros_context, ['right_j5'])
    manager = stack.mode_manager
    drive = stack.drives['right_j5']
    try:
        assert stack.run_for(0.5)
        assert stack.spin_until(lambda: latched_mode(probe) == PATIENT, 5.0)
        assert stack.spin_until(lambda: drive.state == 'ok: ' + PATIENT, 5.0)

        request(probe, ROBOT)
        assert stack.spin_until(lambda: latched_mode(probe) == ROBOT, 5.0)
        assert stack.run_for(0.2)
        assert manager.mode == ROBOT and manager.switches == 1
        assert drive.state == 'ok: ' + ROBOT

        capfd.readouterr()
        for bad in ('robot', 'PATIENT_IN_CHARGE', '', 'robot_in_charge '):
            request(probe, bad)
        cause = 'mode_request: unknown mode'
        assert stack.spin_until(lambda: manager.rejections.counts.get(cause, 0) == 4, 5.0)
        assert stack.run_for(0.2)
        err = capfd.readouterr().err
        assert "'robot'" in err and 'allowed values: patient_in_charge, robot_in_charge' in err
        assert latched_mode(probe) == ROBOT
        assert [m.data for _, m in probe.messages[topics.MODE]] == [PATIENT, ROBOT]
        assert manager.mode == ROBOT and manager.switches == 1
        assert drive.state == 'ok: ' + ROBOT

        request(probe, ROBOT)  # the active mode again: re-asserted, no switch
        request(probe, PATIENT)
        assert stack.spin_until(lambda: latched_mode(probe) == PATIENT, 5.0)
        assert manager.switches == 2
    finally:
        stack.shutdown()


def test_a_second_mode_publisher_makes_the_drive_hold_until_it_is_gone(ros_context):
    stack, probe = make_stack(ros_context, ['right_j5'])
    manager = stack.mode_manager
    drive = stack.drives['right_j5']
    try:
        request(probe, ROBOT)
        assert stack.spin_until(lambda: drive.state == 'ok: ' + ROBOT, 10.0)
        # Another node publishes /exo/mode: the drive holds, naming both, and follows neither.
        rogue = probe.publisher(String, topics.MODE, LATCHED_QOS)
        rogue.publish(String(data=PATIENT))
        assert stack.spin_until(lambda: drive.state.startswith('hold: conflict'), 5.0)
        assert drive.state == ('hold: conflict: 2 publishers of /exo/mode: /mode_manager, '
                               '/probe'), drive.state
        assert stack.run_for(0.5)
        assert drive.state.startswith('hold: conflict') and manager.mode == ROBOT
        # The rogue gone, the drive resumes; a request re-asserts the manager's mode.
        probe.drop_publisher(topics.MODE)
        assert stack.spin_until(lambda: drive.state.startswith('ok'), 10.0), drive.state
        request(probe, ROBOT)
        assert stack.spin_until(lambda: drive.state == 'ok: ' + ROBOT, 10.0), drive.state
        assert manager.mode == ROBOT and manager.switches == 1
    finally:
        stack.shutdown()


@pytest.mark.parametrize('appears_after_s, gives_way', [(0.0, True), (1.5, False)],
                         ids=['within its watch', 'after its watch'])
def test_a_manager_gives_way_to_an_authority_that_appears_within_its_watch(
        ros_context, appears_after_s, gives_way):
    # authority_watch_s 1 s: another publisher of /exo/mode at once makes the manager give
    # way (spin returns, exit status 2 requested); one that appears later leaves it running.
    manager = ModeManager(context=ros_context, authority_watch_s=1.0)
    rogue = Node('rogue', context=ros_context)
    executor = spinning.make_executor([manager, rogue], context=ros_context)
    try:
        if appears_after_s:
            spinning.spin(executor, context=ros_context, duration_s=appears_after_s)
        rogue.create_publisher(String, topics.MODE, LATCHED_QOS)
        started = time.monotonic()
        spinning.spin(executor, context=ros_context, duration_s=2.5)
        took_s = time.monotonic() - started
        if gives_way:
            assert spinning.take_exit_request() == 2
            assert manager.gave_way_to == ['/rogue']
            assert took_s < 2.0  # the spin returned early, at the request
        else:
            assert spinning.take_exit_request() is None
            assert manager.gave_way_to is None
    finally:
        spinning.take_exit_request()
        executor.shutdown()
        rogue.destroy_node()
        manager.destroy_node()


def test_late_joiner_receives_the_latched_mode(ros_context):
    stack, probe = make_stack(ros_context, ['right_j5'])
    late = None
    try:
        request(probe, ROBOT)
        assert stack.spin_until(lambda: latched_mode(probe) == ROBOT, 5.0)
        assert stack.run_for(0.5)
        late = Node('late_joiner', context=ros_context)
        received = []
        late.create_subscription(String, topics.MODE, lambda msg: received.append(msg.data),
                                 LATCHED_QOS)
        stack.add_node(late)
        assert stack.spin_until(lambda: received, 5.0)
        assert received == [ROBOT]
    finally:
        stack.shutdown()


def test_restarted_mode_manager_republishes_its_mode_and_drives_follow(ros_context):
    joints = ['right_j3', 'right_j5']
    stack, probe = make_stack(ros_context, joints)
    try:
        assert stack.run_for(0.5)
        assert all(d.state == 'ok: ' + PATIENT for d in stack.drives.values())
        old = stack.mode_manager
        stack.executor.remove_node(old)
        stack.nodes.remove(old)
        old.destroy_node()
        stack.mode_manager = None
        assert stack.run_for(0.5)  # the drives keep their mode without a manager
        assert all(d.controller.mode == PATIENT for d in stack.drives.values())

        new = ModeManager(context=ros_context, parameter_overrides=[
            Parameter('initial_mode', value=ROBOT), Parameter('joint_names', value=joints)])
        stack.add_node(new)
        stack.mode_manager = new
        assert stack.spin_until(
            lambda: all(d.state == 'ok: ' + ROBOT for d in stack.drives.values()), 10.0)
        assert new.mode == ROBOT and new.switches == 0
        # a late joiner hears the new manager's latched mode
        late = Probe(ros_context, {topics.MODE: String}, name='late_probe')
        stack.add_node(late)
        assert stack.spin_until(lambda: latched_mode(late) == ROBOT, 5.0)
        # and the drives are in robot_in_charge for real: the robot's stiffness
        assert stack.run_for(3.0)
        for joint in joints:
            assert stack.drives[joint].last_output.stiffness_nm_per_rad == pytest.approx(
                15.0, rel=0.1), joint
    finally:
        stack.shutdown()


@pytest.mark.parametrize('sequence', [(ROBOT, PATIENT), (ROBOT, PATIENT, ROBOT),
                                      (ROBOT, PATIENT, ROBOT, PATIENT)])
def test_a_burst_of_requests_costs_one_switch_and_the_last_one_wins(ros_context, sequence):
    stack, probe = make_stack(ros_context, ['right_j5'])
    drive = stack.drives['right_j5']
    manager = stack.mode_manager
    try:
        assert stack.run_for(3.0)
        for mode in sequence:  # a few cycles apart: well inside the ramp of the previous one
            request(probe, mode)
            assert stack.spin_until(lambda: manager.switches + manager.coalesced > 0, 5.0)
            assert stack.run_for(3.0 / RATE_HZ)
        last = sequence[-1]
        # The first request switches at once; the others, within min_switch_interval_s of
        # it, are coalesced, and the last one is applied when the interval ends.
        assert stack.spin_until(lambda: latched_mode(probe) == last and manager.mode == last
                                and manager.pending is None, 5.0)
        assert stack.run_for(4.0)
        published = [m.data for _, m in probe.messages[topics.MODE]]
        changes = [mode for i, mode in enumerate(published) if i == 0 or mode != published[i - 1]]
        expected = [PATIENT, sequence[0]] + ([last] if last != sequence[0] else [])
        assert changes == expected, published
        assert manager.switches == len(expected) - 1
        assert manager.coalesced == len(sequence) - 1
        assert drive.controller.mode == last and drive.state == 'ok: ' + last
        # the drive's reference arrived at the last mode's target: its stiffness
        k = drive.last_output.stiffness_nm_per_rad
        if last == ROBOT:
            assert k == pytest.approx(15.0, rel=0.1)
        else:
            assert k < 3.0
    finally:
        stack.shutdown()


# -- bumpless switching, measured in the plant ---------------------------------------------------

SWITCH_JOINTS = ['right_j3', 'right_j4', 'right_j5']
SWITCHES = [('robot->patient', PATIENT), ('patient->robot', ROBOT), ('robot->patient 2', PATIENT)]


@pytest.fixture(scope='module')
def switch_run():
    """Settle in robot_in_charge, then switch patient, robot, patient; record every cycle."""
    # The stack is shut down before the tests run: its latched /exo/mode must not reach
    # the stacks of later tests (same domain).
    context = Context()
    rclpy.init(context=context)
    stack = None
    result = {}
    try:
        stack, probe = make_stack(context, SWITCH_JOINTS, mode=ROBOT)
        assert stack.run_for(3.0)
        times = []
        for _, mode in SWITCHES:
            times.append(stack.plant.plant.time_s)
            request(probe, mode)
            assert stack.run_for(SWITCH_WINDOW_S)
        for (name, _), t0 in zip(SWITCHES, times):
            for joint in SWITCH_JOINTS:
                t, q = series(probe, joint, 'position', since_s=t0)
                _, effort = series(probe, joint, 'effort', since_s=t0)
                window = t < t0 + SWITCH_WINDOW_S
                result[name, joint] = (t[window], q[window], effort[window])
    finally:
        if stack is not None:
            stack.shutdown()
        rclpy.try_shutdown(context=context)
    return result


@pytest.mark.parametrize('switch', [name for name, _ in SWITCHES])
@pytest.mark.slow
def test_switch_torque_step_per_cycle_is_bounded(switch_run, switch):
    for joint in SWITCH_JOINTS:
        t, _, effort = switch_run[switch, joint]
        assert t.size >= SWITCH_WINDOW_S * RATE_HZ - 2
        assert np.all(np.diff(t) > 0.0) and np.max(np.diff(t)) < 1.5 / RATE_HZ
        step = np.max(np.abs(np.diff(effort)))
        assert step <= MAX_TORQUE_STEP_NM, '{} {}: {:.3f} N m in one cycle'.format(
            switch, joint, step)


@pytest.mark.parametrize('switch', [name for name, _ in SWITCHES])
@pytest.mark.slow
def test_switch_position_excursion_is_bounded(switch_run, switch):
    worst = {}
    for joint in SWITCH_JOINTS:
        _, q, _ = switch_run[switch, joint]
        worst[joint] = float(np.max(np.abs(q - q[0])))
    assert max(worst.values()) <= MAX_SWITCH_EXCURSION_RAD, (
        '{}: excursion within {} s of the switch, rad: {}'.format(
            switch, SWITCH_WINDOW_S, {j: round(v, 3) for j, v in worst.items()}))


# -- robot in charge -----------------------------------------------------------------------------


@pytest.mark.parametrize('joint, step_rad', [('right_j5', 0.5), ('right_j5', -0.5),
                                             ('left_j3', 0.5)])
def test_robot_reaches_the_commanded_position(ros_context, joint, step_rad):
    stack, probe = make_stack(ros_context, [joint], mode=ROBOT)
    try:
        assert stack.run_for(5.0)  # brake released, robot stiffness reached
        q0 = probe.joint_position(joint)
        assert abs(q0) < 0.02
        t0 = stack.plant.plant.time_s
        command(probe, {joint: step_rad})
        assert stack.run_for(REACH_TIME_S + 1.0)
        t, q = series(probe, joint, since_s=t0)
        error = np.abs(step_rad - q)
        late = t >= t0 + REACH_TIME_S
        assert late.any()
        assert np.max(error[late]) < REACH_TOLERANCE_RAD, (
            'error {:.3f} rad {:.1f} s after the command'.format(
                np.max(error[late]), REACH_TIME_S))
        # no overshoot beyond the tolerance on the way
        assert np.max(np.sign(step_rad) * (q - step_rad)) < REACH_TOLERANCE_RAD
        assert stack.drives[joint].rejections.counts == {}
    finally:
        stack.shutdown()


def test_out_of_range_command_is_clamped_and_never_passed(ros_context):
    joint = 'right_j5'
    upper = default_spec(joint).upper_rad
    stack, probe = make_stack(ros_context, [joint], mode=ROBOT,
                              subscriptions={topics.joint_topic(joint, 'set_position'): Float64})
    drive = stack.drives[joint]
    try:
        assert stack.run_for(2.0)
        t0 = stack.plant.plant.time_s
        command(probe, {joint: 2.0})
        assert stack.run_for(4.5)
        assert drive.controller.command_rad == pytest.approx(upper)
        assert drive.rejections.counts.get('joint_command: clamped to the range of motion') == 1
        _, q = series(probe, joint, since_s=t0)
        assert abs(q[-1] - upper) < REACH_TOLERANCE_RAD
        # What the encoder reads: the true angle, its noise and its steps.
        encoder = stack.plant.plant.hardware.encoder
        assert np.max(q) <= upper + 5.0 * encoder.noise_std_rad + encoder.resolution_rad
        set_positions = [m.data for m in probe.since(topics.joint_topic(joint, 'set_position'),
                                                     t0)]
        assert set_positions and max(set_positions) <= upper + 1e-12
        assert set_positions[-1] == pytest.approx(upper)
    finally:
        stack.shutdown()


def test_patient_in_charge_ignores_commands(ros_context):
    joint = 'right_j5'
    stack, probe = make_stack(ros_context, [joint],
                              subscriptions={topics.joint_topic(joint, 'set_position'): Float64})
    drive = stack.drives[joint]
    try:
        assert stack.run_for(4.0)  # settled where the arm rests
        t0 = stack.plant.plant.time_s
        q0 = probe.joint_position(joint)
        sp0 = probe.last(topics.joint_topic(joint, 'set_position')).data
        for _ in range(3):
            command(probe, {joint: q0 - 0.5})
            assert stack.run_for(0.5)
        assert stack.run_for(1.0)
        assert drive.rejections.counts.get('joint_command: ignored in patient_in_charge') == 3
        assert drive.controller.command_rad is None
        _, q = series(probe, joint, since_s=t0)
        assert np.max(np.abs(q - q0)) < 0.01
        assert probe.last(topics.joint_topic(joint, 'set_position')).data == sp0
    finally:
        stack.shutdown()


# -- patient in charge over a moving patient ---------------------------------------------------

MOTION_JOINTS = ['right_j3', 'right_j5']
MOTION_SWING_RAD = 0.6
MOTION_PERIOD_S = 4.0
MOTION_S = 6.0


def swing(t):
    """Patient motion relative to the rest position: smooth swing down by 0.6 rad and back."""
    return -0.5 * MOTION_SWING_RAD * (1.0 - math.cos(2.0 * math.pi * t / MOTION_PERIOD_S))


@pytest.fixture(scope='module')
def motion_runs():
    """Run the same patient motion (relative to where the arm rests) in both modes."""
    runs = {}
    for mode in (PATIENT, ROBOT):
        context = Context()
        rclpy.init(context=context)
        stack = None
        try:
            stack, probe = make_stack(context, MOTION_JOINTS, mode=mode, subscriptions={
                topics.joint_topic(j, 'set_position'): Float64 for j in MOTION_JOINTS})
            assert stack.run_for(4.0)
            rest = {j: probe.joint_position(j) for j in MOTION_JOINTS}
            t0 = stack.plant.plant.time_s
            run_with_patient(stack, probe, MOTION_S,
                             lambda t: {j: rest[j] + swing(t) for j in MOTION_JOINTS})
            run = {'rest': rest, 't0': t0}
            for joint in MOTION_JOINTS:
                t, tau = series(probe, joint, 'effort', topics.INTERACTION_TORQUE, since_s=t0)
                _, q = series(probe, joint, since_s=t0)
                sp = [m.data for m in probe.since(topics.joint_topic(joint, 'set_position'),
                                                  t0)]
                run[joint] = {'t': t, 'tau': tau, 'q': q, 'set_position': np.array(sp)}
            runs[mode] = run
        finally:
            if stack is not None:
                stack.shutdown()
            rclpy.try_shutdown(context=context)
    return runs


@pytest.mark.parametrize('joint', MOTION_JOINTS)
@pytest.mark.slow
def test_patient_in_charge_is_at_least_3x_more_transparent(motion_runs, joint):
    rms = {}
    for mode in (PATIENT, ROBOT):
        tau = motion_runs[mode][joint]['tau']
        assert tau.size >= MOTION_S * RATE_HZ - 2
        rms[mode] = float(np.sqrt(np.mean(tau ** 2)))
    assert rms[ROBOT] > 1.0  # the patient really fought the stiff robot
    assert rms[ROBOT] >= TRANSPARENCY_RATIO * rms[PATIENT], (
        '{}: interaction torque RMS {:.3f} N m (patient) vs {:.3f} N m (robot), ratio '
        '{:.2f}'.format(joint, rms[PATIENT], rms[ROBOT], rms[ROBOT] / rms[PATIENT]))


@pytest.mark.parametrize('joint', MOTION_JOINTS)
@pytest.mark.slow
def test_set_position_follows_the_patient_over_a_large_motion(motion_runs, joint):
    run = motion_runs[PATIENT]
    q = run[joint]['q']
    sp = run[joint]['set_position']
    rest = run['rest'][joint]
    # the patient took the joint 0.6 rad down and back, and it went
    assert np.min(q) < rest - 0.8 * MOTION_SWING_RAD
    # the set position went with him (re-trapped on the way), within the follow threshold
    assert np.min(sp) < rest - 0.8 * MOTION_SWING_RAD + 0.1
    robot = motion_runs[ROBOT]
    assert np.ptp(robot[joint]['set_position']) == 0.0  # the robot's set position stays
    # against the stiff robot the patient gets only part of the way: K_h / (K_h + K_robot)
    assert np.min(robot[joint]['q']) > robot['rest'][joint] - 0.75 * MOTION_SWING_RAD


# -- a burst of mode requests ------------------------------------------------------------------

TOGGLE_JOINTS = ['right_j3', 'right_j4', 'right_j5']


@pytest.mark.slow
def test_toggling_at_50_hz_costs_a_few_switches_and_stays_within_the_switch_bound(
        ros_context, capfd):
    # The manager on simulated time: its switch interval holds in the lockstep plant's time,
    # as in real time.
    stack, probe = make_stack(ros_context, TOGGLE_JOINTS, manager_params={'use_sim_time': True})
    manager = stack.mode_manager
    try:
        assert stack.run_for(4.0)  # past the startup brake, the drives settled
        start = stack.plant.plant.time_s
        capfd.readouterr()
        requests = 0
        # 5 s of requests alternating every 20 ms of simulated time: 250 requests.
        while stack.plant.plant.time_s < start + 5.0:
            request(probe, (ROBOT, PATIENT)[requests % 2])
            requests += 1
            assert stack.run_for(0.02)
        assert stack.run_for(SWITCH_WINDOW_S)
        logged = capfd.readouterr().err.count('\n')
        worst = {}
        for joint in TOGGLE_JOINTS:
            _, q = series(probe, joint, since_s=start)
            worst[joint] = float(np.max(np.abs(q - q[0])))
        print('{} requests: {} switches, {} coalesced, {} log lines, excursion {}'.format(
            requests, manager.switches, manager.coalesced, logged,
            {j: round(v, 3) for j, v in worst.items()}))
        # A switch at most every min_switch_interval_s (1 s), the last request wins.
        assert 1 <= manager.switches <= 6
        assert manager.switches + manager.coalesced + 1 >= requests - 5
        assert max(worst.values()) <= MAX_SWITCH_EXCURSION_RAD, worst
        # The drives log a line per switch, the manager one per switch and one per burst.
        assert logged <= (len(TOGGLE_JOINTS) + 2) * (manager.switches + 1) + 5, logged
    finally:
        stack.shutdown()


# -- services: set_mode, stop and resume, the dead-man -------------------------------------------


def call(stack, probe, service, timeout_s=10.0):
    """Call a ``std_srvs/Trigger`` service of the stack; return the response."""
    from std_srvs.srv import Trigger
    client = probe.create_client(Trigger, service)
    try:
        assert stack.spin_until(client.service_is_ready, timeout_s), service
        future = client.call_async(Trigger.Request())
        assert stack.spin_until(future.done, timeout_s), service
        return future.result()
    finally:
        probe.destroy_client(client)


def test_set_mode_services_answer_whether_the_switch_was_accepted(ros_context):
    joints = ['right_j4', 'right_j5']
    stack, probe = make_stack(ros_context, joints)
    try:
        assert stack.run_for(3.5)
        answer = call(stack, probe, topics.set_mode_service(ROBOT))
        assert answer.success and answer.message == 'switched to robot_in_charge'
        assert stack.spin_until(lambda: all(
            d.state == 'ok: ' + ROBOT for d in stack.drives.values()), 10.0)
        assert stack.run_for(1.5)  # past the switch interval
        answer = call(stack, probe, topics.set_mode_service(ROBOT))
        assert answer.success and answer.message == 'already in robot_in_charge'
        answer = call(stack, probe, topics.set_mode_service(PATIENT))
        assert answer.success and answer.message == 'switched to patient_in_charge'
        assert stack.run_for(1.5)
        # A latched fault on right_j5: robot_in_charge is refused, naming the joint.
        stack.plant.set_parameters([Parameter('fault.right_j5.sensor_a',
                                              value='out_of_range:700000')])
        drive = stack.drives['right_j5']
        assert stack.spin_until(lambda: drive.state.startswith('hold: fault'), 10.0)
        assert stack.run_for(0.2)
        answer = call(stack, probe, topics.set_mode_service(ROBOT))
        assert not answer.success
        assert answer.message.startswith('refused: right_j5 hold: fault'), answer.message
        assert stack.mode_manager.mode == PATIENT
        # patient_in_charge, the way back, is never refused.
        answer = call(stack, probe, topics.set_mode_service(PATIENT))
        assert answer.success
    finally:
        stack.shutdown()


def test_assist_as_needed_by_request_and_service_refused_while_stopped(ros_context):
    joint = 'right_j5'
    targets = topics.stiffness_targets(ASSIST)
    stack, probe = make_stack(ros_context, [joint], subscriptions={targets: JointState})
    drive = stack.drives[joint]
    try:
        assert stack.run_for(3.5)
        # its stiffness target (the ceiling of the adaptation) is latched with the others
        assert stack.spin_until(lambda: probe.last(targets) is not None, 5.0)
        assert list(probe.last(targets).name) == [joint]
        assert list(probe.last(targets).effort) == [15.0]
        assert drive.controller.stiffness_targets[ASSIST] == 15.0
        request(probe, ASSIST)
        assert stack.spin_until(lambda: drive.state == 'ok: ' + ASSIST, 10.0), drive.state
        assert latched_mode(probe) == ASSIST and stack.mode_manager.mode == ASSIST
        # commanded as in robot_in_charge
        command(probe, {joint: 0.3})
        assert stack.spin_until(lambda: drive.controller.command_rad == 0.3, 5.0)
        # /diagnostics carries the adapted stiffness (n/a in the other modes)
        values = {kv.key: kv.value for kv in drive_status(drive).values}
        assert values['assist_stiffness'] == '{:.6g} N m/rad'.format(
            drive.controller.assist_stiffness_nm_per_rad)
        assert stack.run_for(1.5)  # past the switch interval
        answer = call(stack, probe, topics.set_mode_service(PATIENT))
        assert answer.success and answer.message == 'switched to patient_in_charge'
        assert stack.run_for(1.5)
        values = {kv.key: kv.value for kv in drive_status(drive).values}
        assert values['assist_stiffness'] == 'n/a'
        assert call(stack, probe, topics.STOP_SERVICE).success
        answer = call(stack, probe, topics.set_mode_service(ASSIST))
        assert not answer.success and 'stopped' in answer.message, answer.message
        request(probe, ASSIST)
        assert stack.run_for(0.5)
        assert stack.mode_manager.mode == PATIENT and latched_mode(probe) == PATIENT
        assert call(stack, probe, topics.RESUME_SERVICE).success
        answer = call(stack, probe, topics.set_mode_service(ASSIST))
        assert answer.success and answer.message == 'switched to assist_as_needed'
        assert stack.spin_until(lambda: drive.state == 'ok: ' + ASSIST, 10.0), drive.state
    finally:
        stack.shutdown()


def test_stop_holds_every_drive_until_resume_and_the_arm_stays(ros_context):
    joints = ['right_j3', 'right_j4', 'right_j5']
    stack, probe = make_stack(ros_context, joints)
    try:
        assert stack.run_for(3.5)
        request(probe, ROBOT)
        assert stack.run_for(4.0)
        start = stack.plant.plant.time_s
        answer = call(stack, probe, topics.STOP_SERVICE)
        assert answer.success
        assert stack.spin_until(lambda: all(
            d.state == 'hold: stopped' for d in stack.drives.values()), 5.0)
        assert stack.run_for(2.0)
        assert all(d.last_valves == (0, 0) for d in stack.drives.values())
        assert all(d.state == 'hold: stopped' for d in stack.drives.values())
        answer = call(stack, probe, topics.set_mode_service(ROBOT))
        assert not answer.success and 'stopped' in answer.message
        answer = call(stack, probe, topics.RESUME_SERVICE)
        assert answer.success and answer.message == 'resumed in robot_in_charge'
        assert stack.spin_until(lambda: all(
            d.state == 'ok: ' + ROBOT for d in stack.drives.values()), 10.0)
        assert stack.run_for(2.0)
        worst = {}
        steps = []
        for joint in joints:
            _, q = series(probe, joint, since_s=start)
            worst[joint] = float(np.max(np.abs(q - q[0])))
            _, effort = series(probe, joint, field='effort', since_s=start)
            steps.append(float(np.max(np.abs(np.diff(effort)))))
        print('stop and resume: excursion {}, largest torque step {:.3f} N m'.format(
            {j: round(v, 4) for j, v in worst.items()}, max(steps)))
        assert max(worst.values()) <= MAX_SWITCH_EXCURSION_RAD
        assert max(steps) <= MAX_TORQUE_STEP_NM
    finally:
        stack.shutdown()


@pytest.mark.parametrize('mode', [ROBOT, ASSIST])
def test_deadman_lapse_falls_back_to_patient_in_charge(ros_context, mode):
    from std_msgs.msg import Bool
    stack, probe = make_stack(ros_context, ['right_j5'], manager_params={
        'use_sim_time': True, 'deadman_timeout_s': 0.5})
    manager = stack.mode_manager
    drive = stack.drives['right_j5']
    heartbeat = probe.publisher(Bool, topics.DEADMAN)
    try:
        assert stack.run_for(3.5)
        # Not held: the commanded mode refused.
        answer = call(stack, probe, topics.set_mode_service(mode))
        assert not answer.success and 'dead-man' in answer.message, answer.message
        # Held (a true every 0.1 s): accepted, and kept while it is held.
        for _ in range(5):
            heartbeat.publish(Bool(data=True))
            assert stack.run_for(0.1)
        answer = call(stack, probe, topics.set_mode_service(mode))
        assert answer.success, answer.message
        for _ in range(30):
            heartbeat.publish(Bool(data=True))
            assert stack.run_for(0.1)
        assert manager.mode == mode and drive.controller.mode == mode
        # Released: within the timeout (plus a cycle) the manager falls back, bumplessly.
        released = stack.plant.plant.time_s
        assert stack.spin_until(lambda: manager.mode == PATIENT, 10.0)
        fallback_after_s = stack.plant.plant.time_s - released
        assert stack.run_for(2.0)
        print('dead-man released in {}: patient_in_charge after {:.3f} s'.format(
            mode, fallback_after_s))
        assert fallback_after_s <= 0.5 + 0.05
        assert manager.deadman_fallbacks == 1
        assert drive.state == 'ok: ' + PATIENT
        _, effort = series(probe, 'right_j5', field='effort', since_s=released)
        assert float(np.max(np.abs(np.diff(effort)))) <= MAX_TORQUE_STEP_NM
    finally:
        stack.shutdown()
