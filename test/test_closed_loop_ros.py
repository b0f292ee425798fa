"""
Closed loop over ROS 2 topics: drives and simulated plant in-process, lockstep sim time.

Every quantity checked here is measured in the plant or read off the topics, and compared
with the model computed independently by the test (solver, gravity model).
"""

import math

from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.solver import solve
from exo_pneumatic.model.solver import stiffness_range_nm_per_rad
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.wire import topics
from probe import Probe
import pytest
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import UInt8MultiArray

FLOOR_PA = 5e3
CEIL_PA = 600e3
C = PAPER_GEOMETRY.torque_per_pa


def joint_subscriptions(joints):
    subs = {}
    for joint in joints:
        for leaf, msg_type in (('effort', Float64), ('stiffness', Float64),
                               ('valves', UInt8MultiArray), ('pressure_a', FluidPressure),
                               ('pressure_b', FluidPressure), ('set_position', Float64),
                               ('pressure_targets', Float64MultiArray)):
            subs[topics.joint_topic(joint, leaf)] = msg_type
    return subs


def make_stack(context, joints, plant_params=None, drive_params=None):
    stack = Stack(context=context, joints=joints, realtime=False, plant_params=plant_params,
                  drive_params=drive_params)
    probe = Probe(context, joint_subscriptions(joints))
    stack.add_node(probe)
    return stack, probe


def value(probe, joint, leaf):
    msg = probe.last(topics.joint_topic(joint, leaf))
    return msg.fluid_pressure if isinstance(msg, FluidPressure) else msg.data


def expected_config(joint, set_position_rad, stiffness):
    """Return the solver's configuration the drive should reach, computed by the test."""
    spec = default_spec(joint)
    gravity = GravityModel(mass_kg=spec.mass_kg, com_m=spec.com_m,
                           horizontal_rad=spec.horizontal_rad)
    geometry = PAPER_GEOMETRY.shifted(set_position_rad * PAPER_GEOMETRY.reel_radius_m)
    return solve(gravity.compensation_nm(set_position_rad), stiffness, geometry, FLOOR_PA,
                 CEIL_PA), geometry, gravity


def check_settled(probe, stack, joint, since_s, stiffness=0.0):
    """Check that the drive reached the solver's pressures, closed the lines and holds."""
    set_position = value(probe, joint, 'set_position')
    config, _, _ = expected_config(joint, set_position, stiffness)
    plant = stack.plant.plant
    i = plant.index(joint)
    x = (plant.positions_rad[i] - set_position) * PAPER_GEOMETRY.reel_radius_m
    for line, is_open, p0, p in (('a', config.a_open, config.pa0_pa, plant.pressures_a_pa[i]),
                                 ('b', config.b_open, config.pb0_pa, plant.pressures_b_pa[i])):
        if is_open:
            assert p == pytest.approx(PAPER_GEOMETRY.p_atm_pa, abs=2e3), (joint, line)
        else:
            # Within the drive's tolerance of the trapped pressure carried to the deviation.
            column = PAPER_GEOMETRY.x0_m - set_position * 0.032
            ratio = column / (column - x) if line == 'a' else (
                (0.125 - column) / (0.125 - column + x))
            assert p == pytest.approx(p0 * ratio, abs=2.5e3), (joint, line)
    codes = [tuple(msg.data) for msg in probe.since(topics.joint_topic(joint, 'valves'),
                                                    since_s)]
    assert codes, joint
    expected = (3 if config.a_open else 0, 3 if config.b_open else 0)
    assert all(code == expected for code in codes[-20:]), (joint, codes[-20:])
    # Published effort = Q_p of the measured pressures (eq. 2); the plant's effort (the true
    # Q_p) agrees.  The lines are settled: the readings differ by the transducers' noise and
    # ADC steps (2 mN m, 40 Pa, on an exact one).
    sensor = plant.hardware.pressure
    reading_pa = 6.0 * math.sqrt(2.0) * sensor.noise_std_pa + 2.0 * sensor.resolution_pa + 40.0
    pa, pb = value(probe, joint, 'pressure_a'), value(probe, joint, 'pressure_b')
    assert value(probe, joint, 'effort') == pytest.approx((pa - pb) * C, abs=reading_pa * C)
    js = probe.last(topics.JOINT_STATES)
    assert js.effort[list(js.name).index(joint)] == pytest.approx(
        value(probe, joint, 'effort'), abs=reading_pa * C)
    return config


