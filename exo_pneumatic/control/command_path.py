"""
The command path of one drive: when the valve commands it sends act at the valves (no ROS).

A drive sends a valve command after each sample; the plant or the hardware driver applies it
later.  DDS, the driver's I/O board, a lab network, a busy PC and the valves' own dead time all
add to that latency, and it varies.  The fault monitor must judge the interval between two
samples by the valve state that was in force at the valves, not by the command just sent, and
the controller must act knowing that what it sends now acts later.  This module measures the
path; nothing needs to be told.  Two sources, used together:

* **The echo.**  The plant, and by the contract a hardware driver, may publish the codes it has
  applied and how long each has been applied, stamped with the sample's time
  (``/exo/valve_states``, :meth:`CommandPath.echo`).  Where the echo of a sample has arrived,
  the code in force over the interval that sample ends is known up to the valves' own dead and
  switching time (``valve_margin_s``), and each applied change, matched to the command change
  that asked for it, is one latency sample.
* **The response.**  Each change of a line's command steps the rate at which its pressure moves
  (net of the gas law: the monitor's residual).  :func:`fit_latency` finds the shift of the
  command history that explains the residuals of a recent window best (least squares, one
  flow coefficient per open code); that shift is one latency sample.

The latest :data:`WINDOW` samples give the :class:`PathEstimate`: the mean latency, its spread
(the jitter) and the bounds ``[low, high]`` (the extreme samples widened by ``margin_s``) that
the monitor judges intervals with (:meth:`CommandPath.in_force`).  Until :data:`MIN_SAMPLES`
echo samples or :data:`MIN_RESPONSE_SAMPLES` response samples are in, the path is
*unmeasured*: the bounds are ``[0, max_latency_s]``, so a slow path never reads as a fault.
The controller uses the mean and the flow coefficients learned here to predict what the
commands already sent but not yet in force will still do (:meth:`CommandPath.in_flight_pa`,
a Smith predictor).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import NamedTuple

from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.orifice import orifice_flow
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
import numpy as np
import numpy.typing as npt

WINDOW = 32
"""Latency samples the estimate keeps (the newest)."""
MIN_SAMPLES = 3
"""Echo samples needed before the path counts as measured (each is exact)."""
MIN_RESPONSE_SAMPLES = 8
"""Response samples needed, without the echo (each a fit of a window of residuals)."""
FIT_WINDOW_S = 0.25
"""Span of the residuals one response fit uses, s; also the least time between two fits."""
FIT_COARSE_STEP_S = 0.001
"""Latency grid of the response fit, s (then refined ten times finer around the best)."""
FIT_MIN_R2 = 0.7
"""Least share of the residuals' energy a response fit must explain."""
FIT_MIN_SIGNAL = 8.0
"""Least energy of the fitted response, in residual noise variances (a clear response)."""
FIT_MIN_CONTRAST = 1.15
"""A fit counts only if a shift 3 ms either way fits this much worse (the shift is seen)."""
ISOLATION_S = 0.02
"""Unmeasured, an echo gives a latency sample only of a change with no other within this, s."""
PLAUSIBLE_DEVIATIONS = 3.0
"""Measured, an echo's latency sample lies within this many jitters of the mean ..."""
PLAUSIBLE_MARGIN_S = 0.005
"""... and this margin, s."""
LOST_MATCHES = 10
"""Applied changes in a row with no plausible sent change: the path is measured anew."""
RATE_SMOOTHING = 0.2
"""Weight of a new interval in the learned flow coefficients."""
RATE_BIN_PA = 25e3
"""The flow coefficients are learned per band of line pressure this wide (a valve's flow does
not follow :func:`flow_shape` exactly over the whole range), Pa."""
NOISE_SMOOTHING = 0.02
"""Weight of a new closed interval in the residual noise estimate."""
NOISE_MIN_SAMPLES = 20
"""Closed intervals before the measured noise replaces the prior (a few say little)."""
OPEN_CODES = (SUPPLY, VACUUM, ATMOSPHERE)
CRITICAL_RATIO = 0.3
"""The critical pressure ratio the drive's flow shape assumes (a typical solenoid valve)."""
_INV_SPAN = 1.0 / (1.0 - CRITICAL_RATIO)

