"""
The per-joint drive logic, without ROS: targets, chamber references and valve commands.

Each control cycle the drive gets the joint angle and the two measured line pressures and
returns the valve command of both lines.  It works on a *reference*: for each line, open to
atmosphere or closed with a trapped pressure ``p0`` at the set position ``theta_s``.  At the
current deviation ``x = (theta - theta_s) r`` a closed line should read ``p0`` carried through
the gas law (eq. 6, 9); the drive keeps the valve closed while the measured pressure agrees
within ``tolerance_pa`` (the trapped air *is* the spring: that gives the stiffness), and opens
supply, vacuum or atmosphere only to bring a line back (a leak, a new reference).

Targets:

* ``patient_in_charge``: the reference of the least stiffness (profile A's principle) for the
  lower line, and a torque servo on the higher one: it regulates the pressure difference to
  :meth:`DriveController.transparent_torque_nm` (gravity compensation where the joint is, part
  of the joint's friction and inertia, a weak hold spring), so the patient does not feel the
  trapped air's spring.  When he moves the joint more than ``follow_threshold_rad`` from
  ``theta_s`` the set position follows him: the chambers are re-trapped where the joint is,
  so the lower line stays at the least stiffness over the whole range.
* ``robot_in_charge``: the same torque with high stiffness (profile C's principle) at a set
  position that moves towards the commanded position at a bounded speed (slowing near the
  ends of the range): the stiff air spring pulls the joint along.
* ``assist_as_needed``: the set position moves as in robot_in_charge, with a stiffness adapted
  every cycle from the tracking error (:mod:`exo_pneumatic.control.assist`) between the
  patient_in_charge target and this mode's target (the ceiling), starting from the former.

Bumpless transfer: the reference never jumps.  On a new target it moves towards the solver's
configuration at a bounded rate, both lines arriving together, so the reference torque changes
linearly and by at most ``max_torque_step_nm`` per cycle; a new request during a transition
simply retargets from wherever the reference is.  After a hold, a restart or a re-trap the
reference is first resynchronised to the measured pressures, so nothing steps.

Safe state (``hold``): both valves closed.  The trapped air keeps the torque and stiffness of
that moment without supply or vacuum; venting instead would leave ``Q_p = 0`` and drop the arm
under gravity.
"""

from __future__ import annotations

from collections.abc import Iterable
import dataclasses
import math
from typing import NamedTuple

from exo_pneumatic.control.assist import adapt_stiffness
from exo_pneumatic.control.assist import AssistSettings
from exo_pneumatic.control.command_path import CommandPath
from exo_pneumatic.control.command_path import PathSettings
from exo_pneumatic.model.chamber import closed_pressure_a_pa
from exo_pneumatic.model.chamber import closed_pressure_b_pa
from exo_pneumatic.model.chamber import stiffness_at_pressures_nm_per_rad
from exo_pneumatic.model.chamber import torque_at_pressures_nm
from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.model.solver import solve
from exo_pneumatic.model.solver import torque_range_nm
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM

PATIENT_IN_CHARGE = 'patient_in_charge'
ROBOT_IN_CHARGE = 'robot_in_charge'
ASSIST_AS_NEEDED = 'assist_as_needed'
MODES = (PATIENT_IN_CHARGE, ROBOT_IN_CHARGE, ASSIST_AS_NEEDED)
COMMANDED_MODES = (ROBOT_IN_CHARGE, ASSIST_AS_NEEDED)
"""The modes whose set position follows the commanded position (the drives move the arm)."""
ATMOSPHERE_MARGIN_PA = 10e3
"""Atmosphere fills or vents a line only this far from p_atm; beyond: supply or vacuum, Pa."""
FINEST_TOLERANCE = 0.3
"""The line that regulates the torque is trimmed to within this share of its tolerance where
a pulse of the valve that corrects it moves it little enough (see ``_predicted_valve``)."""
NOISE_TOLERANCE = 6.0
"""No line is trimmed closer than this many residual noise deviations of its readings."""
PLANNED_SHARE = 0.5
"""On an unmeasured path a pulse is planned to take back this share of the error ..."""
PLANNED_MAX_CYCLES = 20
"""... for at most this many cycles, at the prior flow (then it waits for its effect)."""
IN_FLIGHT_FACTOR = 2.0
"""On an unmeasured path, a line moves at most this many times its prior flow."""


SWITCH_RAMP_MAX_LOSS = 0.05
"""On a link that loses more of the samples than this the torque servo waits for the end of a
switch ramp (:meth:`DriveController._waits_for_switch_ramp`)."""


def _clamp(value: float, low: float, high: float) -> float:
    """Return ``min(max(value, low), high)`` for ``low < high`` (NaN stays NaN)."""
    return low if low > value else high if high < value else value


def validate_mode(mode: object) -> str:
    """
    Return ``mode`` if it is a known mode.

    :raises ValueError: naming the allowed values otherwise.
    """
    if not isinstance(mode, str) or mode not in MODES:
        raise ValueError('unknown mode {!r}; allowed: {}'.format(mode, ', '.join(MODES)))
    return mode


