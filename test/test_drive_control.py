"""Unit tests of the drive logic (no ROS, no plant): valve decisions, ramps, limits."""

import math

from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.drive_control import validate_mode
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import supervised_step
from exo_pneumatic.model import valve_codes
from exo_pneumatic.model.chamber import torque_at_pressures_nm
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.solver import solve
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.sim.loop import ClosedLoop
import numpy as np
import pytest

P_ATM = 100e3


def settled_controller(mode=PATIENT_IN_CHARGE, joint='right_j5', **settings):
    """Return a controller whose reference has reached its target (held at x = 0)."""
    controller = DriveController(default_spec(joint), DriveSettings(**settings), mode=mode)
    target = controller_target(controller)
    pa = P_ATM if target.a_open else target.pa0_pa
    pb = P_ATM if target.b_open else target.pb0_pa
    t = 0.0
    for _ in range(2000):
        out = controller.step(t, 0.0, 0.0, pa, pb)
        t += 0.005
        if controller.reference == target:
            break
    return controller, out


def controller_target(controller):
    spec = controller.spec
    s = controller.settings
    torque = controller.gravity.compensation_nm(spec.set_position_rad)
    config = solve(torque, controller.stiffness_targets[controller.mode], s.geometry,
                   s.p_floor_pa, s.p_ceil_pa)
    return config


@pytest.mark.parametrize('mode', ['patient_in_charge', 'robot_in_charge', 'assist_as_needed'])
def test_valid_modes(mode):
    assert validate_mode(mode) == mode


@pytest.mark.parametrize('mode', ['', 'PATIENT_IN_CHARGE', 'robot', None, 'idle'])
def test_invalid_modes_name_the_allowed_values(mode):
    with pytest.raises(ValueError, match='patient_in_charge, robot_in_charge'):
        validate_mode(mode)


@pytest.mark.parametrize('field, value', [
    ('p_floor_pa', 150e3), ('p_ceil_pa', 90e3), ('tolerance_pa', 0.0),
    ('control_period_s', -1.0), ('robot_stiffness_nm_per_rad', math.nan),
    ('max_torque_step_nm', math.inf), ('geometry', object()), ('ramp_rate_pa_s', True),
    ('patient_viscous_gain', 1.2), ('patient_inertia_gain', -0.1),
    ('patient_servo_release_velocity_rad_s', 0.1)])
def test_settings_reject_bad_values(field, value):
    with pytest.raises(ValueError, match=field.split('_')[0]):
        DriveSettings(**{field: value})


def test_first_step_resynchronises_without_a_torque_step():
    controller = DriveController(default_spec('right_j5'))
    out = controller.step(0.0, 0.2, 0.0, 180e3, 120e3)
    measured = torque_at_pressures_nm(180e3, 120e3)
    assert abs(out.reference_torque_nm - measured) <= controller.settings.max_torque_step_nm
    assert out.set_position_rad == pytest.approx(0.2)
    assert (out.valve_a, out.valve_b) == (valve_codes.CLOSED, valve_codes.CLOSED)


def test_reference_torque_changes_at_most_the_bound_per_cycle():
    controller = DriveController(default_spec('right_j3'), DriveSettings(max_torque_step_nm=0.2),
                                 mode=ROBOT_IN_CHARGE)
    previous = controller.step(0.0, 0.0, 0.0, 100e3, 100e3).reference_torque_nm
    steps = []
    for k in range(1, 600):
        out = controller.step(0.005 * k, 0.0, 0.0, 100e3, 100e3)
        steps.append(abs(out.reference_torque_nm - previous))
        previous = out.reference_torque_nm
    assert max(steps) <= 0.2 + 1e-9
    assert previous == pytest.approx(controller.gravity.compensation_nm(0.0), abs=1e-6)


def test_settled_lines_stay_closed_and_report_the_target():
    controller, out = settled_controller(ROBOT_IN_CHARGE)
    target = controller_target(controller)
    assert (out.valve_a, out.valve_b) == (valve_codes.CLOSED, valve_codes.CLOSED)
    assert out.target_pa_pa == pytest.approx(target.pa0_pa)
    assert out.target_pb_pa == pytest.approx(target.pb0_pa)
    assert out.stiffness_nm_per_rad == pytest.approx(target.stiffness_nm_per_rad, rel=1e-6)


