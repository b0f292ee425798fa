"""
Per-drive fault detection from what a drive sees each cycle (no ROS).

Every cycle the drive gives the monitor the joint angle and the two measured line pressures,
and tells it the valve codes it commanded after that sample.  The monitor judges each interval
between two samples by the code that was *in force at the valves* over the whole interval,
which its :class:`~exo_pneumatic.control.command_path.CommandPath` knows from the plant's or
driver's echo of the applied valves, or from the command path's measured latency (an interval
in which the code may have changed is not judged).  What the physics allows for each line:

* a line closed over the interval is a closed chamber: ``p V^n`` is constant (eq. 6, 9
  generalised), so the model predicts ``p_now = p_prev (V_prev / V_now)^n`` from the measured
  motion alone.  The *residual* ``p_now - p_pred`` is zero for a tight chamber;
* a line with a valve open must move towards that valve's reservoir (supply up, vacuum down,
  atmosphere towards ``p_atm``), net of the gas-law change.

A path slower than measured must not read as a fault: without the echo, a fault that the late
effect of the line's previous command would also explain (a closed line still moving the way
the valve it had open moves it, an opened valve not yet moving its line) is only reported once
the line's command has stood ``max_command_latency_s``; with the echo the valves' state is
known.  The thresholds of the drift and response checks rise with the residual noise measured
on closed lines (``drift_pa`` to at least 5, ``response_min_pa`` to at least 4 noise standard
deviations), so a noisier transducer does not read as a leak.

Faults (``Fault.kind``), what they look like, their level and what the drive does
(``Fault.action``):

* ``leak`` (WARN, compensate): a closed segment drifts at least ``drift_pa`` towards p_atm,
  slower than ``vent_rate_pa_s``, in ``leak_confirm`` segments within ``leak_window_s``.
  ERROR, still compensating, when the line then stays more than ``keep_up_pa`` off its target
  for ``keep_up_s`` (the supply cannot keep up).
* ``vent`` (ERROR, degrade): the same drift at ``vent_rate_pa_s`` or faster (a valve stuck
  open to atmosphere, or a gross leak).
* ``stuck_open`` (ERROR, degrade): a closed segment drifts *away* from p_atm (only a supply or
  vacuum valve can do that).
* ``no_response`` (ERROR, degrade): a valve open for ``response_time_s`` moved its line less
  than ``response_min_pa`` (valve stuck closed, or its reservoir at the line pressure); where a
  working supply or vacuum valve moves the line less than that noise threshold in the window
  (a slow vacuum at a low pressure, noisy readings), the window grows until it must have, up
  to :data:`RESPONSE_WINDOW_MAX` times.
* ``supply_lost`` / ``vacuum_lost`` (ERROR, degrade): with that valve open the line moved the
  wrong way, or slower than a working supply (vacuum) moves it.
* ``frozen`` (ERROR, hold): the reading of a closed line is exactly unchanged for
  ``freeze_samples`` samples (more on a quantised transducer that repeats by chance, so that a
  chance run is below :data:`FREEZE_CHANCE`) while the gas law predicts a net
  ``freeze_min_pa`` of change, or 5 residual noise deviations if more (the joint moves: more
  than a few steps of the ADC, and more than encoder noise moves the prediction of a still
  joint), or over a whole response window with a valve open.
* ``jump`` (ERROR, hold): one sample's residual exceeds ``jump_pa`` (4 x that with a valve
  open): no valve moves a line that fast.
* ``out_of_limits`` (ERROR, hold): a reading outside [floor - margin, ceiling + margin].

``compensate``: the drive goes on re-trimming the line (a hold would let the leak drain the
trapped air and the arm would sag).  ``degrade``: the line is *lost* (its pressure follows a
reservoir whatever the drive commands); the drive closes its valve and carries the gravity
torque with the other line alone (:meth:`DriveController.set_lost_lines`).  ``hold``: both
valves closed; the trapped air keeps the torque and stiffness of that moment, which is safe
exactly because these faults do not let air out of the chambers.  ``degrade`` and ``hold``
faults latch until :meth:`FaultMonitor.reset`; a leak warning clears itself after
``leak_clear_s`` without a new drift.
"""

from __future__ import annotations

import collections
from collections.abc import Iterable
import dataclasses
import math
from typing import TYPE_CHECKING

from exo_pneumatic.control.command_path import CommandPath
from exo_pneumatic.control.command_path import flow_shape
from exo_pneumatic.control.command_path import InForce
from exo_pneumatic.control.command_path import PathSettings
from exo_pneumatic.model import valve_codes as valves

if TYPE_CHECKING:  # the annotations only (drive_control does not import this module)
    from exo_pneumatic.control.drive_control import DriveController
    from exo_pneumatic.control.drive_control import DriveOutput
    from exo_pneumatic.control.drive_control import DriveSettings
    from exo_pneumatic.model.geometry import DriveGeometry
    from exo_pneumatic.model.joints import JointSpec

LINES = ('a', 'b')
OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')
COMPENSATE, DEGRADE, HOLD = 'compensate', 'degrade', 'hold'

MAX_EVENTS = 256
"""Most events :attr:`FaultMonitor.events` keeps (the newest): a fault that recurs for hours,
reset after reset, must not grow a drive's memory; :attr:`FaultMonitor.event_count` counts all."""

