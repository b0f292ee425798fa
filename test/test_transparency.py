"""
patient_in_charge transparency: the torque servo while the joint moves, trapped air at rest.

In the pure closed loop (:mod:`exo_pneumatic.sim.loop`: the drive's controller and the plant),
a simulated patient moves a joint as in the default session (a sinusoid on the plant's patient
impedance) and then lets go.  Measured: the interaction torque he supplies (the plant's
``human_torque_nm``), the valve activity at rest, and the motion across a hold and resume with
the drive's fault monitor in the loop, as the drive node runs it.
"""

import dataclasses
import math

from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.sim.loop import ClosedLoop
import numpy as np
import pytest

RATE_HZ = 200.0
AMPLITUDE_RAD = {'right_j3': 0.3, 'right_j5': 0.4}
"""The default session's patient motion (docs/session.md): J3 0.3 rad at 0.25 Hz, J5 0.4 rad
at 0.3 Hz."""
FREQUENCY_HZ = {'right_j3': 0.25, 'right_j5': 0.3}
TRANSPARENCY_RMS_NM = 0.19
LATE_TRANSPARENCY_RMS_NM = 0.25
"""Interaction torque RMS on a command path up to 40 ms late, N m (the issue's bound)."""
HELD_RAD = 0.02
"""How far a relaxed arm may move at rest, across a hold and its resume, rad."""
RELEASED_RAD = 0.05
"""How far an arm let go mid-motion may settle, from 1 s after the release, rad."""


def patient_target_rad(joint, t, centre=0.0):
    """Return where the patient wants ``joint`` ``t`` s into his motion (faded in over 1 s)."""
    return centre + min(1.0, t) * AMPLITUDE_RAD[joint] * math.sin(
        2.0 * math.pi * FREQUENCY_HZ[joint] * t)


def settle(joint, settings=None):
    loop = ClosedLoop([joint], settings=settings, startup_brake_s=1.0)
    loop.run(4.0)
    return loop


def move(loop, joint, seconds):
    """Let the patient move ``joint`` for ``seconds`` (faded in over 1 s); return |Q_h| RMS."""
    plant = loop.plant
    start = plant.time_s
    centre = float(plant.positions_rad[0])
    torques = []

    def patient(lp):
        t = lp.plant.time_s - start
        lp.plant.set_patient_target(0, patient_target_rad(joint, t, centre))
        if t > 1.0:
            torques.append(float(lp.plant.human_torque_nm[0]))

    loop.run(seconds, patient)
    return float(np.sqrt(np.mean(np.square(torques))))


def release_and_watch(loop, seconds):
    """Let the patient go; return (valve changes per line after 1 s, largest |q - q_1s|)."""
    plant = loop.plant
    plant.set_patient_target(0, None)
    loop.run(1.0)
    q0 = float(plant.positions_rad[0])
    last = [loop.outputs[0].valve_a, loop.outputs[0].valve_b]
    changes = [0, 0]
    moved = [0.0]

    def watch(lp):
        out = lp.outputs[0]
        for k, code in enumerate((out.valve_a, out.valve_b)):
            changes[k] += code != last[k]
            last[k] = code
        moved[0] = max(moved[0], abs(float(lp.plant.positions_rad[0]) - q0))

    loop.run(seconds, watch)
    return changes, moved[0]


@pytest.mark.parametrize('joint', ['right_j3', 'right_j5'])
def test_the_servo_makes_a_moving_joint_transparent_and_lets_go_at_rest(joint):
    servo = settle(joint)
    rms = move(servo, joint, 9.0)
    # The control: the same motion with a servo that never engages (the trapped air's spring
    # and the joint's whole friction and inertia).
    never = dataclasses.replace(DriveSettings(control_period_s=1.0 / RATE_HZ),
                                patient_servo_engage_velocity_rad_s=100.0,
                                patient_servo_creep_rad=10.0)
    trapped = settle(joint, never)
    rms_trapped = move(trapped, joint, 9.0)
    print('{}: interaction RMS {:.3f} N m with the servo, {:.3f} N m without'.format(
        joint, rms, rms_trapped))
    assert rms <= TRANSPARENCY_RMS_NM
    assert rms < 0.75 * rms_trapped

    # Let go: after the linger the chambers are re-trapped where the joint is and the valves
    # rest (at most the reference ramp's last trims), where the servo switched them hundreds
    # of times a second; the arm, let go mid-motion, comes to rest on the trapped air.
    changes, moved = release_and_watch(servo, 4.0)
    print('{}: at rest {} valve changes (a, b), moved {:.4f} rad'.format(joint, changes, moved))
    assert sum(changes) <= 4
    assert moved < RELEASED_RAD


