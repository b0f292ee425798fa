"""
What a drive may act on: its inputs checked, paired and timed (no ROS).

A drive node hands every sample it receives to a :class:`DriveInputs` and acts on the verdict.
The decisions a drive takes before its controller runs live here, typed and testable without
DDS; the node only feeds them (``ros/drive_node.py``):

* **Validity.**  A pressure outside [0, ``SENSOR_MAX_PA``] or not finite, a joint state whose
  position or velocity is not finite: the drive holds, naming the input.
* **Staleness.**  ``/joint_states`` or a pressure older than ``stale_timeout_s`` on the drive's
  clock, and on the monotonic wall clock too where a source's death also stops the drive's
  clock (``wall_watchdog``): the drive holds until fresh inputs arrive (never latched).
* **Pairing by stamp.**  Each cycle runs on the newest pressures, but the fault monitor judges
  an interval only when both pressures carry the joint state's stamp (within half a period):
  a pressure sample lost on a lossy link, or still under way, leaves the monitor out for that
  cycle instead of making it compare a stale reading with a fresh one (:attr:`Sample.paired`).
* **One source.**  Stamps that go back once are a restarted plant or driver (a fresh start);
  twice within ``INTERLEAVE_WINDOW_S``, or stamped and unstamped samples mixed, are two
  sources: the drive holds until the stamps have run in order that long.
* **The valve link.**  Nobody takes the valve commands: hold.  Once the plant or driver has
  subscribed, the drive waits ``valve_link_settle_s``; until a commanded change has shown in
  the pressures (:data:`LINK_CONFIRM_PA`), a fault that looks like commands not being applied
  does not latch: the monitor is reset and the drive retries after :data:`LINK_RETRY_S`, and
  only the :data:`LINK_ATTEMPTS`-th start in a row without any response latches it.
* **Cycle rate.**  At most one cycle per ``1 / control_rate_hz`` of stamps.
* **Link loss.**  The share of the source's samples that never arrived (gaps in the stamps,
  in units of the source's own period) or arrived without their pressures
  (:attr:`DriveInputs.sample_loss_share`, on ``/diagnostics``; the torque servo waits for the
  end of a switch ramp on a lossy link); when more than :data:`MAX_SAMPLE_LOSS` of the samples
  never arrive (:attr:`DriveInputs.missed_share`, the gaps alone) the drive holds until the
  share is below :data:`RESUME_SAMPLE_LOSS`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import NamedTuple

from exo_pneumatic.model.checks import finite_fields

SENSOR_MAX_PA = 2e6
"""Highest pressure a line sensor may plausibly report, Pa absolute."""

PRESSURE_NAMES = ('pressure_a', 'pressure_b')
"""How the two line pressures are named in hold reasons, line a then line b."""

INTERLEAVE_WINDOW_S = 1.0
"""Two breaks of the ``/joint_states`` stamps within this wall time: two sources, not a
restart; the drive holds until the stamps have run in order this long, s."""

STAMP_BACK_TOLERANCE_S = 1e-6
"""A stamp earlier than the last by more than this breaks the stream, s."""

PAIRING_TOLERANCE = 0.5
"""A pressure belongs to a joint state sample when their stamps differ by at most this many
control periods (an unstamped pressure belongs to every sample)."""

NO_EFFECT_FAULTS = frozenset(('frozen', 'no_response', 'supply_lost', 'vacuum_lost'))
"""Fault kinds that a plant not yet applying the valve commands looks like."""

LINK_ATTEMPTS = 5
"""Starts without any response to the valve commands before such a fault latches."""

LINK_RETRY_S = 0.3
"""Hold this long (drive clock) between two such starts, s."""

LINK_CONFIRM_PA = 2e3
"""A line moving this far while the drive runs confirms that its commands are applied, Pa."""

RETRY_REASON = 'no response to the valve commands yet (retrying)'
"""The hold reason while a drive waits to retry a valve link that has not shown yet."""

LOSS_WINDOW_SAMPLES = 200
"""The share of samples lost on the link is a running mean over about this many samples."""

MAX_SAMPLE_LOSS = 0.25
"""More of the samples missed than this (:attr:`DriveInputs.missed_share`): the drive holds,
the link cannot carry its control ..."""

RESUME_SAMPLE_LOSS = 0.15
"""... until the share is below this again."""

PERIOD_WINDOW = 50
"""The source's sample period is the shortest gap between its last this many samples."""