@dataclasses.dataclass(frozen=True)
class DriveSettings:
    """
    Tuning of one drive; SI units.

    :param geometry: the drive unit (paper defaults).
    :param p_floor_pa: vacuum floor, the lowest pressure ever commanded, Pa absolute.
    :param p_ceil_pa: supply ceiling, the highest pressure ever commanded, Pa absolute.
    :param tolerance_pa: a closed line further than this from its reference is re-trimmed.
    :param control_period_s: nominal control period (1 / control rate), s.
    :param patient_stiffness_nm_per_rad: stiffness asked for in patient_in_charge (0 = least).
    :param robot_stiffness_nm_per_rad: stiffness asked for in robot_in_charge.
    :param robot_damping_nms_per_rad: damping added in robot_in_charge, N m s/rad.
    :param follow_threshold_rad: patient_in_charge re-traps beyond this deviation, rad.
    :param max_torque_step_nm: bound on the reference torque change per control cycle.
    :param ramp_rate_pa_s: rate at which a line's reference pressure moves, Pa/s.
    :param robot_max_velocity_rad_s: speed of the robot_in_charge set position, rad/s.
    :param robot_max_lead_rad: the robot_in_charge (and assist_as_needed) set position moves
        on only while it leads the joint by less than this: a joint held back (a patient who
        resists, an obstacle, the plant's start-up brake) is not wound up against a spring
        that throws it once let go, rad (0: no bound).
    :param slow_zone_rad: robot_in_charge slows within this distance of the range ends, rad.
    :param robot_max_acceleration_rad_s2: the set position decelerates into its goal at this
        rate, rad/s^2 (a stiff spring behind a stopping set position would overshoot).
    :param degraded_stiffness_nm_per_rad: with a line lost, the torque servo of the other line
        adds this spring towards the position where the loss was found, N m/rad.
    :param assist: the assist_as_needed adaptation (:class:`AssistSettings`).
    :param patient_viscous_gain: fraction of the joint's viscous friction (its
        ``JointSpec.viscous_nms_per_rad``) the patient_in_charge torque servo cancels.
    :param patient_coulomb_gain: fraction of the joint's Coulomb friction
        (``JointSpec.coulomb_nm``) the patient_in_charge torque servo cancels.
    :param patient_inertia_gain: fraction of the joint's inertia (``JointSpec.inertia_kgm2``)
        the patient_in_charge torque servo cancels, on the filtered acceleration.
    :param coulomb_velocity_rad_s: the Coulomb compensation is ``F_c tanh(q' / this)``, rad/s.
    :param acceleration_filter_s: time constant of the low-pass filter on the acceleration
        differentiated from the measured velocity, s.
    :param patient_tolerance_pa: the tolerance of the patient_in_charge torque servo, Pa.
    :param patient_hold_stiffness_nm_per_rad: the torque servo's spring towards an anchor that
        the joint drags along once further than ``patient_hold_band_rad`` from it, N m/rad:
        it holds a relaxed arm against the servo's own torque error (a valve pulse is
        coarser than the friction), at most ``stiffness x band`` while the joint moves.
    :param patient_hold_band_rad: see ``patient_hold_stiffness_nm_per_rad``, rad.
    :param patient_servo_engage_velocity_rad_s: the patient_in_charge torque servo engages
        when the joint moves faster than this (the patient moves it; the drive's own
        transitions move it more slowly), rad/s ...
    :param patient_servo_release_velocity_rad_s: ... stays engaged while it moves faster than
        this ...
    :param patient_servo_creep_rad: ... or when it has crept this far from the set position
        (where its chambers were trapped: the trapped air's least stiffness lets a torque
        within the trims' tolerance move a resting arm), rad ...
    :param patient_servo_still_rad: ... or while it moves more than this within a linger ...
    :param patient_servo_linger_s: ... and lets go this long after; then the chambers are
        re-trapped where the joint is and the trapped air holds it, valves closed, s.
    :param velocity_filter_s: the drive filters the measured velocity through a first-order
        low-pass filter of this time constant before it uses it (a driver's velocity is the
        difference of quantised, noisy encoder positions), s (0: as measured).
    :param patient_servo_max_latency_s: the torque servo acts only while every valve command
        is known to act within this (the command path's upper bound): on a slower path it
        would limit-cycle, and patient_in_charge holds with the trapped air alone, s.
    :param patient_servo_switch_latency_s: after a switch from another mode, on a path whose
        upper bound exceeds this, the servo waits until the lines have ramped down to the
        patient's reference (the trapped reference holds the arm through the ramp), s.
    """

    geometry: DriveGeometry = PAPER_GEOMETRY
    p_floor_pa: float = 5e3
    p_ceil_pa: float = 600e3
    tolerance_pa: float = 1.5e3
    control_period_s: float = 0.005
    patient_stiffness_nm_per_rad: float = 0.0
    robot_stiffness_nm_per_rad: float = 15.0
    robot_damping_nms_per_rad: float = 0.0
    follow_threshold_rad: float = 0.1
    max_torque_step_nm: float = 0.5
    ramp_rate_pa_s: float = 100e3
    robot_max_velocity_rad_s: float = 0.6
    robot_max_lead_rad: float = 0.25
    slow_zone_rad: float = 0.15
    robot_max_acceleration_rad_s2: float = 2.0
    degraded_stiffness_nm_per_rad: float = 5.0
    assist: AssistSettings = AssistSettings()
    patient_viscous_gain: float = 0.5
    patient_coulomb_gain: float = 0.5
    patient_inertia_gain: float = 0.5
    coulomb_velocity_rad_s: float = 0.05
    acceleration_filter_s: float = 0.02
    patient_tolerance_pa: float = 1.5e3
    patient_hold_stiffness_nm_per_rad: float = 3.0
    patient_hold_band_rad: float = 0.02
    patient_servo_engage_velocity_rad_s: float = 0.08
    patient_servo_release_velocity_rad_s: float = 0.04
    patient_servo_still_rad: float = 0.005
    patient_servo_creep_rad: float = 0.03
    patient_servo_linger_s: float = 0.3
    patient_servo_max_latency_s: float = 0.03
    patient_servo_switch_latency_s: float = 0.01
    velocity_filter_s: float = 0.02

    def __post_init__(self) -> None:
        if not isinstance(self.geometry, DriveGeometry):
            raise ValueError('geometry must be a DriveGeometry, got {!r}'.format(self.geometry))
        if not isinstance(self.assist, AssistSettings):
            raise ValueError('assist must be an AssistSettings, got {!r}'.format(self.assist))
        finite_fields(self, (f.name for f in dataclasses.fields(self)
                             if f.name not in ('geometry', 'assist')), minimum=0.0)
        finite_fields(self, ('tolerance_pa', 'control_period_s', 'max_torque_step_nm',
                             'ramp_rate_pa_s', 'coulomb_velocity_rad_s',
                             'acceleration_filter_s', 'patient_tolerance_pa'), minimum=0.0,
                      open_min=True)
        for name in ('patient_viscous_gain', 'patient_coulomb_gain', 'patient_inertia_gain'):
            if getattr(self, name) > 1.0:
                raise ValueError('{} must be <= 1 (more would feed energy into the joint), '
                                 'got {!r}'.format(name, getattr(self, name)))
        if self.patient_servo_release_velocity_rad_s > self.patient_servo_engage_velocity_rad_s:
            raise ValueError('need patient_servo_release_velocity_rad_s <= '
                             'patient_servo_engage_velocity_rad_s, got {} > {}'.format(
                                 self.patient_servo_release_velocity_rad_s,
                                 self.patient_servo_engage_velocity_rad_s))
        p_atm = self.geometry.p_atm_pa
        if not self.p_floor_pa < p_atm < self.p_ceil_pa:
            raise ValueError('need p_floor_pa < p_atm < p_ceil_pa, got {} < {} < {}'.format(
                self.p_floor_pa, p_atm, self.p_ceil_pa))


@dataclasses.dataclass(frozen=True)
class LineReference:
    """
    What the drive wants of both lines, referred to the set position.

    :param a_open: line a open to atmosphere.
    :param pa0_pa: trapped pressure of line a at the set position (p_atm when open), Pa.
    :param b_open: line b open to atmosphere.
    :param pb0_pa: trapped pressure of line b at the set position (p_atm when open), Pa.
    """

    a_open: bool
    pa0_pa: float
    b_open: bool
    pb0_pa: float


