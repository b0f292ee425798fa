"""
From a valve command to the valves' opening: the command transport and the valves' motion.

- :class:`CommandQueue` carries each joint's valve commands to the valve drivers with the
  :class:`~exo_pneumatic.plant.hardware.CommandTransport`'s delay and seeded jitter, in the
  order they were given (a command that would overtake an earlier one of its joint is applied
  with it); the plant applies what is due at each integration step boundary.
- :class:`ValveActuators` gives the opening fraction of the three valves (supply, vacuum,
  atmosphere) of each line whose driver state changed, after the
  :class:`~exo_pneumatic.plant.hardware.ValveTiming`'s dead and switch times: a valve keeps
  moving as it did for its dead time, then ramps linearly to its new state over its switch
  time.  Only the lines in such a transition are kept (:attr:`ValveActuators.lines`), and
  only those whose openings are no single code's (a valve ramping, two valves open:
  :attr:`ValveActuators.mixing`) cost work per step; a step evaluates them at its midpoint.

Neither is used when its figures are all zero (the plant then acts as without them).
"""

from __future__ import annotations

import heapq
import math

from exo_pneumatic.plant.hardware import CommandTransport
from exo_pneumatic.plant.hardware import ValveTiming
import numpy as np

TIME_TOLERANCE_S = 1e-9
"""A command due within this of a step boundary is applied at that boundary."""


class CommandQueue:
    """
    Valve commands on their way from the plant's input to its valve drivers.

    :param transport: the delay and jitter.
    :param joints: number of joints.
    :param rng: the seeded generator of the jitter.
    """

    def __init__(self, transport: CommandTransport, joints: int,
                 rng: np.random.Generator) -> None:
        self._delay_s = transport.delay_s
        self._jitter_s = transport.jitter_s
        self._rng = rng
        self._last_due_s = [-math.inf] * joints
        self._heap: list[tuple[float, int, int, int, int]] = []
        self._sequence = 0
        self.next_due_s = math.inf
        """When the earliest command in flight is due, s (inf: none in flight)."""

    def push(self, joint: int, code_a: int, code_b: int, now_s: float) -> bool:
        """
        Send a command given at ``now_s``; return True when it is due now (apply it at once).

        :param joint: joint index.
        :param code_a: valve code of line a.
        :param code_b: valve code of line b.
        :param now_s: the plant time the command is given at, s (a step boundary).
        """
        delay = self._delay_s
        if self._jitter_s > 0.0:
            delay += self._rng.uniform(-self._jitter_s, self._jitter_s)
        due = max(now_s + delay, self._last_due_s[joint])
        self._last_due_s[joint] = due
        if due <= now_s + TIME_TOLERANCE_S:
            return True
        heapq.heappush(self._heap, (due, self._sequence, joint, code_a, code_b))
        self._sequence += 1
        self.next_due_s = self._heap[0][0]
        return False

    def pop_due(self, now_s: float) -> list[tuple[int, int, int]]:
        """
        Return the commands due at ``now_s`` (``(joint, code_a, code_b)``, in their order).

        :param now_s: the plant time, s (a step boundary).
        """
        due = []
        heap = self._heap
        limit = now_s + TIME_TOLERANCE_S
        while heap and heap[0][0] <= limit:
            _, _, joint, code_a, code_b = heapq.heappop(heap)
            due.append((joint, code_a, code_b))
        self.next_due_s = heap[0][0] if heap else math.inf
        return due


class _LineMotion:
    """
    The three valves of one line in a transition: per valve a linear segment and what follows.

    Valve ``v`` (code ``v + 1``) opens ``clip(f0 + rate (t - t0), 0, 1)`` until ``next_s``,
    when its motion becomes ``next_rate`` (infinite: it jumps to its target).
    """

    __slots__ = ('f0', 't0', 'rate', 'next_s', 'next_rate', 'target')

    def __init__(self, code: int, time_s: float) -> None:
        self.f0 = [1.0 if code == v + 1 else 0.0 for v in range(3)]
        self.t0 = [time_s] * 3
        self.rate = [0.0] * 3
        self.next_s = [math.inf] * 3
        self.next_rate = [0.0] * 3
        self.target = list(self.f0)

    def openings(self, time_s: float) -> tuple[float, float, float]:
        """Return the three openings at ``time_s`` (never before an earlier call's time)."""
        out = [0.0, 0.0, 0.0]
        for v in range(3):
            next_s = self.next_s[v]
            if time_s >= next_s:
                f = self.f0[v] + self.rate[v] * (next_s - self.t0[v])
                f = 0.0 if f < 0.0 else 1.0 if f > 1.0 else f
                rate = self.next_rate[v]
                if math.isinf(rate):
                    f, rate = self.target[v], 0.0
                self.f0[v] = f
                self.t0[v] = next_s
                self.rate[v] = rate
                self.next_s[v] = math.inf
            rate = self.rate[v]
            if rate:
                f = self.f0[v] + rate * (time_s - self.t0[v])
                if (f >= 1.0 if rate > 0.0 else f <= 0.0):
                    f = 1.0 if rate > 0.0 else 0.0
                    self.f0[v] = f
                    self.t0[v] = time_s
                    self.rate[v] = 0.0
                out[v] = f
            else:
                out[v] = self.f0[v]
        return out[0], out[1], out[2]

    @property
    def next_event_s(self) -> float:
        """Return when a valve's next motion starts, s (inf: none pending)."""
        return min(self.next_s)

    def resting_code(self) -> int | None:
        """
        Return the code equivalent to the valves while none moves, or None.

        None while a valve ramps, or when two are open (neither is one code's state).
        """
        if self.rate[0] or self.rate[1] or self.rate[2]:
            return None
        code = 0
        for v in range(3):
            f = self.f0[v]
            if f == 1.0:
                if code:
                    return None
                code = v + 1
            elif f != 0.0:
                return None
        return code


