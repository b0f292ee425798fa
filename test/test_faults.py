"""
Faults injected in the closed loop: detection time, the state reached, how far the arm moved.

Most cases run the pure closed loop (:mod:`exo_pneumatic.sim.loop`: the same DriveController and
plant as the nodes) under the same :func:`supervised_step` the drive node calls, so the ROS
layer adds nothing; the last tests inject through the plant's ``fault.*`` parameters in the
in-process ROS stack and read ``drive_state`` and ``/diagnostics``.  Detection times are in
simulated time from the injection; the bounds are the ones documented in docs/reliability.md.
"""

import math
import random

from diagnostic_msgs.msg import DiagnosticArray
from exo_pneumatic.control import fault_monitor
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.fault_monitor import COMPENSATE
from exo_pneumatic.control.fault_monitor import DEGRADE
from exo_pneumatic.control.fault_monitor import ERROR
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import HOLD
from exo_pneumatic.control.fault_monitor import WARN
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.plant.hardware import LAB
from exo_pneumatic.plant.hardware import SLOW_LAB
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.diagnostics import status_level
from exo_pneumatic.ros.plant_node import parse_sensor_fault
from exo_pneumatic.ros.plant_node import SimPlant
from exo_pneumatic.sim.loop import ClosedLoop
from exo_pneumatic.wire import topics
import numpy as np
from probe import Probe
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

JOINT = 'right_j5'


def settled(mode):
    loop = ClosedLoop([JOINT], mode=mode, supervised=True)
    loop.run(4.0)
    assert not loop.monitors[0].events, loop.monitors[0].events
    return loop


def inject_and_run(loop, inject, then=None, seconds=3.0):
    """Inject, run; return (first fault, its detection delay s, largest |q - q0| rad)."""
    plant = loop.plant
    q0, t0 = float(plant.positions_rad[0]), plant.time_s
    inject(plant)
    if then is not None:
        then(loop)
    motion = [0.0]
    loop.run(seconds, lambda lp: motion.append(abs(float(lp.plant.positions_rad[0]) - q0)))
    events = loop.monitors[0].events
    assert events, 'fault not detected'
    return events[0], events[0].time_s - t0, max(motion)


def robot(loop):
    loop.set_mode(ROBOT_IN_CHARGE)


def patient(loop):
    loop.set_mode(PATIENT_IN_CHARGE)


def push(loop):
    loop.plant.set_human_torque(0, 1.0)


# name -> (mode, inject, then, kind, line, level, action, detection bound s, motion bound rad)
CASES = {
    'leak in the vacuum line (patient)': (
        PATIENT_IN_CHARGE, lambda p: p.set_leak(JOINT, 'b', 1e-10), None,
        'leak', 'b', WARN, COMPENSATE, 1.5, 0.03),
    'leak in the pressurised line (robot)': (
        ROBOT_IN_CHARGE, lambda p: p.set_leak(JOINT, 'a', 1e-10), None,
        'leak', 'a', WARN, COMPENSATE, 0.3, 0.01),
    'gross leak (robot)': (
        ROBOT_IN_CHARGE, lambda p: p.set_leak(JOINT, 'a', 5e-10), None,
        'vent', 'a', ERROR, DEGRADE, 0.05, 0.03),
    'valve stuck open to atmosphere (patient)': (
        PATIENT_IN_CHARGE, lambda p: p.set_stuck_valve(JOINT, 'a', 3), None,
        'vent', 'a', ERROR, DEGRADE, 0.02, 0.03),
    'valve stuck open to atmosphere (robot)': (
        ROBOT_IN_CHARGE, lambda p: p.set_stuck_valve(JOINT, 'a', 3), None,
        'vent', 'a', ERROR, DEGRADE, 0.02, 0.7),
    'valve stuck open to supply (robot)': (
        ROBOT_IN_CHARGE, lambda p: p.set_stuck_valve(JOINT, 'a', 1), None,
        'stuck_open', 'a', ERROR, DEGRADE, 0.02, 0.1),
    'valve stuck open to vacuum (patient)': (
        PATIENT_IN_CHARGE, lambda p: p.set_stuck_valve(JOINT, 'b', 2), None,
        'stuck_open', 'b', ERROR, DEGRADE, 0.2, 0.05),
    'valve stuck closed, then a mode switch': (
        PATIENT_IN_CHARGE, lambda p: p.set_stuck_valve(JOINT, 'b', 0), robot,
        'no_response', 'b', ERROR, DEGRADE, 0.1, 0.1),
    'supply lost, then a mode switch': (
        PATIENT_IN_CHARGE, lambda p: p.set_supply_pressure_pa(100e3), robot,
        'supply_lost', 'a', ERROR, DEGRADE, 0.6, 0.4),
    'vacuum lost, then a mode switch': (
        ROBOT_IN_CHARGE, lambda p: p.set_vacuum_pressure_pa(100e3), patient,
        # The vacuum is first needed ~1.7 s after the switch (line b ramps down at
        # ramp_rate_pa_s to p_atm + 10 kPa first, through the atmosphere valve).
        'vacuum_lost', 'b', ERROR, DEGRADE, 2.5, 0.45),
    'sensor jumps (offset 30 kPa)': (
        PATIENT_IN_CHARGE, lambda p: p.set_sensor_fault(JOINT, 'a', 'offset', 30e3), None,
        'jump', 'a', ERROR, HOLD, 0.01, 0.01),
    'sensor out of limits (700 kPa)': (
        PATIENT_IN_CHARGE, lambda p: p.set_sensor_fault(JOINT, 'a', 'out_of_range', 700e3),
        None, 'out_of_limits', 'a', ERROR, HOLD, 0.01, 0.01),
    'sensor freezes, then a push (robot)': (
        ROBOT_IN_CHARGE, lambda p: p.set_sensor_fault(JOINT, 'a', 'freeze'), push,
        'frozen', 'a', ERROR, HOLD, 0.05, 0.15),
}