def test_one_joint_reaches_the_solver_pressures_closes_and_holds(ros_context):
    stack, probe = make_stack(ros_context, ['right_j5'])
    try:
        assert stack.run_for(4.0)
        check_settled(probe, stack, 'right_j5', since_s=3.0)
        set_position = value(probe, 'right_j5', 'set_position')
        # The arm holds its set position under gravity for the next two seconds.
        assert stack.run_for(2.0)
        assert value(probe, 'right_j5', 'set_position') == set_position
        assert abs(probe.joint_position('right_j5') - set_position) < 0.02
    finally:
        stack.shutdown()


@pytest.mark.slow
def test_twelve_joints_closed_loop(ros_context):
    stack, probe = make_stack(ros_context, JOINT_NAMES)
    try:
        assert stack.run_for(4.0, timeout_s=240.0)
        for joint in JOINT_NAMES:
            check_settled(probe, stack, joint, since_s=3.5)
        for joint in JOINT_NAMES:
            assert stack.drives[joint].state == 'ok: patient_in_charge'
    finally:
        stack.shutdown()


def measure_stiffness(stack, probe, joint, torque_nm):
    """Apply a human torque step; return (dT/dq corrected for gravity, dQp/dq, published K)."""
    assert stack.run_for(2.0)
    q0 = probe.joint_position(joint)
    plant = stack.plant.plant
    i = plant.index(joint)
    qp0 = plant.pneumatic_torque_nm[i]
    published = value(probe, joint, 'stiffness')
    probe.publish_human_torque({joint: torque_nm})
    assert stack.run_for(2.5)
    q1 = probe.joint_position(joint)
    qp1 = plant.pneumatic_torque_nm[i]
    spec = default_spec(joint)
    gravity = GravityModel(mass_kg=spec.mass_kg, com_m=spec.com_m,
                           horizontal_rad=spec.horizontal_rad)
    # Static balance: dT = dQp + dQg, so the pneumatic part is dT - dQg.
    gravity_part = gravity.torque_nm(q1) - gravity.torque_nm(q0)
    total = (torque_nm - gravity_part) / (q1 - q0)
    return total, (qp1 - qp0) / (q1 - q0), published


@pytest.mark.parametrize('joint', ['right_j5', 'left_j3'])
def test_stiffness_measured_in_the_plant_patient_vs_robot(ros_context, joint):
    no_friction = {'{}.coulomb_nm'.format(joint): 0.0}
    # The trapped air's spring: the patient_in_charge torque servo, which takes that spring
    # off a moving joint, does not engage.
    no_servo = {'patient_servo_engage_velocity_rad_s': 2.0, 'patient_servo_creep_rad': 0.5}
    stack, probe = make_stack(ros_context, [joint], plant_params=no_friction,
                              drive_params=no_servo)
    try:
        assert stack.run_for(3.0)
        patient, patient_qp, patient_pub = measure_stiffness(stack, probe, joint, 0.05)
        set_position = value(probe, joint, 'set_position')
        config, geometry, gravity = expected_config(joint, set_position, 0.0)
        k_min, _ = stiffness_range_nm_per_rad(gravity.compensation_nm(set_position), geometry,
                                              FLOOR_PA, CEIL_PA)
        assert patient_pub == pytest.approx(k_min, rel=0.05, abs=0.05)
        assert patient == pytest.approx(patient_pub, rel=0.10)
        assert patient_qp == pytest.approx(patient_pub, rel=0.10)

        probe.publish_human_torque({joint: 0.0})
        probe.publish_mode('robot_in_charge')
        assert stack.run_for(3.0)
        robot, robot_qp, robot_pub = measure_stiffness(stack, probe, joint, 1.0)
        assert robot_pub == pytest.approx(15.0, rel=0.05)
        assert robot == pytest.approx(robot_pub, rel=0.10)
        assert robot_qp == pytest.approx(robot_pub, rel=0.10)
        assert robot > 3.0 * patient
    finally:
        stack.shutdown()