@pytest.mark.parametrize('while_moving', [False, True], ids=['at rest', 'while he moves'])
def test_a_hold_and_resume_in_patient_in_charge_keeps_the_arm(while_moving):
    # The drive holds (valves closed) for 3 s, as for a conflict on /joint_states, then
    # resumes; the patient lets go before the hold, or goes on moving through it.
    joints = ['right_j3', 'right_j5']
    loop = ClosedLoop(joints, startup_brake_s=1.0, supervised=True)
    loop.run(4.0)
    torque_steps = []
    if while_moving:
        centre = loop.plant.positions_rad.copy()
        start = loop.plant.time_s
        last = [None]

        def patient(lp):
            t = lp.plant.time_s - start
            for i, joint in enumerate(joints):
                lp.plant.set_patient_target(i, patient_target_rad(joint, t, centre[i]))
            qp = lp.plant.pneumatic_torque_nm
            if last[0] is not None:
                torque_steps.append(float(np.max(np.abs(qp - last[0]))))
            last[0] = qp

        loop.run(3.0, patient)
        loop.holding = True
        loop.run(3.0, patient)
        loop.holding = False
        loop.run(3.0, patient)
        for i in range(len(joints)):
            loop.plant.set_patient_target(i, None)
        assert max(torque_steps) <= 0.6, max(torque_steps)
    else:
        loop.run(2.0)
    q0 = loop.plant.positions_rad.copy()
    if not while_moving:
        loop.holding = True
        loop.run(3.0)
        loop.holding = False
    moved = [0.0]
    loop.run(6.0, lambda lp: moved.__setitem__(0, max(
        moved[0], float(np.max(np.abs(lp.plant.positions_rad - q0))))))
    assert [list(m.events) for m in loop.monitors] == [[], []]
    if while_moving:
        # Let go after the resume: the arm comes to rest where the patient left it.
        assert moved[0] < 0.1, moved[0]
    else:
        assert moved[0] < HELD_RAD, moved[0]


@pytest.mark.parametrize('joint', ['right_j3', 'right_j5'])
def test_the_servo_stays_transparent_with_commands_15_ms_late(joint):
    # A slow command path (the plant applies each valve command three cycles late), the fault
    # monitor told so: no fault, and the patient still feels no more than the bound.
    loop = ClosedLoop([joint], startup_brake_s=1.0, supervised=True, command_delay_cycles=3,
                      fault_config=FaultConfig(command_latency_s=0.02))
    loop.run(4.0)
    rms = move(loop, joint, 9.0)
    changes, moved = release_and_watch(loop, 4.0)
    print('{} with commands 15 ms late: interaction RMS {:.3f} N m, at rest {} valve changes, '
          'moved {:.4f} rad'.format(joint, rms, changes, moved))
    assert list(loop.monitors[0].events) == []
    assert rms <= TRANSPARENCY_RMS_NM
    assert moved < RELEASED_RAD
    # The late trims of the reference's last ramp overshoot and come back: a few more valve
    # changes at rest than on a prompt path, then none.
    assert sum(changes) <= 16
    later, _ = release_and_watch(loop, 4.0)
    assert later == [0, 0]


@pytest.mark.slow
@pytest.mark.parametrize('delay_s, echo', [(0.0, True), (0.010, True), (0.020, True),
                                           (0.030, True), (0.040, True), (0.020, False)],
                         ids=['0 ms', '10 ms', '20 ms', '30 ms', '40 ms', '20 ms, no echo'])
def test_a_late_path_keeps_the_patient_in_charge_or_turns_the_servo_off(delay_s, echo):
    # The lab plant, every valve command delay_s +- 5 ms late, the drive told nothing.  Up to
    # what the servo serves (patient_servo_max_latency_s, 30 ms, over the path's upper bound)
    # it acts; beyond, or before the path is measured, it stays off and says why (the trapped
    # air holds the joint): no limit cycle either way, no fault, the patient's torque bounded.
    joint = 'right_j3'
    hardware = LAB.replace(command_delay_s=delay_s, command_jitter_s=0.005 if delay_s else 0.0)
    loop = ClosedLoop([joint], startup_brake_s=1.0, supervised=True, hardware=hardware,
                      echo=echo)
    loop.run(4.0)
    rms = move(loop, joint, 9.0)
    blocked = loop.controllers[0].servo_blocked
    changes, moved = release_and_watch(loop, 4.0)
    estimate = loop.monitors[0].path.estimate
    print('{:.0f} ms, {}: interaction RMS {:.3f} N m, servo {}, path {} {:.1f}..{:.1f} ms, at '
          'rest {} valve changes, moved {:.4f} rad'.format(
              1e3 * delay_s, 'echo' if echo else 'no echo', rms, blocked or 'on',
              estimate.source, 1e3 * estimate.low_s, 1e3 * estimate.high_s, changes, moved))
    assert list(loop.monitors[0].events) == []
    assert rms <= LATE_TRANSPARENCY_RMS_NM
    if not echo:
        # The servo off keeps the valves at rest: the response has little to measure.
        assert blocked == 'the command path is not measured yet' or estimate.measured
    elif estimate.high_s <= loop.controllers[0].settings.patient_servo_max_latency_s:
        assert blocked is None and rms <= TRANSPARENCY_RMS_NM
    else:
        assert delay_s >= 0.030 and blocked.startswith('the command path takes up to')
    assert changes == [0, 0] and moved < RELEASED_RAD