@pytest.mark.parametrize('name', sorted(CASES))
def test_fault_detected_in_time_state_reached_arm_bounded(name):
    mode, inject, then, kind, line, level, action, detect_s, motion_rad = CASES[name]
    loop = settled(mode)
    fault, delay, motion = inject_and_run(loop, inject, then)
    print('{}: {} after {:.3f} s, arm moved {:.3f} rad'.format(name, fault.key, delay, motion))
    assert (fault.kind, fault.line, fault.level, fault.action) == (kind, line, level, action), (
        fault)
    assert delay <= detect_s
    assert motion <= motion_rad
    monitor = loop.monitors[0]
    if action == HOLD:
        assert loop.holds[0] is not None and loop.outputs[0] is None
        assert tuple(loop.plant.valves[0]) == (0, 0)
    else:
        assert loop.holds[0] is None
    if action == DEGRADE:
        assert loop.controllers[0].lost_lines == {'ab'.index(line)}
        # The lost line is commanded closed; the other one carries the gravity torque.
        assert loop.plant.valves[0]['ab'.index(line)] == 0
    if action == COMPENSATE:
        assert not loop.controllers[0].lost_lines
    assert monitor.level >= level


def test_leak_detected_through_sensor_noise():
    loop = ClosedLoop([JOINT], mode=ROBOT_IN_CHARGE, supervised=True,
                      plant_kwargs={'noise_std_pa': 100.0, 'seed': 5})
    loop.run(4.0)
    assert not loop.monitors[0].events
    loop.plant.set_leak(JOINT, 'a', 1e-10)
    loop.run(1.0)
    kinds = [(e.kind, e.line) for e in loop.monitors[0].events]
    assert kinds and kinds[0] == ('leak', 'a'), kinds


def test_leak_compensated_keeps_the_torque():
    loop = settled(ROBOT_IN_CHARGE)
    torque = float(loop.plant.pneumatic_torque_nm[0])
    loop.plant.set_leak(JOINT, 'a', 1e-10)
    loop.run(5.0)
    assert loop.monitors[0].faults['leak_a'].level == WARN
    assert float(loop.plant.pneumatic_torque_nm[0]) == pytest.approx(torque, abs=0.15)
    # The leak gone, the warning clears by itself after leak_clear_s.
    loop.plant.set_leak(JOINT, 'a', 0.0)
    loop.run(FaultConfig().leak_clear_s + 1.0)
    assert 'leak_a' not in loop.monitors[0].faults


@pytest.mark.parametrize('noise_pa', [0.0, 100.0])
def test_no_false_alarm_over_a_session(noise_pa):
    loop = ClosedLoop(['right_j5', 'left_j3', 'right_j1'], supervised=True,
                      plant_kwargs={'noise_std_pa': noise_pa, 'seed': 3})
    loop.run(3.0)
    for i in range(3):
        loop.plant.set_human_torque(i, 1.0)
    loop.run(2.0)
    loop.set_mode(ROBOT_IN_CHARGE)
    loop.run(2.0)
    for i in range(3):
        loop.plant.set_human_torque(i, -1.5)
    loop.run(2.0)
    loop.set_mode(PATIENT_IN_CHARGE)
    loop.run(2.0)
    assert all(not m.events for m in loop.monitors), [m.events for m in loop.monitors]


@pytest.mark.parametrize('joint', ['right_j5', 'right_j1', 'left_j3', 'right_j6'])
def test_robot_mode_never_drives_the_arm_past_its_range(joint):
    # The plant's hard stops widened to the piston stroke: only the drive keeps the range.
    loop = ClosedLoop([joint], mode=ROBOT_IN_CHARGE,
                      plant_overrides={'lower_rad': -1.9, 'upper_rad': 1.9})
    loop.run(3.0)
    spec = loop.specs[0]
    for end, beyond in ((spec.upper_rad, spec.upper_rad + 1.0),
                        (spec.lower_rad, spec.lower_rad - 1.0)):
        loop.controllers[0].set_command(beyond)
        trace = loop.trace(6.0, fields=('positions_rad', 'velocities_rad_s'))
        q, v = trace['positions_rad'][:, 0], abs(trace['velocities_rad_s'][:, 0])
        past = (q - end).max() if end > 0 else (end - q).max()
        near_end = abs(q - end) < 0.05
        print('{} to {:+.3f}: {:.4f} rad past the end, {:.2f} rad/s near it, {:.2f} '
              'rad/s at most'.format(joint, end, past, v[near_end].max(), v.max()))
        assert loop.outputs[0].set_position_rad == pytest.approx(end)
        assert past < 0.01
        assert v[near_end].max() < 0.4 and v[near_end].max() < 0.5 * v.max()