def test_commands_stay_within_codes_and_pressure_limits(ros_context):
    joints = ['left_j3', 'right_j5', 'right_j6']
    stack, probe = make_stack(ros_context, joints)
    try:
        assert stack.run_for(2.0)
        probe.publish_mode('robot_in_charge')
        probe.publish_human_torque({'right_j5': 2.0, 'left_j3': -3.0})
        assert stack.run_for(2.0)
        probe.publish_mode('patient_in_charge')
        assert stack.run_for(2.0)
        for joint in joints:
            codes = [code for msg in probe.since(topics.joint_topic(joint, 'valves'), 0.0)
                     for code in msg.data]
            assert codes and set(codes) <= {0, 1, 2, 3}
            targets = [p for msg in probe.since(topics.joint_topic(joint, 'pressure_targets'), 0)
                       for p in msg.data if not math.isnan(p)]
            assert targets and min(targets) >= FLOOR_PA and max(targets) <= CEIL_PA
    finally:
        stack.shutdown()


@pytest.mark.parametrize('realtime', [False, True])
def test_the_drives_of_a_process_share_one_subscription_and_one_clock(ros_context, realtime):
    joints = ['left_j3', 'right_j5']
    stack = Stack(context=ros_context, joints=joints, realtime=realtime,
                  plant_params={'startup_brake_s': 0.0})
    plant = stack.plant
    try:
        # Graph counts arrive by discovery: wait for them, bounded.
        assert stack.spin_until(lambda: plant.count_subscribers(topics.JOINT_STATES) >= 1, 5.0)
        stack.spin_until(lambda: False, 0.3)
        assert plant.count_subscribers(topics.JOINT_STATES) == 1
        for drive in stack.drives.values():
            assert drive.composed and drive._watchdog is None
        # Lockstep: the drives judge staleness on simulated time through one /clock reader.
        assert plant.count_subscribers(topics.CLOCK) == (0 if realtime else 1)
        assert stack.run_for(1.0)
        assert all(d.state == 'ok: patient_in_charge' for d in stack.drives.values())
        # Lockstep needs a valve command per cycle; real time sends a pulse every cycle, any
        # other command on change and at the keep-alive: fewer than the cycles.
        cycles = {j: d.cycles for j, d in stack.drives.items()}
        sent = {j: d.valve_messages for j, d in stack.drives.items()}
        renewed = {j: d.valve_sender.renewals for j, d in stack.drives.items()}
        assert stack.run_for(1.0)
        at_rest = {}  # joint: commands sent but pulses, cycles without a pulse
        for joint, drive in stack.drives.items():
            ran, valves = drive.cycles - cycles[joint], drive.valve_messages - sent[joint]
            pulses = drive.valve_sender.renewals - renewed[joint]
            if realtime:
                assert pulses <= valves <= ran, (joint, pulses, valves, ran)
                if ran - pulses > 20:
                    at_rest[joint] = (valves - pulses, ran - pulses)
            else:
                assert valves == ran, (joint, valves, ran)
        if realtime:
            assert at_rest and all(sent < closed for sent, closed in at_rest.values()), at_rest
    finally:
        stack.shutdown()


