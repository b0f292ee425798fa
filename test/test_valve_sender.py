"""
When a drive sends its valve command (control/valve_sender.py), without ROS.

A change is sent and repeated in the next cycles, a pulse (a valve that moves its line) every
cycle, any other unchanged command only at the keep-alive, and a command the echo contradicts
long after it was sent is sent again at once, at most once per the path's upper latency bound.
"""

from exo_pneumatic.control.valve_sender import renewal_due
from exo_pneumatic.control.valve_sender import VALVE_REPEATS
from exo_pneumatic.control.valve_sender import ValveSender
from exo_pneumatic.model.geometry import P_ATM_PA
from exo_pneumatic.model.valve_codes import AT_ATMOSPHERE_PA
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import moves_line
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.model.valve_codes import watchdog_closes
import pytest

PERIOD_S = 0.005


def _sends(sender, codes, cycles, start_s=0.0, **decide):
    return [sender.decide(codes, start_s + k * PERIOD_S, **decide) for k in range(cycles)]


def test_a_change_is_sent_then_repeated_then_kept_alive():
    sender = ValveSender(keepalive_s=0.04)
    sent = _sends(sender, (CLOSED, CLOSED), 20)
    # the change, its repeats, then every 40 ms
    assert sent[:1 + VALVE_REPEATS] == [True] * (1 + VALVE_REPEATS)
    times = [k * PERIOD_S for k, s in enumerate(sent) if s][VALVE_REPEATS:]
    assert len(times) == 3
    assert all(0.04 - 1e-9 <= b - a <= 0.04 + PERIOD_S for a, b in zip(times, times[1:]))
    assert sender.messages == sum(sent) and sender.last_codes == (CLOSED, CLOSED)
    assert sender.decide((SUPPLY, CLOSED), 20 * PERIOD_S)  # a change goes out at once


def test_a_pulse_is_sent_every_cycle():
    # The driver closes a joint in a pulse whose command is older than a few cycles
    # (open_valve_timeout_s): a pulse ends where its renewal stops.
    sender = ValveSender(keepalive_s=1.0)
    assert all(_sends(sender, (SUPPLY, CLOSED), 10, renew=True))
    assert all(_sends(sender, (CLOSED, SUPPLY), 10, 10 * PERIOD_S, renew=True))
    assert sender.renewals == 20
    closed = _sends(sender, (CLOSED, CLOSED), 10, 20 * PERIOD_S)
    assert closed == [True] * (1 + VALVE_REPEATS) + [False] * (9 - VALVE_REPEATS)


@pytest.mark.parametrize('codes, pressures_pa, due', [
    ((SUPPLY, CLOSED), (P_ATM_PA, P_ATM_PA), True),
    ((CLOSED, VACUUM), (20e3, 20e3), True),
    ((ATMOSPHERE, CLOSED), (P_ATM_PA + 6e3, P_ATM_PA), True),  # venting: a pulse
    ((ATMOSPHERE, CLOSED), (P_ATM_PA + 4e3, P_ATM_PA), False),  # a line held vented: at rest
    ((CLOSED, ATMOSPHERE), (3e5, P_ATM_PA - 4e3), False),
    ((CLOSED, CLOSED), (3e5, 3e4), False),
], ids=['supply', 'vacuum', 'venting', 'vented', 'vented b', 'closed'])
def test_a_renewal_is_due_for_a_valve_that_moves_its_line(codes, pressures_pa, due):
    assert renewal_due(codes, pressures_pa, P_ATM_PA) is due
    # The driver's watchdog closes a pulse beyond the full band; the drive renews from half
    # of it, so it renews whatever the driver may close.
    driver_closes = any(moves_line(code, pressure, P_ATM_PA)
                        for code, pressure in zip(codes, pressures_pa))
    assert not driver_closes or due
    assert moves_line(ATMOSPHERE, P_ATM_PA + 0.6 * AT_ATMOSPHERE_PA, P_ATM_PA) is False


def test_a_keepalive_of_zero_sends_every_cycle():
    assert all(_sends(ValveSender(keepalive_s=0.0), (CLOSED, CLOSED), 10))


def test_a_contradicted_command_is_sent_again_once_per_latency_bound():
    sender = ValveSender(keepalive_s=1.0)
    _sends(sender, (SUPPLY, CLOSED), 1)
    _sends(sender, (CLOSED, CLOSED), 1 + VALVE_REPEATS, PERIOD_S)
    start = (2 + VALVE_REPEATS) * PERIOD_S
    quiet = _sends(sender, (CLOSED, CLOSED), 4, start)
    assert not any(quiet)
    start += 4 * PERIOD_S
    # the close and its repeats were lost: the echo still shows the supply valve open
    resent = _sends(sender, (CLOSED, CLOSED), 6, start, contradicted=True,
                    resend_after_s=0.012)
    # at once, then again only when the resend could have shown in the echo
    assert [k for k, s in enumerate(resent) if s] == [0, 3]
    assert sender.resends == 2


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match='keepalive_s'):
        ValveSender(keepalive_s=-1.0)
    with pytest.raises(ValueError, match='repeats'):
        ValveSender(repeats=True)


def test_the_watchdogs_close_a_silent_joint_or_a_silent_pulse():
    vented = (ATMOSPHERE, CLOSED), (P_ATM_PA + 4e3, 3e4)  # a line held open to atmosphere
    pulse = (CLOSED, VACUUM), (2e5, 1e5)
    for age_s, (codes, pressures), closes in [
            (0.015, pulse, False), (0.025, pulse, True), (0.025, vented, False),
            (0.11, vented, True), (0.11, ((CLOSED, CLOSED), (2e5, 1e5)), True)]:
        assert watchdog_closes(age_s, codes, pressures, P_ATM_PA, 0.1, 0.02) is closes, (
            age_s, codes)
