"""
The command path of a drive (control/command_path.py): what was in force at the valves, when.

Unit tests without ROS and without the plant: the bounds an unmeasured path judges with, the
echo's exact answer and its latency samples, the response fit on synthetic residuals (latency
recovered, noise alone refused), the Smith predictor's commands in flight; then the path
measured in the closed loop against a plant that applies every command late, with and without
the echo.
"""

import math

from exo_pneumatic.control.command_path import CommandPath
from exo_pneumatic.control.command_path import ECHO_EXPECTED_S
from exo_pneumatic.control.command_path import fit_latency
from exo_pneumatic.control.command_path import MIN_SAMPLES
from exo_pneumatic.control.command_path import PathSettings
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.sim.loop import ClosedLoop
import numpy as np
import pytest

PERIOD_S = 0.005


def test_an_unmeasured_path_judges_an_interval_only_after_the_longest_latency():
    path = CommandPath(PathSettings(max_latency_s=0.1))
    assert path.estimate.source == 'none'
    assert (path.estimate.low_s, path.estimate.high_s) == (0.0, 0.1)
    # Closed since the start: any interval before the first change is closed.
    assert path.in_force(0, 0.995, 1.0).code == CLOSED
    path.sent(1.0, SUPPLY, CLOSED)
    assert path.in_force(0, 1.0, 1.005).code is None  # may have opened within
    assert path.in_force(0, 1.095, 1.1).code is None
    assert path.in_force(0, 1.1, 1.105).code == SUPPLY
    assert path.in_force(1, 1.1, 1.105).code == CLOSED  # line b never changed
    path.sent(1.2, CLOSED, CLOSED)
    # The close may act at once (low 0) or 0.1 s later: nothing is known in between.
    assert path.in_force(0, 1.195, 1.2).code == SUPPLY
    assert path.in_force(0, 1.2, 1.205).code is None
    assert path.in_force(0, 1.3, 1.305).code == CLOSED
    in_force = path.in_force(0, 1.3, 1.305)
    assert (in_force.known, in_force.since_s, in_force.before) == (False, 1.2, SUPPLY)


def test_without_the_echo_of_a_sample_the_estimate_yields_to_the_newest_echo():
    # A lossy link: the echo of a sample may be lost, and so may a valve command with its
    # repeats.  The estimate says the close of 1.0 s acted by 1.0 s + the longest latency;
    # the echo of an earlier sample says the vent is still applied at 1.04 s: the intervals
    # after it are not taken for closed until an echo shows the close applied.
    path = CommandPath(PathSettings(max_latency_s=0.02, valve_margin_s=0.003))
    path.sent(0.9, ATMOSPHERE, CLOSED)
    path.sent(1.0, CLOSED, CLOSED)
    assert path.in_force(0, 1.045, 1.05).code == CLOSED  # no echo yet: the estimate
    path.echo(1.04, (ATMOSPHERE, CLOSED), (0.14, 1.04))
    assert path.in_force(0, 1.045, 1.05).code is None  # contradicted
    assert path.in_force(1, 1.045, 1.05).code == CLOSED  # line b agrees
    # The echo shows the close applied at 1.043: closed only from that (and the valves'
    # margin) on, on the estimate as on the echo.
    path.echo(1.045, (CLOSED, CLOSED), (0.002, 1.045))
    assert path.in_force(0, 1.045, 1.05).code is None
    assert path.in_force(0, 1.05, 1.055).code == CLOSED
    # An echo older than the time the estimate gives a change is no contradiction.
    path.sent(1.1, SUPPLY, CLOSED)
    path.echo(1.105, (CLOSED, CLOSED), (0.062, 1.105))
    assert path.in_force(0, 1.125, 1.13).code == SUPPLY


def test_where_the_plant_echoes_an_interval_whose_echo_was_lost_is_not_judged():
    # Commands and echoes travel the same lossy link: a sample's echo lost, the command
    # sent may be lost too, so what was sent says nothing certain; judged again with the
    # next echo, and on the estimate once the plant has not echoed for ECHO_EXPECTED_S.
    path = CommandPath(PathSettings(max_latency_s=0.02, valve_margin_s=0.003))
    path.echo(1.0, (CLOSED, CLOSED), (1.0, 1.0))
    assert path.in_force(0, 0.995, 1.0) == (CLOSED, True, 0.0, CLOSED)
    path.sent(1.0, SUPPLY, CLOSED)
    assert path.in_force(0, 1.045, 1.05).code is None  # the echo of 1.05 was lost
    assert path.in_force(1, 1.045, 1.05).code is None
    path.echo(1.055, (SUPPLY, CLOSED), (0.05, 1.055))
    assert path.in_force(0, 1.05, 1.055).code == SUPPLY
    later = 1.055 + ECHO_EXPECTED_S + 0.01
    assert path.in_force(0, later - 0.005, later).code == SUPPLY  # no echo: the estimate