@dataclasses.dataclass(frozen=True)
class InputSettings:
    """
    The timing of a drive's inputs; SI units.

    :param control_rate_hz: at most one cycle per ``1 / control_rate_hz`` of stamps, Hz.
    :param stale_timeout_s: an input older than this puts the drive in its safe state, s.
    :param valve_link_settle_s: after the plant or driver subscribed to the valve commands,
        wait this long before acting, s (drive clock).
    :param wall_watchdog: judge staleness on the monotonic wall clock too.
    """

    control_rate_hz: float = 200.0
    stale_timeout_s: float = 0.025
    valve_link_settle_s: float = 0.1
    wall_watchdog: bool = True

    def __post_init__(self) -> None:
        finite_fields(self, ('control_rate_hz', 'stale_timeout_s'), minimum=0.0, open_min=True)
        finite_fields(self, ('valve_link_settle_s',), minimum=0.0)


class Sample(NamedTuple):
    """
    One sample a drive may run its cycle on.

    :param stamp_s: the joint state's stamp (its arrival on the drive's clock if unstamped), s.
    :param position_rad: the joint's angle, rad.
    :param velocity_rad_s: its velocity, rad/s.
    :param pa_pa: the newest valid pressure of line a, Pa.
    :param pb_pa: the newest valid pressure of line b, Pa.
    :param paired: both pressures carry this sample's stamp (the monitor may judge it).
    """

    stamp_s: float
    position_rad: float
    velocity_rad_s: float
    pa_pa: float
    pb_pa: float
    paired: bool


class Verdict(NamedTuple):
    """
    What a drive does with a joint state sample (:meth:`DriveInputs.joint_state`).

    :param sample: the sample to run a cycle on, or None.
    :param hold: the reason to hold (valves closed), or None; both None: skip the sample
        (rate-limited, or not this drive's business).
    :param restart: the source restarted: resynchronise before anything else (the reason).
    """

    sample: Sample | None
    hold: str | None
    restart: str | None = None


class _Pressure:
    """The newest sample of one line's pressure."""

    def __init__(self) -> None:
        self.value_pa: float | None = None  # None: none yet, or the newest was invalid
        self.problem: str | None = None
        self.stamp_s = math.nan
        self.received_s: float | None = None
        self.received_wall_s = -math.inf


