"""
``session --exercise FILE``: the exercise played in the robot phase, and its tracking.

:func:`fit_exercise` changes the session's timeline (a
:class:`~exo_pneumatic.session.scenario.Scenario`): the exercise replaces the robot phase's
reach and back.  The phase is requested in the exercise's mode; after the quiet switch window
the exercise runs, then :data:`TAIL_S` at its last waypoint, then the patient's motion against
the robot as without an exercise.  The exercise's length sets the phase's length; the phases
after it move by the difference (the other phases keep the lengths ``--duration`` gives them).

:class:`ExercisePlayer` is a node: at the exercise's start (once ``/exo/mode`` says the
exercise's mode) it sends the whole exercise, repetitions unrolled, as one
``trajectory_msgs/JointTrajectory`` on ``/exo/joint_trajectory`` (the stack's trajectory
follower, :mod:`exo_pneumatic.ros.trajectory_node`, interpolates it and commands the
drives), and it records, per cycle of ``/joint_states``, the exercise joints' positions and
the follower's commands on ``/exo/joint_command``.  :meth:`ExercisePlayer.summary` gives per
joint the tracking of the commands and of the waypoints (docs/exercises.md).
"""

from __future__ import annotations

from collections.abc import Mapping
import math
import os
from typing import Any
from typing import TYPE_CHECKING

from builtin_interfaces.msg import Duration
from exo_pneumatic.control import exercise as exercise_file
from exo_pneumatic.runtime.qos import COMMAND_QOS
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.wire import topics
import numpy as np
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from trajectory_msgs.msg import JointTrajectoryPoint

if TYPE_CHECKING:  # the annotations only (the session's command line builds the stack)
    from exo_pneumatic.control.trajectory import JointRange
    from exo_pneumatic.control.trajectory import MotionLimits
    from exo_pneumatic.ros.bringup import Stack
    from exo_pneumatic.session.scenario import Scenario

TAIL_S = 1.5
"""Time at the exercise's last waypoint before the patient moves against the robot, s."""

ROBOT_PHASE = 'robot'
"""The phase of the scenario the exercise is played in."""

DEEP = QoSProfile(depth=1000)


def load(path: str | os.PathLike[str], ranges: Mapping[str, JointRange] | None = None,
         limits: MotionLimits | None = None) -> exercise_file.Exercise:
    """
    Return the exercise of file ``path``, validated.

    Its mode is one of :data:`exo_pneumatic.control.exercise.EXERCISE_MODES`, all of which
    the drives have (``MODES``).

    :param path: the exercise file.
    :param ranges: the joints' ranges (default: the package defaults).
    :param limits: the drives' motion limits (default: the drives' defaults).
    :raises exo_pneumatic.control.exercise.ExerciseError: for a bad file.
    """
    return exercise_file.load_exercise(path, ranges, limits)


def make_player(context: Context | None, stack: Stack, scenario: Scenario,
                path: str | os.PathLike[str]) -> ExercisePlayer:
    """
    Load the exercise, fit it into ``scenario`` and return its :class:`ExercisePlayer`.

    Validated against the ranges and motion limits of ``stack``'s trajectory follower.

    :param context: the rclpy context.
    :param stack: the :class:`exo_pneumatic.ros.bringup.Stack`.
    :param scenario: the session's scenario, changed in place (:func:`fit_exercise`).
    :param path: the exercise file.
    :raises ValueError: for a bad file or an exercise joint not run.
    """
    ranges = exercise_file.default_ranges()
    ranges.update(stack.follower.ranges)
    exercise = load(path, ranges, stack.follower.limits)
    start_s, _ = fit_exercise(scenario, exercise)
    return ExercisePlayer(context, exercise, start_s, scenario.duration_s)


