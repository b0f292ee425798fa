"""
The input decisions of a drive (control/drive_inputs.py), without ROS.

Each check of what a drive may act on, fed the samples a node would feed it, on clocks the
test sets: validity, staleness on the drive's clock and the wall clock, pairing of pressures
and joint states by stamp, a restarted source against two sources, the cycle rate, the valve
link with its settle time, retries and the start that latches.
"""

import math

from exo_pneumatic.control.drive_inputs import DriveInputs
from exo_pneumatic.control.drive_inputs import InputSettings
from exo_pneumatic.control.drive_inputs import INTERLEAVE_WINDOW_S
from exo_pneumatic.control.drive_inputs import LINK_ATTEMPTS
from exo_pneumatic.control.drive_inputs import LINK_RETRY_S
from exo_pneumatic.control.drive_inputs import LOSS_WINDOW_SAMPLES
from exo_pneumatic.control.drive_inputs import MAX_SAMPLE_LOSS
from exo_pneumatic.control.drive_inputs import RESUME_SAMPLE_LOSS
import pytest

PERIOD_S = 0.005


def running(wall_watchdog=True):
    """Return inputs that run: active, the valve link up and settled, both pressures fresh."""
    inputs = DriveInputs(InputSettings(wall_watchdog=wall_watchdog), '/exo/j/valves')
    inputs.active = True
    inputs.valve_subscribers(1)
    feed_pressures(inputs, 0.0)
    inputs.joint_state(0.0 + 1e-9, 0.0, 0.0, 0.0, 0.0)  # starts the settle clock
    return inputs


def feed_pressures(inputs, t, stamp=None, values=(2e5, 1e5)):
    for line, value in enumerate(values):
        assert inputs.pressure(line, value, t if stamp is None else stamp, t, t) is None


def sample(inputs, t, position=0.1, stamp=None):
    return inputs.joint_state(t if stamp is None else stamp, position, 0.0, t, t)


def test_a_settled_link_and_fresh_paired_inputs_run_a_cycle():
    inputs = running()
    feed_pressures(inputs, 0.05)
    assert sample(inputs, 0.05).hold == 'valve link settling'
    feed_pressures(inputs, 0.2)
    verdict = sample(inputs, 0.2)
    assert verdict.hold is None and verdict.restart is None
    assert verdict.sample == (0.2, 0.1, 0.0, 2e5, 1e5, True)
    assert (inputs.cycles, inputs.paired_cycles) == (1, 1)


def test_a_pressure_of_another_stamp_runs_the_cycle_but_not_the_monitor():
    inputs = running()
    feed_pressures(inputs, 0.2)
    assert sample(inputs, 0.2).sample.paired
    # The pressures of 0.205 were lost: the cycle runs on those of 0.2, unpaired.
    verdict = sample(inputs, 0.205)
    assert verdict.sample.paired is False and verdict.sample.pa_pa == 2e5
    assert (inputs.cycles, inputs.paired_cycles) == (2, 1)
    # Unstamped pressures belong to every sample.
    feed_pressures(inputs, 0.21, stamp=0.0)
    assert sample(inputs, 0.21).sample.paired


def test_the_share_of_samples_lost_counts_gaps_in_the_stamps_and_unpaired_samples():
    inputs = running()
    t = 0.2
    for _ in range(LOSS_WINDOW_SAMPLES):
        feed_pressures(inputs, t)
        assert sample(inputs, t).sample.paired
        t += PERIOD_S
    assert inputs.sample_loss_share == 0.0
    # every fifth sample lost: a fifth of the source's samples never arrive
    for k in range(5 * LOSS_WINDOW_SAMPLES):
        if k % 5:
            feed_pressures(inputs, t)
            assert sample(inputs, t).sample is not None
        t += PERIOD_S
    assert inputs.sample_loss_share == pytest.approx(0.2, abs=0.03)
    # whole again: the share decays; then samples without their pressures count
    for _ in range(5 * LOSS_WINDOW_SAMPLES):
        feed_pressures(inputs, t)
        sample(inputs, t)
        t += PERIOD_S
    assert inputs.sample_loss_share < 0.01
    for k in range(5 * LOSS_WINDOW_SAMPLES):
        feed_pressures(inputs, t, stamp=t - PERIOD_S if k % 10 == 0 else t)
        assert sample(inputs, t).sample.paired is bool(k % 10)
        t += PERIOD_S
    assert inputs.sample_loss_share == pytest.approx(0.1, abs=0.03)


