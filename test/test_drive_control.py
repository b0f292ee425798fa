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
from exo_pneumatic.sim.loop import ClosedLoop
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
    (PATIENT_IN_CHARGE, 'b', -1e3, (valve_codes.CLOSED, valve_codes.CLOSED))])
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
    settings = DriveSettings(robot_max_velocity_rad_s=0.5)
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
    settings = DriveSettings(robot_max_velocity_rad_s=0.5, slow_zone_rad=0.1)
    controller = DriveController(spec, settings, mode=ROBOT_IN_CHARGE)
    controller.set_command(spec.upper_rad)
    positions = [controller.step(0.005 * k, 0.0, 0.0, 100e3, 100e3).set_position_rad
                 for k in range(200)]
    last_speed = (positions[-1] - positions[-2]) / 0.005
    assert positions[-1] <= spec.upper_rad
    assert 0.0 <= last_speed < 0.5 * 0.5


@pytest.mark.parametrize('value', [-1.0, math.nan, math.inf])
def test_stiffness_target_rejects_bad_values(value):
    controller = DriveController(default_spec('left_j4'))
    with pytest.raises(ValueError, match='stiffness'):
        controller.set_stiffness_target(ROBOT_IN_CHARGE, value)


# Twelve supervised drives and the plant after 4 s (a leak, a valve stuck open to atmosphere,
# a patient, robot_in_charge from 2.5 s), computed before the drive, monitor and plant were
# optimised for speed (and again when patient_in_charge gained its torque servo while the
# patient moves a joint): they must still give these numbers (to rounding).
PINNED_POSITIONS = [
    -0.047624852394647844, -0.03804320434218101, 0.00975778234739842, -0.16007440669894935,
    0.26058459068451234, 0.004283002449246795, 0.012193410324655155, 0.019525890985953837,
    0.25896858456467736, 0.32494150696489954, 0.5070702881967298, 0.5597787215336388]
PINNED_PRESSURES_A = [
    174447.4947403955, 174987.63290784069, 99996.71063683355, 186621.64440105227,
    301507.09011855593, 165053.10415791214, 174690.4912208513, 177414.9270400113,
    248298.2164373083, 182755.28314663048, 190070.51436805015, 163522.0452783926]
PINNED_PRESSURES_B = [
    153226.40021223415, 153648.93957929703, 17856.766802566824, 155236.69187435677,
    175164.32954509108, 154143.52367578843, 156468.1919428686, 156062.9223266475,
    166279.3351072279, 156618.52022546023, 155013.6253906648, 155234.17134818647]
PINNED_AIR_KG = [
    0.00019552500000000008, 0.00020263500000000008, 1.422e-05, 0.0002275195921341002,
    0.0004229983867869969, 0.00016353000000000006, 0.00017775000000000007, 0.00018130500000000007,
    0.0003123328344805499, 0.00019907999513738592, 0.00022040835495895885, 0.00020619000000000008]
PINNED_VACUUM_KG = [
    0.00019284392210900707, 0.00019097287038138413, 0.00011027323625237875,
    0.00018452248973551089, 0.00018822551561087017, 0.0002078800645885444, 0.0001930885781544073,
    0.00019301776447346622, 0.00011908493682114563, 0.00018267122020589212, 0.0001737667884980824,
    0.0002189431773634755]
PINNED_OUTPUT_SUMS = [14843.041439575414, 28434.922761915313, 389.46561126977366]


def test_supervised_closed_loop_reproduces_pinned_values():
    loop = ClosedLoop(JOINT_NAMES, startup_brake_s=1.0,
                      plant_kwargs={'noise_std_pa': 100.0, 'position_noise_std_rad': 1e-4,
                                    'seed': 7})
    plant = loop.plant
    monitors = [FaultMonitor(c.spec, c.settings) for c in loop.controllers]
    sums = [0.0, 0.0, 0.0]  # effort, stiffness, set position over every output
    for cycle in range(800):
        if cycle == 300:
            plant.set_patient_target(4, 0.4)
            plant.set_leak(9, 'b', 2e-11)
        if cycle == 350:
            plant.set_stuck_valve(2, 'a', valve_codes.ATMOSPHERE)
        if cycle == 500:
            loop.set_mode(ROBOT_IN_CHARGE)
            for i, controller in enumerate(loop.controllers):
                spec = controller.spec
                controller.set_command(
                    spec.lower_rad + (0.3 + 0.04 * i) * (spec.upper_rad - spec.lower_rad))
        pa, pb = plant.measured_pressures_pa()
        q = plant.measured_positions_rad()
        qd = plant.velocities_rad_s
        for i, controller in enumerate(loop.controllers):
            out, _ = supervised_step(controller, monitors[i], plant.time_s, float(q[i]),
                                     float(qd[i]), float(pa[i]), float(pb[i]))
            plant.set_valves(i, *((0, 0) if out is None else (out.valve_a, out.valve_b)))
            if out is not None:
                sums[0] += out.effort_nm
                sums[1] += out.stiffness_nm_per_rad
                sums[2] += out.set_position_rad
        plant.advance(1.0 / loop.rate_hz)
        if plant.time_s >= loop.startup_brake_s - 1e-9 and plant.braked.any():
            for i in range(len(loop.specs)):
                plant.set_brake(i, False)
    assert [[(e.kind, e.line) for e in m.events] for m in monitors] == \
        [[]] * 2 + [[('supply_lost', 'a')]] + [[]] * 9
    assert monitors[2].lost_lines == {0}
    rel = 1e-9
    assert plant.positions_rad.tolist() == pytest.approx(PINNED_POSITIONS, rel=rel, abs=1e-12)
    assert plant.pressures_a_pa.tolist() == pytest.approx(PINNED_PRESSURES_A, rel=rel)
    assert plant.pressures_b_pa.tolist() == pytest.approx(PINNED_PRESSURES_B, rel=rel)
    assert plant.air_used_kg.tolist() == pytest.approx(PINNED_AIR_KG, rel=rel)
    assert plant.vacuum_used_kg.tolist() == pytest.approx(PINNED_VACUUM_KG, rel=rel)
    assert sums == pytest.approx(PINNED_OUTPUT_SUMS, rel=rel)