def test_a_composed_drive_holds_when_joint_states_stop(ros_context):
    stack = Stack(context=ros_context, joints=['right_j5'], realtime=True,
                  plant_params={'startup_brake_s': 0.0})
    try:
        drive = stack.drives['right_j5']
        assert stack.run_for(0.5)
        assert drive.state == 'ok: patient_in_charge'
        stack.plant.cycle_timer.cancel()
        assert stack.spin_until(lambda: drive.state == 'hold: joint_states stale', 2.0)
        stack.plant.cycle_timer.reset()
        assert stack.spin_until(lambda: drive.state.startswith('ok'), 5.0), drive.state
    finally:
        stack.shutdown()


def test_drives_without_plant_run_against_a_separate_plant_node(ros_context):
    # bringup --no-plant: the drives composed alone, the plant (hardware) elsewhere.
    from exo_pneumatic.ros.plant_node import SimPlant
    from rclpy.parameter import Parameter
    stack = Stack(context=ros_context, joints=['right_j5'], realtime=True, with_plant=False,
                  manager_params={})
    assert stack.plant is None
    with pytest.raises(ValueError, match='plant'):
        stack.run_for(0.1)
    plant = SimPlant(context=ros_context, parameter_overrides=[
        Parameter('joint_names', value=['right_j5']), Parameter('startup_brake_s', value=0.0)])
    stack.add_node(plant)
    try:
        drive = stack.drives['right_j5']
        assert stack.spin_until(lambda: drive.state == 'ok: patient_in_charge', 10.0), drive.state
        cycles = drive.cycles
        assert stack.spin_until(lambda: plant.plant.time_s > 1.0, 10.0)
        assert drive.cycles > cycles + 100
    finally:
        stack.shutdown()


@pytest.mark.parametrize('rate_hz, step_s, ok', [
    (200.0, 1e-3, True), (500.0, 1e-3, True), (2000.0, 5e-4, True), (300.0, 1.0 / 1200, True),
    (300.0, 1e-3, False), (700.0, 1e-3, False), (200.0, 0.01, False), (1.0, 0.003, False)])
def test_the_plant_period_is_a_whole_number_of_steps(rate_hz, step_s, ok):
    from exo_pneumatic.ros.plant_node import check_step
    if ok:
        check_step(rate_hz, step_s)
    else:
        with pytest.raises(ValueError, match='whole number of steps'):
            check_step(rate_hz, step_s)


def test_a_plant_with_a_fractional_period_is_refused(ros_context):
    from exo_pneumatic.ros.plant_node import SimPlant
    from rclpy.parameter import Parameter
    with pytest.raises(ValueError, match=r'step_s 0\.000833333'):
        SimPlant(context=ros_context, parameter_overrides=[
            Parameter('rate_hz', value=300.0), Parameter('step_s', value=0.001)])


def test_every_composed_drive_reports_its_diagnostics_in_turn(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    joints = ['left_j3', 'right_j5', 'right_j6']
    stack = Stack(context=ros_context, joints=joints, realtime=False,
                  drive_params={'diagnostics_period_s': 0.3})
    probe = Probe(ros_context, {topics.DIAGNOSTICS: DiagnosticArray})
    stack.add_node(probe)
    try:
        assert stack.run_for(2.0)
        timed = [(t, msg) for t, msg in probe.messages[topics.DIAGNOSTICS] if t >= 0.5]
        # One drive per message, in turn: each joint about every 0.3 s of simulated time,
        # the three statuses 0.1 s apart rather than in one burst.
        assert all(len(msg.status) == 1 for _, msg in timed)
        seen = [msg.status[0].hardware_id for _, msg in timed]
        for joint in joints:
            assert 3 <= seen.count(joint) <= 7, seen
        assert all(a != b for a, b in zip(seen, seen[1:])), seen
        gaps = [b[0] - a[0] for a, b in zip(timed, timed[1:])]
        assert min(gaps) >= 0.05, gaps
    finally:
        stack.shutdown()