def test_fault_config_is_validated():
    with pytest.raises(ValueError, match='drift_pa must be a finite number > 0'):
        FaultConfig(drift_pa=-1.0)


# -- the monitor alone, on synthetic samples -----------------------------------------------------


def fed_monitor(samples, codes=(0, 0), config=FaultConfig()):
    """Feed ``(t, q, pa, pb)`` samples, commanding ``codes`` after each; return the monitor."""
    spec = default_spec(JOINT)
    monitor = FaultMonitor(spec, DriveSettings(), config)
    monitor.commanded(*codes)
    monitor.commanded(*codes)
    for t, q, pa, pb in samples:
        monitor.observe(t, q, pa, pb)
        monitor.commanded(*codes)
    return monitor


def closed_chamber(p0_a, p0_b, q_of_t, seconds=1.0, n=1.0):
    """Return samples of a tight closed chamber (eq. 6, 9) while the joint moves as q(t)."""
    g = PAPER_GEOMETRY
    r = g.reel_radius_m
    out = []
    for k in range(int(seconds * 200)):
        t = k * 0.005
        x = q_of_t(t) * r
        out.append((t, q_of_t(t), p0_a * (g.x0_m / (g.x0_m - x)) ** n,
                    p0_b * ((g.length_m - g.x0_m) / (g.length_m - g.x0_m + x)) ** n))
    return out


def test_a_tight_chamber_moved_by_the_patient_raises_nothing():
    samples = closed_chamber(300e3, 200e3, lambda t: 0.8 * math.sin(6.0 * t), seconds=2.0)
    assert not fed_monitor(samples).events


@pytest.mark.parametrize('drift_pa_s, kind, level', [
    (-20e3, 'leak', WARN), (-300e3, 'vent', ERROR), (20e3, 'stuck_open', ERROR)])
def test_drift_of_a_closed_line_is_classified(drift_pa_s, kind, level):
    samples = [(t, q, pa + drift_pa_s * t, pb) for t, q, pa, pb in
               closed_chamber(300e3, 200e3, lambda t: 0.0)]
    # Re-trimming restarts the segments: emulate it by opening a valve every 40 cycles.
    spec = default_spec(JOINT)
    monitor = FaultMonitor(spec, DriveSettings())
    for k, (t, q, pa, pb) in enumerate(samples):
        monitor.observe(t, q, pa, pb)
        monitor.commanded(1 if k % 40 == 39 else 0, 0)
    first = monitor.events[0]
    assert (first.kind, first.line, first.level) == (kind, 'a', level)
    assert first.rate_pa_s == pytest.approx(drift_pa_s, rel=0.01)


def test_a_frozen_reading_while_the_joint_moves_is_frozen_not_a_leak():
    samples = [(t, q, 300e3, pb) for t, q, _, pb in
               closed_chamber(300e3, 200e3, lambda t: 0.5 * t)]
    monitor = fed_monitor(samples)
    assert [e.key for e in monitor.events] == ['frozen_a']
    assert monitor.hold_reason.startswith('line a: sensor frozen')


def lab_readings(rng, q_rad, pa_pa, pb_pa, hardware=LAB):
    """Return one sample of a joint as the encoder and transducers of ``hardware`` read it."""
    enc, sensor = hardware.encoder, hardware.pressure

    def adc(value, step):
        return round(value / step) * step

    return (adc(q_rad + rng.normal(0.0, enc.noise_std_rad), enc.resolution_rad),
            adc(pa_pa + rng.normal(0.0, sensor.noise_std_pa), sensor.resolution_pa),
            adc(pb_pa + rng.normal(0.0, sensor.noise_std_pa), sensor.resolution_pa))


