"""
When a drive sends its valve command (no ROS).

The plant or hardware driver takes the valve commands best effort: a lost datagram is not
repaired (a late repair would act after the next cycle's command).  A drive therefore sends a
command that changed, the same command again in the next :data:`VALVE_REPEATS` cycles, a
command with a valve that moves its line in every cycle (:func:`renewal_due`: a pulse of
supply or vacuum, or atmosphere on a line away from it), and any other unchanged one at least
every ``keepalive_s``.  The plant's or driver's valve watchdog closes the valves of a drive it
has not heard from, and a pulse after ``open_valve_timeout_s`` (a few cycles): a link lost in
the middle of a pulse ends the pulse there, not a keep-alive period later.  Where the plant
or driver echoes the valves it applied, an echo that still shows another code once the change
must have acted (:meth:`~exo_pneumatic.control.command_path.CommandPath.echo_contradicts`)
means the change and its repeats were lost: the drive sends it again at once, at most once
per ``resend_after_s`` (what the path needs to show a resend in the echo).  One place for this
decision: the drive node (``ros/drive_node.py``) and the ROS-free loop with a lossy link
(``sim/loop.py``) both use a :class:`ValveSender`.
"""

from __future__ import annotations

import math

from exo_pneumatic.model.valve_codes import AT_ATMOSPHERE_PA
from exo_pneumatic.model.valve_codes import moves_line

VALVE_REPEATS = 2
"""A changed valve command is sent again in this many following cycles: one lost datagram
costs a cycle, not a keep-alive period."""

DEFAULT_KEEPALIVE_S = 0.04
"""An unchanged command is sent at least this often by default, s."""


def renewal_due(codes: tuple[int, int], pressures_pa: tuple[float, float],
                p_atm_pa: float) -> bool:
    """
    Return whether a command must be renewed every cycle: a valve of it moves its line.

    With half the margin of the driver's open-valve watchdog
    (:func:`~exo_pneumatic.model.valve_codes.moves_line`): the drive's reading and the
    driver's may differ, and a pulse the driver would close is always renewed.

    :param codes: the valve codes, line a then line b.
    :param pressures_pa: the lines' newest pressures, Pa absolute.
    :param p_atm_pa: atmospheric pressure, Pa absolute.
    """
    return any(moves_line(code, pressure, p_atm_pa, 0.5 * AT_ATMOSPHERE_PA)
               for code, pressure in zip(codes, pressures_pa))


class ValveSender:
    """
    The send decisions of one drive's valve command (see the module docstring).

    :param keepalive_s: send an unchanged command at least this often, s (0: every cycle).
    :param repeats: send a changed command again in this many following cycles.
    """

    def __init__(self, keepalive_s: float = DEFAULT_KEEPALIVE_S,
                 repeats: int = VALVE_REPEATS) -> None:
        if not math.isfinite(keepalive_s) or keepalive_s < 0.0:
            raise ValueError('keepalive_s must be finite and >= 0, got {!r}'.format(keepalive_s))
        if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 0:
            raise ValueError('repeats must be an int >= 0, got {!r}'.format(repeats))
        self.keepalive_s = keepalive_s
        self.repeats = repeats
        self.last_codes: tuple[int, int] | None = None
        """The codes of the last decision (sent or not), None before the first."""
        self.messages = 0
        """Commands sent."""
        self.resends = 0
        """Commands sent again because the echo contradicted them."""
        self.renewals = 0
        """Decisions with a valve that moves its line (each one sent)."""
        self._repeats_left = 0
        self._sent_s = -math.inf
        self._resent_s = -math.inf

    def decide(self, codes: tuple[int, int], now_s: float, force: bool = False,
               contradicted: bool = False, resend_after_s: float = 0.0,
               renew: bool = False) -> bool:
        """
        Return whether to send ``codes`` now (and count it as sent if so).

        :param codes: the valve codes of this cycle, line a then line b.
        :param now_s: the drive's clock, s.
        :param force: send whatever the rules say (a final or a first command).
        :param contradicted: the echo shows other codes than these long after they were sent.
        :param resend_after_s: after a resend for a contradiction, wait this long before the
            next one (the path's upper latency bound), s.
        :param renew: a valve of these codes moves its line (:func:`renewal_due`): send.
        """
        changed = codes != self.last_codes
        if changed:
            self._repeats_left = self.repeats
        elif self._repeats_left > 0:
            self._repeats_left -= 1
            force = True
        if (contradicted and not changed and not force
                and not now_s - self._resent_s < resend_after_s):
            force = True
            self.resends += 1
            self._resent_s = now_s
        self.last_codes = codes
        if renew:
            force = True  # renewed every cycle: the driver ends a pulse whose renewal is lost
            self.renewals += 1
        if force or changed or not now_s - self._sent_s < self.keepalive_s:
            self._sent_s = now_s
            self.messages += 1
            return True
        return False