@pytest.mark.parametrize('mode, line, delta_pa, expected', [
    # The higher line a regulates the torque against the measured line b; line b alone
    # follows its reference.  Above atmosphere a line vents to atmosphere, no vacuum used.
    (ROBOT_IN_CHARGE, 'a', -5e3, (valve_codes.SUPPLY, valve_codes.CLOSED)),
    (ROBOT_IN_CHARGE, 'a', +5e3, (valve_codes.ATMOSPHERE, valve_codes.CLOSED)),
    (ROBOT_IN_CHARGE, 'a', -1e3, (valve_codes.CLOSED, valve_codes.CLOSED)),
    (ROBOT_IN_CHARGE, 'a', +1e3, (valve_codes.CLOSED, valve_codes.CLOSED)),
    # Line b drifts up: it is trimmed back, and line a follows it to keep the torque.
    (ROBOT_IN_CHARGE, 'b', +5e3, (valve_codes.SUPPLY, valve_codes.ATMOSPHERE)),
    # Below atmosphere a low line is pulled by vacuum and a line refilled from atmosphere.
    (PATIENT_IN_CHARGE, 'b', +5e3, (valve_codes.ATMOSPHERE, valve_codes.VACUUM)),
    (PATIENT_IN_CHARGE, 'a', +5e3, (valve_codes.VACUUM, valve_codes.CLOSED)),
    # Line b 1 kPa low is within its tolerance; the torque line a follows it, held as close
    # as its gentle vacuum (about 0.5 kPa a cycle at 46 kPa) allows: a finer tolerance.
    (PATIENT_IN_CHARGE, 'b', -1e3, (valve_codes.VACUUM, valve_codes.CLOSED)),
    (PATIENT_IN_CHARGE, 'b', -0.3e3, (valve_codes.CLOSED, valve_codes.CLOSED))])
def test_closed_lines_are_retrimmed_only_beyond_tolerance(mode, line, delta_pa, expected):
    controller, _ = settled_controller(mode, joint='right_j5')
    target = controller_target(controller)
    assert not target.a_open and not target.b_open
    pa = target.pa0_pa + (delta_pa if line == 'a' else 0.0)
    pb = target.pb0_pa + (delta_pa if line == 'b' else 0.0)
    out = controller.step(100.0, 0.0, 0.0, pa, pb)
    assert (out.valve_a, out.valve_b) == expected


def test_open_target_line_vents_to_atmosphere():
    # 4 N m with the least stiffness: a open, b partly evacuated (profile A's phase 1).
    controller, out = settled_controller(PATIENT_IN_CHARGE, joint='right_j3')
    target = controller_target(controller)
    assert target.a_open
    assert out.valve_a == valve_codes.ATMOSPHERE
    assert math.isnan(out.target_pa_pa)


def test_never_supply_at_or_above_the_ceiling():
    controller, _ = settled_controller(ROBOT_IN_CHARGE, p_ceil_pa=300e3)
    controller.reference = controller.reference.__class__(False, 400e3, False, 300e3)
    out = controller.step(100.0, 0.0, 0.0, 300e3, 300e3)
    assert out.valve_a != valve_codes.SUPPLY
    assert out.target_pa_pa <= 300e3


def test_hold_closes_both_lines_and_resyncs_next_step():
    controller, _ = settled_controller(ROBOT_IN_CHARGE)
    assert controller.hold() == (valve_codes.CLOSED, valve_codes.CLOSED)
    out = controller.step(200.0, 0.05, 0.0, 250e3, 150e3)
    measured = torque_at_pressures_nm(250e3, 150e3)
    assert abs(out.reference_torque_nm - measured) <= controller.settings.max_torque_step_nm
    assert out.set_position_rad == pytest.approx(0.05)


def test_command_is_clamped_to_the_range():
    controller = DriveController(default_spec('right_j1'), mode=ROBOT_IN_CHARGE)
    assert controller.set_command(1.0) == pytest.approx(math.radians(7.5))
    assert controller.set_command(-1.0) == pytest.approx(-math.radians(7.5))
    with pytest.raises(ValueError, match='finite'):
        controller.set_command(math.nan)


def test_robot_set_position_moves_at_bounded_speed_and_stops_at_the_command():
    settings = DriveSettings(robot_max_velocity_rad_s=0.5, robot_max_lead_rad=0.0)
    controller = DriveController(default_spec('right_j5'), settings, mode=ROBOT_IN_CHARGE)
    controller.set_command(0.5)
    positions = []
    for k in range(400):
        out = controller.step(0.005 * k, 0.0, 0.0, 100e3, 100e3)
        positions.append(out.set_position_rad)
    speeds = [(b - a) / 0.005 for a, b in zip(positions, positions[1:])]
    assert max(speeds) <= 0.5 + 1e-9
    assert positions[-1] == pytest.approx(0.5)


