"""
assist_as_needed: the adaptation law (control/assist.py) and the mode in the closed loop.

The law is checked against its closed forms (the decay's time constant, the steady state under
a constant error); the mode against the simulated plant (:mod:`exo_pneumatic.sim.loop`, no
ROS): a passive patient makes the drive stiffen, an active one lets it relax, bumplessly.
"""

import math

from exo_pneumatic.control.assist import adapt_stiffness
from exo_pneumatic.control.assist import AssistSettings
from exo_pneumatic.control.assist import forgetting_factor
from exo_pneumatic.control.assist import steady_stiffness_nm_per_rad
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.sim.loop import ClosedLoop
import numpy as np
import pytest

DT_S = 0.005
K_MIN = 0.0
K_MAX = 15.0


def run_law(stiffness, error_rad, seconds, settings, low=K_MIN, high=K_MAX):
    """Return the stiffness after ``seconds`` of cycles with a constant error, and its trace."""
    trace = [stiffness]
    for _ in range(int(round(seconds / DT_S))):
        stiffness = adapt_stiffness(stiffness, error_rad, DT_S, settings, low, high)
        trace.append(stiffness)
    return stiffness, np.array(trace)


# -- the law --------------------------------------------------------------------------------


def test_sustained_error_raises_the_stiffness_to_the_steady_state():
    settings = AssistSettings()
    error = 0.08
    steady = steady_stiffness_nm_per_rad(error, settings, K_MIN, K_MAX)
    assert steady == pytest.approx(settings.gain_nm_per_rad2_s * (error - settings.deadband_rad)
                                   * settings.forgetting_time_s)
    assert K_MIN < steady < K_MAX
    k, trace = run_law(K_MIN, error, 10 * settings.forgetting_time_s, settings)
    assert np.all(np.diff(trace) >= 0.0)  # it only rises
    assert k == pytest.approx(steady, rel=1e-3)
    # a larger error: more assistance, up to the ceiling and never beyond
    k_large, trace = run_law(K_MIN, 1.0, 10.0, settings)
    assert k_large == K_MAX and trace.max() == K_MAX


def test_without_error_the_stiffness_decays_to_k_min_with_the_forgetting_time():
    settings = AssistSettings(forgetting_time_s=2.0, max_rate_nm_per_rad_s=1000.0)
    low = 1.0
    k, trace = run_law(12.0, 0.0, settings.forgetting_time_s, settings, low=low)
    assert k - low == pytest.approx((12.0 - low) * math.exp(-1.0), rel=1e-9)
    assert np.all(np.diff(trace) <= 0.0)
    k, _ = run_law(12.0, 0.0, 12 * settings.forgetting_time_s, settings, low=low)
    assert k == pytest.approx(low, abs=1e-3) and k >= low
    # per cycle this is Emken's forgetting factor
    assert forgetting_factor(DT_S, 2.0) == pytest.approx(math.exp(-DT_S / 2.0))


def test_errors_within_the_deadband_do_not_raise_the_stiffness():
    settings = AssistSettings(deadband_rad=0.05)
    k, _ = run_law(K_MIN, 0.049, 5.0, settings)
    assert k == K_MIN
    k, _ = run_law(K_MIN, -0.049, 5.0, settings)
    assert k == K_MIN
    # just beyond it, the rise is that of the excess only
    k, _ = run_law(K_MIN, -0.06, 30.0, settings)
    assert k == pytest.approx(settings.gain_nm_per_rad2_s * 0.01 * settings.forgetting_time_s,
                              rel=1e-3)


def test_the_change_is_rate_limited_both_ways():
    settings = AssistSettings(gain_nm_per_rad2_s=1000.0, max_rate_nm_per_rad_s=4.0,
                              forgetting_time_s=0.1)
    k, rise = run_law(K_MIN, 0.5, 5.0, settings)
    steps = np.diff(rise)
    assert steps.max() == pytest.approx(4.0 * DT_S) and steps.min() >= 0.0
    # it takes K_MAX / rate to reach the ceiling
    assert k == K_MAX
    assert np.argmax(rise >= K_MAX) * DT_S == pytest.approx(K_MAX / 4.0, abs=2 * DT_S)
    _, fall = run_law(K_MAX, 0.0, 2.0, settings)
    assert np.diff(fall).min() == pytest.approx(-4.0 * DT_S)