_RESERVOIR = {valves.SUPPLY: 'supply', valves.VACUUM: 'vacuum', valves.ATMOSPHERE: 'atmosphere'}
_LEAK_KEYS = tuple('leak_' + line for line in LINES)
_NO_LINES: frozenset[int] = frozenset()
_MAY_BE_ZERO = ('command_latency_s', 'latency_margin_s', 'valve_margin_s', 'sensor_lag_s')
REPEAT_PRIOR = 0.25
"""How often a line's readings are taken to repeat until measured (a quantised transducer)."""
REPEAT_SMOOTHING = 0.02
"""Weight of a closed interval in a line's measured repeat rate (counted when a run ends)."""
FREEZE_CHANCE = 1e-9
"""A run of same readings this unlikely by chance is a frozen sensor."""
FREEZE_NOISE_DEVIATIONS = 5.0
"""The net change the gas law predicts over such a run is at least this many residual noise
deviations (see :meth:`FaultMonitor._freeze_min_pa`)."""
RATE_SAMPLES_MAX = 10
"""A closed segment's drift rate is taken over at most this many samples."""
WINDOW_S = 0.5
"""The last closed intervals of this last stretch are judged together too, s ..."""
WINDOW_INTERVALS = 8
"""... at most this many ..."""
WINDOW_MIN_INTERVALS = 4
"""... once there are this many of them ..."""
WINDOW_SIGNIFICANCE = 6.0
"""... when their summed residual exceeds this many noise deviations of the sum."""
UNMEASURED_DRIFT_FACTOR = 4.0
"""Until a line's residual noise is measured (the first closed intervals after a start), its
drift threshold is this many times what the prior gives (see :meth:`FaultMonitor._drift_pa`)."""
SEGMENT_DEVIATIONS = 5.0
"""A closed segment drifts when its net reading departs from the gas law by this many standard
deviations of what the transducers' and the encoder's noise give it at its two ends."""
NOISE_WEIGHT = 0.02
"""Weight of a closed interval in the encoder noise the monitor measures."""
TRIM_HIT_PA = 300.0
"""A closed segment a trim ended after this much drift towards p_atm counts for a leak, Pa."""
JUMP_FLOW_FACTOR = 3.0
"""An open line's one-sample residual may reach this many times its valve's expected flow."""
RESPONSE_WINDOW_MAX = 4.0
"""An open valve's window grows to this many ``response_time_s`` at most, until a working
valve must have moved its line beyond the noise threshold (:meth:`FaultMonitor._open_interval`)."""


@dataclasses.dataclass(frozen=True)
class FaultConfig:
    """
    Thresholds of the fault monitor; SI units (see the module table).

    :param drift_pa: a closed segment's residual that counts as a drift, Pa.
    :param vent_rate_pa_s: drift rate above which a drift is a vent, not a leak, Pa/s.
    :param leak_confirm: drifting segments needed to report a leak.
    :param leak_window_s: the segments must fall within this time, s.
    :param leak_clear_s: a leak warning clears after this long without a drift, s.
    :param keep_up_pa: a leaking line further than this from its target ...
    :param keep_up_s: ... for this long: the supply cannot keep up (ERROR), s.
    :param response_time_s: window over which an open valve must move its line, s.
    :param response_min_pa: least movement of an open valve over the window, Pa.
    :param supply_min_rate_pa_s: an open supply valve raises its line at least this fast below
        the slow band, Pa/s (choked flow into the paper's chamber: about 630 kPa/s).
    :param vacuum_min_rate_per_s: an open vacuum valve lowers its line at least this fraction
        of its pressure per second, 1/s (the paper's chamber: 1 / 0.48 s).
    :param slow_band_pa: no response is expected of vacuum (supply) this near the floor
        (ceiling), Pa.
    :param atmosphere_band_pa: a vent within this of p_atm is not expected to move, Pa.
    :param freeze_samples: identical readings in a row that can make a frozen sensor ...
    :param freeze_min_pa: ... when the gas law predicts at least this change over them, Pa.
    :param jump_pa: largest plausible residual of one sample, Pa.
    :param limit_margin_pa: tolerance of the [floor, ceiling] check of readings, Pa.
    :param max_gap_s: two samples further apart are not compared (a gap in the input), s.
    :param command_latency_s: a latency of the command path the user states (DDS, a driver, a
        lab network): the bounds the monitor judges with never go below it, and the controller
        assumes it until the path is measured, s (0: measured only, the default).
    :param max_command_latency_s: the longest a valve command may take to act (the valve
        watchdog of the plant or driver closes older ones): the bound while the command path
        is unmeasured, and how long a fault that a late command could explain waits, s.
    :param latency_margin_s: the measured latency bounds are widened by this, s.
    :param valve_margin_s: with the echo, a code counts as in force this long after it was
        applied (the valves' dead and switching time), s.
    :param sensor_lag_s: the pressure transducers' lag (the time constant of the sensor and
        its filter) that the monitor allows for: a closed line's reading may trail the gas law
        by this times the rate the gas law predicts (a joint that stops dead at its end stop
        must not read as a drift), s.
    """

    drift_pa: float = 1000.0
    vent_rate_pa_s: float = 100e3
    leak_confirm: int = 2
    leak_window_s: float = 3.0
    leak_clear_s: float = 5.0
    keep_up_pa: float = 5e3
    keep_up_s: float = 0.5
    response_time_s: float = 0.05
    response_min_pa: float = 100.0
    supply_min_rate_pa_s: float = 50e3
    vacuum_min_rate_per_s: float = 0.5
    slow_band_pa: float = 10e3
    atmosphere_band_pa: float = 3e3
    freeze_samples: int = 3
    freeze_min_pa: float = 300.0
    jump_pa: float = 15e3
    limit_margin_pa: float = 10e3
    max_gap_s: float = 0.1
    command_latency_s: float = 0.0
    max_command_latency_s: float = 0.1
    latency_margin_s: float = 0.003
    valve_margin_s: float = 0.006
    sensor_lag_s: float = 0.002

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            may_be_zero = field.name in _MAY_BE_ZERO
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value < 0 or (value == 0 and not may_be_zero)):
                raise ValueError('{} must be a finite number > 0{}, got {!r}'.format(
                    field.name, ' (or 0)' if may_be_zero else '', value))