def test_short_holds_on_a_late_command_path_raise_no_fault():
    # Commands three cycles late (the monitor told 20 ms), the patient moving both joints, and
    # forty one-cycle holds (as stale input gives): a command given in a hold is dated by the
    # last sample, so the late effect of the valves open before it is no fault.
    joints = ['right_j3', 'right_j5']
    loop = ClosedLoop(joints, startup_brake_s=1.0, supervised=True, command_delay_cycles=3,
                      fault_config=FaultConfig(command_latency_s=0.02))
    loop.run(4.0)
    start = loop.plant.time_s
    for k in range(40):
        t = loop.plant.time_s - start
        for i, joint in enumerate(joints):
            loop.plant.set_patient_target(i, patient_target_rad(joint, t))
        loop.holding = k % 2 == 1 and k < 39
        loop.run(0.1 if not loop.holding else 1.0 / RATE_HZ)
    loop.holding = False
    loop.run(1.0)
    assert [list(m.events) for m in loop.monitors] == [[], []]


def patient_moves(loop, joint, seconds, until=None):
    """Move ``joint`` as :func:`move` does, for ``seconds`` or until ``until(loop)``."""
    plant = loop.plant
    start, centre = plant.time_s, float(plant.positions_rad[0])
    for _ in range(int(seconds * RATE_HZ)):
        t = plant.time_s - start
        plant.set_patient_target(0, patient_target_rad(joint, t, centre))
        loop.cycle()
        if until is not None and t > 1.5 and until(loop):
            return True
    return until is None


@pytest.mark.parametrize('line_lost', [False, True], ids=['servo', 'a line lost meanwhile'])
def test_robot_in_charge_entered_while_the_patient_moves_holds_where_the_joint_is(line_lost):
    # robot_in_charge without a command holds the joint where it is when it takes over: not
    # at the set position the servo left behind (up to follow_threshold_rad away), nor at a
    # hold anchor from before a line was lost.
    joint = 'right_j5'
    loop = settle(joint)
    controller = loop.controllers[0]
    apart = (lambda lp: abs(float(lp.plant.positions_rad[0]) - controller.set_position_rad)
             > 0.04)
    assert patient_moves(loop, joint, 10.0, until=apart)
    if line_lost:
        controller.set_lost_lines({1})
        assert patient_moves(loop, joint, 1.0)
    controller.set_mode(ROBOT_IN_CHARGE)
    if line_lost:
        controller.set_lost_lines(())
    loop.cycle()
    q = float(loop.plant.positions_rad[0])
    print('robot goal {:.4f} rad, joint {:.4f} rad, set position {:.4f} rad'.format(
        controller.robot_goal_rad, q, controller.set_position_rad))
    assert abs(controller.robot_goal_rad - q) < 0.01


@pytest.mark.slow
def test_a_switch_to_patient_in_charge_on_a_late_path_keeps_the_arm():
    # From robot_in_charge the lines ramp down to the patient's pressures over seconds; the
    # torque line follows the falling other line a command path behind.  A servo engaged by
    # the motion that starts would follow it off (0.7-0.9 rad in 6 s at 20 ms before the
    # servo waited for the ramp's end); the trapped reference holds the arm instead.
    joints = ['right_j4', 'left_j6']
    late = LAB.replace(command_delay_s=0.02, command_jitter_s=0.005)
    worst = 0.0
    for seed in (0, 1):
        loop = ClosedLoop(joints, supervised=True, hardware=late, plant_kwargs={'seed': seed},
                          startup_brake_s=3.0)
        loop.run(5.0)
        start = np.array(loop.plant.positions_rad)
        loop.set_mode(ROBOT_IN_CHARGE)
        loop.run(4.0)
        loop.set_mode('patient_in_charge')
        trace = loop.trace(6.0)
        worst = max(worst, float(np.abs(trace['positions_rad'] - start).max()))
        assert not any(m.faults for m in loop.monitors)
    print('largest excursion after the switch: {:.3f} rad'.format(worst))
    assert worst < 0.1