ECHO_EXPECTED_S = 0.1
"""An echo of a sample that has been judged within this long (of the drive's clock) means the
plant or driver echoes: an interval whose own echo was lost is then not judged, s."""

SOURCES = ('none', 'told', 'response', 'echo')
"""Where the estimate comes from: nothing yet, the configured latency, the pressure response,
the plant's or driver's echo of the applied valves."""


@dataclasses.dataclass(frozen=True)
class PathSettings:
    """
    How the command path is judged; SI units.

    :param told_latency_s: a latency stated by the user (``fault_monitor.command_latency_s``):
        the upper bound is never below it (plus the margin), and the controller assumes it
        until the path is measured, s.
    :param max_latency_s: the longest latency a command may have before it acts (the valve
        watchdog of the plant or driver closes the valves of a command older than that): the
        upper bound while the path is unmeasured, and the longest latency sample taken, s.
    :param margin_s: the measured bounds are widened by this (the valves' switching ramps, the
        resolution of the measurement), s.
    :param valve_margin_s: with the echo, a code counts as in force this long after it was
        applied (the valves' own dead and switching time), s.
    :param supply_rate_per_s: prior flow coefficient of a supply valve: the choked filling
        rate over the supply pressure, 1/s.
    :param vacuum_rate_per_s: prior of a vacuum valve, ``-dp/dt / p``, 1/s.
    :param atmosphere_rate_per_s: prior of an atmosphere valve: the choked rate over the
        upstream pressure, 1/s.
    """

    told_latency_s: float = 0.0
    max_latency_s: float = 0.1
    margin_s: float = 0.003
    valve_margin_s: float = 0.006
    supply_rate_per_s: float = 1.0
    vacuum_rate_per_s: float = 2.0
    atmosphere_rate_per_s: float = 2.0

    def __post_init__(self) -> None:
        finite_fields(self, [f.name for f in dataclasses.fields(self)], minimum=0.0)
        if self.max_latency_s <= 0.0:
            raise ValueError('max_latency_s must be > 0, got {!r}'.format(self.max_latency_s))


@dataclasses.dataclass(frozen=True)
class PathEstimate:
    """
    What is known of the command path.

    :param source: one of :data:`SOURCES`.
    :param samples: latency samples behind the estimate.
    :param latency_s: mean latency, s (NaN when not measured).
    :param jitter_s: standard deviation of the samples, s (NaN when not measured).
    :param low_s: no command acts earlier than this after it was sent, s.
    :param high_s: every command acts by this long after it was sent, s.
    """

    source: str
    samples: int
    latency_s: float
    jitter_s: float
    low_s: float
    high_s: float

    @property
    def measured(self) -> bool:
        """Return True when the estimate rests on measured samples."""
        return self.source in ('response', 'echo')


def flow_shape(code: int, pressure_pa: float, p_atm_pa: float,
               supply_pa: float = 600e3) -> float:
    """
    Return how an open valve's flow scales with the line pressure (its coefficient's unit).

    The ISO 6358 shape (:func:`exo_pneumatic.model.orifice.orifice_flow` with unit
    coefficient and a typical critical ratio :data:`CRITICAL_RATIO`) of the flow into the line,
    in Pa: from the supply (``supply_pa``, taken as the drive's ceiling), to a vacuum at 0 Pa
    (choked: ``-p``), to or from the atmosphere (choked far from it, as the square root of the
    difference near it).  A closed line: 0.  The learned coefficient per pressure band
    (:data:`RATE_BIN_PA`) takes up what this does not know of the valve.

    :param code: the valve code.
    :param pressure_pa: the line pressure, Pa absolute.
    :param p_atm_pa: atmospheric pressure, Pa absolute.
    :param supply_pa: the supply pressure, Pa absolute.
    """
    if code == SUPPLY:
        return orifice_flow(supply_pa, pressure_pa, 1.0, CRITICAL_RATIO, _INV_SPAN)
    if code == VACUUM:
        return -pressure_pa
    if code == ATMOSPHERE:
        return orifice_flow(p_atm_pa, pressure_pa, 1.0, CRITICAL_RATIO, _INV_SPAN)
    return 0.0


