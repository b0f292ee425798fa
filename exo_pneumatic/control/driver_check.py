"""
The conformance check of a hardware driver, no ROS: the pulse sequence, the measures, the verdicts.

:class:`DriverCheck` is fed what a driver publishes (every pressure, ``/joint_states`` and the
optional echo of the applied valves, each with its stamp and its receive time) and, once per
``/joint_states`` cycle, returns the valve commands to send.  It first watches the lines at rest
with every valve closed (noise, resolution, rates, stamps), then, joint by joint and line by line,
opens each valve in a short pulse (supply up, atmosphere, vacuum down, a vent back to the
atmosphere), holds the line closed (its leak), and last opens a supply valve and stops sending
(the driver's watchdog must close it).  A pulse stops at the first of: its pressure change
reached (:attr:`Limits.pulse_delta_pa`), its length (:attr:`Limits.pulse_s`), or any line of the
joint about to leave ``[vacuum_floor_pa, supply_ceiling_pa]`` (its reading extrapolated at its
current rate over the response time measured, at least two periods).  The phases run on the
receive clock; what is measured is on the driver's stamps.

:meth:`DriverCheck.rows` judges every clause (:class:`Row`: clause, subject, measured, bound,
passed) and :meth:`DriverCheck.profile_figures` turns the measures into the figures of the
simulated plant's hardware model (the ``hardware.*`` names of ``sim_plant``), each marked
measured or left at its default.  The bounds of the contract come in as :class:`Contract`
figures, so this module needs nothing above ``model/``.
"""

from __future__ import annotations

from collections.abc import Mapping
from collections.abc import Sequence
import dataclasses
import math

from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.model.valve_codes import VALVE_NAMES
import numpy as np

LINES = ('a', 'b')
"""The two chamber lines of a joint."""
ATMOSPHERE_RANGE_PA = (60e3, 115e3)
"""A line vented to the atmosphere reads within this, Pa absolute (sea level to 4000 m)."""
MIN_THRESHOLD_PA = 1000.0
"""A line has moved when it is this far from where it was, Pa, at least ..."""
NOISE_THRESHOLDS = 6.0
"""... or this many noise deviations at rest, or two resolution steps, whichever is more."""
FIT_SAMPLES = 6
"""Samples of the straight line fitted to the start and to the end of a pressure ramp."""
CLOSE_REPEATS = 3
"""A close, like a drive's change, is sent this many cycles in a row."""
WATCHDOG_SENDS = 3
"""The watchdog's open command is sent this many cycles in a row, then no more."""
WATCHDOG_OBSERVE_S = 0.1
"""How long past the watchdog's bound the check waits before it closes the valve itself, s."""
WATCHDOG_PERIODS = 2.0
"""The watchdog's bound allows this many sample periods (the check and the reading), besides."""
MIN_LOOKAHEAD_PERIODS = 2.0
"""The bound check looks at least this many periods ahead."""
LATENCY_OUTLIER_S = 0.002
"""An echo latency further than this (or three deviations) from the median is not counted, s."""
AGE_BLOCK_S = 1.0
"""A stamp's age (receive - stamp) is judged against the least age of its block of this long, s."""
PLANT_STEP_S = 0.001
"""The plant step the written velocity filter is for (``sim_plant``'s ``step_s``), s."""

MALFORMED_OPEN_SENDS = 2
"""The malformed command's step opens its valve at least this many cycles before it."""
MALFORMED_OBSERVE_S = 0.03
"""How long past its bound the check waits before it closes the valve itself, s."""
MALFORMED_PERIODS = 2.0
"""A malformed command must close the joint within this many periods besides the latency."""
MALFORMED = -1
"""The code of a command to send malformed: one byte, the atmosphere code, not two."""

Command = tuple[str, int, int]
"""``(joint, code_a, code_b)``: a valve command to send now (:data:`MALFORMED` both: one byte)."""


@dataclasses.dataclass(frozen=True)
class Limits:
    """
    What the check may do and what it accepts (``check_driver``'s parameters).

    :param pulse_s: the longest a valve is held open in a pulse, s.
    :param pulse_delta_pa: a pulse stops when its line has moved this much, Pa.
    :param supply_ceiling_pa: no line is taken above this, Pa absolute.
    :param vacuum_floor_pa: no line is taken below this, Pa absolute.
    :param settle_s: every valve closed for this long after a pulse (plus the response time), s.
    :param hold_s: a line held closed this long after its supply pulse: its leak, s.
    :param vent_s: the vent back to the atmosphere at the end of a line, s.
    :param rest_s: every valve closed this long at the start: noise, rates, stamps, s.
    :param max_noise_pa: the largest pressure noise at rest accepted (standard deviation), Pa.
    :param max_leak_pa_s: the largest pressure change of a closed line accepted, Pa/s.
    :param max_response_s: the longest time from a command to the pressure's response, s.
    :param rate_tolerance: the rate may differ from the nominal one by this share.
    """

    pulse_s: float = 0.12
    pulse_delta_pa: float = 30e3
    supply_ceiling_pa: float = 300e3
    vacuum_floor_pa: float = 50e3
    settle_s: float = 0.08
    hold_s: float = 0.25
    vent_s: float = 0.35
    rest_s: float = 1.5
    max_noise_pa: float = 1000.0
    max_leak_pa_s: float = 3000.0
    max_response_s: float = 0.06
    rate_tolerance: float = 0.1

    def __post_init__(self) -> None:
        finite_fields(self, [f.name for f in dataclasses.fields(self)], minimum=0.0,
                      open_min=True)
        if not self.vacuum_floor_pa < ATMOSPHERE_RANGE_PA[0]:
            raise ValueError('vacuum_floor_pa must be below {:g} Pa (a vent must stay within '
                             'the bounds), got {!r}'.format(
                                 ATMOSPHERE_RANGE_PA[0], self.vacuum_floor_pa))
        if not self.supply_ceiling_pa > ATMOSPHERE_RANGE_PA[1]:
            raise ValueError('supply_ceiling_pa must be above {:g} Pa, got {!r}'.format(
                ATMOSPHERE_RANGE_PA[1], self.supply_ceiling_pa))
        if self.rate_tolerance >= 1.0:
            raise ValueError('rate_tolerance must be < 1, got {!r}'.format(self.rate_tolerance))