def fit_exercise(scenario: Scenario, exercise: exercise_file.Exercise) -> tuple[float, float]:
    """
    Play ``exercise`` in the scenario's robot phase: change ``scenario`` in place.

    :param scenario: the :class:`~exo_pneumatic.session.scenario.Scenario`.
    :param exercise: the :class:`~exo_pneumatic.control.exercise.Exercise`.
    :returns: ``(start_s, end_s)``, the exercise's start and end in session time, s.
    :raises ValueError: when an exercise joint is not run, or there is no robot phase.
    """
    missing = [name for name in exercise.joints if name not in scenario.joints]
    if missing:
        raise ValueError('the exercise moves {}, not run in this session (joints run: {}); '
                         'choose the arm with --arms'.format(', '.join(missing),
                                                             ', '.join(scenario.joints)))
    index = [p[0] for p in scenario.phases].index(ROBOT_PHASE)
    name, _, start, end = scenario.phases[index]
    # the patient's motion against the robot, as long as without the exercise
    against = end - scenario.reach_end_s
    exercise_start = start + scenario.switch_window_s
    exercise_end = exercise_start + exercise.duration_s
    new_end = exercise_end + TAIL_S + against
    shift = new_end - end

    def moved(time_s: float) -> float:
        return time_s + shift if time_s >= end - 1e-9 else time_s

    phases = []
    for i, (phase, mode, phase_start, phase_end) in enumerate(scenario.phases):
        if i == index:
            phases.append((phase, exercise.mode, phase_start, new_end))
        else:
            phases.append((phase, mode, moved(phase_start), moved(phase_end)))
    scenario.phases = phases
    scenario.mode_requests = [(t, exercise.mode if t == start else mode)
                              for t, mode in ((moved(t), m) for t, m in scenario.mode_requests)]
    motion = []
    for segment_start, segment_end, mode in scenario.motion:
        if start <= segment_start < end:
            # the patient against the robot: after the exercise, up to the same switch window
            motion.append((new_end - against, new_end - (end - segment_end), exercise.mode))
        else:
            motion.append((moved(segment_start), moved(segment_end), mode))
    scenario.motion = motion
    # the reach and back are replaced by the exercise
    scenario.commands = [(moved(t), c) for t, c in scenario.commands
                         if not start <= t < end]
    scenario.reach_start_s = exercise_start
    scenario.reach_end_s = exercise_end + TAIL_S
    scenario.duration_s += shift
    return exercise_start, exercise_end


def trajectory_message(exercise: exercise_file.Exercise) -> JointTrajectory:
    """Return the whole exercise, repetitions unrolled, as a ``JointTrajectory`` (at rest)."""
    times, positions = exercise.points()
    message = JointTrajectory(joint_names=list(exercise.joints))
    for time_s, row in zip(times, positions):
        seconds, nanoseconds = divmod(int(round(time_s * 1e9)), 1_000_000_000)
        message.points.append(JointTrajectoryPoint(
            positions=[float(v) for v in row], velocities=[0.0] * len(row),
            time_from_start=Duration(sec=seconds, nanosec=nanoseconds)))
    return message