def test_a_link_that_loses_most_samples_holds_until_it_is_better_again():
    inputs = running()
    t = 0.2
    holds = []
    for k in range(5 * LOSS_WINDOW_SAMPLES):  # seeded with an arrived one, then lost
        feed_pressures(inputs, t)
        if k < 20 or k % 5 < 3:
            holds.append(sample(inputs, t).hold)
        t += PERIOD_S
    assert holds[0] is None and holds[-1] == 'the link loses more than 25 % of the samples'
    assert inputs.missed_share > MAX_SAMPLE_LOSS
    shares = []
    while holds[-1] is not None:
        feed_pressures(inputs, t)
        holds.append(sample(inputs, t).hold)
        shares.append(inputs.missed_share)
        t += PERIOD_S
    # samples without their pressures are no missed samples
    for _ in range(2 * LOSS_WINDOW_SAMPLES):
        feed_pressures(inputs, t, stamp=t - PERIOD_S)
        assert sample(inputs, t).hold is None
        t += PERIOD_S
    # held below MAX_SAMPLE_LOSS still, resumed only below RESUME_SAMPLE_LOSS
    assert shares[-2] >= RESUME_SAMPLE_LOSS > shares[-1]
    assert any(share < MAX_SAMPLE_LOSS for share in shares[:-1])


def test_a_slower_source_and_an_outage_are_no_loss():
    inputs = running()
    t = 0.2
    for _ in range(LOSS_WINDOW_SAMPLES):  # a source at half the control rate
        feed_pressures(inputs, t)
        sample(inputs, t)
        t += 2 * PERIOD_S
    assert inputs.sample_loss_share == 0.0
    t += 0.5  # the link gone: the drive held (stale), the source did not lose samples
    feed_pressures(inputs, t)
    assert sample(inputs, t).sample is not None
    assert inputs.sample_loss_share == 0.0


@pytest.mark.parametrize('value, reason, cause', [
    (math.nan, 'pressure_a not finite', 'pressure_a: non-finite pressure'),
    (-1.0, 'pressure_a out of range (-1 Pa)', 'pressure_a: pressure outside [0, 2000000] Pa'),
    (3e6, 'pressure_a out of range (3000000 Pa)',
     'pressure_a: pressure outside [0, 2000000] Pa')])
def test_an_invalid_pressure_holds_naming_it(value, reason, cause):
    inputs = running()
    assert inputs.pressure(0, value, 0.2, 0.2, 0.2) == cause
    assert sample(inputs, 0.2).hold == reason
    assert inputs.pressures_pa == (None, 1e5)
    feed_pressures(inputs, 0.205)
    assert sample(inputs, 0.205).hold is None


def test_a_non_finite_joint_state_holds_and_does_not_refresh_the_watchdog():
    inputs = running()
    feed_pressures(inputs, 0.2)
    assert sample(inputs, 0.2).hold is None
    assert inputs.joint_state(0.205, math.nan, 0.0, 0.205, 0.205).hold == 'joint_states not finite'
    assert inputs.stale(0.2 + 0.026, 0.2 + 0.026)


@pytest.mark.parametrize('wall_watchdog', [True, False])
def test_stale_inputs_hold_on_the_drive_clock_and_on_the_wall_clock(wall_watchdog):
    inputs = running(wall_watchdog)
    feed_pressures(inputs, 0.2)
    assert sample(inputs, 0.2).hold is None
    assert not inputs.stale(0.224, 0.224)
    assert inputs.stale(0.226, 0.2)  # the drive's clock ran on
    # The drive's clock stood still (a paused simulation) but the wall clock ran on.
    assert inputs.stale(0.2, 0.3) == wall_watchdog
    verdict = inputs.joint_state(0.23, 0.0, 0.0, 0.23, 0.23)
    assert verdict.hold == 'pressure_a stale'


def test_the_cycle_rate_is_bounded_by_the_stamps():
    inputs = running()
    feed_pressures(inputs, 0.2)
    assert sample(inputs, 0.2).sample is not None
    skipped = sample(inputs, 0.202)
    assert skipped == (None, None, None)
    assert sample(inputs, 0.2046).sample is not None  # 0.9 of a period later