def fit_latency(starts_s: npt.ArrayLike, ends_s: npt.ArrayLike, residuals_pa: npt.ArrayLike,
                pressures_pa: npt.ArrayLike, changes: list[tuple[float, int]],
                max_latency_s: float, p_atm_pa: float, noise_pa: float,
                supply_pa: float = 600e3) -> tuple[float, float] | None:
    """
    Return the latency that best explains a window of residuals by the commands sent, or None.

    For a candidate latency ``L`` the line's code in force at time ``t`` is the command sent at
    ``t - L``; each interval's residual is modelled as the sum over the open codes of a flow
    coefficient times :func:`flow_shape` times the time that code was in force in the
    interval.  The coefficients are fitted by least squares for every ``L`` of a grid (1 ms,
    then 0.1 ms around the best); the best ``L`` is returned if the fit explains the residuals
    (:data:`FIT_MIN_R2`), the response is clear (:data:`FIT_MIN_SIGNAL`) and the shift is seen
    (:data:`FIT_MIN_CONTRAST`).

    :param starts_s: start of each interval (the earlier sample's time), s.
    :param ends_s: end of each interval, s.
    :param residuals_pa: each interval's residual (measured minus gas-law prediction), Pa.
    :param pressures_pa: the line pressure at each interval's start, Pa.
    :param changes: the command changes ``(send time s, code)`` in time order, the first one
        in force before the window's start less ``max_latency_s``.
    :param max_latency_s: the largest latency tried, s.
    :param p_atm_pa: atmospheric pressure, Pa.
    :param noise_pa: standard deviation of a residual from noise alone, Pa.
    :param supply_pa: the supply pressure of the flow shape, Pa.
    :returns: ``(latency s, share of the energy explained)``, or None.
    """
    a = np.asarray(starts_s, dtype=float)
    b = np.asarray(ends_s, dtype=float)
    r = np.asarray(residuals_pa, dtype=float)
    p = np.asarray(pressures_pa, dtype=float)
    total = float(r @ r)
    if len(r) < 4 or total <= 0.0 or not changes:
        return None
    codes = sorted({code for _, code in changes if code != CLOSED})
    if not codes:
        return None
    send = np.array([t for t, _ in changes] + [math.inf])
    code_of = np.array([code for _, code in changes])
    shapes = np.array([[flow_shape(code, value, p_atm_pa, supply_pa) for value in p]
                       for code in codes])

    def sse(latencies: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        # overlap (grid, interval, segment) of each interval with each shifted command segment
        lo = send[None, :-1] + latencies[:, None]
        hi = send[None, 1:] + latencies[:, None]
        overlap = (np.minimum(b[None, :, None], hi[:, None, :])
                   - np.maximum(a[None, :, None], lo[:, None, :]))
        np.maximum(overlap, 0.0, out=overlap)
        x = np.stack([overlap[:, :, code_of == code].sum(axis=2) * shapes[k][None, :]
                      for k, code in enumerate(codes)], axis=2)
        xtx = np.einsum('gjc,gjd->gcd', x, x)
        xty = np.einsum('gjc,j->gc', x, r)
        xtx += np.eye(len(codes))[None] * 1e-12 * (1.0 + np.abs(xtx).max())
        k = np.linalg.solve(xtx, xty[:, :, None])[:, :, 0]
        return total - np.einsum('gc,gc->g', k, xty)

    coarse = np.arange(0.0, max_latency_s + 1e-12, FIT_COARSE_STEP_S)
    errors = sse(coarse)
    best = int(np.argmin(errors))
    fine = np.clip(coarse[best] + np.arange(-10, 11) * FIT_COARSE_STEP_S / 10.0, 0.0,
                   max_latency_s)
    fine_errors = sse(fine)
    latency = float(fine[int(np.argmin(fine_errors))])
    error = float(fine_errors.min())
    explained = 1.0 - error / total
    if (explained < FIT_MIN_R2 or total - error < FIT_MIN_SIGNAL * noise_pa ** 2
            or latency >= max_latency_s - FIT_COARSE_STEP_S):
        return None
    nearby = sse(np.clip(np.array([latency - 0.003, latency + 0.003]), 0.0, max_latency_s))
    if float(nearby.max()) < FIT_MIN_CONTRAST * max(error, 1e-300):
        return None
    return latency, explained


class InForce(NamedTuple):
    """
    The code in force at the valves over an interval (:meth:`CommandPath.in_force`).

    :param code: the code in force over the whole interval, or None (it may have changed).
    :param known: from the echo of the applied valves (else from the latency estimate).
    :param since_s: when that code was sent (estimate) or applied (echo), s.
    :param before: the code before it.
    """

    code: int | None
    known: bool
    since_s: float
    before: int


class _Line:
    """What the path tracks of one line."""

    def __init__(self) -> None:
        # (send time, code) of every command change; the line starts closed
        self.changes: collections.deque[tuple[float, int]] = collections.deque(
            [(-math.inf, CLOSED)], maxlen=256)
        self.matched_s = -math.inf  # send time of the newest change matched to the echo
        self.intervals: collections.deque[tuple[float, float, float, float]] = (
            collections.deque(maxlen=int(2 * FIT_WINDOW_S / 0.001)))
        self.echo_code: int | None = None
        self.echo_before = CLOSED
        self.echo_applied_s = -math.inf
        self.next_fit_s = -math.inf
        self.changed_since_fit = False
        # code -> {pressure band: learned flow coefficient}
        self.rates: dict[int, dict[int, float]] = {}

    @property
    def code(self) -> int:
        return self.changes[-1][1]


class CommandPath:
    """
    The command path of one drive's two lines (see the module docstring).

    Feed it every command sent (:meth:`sent`), every echo (:meth:`echo`) and every judged
    interval's residual (:meth:`observe`); ask it which code was in force
    (:meth:`in_force`) and what the commands in flight will still do (:meth:`in_flight_pa`).

    :param settings: the :class:`PathSettings`.
    :param p_atm_pa: atmospheric pressure, Pa absolute.
    :param supply_pa: the supply pressure the flow shape assumes (the drive's ceiling), Pa.
    """

    def __init__(self, settings: PathSettings = PathSettings(),
                 p_atm_pa: float = 100e3, supply_pa: float = 600e3) -> None:
        self.settings = settings
        self.p_atm_pa = p_atm_pa
        self.supply_pa = supply_pa
        self._samples: collections.deque[tuple[float, str]] = collections.deque(maxlen=WINDOW)
        self._noise_prior = [0.0, 0.0]
        # the prior flow coefficient of each code (index = code)
        self._priors = (0.0, settings.supply_rate_per_s, settings.vacuum_rate_per_s,
                        settings.atmosphere_rate_per_s)
        self.reset()

    # -- inputs -------------------------------------------------------------------------------

    def reset(self) -> None:
        """
        Start over (a new plant or driver, a new time base).

        The history of commands, the echo, the latency samples, the learned flows and the
        measured noise are forgotten; the noise prior (the sensor's stated figure) stays.
        """
        self._samples.clear()
        self._echo_samples = 0  # how many of the samples are of the echo
        self._lines = [_Line(), _Line()]
        self._echo_stamp_s: float | None = None
        self._echo_judged_s = -math.inf
        self._shortest_s = math.inf
        self._lost = 0
        self._noise_var = [0.0, 0.0]
        self._noise_mean = [0.0, 0.0]
        self._noise_count = [0, 0]
        self._estimate = self._make_estimate()

    def sent(self, time_s: float, code_a: int, code_b: int) -> None:
        """
        Record the valve codes sent after the sample at ``time_s`` (the drive's clock).

        :param time_s: the sample's time, s.
        """
        for line, code in zip(self._lines, (code_a, code_b)):
            if code != line.code and time_s > line.changes[-1][0]:
                line.changes.append((time_s, code))
                line.changed_since_fit = True
            elif code != line.code:
                # two commands for one sample: the later one stands
                line.changes[-1] = (line.changes[-1][0], code)

    def echo(self, stamp_s: float, codes: tuple[int, int],
             dwell_s: tuple[float, float]) -> None:
        """
        Take the echo of the valves applied at the plant or driver at the sample ``stamp_s``.

        :param stamp_s: the sample's time (the stamp of the pressures and joint states), s.
        :param codes: the code applied on each line.
        :param dwell_s: how long each line's code had been applied at ``stamp_s``, s.
        """
        self._echo_stamp_s = stamp_s
        for line, code, dwell in zip(self._lines, codes, dwell_s):
            applied = stamp_s - max(dwell, 0.0)
            if line.echo_code is not None and applied > line.echo_applied_s + 1e-9:
                self._match(line, code, applied)
                line.echo_before = line.echo_code
            line.echo_code = code
            line.echo_applied_s = applied

    def _match(self, line: _Line, code: int, applied_s: float) -> None:
        """
        Take the latency of the command change an applied change answers, if it is certain.

        The plant applies the changes in the order they were sent, but the echo samples its
        state once a cycle: a short pulse may never show, and a line pulsing every cycle
        gives changes the echo cannot tell apart.  The candidates are the unmatched changes
        to ``code`` sent within ``max_latency_s`` before ``applied_s``.  While the path is
        unmeasured, a sample is taken only of the one candidate, and of an isolated change
        (no other change of the line within :data:`ISOLATION_S`; the drive then waits out
        its pulses).  Once measured, of the one candidate whose latency lies within
        :data:`PLAUSIBLE_DEVIATIONS` jitters and :data:`PLAUSIBLE_MARGIN_S` of the mean;
        :data:`LOST_MATCHES` applied changes in a row that none answers (the path changed)
        put the path back to unmeasured.  A wrong match would bias the very bounds the
        matching relies on.
        """
        estimate = self._estimate
        earliest = applied_s - self.settings.max_latency_s
        changes = line.changes
        # The changes are in time order: the candidates are in the tail (a scan from the
        # newest back, not over the whole history, every echoed change).
        candidates = []
        for index in range(len(changes) - 1, -1, -1):
            sent_s, sent_code = changes[index]
            if sent_s <= line.matched_s or sent_s < earliest - 1e-6:
                break
            if sent_code == code and sent_s <= applied_s + 1e-6 and math.isfinite(sent_s):
                candidates.append(index)
        if not candidates:
            return
        candidates.reverse()
        if estimate.measured:
            reach = PLAUSIBLE_DEVIATIONS * estimate.jitter_s + PLAUSIBLE_MARGIN_S
            plausible = [index for index in candidates
                         if abs(applied_s - changes[index][0] - estimate.latency_s) <= reach]
            if not plausible:
                self._lost += 1
                if self._lost >= LOST_MATCHES:
                    self._samples.clear()
                    self._echo_samples = 0
                    self._estimate = self._make_estimate()
                    self._lost = 0
                return
            self._lost = 0
            index = min(plausible, key=lambda i: abs(
                applied_s - changes[i][0] - estimate.latency_s))
            line.matched_s = changes[index][0]
            if len(plausible) == 1:
                self._add_sample(max(applied_s - changes[index][0], 0.0), 'echo')
            return
        index = candidates[-1]
        line.matched_s = changes[index][0]
        if len(candidates) != 1:
            return
        sent_s = changes[index][0]
        isolated = (index == 0 or sent_s - changes[index - 1][0] >= ISOLATION_S) and (
            index + 1 == len(changes) or changes[index + 1][0] - sent_s >= ISOLATION_S)
        if isolated:
            self._add_sample(max(applied_s - sent_s, 0.0), 'echo')

    def observe(self, line_index: int, start_s: float, end_s: float, residual_pa: float,
                pressure_pa: float, code: int | None) -> None:
        """
        Learn from one interval of a line: the response fit, the flow coefficients, the noise.

        :param line_index: 0 (a) or 1 (b).
        :param start_s: the earlier sample's time, s.
        :param end_s: this sample's time, s.
        :param residual_pa: measured minus the gas law's prediction over the interval, Pa.
        :param pressure_pa: the line pressure at the interval's start, Pa.
        :param code: the code in force over the whole interval (:meth:`in_force`), or None.
        """
        line = self._lines[line_index]
        duration = end_s - start_s
        if duration <= 0.0:
            return
        self._shortest_s = min(self._shortest_s, duration)
        if code == CLOSED and duration <= 1.5 * self._shortest_s:
            # The spread about the mean residual: a leak's steady drift moves the mean, not
            # the noise.  Of one-period intervals only: one that spans lost samples adds the
            # model's error over its length, and an inflated noise would raise every
            # threshold that rests on it.
            # Welford's running mean and variance, then exponential forgetting.
            n = self._noise_count[line_index] = self._noise_count[line_index] + 1
            weight = max(NOISE_SMOOTHING, 1.0 / n)
            deviation = residual_pa - self._noise_mean[line_index]
            self._noise_mean[line_index] += weight * deviation
            self._noise_var[line_index] = (1.0 - weight) * (
                self._noise_var[line_index] + weight * deviation ** 2)
        elif code is not None:
            shape = flow_shape(code, pressure_pa, self.p_atm_pa, self.supply_pa)
            if abs(shape) * self._prior(code) * duration > 4.0 * self.noise_pa(line_index):
                rate = residual_pa / (shape * duration)
                if rate > 0.0:
                    bands = line.rates.setdefault(code, {})
                    band = int(pressure_pa // RATE_BIN_PA)
                    old = bands.get(band)
                    bands[band] = rate if old is None else old + RATE_SMOOTHING * (rate - old)
        if line.intervals and line.intervals[-1][1] > start_s + 1e-9:
            line.intervals.clear()  # a restarted stream: the window starts again
        line.intervals.append((start_s, end_s, residual_pa, pressure_pa))
        if line.changed_since_fit and end_s >= line.next_fit_s:
            self._fit(line_index, end_s)

    def _fit(self, line_index: int, now_s: float) -> None:
        line = self._lines[line_index]
        if self._echo_samples:
            # the echo is exact and a response sample would be dropped (_add_sample): no fit
            line.changed_since_fit = False
            line.next_fit_s = now_s + FIT_WINDOW_S
            return
        window = [iv for iv in line.intervals if iv[0] >= now_s - FIT_WINDOW_S]
        if len(window) < 4:
            return
        line.next_fit_s = now_s + FIT_WINDOW_S
        s = self.settings
        first = window[0][0] - s.max_latency_s
        changes = list(line.changes)
        start = 0
        for index, (sent_s, _) in enumerate(changes):
            if sent_s <= first:
                start = index
        used = changes[start:]
        if not any(sent_s > first for sent_s, _ in used):
            line.changed_since_fit = False
            return
        line.changed_since_fit = False
        result = fit_latency([iv[0] for iv in window], [iv[1] for iv in window],
                             [iv[2] for iv in window], [iv[3] for iv in window], used,
                             s.max_latency_s, self.p_atm_pa,
                             max(self.noise_pa(line_index), 50.0), self.supply_pa)
        if result is not None:
            self._add_sample(result[0], 'response')

    def _add_sample(self, latency_s: float, source: str) -> None:
        if source == 'response' and self._echo_samples:
            return  # the echo is exact: a fit adds only noise to it
        if len(self._samples) == self._samples.maxlen and self._samples[0][1] == 'echo':
            self._echo_samples -= 1
        self._samples.append((latency_s, source))
        self._echo_samples += source == 'echo'
        self._estimate = self._make_estimate()

    # -- results ------------------------------------------------------------------------------

    @property
    def estimate(self) -> PathEstimate:
        """Return the current :class:`PathEstimate`."""
        return self._estimate

    def _make_estimate(self) -> PathEstimate:
        s = self.settings
        told_high = s.told_latency_s + s.margin_s if s.told_latency_s > 0.0 else 0.0
        echoed = self._echo_samples > 0
        if len(self._samples) < (MIN_SAMPLES if echoed else MIN_RESPONSE_SAMPLES):
            if s.told_latency_s > 0.0:
                return PathEstimate('told', len(self._samples), s.told_latency_s, 0.0, 0.0,
                                    max(told_high, s.max_latency_s))
            return PathEstimate('none', len(self._samples), math.nan, math.nan, 0.0,
                                s.max_latency_s)
        values = [latency for latency, _ in self._samples]
        mean = sum(values) / len(values)
        jitter = math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))
        source = 'echo' if echoed else 'response'
        low = max(0.0, min(values) - s.margin_s)
        high = max(max(values) + s.margin_s, told_high)
        return PathEstimate(source, len(values), mean, jitter, low, high)

    def noise_pa(self, line_index: int) -> float:
        """
        Return the residual noise of a closed line (its standard deviation), Pa.

        The prior (:meth:`set_noise_prior`, else 0) until :data:`NOISE_MIN_SAMPLES` closed
        intervals were seen: a few intervals give a spread far off either way.
        """
        if not self.noise_measured(line_index):
            return self._noise_prior[line_index]
        return math.sqrt(self._noise_var[line_index])

    def noise_measured(self, line_index: int) -> bool:
        """Return whether the residual noise of a line is measured (else it is the prior)."""
        return self._noise_count[line_index] >= NOISE_MIN_SAMPLES

    def set_noise_prior(self, line_index: int, residual_std_pa: float) -> None:
        """Take the residual noise to expect until it is measured (a sensor's stated variance)."""
        if math.isfinite(residual_std_pa):
            self._noise_prior[line_index] = max(residual_std_pa, 0.0)

    def in_force(self, line_index: int, start_s: float, end_s: float) -> InForce:
        """
        Return the code in force at the valves over the whole interval (an :class:`InForce`).

        With the echo of the sample ``end_s``: that echo's code, if it was applied at least
        ``valve_margin_s`` before ``start_s`` (``known``).  Otherwise from the commands sent
        and the bounds of the estimate: the newest change that may act before ``end_s`` must
        have acted by ``start_s``.  The code is None when it may change within the interval.

        :param line_index: 0 (a) or 1 (b).
        :param start_s: the interval's start (the earlier sample's time), s.
        :param end_s: its end (this sample's time), s.
        """
        line = self._lines[line_index]
        stamp = self._echo_stamp_s
        if stamp is not None and line.echo_code is not None and abs(stamp - end_s) <= 1e-6:
            self._echo_judged_s = end_s
            steady = line.echo_applied_s <= start_s - self.settings.valve_margin_s + 1e-9
            return InForce(line.echo_code if steady else None, True, line.echo_applied_s,
                           line.echo_before)
        if 0.0 <= end_s - self._echo_judged_s <= ECHO_EXPECTED_S:
            # The plant or driver echoes, but this sample's echo was lost (or is late): what
            # was sent says nothing certain of what was applied (the command may be lost too).
            return InForce(None, False, -math.inf, line.echo_before)
        estimate = self._estimate
        changes = line.changes
        for index in range(len(changes) - 1, -1, -1):
            sent_s, code = changes[index]
            if sent_s + estimate.low_s < end_s - 1e-9:
                before = changes[index - 1][1] if index else CLOSED
                steady = sent_s + estimate.high_s <= start_s + 1e-9
                if steady and stamp is not None and line.echo_code is not None:
                    steady = self._echo_agrees(line, code, sent_s + estimate.high_s, start_s)
                return InForce(code if steady else None, False, sent_s, before)
        return InForce(None, False, -math.inf, CLOSED)

    def _echo_agrees(self, line: _Line, code: int, acted_by_s: float, start_s: float) -> bool:
        """
        Return whether the newest echo (of an earlier sample) leaves the estimate standing.

        The estimate says ``code`` acted by ``acted_by_s``.  An echo of a later sample that
        shows another code contradicts it (the command, and its repeats, were lost, or came
        later than ever measured); an echo that shows it applied after ``start_s`` less the
        valves' margin says the interval began before it acted.
        """
        stamp = self._echo_stamp_s
        assert stamp is not None
        if line.echo_code == code:
            return line.echo_applied_s <= start_s - self.settings.valve_margin_s + 1e-9
        return stamp < acted_by_s

    def echo_contradicts(self) -> bool:
        """
        Return whether the newest echo shows other codes than the last sent, too late to wait.

        True when, on either line, the echo of a sample at least the upper latency bound and
        the valves' margin after the last change was sent still shows another code: the
        change, and its repeats, were lost on the way (:class:`~exo_pneumatic.control.
        valve_sender.ValveSender` sends it again).
        """
        stamp = self._echo_stamp_s
        if stamp is None:
            return False
        wait_s = self._estimate.high_s + self.settings.valve_margin_s
        for line in self._lines:
            if line.echo_code is None or line.echo_code == line.code:
                continue
            if stamp >= line.changes[-1][0] + wait_s - 1e-9:
                return True
        return False

    def possible_codes(self, line_index: int, start_s: float, end_s: float) -> set[int]:
        """
        Return every code that may be in force at some time of the interval.

        Each change sent that may act within the interval (by the bounds of the estimate)
        and the code in force before them; with the echo of the sample ``end_s``, its code and
        the one before it as well.

        :param line_index: 0 (a) or 1 (b).
        :param start_s: the interval's start, s.
        :param end_s: its end, s.
        """
        line = self._lines[line_index]
        stamp = self._echo_stamp_s
        codes: set[int] = set()
        if stamp is not None and line.echo_code is not None and abs(stamp - end_s) <= 1e-6:
            # The echo names the last two codes only: over an interval that spans lost
            # samples the line may have seen more, which the commands sent still tell.
            codes = {line.echo_code, line.echo_before}
        estimate = self._estimate
        for sent_s, code in reversed(line.changes):
            if sent_s + estimate.low_s >= end_s - 1e-9:
                continue  # acts after the interval
            codes.add(code)
            if sent_s + estimate.high_s <= start_s + 1e-9:
                break  # in force by the start: nothing older can be
        return codes or {CLOSED}

    def rate_pa_s(self, line_index: int, code: int, pressure_pa: float) -> float:
        """Return the expected rate of change of a line's pressure with ``code`` open, Pa/s."""
        if code == CLOSED:
            return 0.0
        bands = self._lines[line_index].rates.get(code)
        coefficient = self._prior(code)
        if bands:
            band = int(pressure_pa // RATE_BIN_PA)
            for offset in (0, -1, 1, -2, 2):
                if band + offset in bands:
                    coefficient = bands[band + offset]
                    break
        return coefficient * flow_shape(code, pressure_pa, self.p_atm_pa, self.supply_pa)

    def _prior(self, code: int) -> float:
        return self._priors[code]

    def latency_s(self) -> float:
        """Return the latency the controller compensates, s (0 when neither measured nor told)."""
        estimate = self._estimate
        if estimate.measured or estimate.source == 'told':
            return estimate.latency_s
        return 0.0

    def in_flight_pa(self, line_index: int, time_s: float, pressure_pa: float) -> float:
        """
        Return how far the commands sent but not yet in force will still move a line, Pa.

        The commands sent in ``(time_s - L, time_s]`` (``L`` the mean latency) act after the
        sample at ``time_s``: each open code for as long as it was sent, at the learned flow
        coefficient and the current pressure.

        :param line_index: 0 (a) or 1 (b).
        :param time_s: the current sample's time, s.
        :param pressure_pa: the line's pressure now, Pa.
        """
        latency = self.latency_s()
        if latency <= 0.0:
            return 0.0
        since = time_s - latency
        changes = self._lines[line_index].changes
        last_s, last_code = changes[-1]
        if last_code == CLOSED and last_s <= since:
            return 0.0  # closed for longer than the latency: nothing in flight
        total = 0.0
        end = time_s
        for sent_s, code in reversed(changes):
            start = max(sent_s, since)
            if code != CLOSED and end > start:
                total += self.rate_pa_s(line_index, code, pressure_pa) * (end - start)
            if sent_s <= since:
                break
            end = sent_s
        return total