@dataclasses.dataclass(frozen=True)
class Contract:
    """
    The contract's figures the check judges with (``exo_pneumatic.wire.contract``'s).

    :param nominal_rate_hz: the rate of ``/joint_states`` and the pressures, Hz.
    :param valve_timeout_s: the valve watchdog's timeout, s.
    :param stale_timeout_s: a drive holds on an input older than this, s.
    :param pressure_range_pa: the readings a drive accepts, Pa absolute.
    :param open_valve_timeout_s: the open-valve watchdog's timeout (a joint in a pulse), s.
    """

    nominal_rate_hz: float
    valve_timeout_s: float
    stale_timeout_s: float
    pressure_range_pa: tuple[float, float]
    open_valve_timeout_s: float = math.inf


@dataclasses.dataclass(frozen=True)
class Row:
    """
    One verdict of the check.

    :param clause: the clause, e.g. ``watchdog`` (the contract's obligations, and the measures).
    :param subject: what it is about: a joint, a line, a topic.
    :param measured: what was measured, in words.
    :param bound: what is accepted, in words.
    :param passed: the verdict.
    """

    clause: str
    subject: str
    measured: str
    bound: str
    passed: bool


@dataclasses.dataclass(frozen=True)
class Figure:
    """
    One figure of the hardware profile written from the measures.

    :param value: the figure, in the unit of its name.
    :param measured: True when measured, False when left at its default.
    :param note: how it was measured, or why not.
    """

    value: float
    measured: bool
    note: str


@dataclasses.dataclass
class Step:
    """One step of the sequence: a pulse, a hold, a vent or the watchdog, on one line."""

    kind: str
    joint: str
    line: str
    code: int = CLOSED
    direction: int = 0
    started_s: float | None = None
    start_stamp: float = math.nan
    start_pa: float = math.nan
    ref_open: float = math.nan
    ref_last: float = math.nan
    last_sent_s: float = math.nan
    sends: int = 0
    ref_close: float = math.nan
    closed_s: float | None = None
    settle_until_s: float = math.inf
    end_stamp: float = math.nan
    reason: str = ''
    onset_stamp: float | None = None
    malformed_stamp: float = math.nan

    def command(self, code: int) -> Command:
        """Return this step's joint's command with ``code`` on its line, the other closed."""
        return (self.joint, code, CLOSED) if self.line == 'a' else (self.joint, CLOSED, code)