@dataclasses.dataclass(frozen=True)
class DriveOutput:
    """
    One control cycle's result.

    :param valve_a: valve code of line a (0 closed, 1 supply, 2 vacuum, 3 atmosphere).
    :param valve_b: valve code of line b.
    :param effort_nm: Q_p from the measured pressures (eq. 2), N m.
    :param stiffness_nm_per_rad: K of the trapped air at the current deviation (eq. 14).
    :param target_pa_pa: line a pressure the drive regulates to now (NaN when open), Pa.
    :param target_pb_pa: line b pressure the drive regulates to now (NaN when open), Pa.
    :param set_position_rad: the set position theta_s, rad.
    :param tracking_error_rad: command minus position in robot_in_charge and
        assist_as_needed, else NaN.
    :param reference_torque_nm: torque of the reference at the set position, N m.
    """

    valve_a: int
    valve_b: int
    effort_nm: float
    stiffness_nm_per_rad: float
    target_pa_pa: float
    target_pb_pa: float
    set_position_rad: float
    tracking_error_rad: float
    reference_torque_nm: float


class _Targets(NamedTuple):
    """The line targets of one cycle, as the mode's own function decided them."""

    reference: LineReference
    deviation_m: float
    ref_pa_pa: float
    ref_pb_pa: float
    a_open: bool
    b_open: bool
    target_pa_pa: float
    target_pb_pa: float
    servo_line: int | None
    band_pa: float
    torque_line: int | None = None