@pytest.mark.parametrize('moved_rad, frozen', [(0.0, False), (0.03, True)])
def test_a_run_of_same_readings_is_frozen_only_when_the_joint_moves_beyond_encoder_noise(
        moved_rad, frozen):
    # A still joint on the lab's sensors: a transducer at rest repeats its reading by chance
    # (a 76 Pa ADC step under 100 Pa of noise), and the encoder's noise moves the gas law's
    # prediction.  After a second of such samples, line a reads the same 20 times while the
    # encoder reads 2 noise deviations off (net prediction some 400 Pa, more than
    # freeze_min_pa, less than the residual noise allows), or while the joint moves 0.03 rad.
    rng = np.random.default_rng(7)
    spec = default_spec(JOINT)
    monitor = FaultMonitor(spec, DriveSettings())
    q0, pa0, pb0 = 0.3, 330e3, 245e3
    t = 0.0
    for _ in range(200):
        monitor.commanded(0, 0)
        monitor.observe(t, *lab_readings(rng, q0, pa0, pb0))
        t += 0.005
    assert not monitor.events
    g, n = DriveSettings().geometry, DriveSettings().geometry.polytropic_n
    last_q, pa_held, _ = lab_readings(rng, q0, pa0, pb0)
    end_q = q0 + 2.0 * LAB.encoder.noise_std_rad + moved_rad
    predicted = pa_held * ((g.chamber_volumes_m3(last_q, spec.stroke_centre_rad)[0]
                            / g.chamber_volumes_m3(end_q, spec.stroke_centre_rad)[0]) ** n - 1)
    assert abs(predicted) > FaultConfig().freeze_min_pa
    monitor.commanded(0, 0)
    monitor.observe(t, last_q, pa_held, pb0)
    volume_b0 = g.chamber_volumes_m3(q0, spec.stroke_centre_rad)[1]
    for k in range(1, 21):
        t += 0.005
        q_true = q0 + moved_rad * k / 20
        pb_true = pb0 * (volume_b0 / g.chamber_volumes_m3(q_true, spec.stroke_centre_rad)[1]) ** n
        q, _, pb = lab_readings(rng, q_true, pa0, pb_true)
        monitor.commanded(0, 0)
        monitor.observe(t, end_q if k == 20 else q, pa_held, pb)
    kinds = [e.key for e in monitor.events]
    assert kinds == (['frozen_a'] if frozen else []), kinds


def test_a_long_closed_segment_of_a_still_joint_does_not_drift_with_encoder_noise():
    # Five minutes at rest on the slow lab's sensors (twice the lab's encoder noise), both
    # lines closed near the floor as in patient_in_charge: the encoder's noise moves every
    # prediction of the gas law; a segment's drift summed interval by interval would grow
    # with their second-order share (a false stuck_open after about 90 s here).
    rng = np.random.default_rng(0)
    monitor = FaultMonitor(default_spec('left_j4'), DriveSettings())
    sensor = SLOW_LAB.pressure
    for line in (0, 1):
        monitor.set_sensor(line, sensor.noise_std_pa ** 2 + sensor.resolution_pa ** 2 / 12.0)
    for k in range(300 * 200):
        monitor.commanded(0, 0)
        monitor.observe(k * 0.005, *lab_readings(rng, 0.006, 36e3, 5.4e3, SLOW_LAB))
    assert not monitor.events, monitor.events


def fresh_lab_monitor(hardware):
    """Return a monitor of right_j3 told its transducers' stated variance, as a drive is."""
    monitor = FaultMonitor(default_spec('right_j3'), DriveSettings())
    sensor = hardware.pressure
    for line in (0, 1):
        monitor.set_sensor(line, sensor.noise_std_pa ** 2 + sensor.resolution_pa ** 2 / 12.0)
    return monitor


def test_fresh_monitors_on_noisy_sensors_raise_nothing_while_they_measure_the_noise():
    # The first closed intervals after a start are judged before the residual noise is
    # measured; the transducer's stated variance leaves out the encoder's share (about 190 Pa
    # of the 240 Pa here, more on the slow lab), and one fresh monitor in 26 raised a false
    # stuck_open or vent within 0.1 s on the slow lab's sensors.  Still joint, lines closed.
    rng = np.random.default_rng(1)
    for _ in range(300):
        monitor = fresh_lab_monitor(SLOW_LAB)
        for k in range(40):
            monitor.commanded(0, 0)
            monitor.observe(k * 0.005, *lab_readings(rng, 0.3, 330e3, 245e3, SLOW_LAB))
        assert not monitor.events, monitor.events


@pytest.mark.parametrize('rate_pa_s, kind', [(90e3, 'stuck_open'), (-150e3, 'vent')])
def test_a_valve_stuck_open_at_the_start_is_found_while_the_noise_is_measured(rate_pa_s, kind):
    # The same fresh start with line a closed and filling from a supply valve stuck open
    # (venting through an atmosphere valve stuck open): found within 0.1 s regardless.
    rng = np.random.default_rng(2)
    monitor = fresh_lab_monitor(SLOW_LAB)
    for k in range(20):
        monitor.commanded(0, 0)
        monitor.observe(k * 0.005, *lab_readings(rng, 0.3, 330e3 + rate_pa_s * k * 0.005,
                                                 245e3, SLOW_LAB))
    assert [e.key for e in monitor.events] == [kind + '_a'], monitor.events