class ExercisePlayer(Node):
    """
    Send the exercise to the trajectory follower at its start; record its tracking.

    :param context: the rclpy context.
    :param exercise: the :class:`~exo_pneumatic.control.exercise.Exercise`.
    :param start_s: session time to send it at, s (from :func:`fit_exercise`).
    :param duration_s: the session's length, s (the rows recorded).
    :param rate_hz: the plant's cycle rate, Hz.
    """

    def __init__(self, context: Context | None, exercise: exercise_file.Exercise,
                 start_s: float, duration_s: float, rate_hz: float = 200.0) -> None:
        super().__init__('session_exercise', context=context)
        self.exercise = exercise
        self.start_s = float(start_s)
        self.end_s = self.start_s + exercise.duration_s
        self.rate_hz = rate_hz
        self.sent_at_s: float | None = None
        rows = int(math.ceil(duration_s * rate_hz)) + 2
        m = len(exercise.joints)
        self.time_s = np.arange(rows) / rate_hz
        self.position_rad = np.full((rows, m), np.nan)
        self.command_rad = np.full((rows, m), np.nan)
        self.commands_heard = 0
        self._command = np.full(m, np.nan)
        self._index = {name: j for j, name in enumerate(exercise.joints)}
        self._pub = self.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY,
                                          COMMAND_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states, DEEP)
        self.create_subscription(JointState, topics.JOINT_COMMAND, self._on_command, DEEP)
        self.mode: str | None = None
        self.create_subscription(String, topics.MODE, self._on_mode, LATCHED_QOS)

    def _on_mode(self, msg: String) -> None:
        self.mode = msg.data

    def _on_command(self, msg: JointState) -> None:
        for name, position in zip(msg.name, msg.position):
            j = self._index.get(name)
            if j is not None:
                self._command[j] = position
                self.commands_heard += 1

    def _on_joint_states(self, msg: JointState) -> None:
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        k = int(round(t * self.rate_hz))
        if not 0 <= k < self.time_s.size:
            return
        names = list(msg.name)
        for name, j in self._index.items():
            if name in names:
                self.position_rad[k, j] = msg.position[names.index(name)]
        self.command_rad[k] = self._command
        # the follower refuses a trajectory before the exercise's mode is active
        due = t + 1e-9 >= self.start_s and self.mode == self.exercise.mode
        if self.sent_at_s is None and due:
            self._pub.publish(trajectory_message(self.exercise))
            self.sent_at_s = t

    def summary(self) -> dict[str, Any]:
        """
        Return the exercise and its tracking per joint (plain data, for summary.json).

        Per joint, over the exercise and :data:`TAIL_S` after it: ``tracking_rms_rad`` and
        ``tracking_max_rad`` of the follower's command minus the position;
        ``waypoint_error_max_rad``, the largest distance from a waypoint at its arrival time;
        ``final_error_rad`` from the last waypoint at the end of the tail; the positions
        reached (``min_rad``, ``max_rad``).  ``played`` is False when the follower sent no
        command (it refused the exercise: its log says why).
        """
        ex = self.exercise
        data = exercise_file.summary_dict(ex)
        data.update({'start_s': self.start_s, 'end_s': self.end_s, 'tail_s': TAIL_S,
                     'sent_at_s': self.sent_at_s, 'played': self.commands_heard > 0,
                     'joints': {}})
        if self.sent_at_s is None:
            data['played'] = False
            return data
        origin = self.sent_at_s
        end = origin + ex.duration_s + TAIL_S
        window = (self.time_s >= origin - 1e-9) & (self.time_s <= end + 1e-9)
        arrivals, at = ex.arrivals()
        rows = np.round((arrivals + origin) * self.rate_hz).astype(int)
        last = int(round(end * self.rate_hz))
        per_joint: dict[str, dict[str, float | None]] = {}
        for name, j in self._index.items():
            q = self.position_rad[window, j]
            error = self.command_rad[window, j] - q
            error = error[np.isfinite(error)]
            reached = self.position_rad[rows[rows < self.time_s.size], j]
            waypoint_error = np.abs(reached - at[:reached.size, j])
            final = self.position_rad[min(last, self.time_s.size - 1), j]
            finite_q = q[np.isfinite(q)]
            per_joint[name] = {
                'tracking_rms_rad': _f(np.sqrt(np.mean(error ** 2)) if error.size else None),
                'tracking_max_rad': _f(np.max(np.abs(error)) if error.size else None),
                'waypoint_error_max_rad': _f(np.nanmax(waypoint_error)
                                             if np.isfinite(waypoint_error).any() else None),
                'final_error_rad': _f(abs(final - at[-1, j])),
                'min_rad': _f(np.min(finite_q) if finite_q.size else None),
                'max_rad': _f(np.max(finite_q) if finite_q.size else None),
            }
        data['joints'] = per_joint
        return data


def _f(value: float | None, digits: int = 5) -> float | None:
    """Return a JSON-safe rounded float (None for NaN, inf or None)."""
    if value is None or not math.isfinite(float(value)):
        return None
    return round(float(value), digits)


def format_exercise(data: Mapping[str, Any]) -> str:
    """Return the summary lines of the exercise (:meth:`ExercisePlayer.summary`)."""
    lines = ['exercise {!r} ({}, {} x {:g} s, from {:.2f} s){}'.format(
        data['name'], data['mode'], data['repetitions'],
        data['duration_s'] / data['repetitions'], data['start_s'],
        '' if data['played'] else ': NOT PLAYED (refused by the trajectory follower, see '
        'its log)')]
    if data['joints']:
        lines.append('  {:<10} {:>12} {:>12} {:>14} {:>10}'.format(
            'joint', 'rms rad', 'max rad', 'waypoint rad', 'final rad'))
    for name, entry in data['joints'].items():
        cells = [entry[key] for key in ('tracking_rms_rad', 'tracking_max_rad',
                                        'waypoint_error_max_rad', 'final_error_rad')]
        lines.append('  {:<10} {:>12} {:>12} {:>14} {:>10}'.format(name, *(
            '-' if value is None else '{:.4f}'.format(value) for value in cells)))
    return '\n'.join(lines)