class ValveActuators:
    """
    The valves of the lines in a transition, with dead and switch times.

    A line whose valves rest in one code's state (before a dead time has passed, or after
    they arrived) is that code for the orifice bank and costs nothing per step; only the lines
    in :attr:`mixing` (a valve ramping, or two valves open) need their openings each step.

    :param timing: the valves' dead and switch times.
    """

    def __init__(self, timing: ValveTiming) -> None:
        self._open_dead_s = timing.open_dead_time_s
        self._close_dead_s = timing.close_dead_time_s
        self._open_rate = (math.inf if timing.open_switch_time_s == 0.0
                           else 1.0 / timing.open_switch_time_s)
        self._close_rate = (math.inf if timing.close_switch_time_s == 0.0
                            else 1.0 / timing.close_switch_time_s)
        self.lines: dict[int, _LineMotion] = {}
        """The lines in a transition, by line index ``2 joint + line``."""
        self.mixing: set[int] = set()
        """The lines of :attr:`lines` whose openings are no single code's."""
        self._events: list[tuple[float, int]] = []
        self.next_event_s = math.inf
        """When the next valve motion of any line may start, s (inf: none pending)."""

    def switch(self, line: int, old_code: int, new_code: int, time_s: float) -> None:
        """
        Switch the drivers of ``line`` from ``old_code`` to ``new_code`` at ``time_s``.

        The valve of the new code opens after the opening dead time, that of the old one
        closes after the closing dead time (a valve already moving keeps moving until then).
        """
        motion = self.lines.get(line)
        if motion is None:
            motion = self.lines[line] = _LineMotion(old_code, time_s)
        for v in range(3):
            target = 1.0 if new_code == v + 1 else 0.0
            if target == motion.target[v]:
                continue
            motion.target[v] = target
            if target:
                motion.next_s[v] = time_s + self._open_dead_s
                motion.next_rate[v] = self._open_rate
            else:
                motion.next_s[v] = time_s + self._close_dead_s
                motion.next_rate[v] = -self._close_rate
        event = motion.next_event_s
        if event < math.inf:
            heapq.heappush(self._events, (event, line))
            self.next_event_s = self._events[0][0]

    def settle(self, line: int) -> None:
        """Drop ``line``'s transition: its valves are in their new state at once (a fault)."""
        self.lines.pop(line, None)
        self.mixing.discard(line)

    def advance(self, time_s: float) -> tuple[dict[int, tuple[float, float, float]],
                                              list[tuple[int, int]]]:
        """
        Move the valves to ``time_s`` (a step's midpoint).

        :returns: ``(mixing, changes)``: the openings of the lines in :attr:`mixing`, and the
            ``(line, code)`` whose orifice-bank code changes now, in order: closed for a line
            whose valves start moving (its flow is then the mixture), the code a line comes to
            rest in.
        """
        changes = []
        events = self._events
        while events and events[0][0] <= time_s:
            _, line = heapq.heappop(events)
            # an entry a later switch or a settle made stale is dropped
            motion = self.lines.get(line)
            if (motion is not None and line not in self.mixing
                    and motion.next_event_s <= time_s):
                self.mixing.add(line)
                changes.append((line, 0))
        mixing = {}
        for line in sorted(self.mixing):
            motion = self.lines[line]
            openings = motion.openings(time_s)
            code = motion.resting_code()
            if code is None:
                mixing[line] = openings
                continue
            self.mixing.discard(line)
            changes.append((line, code))
            if motion.next_event_s == math.inf:
                del self.lines[line]
            else:
                # A valve's motion still to come (switched while another moved): its event
                # may have been taken while the line mixed; it must wake the line again.
                heapq.heappush(events, (motion.next_event_s, line))
        self.next_event_s = events[0][0] if events else math.inf
        return mixing, changes

    def bank_code(self, line: int, code: int) -> int:
        """Return the orifice-bank code of ``line`` whose drivers apply ``code``."""
        motion = self.lines.get(line)
        if motion is None:
            return code
        if line in self.mixing:
            return 0
        resting = motion.resting_code()
        return 0 if resting is None else resting

    def openings(self, line: int, time_s: float) -> tuple[float, float, float]:
        """
        Return the opening of ``line``'s supply, vacuum and atmosphere valves at ``time_s``.

        A query: the transition is not moved on (:meth:`advance` does that).
        """
        motion = self.lines[line]
        copy = _LineMotion(0, time_s)
        for name in _LineMotion.__slots__:
            setattr(copy, name, list(getattr(motion, name)))
        return copy.openings(time_s)


__all__ = ['CommandQueue', 'TIME_TOLERANCE_S', 'ValveActuators']