@dataclasses.dataclass(frozen=True)
class Fault:
    """
    One suspected fault.

    :param kind: see the module table (``leak``, ``vent``, ...).
    :param line: ``'a'`` or ``'b'``.
    :param level: :data:`WARN` or :data:`ERROR`.
    :param action: :data:`COMPENSATE`, :data:`DEGRADE` or :data:`HOLD`.
    :param message: what was seen, for people.
    :param time_s: when it was detected (the sample's time), s.
    :param rate_pa_s: drift rate for leaks and vents, Pa/s (NaN otherwise).
    """

    kind: str
    line: str
    level: int
    action: str
    message: str
    time_s: float
    rate_pa_s: float = math.nan

    @property
    def key(self) -> str:
        """Return ``<kind>_<line>``, the fault's identity."""
        return '{}_{}'.format(self.kind, self.line)


def recent_dt(line: _Line) -> float:
    """Return the duration of a line's last interval, s (0 when none)."""
    return line.recent[-1][0] if line.recent else 0.0


class _Line:
    """What the monitor tracks of one line."""

    def __init__(self) -> None:
        self.seg_drift = 0.0
        self.seg_time = 0.0
        # A closed segment's drift is its reading net of the gas law from a reference sample:
        # a sum of each interval's residual would add up the second-order share of the
        # encoder's noise in every prediction, a false drift that grows with the segment.
        # The drift of its stretches before a gap in the samples, the reference (reading,
        # volume) of the current stretch, and the time of the segment's last sample.
        self.seg_base = 0.0
        self.seg_ref = (math.nan, math.nan)
        self.seg_last_s = math.nan
        # What a lagging transducer may add to the drift: sensor_lag_s times the gas law's
        # rate at the segment's reference and at its last interval, Pa (the reference's rate,
        # Pa/s: of its first interval, the nearest known).
        self.seg_ref_rate = 0.0
        self.lag_pa = 0.0
        # the encoder sensitivity n p |dV/dq| / V of the prediction at the reference, Pa/rad,
        # and the drift threshold of the segment's last interval, Pa (noise, not the lag)
        self.seg_ref_sensitivity = 0.0
        self.seg_threshold_pa = 0.0
        # the bases a stretch after a gap adds to (the earlier stretches' lag allowance, Pa,
        # and noise variance, Pa^2) and the segment's noise variance so far, Pa^2
        self.seg_lag_base = 0.0
        self.seg_variance_base = 0.0
        self.seg_variance = 0.0
        self.residual_mean = 0.0
        self.beyond = 0
        self.recent: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=RATE_SAMPLES_MAX)
        self.same = 0
        self.same_predicted = 0.0
        # how often two consecutive readings of this closed line are the same ADC count
        # (a quantised transducer repeats by chance; an exact one never does)
        self.repeat_rate = REPEAT_PRIOR
        self.repeats_measured = False
        self.open_same = True
        self.open_time = 0.0
        self.open_moved = 0.0
        self.frozen = 0
        self.leak_hits: list[float] = []
        # (time, duration, residual, |rate the gas law predicts|) of the closed intervals of
        # the last WINDOW_S
        self.window: collections.deque[tuple[float, float, float, float]] = collections.deque(
            maxlen=WINDOW_INTERVALS)
        self.window_total = 0.0  # the sum of the window's residuals, Pa
        self.off_target_s = 0.0