def impact_samples(rng, leak_b_pa_s=0.0):
    """
    Return lab samples of right_j3 falling at 6.5 rad/s onto its end stop, both lines closed.

    A windup against the plant's startup brake did this in ``test_calibrate.py``.  The
    transducers lag the truth by 1 ms (a first-order lag over 0.1 ms steps, then noise and
    the ADC), so that their readings trail the gas law by some 1.2 kPa while the joint falls
    and catch up within a sample once it stops dead.  ``leak_b_pa_s``: line b also fills at
    this rate from the impact on (a supply valve stuck open).
    """
    spec = default_spec('right_j3')
    geometry, sensor = DriveSettings().geometry, LAB.pressure
    n = geometry.polytropic_n
    q_start, q_stop, speed = -0.2, spec.lower_rad, -6.5
    volumes0 = geometry.chamber_volumes_m3(q_start, spec.stroke_centre_rad)
    lagged = [340e3, 105e3]
    gain = 1.0 - math.exp(-1e-4 / sensor.lag_s)
    samples, filled = [], 0.0
    for step in range(5000):  # 0.5 s of 0.1 ms steps
        t = step * 1e-4
        q = max(q_start + speed * max(t - 0.2, 0.0), q_stop)
        volumes = geometry.chamber_volumes_m3(q, spec.stroke_centre_rad)
        if q == q_stop:
            filled += leak_b_pa_s * 1e-4
        true = (340e3 * (volumes0[0] / volumes[0]) ** n,
                105e3 * (volumes0[1] / volumes[1]) ** n + filled)
        lagged = [value + gain * (goal - value) for value, goal in zip(lagged, true)]
        if step % 50 == 0:
            q_read, pa, pb = lab_readings(rng, q, *lagged)
            samples.append((t, q_read, pa, pb))
    return samples


@pytest.mark.parametrize('leak_b_pa_s, found', [(0.0, []), (90e3, ['stuck_open_b'])])
def test_a_joint_that_stops_dead_at_its_end_stop_is_no_drift_of_lagging_noisy_sensors(
        leak_b_pa_s, found):
    # At the stop line b is compressed to half its volume at twice its pressure: the
    # encoder's noise moves its prediction some four times as much as at rest, and the
    # readings catch up with the lag.  Twenty impacts (the monitor before: a false
    # stuck_open in half of them); with a supply valve stuck open, found within 0.1 s.
    rng = np.random.default_rng(4)
    for _ in range(20 if not found else 3):
        monitor = fresh_lab_monitor(LAB)
        for t, q, pa, pb in impact_samples(rng, leak_b_pa_s):
            monitor.commanded(0, 0)
            monitor.observe(t, q, pa, pb)
        assert [e.key for e in monitor.events] == found, monitor.events
        if found:
            assert monitor.events[0].time_s <= 0.2 + 0.13 + 0.1  # within 0.1 s of the impact


def test_jump_limits_and_reset():
    samples = closed_chamber(300e3, 200e3, lambda t: 0.0, seconds=0.1)
    t, q, pa, pb = samples[-1]
    monitor = fed_monitor(samples + [(t + 0.005, q, pa + 20e3, pb)])
    assert [e.key for e in monitor.events] == ['jump_a']
    monitor = fed_monitor(samples + [(t + 0.005, q, pa, 620e3)])
    assert 'out_of_limits_b' in monitor.faults and monitor.level == ERROR
    monitor.reset()
    assert not monitor.faults and monitor.hold_reason is None and monitor.level == 0


def test_a_gap_in_the_input_is_not_compared_across():
    samples = closed_chamber(300e3, 200e3, lambda t: 0.0, seconds=0.1)
    t, q, pa, pb = samples[-1]
    # 0.5 s without samples (a dropout), then a different pressure: no jump, no drift.
    assert not fed_monitor(samples + [(t + 0.5, q, pa - 30e3, pb)]).events
    monitor = fed_monitor(samples)
    monitor.interrupt()
    monitor.observe(t + 0.005, q, pa - 30e3, pb)
    assert not monitor.events


LATE_PATHS = [(0.0, 0.0), (0.010, 0.005), (0.020, 0.005), (0.030, 0.005), (0.040, 0.005)]
"""Command paths (delay, +-jitter) of the plant, s: none, then 10 to 40 ms late +-5 ms."""


@pytest.mark.parametrize('echo', [True, False], ids=['echo', 'no echo'])
@pytest.mark.parametrize('delay_s, jitter_s', LATE_PATHS,
                         ids=['{:.0f} ms'.format(1e3 * d) for d, _ in LATE_PATHS])
