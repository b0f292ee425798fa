"""
When a drive sends its valve command (control/valve_sender.py), without ROS.

A change is sent and repeated in the next cycles, an unchanged command only at the
keep-alive, and a command the echo contradicts long after it was sent is sent again at once,
at most once per the path's upper latency bound.
"""

from exo_pneumatic.control.valve_sender import VALVE_REPEATS
from exo_pneumatic.control.valve_sender import ValveSender
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
import pytest

PERIOD_S = 0.005


def _sends(sender, codes, cycles, start_s=0.0, **decide):
    return [sender.decide(codes, start_s + k * PERIOD_S, **decide) for k in range(cycles)]


def test_a_change_is_sent_then_repeated_then_kept_alive():
    sender = ValveSender(keepalive_s=0.04)
    sent = _sends(sender, (SUPPLY, CLOSED), 20)
    # the change, its repeats, then every 40 ms
    assert sent[:1 + VALVE_REPEATS] == [True] * (1 + VALVE_REPEATS)
    times = [k * PERIOD_S for k, s in enumerate(sent) if s][VALVE_REPEATS:]
    assert len(times) == 3
    assert all(0.04 - 1e-9 <= b - a <= 0.04 + PERIOD_S for a, b in zip(times, times[1:]))
    assert sender.messages == sum(sent) and sender.last_codes == (SUPPLY, CLOSED)
    assert sender.decide((CLOSED, CLOSED), 20 * PERIOD_S)  # a change goes out at once


def test_a_keepalive_of_zero_sends_every_cycle():
    assert all(_sends(ValveSender(keepalive_s=0.0), (CLOSED, CLOSED), 10))


def test_a_contradicted_command_is_sent_again_once_per_latency_bound():
    sender = ValveSender(keepalive_s=1.0)
    _sends(sender, (SUPPLY, CLOSED), 1 + VALVE_REPEATS)
    start = (1 + VALVE_REPEATS) * PERIOD_S
    quiet = _sends(sender, (SUPPLY, CLOSED), 4, start)
    assert not any(quiet)
    start += 4 * PERIOD_S
    resent = _sends(sender, (SUPPLY, CLOSED), 6, start, contradicted=True,
                    resend_after_s=0.012)
    # at once, then again only when the resend could have shown in the echo
    assert [k for k, s in enumerate(resent) if s] == [0, 3]
    assert sender.resends == 2


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match='keepalive_s'):
        ValveSender(keepalive_s=-1.0)
    with pytest.raises(ValueError, match='repeats'):
        ValveSender(repeats=True)