class DriveController:
    """
    One joint's drive: call :meth:`step` every control cycle with fresh, valid measurements.

    :param spec: the joint (:class:`exo_pneumatic.model.joints.JointSpec`).
    :param settings: the drive's :class:`DriveSettings`.
    :param mode: initial mode.
    """

    def __init__(self, spec: JointSpec, settings: DriveSettings = DriveSettings(),
                 mode: str = PATIENT_IN_CHARGE) -> None:
        self.spec = spec
        self.settings = settings
        self.gravity = GravityModel(mass_kg=spec.mass_kg, com_m=spec.com_m,
                                    horizontal_rad=spec.horizontal_rad)
        self.mode = validate_mode(mode)
        self.command_rad: float | None = None
        self.robot_goal_rad = spec.set_position_rad
        self.stiffness_targets = {PATIENT_IN_CHARGE: settings.patient_stiffness_nm_per_rad,
                                  ROBOT_IN_CHARGE: settings.robot_stiffness_nm_per_rad,
                                  ASSIST_AS_NEEDED: settings.assist.max_stiffness_nm_per_rad}
        # The adapted stiffness of assist_as_needed (its target is the ceiling), N m/rad.
        self.assist_stiffness_nm_per_rad = settings.patient_stiffness_nm_per_rad
        self.set_position_rad = spec.set_position_rad
        self.reference: LineReference | None = None
        self.torque_clipped = False
        # the geometry seen from the set position (DriveGeometry.shifted), kept with it
        self._geometry_at_set = settings.geometry.shifted(
            (spec.set_position_rad - spec.stroke_centre_rad) * settings.geometry.reel_radius_m)
        self._target: LineReference | None = None
        self._target_key: tuple[str, float, float] | None = None
        # torque_range_nm of _torque_range_key (None: not computed yet)
        self._torque_range = (0.0, 0.0)
        self._torque_range_key: tuple[float, float, float, float] | None = None
        self._valves = [CLOSED, CLOSED]
        self._last_time_s: float | None = None
        self.lost_lines: frozenset[int] = frozenset()
        self.degraded_hold_rad: float | None = None
        self.acceleration_rad_s2 = 0.0
        self.hold_anchor_rad: float | None = None
        # the torque the patient_in_charge servo regulates to now (None: start from measured)
        self._servo_torque_nm: float | None = None
        self._last_velocity: float | None = None
        self._goal_at_resync = False
        # the patient_in_charge torque servo is engaged until this time (None: disengaged),
        # and where the joint was when that time was last pushed on
        self._servo_until_s: float | None = None
        self._servo_still_rad = 0.0
        self._filtered_velocity: float | None = None
        # per line: the direction of the last pulse (+1 filling, -1 emptying) and its end
        self._pulse_direction = [0, 0]
        self._pulse_end_s = [-math.inf, -math.inf]
        self._planned_cycles = [0, 0]  # of a planned pulse, the cycles still to come
        self._own_path = CommandPath(PathSettings(), settings.geometry.p_atm_pa,
                                     settings.p_ceil_pa)
        self.command_path = self._own_path
        """The command path the valve decisions and the servo take into account: its latency
        and the flows of the valves it learned.  The drive's own starts with the priors and no
        latency (commands act when sent); a supervised drive's owner links its fault
        monitor's, which measures them."""
        self.servo_blocked: str | None = None
        """Why the patient_in_charge torque servo may not act now (None: it may)."""
        # patient_in_charge after another mode, until the reference has reached its target
        self._switch_ramp = False
        self.link_loss_share = 0.0
        """The share of samples lost or incomplete on the link, as the owner measures it
        (``DriveInputs.sample_loss_share`` of :mod:`exo_pneumatic.control.drive_inputs`)."""
        self._time_s = 0.0

    # -- inputs -----------------------------------------------------------------------------

    def set_mode(self, mode: str) -> None:
        """
        Switch mode; the reference ramps to the new target from where it is.

        :raises ValueError: for an unknown mode.
        """
        validate_mode(mode)
        if mode in COMMANDED_MODES and self.mode not in COMMANDED_MODES:
            # Without a command the robot holds where the patient left the joint.
            self.robot_goal_rad = self.set_position_rad
            if self._servo_until_s is not None:
                # The torque servo leaves pressures that no trapped reference explains:
                # re-trap where the joint is (the next step) and hold there.
                self._goal_at_resync = True
                self.reference = None
                self._release_servo()
        if mode == ASSIST_AS_NEEDED and self.mode != ASSIST_AS_NEEDED:
            # Assistance starts from the least and rises only as needed; the reference ramps
            # to it from wherever it is, bumplessly.
            self.assist_stiffness_nm_per_rad = self._assist_bounds()[0]
        if mode == PATIENT_IN_CHARGE and self.mode != PATIENT_IN_CHARGE:
            self._release_servo()
            # The lines ramp down from the other mode's pressures first (the switch ramp).
            self._switch_ramp = self.reference is not None
        self.mode = mode
        if mode == PATIENT_IN_CHARGE:
            self.command_rad = None

    def set_command(self, position_rad: float) -> float:
        """
        Set the robot_in_charge desired position, clamped to the range.

        :returns: the clamped position, rad.
        :raises ValueError: for a non-finite position.
        """
        if not math.isfinite(position_rad):
            raise ValueError('commanded position must be finite, got {!r}'.format(position_rad))
        self.command_rad = self.spec.clamp(position_rad)
        self.robot_goal_rad = self.command_rad
        self._goal_at_resync = False
        return self.command_rad

    def set_stiffness_target(self, mode: str, stiffness_nm_per_rad: float) -> None:
        """
        Set the stiffness asked for in ``mode`` (0 = the least), N m/rad.

        :raises ValueError: for an unknown mode or a negative / non-finite stiffness.
        """
        validate_mode(mode)
        if not math.isfinite(stiffness_nm_per_rad) or stiffness_nm_per_rad < 0.0:
            raise ValueError('stiffness target must be finite and >= 0, got {!r}'.format(
                stiffness_nm_per_rad))
        self.stiffness_targets[mode] = float(stiffness_nm_per_rad)

    def hold(self) -> tuple[int, int]:
        """
        Enter the safe state: both valves closed; the next :meth:`step` resynchronises.

        :returns: the valve codes ``(0, 0)``.
        """
        self.reference = None
        self._release_servo()
        # The next step differentiates no velocity across the hold.
        self._last_velocity = None
        self._filtered_velocity = None
        self.acceleration_rad_s2 = 0.0
        self._valves = [CLOSED, CLOSED]
        self._planned_cycles = [0, 0]
        return CLOSED, CLOSED

    def set_lost_lines(self, lines: Iterable[int]) -> None:
        """
        Declare lines lost (0 a, 1 b): their pressure follows a reservoir whatever is commanded.

        A lost line's valve is commanded closed and the other line alone carries the gravity
        torque at the joint's position (degraded: no stiffness target, no joint command);
        clearing the set resynchronises the reference, bumplessly.
        """
        if lines == self.lost_lines:
            return
        lost = frozenset(lines)
        if not lost <= {0, 1}:
            raise ValueError('lost lines must be 0 (a) or 1 (b), got {}'.format(sorted(lost)))
        if lost != self.lost_lines:
            self.lost_lines = lost
            self.reference = None
            self.degraded_hold_rad = None
            self._release_servo()

    # -- the control cycle ------------------------------------------------------------------

    def step(self, time_s: float, position_rad: float, velocity_rad_s: float, pa_pa: float,
             pb_pa: float) -> DriveOutput:
        """
        Run one control cycle on valid measurements and return a :class:`DriveOutput`.

        The mode's own function decides the set position and the line targets
        (:meth:`_patient_targets`, :meth:`_commanded_targets`); :meth:`_command` turns them
        into valve codes.  With one line lost, :meth:`_step_degraded` runs instead.

        :param time_s: time of the measurement (the joint state's stamp), s.
        :param position_rad: joint angle, rad.
        :param velocity_rad_s: joint velocity, rad/s.
        :param pa_pa: measured pressure of line a, Pa absolute.
        :param pb_pa: measured pressure of line b, Pa absolute.
        """
        s = self.settings
        dt = s.control_period_s
        last = self._last_time_s
        if last is not None and time_s > last:
            dt = min(time_s - last, 10.0 * dt)
        elif last is not None and time_s < last:
            # A new time base (a restarted plant or driver): no pulse of the old one waits.
            self._pulse_end_s = [-math.inf, -math.inf]
            self._planned_cycles = [0, 0]
            self._release_servo()
        self._last_time_s = time_s
        self._time_s = time_s
        velocity_rad_s = self._filter_velocity(velocity_rad_s, dt)
        self._filter_acceleration(velocity_rad_s, dt)
        if len(self.lost_lines) == 1:
            return self._step_degraded(position_rad, pa_pa, pb_pa)
        if self.mode == PATIENT_IN_CHARGE:
            targets = self._patient_targets(time_s, position_rad, velocity_rad_s, pa_pa, pb_pa,
                                            dt)
        else:
            targets = self._commanded_targets(position_rad, velocity_rad_s, pa_pa, pb_pa, dt)
        return self._command(targets, time_s, position_rad, pa_pa, pb_pa)

    def _reference_or_resync(self, position_rad: float, pa_pa: float,
                             pb_pa: float) -> tuple[LineReference, bool]:
        """Return the reference (re-trapped where the joint is if there is none) and if new."""
        ref = self.reference
        if ref is not None:
            return ref, False
        ref = self._resync(position_rad, pa_pa, pb_pa)
        if self._goal_at_resync:
            self.robot_goal_rad = self.set_position_rad
            self._goal_at_resync = False
        return ref, True

    def _ramped(self, ref: LineReference, dt: float) -> LineReference:
        """Return ``ref`` moved towards the mode's target reference by one cycle's ramp."""
        target = self._target_reference()
        if ref is not target:
            ref = self._ramp_reference(ref, target, dt)
        return ref

    def _patient_targets(self, time_s: float, position_rad: float, velocity_rad_s: float,
                         pa_pa: float, pb_pa: float, dt: float) -> _Targets:
        """
        patient_in_charge: the least stiffness, gravity compensated; the torque servo.

        The set position follows the patient (re-trapped beyond ``follow_threshold_rad``, or
        when the servo lets go); while the joint moves, the higher line servoes the torque
        of :meth:`transparent_torque_nm` against the measured lower line.
        """
        s = self.settings
        servo_was_engaged = self._servo_until_s is not None
        engaged = self._servo_engaged(time_s, position_rad, velocity_rad_s)
        ref, fresh = self._reference_or_resync(position_rad, pa_pa, pb_pa)
        if not fresh and (abs(position_rad - self.set_position_rad) > s.follow_threshold_rad
                          or servo_was_engaged and not engaged):
            # Moved on, or the servo lets go: re-trap where the joint is (bumpless).
            ref = self._resync(position_rad, pa_pa, pb_pa)
        ref = self._ramped(ref, dt)
        lines = self._reference_lines(ref, position_rad, pa_pa, pb_pa, 0.0)
        if not engaged:
            return self._torque_first(lines, pa_pa, pb_pa, s.tolerance_pa)
        c = self._geometry_at_set.torque_per_pa
        servo = self._servo_torque(position_rad, velocity_rad_s, pa_pa, pb_pa, dt) / c
        floor, ceil, tolerance = s.p_floor_pa, s.p_ceil_pa, s.tolerance_pa
        target_pa, target_pb = lines.target_pa_pa, lines.target_pb_pa
        servo_line = None
        if not lines.a_open and not lines.b_open:
            # The higher line servoes the torque the joint needs to move freely where it is
            # (gravity at q, friction, inertia), not the trapped air's torque at this
            # deviation, whose spring the patient would feel.  When that torque has the other
            # sign than the reference's (near a gravity zero, the lower line at the floor),
            # the other line servoes it.
            difference = lines.ref_pa_pa - lines.ref_pb_pa
            servo_line = 0 if difference >= 0.0 else 1
            if servo_line == 0 and pb_pa + servo < floor + tolerance:
                servo_line = 1
            elif servo_line == 1 and pa_pa - servo < floor + tolerance:
                servo_line = 0
            if servo_line == 0:
                target_pa = _clamp(pb_pa + servo, floor, ceil)
            else:
                target_pb = _clamp(pa_pa - servo, floor, ceil)
        elif lines.a_open != lines.b_open:
            # One line at atmosphere: the closed one servoes the torque against it.
            if lines.a_open:
                target_pb = _clamp(pa_pa - servo, floor, ceil)
            else:
                target_pa = _clamp(pb_pa + servo, floor, ceil)
        return lines._replace(target_pa_pa=target_pa, target_pb_pa=target_pb,
                              servo_line=servo_line, band_pa=s.patient_tolerance_pa,
                              torque_line=servo_line)

    def _commanded_targets(self, position_rad: float, velocity_rad_s: float, pa_pa: float,
                           pb_pa: float, dt: float) -> _Targets:
        """
        robot_in_charge and assist_as_needed: a stiff spring at a set position that moves.

        The set position moves towards the commanded position at a bounded speed
        (:meth:`_advance_set_position`); assist_as_needed adapts its stiffness to the
        tracking error first; robot_in_charge adds its damping to the reference pressures.
        """
        s = self.settings
        ref, fresh = self._reference_or_resync(position_rad, pa_pa, pb_pa)
        if not fresh:
            self._advance_set_position(dt, position_rad)
        if self.mode == ASSIST_AS_NEEDED:
            error = 0.0 if self.command_rad is None else self.command_rad - position_rad
            self.assist_stiffness_nm_per_rad = adapt_stiffness(
                self.assist_stiffness_nm_per_rad, error, dt, s.assist, *self._assist_bounds())
        ref = self._ramped(ref, dt)
        damping_pa = 0.0
        if self.mode == ROBOT_IN_CHARGE and s.robot_damping_nms_per_rad > 0.0:
            damping_pa = (0.5 * s.robot_damping_nms_per_rad * velocity_rad_s
                          / self._geometry_at_set.torque_per_pa)
        lines = self._reference_lines(ref, position_rad, pa_pa, pb_pa, damping_pa)
        return self._torque_first(lines, pa_pa, pb_pa, s.tolerance_pa)

    def _reference_lines(self, ref: LineReference, position_rad: float, pa_pa: float,
                         pb_pa: float, damping_pa: float) -> _Targets:
        """Return the reference's pressures at the current deviation (eq. 6, 9) as targets."""
        s = self.settings
        geometry = s.geometry
        x = (position_rad - self.set_position_rad) * geometry.reel_radius_m
        geom = self._geometry_at_set
        p_atm = geometry.p_atm_pa
        tolerance = s.tolerance_pa
        # The reference pressures at the current deviation (eq. 6, 9); an open line: p_atm.
        ref_pa = p_atm if ref.a_open else closed_pressure_a_pa(ref.pa0_pa, x, geom) + damping_pa
        ref_pb = p_atm if ref.b_open else closed_pressure_b_pa(ref.pb0_pa, x, geom) - damping_pa
        # A line due to open vents only once it has reached atmosphere: opening it earlier
        # would step the torque while the other line still lags its target.
        a_open = ref.a_open and (ref.b_open or abs(pa_pa - p_atm) <= tolerance)
        b_open = ref.b_open and (ref.a_open or abs(pb_pa - p_atm) <= tolerance)
        floor, ceil = s.p_floor_pa, s.p_ceil_pa
        target_pa = math.nan if a_open else _clamp(ref_pa, floor, ceil)
        target_pb = math.nan if b_open else _clamp(ref_pb, floor, ceil)
        return _Targets(ref, x, ref_pa, ref_pb, a_open, b_open, target_pa, target_pb, None,
                        tolerance)

    def _torque_first(self, lines: _Targets, pa_pa: float, pb_pa: float,
                      band_pa: float) -> _Targets:
        """
        Torque first: the higher line regulates the pressure difference (the torque, eq. 2).

        Against the lower line, which alone follows its reference (the stiffness, the sum).
        While a line lags (vacuum is slow near the floor) the torque still holds the arm; the
        stiffness arrives a little later.  While the lines move together (a switch ramp, the
        stiff modes) the lower line is taken where it will be when this command acts (its
        commands in flight added): on a late path the torque line would otherwise chase the
        lower line a path behind, a torque ripple the patient feels while the stiffness is
        still low.  At rest in patient_in_charge it is taken as measured.
        """
        if lines.a_open or lines.b_open:
            return lines._replace(band_pa=band_pa)
        s = self.settings
        floor, ceil = s.p_floor_pa, s.p_ceil_pa
        difference = lines.ref_pa_pa - lines.ref_pb_pa
        in_flight = self._switch_ramp or self.mode != PATIENT_IN_CHARGE
        if difference >= 0.0:
            if in_flight:
                pb_pa += self.command_path.in_flight_pa(1, self._time_s, pb_pa)
            return lines._replace(target_pa_pa=_clamp(pb_pa + difference, floor, ceil),
                                  band_pa=band_pa, torque_line=0)
        if in_flight:
            pa_pa += self.command_path.in_flight_pa(0, self._time_s, pa_pa)
        return lines._replace(target_pb_pa=_clamp(pa_pa - difference, floor, ceil),
                              band_pa=band_pa, torque_line=1)

    def _command(self, targets: _Targets, time_s: float, position_rad: float, pa_pa: float,
                 pb_pa: float) -> DriveOutput:
        """Return the valve codes that bring both lines to their targets, and the output."""
        band = targets.band_pa
        fine = targets.torque_line
        valve_a = self._line_valve(0, targets.a_open, targets.target_pa_pa, pa_pa, band,
                                   fine == 0)
        valve_b = self._line_valve(1, targets.b_open, targets.target_pb_pa, pb_pa, band,
                                   fine == 1)
        servo_line = targets.servo_line
        if servo_line is not None and valve_a != CLOSED and valve_b != CLOSED:
            # One pulse per cycle: the stiffness line waits while the torque line moves, else
            # two pulses in one cycle would add up to a torque step.
            if servo_line == 0:
                valve_b = self._valves[1] = CLOSED
            else:
                valve_a = self._valves[0] = CLOSED
        geom = self._geometry_at_set
        ref = targets.reference
        # torque_at_pressures_nm rejects negative pressures, so the stiffness below needs no
        # clamp at 0.
        effort = torque_at_pressures_nm(pa_pa, pb_pa, geom)
        stiffness = stiffness_at_pressures_nm_per_rad(pa_pa, pb_pa, targets.deviation_m, geom,
                                                      targets.a_open, targets.b_open)
        if self.mode != PATIENT_IN_CHARGE and self.command_rad is not None:
            tracking = self.command_rad - position_rad
        else:
            tracking = math.nan
        return DriveOutput(valve_a, valve_b, effort, stiffness, targets.target_pa_pa,
                           targets.target_pb_pa, self.set_position_rad, tracking,
                           (ref.pa0_pa - ref.pb0_pa) * geom.torque_per_pa)

    def _step_degraded(self, position_rad: float, pa_pa: float, pb_pa: float) -> DriveOutput:
        """One line lost: servo the other so that Q_p compensates gravity where the joint is."""
        if self.degraded_hold_rad is None:
            self.degraded_hold_rad = self.spec.clamp(position_rad)
        self._move_set_position(position_rad)
        geom = self._geometry_at_set
        c = geom.torque_per_pa
        # Gravity where the joint is, plus a soft spring back to where the fault was found.
        torque = (self.gravity.compensation_nm(self.set_position_rad)
                  + self.settings.degraded_stiffness_nm_per_rad
                  * (self.set_position_rad - self.degraded_hold_rad))
        codes = [CLOSED, CLOSED]
        targets = [math.nan, math.nan]
        if 0 in self.lost_lines:
            targets[1] = self._clip(pa_pa - torque / c)
            codes[1] = self._line_valve(1, False, targets[1], pb_pa, self.settings.tolerance_pa)
            self._valves[0] = CLOSED
        else:
            targets[0] = self._clip(pb_pa + torque / c)
            codes[0] = self._line_valve(0, False, targets[0], pa_pa, self.settings.tolerance_pa)
            self._valves[1] = CLOSED
        stiffness = stiffness_at_pressures_nm_per_rad(
            max(pa_pa, 0.0), max(pb_pa, 0.0), 0.0, geom, a_open=0 in self.lost_lines,
            b_open=1 in self.lost_lines)
        return DriveOutput(
            valve_a=codes[0], valve_b=codes[1], effort_nm=torque_at_pressures_nm(
                pa_pa, pb_pa, geom), stiffness_nm_per_rad=stiffness,
            target_pa_pa=targets[0], target_pb_pa=targets[1],
            set_position_rad=self.set_position_rad, tracking_error_rad=math.nan,
            reference_torque_nm=torque)

    def transparent_torque_nm(self, position_rad: float, velocity_rad_s: float) -> float:
        """
        Return the torque ``Q_p`` that lets the joint move freely where it is, N m.

        ``Q_p = Q_comp(q) - g_b b q' - g_c F_c tanh(q' / v_c) - g_J J q'' + K_hold (q - q_a)``:
        gravity compensation at the joint's angle, minus the fractions ``patient_*_gain`` of
        the joint's own friction and inertia (its :class:`JointSpec`), on the measured
        velocity and the filtered acceleration (:attr:`acceleration_rad_s2`), plus the hold
        spring towards the anchor ``q_a`` (:attr:`hold_anchor_rad`), which this call drags
        to within ``patient_hold_band_rad`` of ``q`` (call it once per cycle).  ``Q_p`` pushes
        towards -q (it holds the segment up), so helping a motion means taking torque off.
        """
        s = self.settings
        spec = self.spec
        band = s.patient_hold_band_rad
        anchor = self.hold_anchor_rad
        anchor = position_rad if anchor is None else _clamp(
            anchor, position_rad - band, position_rad + band)
        self.hold_anchor_rad = anchor
        torque = self.gravity.compensation_nm(spec.clamp(position_rad))
        torque += s.patient_hold_stiffness_nm_per_rad * (position_rad - anchor)
        torque -= s.patient_viscous_gain * spec.viscous_nms_per_rad * velocity_rad_s
        torque -= s.patient_coulomb_gain * spec.coulomb_nm * math.tanh(
            velocity_rad_s / s.coulomb_velocity_rad_s)
        torque -= s.patient_inertia_gain * spec.inertia_kgm2 * self.acceleration_rad_s2
        return torque

    # -- internals --------------------------------------------------------------------------

    def _assist_bounds(self) -> tuple[float, float]:
        """Return ``(K_min, K_max)`` of assist_as_needed: the patient target, the ceiling."""
        low = self.stiffness_targets[PATIENT_IN_CHARGE]
        return low, max(low, self.stiffness_targets[ASSIST_AS_NEEDED])

    def _servo_torque(self, position_rad: float, velocity_rad_s: float, pa_pa: float,
                      pb_pa: float, dt: float) -> float:
        """
        Return the torque the patient_in_charge servo regulates to this cycle, N m.

        :meth:`transparent_torque_nm`, approached from the measured torque after a resync or a
        mode switch at most as fast as a reference ramps (``ramp_rate_pa_s``,
        ``max_torque_step_nm``), so that taking over steps nothing.
        """
        s = self.settings
        c = self._geometry_at_set.torque_per_pa
        wanted = self.transparent_torque_nm(position_rad, velocity_rad_s)
        current = self._servo_torque_nm
        if current is None:
            current = (pa_pa - pb_pa) * c
        step = min(s.max_torque_step_nm, s.ramp_rate_pa_s * dt * c)
        current = _clamp(wanted, current - step, current + step)
        self._servo_torque_nm = current
        return current

    def _servo_engaged(self, time_s: float, position_rad: float,
                       velocity_rad_s: float) -> bool:
        """
        Return whether the patient_in_charge torque servo acts this cycle.

        It engages when the joint moves (``patient_servo_engage_velocity_rad_s``), or has
        crept ``patient_servo_creep_rad`` from where its chambers were trapped, stays
        engaged while it moves (faster than ``patient_servo_release_velocity_rad_s``, or by
        more than ``patient_servo_still_rad`` within a linger: a slow creep the encoder's
        noise would hide in the velocity) and lets go ``patient_servo_linger_s`` after the
        joint stood still; at rest the trapped air holds the arm with the valves closed,
        which no delay or loss on the command path can upset.  Engaging starts from the
        measured torque (:meth:`_servo_torque`).
        """
        s = self.settings
        self.servo_blocked = self._servo_blocked()
        if self.servo_blocked is not None or self._waits_for_switch_ramp():
            self._release_servo()
            return False
        until = self._servo_until_s
        speed = abs(velocity_rad_s)
        creep = until is None and (abs(position_rad - self.set_position_rad)
                                   > s.patient_servo_creep_rad)
        if speed > s.patient_servo_engage_velocity_rad_s or creep or until is not None and (
                speed > s.patient_servo_release_velocity_rad_s
                or abs(position_rad - self._servo_still_rad) > s.patient_servo_still_rad):
            self._servo_until_s = time_s + s.patient_servo_linger_s
            self._servo_still_rad = position_rad
            return True
        if until is not None and time_s < until:
            return True
        self._release_servo()
        return False

    def _waits_for_switch_ramp(self) -> bool:
        """
        Return whether the servo waits for the end of a switch ramp (a late or lossy path).

        After a switch from another mode the lines fall at the ramp rate; on a path later than
        ``patient_servo_switch_latency_s``, or a link that loses more than
        :data:`SWITCH_RAMP_MAX_LOSS` of the samples, the torque line, a path behind the other,
        errs one way all along, and a servo engaged by the motion that starts would follow it
        off.
        """
        if not self._switch_ramp:
            return False
        if self.link_loss_share > SWITCH_RAMP_MAX_LOSS:
            return True  # each lost sample holds a pulse a cycle longer: a late path too
        path = self.command_path
        return (path is not self._own_path
                and path.estimate.high_s > self.settings.patient_servo_switch_latency_s)

    def _servo_blocked(self) -> str | None:
        """Return why the command path keeps the torque servo off, or None."""
        path = self.command_path
        if path is self._own_path:
            return None  # nobody measures the path: the commands are taken to act when sent
        estimate = path.estimate
        limit = self.settings.patient_servo_max_latency_s
        if estimate.high_s <= limit:
            return None
        if not estimate.measured and estimate.source != 'told':
            return 'the command path is not measured yet'
        return ('the command path takes up to {:.0f} ms (the torque servo serves {:.0f} ms): '
                'the trapped air holds the joint'.format(1e3 * estimate.high_s, 1e3 * limit))

    def _release_servo(self) -> None:
        """Forget the torque servo's state: it engages afresh from the measured torque."""
        self._servo_until_s = None
        self._servo_torque_nm = None
        self.hold_anchor_rad = None

    def _filter_velocity(self, velocity_rad_s: float, dt: float) -> float:
        """Return the measured velocity through the drive's low-pass filter (if any)."""
        tau = self.settings.velocity_filter_s
        filtered = self._filtered_velocity
        if tau <= 0.0 or filtered is None:
            self._filtered_velocity = velocity_rad_s
            return velocity_rad_s
        filtered += dt / (tau + dt) * (velocity_rad_s - filtered)
        self._filtered_velocity = filtered
        return filtered

    def _filter_acceleration(self, velocity_rad_s: float, dt: float) -> None:
        """Differentiate the measured velocity through a first-order low-pass filter."""
        last = self._last_velocity
        self._last_velocity = velocity_rad_s
        if last is None or dt <= 0.0:
            return
        raw = (velocity_rad_s - last) / dt
        self.acceleration_rad_s2 += dt / (self.settings.acceleration_filter_s + dt) * (
            raw - self.acceleration_rad_s2)

    def _clip(self, pressure_pa: float) -> float:
        return _clamp(pressure_pa, self.settings.p_floor_pa, self.settings.p_ceil_pa)

    def _move_set_position(self, position_rad: float) -> None:
        position_rad = self.spec.clamp(position_rad)
        if position_rad != self.set_position_rad:
            self.set_position_rad = position_rad
            geometry = self.settings.geometry
            offset = (position_rad - self.spec.stroke_centre_rad) * geometry.reel_radius_m
            self._geometry_at_set = geometry.shifted(offset)

    def _resync(self, position_rad: float, pa_pa: float, pb_pa: float) -> LineReference:
        """Re-trap at the current position: the reference becomes the measured pressures."""
        self._move_set_position(position_rad)
        self.reference = LineReference(False, self._clip(pa_pa), False, self._clip(pb_pa))
        return self.reference

    def _advance_set_position(self, dt: float, position_rad: float) -> None:
        s = self.settings
        # After a hold or a restart the set position resynchronises where the joint is and
        # then returns to the goal at the bounded speed.
        error = self.robot_goal_rad - self.set_position_rad
        if error == 0.0:
            return
        # Slow down near the ends of the range so the stiff spring never drives into a stop.
        room = (self.spec.upper_rad - self.set_position_rad if error > 0.0
                else self.set_position_rad - self.spec.lower_rad)
        speed = s.robot_max_velocity_rad_s * min(1.0, max(room, 0.0) / s.slow_zone_rad)
        speed = max(speed, 0.05 * s.robot_max_velocity_rad_s)
        if s.robot_max_acceleration_rad_s2 > 0.0:
            speed = min(speed, math.sqrt(2.0 * s.robot_max_acceleration_rad_s2 * abs(error)))
        step = min(abs(error), speed * dt)
        if s.robot_max_lead_rad > 0.0:
            # No further ahead of the joint than the lead bound (it waits for the joint).
            lead = (self.set_position_rad - position_rad) * math.copysign(1.0, error)
            step = min(step, max(s.robot_max_lead_rad - lead, 0.0))
            if step == 0.0:
                return
        self._move_set_position(self.set_position_rad + math.copysign(step, error))

    def _target_reference(self) -> LineReference:
        """Return the solver's configuration for the current mode at the set position."""
        s = self.settings
        stiffness = (self.assist_stiffness_nm_per_rad if self.mode == ASSIST_AS_NEEDED
                     else self.stiffness_targets[self.mode])
        key = (self.mode, self.set_position_rad, stiffness)
        target = self._target
        if target is not None and key == self._target_key:
            return target
        geom = self._geometry_at_set
        torque = self.gravity.compensation_nm(self.set_position_rad)
        # torque_range_nm depends on the geometry through (s1 + s2) r and p_atm only, which
        # a shift keeps: it is computed once, not at every set position.
        range_key = (geom.torque_per_pa, geom.p_atm_pa, s.p_floor_pa, s.p_ceil_pa)
        if range_key != self._torque_range_key:
            self._torque_range = torque_range_nm(geom, s.p_floor_pa, s.p_ceil_pa)
            self._torque_range_key = range_key
        q_min, q_max = self._torque_range
        margin = 0.02 * (q_max - q_min)
        clipped = min(max(torque, q_min + margin), q_max - margin)
        self.torque_clipped = clipped != torque
        config = solve(clipped, stiffness, geom, s.p_floor_pa, s.p_ceil_pa)
        target = LineReference(config.a_open, config.pa0_pa, config.b_open, config.pb0_pa)
        self._target = target
        self._target_key = key
        return target

    def _ramp_reference(self, ref: LineReference, target: LineReference,
                        dt: float) -> LineReference:
        """Move ``ref`` towards ``target``, both lines together, at a bounded rate; return it."""
        s = self.settings
        p_atm = s.geometry.p_atm_pa
        # Interpolate open lines as lines closed at atmospheric pressure: opening or closing
        # a line at p_atm changes nothing, so the open/closed switch itself is bumpless.
        da = target.pa0_pa - ref.pa0_pa
        db = target.pb0_pa - ref.pb0_pa
        geom = self._geometry_at_set
        c = geom.torque_per_pa
        largest = max(abs(da), abs(db))
        allowed = s.ramp_rate_pa_s * dt
        if c * abs(da - db) > 0.0:
            allowed = min(allowed, largest * s.max_torque_step_nm / (c * abs(da - db)))
        if largest <= allowed:
            self.reference = target
            self._switch_ramp = False
            return target
        f = allowed / largest
        pa0 = ref.pa0_pa + f * da
        pb0 = ref.pb0_pa + f * db
        # A line that is open now closes at p_atm for the ramp; it opens only at the end.
        a_open = ref.a_open and target.a_open
        b_open = ref.b_open and target.b_open
        self.reference = LineReference(a_open, p_atm if a_open else pa0,
                                       b_open, p_atm if b_open else pb0)
        return self.reference

    def _fill_empty(self, target_pa: float) -> tuple[int, int]:
        """
        Return the codes that fill and empty a line towards ``target_pa``.

        Atmosphere is free air, but it fills a line only up to p_atm - margin and vents it only
        down to p_atm + margin: beyond, supply or vacuum takes over at once.
        """
        p_atm = self.settings.geometry.p_atm_pa
        margin = ATMOSPHERE_MARGIN_PA
        return (ATMOSPHERE if target_pa < p_atm - margin else SUPPLY,
                ATMOSPHERE if target_pa > p_atm + margin else VACUUM)

    def _predicted_valve(self, line: int, is_open: bool, target_pa: float, measured_pa: float,
                         tolerance_pa: float, path: CommandPath,
                         fine: bool = False) -> tuple[int, float]:
        """
        Return the valve code of a line, and the pressure it was decided on.

        The decision is taken on the pressure the line will have when this command acts: the
        measured one plus what the commands in flight will still do.  A valve stays open
        while one more cycle of it brings the line closer to its target (the error exceeds
        half of what a cycle moves it), and opens when the error exceeds the tolerance; but
        a pulse that would answer one the other way within the latency and two cycles also
        has to bring the line closer (no limit cycle of opposite pulses, whatever the
        latency), while an overshoot the other valve's smaller step can take back is allowed.
        """
        s = self.settings
        pressure = measured_pa + path.in_flight_pa(line, self._time_s, measured_pa)
        if is_open:
            return ATMOSPHERE, pressure
        current = self._valves[line]
        error = target_pa - pressure
        # Trimming within the readings' noise only chatters (and hides a leak's drift from
        # the monitor): no line is held closer than NOISE_TOLERANCE residual deviations.
        noise = NOISE_TOLERANCE * path.noise_pa(line)
        tolerance_pa = max(tolerance_pa, noise)
        finest = max(FINEST_TOLERANCE * tolerance_pa, noise) if fine else tolerance_pa
        if current == CLOSED and abs(error) <= finest:
            return CLOSED, pressure  # on target: no valve to weigh
        fill, empty = self._fill_empty(target_pa)
        period = s.control_period_s
        fill_step = max(path.rate_pa_s(line, fill, pressure), 0.0) * period
        empty_step = max(-path.rate_pa_s(line, empty, pressure), 0.0) * period
        # The tolerance the torque line can hold is what a pulse of the valve that corrects it
        # moves the line: where that valve is gentle (a vacuum far below p_atm, the atmosphere
        # near it), the line is held closer than tolerance_pa, never closer than
        # FINEST_TOLERANCE of it nor than the noise allows.
        if fine:
            step = fill_step if error > 0.0 else empty_step
            tolerance_pa = min(tolerance_pa, max(finest, 0.6 * step))
        if path is not self._own_path and not path.estimate.measured:
            return self._planned_pulse(line, error, tolerance_pa, fill, empty, fill_step,
                                       empty_step, path.estimate.high_s), pressure
        band = 0.25 * tolerance_pa
        if current == fill:
            if error > max(band, 0.5 * fill_step):
                return fill, pressure
        elif current == empty:
            if -error > max(band, 0.5 * empty_step):
                return empty, pressure
        # A pulse the other way only once the last one has surely acted (the path's upper
        # bound and a cycle): before, what looks like its overshoot may be the jitter of its
        # timing, and answering it starts a limit cycle.
        # The stiffness line opens only for a pulse that brings it closer (the error exceeds
        # half of what a cycle moves it): it may rest a little further off; the torque line
        # is held to its (finer) tolerance.
        # (The drive's own path is nobody's measurement: its commands act in their cycle.)
        high = 0.0 if path is self._own_path else path.estimate.high_s
        settling = self._time_s - self._pulse_end_s[line] < high + period
        last = self._pulse_direction[line]
        if error > max(tolerance_pa, 0.0 if fine else 0.5 * fill_step) and not (
                settling and last < 0):
            return fill, pressure
        if -error > max(tolerance_pa, 0.0 if fine else 0.5 * empty_step) and not (
                settling and last > 0):
            return empty, pressure
        return CLOSED, pressure

    def _planned_pulse(self, line: int, error_pa: float, tolerance_pa: float, fill: int,
                       empty: int, fill_step_pa: float, empty_step_pa: float,
                       latency_high_s: float) -> int:
        """
        Return the valve code of a line while the command path is not measured.

        Nothing in the readings says yet when a command acts, so the line is not servoed on
        them.  Further from its target than the commands in flight could move it (the prior
        flow times :data:`IN_FLIGHT_FACTOR` for the longest latency), the valve stays open.
        Closer, a pulse is planned from the prior flow to take back :data:`PLANNED_SHARE` of
        the error (whole cycles, at least one, at most :data:`PLANNED_MAX_CYCLES`), then the
        line waits for the longest latency before it is weighed again.  The error shrinks
        by about that share each round, whatever the latency, and never overshoots by more
        than a prior off by twice.
        """
        current = self._valves[line]
        step = fill_step_pa if error_pa > 0.0 else empty_step_pa
        # Far from the target a valve stays open: whatever the latency, the commands in flight
        # cannot move the line further than twice its prior flow for the longest latency.
        reach = IN_FLIGHT_FACTOR * step * latency_high_s / self.settings.control_period_s
        if abs(error_pa) > reach + tolerance_pa and step > 0.0:
            self._planned_cycles[line] = 0
            return fill if error_pa > 0.0 else empty
        if current != CLOSED and self._planned_cycles[line] > 0 and (
                error_pa > 0.0) == (current == fill):
            self._planned_cycles[line] -= 1
            return current
        self._planned_cycles[line] = 0
        if current != CLOSED or self._time_s - self._pulse_end_s[line] < latency_high_s:
            return CLOSED  # the pulse is over: wait for it to act
        if error_pa > tolerance_pa:
            code, step = fill, fill_step_pa
        elif -error_pa > tolerance_pa:
            code, step = empty, empty_step_pa
        else:
            return CLOSED
        cycles = 1 if step <= 0.0 else int(PLANNED_SHARE * abs(error_pa) / step)
        self._planned_cycles[line] = min(max(cycles, 1), PLANNED_MAX_CYCLES) - 1
        return code

    def _line_valve(self, line: int, is_open: bool, target_pa: float, measured_pa: float,
                    tolerance_pa: float, fine: bool = False) -> int:
        """
        Return the valve code that brings ``line`` to its reference (bang-bang, trapping).

        Decided on the pressure the line will have when the command acts, with the flows the
        :attr:`command_path` has learned (:meth:`_predicted_valve`), then held to the hard
        limits: never supply at or above the ceiling, never vacuum at or below the floor.

        :param fine: the line that regulates the torque (torque first): held as close as its
            correcting valve allows, below ``tolerance_pa``.
        """
        s = self.settings
        code, pressure = self._predicted_valve(line, is_open, target_pa, measured_pa,
                                               tolerance_pa, self.command_path, fine)
        if code == SUPPLY and max(measured_pa, pressure) >= s.p_ceil_pa:
            code = CLOSED
        elif code == VACUUM and min(measured_pa, pressure) <= s.p_floor_pa:
            code = CLOSED
        if code != CLOSED:
            self._pulse_direction[line] = 1 if (code == SUPPLY or (
                code == ATMOSPHERE and pressure < s.geometry.p_atm_pa)) else -1
            self._pulse_end_s[line] = self._time_s
        self._valves[line] = code
        return code