def test_a_late_command_path_is_no_fault_and_a_robot_move_reaches(delay_s, jitter_s, echo):
    # The lab plant applies every valve command delay +- jitter late, as a slow driver or a
    # lab network would; nothing is broken and the drives are told nothing: they measure the
    # path (from the plant's echo, or without it from the pressure response).  Start-up, a
    # robot move of 0.5 rad, back to patient_in_charge.
    hardware = LAB.replace(command_delay_s=delay_s, command_jitter_s=jitter_s)
    goals = (0.5, -0.5)
    loop = ClosedLoop(['right_j3', 'right_j5'], supervised=True, hardware=hardware, echo=echo,
                      startup_brake_s=1.0)
    loop.run(4.0)
    loop.set_mode(ROBOT_IN_CHARGE)
    for controller, goal in zip(loop.controllers, goals):
        controller.set_command(goal)
    loop.run(5.0)
    errors = [abs(float(loop.plant.positions_rad[i]) - goal) for i, goal in enumerate(goals)]
    loop.set_mode(PATIENT_IN_CHARGE)
    loop.run(3.0)
    events = [[(e.kind, e.line) for e in m.events] for m in loop.monitors]
    estimate = loop.monitors[1].path.estimate
    print('{:.0f} +- {:.0f} ms, {}: faults {}, robot errors {} rad, path {:.1f} +- {:.1f} ms '
          '({})'.format(1e3 * delay_s, 1e3 * jitter_s, 'echo' if echo else 'no echo', events,
                        ['{:.4f}'.format(e) for e in errors], 1e3 * estimate.latency_s,
                        1e3 * estimate.jitter_s, estimate.source))
    assert events == [[], []]
    assert max(errors) < 0.01
    # Measured: the valves' own dead time (3 ms) and ramp add to the transport's delay.
    assert estimate.measured
    assert delay_s - jitter_s <= estimate.latency_s <= delay_s + jitter_s + 0.006


@pytest.mark.slow
@pytest.mark.parametrize('echo', [True, False], ids=['echo', 'no echo'])
def test_a_restarted_plant_is_a_new_time_base_and_no_fault(echo):
    # The drives ran 5 s on a plant (the path measured); the plant restarts: its stamps start
    # from 0 again, its lines are at p_atm, its brake on for 3 s (sim_plant's default startup
    # brake: the drives build their pressures meanwhile).  The drive node takes the
    # stamps going back as a restart (FaultMonitor.restart); the same drives then run on it.
    hardware = LAB.replace(command_delay_s=0.02, command_jitter_s=0.005)
    first = ClosedLoop(['right_j3', 'right_j5'], supervised=True, hardware=hardware, echo=echo,
                       startup_brake_s=1.0)
    first.run(5.0)
    # (Without the echo a resting joint's path may stay unmeasured: its valves rest too.)
    assert all(m.path.estimate.measured for m in first.monitors) or not echo
    again = ClosedLoop(['right_j3', 'right_j5'], supervised=True, hardware=hardware, echo=echo,
                       startup_brake_s=3.0)
    again.controllers, again.monitors = first.controllers, first.monitors
    for monitor in again.monitors:
        monitor.restart()
        assert not monitor.path.estimate.measured
    motion = [0.0]
    q0 = again.plant.positions_rad.copy()
    again.run(6.0, lambda lp: motion.append(float(abs(lp.plant.positions_rad - q0).max())))
    print('restarted, {}: moved {:.3f} rad, path {}'.format(
        'echo' if echo else 'no echo', max(motion), [m.path.estimate for m in again.monitors]))
    assert [[e.key for e in m.events] for m in again.monitors] == [[], []]
    assert all(m.path.estimate.measured for m in again.monitors) or not echo
    assert max(motion) < 0.05


REAL_FAULTS = ['valve stuck open to supply (robot)', 'valve stuck open to vacuum (patient)',
               'valve stuck open to atmosphere (robot)', 'leak in the pressurised line (robot)',
               'supply lost, then a mode switch']
"""The faults that must still be found on a realistic plant and a late command path."""


@pytest.mark.parametrize('echo', [True, False], ids=['echo', 'no echo'])
@pytest.mark.parametrize('delay_s', [None, 0.030], ids=['lab', '30 ms +- 5 ms'])
@pytest.mark.parametrize('name', REAL_FAULTS)
def test_real_faults_are_found_on_the_lab_plant_and_a_late_path(name, delay_s, echo):
    mode, inject, then, kind, line, level, action, detect_s, motion_rad = CASES[name]
    hardware = LAB if delay_s is None else LAB.replace(command_delay_s=delay_s,
                                                       command_jitter_s=0.005)
    loop = ClosedLoop([JOINT], mode=mode, supervised=True, hardware=hardware, echo=echo)
    loop.run(4.0)
    assert not loop.monitors[0].events
    fault, delay, motion = inject_and_run(loop, inject, then)
    print('{} on {}, {}: {} after {:.3f} s (ideal bound {:.3f} s), arm moved {:.3f} rad'.format(
        name, 'lab' if delay_s is None else '30 ms', 'echo' if echo else 'no echo', fault.key,
        delay, detect_s, motion))
    assert (fault.kind, fault.line, fault.action) == (kind, line, action), fault
    # Found: within the ideal plant's bound and what the path's latency (and, without the
    # echo, the longest a late command may take) adds; the arm stays bounded.
    latency = 0.0 if delay_s is None else delay_s + 0.005
    allowed = detect_s + latency + (0.0 if echo else FaultConfig().max_command_latency_s)
    assert delay <= allowed + 0.05
    assert motion <= 2.0 * motion_rad + 0.1