class DriveInputs:
    """
    The input checks of one drive (see the module docstring).

    The owner calls :meth:`pressure` for every pressure sample, :meth:`joint_state` for every
    joint state sample (and acts on the :class:`Verdict`), :meth:`stale` from its watchdog,
    :meth:`valve_subscribers` when the valve publisher's match changes, and, after each
    cycle, :meth:`after_cycle`.  Times: ``now_s`` on the drive's clock (monotonic, or
    simulated time), ``wall_s`` monotonic.

    Events worth a log line (a conflict seen or over) are appended to :attr:`notes` as
    ``(level, text)``, ``level`` ``'info'`` or ``'warning'``; the owner logs and clears them.

    :param settings: the :class:`InputSettings`.
    :param valves_topic: the valve command topic, for the hold reason when nobody takes it.
    """

    def __init__(self, settings: InputSettings = InputSettings(),
                 valves_topic: str = 'the valve commands') -> None:
        self.settings = settings
        self.valves_topic = valves_topic
        self.notes: list[tuple[str, str]] = []
        self.active = False
        """The drive is active (lifecycle); inactive means hold."""
        self.inactive_reason = 'inactive'
        self.stopped = False
        """``/exo/stop`` holds the drive."""
        self.graph_problem: str | None = None
        """A second publisher of one of this drive's own topics (the graph check)."""
        self.shared_problem: str | None = None
        """A second publisher of ``/joint_states`` or ``/exo/mode``."""
        self.uses_sim_time = False
        """The drive's clock is simulated time: 0 means no ``/clock`` yet."""
        self._pressures = [_Pressure(), _Pressure()]
        self._last_js_s: float | None = None
        self._last_js_wall_s = -math.inf
        self._last_stamp_s: float | None = None
        self._stamped: bool | None = None
        self._break_wall_s = -math.inf
        self.conflict: str | None = None
        """Two sources of ``/joint_states`` seen in the stamps (held while it lasts)."""
        self._valve_subscribers = 0
        self._link_up_s: float | None = None
        self._link_confirmed = False
        self._link_failures = 0
        self._link_retry_at_s: float | None = None
        self._link_start_pa: tuple[float, float] | None = None
        self.restarts_seen = 0
        self.cycles = 0
        """Samples that ran a cycle."""
        self.paired_cycles = 0
        """... of which the monitor could judge (both pressures of the sample's stamp)."""
        self.sample_loss_share = 0.0
        """Running share of the source's samples lost or incomplete (see the module doc)."""
        self.missed_share = 0.0
        """Running share of the source's samples that never arrived (the gaps alone)."""
        self._gaps: collections.deque[float] = collections.deque(maxlen=PERIOD_WINDOW)
        self._too_lossy = False
        self._run_stamp_s: float | None = None

    # -- pressures ----------------------------------------------------------------------------

    def pressure(self, line: int, value_pa: float, stamp_s: float, now_s: float,
                 wall_s: float) -> str | None:
        """
        Take one line pressure sample.

        :param line: 0 for line a, 1 for line b.
        :param value_pa: the pressure, Pa absolute (validated here).
        :param stamp_s: its stamp, s (0 or NaN: unstamped).
        :returns: None if valid, else the rejection's cause (for the rejection log).
        """
        entry = self._pressures[line]
        entry.received_s = now_s
        entry.received_wall_s = wall_s
        entry.stamp_s = stamp_s
        name = PRESSURE_NAMES[line]
        if not 0.0 <= value_pa <= SENSOR_MAX_PA:  # False for NaN too
            entry.value_pa = None
            if not math.isfinite(value_pa):
                entry.problem = '{} not finite'.format(name)
                return '{}: non-finite pressure'.format(name)
            entry.problem = '{} out of range ({:.0f} Pa)'.format(name, value_pa)
            return '{}: pressure outside [0, {:.0f}] Pa'.format(name, SENSOR_MAX_PA)
        entry.value_pa = value_pa
        entry.problem = None
        return None

    def pressure_undecodable(self, line: int, now_s: float, wall_s: float) -> None:
        """Take a pressure message of ``line`` that could not be read (an invalid sample)."""
        entry = self._pressures[line]
        entry.value_pa = None
        entry.problem = '{} undecodable'.format(PRESSURE_NAMES[line])
        entry.received_s = now_s
        entry.received_wall_s = wall_s

    @property
    def pressures_pa(self) -> tuple[float | None, float | None]:
        """Return the newest valid pressure of lines a and b, Pa (None: none, or invalid)."""
        return self._pressures[0].value_pa, self._pressures[1].value_pa

    # -- joint states -------------------------------------------------------------------------

    def joint_state(self, stamp_s: float, position_rad: float, velocity_rad_s: float,
                    now_s: float, wall_s: float) -> Verdict:
        """
        Judge one joint state sample of this drive's joint.

        :param stamp_s: the sample's stamp, s (0: unstamped; timed by ``now_s``).
        :param position_rad: the joint's angle, rad (validated here).
        :param velocity_rad_s: its velocity, rad/s (validated here).
        """
        if not (math.isfinite(position_rad) and math.isfinite(velocity_rad_s)):
            return Verdict(None, 'joint_states not finite')
        self._last_js_s = now_s
        self._last_js_wall_s = wall_s
        # An unstamped source (stamp 0) is timed by its arrival on the drive's clock; the
        # stamps of one source never mix with arrival times.
        stamped = stamp_s > 0.0
        stamp = stamp_s if stamped else now_s
        restart = None
        last = self._last_stamp_s
        if last is not None:
            if stamped != self._stamped:
                restart = self._stream_break('stamped and unstamped samples', wall_s)
            elif stamp < last - STAMP_BACK_TOLERANCE_S:
                restart = self._stream_break('stamps went back {:.3f} s'.format(last - stamp),
                                             wall_s)
            elif stamp - last < 0.9 / self.settings.control_rate_hz:
                return Verdict(None, None)
        self._last_stamp_s = stamp
        self._stamped = stamped
        if restart is not None:
            self.restart()
        pa, pb = self._pressures
        tolerance = PAIRING_TOLERANCE / self.settings.control_rate_hz
        paired = not stamped or all(not p.stamp_s > 0.0 or abs(p.stamp_s - stamp) <= tolerance
                                    for p in (pa, pb))
        self._count_losses(stamp, paired, restart is not None)
        problem = self._input_problem(now_s, wall_s)
        if problem is not None:
            return Verdict(None, problem, restart)
        assert pa.value_pa is not None and pb.value_pa is not None
        self.cycles += 1
        self.paired_cycles += paired
        return Verdict(Sample(stamp, position_rad, velocity_rad_s, pa.value_pa, pb.value_pa,
                              paired), None, restart)

    def _count_losses(self, stamp_s: float, paired: bool, restarted: bool) -> None:
        """Update :attr:`sample_loss_share` with the samples missed before this one and it."""
        last = self._run_stamp_s
        self._run_stamp_s = stamp_s
        weight = 1.0 / LOSS_WINDOW_SAMPLES
        if last is not None and not restarted and stamp_s > last:
            gap = stamp_s - last
            self._gaps.append(gap)
            period = max(min(self._gaps), 0.9 / self.settings.control_rate_hz)
            # A gap longer than the stale timeout is an outage (the drive held), not loss.
            if gap <= self.settings.stale_timeout_s + period:
                missed = min(max(round(gap / period) - 1, 0), LOSS_WINDOW_SAMPLES)
                keep = (1.0 - weight) ** missed
                self.sample_loss_share = 1.0 - (1.0 - self.sample_loss_share) * keep
                self.missed_share = 1.0 - (1.0 - self.missed_share) * keep
        self.sample_loss_share += weight * ((0.0 if paired else 1.0) - self.sample_loss_share)
        self.missed_share -= weight * self.missed_share

    def _stream_break(self, what: str, wall_s: float) -> str | None:
        """Handle broken stamps: a restarted source, or (twice within a window) two sources."""
        restart = None
        if wall_s - self._break_wall_s < INTERLEAVE_WINDOW_S:
            if self.conflict is None:
                self.notes.append(('warning', 'joint_states from two sources ({}); holding '
                                   'until one is left'.format(what)))
            self.conflict = 'conflict: joint_states from two sources ({})'.format(what)
        else:
            restart = 'joint_states restarted ({})'.format(what)
        self._break_wall_s = wall_s
        return restart

    def conflict_over(self, wall_s: float) -> bool:
        """Return True (once) when a two-source conflict has ended: the stamps ran in order."""
        if self.conflict is not None and wall_s - self._break_wall_s >= INTERLEAVE_WINDOW_S:
            self.conflict = None
            self.notes.append(('info', 'joint_states from one source again'))
            return True
        return False

    def _input_problem(self, now_s: float, wall_s: float) -> str | None:
        """Return why the drive may not act on this sample (None: it may), in hold words."""
        if not self.active:
            return self.inactive_reason
        if self.stopped:
            return 'stopped'
        if self.conflict is not None and not self.conflict_over(wall_s):
            return self.conflict
        problem = self.graph_problem or self.shared_problem
        if problem is not None:
            return problem
        if now_s == 0.0 and self.uses_sim_time:
            return 'no /clock'  # use_sim_time, and simulated time has not started
        s = self.settings
        for line, entry in enumerate(self._pressures):
            name = PRESSURE_NAMES[line]
            if entry.received_s is None:
                return 'no {} yet'.format(name)
            if entry.value_pa is None:
                return entry.problem or '{} invalid'.format(name)
            if now_s - entry.received_s > s.stale_timeout_s or (
                    s.wall_watchdog and wall_s - entry.received_wall_s > s.stale_timeout_s):
                return '{} stale'.format(name)
        if self._valve_subscribers == 0:
            return 'nobody takes {} (plant or hardware driver not up)'.format(self.valves_topic)
        if self._link_up_s is None:
            self._link_up_s = now_s
        if now_s - self._link_up_s < s.valve_link_settle_s:
            return 'valve link settling'
        if self._link_retry_at_s is not None:
            if now_s < self._link_retry_at_s:
                return RETRY_REASON
            self._link_retry_at_s = None
        limit = RESUME_SAMPLE_LOSS if self._too_lossy else MAX_SAMPLE_LOSS
        self._too_lossy = self.missed_share > limit
        if self._too_lossy:
            # no figure in the reason: a hold's reason is its drive_state, published on change
            return 'the link loses more than {:.0f} % of the samples'.format(
                100.0 * MAX_SAMPLE_LOSS)
        return None

    def stale(self, now_s: float, wall_s: float) -> bool:
        """Return whether ``/joint_states`` is older than the stale timeout now."""
        if self._last_js_s is None:
            return False
        s = self.settings
        return now_s - self._last_js_s > s.stale_timeout_s or (
            s.wall_watchdog and wall_s - self._last_js_wall_s > s.stale_timeout_s)

    # -- the source and the valve link --------------------------------------------------------

    def restart(self) -> None:
        """
        Treat the plant or hardware driver as new: the valve link must show again.

        The owner resynchronises its controller and monitor (never a fault on the change).
        """
        self.restarts_seen += 1
        self._link_confirmed = False
        self._link_failures = 0
        self._link_start_pa = None

    def valve_subscribers(self, count: int) -> bool:
        """
        Take the valve publisher's new subscriber count.

        :returns: True when the last subscriber left (the owner restarts: :meth:`restart`).
        """
        lost = not count and self._valve_subscribers > 0
        if count and not self._valve_subscribers:
            self._link_up_s = None  # set at the next sample, on the drive's clock
        self._valve_subscribers = count
        if lost:
            self.restart()
        return lost

    def after_cycle(self, ran: bool, fault_kinds: list[str], pa_pa: float, pb_pa: float,
                    now_s: float) -> str | None:
        """
        Follow the valve link after a cycle; return a reason to hold instead, or None.

        Until a commanded change has shown in the pressures, a fault that looks like
        commands not applied (:data:`NO_EFFECT_FAULTS`, all the active faults) may be a
        plant or driver that does not take them yet: the owner resets its monitor and holds
        (``'no response ...'``) and the next start comes after :data:`LINK_RETRY_S`; the
        :data:`LINK_ATTEMPTS`-th such start confirms the link (the fault is real and stays).

        :param ran: the controller ran (no fault hold).
        :param fault_kinds: the kinds of the monitor's active faults.
        :returns: ``'retry'`` when the owner must reset its monitor and hold, ``'latched'``
            when the fault is now taken as real, or None.
        """
        if self._link_confirmed:
            return None
        if fault_kinds and all(kind in NO_EFFECT_FAULTS for kind in fault_kinds):
            self._link_failures += 1
            if self._link_failures >= LINK_ATTEMPTS:
                # As often as this, the commands must be arriving: the fault is real.
                self._link_confirmed = True
                return 'latched'
            self._link_retry_at_s = now_s + LINK_RETRY_S
            self._link_start_pa = None
            return 'retry'
        if ran:
            start = self._link_start_pa
            if start is None:
                self._link_start_pa = (pa_pa, pb_pa)
            elif max(abs(pa_pa - start[0]), abs(pb_pa - start[1])) > LINK_CONFIRM_PA:
                self._link_confirmed = True
                self._link_failures = 0
        return None

    @property
    def link_confirmed(self) -> bool:
        """Return True once a commanded change has shown in the pressures."""
        return self._link_confirmed