class Trace:
    """The readings of one topic or line: stamps, receive times and values, growing."""

    def __init__(self) -> None:
        self.stamps: list[float] = []
        self.received: list[float] = []
        self.values: list[float] = []

    def add(self, stamp_s: float, receive_s: float, value: float = math.nan) -> None:
        """Append one message."""
        self.stamps.append(stamp_s)
        self.received.append(receive_s)
        self.values.append(value)

    def window(self, start: float, end: float) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(stamps, values)`` of the messages stamped in ``[start, end]``."""
        t = np.asarray(self.stamps)
        v = np.asarray(self.values)
        mask = (t >= start) & (t <= end)
        return t[mask], v[mask]


@dataclasses.dataclass
class Ramp:
    """What one pulse did to its line (:meth:`DriverCheck.ramp`)."""

    moved: bool
    base_pa: float
    change_pa: float
    other_change_pa: float
    onset: float | None = None
    rate_pa_s: float | None = None
    end: float | None = None


def quantum(values: Sequence[float]) -> float:
    """
    Return the step of quantised readings (an ADC's), 0 when they are not quantised.

    The smallest difference of two distinct readings is the step when every reading is a whole
    number of it (within 2 % of a step); it is then refined by least squares over them all.

    :param values: the readings (at least three distinct values are needed, else 0).
    """
    finite = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    distinct = np.unique(finite)
    if distinct.size < 3:
        return 0.0
    gaps = np.diff(distinct)
    step = float(gaps.min())
    if step <= 0.0:
        return 0.0
    counts = np.round(distinct / step)
    if np.max(np.abs(distinct / step - counts)) > 0.02 or counts.max() > 1e7:
        return 0.0
    return float(np.dot(distinct, counts) / np.dot(counts, counts))


def detrended_variance(t: np.ndarray, v: np.ndarray) -> tuple[float, int]:
    """
    Return the variance of ``v`` about its straight-line fit in ``t`` and its degrees of freedom.

    :returns: ``(variance, n - 2)``; ``(0, 0)`` for fewer than three samples.
    """
    if t.size < 3:
        return 0.0, 0
    coefficients = np.polyfit(t - t[0], v, 1)
    residual = v - np.polyval(coefficients, t - t[0])
    return float(np.dot(residual, residual) / (t.size - 2)), t.size - 2


def velocity_filter_s(position_variance: float, velocity_variance: float,
                      step_s: float = PLANT_STEP_S) -> float:
    """
    Return the filter time constant that makes the plant's velocity as noisy as measured.

    The plant differences its encoder samples at every step ``dt`` and filters them with
    ``y_k = a y_(k-1) + (1 - a) (x_k - x_(k-1)) / dt``; for white sample noise of variance
    ``s^2`` that velocity has the variance ``2 s^2 (1 - a)^2 / ((1 + a) dt^2)``, solved here for
    ``a`` (``tau = -dt / ln a``).

    :param position_variance: the variance of the positions at rest, rad^2.
    :param velocity_variance: the variance of the velocities at rest, (rad/s)^2.
    :param step_s: the plant step ``dt``, s.
    :returns: the time constant, s (0 for no position noise; 1 s, the parameter's top, when
        the velocity has no noise at all).
    """
    if position_variance <= 0.0:
        return 0.0
    k = velocity_variance * step_s ** 2 / (2.0 * position_variance)
    if k <= 0.0:
        return 1.0
    a = ((2.0 + k) - math.sqrt(k * k + 8.0 * k)) / 2.0
    if a <= 0.0:
        return 0.0
    return min(-step_s / math.log(a), 1.0) if a < 1.0 else 1.0


def _ms(value: float | None) -> str:
    return '-' if value is None or not math.isfinite(value) else '{:.1f} ms'.format(1e3 * value)


def _kpa(value: float | None) -> str:
    return '-' if value is None or not math.isfinite(value) else '{:.1f} kPa'.format(value / 1e3)


def _line_fit(t: np.ndarray, v: np.ndarray) -> tuple[float, float] | None:
    """Return ``(slope, intercept at t = 0)`` of the straight line through the samples."""
    if t.size < 2 or np.ptp(t) <= 0.0:
        return None
    slope, intercept = np.polyfit(t, v, 1)
    return float(slope), float(intercept)


class DriverCheck:
    """
    The check's sequence and its record: fed the driver's messages, it says what to send.

    :param joints: the joints to pulse, in order.
    :param limits: the :class:`Limits`.
    :param contract: the contract's :class:`Contract` figures.
    :param malformed: add, for each joint, the malformed command's step (judged on the echo of
        the applied valves: only with one).
    """

    def __init__(self, joints: Sequence[str], limits: Limits, contract: Contract,
                 malformed: bool = False) -> None:
        self.joints = tuple(joints)
        self.limits = limits
        self.contract = contract
        self.pressures = {(joint, line): Trace() for joint in self.joints for line in LINES}
        self.joint_states = Trace()
        self.echo_trace = Trace()
        self.rest_positions: dict[str, list[float]] = {joint: [] for joint in self.joints}
        self.rest_velocities: dict[str, list[float]] = {joint: [] for joint in self.joints}
        self.echo_changes: dict[tuple[str, str], list[tuple[float, int]]] = {}
        self._echo_last: dict[tuple[str, str], int] = {}
        self.sent_changes: list[tuple[float, str, str, int]] = []
        """Every change of a line's command: ``(stamp of the cycle, joint, line, code)``."""
        self._sent: dict[tuple[str, str], int] = {}
        self.phase = 'rest'
        self.rest_window = (math.nan, math.nan)
        self._rest_started: float | None = None
        self._rest_stamp = math.nan
        self._rest_closes = 0
        self.steps: list[Step] = []
        for joint in self.joints:
            for line in LINES:
                self.steps += [Step('pulse', joint, line, SUPPLY, +1), Step('hold', joint, line),
                               Step('pulse', joint, line, ATMOSPHERE, 0),
                               Step('pulse', joint, line, VACUUM, -1),
                               Step('vent', joint, line, ATMOSPHERE, 0)]
            self.steps += [Step('watchdog', joint, 'a', SUPPLY, +1),
                           Step('vent', joint, 'a', ATMOSPHERE, 0)]
            if malformed:
                self.steps.append(Step('malformed', joint, 'a', ATMOSPHERE, 0))
        self._index = 0
        self.threshold_pa = MIN_THRESHOLD_PA
        self.dead_s: float | None = None
        """The longest response time seen so far (stamp of the move - stamp of the open), s."""
        self._previous: dict[tuple[str, str], tuple[float, float]] = {}
        self.bound_stops = 0
        self.latest_stamp = -math.inf
        """The latest cycle stamp so far (a stamp that ran back does not lower it), s."""

    # -- the record ------------------------------------------------------------------------

    def record_pressure(self, joint: str, line: str, stamp_s: float, receive_s: float,
                        value: float) -> None:
        """Record one pressure message of a joint checked."""
        trace = self.pressures.get((joint, line))
        if trace is not None:
            trace.add(stamp_s, receive_s, value)

    def record_joint_states(self, stamp_s: float, receive_s: float,
                            positions: Mapping[str, float],
                            velocities: Mapping[str, float]) -> None:
        """Record one ``/joint_states`` (the positions and velocities only at rest)."""
        self.joint_states.add(stamp_s, receive_s)
        if self.phase == 'rest' and self._rest_started is not None:
            for joint in self.joints:
                if joint in positions:
                    self.rest_positions[joint].append(positions[joint])
                if joint in velocities:
                    self.rest_velocities[joint].append(velocities[joint])

    def record_echo(self, stamp_s: float, receive_s: float,
                    states: Mapping[str, tuple[tuple[int, float], tuple[int, float]]]) -> None:
        """Record one echo of the applied valves: ``{joint: ((code, dwell s), (code, dwell))}``."""
        self.echo_trace.add(stamp_s, receive_s)
        for joint in self.joints:
            if joint not in states:
                continue
            for line, (code, dwell) in zip(LINES, states[joint]):
                key = (joint, line)
                if key in self._echo_last and self._echo_last[key] != code:
                    self.echo_changes.setdefault(key, []).append((stamp_s - dwell, code))
                self._echo_last[key] = code

    # -- the sequence ----------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """Return True once every step has run."""
        return self.phase == 'done'

    @property
    def current(self) -> Step | None:
        """Return the step running (None at rest and when done)."""
        return self.steps[self._index] if self.phase == 'pulses' else None

    def period_s(self) -> float:
        """Return the sample period: the median stamp interval of ``/joint_states``, s."""
        stamps = np.asarray(self.joint_states.stamps[-400:])
        if stamps.size >= 3:
            gaps = np.diff(stamps)
            gaps = gaps[gaps > 0.0]
            if gaps.size:
                return float(np.median(gaps))
        return 1.0 / self.contract.nominal_rate_hz

    def open_commands(self) -> list[Command]:
        """Return the joints whose valves the check may have open now (to close on a stop)."""
        return [(joint, CLOSED, CLOSED) for joint in self.joints]

    def on_cycle(self, stamp_s: float, receive_s: float,
                 readings: Mapping[tuple[str, str], float]) -> list[Command]:
        """
        Advance the sequence on one ``/joint_states`` cycle and return the commands to send.

        :param stamp_s: the cycle's stamp, s (the driver's clock).
        :param receive_s: when it arrived, s (the check's monotonic clock).
        :param readings: the newest reading of every line checked, Pa.
        """
        commands = self._cycle(stamp_s, receive_s, readings)
        for joint, code_a, code_b in commands:
            for line, code in zip(LINES, (code_a, code_b)):
                if code != MALFORMED and self._sent.get((joint, line)) != code:
                    self._sent[joint, line] = code
                    self.sent_changes.append((stamp_s, joint, line, code))
        self._previous = {key: (stamp_s, value) for key, value in readings.items()}
        self.latest_stamp = max(self.latest_stamp, stamp_s)
        return commands

    def _cycle(self, stamp_s: float, receive_s: float,
               readings: Mapping[tuple[str, str], float]) -> list[Command]:
        if self.phase == 'done':
            return []
        if self.phase == 'rest':
            if self._rest_started is None:
                self._rest_started, self._rest_stamp = receive_s, stamp_s
            if self._rest_closes < CLOSE_REPEATS:
                self._rest_closes += 1
                return self.open_commands()
            if receive_s - self._rest_started < self.limits.rest_s:
                return []
            self.rest_window = (self._rest_stamp, stamp_s)
            self.threshold_pa = self._threshold()
            self.phase = 'pulses' if self.steps else 'done'
        step = self.steps[self._index]
        commands = self._run(step, stamp_s, receive_s, readings)
        if step.closed_s is not None and receive_s >= step.settle_until_s:
            step.end_stamp = stamp_s
            self._index += 1
            if self._index >= len(self.steps):
                self.phase = 'done'
        return commands

    def _threshold(self) -> float:
        noise, step = self.rest_noise()
        return max(MIN_THRESHOLD_PA, NOISE_THRESHOLDS * noise, 2.0 * step)

    def _lookahead_s(self) -> float:
        dead = self.limits.max_response_s if self.dead_s is None else self.dead_s
        return max(dead, MIN_LOOKAHEAD_PERIODS * self.period_s()) + self.period_s()

    def _leaving_bounds(self, joint: str, stamp_s: float,
                        readings: Mapping[tuple[str, str], float]) -> bool:
        """Return True when a line of ``joint`` is about to leave the bounds, moving out."""
        low, high = self.limits.vacuum_floor_pa, self.limits.supply_ceiling_pa
        ahead = self._lookahead_s()
        for line in LINES:
            value = readings.get((joint, line))
            previous = self._previous.get((joint, line))
            if value is None or not math.isfinite(value):
                continue
            slope = 0.0
            if previous is not None and stamp_s > previous[0]:
                slope = (value - previous[1]) / (stamp_s - previous[0])
            predicted = value + slope * ahead
            if (predicted > high and slope > 0.0) or (predicted < low and slope < 0.0) \
                    or value > high or value < low:
                return True
        return False

    def _close(self, step: Step, stamp_s: float, receive_s: float, reason: str) -> None:
        step.ref_close, step.closed_s, step.reason = stamp_s, receive_s, reason
        settle = self.limits.hold_s if step.kind == 'hold' else self.limits.settle_s
        dead = self.limits.max_response_s if self.dead_s is None else self.dead_s
        step.settle_until_s = receive_s + settle + (0.0 if step.kind == 'hold' else dead)
        if reason == 'bound':
            self.bound_stops += 1

    def _watchdog_line(self, joint: str) -> str:
        for step in self.steps:
            if (step.joint == joint and step.kind == 'pulse' and step.code == SUPPLY
                    and step.onset_stamp is not None):
                return step.line
        return 'a'

    def _run(self, step: Step, stamp_s: float, receive_s: float,
             readings: Mapping[tuple[str, str], float]) -> list[Command]:
        limits = self.limits
        if step.started_s is None:
            if step.kind == 'watchdog':
                step.line = self._watchdog_line(step.joint)
                self.steps[self._index + 1].line = step.line
            if step.kind == 'malformed':
                step.line = self._watchdog_line(step.joint)
            step.started_s, step.start_stamp = receive_s, stamp_s
            step.start_pa = readings.get((step.joint, step.line), math.nan)
            if step.kind == 'hold':
                self._close(step, stamp_s, receive_s, 'hold')
                return [step.command(CLOSED)]
            # a vent, and the malformed command's open atmosphere valve, move a line only
            # towards the atmosphere, inside the bounds
            if self._leaving_bounds(step.joint, stamp_s, readings) and step.kind not in (
                    'vent', 'malformed'):
                self._close(step, stamp_s, receive_s, 'bound')
                return [step.command(CLOSED)]
            step.ref_open = step.ref_last = stamp_s
            step.last_sent_s = receive_s
            step.sends = 1
            return [step.command(step.code)]
        if step.closed_s is not None:  # settling, every valve of the joint closed
            return [step.command(CLOSED)]
        value = readings.get((step.joint, step.line), math.nan)
        if (step.onset_stamp is None and step.kind != 'malformed' and math.isfinite(value)
                and math.isfinite(step.start_pa)
                and abs(value - step.start_pa) > self.threshold_pa):
            step.onset_stamp = stamp_s
            response = stamp_s - step.ref_open
            self.dead_s = response if self.dead_s is None else max(self.dead_s, response)
        opening = step.kind == 'malformed' and not math.isfinite(step.malformed_stamp)
        if not opening and self._leaving_bounds(step.joint, stamp_s, readings):
            self._close(step, stamp_s, receive_s, 'bound')
            return [step.command(CLOSED)]
        if step.kind == 'malformed':
            return self._run_malformed(step, stamp_s, receive_s)
        if step.kind == 'watchdog':
            if step.sends < WATCHDOG_SENDS:
                step.sends += 1
                step.ref_last, step.last_sent_s = stamp_s, receive_s
                return [step.command(step.code)]
            dead = limits.max_response_s if self.dead_s is None else self.dead_s
            if receive_s - step.last_sent_s >= (self.contract.valve_timeout_s + dead
                                                + WATCHDOG_OBSERVE_S):
                self._close(step, stamp_s, receive_s, 'deadline')
                return [step.command(CLOSED)]
            return []
        length = limits.vent_s if step.kind == 'vent' else limits.pulse_s
        change = value - step.start_pa if math.isfinite(value) else 0.0
        reached = step.kind == 'pulse' and (
            (step.direction > 0 and change >= limits.pulse_delta_pa)
            or (step.direction < 0 and -change >= limits.pulse_delta_pa)
            or (step.direction == 0 and abs(change) >= limits.pulse_delta_pa))
        if reached or receive_s - step.started_s >= length:
            self._close(step, stamp_s, receive_s, 'target' if reached else 'length')
            return [step.command(CLOSED)]
        step.ref_last, step.last_sent_s = stamp_s, receive_s
        return [step.command(step.code)]

    def malformed_bound_s(self) -> float:
        """Return how soon after a malformed command the echo must show its joint closed, s."""
        latency = self.latency()
        delay = self.limits.max_response_s if latency is None else latency[0] + latency[1]
        return delay + MALFORMED_PERIODS * self.period_s()

    def _run_malformed(self, step: Step, stamp_s: float, receive_s: float) -> list[Command]:
        """
        Run the malformed command's step: its valve open, one malformed command, no more.

        The valve (atmosphere, on a line vented to it: the line does not move) is sent open every
        cycle until the echo shows it applied (at least :data:`MALFORMED_OPEN_SENDS` cycles, at
        most the response time), then one malformed command; the check closes the valve itself
        :data:`MALFORMED_OBSERVE_S` past the bound.
        """
        if not math.isfinite(step.malformed_stamp):
            shown = self._echo_last.get((step.joint, step.line)) == step.code
            waited = receive_s - step.started_s if step.started_s is not None else 0.0
            if step.sends < MALFORMED_OPEN_SENDS or (
                    not shown and waited < self.limits.max_response_s + 2.0 * self.period_s()):
                step.sends += 1
                step.ref_last, step.last_sent_s = stamp_s, receive_s
                return [step.command(step.code)]
            step.malformed_stamp = step.ref_last = max(stamp_s, self.latest_stamp)
            step.last_sent_s = receive_s
            return [(step.joint, MALFORMED, MALFORMED)]
        if receive_s - step.last_sent_s >= self.malformed_bound_s() + MALFORMED_OBSERVE_S:
            self._close(step, stamp_s, receive_s, 'deadline')
            return [step.command(CLOSED)]
        return []

    # -- the measures ----------------------------------------------------------------------

    def rest_noise(self) -> tuple[float, float]:
        """
        Return the pressure noise at rest and the readings' resolution, Pa.

        The noise is the standard deviation about each line's straight-line fit over the rest
        window and the holds (pooled over the lines), less the resolution's rounding
        (``step^2 / 12``).
        """
        total, dof, values = 0.0, 0, []
        for key in self.pressures:
            for t, v in self._quiet_windows(key):
                variance, n = detrended_variance(t, v)
                total += variance * n
                dof += n
                values += v.tolist()
        step = quantum(values)
        if dof == 0:
            return 0.0, step
        return math.sqrt(max(total / dof - step ** 2 / 12.0, 0.0)), step

    def line_noise(self, joint: str) -> float:
        """Return the noise of a joint's readings at rest (both lines pooled, rounding in), Pa."""
        total, dof = 0.0, 0
        for line in LINES:
            for t, v in self._quiet_windows((joint, line)):
                variance, n = detrended_variance(t, v)
                total += variance * n
                dof += n
        return math.sqrt(total / dof) if dof else math.nan

    def _quiet_windows(self, key: tuple[str, str]) -> list[tuple[np.ndarray, np.ndarray]]:
        trace = self.pressures[key]
        windows = [trace.window(*self.rest_window)] if math.isfinite(self.rest_window[1]) else []
        for step in self.steps:
            if step.kind == 'hold' and (step.joint, step.line) == key \
                    and math.isfinite(step.end_stamp):
                windows.append(trace.window(step.start_stamp, step.end_stamp))
        return windows

    def ramp(self, step: Step) -> Ramp:
        """
        Return what a pulse (or the watchdog's open valve) did to its line.

        The start (``onset``) and the end of the ramp are the crossings of a straight line,
        fitted to the first (last) :data:`FIT_SAMPLES` samples of the ramp, with the level before
        (after) it; the samples within two thresholds of either level are left out (the valve's
        stroke and the sensor's lag bend the ramp there).
        """
        period = self.period_s()
        trace = self.pressures[step.joint, step.line]
        other = self.pressures[step.joint, 'b' if step.line == 'a' else 'a']
        start = step.ref_open if math.isfinite(step.ref_open) else step.start_stamp
        t_before, v_before = trace.window(start - 3.5 * period, start + 1e-9)
        t, v = trace.window(start + 1e-9, step.end_stamp)
        _, o_before = other.window(start - 3.5 * period, start + 1e-9)
        _, o = other.window(start + 1e-9, step.end_stamp)
        base = float(np.mean(v_before)) if v_before.size else step.start_pa
        other_base = float(np.mean(o_before)) if o_before.size else math.nan
        other_change = float(np.max(np.abs(o - other_base))) if o.size and math.isfinite(
            other_base) else 0.0
        if not v.size or not math.isfinite(base):
            return Ramp(False, base, 0.0, other_change)
        deviation = v - base
        change = float(deviation[np.argmax(np.abs(deviation))])
        threshold = self.threshold_pa
        moved = abs(change) > threshold
        result = Ramp(moved, base, change, other_change)
        if not moved:
            return result
        sign = 1.0 if change > 0.0 else -1.0
        tail = max(2, int(round(0.5 * self.limits.settle_s / period)))
        plateau = float(np.mean(v[-tail:]))
        usable = (sign * deviation >= 2.0 * threshold) & (sign * (plateau - v) >= 2.0 * threshold)
        index = np.flatnonzero(usable)
        if index.size >= 2:
            # the first run of usable samples is the rise; its end is where it turns flat
            runs = np.split(index, np.flatnonzero(np.diff(index) > 1) + 1)
            rise = runs[0]
            first = _line_fit(t[rise[:FIT_SAMPLES]], v[rise[:FIT_SAMPLES]])
            last = _line_fit(t[rise[-FIT_SAMPLES:]], v[rise[-FIT_SAMPLES:]])
            if first is not None and first[0] * sign > 0.0:
                result.onset = (base - first[1]) / first[0]
                result.rate_pa_s = first[0]
            if last is not None and last[0] * sign > 0.0:
                result.end = (plateau - last[1]) / last[0]
        if result.onset is None:
            crossing = np.flatnonzero(sign * deviation > threshold)
            result.onset = float(t[crossing[0]]) - 0.5 * period
        return result

    def latencies(self) -> list[float]:
        """
        Return the command latencies the echo shows, s: applied - stamp of the cycle sent on.

        Each change of a line's command is matched with the first change of the echo of that line
        to that code at or after it (within the next half second).
        """
        samples = []
        for stamp, joint, line, code in self.sent_changes:
            for applied, echoed in self.echo_changes.get((joint, line), ()):
                if echoed == code and stamp - 5e-4 <= applied <= stamp + 0.5:
                    samples.append(max(applied - stamp, 0.0))
                    break
        return samples

    def latency(self) -> tuple[float, float, int] | None:
        """
        Return the echo's ``(mean latency s, jitter half-width s, samples)``, or None.

        Samples further than :data:`LATENCY_OUTLIER_S` or three median deviations from the
        median (a command that missed its cycle) are left out; the jitter is the half-width of
        a uniform spread of the same deviation (``sqrt(3)`` standard deviations).
        """
        samples = np.asarray(self.latencies())
        if samples.size < 3:
            return None
        median = float(np.median(samples))
        spread = max(LATENCY_OUTLIER_S, 3.0 * float(np.median(np.abs(samples - median))))
        kept = samples[np.abs(samples - median) <= spread]
        return float(np.mean(kept)), math.sqrt(3.0) * float(np.std(kept)), int(kept.size)

    def echo_applied(self, joint: str, line: str, code: int, after: float) -> float | None:
        """Return when the echo shows ``code`` applied on a line at or after a stamp (or None)."""
        for applied, echoed in self.echo_changes.get((joint, line), ()):
            if echoed == code and applied >= after - 5e-4:
                return applied
        return None

    # -- the verdicts ----------------------------------------------------------------------

    def rows(self) -> list[Row]:
        """Return the verdicts of the pulses, holds, vents and watchdogs, and the noise."""
        rows: list[Row] = []
        limits = self.limits
        low, high = limits.vacuum_floor_pa, limits.supply_ceiling_pa
        closes: dict[str, list[float]] = {}
        latency = self.latency()
        jitter = latency[1] if latency is not None else 0.0
        for joint in self.joints:
            noise = self.line_noise(joint)
            rows.append(Row('noise', joint, '{:.0f} Pa rms'.format(noise) if math.isfinite(noise)
                            else 'no readings at rest', '<= {:g} Pa'.format(limits.max_noise_pa),
                            math.isfinite(noise) and noise <= limits.max_noise_pa))
        for step in self.steps:
            if not math.isfinite(step.end_stamp):
                continue
            subject = '{} {}'.format(step.joint, step.line)
            valve = VALVE_NAMES[step.code]
            if step.kind == 'hold':
                t, v = self.pressures[step.joint, step.line].window(
                    step.start_stamp, step.end_stamp)
                fit = _line_fit(t, v)
                slope = fit[0] if fit is not None else math.nan
                rows.append(Row('leak', subject, '{:.0f} Pa/s at {}'.format(
                    slope, _kpa(float(np.mean(v)) if v.size else None)),
                    '|dp/dt| <= {:g} Pa/s'.format(limits.max_leak_pa_s),
                    math.isfinite(slope) and abs(slope) <= limits.max_leak_pa_s))
                continue
            if step.kind == 'malformed':
                rows.append(self.malformed_row(step))
                continue
            ramp = self.ramp(step)
            if step.kind == 'pulse':
                response = None if ramp.onset is None else ramp.onset - step.ref_open
                right_way = ramp.moved and (step.direction == 0
                                            or step.direction * ramp.change_pa > 0)
                rows.append(Row(
                    'response', '{} {}'.format(subject, valve),
                    'after {}, {:.0f} kPa/s, {:+.1f} kPa'.format(
                        _ms(response), (ramp.rate_pa_s or 0.0) / 1e3, ramp.change_pa / 1e3)
                    if ramp.moved else 'no response ({:+.1f} kPa)'.format(ramp.change_pa / 1e3),
                    'within {}'.format(_ms(limits.max_response_s)),
                    right_way and response is not None and response <= limits.max_response_s))
                rows.append(Row(
                    'valve_codes', '{} {}'.format(subject, valve),
                    'line {} {:+.1f} kPa, the other {:.1f} kPa'.format(
                        step.line, ramp.change_pa / 1e3, ramp.other_change_pa / 1e3),
                    'its own line moves{}, the other within {}'.format(
                        {1: ' up', -1: ' down', 0: ''}[step.direction], _kpa(self.threshold_pa)),
                    right_way and ramp.other_change_pa <= self.threshold_pa))
                if step.code == SUPPLY and ramp.end is not None and math.isfinite(step.ref_close):
                    closes.setdefault(step.joint, []).append(ramp.end - step.ref_close)
            elif step.kind == 'vent':
                _, v = self.pressures[step.joint, step.line].window(
                    step.start_stamp, step.ref_close)
                vented = float(np.mean(v[-3:])) if v.size else math.nan
                if not any(r.clause == 'pressure_units' and r.subject == subject for r in rows):
                    rows.append(Row('pressure_units', subject, 'vented to {}'.format(_kpa(vented)),
                                    'the atmosphere: {:g}-{:g} kPa absolute'.format(
                                        *(x / 1e3 for x in ATMOSPHERE_RANGE_PA)),
                                    ATMOSPHERE_RANGE_PA[0] <= vented <= ATMOSPHERE_RANGE_PA[1]))
            else:  # the watchdog: a supply pulse whose commands stop
                close = max(closes.get(step.joint, [math.nan]))
                margin = close + jitter + WATCHDOG_PERIODS * self.period_s()
                allowance = self.contract.valve_timeout_s + margin
                stopped = None if ramp.end is None else ramp.end - step.ref_last
                if not ramp.moved:
                    measured = 'no pressure moved: not judged'
                elif stopped is None:
                    measured = 'pressure did not stop'
                else:
                    measured = 'stopped {} after the last command'.format(_ms(stopped))
                if step.reason == 'bound':
                    measured += ' (the check closed it at the bound)'
                for clause, timeout in (('valve_watchdog', self.contract.valve_timeout_s),
                                        ('open_valve_watchdog',
                                         self.contract.open_valve_timeout_s)):
                    if not math.isfinite(timeout):
                        continue
                    allowance = timeout + margin
                    rows.append(Row(
                        clause, '{} {}'.format(subject, valve), measured,
                        '<= {} ({:g} s + the close response {} + jitter + 2 periods)'.format(
                            _ms(allowance), timeout, _ms(close)),
                        stopped is not None and math.isfinite(allowance)
                        and stopped <= allowance))
        for joint in self.joints:
            values = [v for line in LINES for v in self.pressures[joint, line].values]
            inside = [v for v in values if math.isfinite(v)]
            rows.append(Row('bounds', joint, '{} - {}'.format(
                _kpa(min(inside)) if inside else '-', _kpa(max(inside)) if inside else '-'),
                'the check keeps lines within {} - {}'.format(_kpa(low), _kpa(high)),
                bool(inside) and min(inside) >= low - self.threshold_pa
                and max(inside) <= high + self.threshold_pa))
            first, last = self.contract.pressure_range_pa
            bad = [v for v in values if not (math.isfinite(v) and first <= v <= last)]
            rows.append(Row('pressure_units', joint, '{} of {} readings outside'.format(
                len(bad), len(values)), 'finite, within {:g}-{:g} Pa'.format(first, last),
                not bad and bool(values)))
        if latency is not None:
            mean, spread, count = latency
            rows.append(Row('latency', 'echo', '{} +- {} ({} changes)'.format(
                _ms(mean), _ms(spread), count), 'within {}'.format(_ms(limits.max_response_s)),
                mean + spread <= limits.max_response_s))
        return rows

    def malformed_row(self, step: Step) -> Row:
        """Return the verdict of a malformed command's step, on the echo of the applied valves."""
        bound = self.malformed_bound_s()
        subject = '{} {} {}'.format(step.joint, step.line, VALVE_NAMES[step.code])
        sent = step.malformed_stamp
        opened = self.echo_applied(step.joint, step.line, step.code, step.ref_open)
        closed = self.echo_applied(step.joint, step.line, CLOSED, sent)
        if closed is not None and closed >= step.ref_close - 5e-4:
            closed = None  # closed by the check's own close, not by the malformed command
        delay = None if closed is None else closed - sent
        if not math.isfinite(sent):
            measured = 'a line out of the bounds: the check closed it, not judged'
        elif opened is None or opened > sent:
            measured = 'the echo never showed the valve open: not judged'
        elif delay is None:
            measured = 'still open {} after a one-byte command: the check closed it'.format(
                _ms(step.ref_close - sent))
        else:
            measured = 'closed {} after a one-byte command'.format(_ms(delay))
        return Row('malformed_command', subject, measured,
                   'closed within {} (the latency + {:g} periods)'.format(
                       _ms(bound), MALFORMED_PERIODS),
                   opened is not None and opened <= sent and delay is not None
                   and delay <= bound)

    # -- the profile -----------------------------------------------------------------------

    def profile_figures(self, defaults: Mapping[str, float]) -> dict[str, Figure]:
        """
        Return the hardware figures of the measures, by ``hardware.*`` name.

        The valves' switch times and the sensor's lag do not show at a 200 Hz sample rate: they
        keep ``defaults``; the dead times are the measured delays less half the switch time and
        the lag so taken (a ramp through a linear stroke and a first-order lag is late by both).

        :param defaults: every figure's default value (the plant's lab profile).
        """
        figures = {name: Figure(float(value), False, 'default') for name, value in
                   defaults.items()}
        lag = defaults.get('pressure_lag_s', 0.0)
        open_switch = defaults.get('valve_open_switch_time_s', 0.0)
        close_switch = defaults.get('valve_close_switch_time_s', 0.0)
        figures['pressure_lag_s'] = Figure(lag, False, 'not seen at the sample rate: default')
        for name in ('valve_open_switch_time_s', 'valve_close_switch_time_s'):
            figures[name] = Figure(defaults.get(name, 0.0), False,
                                   'not seen at the sample rate: default')
        noise, step = self.rest_noise()
        figures['pressure_noise_std_pa'] = Figure(noise, True, 'rms at rest, rounding removed')
        figures['pressure_resolution_pa'] = Figure(step, True, 'the step of the readings')
        positions = [np.asarray(self.rest_positions[j]) for j in self.joints]
        velocities = [np.asarray(self.rest_velocities[j]) for j in self.joints]
        steps = quantum([float(x) for p in positions for x in p])
        position_var = _pooled_variance(positions)
        velocity_var = _pooled_variance(velocities)
        figures['encoder_resolution_rad'] = Figure(steps, True, 'the step of the positions')
        figures['encoder_noise_std_rad'] = Figure(
            math.sqrt(max(position_var - steps ** 2 / 12.0, 0.0)), True,
            'rms of the positions at rest, rounding removed')
        figures['velocity_filter_s'] = Figure(
            velocity_filter_s(position_var, velocity_var), True,
            'the filter giving the velocity noise at rest at a {:g} ms plant step'.format(
                1e3 * PLANT_STEP_S))
        opens, ends, totals = [], [], []
        for s in self.steps:
            if s.kind != 'pulse' or s.code != SUPPLY or not math.isfinite(s.end_stamp):
                continue
            ramp = self.ramp(s)
            if ramp.onset is None or not ramp.moved or ramp.change_pa <= 0.0:
                continue
            totals.append(ramp.onset - s.ref_open)
            applied = self.echo_applied(s.joint, s.line, SUPPLY, s.ref_open)
            if applied is not None:
                opens.append(ramp.onset - applied)
            closed = self.echo_applied(s.joint, s.line, CLOSED, s.ref_close)
            if closed is not None and ramp.end is not None:
                ends.append(ramp.end - closed)
        latency = self.latency()
        if latency is not None:
            mean, spread, count = latency
            figures['command_delay_s'] = Figure(mean, True, 'echo: {} changes'.format(count))
            figures['command_jitter_s'] = Figure(min(spread, mean), True,
                                                 'echo: sqrt(3) deviations')
        elif totals:
            rest = (defaults.get('valve_open_dead_time_s', 0.0) + 0.5 * open_switch + lag)
            figures['command_delay_s'] = Figure(
                max(float(np.mean(totals)) - rest, 0.0), True,
                'no echo: the response less the default valve and sensor delays')
            figures['command_jitter_s'] = Figure(
                min(defaults.get('command_jitter_s', 0.0), figures['command_delay_s'].value),
                False, 'no echo: default')
        if opens:
            delay = float(np.mean(opens))
            budget = 0.5 * open_switch + lag
            if delay < budget:  # quicker than the defaults allow: they shrink to fit
                scale = max(delay, 0.0) / budget
                lag, open_switch = lag * scale, open_switch * scale
                figures['pressure_lag_s'] = Figure(lag, True, 'the default scaled to the '
                                                   'measured open delay')
                figures['valve_open_switch_time_s'] = Figure(
                    open_switch, True, 'the default scaled to the measured open delay')
            figures['valve_open_dead_time_s'] = Figure(
                min(max(delay - 0.5 * open_switch - lag, 0.0), 0.1), True,
                'supply pulses: {} starts after the echo'.format(len(opens)))
        if ends:
            delay = float(np.mean(ends)) - lag
            if delay < 0.5 * close_switch:
                close_switch = 2.0 * max(delay, 0.0)
                figures['valve_close_switch_time_s'] = Figure(
                    close_switch, True, 'the default scaled to the measured close delay')
            figures['valve_close_dead_time_s'] = Figure(
                min(max(delay - 0.5 * close_switch, 0.0), 0.1), True,
                'supply pulses: {} ends after the echo'.format(len(ends)))
        return figures


