"""
The session's scenario: the timeline of its phases, a pure function of the simulated time.

* **settle**: the stack starts in ``patient_in_charge`` (the mode manager's default
  ``initial_mode``) with the arm on the plant's startup brake (``startup_brake_s``) while the
  drives build their pressures from atmosphere, then rests on the drives for a second;
* **patient_1**: the simulated patient moves the shoulders (J3) and elbows (J5): smooth
  sinusoids of a few tenths of a rad on ``/exo/patient_target``;
* **assist**: ``assist_as_needed`` requested; after a quiet switch window the exercise (the
  patient's phase-1 motion as a reference, faded in and out) is commanded on
  ``/exo/joint_command`` every cycle: first the patient lets the arm be moved (*passive*
  part, targets cleared: the drives' stiffness rises from the least), then he tracks the
  reference himself (*active* part, his target = the reference: he does the work and the
  stiffness decays);
* **robot**: ``robot_in_charge`` requested, the patient relaxed (targets cleared); a reach
  (J3, J5 to a reach pose, the other joints home) and back on ``/exo/joint_command``; then
  the patient tries his phase-1 motion against the stiff robot (the paper's comparison);
* **patient_2**: ``patient_in_charge`` again, the patient moving again.

Every phase scales with the duration.  No ROS here: :mod:`exo_pneumatic.session.script`
plays the timeline on a stack; see docs/session.md.
"""

from collections.abc import Iterable
import math
from typing import Any

from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
import numpy as np

MOVED = (3, 5)
"""Joint numbers the simulated patient moves: shoulder J3, elbow J5."""
AMPLITUDE_RAD = {3: 0.3, 5: 0.4}
FREQUENCY_HZ = {3: 0.25, 5: 0.3}
REACH_POSE_RAD = {3: 0.5, 5: 0.8}
"""Robot phase reach pose; the other joints of the arm are commanded home (0 rad)."""
PATIENT_STIFFNESS_NM_PER_RAD = 30.0
PATIENT_DAMPING_NMS_PER_RAD = 2.0
MIN_DURATION_S = 6.0