def test_an_echo_that_still_shows_another_code_after_the_bound_contradicts_the_command():
    path = CommandPath(PathSettings(max_latency_s=0.02, valve_margin_s=0.003))
    assert not path.echo_contradicts()  # no echo yet
    path.sent(1.0, SUPPLY, CLOSED)
    path.echo(1.01, (CLOSED, CLOSED), (1.01, 1.01))
    assert not path.echo_contradicts()  # still under way (bound 20 ms + 3 ms)
    path.echo(1.025, (CLOSED, CLOSED), (1.025, 1.025))
    assert path.echo_contradicts()  # lost, with its repeats
    path.echo(1.03, (SUPPLY, CLOSED), (0.002, 1.03))
    assert not path.echo_contradicts()
    path.sent(1.1, CLOSED, CLOSED)  # line b was never the matter; now line a again
    path.echo(1.2, (SUPPLY, CLOSED), (0.172, 1.2))
    assert path.echo_contradicts()


def test_the_codes_that_may_act_over_an_interval_of_lost_samples_count_the_commands_sent():
    # The echo of the interval's end names its code and the one before; commands sent over
    # a longer interval (samples lost) may have opened others as well.
    path = CommandPath(PathSettings(max_latency_s=0.02, valve_margin_s=0.003))
    path.sent(1.0, SUPPLY, CLOSED)
    path.sent(1.02, ATMOSPHERE, CLOSED)
    path.sent(1.04, CLOSED, CLOSED)
    path.echo(1.0, (CLOSED, CLOSED), (1.0, 1.0))
    path.echo(1.08, (CLOSED, CLOSED), (0.035, 1.08))
    assert path.possible_codes(0, 1.0, 1.08) >= {SUPPLY, ATMOSPHERE, CLOSED}


def test_the_echo_says_what_was_in_force_and_gives_one_latency_sample_per_change():
    path = CommandPath(PathSettings(valve_margin_s=0.003))
    path.echo(1.0, (CLOSED, CLOSED), (1.0, 1.0))
    latencies = (0.012, 0.017, 0.0135)
    t = 1.0
    for k, latency in enumerate(latencies):
        t += 0.1
        code = SUPPLY if k % 2 == 0 else CLOSED
        path.sent(t, code, CLOSED)
        stamp = t + 0.05
        path.echo(stamp, (code, CLOSED), (stamp - (t + latency), stamp))
        in_force = path.in_force(0, stamp - PERIOD_S, stamp)
        assert in_force == (code, True, pytest.approx(t + latency), in_force.before)
    estimate = path.estimate
    assert estimate.source == 'echo' and estimate.samples == MIN_SAMPLES == 3
    assert estimate.latency_s == pytest.approx(sum(latencies) / 3)
    assert estimate.jitter_s == pytest.approx(float(np.std(latencies)))
    assert estimate.low_s == pytest.approx(0.012 - 0.003)
    assert estimate.high_s == pytest.approx(0.017 + 0.003)
    path.sent(2.0, VACUUM, CLOSED)
    # Applied 2 ms before the interval began: the valve may still be switching.
    path.echo(2.01, (VACUUM, CLOSED), (0.007, 1.0))
    assert path.in_force(0, 2.005, 2.01) == (None, True, pytest.approx(2.003), SUPPLY)
    path.echo(2.03, (VACUUM, CLOSED), (0.027, 1.0))
    assert path.in_force(0, 2.025, 2.03) == (VACUUM, True, pytest.approx(2.003), SUPPLY)
    # No echo of that sample (lost): the plant echoes, so the interval is not judged ...
    assert path.in_force(0, 2.03, 2.035).code is None
    # ... until the plant has not echoed for ECHO_EXPECTED_S: then the estimate answers.
    later = 2.03 + ECHO_EXPECTED_S + 0.005
    assert path.in_force(0, later - 0.005, later) == (VACUUM, False, 2.0, SUPPLY)


def test_an_applied_change_nobody_sent_gives_no_sample():
    path = CommandPath()
    path.echo(1.0, (SUPPLY, CLOSED), (0.5, 1.0))  # first echo: a state, not a change
    path.echo(1.1, (CLOSED, CLOSED), (0.02, 1.1))  # a valve watchdog closed it
    assert path.estimate.samples == 0