def test_the_stiffness_stays_within_the_bounds():
    settings = AssistSettings()
    # a stiffness beyond the bounds is clipped first, then adapted
    assert adapt_stiffness(40.0, 1.0, DT_S, settings, 2.0, 10.0) == 10.0
    assert 10.0 - 10.0 * DT_S <= adapt_stiffness(40.0, 0.0, DT_S, settings, 2.0, 10.0) < 10.0
    assert adapt_stiffness(-5.0, 0.0, DT_S, settings, 2.0, 10.0) == 2.0
    assert adapt_stiffness(5.0, 3.0, DT_S, settings, 5.0, 5.0) == 5.0


@pytest.mark.parametrize('field, value', [
    ('gain_nm_per_rad2_s', -1.0), ('gain_nm_per_rad2_s', math.nan),
    ('forgetting_time_s', 0.0), ('forgetting_time_s', math.inf), ('deadband_rad', -0.01),
    ('max_rate_nm_per_rad_s', 0.0), ('max_stiffness_nm_per_rad', -2.0),
    ('deadband_rad', 'wide'), ('gain_nm_per_rad2_s', True)])
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        AssistSettings(**{field: value})


@pytest.mark.parametrize('kwargs, match', [
    ({'dt_s': 0.0}, 'dt_s'), ({'dt_s': math.nan}, 'dt_s'),
    ({'error_rad': math.nan}, 'error_rad'), ({'stiffness_nm_per_rad': math.inf}, 'stiffness'),
    ({'min_stiffness_nm_per_rad': -1.0}, 'min_stiffness'),
    ({'max_stiffness_nm_per_rad': 1.0, 'min_stiffness_nm_per_rad': 2.0}, 'max_stiffness')])