class FaultMonitor:
    """
    Detect the faults of one drive's lines; call :meth:`observe` with every valid sample.

    :attr:`faults` holds the active faults by key; :attr:`events` the newest
    :data:`MAX_EVENTS` faults detected, oldest first, and :attr:`event_count` how many were
    detected in all.

    :param spec: the joint (:class:`exo_pneumatic.model.joints.JointSpec`): its stroke centre.
    :param settings: the drive's :class:`exo_pneumatic.control.drive_control.DriveSettings`
        (geometry, pressure floor and ceiling).
    :param config: the thresholds (:class:`FaultConfig`).
    """

    def __init__(self, spec: JointSpec, settings: DriveSettings,
                 config: FaultConfig = FaultConfig()) -> None:
        self.spec = spec
        self.settings = settings
        self.config = config
        self.faults: dict[str, Fault] = {}
        self.events: collections.deque[Fault] = collections.deque(maxlen=MAX_EVENTS)
        self.event_count = 0
        self._lines = [_Line(), _Line()]
        self._stated_variance = [math.nan, math.nan]  # what each transducer last stated, Pa^2
        self._prev: tuple[float, tuple[float, float], tuple[float, float]] | None = None
        # the time of the last sample observed; unlike _prev it survives interrupt(), so a
        # command given during a hold is dated (-inf: no sample since the start or a reset)
        self._last_sample_s = -math.inf
        self.path = CommandPath(PathSettings(
            told_latency_s=config.command_latency_s,
            max_latency_s=config.max_command_latency_s, margin_s=config.latency_margin_s,
            valve_margin_s=config.valve_margin_s), settings.geometry.p_atm_pa,
            settings.p_ceil_pa)
        """The command path: what was in force at the valves, and its latency."""
        self._targets: tuple[float, ...] = (math.nan, math.nan)
        # DriveGeometry.volume_coefficients of the geometry and spec they were taken from
        self._volumes_of: tuple[DriveGeometry, JointSpec] | None = None
        self._volume_coefficients = (0.0, 0.0, 0.0, 0.0)
        # The encoder's noise variance, rad^2, as the weighted least-squares ratio of the
        # closed intervals' residual variance (net of the transducers' stated share) to their
        # sensitivity to the angle: the numerator and denominator, exponentially forgotten.
        self._encoder_moments = [0.0, 0.0]

    # -- inputs -------------------------------------------------------------------------------

    def commanded(self, code_a: int, code_b: int,
                  targets_pa: Iterable[float] = (math.nan, math.nan),
                  time_s: float | None = None) -> None:
        """
        Record the valve codes commanded after a sample.

        :param targets_pa: the pressures the drive regulates the lines to (NaN: open or none).
        :param time_s: the time of the sample they answer, s (default: the last sample
            observed; a command given during a hold is dated by it).
        """
        self._targets = tuple(targets_pa)
        self.path.sent(self._last_sample_s if time_s is None else time_s, code_a, code_b)

    def set_sensor(self, line: int, variance_pa2: float) -> None:
        """
        Take what a line's transducer states of itself (``FluidPressure.variance``), Pa^2.

        Until measured, the residual noise is taken as a difference of two such readings, and
        a transducer stating no variance as exact (it never repeats a reading by chance).

        :param line: 0 (a) or 1 (b).
        """
        if not math.isfinite(variance_pa2) or variance_pa2 < 0.0:
            return
        if self._stated_variance[line] == variance_pa2:
            return  # every sample states it again: nothing new
        self._stated_variance[line] = variance_pa2
        self.path.set_noise_prior(line, math.sqrt(2.0 * variance_pa2))
        state = self._lines[line]
        if not state.repeats_measured:
            state.repeat_rate = REPEAT_PRIOR if variance_pa2 > 0.0 else 0.0

    def interrupt(self) -> None:
        """Forget the last sample (the inputs were invalid or stale): no interval spans a gap."""
        self._prev = None

    def restart(self) -> None:
        """
        Take the source as new (a restarted plant or driver: its stamps start again).

        Every judgement in progress and the command path start over on the new time base;
        the faults stay (they latch until :meth:`reset`), and so do the sensors' stated
        figures.
        """
        priors = [(line.repeat_rate, line.repeats_measured) for line in self._lines]
        self._lines = [_Line(), _Line()]
        self._stated_variance = [math.nan, math.nan]
        for line, (rate, measured) in zip(self._lines, priors):
            if not measured:
                line.repeat_rate = rate
        self._prev = None
        self._last_sample_s = -math.inf
        self.path.reset()

    def reset(self) -> None:
        """Clear every fault (an operator's reset) and start over (the path's samples stay)."""
        self.faults = {}
        self._lines = [_Line(), _Line()]
        self._stated_variance = [math.nan, math.nan]  # the new lines take it again
        self._prev = None

    # -- results ------------------------------------------------------------------------------

    @property
    def level(self) -> int:
        """Return the highest level of the active faults (:data:`OK` when none)."""
        return max((f.level for f in self.faults.values()), default=OK)

    @property
    def lost_lines(self) -> frozenset[int]:
        """Return the indices (0 a, 1 b) of the lines lost to a ``degrade`` fault."""
        if not self.faults:
            return _NO_LINES
        return frozenset(LINES.index(f.line) for f in self.faults.values()
                         if f.action == DEGRADE)

    @property
    def hold_reason(self) -> str | None:
        """Return why the drive must hold (a ``hold`` fault, or both lines lost), or None."""
        if not self.faults:
            return None
        holds = [f for f in self.faults.values() if f.action == HOLD]
        if holds:
            return '; '.join(f.message for f in holds)
        if len(self.lost_lines) == 2:
            return 'both lines lost'
        return None

    def summary(self) -> str:
        """Return the active faults as one short text ('' when none)."""
        return '; '.join(f.message for f in sorted(self.faults.values(), key=lambda f: f.key))

    # -- the cycle ----------------------------------------------------------------------------

    def observe(self, time_s: float, position_rad: float, pa_pa: float,
                pb_pa: float) -> list[Fault]:
        """
        Check one valid sample against the previous one and the commanded valves.

        :param time_s: the sample's time, s.
        :param position_rad: joint angle, rad.
        :param pa_pa: measured pressure of line a, Pa absolute (finite).
        :param pb_pa: measured pressure of line b, Pa absolute (finite).
        :returns: the faults newly detected in this sample (a list).
        """
        s, c = self.settings, self.config
        g = s.geometry
        # The chamber volumes V_a, V_b at this angle, DriveGeometry.chamber_volumes_m3 (eq. 5,
        # 8 plus the dead volumes): slope q + base, with the coefficients of the geometry
        # kept until it changes (a call per cycle would cost more than the two products).
        volumes_of = self._volumes_of
        if volumes_of is None or volumes_of[0] is not g or volumes_of[1] is not self.spec:
            self._volumes_of = (g, self.spec)
            self._volume_coefficients = g.volume_coefficients(self.spec.stroke_centre_rad)
        slope_a, base_a, slope_b, base_b = self._volume_coefficients
        volumes = (slope_a * position_rad + base_a, slope_b * position_rad + base_b)
        slopes = (slope_a, slope_b)
        pressures = (pa_pa, pb_pa)
        new: list[Fault] = []
        lost = self.lost_lines
        low, high = s.p_floor_pa - c.limit_margin_pa, s.p_ceil_pa + c.limit_margin_pa
        for k in (0, 1):
            if not low <= pressures[k] <= high and k not in lost:
                new.extend(self._fault(
                    'out_of_limits', k, ERROR, HOLD,
                    'reads {:.0f} Pa, outside [{:.0f}, {:.0f}] Pa'.format(pressures[k], low, high),
                    time_s))
        prev = self._prev
        self._prev = (time_s, volumes, pressures)
        self._last_sample_s = time_s
        if prev is not None and 0.0 < time_s - prev[0] <= c.max_gap_s:
            dt = time_s - prev[0]
            n = g.polytropic_n
            prev_volumes, prev_pressures = prev[1], prev[2]
            path = self.path
            for k in (0, 1):
                if k in lost:
                    continue
                p_prev = prev_pressures[k]
                predicted = p_prev * (prev_volumes[k] / volumes[k]) ** n
                in_force = path.in_force(k, prev[0], time_s)
                new.extend(self._check_line(k, time_s, dt, p_prev, predicted, pressures[k],
                                            self._targets[k], in_force,
                                            (prev_volumes[k], volumes[k]), slopes[k]))
                path.observe(k, prev[0], time_s, pressures[k] - predicted, p_prev,
                             in_force.code)
        if self.faults:
            self._expire_leaks(time_s)
        for fault in new:
            self.faults[fault.key] = fault
            self.events.append(fault)
            self.event_count += 1
        return new

    # -- internals ----------------------------------------------------------------------------

    def _fault(self, kind: str, k: int, level: int, action: str, message: str, time_s: float,
               rate: float = math.nan) -> list[Fault]:
        key = '{}_{}'.format(kind, LINES[k])
        if key in self.faults and self.faults[key].level >= level:
            return []
        return [Fault(kind, LINES[k], level, action, 'line {}: {}'.format(LINES[k], message),
                      time_s, rate)]

    def _jump_limit_pa(self, k: int, time_s: float, dt: float, p_prev: float,
                       code: int | None) -> float:
        """
        Return the largest residual one sample may show: more is a jump of the sensor.

        A closed chamber follows the gas law (``jump_pa`` covers noise and a pushed joint); an
        open line may also move by what its valve gives: :data:`JUMP_FLOW_FACTOR` times the
        fastest flow of any code that may be in force over the interval (the learned flow
        coefficient, the prior until learned), ``4 x jump_pa`` at most.
        """
        c = self.config
        if code == valves.CLOSED:
            return c.jump_pa
        path = self.path
        codes = {code} if code is not None else path.possible_codes(k, time_s - dt, time_s)
        fastest = max((abs(path.rate_pa_s(k, one, p_prev)) for one in codes), default=0.0)
        return min(4.0 * c.jump_pa, c.jump_pa + JUMP_FLOW_FACTOR * fastest * dt)

    def _check_line(self, k: int, time_s: float, dt: float, p_prev: float, predicted: float,
                    p: float, target: float, in_force: InForce,
                    volumes_m3: tuple[float, float], slope_m3_rad: float) -> list[Fault]:
        """
        Judge one line's interval by the code in force over it (none: it may have changed).

        :param volumes_m3: the line's chamber volume at the interval's start and end, m^3.
        :param slope_m3_rad: ``dV/dq`` of the line's chamber, m^3/rad.
        """
        line = self._lines[k]
        residual = p - predicted
        code = in_force.code
        closed = code == valves.CLOSED
        if abs(residual) > self._jump_limit_pa(k, time_s, dt, p_prev, code):
            return self._fault('jump', k, ERROR, HOLD,
                               'reading jumped by {:.0f} Pa in one sample'.format(residual),
                               time_s)
        new: list[Fault] = []
        # Only a closed chamber follows the gas law: an open line (at its reservoir, or at
        # p_atm) may read the same ADC count while the joint moves.  The prediction is the
        # net one over the run of same readings: encoder noise alone adds up in the sum of
        # each sample's change, not in the net.
        if closed and p != p_prev:
            # A run of same readings has ended: it counts for the repeat rate only now, so
            # that a frozen sensor cannot raise the number of readings its own run needs.
            keep = 1.0 - REPEAT_SMOOTHING
            line.repeat_rate = (1.0 - (1.0 - line.repeat_rate) * keep ** line.same) * keep
            line.repeats_measured = True
        if p == p_prev and (closed or code is None):
            line.same += 1
            if closed:
                line.same_predicted += predicted - p_prev
            if (line.same >= self._freeze_samples(line)
                    and abs(line.same_predicted) >= self._freeze_min_pa(k)):
                new.extend(self._fault(
                    'frozen', k, ERROR, HOLD,
                    'sensor frozen at {:.0f} Pa while the gas law predicts {:.0f} Pa of '
                    'change'.format(p, abs(line.same_predicted)), time_s))
        else:
            line.same = 0
            line.same_predicted = 0.0
        if closed:
            line.open_time = line.open_moved = 0.0
            predicted_rate = abs(predicted - p_prev) / dt
            n = self.settings.geometry.polytropic_n
            sensitivity = n * abs(slope_m3_rad)  # times p / V: Pa/rad
            sensitivity_prev = sensitivity * p_prev / volumes_m3[0]
            sensitivity_now = sensitivity * p / volumes_m3[1]
            sensor_variance = self._sensor_variance(k)
            encoder_variance = self._encoder_variance()
            new_segment = line.seg_time == 0.0
            if new_segment or abs(time_s - dt - line.seg_last_s) > 1e-9:
                # A new segment (all bases 0), or one resumed after a gap: the earlier
                # stretches' drift, lag allowance and noise stay.
                line.seg_base = 0.0 if new_segment else line.seg_drift
                line.seg_lag_base = 0.0 if new_segment else line.lag_pa
                line.seg_variance_base = 0.0 if new_segment else line.seg_variance
                line.seg_ref = (p_prev, volumes_m3[0])
                line.seg_ref_rate = predicted_rate
                line.seg_ref_sensitivity = sensitivity_prev
            p_ref, volume_ref = line.seg_ref
            ratio = (volume_ref / volumes_m3[1]) ** n
            line.seg_drift = line.seg_base + p - p_ref * ratio
            line.lag_pa = line.seg_lag_base + self.config.sensor_lag_s * (
                line.seg_ref_rate + predicted_rate)
            line.seg_variance = line.seg_variance_base + self._net_variance(
                sensor_variance, encoder_variance, ratio, line.seg_ref_sensitivity,
                sensitivity_now)
            line.seg_threshold_pa = max(self._drift_pa(k),
                                        SEGMENT_DEVIATIONS * math.sqrt(line.seg_variance))
            line.seg_last_s = time_s
            line.seg_time += dt
            line.recent.append((dt, residual))
            if abs(line.seg_drift) - line.lag_pa < line.seg_threshold_pa:
                line.beyond = 0
            else:
                new.extend(self._closed_drift(k, line, time_s, p_prev, p, in_force))
            if not new:
                new.extend(self._closed_window(k, line, time_s, dt, residual, p_prev,
                                               in_force, predicted_rate))
            # Noise only: an interval of one period, no late effect possible, no fault on
            # the line, within what noise gives one interval (the measured residual noise,
            # or the model, whichever is more).
            if (not new and dt <= 1.5 * self.settings.control_period_s
                    and (in_force.known or time_s - in_force.since_s
                         >= self.config.max_command_latency_s)
                    and not (self.faults and self._line_faulted(k))
                    and abs(residual - line.residual_mean) < SEGMENT_DEVIATIONS * max(
                        self.path.noise_pa(k), math.sqrt(self._net_variance(
                            sensor_variance, encoder_variance, 1.0, sensitivity_prev,
                            sensitivity_now)))):
                self._learn_encoder(k, line, residual, sensitivity_prev, sensitivity_now)
        else:
            if line.seg_time > 0.0:
                new.extend(self._trimmed_segment(k, line, time_s, p_prev, in_force))
            self._end_segment(line)
            if code is not None:
                new.extend(self._open_interval(k, line, time_s, dt, p_prev, p, residual, code,
                                               in_force))
            else:
                line.open_time = line.open_moved = 0.0
        if self.faults:
            new.extend(self._check_keep_up(k, line, time_s, dt, p, target))
        else:
            line.off_target_s = 0.0
        return new

    def _freeze_samples(self, line: _Line) -> int:
        """
        Return how many same readings make a frozen sensor on ``line``.

        ``freeze_samples``, or more for a quantised transducer that repeats its reading by
        chance: so many that a chance run has a probability below :data:`FREEZE_CHANCE`.
        """
        rate = min(max(line.repeat_rate, 1e-12), 0.5)
        return max(self.config.freeze_samples,
                   math.ceil(math.log(FREEZE_CHANCE) / math.log(rate)))

    def _freeze_min_pa(self, k: int) -> float:
        """
        Return the net gas-law change over a run of same readings that makes it a frozen sensor.

        ``freeze_min_pa``, or :data:`FREEZE_NOISE_DEVIATIONS` residual noise deviations of
        line ``k`` if more: the prediction is made of the measured angle, so encoder noise
        alone moves it, on a still joint, by up to about one deviation of the residual.
        """
        return max(self.config.freeze_min_pa,
                   FREEZE_NOISE_DEVIATIONS * self.path.noise_pa(k))

    @staticmethod
    def _end_segment(line: _Line) -> None:
        line.seg_drift = line.seg_time = 0.0
        line.beyond = 0
        line.recent.clear()

    def _rate_samples(self, k: int, dt: float) -> int:
        """Return over how many samples a closed segment's rate is taken (noise averaged)."""
        noise = self.path.noise_pa(k)
        wanted = math.sqrt(2.0) * noise / (0.2 * self.config.vent_rate_pa_s * max(dt, 1e-6))
        return min(RATE_SAMPLES_MAX, max(2, math.ceil(wanted)))

    def _drift_pa(self, k: int) -> float:
        """
        Return the drift threshold of line ``k``: ``drift_pa``, or 5 noise std if more.

        :data:`UNMEASURED_DRIFT_FACTOR` times that until the line's residual noise is
        measured: the prior, a transducer's stated variance, leaves out the encoder's share.
        """
        threshold = max(self.config.drift_pa, 5.0 * self.path.noise_pa(k))
        if self.path.noise_measured(k):
            return threshold
        return UNMEASURED_DRIFT_FACTOR * threshold

    @staticmethod
    def _net_variance(sensor_variance: float, encoder_variance: float, ratio: float,
                      sensitivity_ref: float, sensitivity_now: float) -> float:
        """
        Return the noise variance of a reading net of the gas law from a reference, Pa^2.

        ``p - p_ref ratio`` with ``ratio = (V_ref / V)^n``: each reading's stated variance
        (the reference's scaled by the ratio) and the encoder's variance times the squared
        sensitivities ``n p |dV/dq| / V`` of the prediction to the two angles (one interval:
        the ratio about 1).
        """
        return (sensor_variance * (1.0 + ratio * ratio) + encoder_variance * (
            sensitivity_now * sensitivity_now + (sensitivity_ref * ratio) ** 2))

    def _line_faulted(self, k: int) -> bool:
        """Return whether a fault of line ``k`` is active."""
        return any(fault.line == LINES[k] for fault in self.faults.values())

    def _sensor_variance(self, k: int) -> float:
        """Return the variance line ``k``'s transducer states of a reading, Pa^2 (0: none)."""
        variance = self._stated_variance[k]
        return variance if variance >= 0.0 else 0.0  # NaN: none stated

    def _encoder_variance(self) -> float:
        """Return the encoder's noise variance measured so far, rad^2 (0 until measured)."""
        numerator, denominator = self._encoder_moments
        return max(numerator, 0.0) / denominator if denominator > 0.0 else 0.0

    def _learn_encoder(self, k: int, line: _Line, residual: float, sensitivity_prev: float,
                       sensitivity_now: float) -> None:
        """
        Learn the encoder's noise from one closed one-period interval of line ``k``.

        The residual's variance is the two readings' stated variance plus the encoder's
        times the squared sensitivities of the prediction to the two angles; its spread about
        the line's mean residual (a leak's steady drift moves the mean, not the noise).
        """
        deviation = residual - line.residual_mean
        line.residual_mean += NOISE_WEIGHT * deviation
        moments = self._encoder_moments
        keep = 1.0 - NOISE_WEIGHT
        moments[0] = keep * moments[0] + NOISE_WEIGHT * (
            deviation * deviation - 2.0 * self._sensor_variance(k))
        moments[1] = keep * moments[1] + NOISE_WEIGHT * (
            sensitivity_prev * sensitivity_prev + sensitivity_now * sensitivity_now)

    def _late_effect(self, time_s: float, direction: float, pressure_pa: float,
                     in_force: InForce) -> bool:
        """
        Return True if a command path slower than measured could explain what a line does.

        Without the echo, a line whose code in force was sent less than
        ``max_command_latency_s`` ago may still be under the code before it: a closed line
        still moving the way that code moves it (``direction`` > 0: up, < 0: down), or an
        opened valve not acting yet (``direction`` 0).  Such a fault waits.
        """
        if in_force.known or time_s - in_force.since_s >= self.config.max_command_latency_s:
            return False
        if direction == 0.0:
            return in_force.code != valves.CLOSED
        flow = flow_shape(in_force.before, pressure_pa, self.settings.geometry.p_atm_pa,
                          self.settings.p_ceil_pa)
        return flow != 0.0 and (flow > 0.0) == (direction > 0.0)

    def _closed_drift(self, k: int, line: _Line, time_s: float, p_prev: float,
                      p: float, in_force: InForce) -> list[Fault]:
        """Judge a closed segment (its net drift in ``line``) beyond its threshold."""
        p_atm = self.settings.geometry.p_atm_pa
        line.beyond += 1
        # A drift must persist (two samples) or be large: sensor noise does neither.  An
        # unchanged reading is never a drift: a frozen sensor is caught above.
        if p == p_prev or (line.beyond < 2 and abs(line.seg_drift) - line.lag_pa
                           < 1.5 * line.seg_threshold_pa):
            return []
        if self._late_effect(time_s, line.seg_drift, p, in_force):
            self._end_segment(line)  # the valve that was open may still be closing
            return []
        # The rate of the last samples (a segment may have been tight for minutes): two, or
        # as many as keep the noise's share of it below a fifth of a vent's rate.
        recent = list(line.recent)[-self._rate_samples(k, recent_dt(line)):]
        rate = sum(r for _, r in recent) / sum(t for t, _ in recent)
        towards_atm = (line.seg_drift > 0.0) == (p_prev < p_atm)
        self._end_segment(line)
        return self._drift_fault(k, line, time_s, towards_atm, rate)

    def _drift_fault(self, k: int, line: _Line, time_s: float, towards_atm: bool,
                     rate: float) -> list[Fault]:
        """
        Name a closed line's significant drift at ``rate`` Pa/s.

        Away from p_atm: a valve stuck open to supply or vacuum; towards it fast: a vent;
        slower: a leak, once confirmed.
        """
        c = self.config
        if not towards_atm:
            return self._fault(
                'stuck_open', k, ERROR, DEGRADE,
                'moves away from p_atm at {:.0f} Pa/s while closed (valve stuck open to '
                '{})'.format(abs(rate), 'supply' if rate > 0.0 else 'vacuum'), time_s, rate)
        if abs(rate) >= c.vent_rate_pa_s:
            return self._fault(
                'vent', k, ERROR, DEGRADE,
                'vents at {:.0f} Pa/s while closed (valve stuck open to atmosphere, or a gross '
                'leak)'.format(abs(rate)), time_s, rate)
        return self._leak_hit(k, line, time_s, rate)

    def _leak_hit(self, k: int, line: _Line, time_s: float, rate: float) -> list[Fault]:
        """Count a drift towards p_atm; ``leak_confirm`` of them in ``leak_window_s``: a leak."""
        c = self.config
        line.leak_hits = [t for t in line.leak_hits if time_s - t <= c.leak_window_s]
        line.leak_hits.append(time_s)
        if len(line.leak_hits) < c.leak_confirm:
            return []
        return self._fault(
            'leak', k, WARN, COMPENSATE,
            'leaks: drifts towards p_atm at {:.0f} Pa/s while closed; re-trimming'.format(
                abs(rate)), time_s, rate)

    def _closed_window(self, k: int, line: _Line, time_s: float, dt: float, residual: float,
                       p_prev: float, in_force: InForce, predicted_rate: float) -> list[Fault]:
        """
        Judge the last closed intervals of a line together, across the trims between.

        A line the drive trims every few cycles (a gross leak it keeps up with, on a path
        whose changes leave few intervals judged) shows its drift in no one segment; summed
        over the window's closed intervals it stands out of the noise (by
        :data:`WINDOW_SIGNIFICANCE` deviations of the sum) as clearly as a long segment's.
        """
        window = line.window
        if residual == 0.0 or line.same:
            return []  # an unchanged reading is never a drift (a frozen sensor is caught above)
        if len(window) == WINDOW_INTERVALS:
            line.window_total -= window[0][2]  # the append drops it
        window.append((time_s, dt, residual, predicted_rate))
        line.window_total += residual
        while window[0][0] <= time_s - WINDOW_S:
            line.window_total -= window.popleft()[2]
        if len(window) < WINDOW_MIN_INTERVALS:
            return []
        total = line.window_total
        noise = self.path.noise_pa(k)
        # A lagging reading adds its lag error at the window's first sample less at its last.
        lag_pa = self.config.sensor_lag_s * (window[0][3] + predicted_rate)
        if abs(total) - lag_pa < max(line.seg_threshold_pa,
                                     WINDOW_SIGNIFICANCE * noise * math.sqrt(len(window))):
            return []
        # The rate of the latest of them (the window may hold the tight intervals before).
        latest = list(window)[-self._rate_samples(k, dt):]
        rate = sum(r for _, _, r, _ in latest) / sum(d for _, d, _, _ in latest)
        window.clear()
        line.window_total = 0.0
        if self._late_effect(time_s, total, p_prev, in_force):
            return []
        towards_atm = (total > 0.0) == (p_prev < self.settings.geometry.p_atm_pa)
        return self._drift_fault(k, line, time_s, towards_atm, rate)

    def _trimmed_segment(self, k: int, line: _Line, time_s: float, p_prev: float,
                         in_force: InForce) -> list[Fault]:
        """
        Judge a closed segment that a trim (or a change of command) ended.

        The drive re-trims a line once it is off its target by its tolerance, which may be
        less than ``drift_pa`` (the torque line is held closer where its valve is gentle), or
        just past it (no second sample beyond): a segment that drifted towards p_atm by
        :data:`TRIM_HIT_PA` or more (and more than 5 noise deviations), slower than a vent,
        is a leak's hit as a longer drift is.
        """
        drift = line.seg_drift
        if abs(drift) - line.lag_pa < max(TRIM_HIT_PA, 5.0 * self.path.noise_pa(k)):
            return []
        towards_atm = (drift > 0.0) == (p_prev < self.settings.geometry.p_atm_pa)
        rate = drift / line.seg_time
        if not towards_atm or abs(rate) >= self.config.vent_rate_pa_s or self._late_effect(
                time_s, drift, p_prev, in_force):
            return []
        return self._leak_hit(k, line, time_s, rate)

    def _open_interval(self, k: int, line: _Line, time_s: float, dt: float, p_prev: float,
                       p: float, residual: float, code: int, in_force: InForce) -> list[Fault]:
        c, s = self.config, self.settings
        p_atm = s.geometry.p_atm_pa
        # Near the floor (ceiling) vacuum (supply) is slow by nature: no expectation there.
        if code == valves.SUPPLY and p_prev < s.p_ceil_pa - c.slow_band_pa:
            direction = 1.0
        elif code == valves.VACUUM and p_prev > s.p_floor_pa + c.slow_band_pa:
            direction = -1.0
        elif code == valves.ATMOSPHERE and abs(p_prev - p_atm) > c.atmosphere_band_pa:
            direction = 1.0 if p_prev < p_atm else -1.0
        else:
            line.open_time = line.open_moved = 0.0
            return []
        if line.open_time == 0.0:
            line.open_same = True
        line.open_same = line.open_same and p == p_prev
        line.open_time += dt
        line.open_moved += direction * residual
        if line.open_time < c.response_time_s - 1e-9:
            return []
        moved, window, same = line.open_moved, line.open_time, line.open_same
        # What a working valve gives at least: supply fills at a rate, vacuum empties
        # exponentially (a rate proportional to the pressure), the vent only has to move.
        response_min = max(c.response_min_pa, 4.0 * self.path.noise_pa(k))
        working = 0.0
        if code == valves.SUPPLY:
            working = c.supply_min_rate_pa_s * window
        elif code == valves.VACUUM:
            working = c.vacuum_min_rate_per_s * p_prev * window
        if (code != valves.ATMOSPHERE and working < response_min
                and window < RESPONSE_WINDOW_MAX * c.response_time_s - 1e-9):
            # A working valve may not yet have moved the line beyond the noise (a slow vacuum
            # at a low pressure, a large chamber, noisy readings): the window grows until
            # it must have.
            return []
        line.open_time = line.open_moved = 0.0
        required = max(response_min, working)
        if moved >= required or self._late_effect(time_s, 0.0, p, in_force):
            return []
        reservoir = _RESERVOIR[code]
        if moved >= response_min:
            return self._fault(
                '{}_lost'.format(reservoir), k, ERROR, DEGRADE,
                'moved only {:.0f} Pa in {:.2f} s with the {} valve open, a working {} moves '
                'it {:.0f} Pa or more ({} lost or weak)'.format(
                    moved, window, reservoir, reservoir, required, reservoir), time_s)
        if same:
            return self._fault(
                'frozen', k, ERROR, HOLD,
                'sensor frozen at {:.0f} Pa for {:.2f} s with the {} valve open'.format(
                    p, window, reservoir), time_s)
        if moved <= -response_min and code in (valves.SUPPLY, valves.VACUUM):
            return self._fault(
                '{}_lost'.format(reservoir), k, ERROR, DEGRADE,
                'moved {:.0f} Pa the wrong way in {:.2f} s with the {} valve open ({} '
                'lost)'.format(-moved, window, reservoir, reservoir), time_s)
        return self._fault(
            'no_response', k, ERROR, DEGRADE,
            'moved {:.0f} Pa in {:.2f} s with the {} valve open (valve stuck closed, or {} '
            'lost)'.format(moved, window, reservoir, reservoir), time_s)

    def _check_keep_up(self, k: int, line: _Line, time_s: float, dt: float, p: float,
                       target: float) -> list[Fault]:
        c = self.config
        leak = self.faults.get(_LEAK_KEYS[k])
        if leak is None or math.isnan(target) or abs(p - target) <= c.keep_up_pa:
            line.off_target_s = 0.0
            return []
        line.off_target_s += dt
        if line.off_target_s < c.keep_up_s or leak.level >= ERROR:
            return []
        return self._fault('leak', k, ERROR, COMPENSATE,
                           'leaks faster than the drive can re-trim: {:.0f} Pa off target '
                           'for {:.1f} s'.format(p - target, line.off_target_s), time_s,
                           leak.rate_pa_s)

    def _expire_leaks(self, time_s: float) -> None:
        c = self.config
        for key, line in zip(_LEAK_KEYS, self._lines):
            fault = self.faults.get(key)
            if fault is None or fault.level >= ERROR:
                continue
            last = line.leak_hits[-1] if line.leak_hits else fault.time_s
            if time_s - last > c.leak_clear_s:
                del self.faults[key]