def test_the_event_history_is_bounded_over_a_long_run():
    # A fault that recurs and is reset for hours: the monitor keeps the newest events only.
    monitor = fed_monitor(closed_chamber(300e3, 200e3, lambda t: 0.0, seconds=0.1))
    t, q, pa, pb = 0.1, 0.0, 300e3, 200e3
    episodes = 20000
    for _ in range(episodes):
        monitor.observe(t, q, pa, pb)
        monitor.observe(t + 0.005, q, pa + 20e3, pb)
        assert 'jump_a' in monitor.faults
        monitor.reset()
        t += 0.01
    assert len(monitor.events) <= 1000
    assert len(monitor.events) == fault_monitor.MAX_EVENTS
    assert monitor.event_count == episodes
    assert monitor.events[-1].time_s == pytest.approx(t - 0.005)
    assert [e.key for e in monitor.events] == ['jump_a'] * len(monitor.events)


@pytest.mark.parametrize('state, monitor_level, level', [
    ('ok: patient_in_charge', 0, 0), ('ok: robot_in_charge (line a: leaks ...)', 1, 1),
    ('degraded: robot_in_charge (line a: vents ...)', 2, 2),
    ('hold: fault: line a: reading jumped', 2, 2), ('hold: pressure_b not finite', 0, 2),
    ('hold: joint_states malformed', 0, 2), ('hold: joint_states stale', 0, 1),
    ('hold: waiting for /joint_states and pressures', 0, 0), ('hold: drive stopped', 0, 0)])
def test_diagnostic_levels(state, monitor_level, level):
    assert status_level(state, monitor_level) == level


# -- over ROS: the plant's fault parameters, drive_state and /diagnostics ---------------------


def ros_stack(context):
    stack = Stack(context=context, joints=[JOINT], realtime=False,
                  drive_params={'diagnostics_period_s': 0.5})
    probe = Probe(context, {topics.joint_topic(JOINT, 'drive_state'): String,
                            topics.DIAGNOSTICS: DiagnosticArray})
    stack.add_node(probe)
    return stack, probe


def last_status(probe):
    msg = probe.last(topics.DIAGNOSTICS)
    assert msg is not None, 'no /diagnostics'
    status, = [s for s in msg.status if s.hardware_id == JOINT]
    return status, {kv.key: kv.value for kv in status.values}


def test_ros_leak_then_stuck_valve_injected_by_parameter(ros_context):
    stack, probe = ros_stack(ros_context)
    try:
        assert stack.run_for(3.0)
        status, values = last_status(probe)
        assert status.name == 'exo_pneumatic/right_j5' and status.level == b'\x00', status
        assert values['mode_source'].startswith('initial_mode')
        assert values['faults'] == 'none' and values['watchdog'] == 'ok'
        for key in ('line_a_chamber', 'line_b_valve', 'line_a_pressure', 'line_b_target',
                    'stiffness', 'effort', 'mode'):
            assert key in values
        probe.publish_mode(ROBOT_IN_CHARGE)
        assert stack.run_for(4.0)  # the stiffness ramp (about 3 s) has ended
        drive = stack.drives[JOINT]
        result, = stack.plant.set_parameters(
            [Parameter('fault.right_j5.leak_a_m3_s_pa', value=1e-10)])
        assert result.successful
        t0 = stack.plant.plant.time_s
        assert stack.spin_until(lambda: 'leak_a' in drive.monitor.faults, 30.0)
        assert drive.monitor.faults['leak_a'].time_s - t0 <= 0.3
        assert stack.run_for(1.0)
        status, values = last_status(probe)
        assert status.level == b'\x01' and 'leak' in status.message, status
        assert drive.state.startswith('ok: robot_in_charge (line a: leaks')
        assert values['mode_source'] == '/exo/mode'
        # A stuck vent on the other line: ERROR, degraded, latched until reset.
        result, = stack.plant.set_parameters(
            [Parameter('fault.right_j5.stuck_valve_b', value=3)])
        assert result.successful
        assert stack.run_for(1.0)
        assert drive.state.startswith('degraded: robot_in_charge'), drive.state
        status, _ = last_status(probe)
        assert status.level == b'\x02'
        assert 'degraded' in probe.last(topics.joint_topic(JOINT, 'drive_state')).data
        bad, = stack.plant.set_parameters([Parameter('fault.right_j5.sensor_a', value='x')])
        assert not bad.successful and 'sensor fault' in bad.reason
        stack.plant.set_parameters([Parameter('fault.right_j5.stuck_valve_b', value=-1),
                                    Parameter('fault.right_j5.leak_a_m3_s_pa', value=0.0)])
        client = probe.create_client(Trigger, topics.joint_topic(JOINT, 'reset_faults'))
        assert stack.spin_until(lambda: client.service_is_ready(), 10.0)
        future = client.call_async(Trigger.Request())
        assert stack.spin_until(future.done, 10.0)
        assert future.result().success and 'cleared' in future.result().message
        assert stack.run_for(2.0)
        assert drive.state == 'ok: robot_in_charge', drive.state
    finally:
        stack.shutdown()