def test_bad_inputs_are_refused(kwargs, match):
    args = {'stiffness_nm_per_rad': 3.0, 'error_rad': 0.1, 'dt_s': DT_S,
            'settings': AssistSettings(), 'min_stiffness_nm_per_rad': 0.0,
            'max_stiffness_nm_per_rad': 15.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        adapt_stiffness(**args)


def test_drive_settings_refuse_what_is_not_assist_settings():
    with pytest.raises(ValueError, match='assist must be an AssistSettings'):
        DriveSettings(assist={'gain_nm_per_rad2_s': 1.0})


# -- the mode in the drive ------------------------------------------------------------------


def test_the_mode_enters_at_the_least_stiffness_keeps_the_command_and_reports_tracking():
    controller = DriveController(default_spec('right_j5'), mode=ROBOT_IN_CHARGE)
    controller.set_command(0.3)
    controller.set_mode(ASSIST_AS_NEEDED)
    assert controller.assist_stiffness_nm_per_rad == controller.stiffness_targets[
        PATIENT_IN_CHARGE]
    assert controller.command_rad == 0.3
    out = controller.step(0.0, 0.1, 0.0, 150e3, 150e3)
    assert out.tracking_error_rad == pytest.approx(0.2)
    assert controller.assist_stiffness_nm_per_rad > 0.0
    # the ceiling is this mode's stiffness target; never below the patient target
    controller.set_stiffness_target(ASSIST_AS_NEEDED, 4.0)
    for k in range(2000):
        controller.step(0.005 * (k + 1), 0.1, 0.0, 150e3, 150e3)
    assert controller.assist_stiffness_nm_per_rad == 4.0


# -- the mode in the closed loop ------------------------------------------------------------

AMPLITUDE_RAD = 0.4
FREQUENCY_HZ = 0.3
PASSIVE_S = 4.0
ACTIVE_S = 4.0


def reference_rad(t):
    envelope = 0.5 - 0.5 * math.cos(math.pi * min(t, 1.0))
    return envelope * AMPLITUDE_RAD * math.sin(2.0 * math.pi * FREQUENCY_HZ * t)


def play_exercise(assist=None):
    """
    Run right_j5 through a passive, then an active, exercise in assist_as_needed.

    :returns: dict of arrays: time from the exercise's start, adapted and measured stiffness,
        tracking error, reference torque; and the reference torque across the switches.
    """
    settings = DriveSettings(assist=assist or AssistSettings())
    loop = ClosedLoop(['right_j5'], settings=settings, startup_brake_s=2.0)
    controller = loop.controllers[0]
    torque = []

    def keep_torque(loop):
        torque.append(loop.outputs[0].reference_torque_nm)

    loop.run(3.0, keep_torque)
    loop.set_mode(ASSIST_AS_NEEDED)
    start = loop.plant.time_s
    rows = []
    for _ in range(int(round((PASSIVE_S + ACTIVE_S) * loop.rate_hz))):
        t = loop.plant.time_s - start
        controller.set_command(reference_rad(t))
        if t >= PASSIVE_S:
            loop.plant.set_patient_target(0, reference_rad(t))
        loop.cycle()
        out = loop.outputs[0]
        rows.append((t, controller.assist_stiffness_nm_per_rad, out.stiffness_nm_per_rad,
                     reference_rad(t) - loop.plant.positions_rad[0]))
        keep_torque(loop)
    loop.plant.set_patient_target(0, None)
    loop.set_mode(PATIENT_IN_CHARGE)
    loop.run(2.0, keep_torque)
    rows = np.array(rows)
    return {'time_s': rows[:, 0], 'adapted': rows[:, 1], 'measured': rows[:, 2],
            'error_rad': rows[:, 3], 'reference_torque_nm': np.array(torque),
            'max_torque_step_nm': settings.max_torque_step_nm}


@pytest.fixture(scope='module')
def exercise():
    return play_exercise()


def part(run, name, start, end):
    mask = (run['time_s'] >= start) & (run['time_s'] < end)
    return run[name][mask]


def rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


def test_stiffness_rises_while_the_patient_is_passive(exercise):
    measured = part(exercise, 'measured', 0.0, PASSIVE_S)
    adapted = part(exercise, 'adapted', 0.0, PASSIVE_S)
    assert adapted[0] == pytest.approx(0.0, abs=0.1)
    assert measured[:20].max() < 2.5  # the least stiffness of the joint at the start
    assert adapted.max() > 6.0 and measured.max() > 6.0
    # the drive realises what it adapts: the trapped air's K follows the adapted target
    late = part(exercise, 'measured', 2.0, PASSIVE_S)
    assert np.median(late) == pytest.approx(np.median(part(exercise, 'adapted', 2.0,
                                                           PASSIVE_S)), abs=1.0)


def test_stiffness_decays_while_the_patient_does_the_work(exercise):
    at_switch = part(exercise, 'adapted', PASSIVE_S - 0.05, PASSIVE_S)[-1]
    end = part(exercise, 'adapted', PASSIVE_S + ACTIVE_S - 0.05, PASSIVE_S + ACTIVE_S)[-1]
    assert end < 0.5 * at_switch
    measured_end = part(exercise, 'measured', PASSIVE_S + ACTIVE_S - 0.5,
                        PASSIVE_S + ACTIVE_S)
    measured_before = part(exercise, 'measured', PASSIVE_S - 0.5, PASSIVE_S)
    assert np.median(measured_end) < 0.5 * measured_before.mean()
    # he tracks better than the drive alone did, with less assistance
    assert rms(part(exercise, 'error_rad', PASSIVE_S, PASSIVE_S + ACTIVE_S)) < 0.5 * rms(
        part(exercise, 'error_rad', 1.0, PASSIVE_S))


def test_the_adaptation_is_what_moves_the_passive_arm(exercise):
    # The same passive exercise without adaptation (no gain: the least stiffness throughout)
    # tracks far worse: the rise of the stiffness is the assistance.
    flat = play_exercise(AssistSettings(gain_nm_per_rad2_s=0.0))
    assert part(flat, 'adapted', 0.0, PASSIVE_S).max() == 0.0
    assert rms(part(exercise, 'error_rad', 1.0, PASSIVE_S)) < 0.7 * rms(
        part(flat, 'error_rad', 1.0, PASSIVE_S))


def test_entering_adapting_and_leaving_are_bumpless(exercise):
    steps = np.abs(np.diff(exercise['reference_torque_nm']))
    assert steps.max() <= exercise['max_torque_step_nm'] + 1e-9