class Scenario:
    """
    The session's timeline, a pure function of the simulated time.

    :param duration_s: total simulated time, s (>= :data:`MIN_DURATION_S`).
    :param joints: joint names run.
    :param seed: varies the patient's amplitudes and frequencies by up to +-10 %.
    :param brake_s: the plant's startup brake, s; the settle phase lasts at least 1 s more.
    :raises ValueError: for a too short duration.
    """

    def __init__(self, duration_s: float, joints: Iterable[str], seed: int = 0,
                 brake_s: float = 2.0) -> None:
        if not math.isfinite(duration_s) or duration_s < MIN_DURATION_S:
            raise ValueError('duration must be >= {:g} s, got {!r}'.format(
                MIN_DURATION_S, duration_s))
        self.duration_s = float(duration_s)
        self.joints = tuple(joints)
        settle = max(brake_s + 1.0, 0.1 * duration_s)
        if duration_s - settle < 0.5 * duration_s:
            raise ValueError('duration must be at least twice the settle time {:g} s (the '
                             'startup brake + 1 s), got {!r}'.format(settle, duration_s))
        # patient phases 5/26, the assist and the robot phase 8/26 each of the rest
        length = (duration_s - settle) * 5.0 / 26.0
        robot = (duration_s - settle) * 8.0 / 26.0
        self.switch_window_s = min(2.0, 0.2 * length)
        t1, t2 = settle, settle + length
        ta = t2 + robot  # assist, then robot
        t3 = ta + robot
        self.phases = [('settle', PATIENT_IN_CHARGE, 0.0, t1),
                       ('patient_1', PATIENT_IN_CHARGE, t1, t2),
                       ('assist', ASSIST_AS_NEEDED, t2, ta),
                       ('robot', ROBOT_IN_CHARGE, ta, t3),
                       ('patient_2', PATIENT_IN_CHARGE, t3, duration_s)]
        self.mode_requests = [(t2, ASSIST_AS_NEEDED), (ta, ROBOT_IN_CHARGE),
                              (t3, PATIENT_IN_CHARGE)]
        w = self.switch_window_s
        # The assist phase: the exercise commanded from a switch window after the request to
        # one before the next; passive, then active, halves.
        self.assist_start_s = t2 + w
        self.assist_end_s = ta - w
        self.assist_active_s = 0.5 * (self.assist_start_s + self.assist_end_s)
        self.assist_parts = [('assist_passive', self.assist_start_s, self.assist_active_s),
                             ('assist_active', self.assist_active_s, self.assist_end_s)]
        # Patient motion segments: (start, end, the mode he moves in); he is relaxed for a
        # switch window before and after every switch.
        self.motion = [(t1, t2 - w, PATIENT_IN_CHARGE),
                       (self.assist_active_s, self.assist_end_s, ASSIST_AS_NEEDED),
                       (ta + 0.6 * robot, t3 - w, ROBOT_IN_CHARGE),
                       (t3 + w, duration_s, PATIENT_IN_CHARGE)]
        reach = {}
        home = {}
        for name in self.joints:
            k = int(name[-1])
            reach[name] = REACH_POSE_RAD.get(k, 0.0)
            home[name] = 0.0
        # Robot phase: quiet switch window, reach, home, then the patient against the robot.
        self.reach_start_s = ta + w
        self.reach_end_s = ta + 0.6 * robot
        self.commands = [(self.reach_start_s, reach),
                         (0.5 * (self.reach_start_s + self.reach_end_s), home)]
        rng = np.random.default_rng(seed)
        self.moved = tuple(name for name in self.joints if int(name[-1]) in MOVED)
        self.amplitude_rad = {}
        self.frequency_hz = {}
        for name in self.moved:
            k = int(name[-1])
            self.amplitude_rad[name] = AMPLITUDE_RAD[k] * (1.0 + 0.1 * rng.uniform(-1, 1))
            self.frequency_hz[name] = FREQUENCY_HZ[k] * (1.0 + 0.1 * rng.uniform(-1, 1))

    def phase_at(self, time_s: float) -> int:
        """Return the index of the phase at ``time_s``."""
        for i, (_, _, start, end) in enumerate(self.phases):
            if time_s < end:
                return i
        return len(self.phases) - 1

    def motion_at(self, time_s: float) -> int | None:
        """Return the index of the patient-motion segment at ``time_s``, or None."""
        for i, (start, end, _) in enumerate(self.motion):
            if start <= time_s < end:
                return i
        return None

    def patient_targets(self, time_s: float) -> dict[str, float] | None:
        """
        Return ``{joint: target_rad}`` of the moving patient, or None when he is relaxed.

        Each segment starts at 0 rad and fades in over 1 s (``0.5 - 0.5 cos``); in the
        assist phase's active part he tracks the exercise (:meth:`exercise_reference`).
        """
        segment = self.motion_at(time_s)
        if segment is None:
            return None
        if self.motion[segment][2] == ASSIST_AS_NEEDED:
            return self.exercise_reference(time_s)
        return self._motion(time_s - self.motion[segment][0])

    def _motion(self, t: float, length_s: float = math.inf) -> dict[str, float]:
        # faded in over the first second, and out over the last one of a finite length
        envelope = 0.5 - 0.5 * math.cos(math.pi * min(t, 1.0, max(length_s - t, 0.0)))
        return {name: envelope * self.amplitude_rad[name] * math.sin(
            2.0 * math.pi * self.frequency_hz[name] * t) for name in self.moved}

    def exercise_reference(self, time_s: float) -> dict[str, float] | None:
        """
        Return ``{joint: command_rad}`` of the assist phase's exercise, or None outside it.

        The patient's motion (faded in from 0 rad and out to it) from :attr:`assist_start_s`
        to :attr:`assist_end_s`, commanded on ``/exo/joint_command``; the other joints of the
        arms are not commanded (they hold where they are).
        """
        if not self.assist_start_s <= time_s < self.assist_end_s:
            return None
        return self._motion(time_s - self.assist_start_s,
                            self.assist_end_s - self.assist_start_s)

    def to_dict(self) -> dict[str, Any]:
        """Return the timeline as plain data (for summary.json)."""
        return {
            'phases': [{'name': n, 'mode': m, 'start_s': s, 'end_s': e}
                       for n, m, s, e in self.phases],
            'mode_requests': [{'time_s': t, 'mode': m} for t, m in self.mode_requests],
            'patient_motion': [{'start_s': s, 'end_s': e, 'mode': m} for s, e, m in self.motion],
            'commands': [{'time_s': t, 'positions_rad': dict(c)} for t, c in self.commands],
            'assist_parts': [{'name': n, 'start_s': s, 'end_s': e}
                             for n, s, e in self.assist_parts],
            'patient': {name: {'amplitude_rad': self.amplitude_rad[name],
                               'frequency_hz': self.frequency_hz[name]}
                        for name in self.moved},
            'switch_window_s': self.switch_window_s,
        }