def test_ros_sensor_dropout_holds_and_reports_error(ros_context):
    stack, probe = ros_stack(ros_context)
    try:
        assert stack.run_for(3.0)
        stack.plant.set_parameters([Parameter('fault.right_j5.sensor_b', value='dropout')])
        assert stack.run_for(1.0)
        drive = stack.drives[JOINT]
        assert drive.state == 'hold: pressure_b not finite', drive.state
        assert drive.last_valves == (0, 0)
        status, values = last_status(probe)
        assert status.level == b'\x02' and values['watchdog'] == 'hold'
        q = probe.joint_position(JOINT)
        assert stack.run_for(1.0)
        assert abs(probe.joint_position(JOINT) - q) < 0.01
        stack.plant.set_parameters([Parameter('fault.right_j5.sensor_b', value='')])
        assert stack.run_for(0.5)
        assert drive.state == 'ok: patient_in_charge'
        assert not math.isnan(drive.last_output.effort_nm)
    finally:
        stack.shutdown()


@pytest.mark.parametrize('leaf, value, check', [
    ('leak_a_m3_s_pa', 1e-10, lambda p: p.leak_conductances_m3_s_pa[0].tolist() == [1e-10, 0]),
    ('leak_b_m3_s_pa', 2e-10, lambda p: p.leak_conductances_m3_s_pa[0].tolist() == [0, 2e-10]),
    ('stuck_valve_a', 3, lambda p: tuple(p.effective_valves[0]) == (3, 0)),
    ('stuck_valve_b', 1, lambda p: tuple(p.effective_valves[0]) == (0, 1)),
    ('sensor_a', 'freeze', lambda p: p.sensor_faults[(JOINT, 'a')][0] == 'freeze'),
    ('sensor_b', 'offset:-2500', lambda p: p.sensor_faults == {(JOINT, 'b'): ('offset', -2500)}),
    ('sensor_b', 'out_of_range:2e6', lambda p: p.sensor_faults[(JOINT, 'b')][1] == 2e6),
    ('sensor_a', 'dropout', lambda p: math.isnan(p.measured_pressures_pa()[0][0])),
])
def test_plant_fault_parameters_reach_the_model(ros_context, leaf, value, check):
    plant = SimPlant(context=ros_context,
                     parameter_overrides=[Parameter('joint_names', value=[JOINT])])
    try:
        result, = plant.set_parameters([Parameter('fault.{}.{}'.format(JOINT, leaf),
                                                  value=value)])
        assert result.successful, result.reason
        assert check(plant.plant)
    finally:
        plant.destroy_node()


@pytest.mark.parametrize('text', ['bogus', 'offset', 'offset:abc', 'freeze:1', 'offset:nan'])
def test_bad_sensor_fault_parameter_is_refused(text):
    with pytest.raises(ValueError, match='sensor fault must be'):
        parse_sensor_fault(text)


def _evacuating(rate_per_s, noise_std_pa, seconds=0.4, p0_pa=20e3, seed=3):
    """Return samples of line a emptying through its vacuum valve at ``rate_per_s`` per s."""
    rng = random.Random(seed)
    return [(k * 0.005, 0.0, p0_pa * math.exp(-rate_per_s * k * 0.005)
             + rng.gauss(0.0, noise_std_pa), 200e3) for k in range(int(seconds * 200))]


def test_a_slow_vacuum_on_noisy_readings_is_judged_over_a_longer_window():
    # At 20 kPa a vacuum valve emptying a large chamber (0.9 of its pressure per second, as
    # a joint at its end stop does) moves the line about 900 Pa in the 0.05 s window, less
    # than the noise threshold of a 170 Pa transducer (4 residual deviations, 962 Pa): the
    # window grows until a working valve (at least half the pressure per second) must have
    # moved it beyond the noise.  Judged in 0.05 s windows it read as no_response.
    spec = default_spec(JOINT)
    config = FaultConfig()
    for rate_per_s, stuck in ((0.9, False), (0.0, True)):
        monitor = FaultMonitor(spec, DriveSettings(), config)
        monitor.set_sensor(0, 170.0 ** 2)
        monitor.set_sensor(1, 170.0 ** 2)
        threshold = 4.0 * monitor.path.noise_pa(0)
        assert threshold > rate_per_s * 20e3 * config.response_time_s
        monitor.commanded(2, 0)
        for t, q, pa, pb in _evacuating(rate_per_s, 170.0):
            monitor.observe(t, q, pa, pb)
            monitor.commanded(2, 0)
        kinds = [(e.kind, e.line) for e in monitor.events]
        if stuck:
            # A valve that does not act is still found, within RESPONSE_WINDOW_MAX windows.
            assert kinds[:1] == [('no_response', 'a')]
            first = monitor.events[0].time_s
            assert first <= fault_monitor.RESPONSE_WINDOW_MAX * config.response_time_s + 0.011
        else:
            assert kinds == []