def _synthetic(latency_s, noise_pa, seed=0):
    """Residuals of a line whose commands act ``latency_s`` late (supply 600 kPa/s)."""
    rng = np.random.default_rng(seed)
    changes = [(-1.0, CLOSED), (0.02, SUPPLY), (0.035, CLOSED), (0.09, SUPPLY), (0.1, CLOSED),
               (0.15, ATMOSPHERE), (0.17, CLOSED)]
    ends = np.arange(PERIOD_S, 0.25 + 1e-9, PERIOD_S)
    starts = ends - PERIOD_S
    pressure = np.full(len(ends), 200e3)
    fine = np.arange(0.0, 0.25, 1e-5)
    code_at = np.array([[c for t, c in changes if t <= x - latency_s][-1] for x in fine])
    rate = np.where(code_at == SUPPLY, 600e3, np.where(code_at == ATMOSPHERE, -4.0 * 100e3, 0.0))
    residual = np.array([rate[(fine >= a) & (fine < b)].sum() * 1e-5
                         for a, b in zip(starts, ends)])
    residual += rng.normal(0.0, noise_pa, len(residual))
    return starts, ends, residual, pressure, changes


@pytest.mark.parametrize('latency_s', [0.0, 0.0034, 0.0234, 0.051])
def test_the_response_fit_finds_the_latency(latency_s):
    starts, ends, residual, pressure, changes = _synthetic(latency_s, 100.0)
    result = fit_latency(starts, ends, residual, pressure, changes, 0.1, 100e3, 141.0)
    assert result is not None
    assert result[0] == pytest.approx(latency_s, abs=5e-4)
    assert result[1] > 0.9


def test_the_response_fit_refuses_noise_and_a_window_without_change():
    rng = np.random.default_rng(1)
    ends = np.arange(PERIOD_S, 0.25 + 1e-9, PERIOD_S)
    noise = rng.normal(0.0, 141.0, len(ends))
    changes = [(-1.0, CLOSED), (0.02, SUPPLY), (0.035, CLOSED)]
    assert fit_latency(ends - PERIOD_S, ends, noise, np.full(len(ends), 2e5), changes, 0.1,
                       100e3, 141.0) is None
    assert fit_latency(ends - PERIOD_S, ends, noise, np.full(len(ends), 2e5), [(-1.0, CLOSED)],
                       0.1, 100e3, 141.0) is None


def test_the_commands_in_flight_are_what_was_sent_within_the_latency():
    path = CommandPath(PathSettings(told_latency_s=0.02))
    assert path.estimate.source == 'told' and path.latency_s() == 0.02
    path.sent(1.0, SUPPLY, CLOSED)
    path.sent(1.005, SUPPLY, CLOSED)
    path.sent(1.01, CLOSED, CLOSED)
    rate = path.rate_pa_s(0, SUPPLY, 2e5)
    # The prior: choked filling at the supply pressure over the supply (ISO 6358's shape).
    assert rate == pytest.approx(PathSettings().supply_rate_per_s * 600e3, rel=0.01)
    # At 1.015: sent within (0.995, 1.015]: supply for 1.0 .. 1.01, closed after.
    assert path.in_flight_pa(0, 1.015, 2e5) == pytest.approx(rate * 0.01)
    assert path.in_flight_pa(0, 1.025, 2e5) == pytest.approx(rate * 0.005)
    assert path.in_flight_pa(0, 1.04, 2e5) == 0.0
    assert path.in_flight_pa(1, 1.015, 2e5) == 0.0
    assert path.rate_pa_s(0, VACUUM, 2e5) == pytest.approx(-2.0 * 2e5)


@pytest.mark.parametrize('echo', [True, False], ids=['echo', 'response'])
@pytest.mark.parametrize('delay_cycles', [0, 3, 7])
def test_the_path_is_measured_in_the_closed_loop(echo, delay_cycles):
    # The plant applies every valve command delay_cycles cycles late; the drive is told
    # nothing.  The start-up (pressures built, the brake released) and a move give the samples.
    loop = ClosedLoop(['right_j5'], supervised=True, echo=echo, startup_brake_s=1.0,
                      command_delay_cycles=delay_cycles,
                      plant_kwargs={'noise_std_pa': 100.0, 'seed': 4})
    loop.run(3.0)
    loop.set_mode(ROBOT_IN_CHARGE)  # a move: valves at work
    loop.controllers[0].set_command(0.3)
    loop.run(3.0)
    path = loop.monitors[0].path
    estimate = path.estimate
    print('{} cycles, {}: {}'.format(delay_cycles, 'echo' if echo else 'response', estimate))
    assert estimate.source == ('echo' if echo else 'response')
    assert estimate.latency_s == pytest.approx(delay_cycles * PERIOD_S, abs=1e-3)
    assert estimate.low_s <= delay_cycles * PERIOD_S <= estimate.high_s
    assert not loop.monitors[0].events
    # The residual noise of a closed line: the difference of two readings of 100 Pa noise.
    assert path.noise_pa(0) == pytest.approx(100.0 * math.sqrt(2.0), rel=0.3)