def closed_at_start_rows(
        joints: Sequence[str],
        states: Mapping[str, tuple[tuple[int, float], tuple[int, float]]]) -> list[Row]:
    """
    Return the ``closed_at_start`` verdicts: the echo before the check commanded anything.

    :param joints: the joints checked.
    :param states: the last echo heard before the check's first command, ``{joint: ((code,
        dwell s), (code, dwell s))}`` (as :meth:`DriverCheck.record_echo` takes it).
    """
    rows = []
    for joint in joints:
        codes = states.get(joint)
        if codes is None:
            measured = 'not in the echo'
        else:
            measured = ', '.join('line {} {}'.format(line, VALVE_NAMES.get(code, str(code)))
                                 for line, (code, _) in zip(LINES, codes))
        rows.append(Row('closed_at_start', joint, measured + ' (echo, before any command)',
                        'every line closed', codes is not None and all(
                            code == CLOSED for code, _ in codes)))
    return rows


def _pooled_variance(series: Sequence[np.ndarray]) -> float:
    total, dof = 0.0, 0
    for values in series:
        if values.size >= 3:
            variance, n = detrended_variance(np.arange(values.size, dtype=float), values)
            total += variance * n
            dof += n
    return total / dof if dof else 0.0


def stream_rows(name: str, trace: Trace, contract: Contract, tolerance: float) -> list[Row]:
    """
    Return the verdicts of one stream's rate, gaps and stamps.

    :param name: the topic (or a group's name).
    :param trace: its messages.
    :param contract: the contract's figures.
    :param tolerance: the rate may differ from the nominal one by this share.
    """
    received = np.asarray(trace.received)
    stamps = np.asarray(trace.stamps)
    nominal = contract.nominal_rate_hz
    if received.size < 3:
        return [Row('rate', name, '{} messages'.format(received.size),
                    '{:g} Hz'.format(nominal), False)]
    rate = (received.size - 1) / float(received[-1] - received[0])
    gaps = np.diff(received)
    p99 = float(np.percentile(gaps, 99))
    back = int(np.sum(np.diff(stamps) < 0.0))
    zero = int(np.sum(stamps == 0.0))
    age = received - stamps
    # the offset of the driver's clock, per block: a clock that drifts (simulated time falling
    # behind) is not a late sample
    block = np.floor((received - received[0]) / AGE_BLOCK_S)
    excess = np.empty_like(age)
    for key in np.unique(block):
        mask = block == key
        excess[mask] = age[mask] - age[mask].min()
    spread = float(np.percentile(excess, 95))
    return [
        Row('rate', name, '{:.1f} Hz'.format(rate), '{:g} Hz +- {:g} %'.format(
            nominal, 100 * tolerance), abs(rate - nominal) <= tolerance * nominal),
        Row('rate_jitter', name, 'gaps: sd {}, 99 % {}, max {}'.format(
            _ms(float(np.std(gaps))), _ms(p99), _ms(float(gaps.max()))),
            '99 % of the gaps <= {}'.format(_ms(contract.stale_timeout_s)),
            p99 <= contract.stale_timeout_s),
        Row('stamps', name + ' present', '{} of {} zero'.format(zero, stamps.size),
            'none zero', zero == 0),
        Row('stamps', name + ' monotonic', '{} back'.format(back), 'none back', back == 0),
        Row('stamps', name + ' receive', 'receive - stamp: {:.3f} s, spread {}'.format(
            float(np.min(age)), _ms(spread)),
            '95 % within {} of the least (per {:g} s)'.format(
                _ms(contract.stale_timeout_s), AGE_BLOCK_S), spread <= contract.stale_timeout_s),
    ]