def test_stamps_that_go_back_once_are_a_restart_and_twice_are_two_sources():
    inputs = running()
    feed_pressures(inputs, 0.2)
    assert sample(inputs, 0.2).hold is None
    verdict = sample(inputs, 0.205, stamp=0.05)
    assert verdict.restart == 'joint_states restarted (stamps went back 0.150 s)'
    assert inputs.restarts_seen == 1
    assert not inputs.link_confirmed
    feed_pressures(inputs, 0.21)
    verdict = sample(inputs, 0.21, stamp=0.3)
    assert verdict.hold is None and verdict.restart is None  # forward again: one source
    verdict = sample(inputs, 0.215, stamp=0.06)  # back again within the window
    assert verdict.hold == 'conflict: joint_states from two sources (stamps went back 0.240 s)'
    assert inputs.notes[-1][0] == 'warning'
    late = 0.215 + INTERLEAVE_WINDOW_S + 0.01
    feed_pressures(inputs, late)
    verdict = sample(inputs, late, stamp=0.07)
    assert verdict.hold is None
    assert inputs.notes[-1] == ('info', 'joint_states from one source again')


def test_mixed_stamped_and_unstamped_samples_break_the_stream():
    inputs = running()
    feed_pressures(inputs, 0.2)
    assert sample(inputs, 0.2).hold is None
    verdict = inputs.joint_state(0.0, 0.0, 0.0, 0.205, 0.205)
    assert verdict.restart == 'joint_states restarted (stamped and unstamped samples)'


def test_the_valve_link_settles_retries_and_latches_only_after_every_attempt():
    inputs = DriveInputs(InputSettings(valve_link_settle_s=0.1), '/exo/j/valves')
    inputs.active = True
    feed_pressures(inputs, 0.0)
    assert sample(inputs, 0.0).hold == ('nobody takes /exo/j/valves (plant or hardware driver '
                                        'not up)')
    inputs.valve_subscribers(1)
    t = 0.005
    feed_pressures(inputs, t)
    assert sample(inputs, t).hold == 'valve link settling'
    t = 0.11
    attempts = 0
    while True:
        feed_pressures(inputs, t)
        verdict = sample(inputs, t)
        if verdict.hold is None:
            link = inputs.after_cycle(True, ['no_response'], 2e5, 1e5, t)
            attempts += 1
            if link == 'latched':
                break
            assert link == 'retry'
        else:
            assert verdict.hold == 'no response to the valve commands yet (retrying)'
        t += PERIOD_S
        assert t < 5.0
    assert attempts == LINK_ATTEMPTS
    assert t == pytest.approx(0.11 + (LINK_ATTEMPTS - 1) * LINK_RETRY_S, abs=2 * PERIOD_S)
    assert inputs.link_confirmed


def test_a_line_that_moves_confirms_the_link_and_a_lost_subscriber_restarts_it():
    inputs = running()
    assert inputs.after_cycle(True, [], 2e5, 1e5, 0.2) is None
    assert inputs.after_cycle(True, [], 2.01e5, 1e5, 0.205) is None
    assert not inputs.link_confirmed
    assert inputs.after_cycle(True, [], 2.03e5, 1e5, 0.21) is None
    assert inputs.link_confirmed
    # Once confirmed, a no-response fault is no longer retried: it latches as it is.
    assert inputs.after_cycle(True, ['no_response'], 2.03e5, 1e5, 0.215) is None
    assert inputs.valve_subscribers(0) is True
    assert not inputs.link_confirmed


@pytest.mark.parametrize('setup, reason', [
    (lambda i: setattr(i, 'active', False), 'inactive'),
    (lambda i: setattr(i, 'stopped', True), 'stopped'),
    (lambda i: setattr(i, 'graph_problem', 'conflict: another publisher'),
     'conflict: another publisher'),
    (lambda i: setattr(i, 'shared_problem', 'conflict: 2 publishers of /exo/mode'),
     'conflict: 2 publishers of /exo/mode')])
def test_every_hold_of_the_node_state_names_its_reason(setup, reason):
    inputs = running()
    feed_pressures(inputs, 0.2)
    setup(inputs)
    assert sample(inputs, 0.2).hold == reason


def test_no_clock_under_simulated_time_is_a_hold():
    inputs = running()
    inputs.uses_sim_time = True
    feed_pressures(inputs, 0.0)
    assert inputs.joint_state(0.2, 0.0, 0.0, 0.0, 0.2).hold == 'no /clock'