def test_robot_set_position_slows_near_the_end_of_the_range():
    spec = default_spec('right_j1')
    settings = DriveSettings(robot_max_velocity_rad_s=0.5, slow_zone_rad=0.1,
                             robot_max_lead_rad=0.0)
    controller = DriveController(spec, settings, mode=ROBOT_IN_CHARGE)
    controller.set_command(spec.upper_rad)
    positions = [controller.step(0.005 * k, 0.0, 0.0, 100e3, 100e3).set_position_rad
                 for k in range(200)]
    last_speed = (positions[-1] - positions[-2]) / 0.005
    assert positions[-1] <= spec.upper_rad
    assert 0.0 <= last_speed < 0.5 * 0.5


def test_robot_set_position_leads_a_held_joint_by_the_lead_bound_at_most():
    controller = DriveController(default_spec('right_j5'), DriveSettings(), mode=ROBOT_IN_CHARGE)
    controller.set_command(0.5)
    for k in range(400):  # the joint held at 0.1 rad
        out = controller.step(0.005 * k, 0.1, 0.0, 100e3, 100e3)
    assert out.set_position_rad == pytest.approx(0.1 + DriveSettings().robot_max_lead_rad)
    for k in range(400, 800):  # let go: it follows the joint to the command
        out = controller.step(0.005 * k, out.set_position_rad, 0.0, 100e3, 100e3)
    assert out.set_position_rad == pytest.approx(0.5)


@pytest.mark.parametrize('lead_rad, peak_rad_s, stop', [(0.25, 3.0, False), (0.0, None, True)])
def test_a_robot_move_against_a_braked_joint_is_not_thrown_at_its_stop_once_released(
        lead_rad, peak_rad_s, stop):
    # right_j3 is sent to -0.8 rad while the plant's start-up brake holds it at 0 (a patient
    # who holds the arm back does the same); the brake lets go at 3 s.  Without the lead
    # bound the set position reaches -0.8 rad and the stiff spring throws the arm at over
    # 6 rad/s onto its end stop at -1.047 rad; with it, the arm is released 0.25 rad from
    # its set position and arrives at -0.8 rad without reaching the stop.
    spec = default_spec('right_j3')
    loop = ClosedLoop([spec.name], settings=DriveSettings(robot_max_lead_rad=lead_rad),
                      mode=ROBOT_IN_CHARGE, supervised=True, hardware=LAB, startup_brake_s=3.0)
    controller = loop.controllers[0]
    peak, lowest = 0.0, 0.0
    for k in range(8 * 200):
        if k == 100:
            controller.set_command(-0.8)
        loop.cycle()
        peak = max(peak, abs(float(loop.plant.velocities_rad_s[0])))
        lowest = min(lowest, float(loop.plant.positions_rad[0]))
    print('lead bound {} rad: peak {:.2f} rad/s, lowest {:.3f} rad'.format(
        lead_rad, peak, lowest))
    assert (lowest <= spec.lower_rad + 0.01) == stop
    if peak_rad_s is not None:
        assert peak <= peak_rad_s
    else:
        assert peak > 5.0
    assert float(loop.plant.positions_rad[0]) == pytest.approx(-0.8, abs=0.02)
    assert not loop.monitors[0].events


@pytest.mark.parametrize('value', [-1.0, math.nan, math.inf])
def test_stiffness_target_rejects_bad_values(value):
    controller = DriveController(default_spec('left_j4'))
    with pytest.raises(ValueError, match='stiffness'):
        controller.set_stiffness_target(ROBOT_IN_CHARGE, value)