def paired_row(name: str, trace: Trace, cycles: Trace, period_s: float) -> Row:
    """
    Return the verdict of whether a stream's stamps are those of ``/joint_states``.

    :param name: the stream's name.
    :param trace: its messages.
    :param cycles: the ``/joint_states`` messages.
    :param period_s: the sample period, s (a stamp pairs within half of it).
    """
    stamps = np.asarray(trace.stamps)
    cycle = np.unique(np.asarray(cycles.stamps))
    if not stamps.size or not cycle.size:
        return Row('stamps', name + ' paired', 'no messages', 'stamps of /joint_states', False)
    index = np.clip(np.searchsorted(cycle, stamps), 1, max(cycle.size - 1, 1))
    nearest = np.minimum(np.abs(cycle[index - 1] - stamps), np.abs(cycle[np.minimum(
        index, cycle.size - 1)] - stamps))
    share = float(np.mean(nearest <= 0.5 * period_s))
    return Row('stamps', name + ' paired', '{:.1f} % with a /joint_states stamp'.format(
        100 * share), '>= 95 % within half a period', share >= 0.95)


__all__ = [
    'ATMOSPHERE_RANGE_PA', 'closed_at_start_rows', 'Command', 'Contract', 'detrended_variance',
    'DriverCheck', 'Figure', 'Limits', 'LINES', 'MALFORMED', 'paired_row',
    'quantum', 'Ramp', 'Row', 'Step', 'stream_rows', 'Trace', 'velocity_filter_s',
]