def supervised_step(controller: DriveController, monitor: FaultMonitor, time_s: float,
                    position_rad: float, velocity_rad_s: float, pa_pa: float,
                    pb_pa: float, observe: bool = True) -> tuple[DriveOutput | None, str | None]:
    """
    One control cycle of a drive under its fault monitor (the policy of the module table).

    The monitor checks the sample; a ``hold`` fault (or both lines lost) puts the drive in its
    safe state, a lost line degrades it, otherwise the controller runs as usual.  The valve
    codes returned are recorded in the monitor as the command of this cycle.

    :param controller: the :class:`exo_pneumatic.control.drive_control.DriveController`.
    :param monitor: its :class:`FaultMonitor`.
    :param observe: False when the pressures are not of this sample (one was lost): the
        controller still runs on the freshest values, the monitor judges no interval.
    :returns: ``(output, hold_reason)``: the controller's :class:`DriveOutput` (None when
        holding) and the reason of a fault hold (None when running).
    """
    if observe:
        monitor.observe(time_s, position_rad, pa_pa, pb_pa)
    reason = monitor.hold_reason
    if reason is not None:
        controller.hold()
        monitor.commanded(valves.CLOSED, valves.CLOSED, time_s=time_s)
        return None, reason
    controller.set_lost_lines(monitor.lost_lines)
    out = controller.step(time_s, position_rad, velocity_rad_s, pa_pa, pb_pa)
    monitor.commanded(out.valve_a, out.valve_b, (out.target_pa_pa, out.target_pb_pa),
                      time_s=time_s)
    return out, None