def supervised_twelve_joints(seed: int) -> dict:
    """
    Run twelve supervised drives on the plant for 4 s and return what they did.

    A noisy plant (100 Pa, 0.1 mrad), the brakes released at 1 s; at 1.5 s a patient moves
    J5 (right_j5 is index 4) to 0.4 rad and a small leak starts on a line of index 9; at
    1.75 s index 2's valve a sticks open to atmosphere; at 2.5 s robot_in_charge, each joint
    sent to its own set position.
    """
    loop = ClosedLoop(JOINT_NAMES, startup_brake_s=1.0,
                      plant_kwargs={'noise_std_pa': 100.0, 'position_noise_std_rad': 1e-4,
                                    'seed': seed})
    plant = loop.plant
    monitors = [FaultMonitor(c.spec, c.settings) for c in loop.controllers]
    commands = [c.spec.lower_rad + (0.3 + 0.04 * i) * (c.spec.upper_rad - c.spec.lower_rad)
                for i, c in enumerate(loop.controllers)]
    stiffness = {PATIENT_IN_CHARGE: [0.0] * 12, ROBOT_IN_CHARGE: [0.0] * 12}
    air = [plant.air_used_kg.copy()]
    patient_at_switch = math.nan
    for cycle in range(800):
        if cycle == 300:
            plant.set_patient_target(4, 0.4)
            plant.set_leak(9, 'b', 2e-11)
        if cycle == 350:
            plant.set_stuck_valve(2, 'a', valve_codes.ATMOSPHERE)
        if cycle == 500:
            patient_at_switch = float(plant.positions_rad[4])
            loop.set_mode(ROBOT_IN_CHARGE)
            for controller, command in zip(loop.controllers, commands):
                controller.set_command(command)
        mode = ROBOT_IN_CHARGE if cycle >= 500 else PATIENT_IN_CHARGE
        pa, pb = plant.measured_pressures_pa()
        q = plant.measured_positions_rad()
        qd = plant.velocities_rad_s
        for i, controller in enumerate(loop.controllers):
            out, _ = supervised_step(controller, monitors[i], plant.time_s, float(q[i]),
                                     float(qd[i]), float(pa[i]), float(pb[i]))
            plant.set_valves(i, *((0, 0) if out is None else (out.valve_a, out.valve_b)))
            if out is not None and cycle >= 250 and (cycle < 500 or cycle >= 700):
                # settled in each mode: the stiffness it holds
                stiffness[mode][i] = max(stiffness[mode][i], out.stiffness_nm_per_rad)
        plant.advance(1.0 / loop.rate_hz)
        air.append(plant.air_used_kg.copy())
        if plant.time_s >= loop.startup_brake_s - 1e-9 and plant.braked.any():
            for i in range(len(loop.specs)):
                plant.set_brake(i, False)
    return {'events': [[(e.kind, e.line, e.action) for e in m.events] for m in monitors],
            'lost': [m.lost_lines for m in monitors], 'commands': commands,
            'positions': plant.positions_rad.copy(), 'pa': plant.pressures_a_pa.copy(),
            'pb': plant.pressures_b_pa.copy(), 'air': air, 'stiffness': stiffness,
            'patient_at_switch': patient_at_switch, 'specs': loop.specs,
            'settings': [c.settings for c in loop.controllers]}


@pytest.mark.slow
def test_twelve_supervised_drives_find_the_one_fault_track_and_stay_in_bounds():
    run = supervised_twelve_joints(seed=7)
    # The stuck vent is the only fault (line a lost, degraded); the small leak is no fault
    # within 2.5 s, and no drive raises a false one.
    assert run['events'][2] and {(line, action) for _, line, action in run['events'][2]} == {
        ('a', 'degrade')}
    assert run['lost'][2] == {0}
    assert all(not events for i, events in enumerate(run['events']) if i != 2), run['events']
    # Patient in charge: the patient moved J5 to within 0.01 rad of where they wanted.
    assert abs(run['patient_at_switch'] - 0.4) < 0.01
    # Robot in charge for 1.5 s: every healthy joint the patient leaves alone at its set
    # position within 0.025 rad.
    errors = run['positions'] - np.array(run['commands'])
    free = [i for i in range(12) if i not in (2, 4)]
    assert np.abs(errors[free]).max() < 0.025, errors
    # Stiff when the robot is in charge, soft when the patient is.
    for i in free:
        assert run['stiffness'][ROBOT_IN_CHARGE][i] > 3.0 * run['stiffness'][
            PATIENT_IN_CHARGE][i], i
    # Every line within the drives' floor and ceiling; the air used only grows.
    for settings, pa, pb in zip(run['settings'], run['pa'], run['pb']):
        assert settings.p_floor_pa - 1e3 <= min(pa, pb) and max(pa, pb) <= settings.p_ceil_pa
    air = np.array(run['air'])
    assert (np.diff(air, axis=0) >= 0.0).all() and (air[-1] > 0.0).all()


@pytest.mark.slow
def test_the_supervised_closed_loop_is_deterministic_for_a_seed():
    # What a regression test of speed-ups relies on: the same seed, the same run, exactly.
    first, again, other = (supervised_twelve_joints(seed) for seed in (7, 7, 8))
    for key in ('positions', 'pa', 'pb'):
        assert first[key].tolist() == again[key].tolist()
        assert first[key].tolist() != other[key].tolist()
    assert first['events'] == again['events']
