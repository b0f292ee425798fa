"""
The session script: a node that plays the scenario on a stack and records what it says.

It plays a :class:`~exo_pneumatic.session.scenario.Scenario` into
:class:`~exo_pneumatic.session.data.SessionData`, driving the scenario only through the
package's topics, as a lab user would: mode requests on ``/exo/mode_request``, commands on
``/exo/joint_command`` (the assist phase's exercise every cycle), the patient on
``/exo/patient_target``; it records
``/joint_states``, the interaction torque, the mode and the per-joint pressures, stiffness
and set position.
"""

from __future__ import annotations

from collections.abc import Callable
import functools
import math
import time
from typing import TYPE_CHECKING

from builtin_interfaces.msg import Time
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.runtime.qos import COMMAND_QOS
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.session.data import SessionData
from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import topics
import numpy as np
import numpy.typing as npt
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import String

if TYPE_CHECKING:  # the annotation only
    from exo_pneumatic.session.scenario import Scenario

DEEP = QoSProfile(depth=1000)


def _stamp_s(stamp: Time) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class SessionScript(Node):
    """
    The session script: publishes the scenario's requests and records what the stack says.

    :param context: the rclpy context.
    :param scenario: the :class:`~exo_pneumatic.session.scenario.Scenario`.
    :param air_used_kg: optional callable returning the plant's air used per joint (kg).
    :param progress: callable taking one progress line (default ``print``).
    :param progress_period_s: simulated time between two progress lines, s.
    """

    def __init__(self, context: Context | None, scenario: Scenario,
                 air_used_kg: Callable[[], npt.ArrayLike] | None = None,
                 progress: Callable[[str], object] = print,
                 progress_period_s: float = 3.0) -> None:
        super().__init__('session_script', context=context)
        self.scenario = scenario
        self.joints = scenario.joints
        self.data = SessionData(self.joints, scenario.duration_s)
        self._index = {name: i for i, name in enumerate(self.joints)}
        self._air = air_used_kg
        self.air_at_phase_start: list[npt.NDArray[np.float64]] = []
        self._progress = progress
        self._progress_period_s = progress_period_s
        self._next_progress_s = progress_period_s
        self._wall_start = time.monotonic()
        self._cycles_at_progress = 0
        self._wall_at_progress = self._wall_start
        self.cycles = 0
        self.sim_time_s = 0.0
        self._row = 0
        self.mode: str | None = None
        self.mode_changes: list[tuple[float, str]] = []
        self._mode_code: dict[str | None, int] = {mode: i for i, mode in enumerate(MODES)}
        self._phase = -1
        self._requests = list(scenario.mode_requests)
        self._commands = list(scenario.commands)
        self._command = np.full(len(self.joints), np.nan)
        self._patient_on = False

        self._pub_request = self.create_publisher(String, topics.MODE_REQUEST, COMMAND_QOS)
        self._pub_command = self.create_publisher(JointState, topics.JOINT_COMMAND, COMMAND_QOS)
        self._pub_patient = self.create_publisher(JointState, topics.PATIENT_TARGET,
                                                  COMMAND_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states, DEEP)
        self.create_subscription(JointState, topics.INTERACTION_TORQUE, self._on_interaction,
                                 DEEP)
        self.create_subscription(String, topics.MODE, self._on_mode, LATCHED_QOS)
        # The per-joint streams (4 x 200 Hz per joint) are taken raw and parsed with struct:
        # far cheaper than building message objects.
        for i, name in enumerate(self.joints):
            for line, field in (('a', 'pressure_a_pa'), ('b', 'pressure_b_pa')):
                self.create_subscription(
                    FluidPressure, topics.joint_topic(name, 'pressure_' + line),
                    functools.partial(self._on_pressure, i, field), DEEP, raw=True)
            self.create_subscription(
                Float64, topics.joint_topic(name, 'stiffness'),
                functools.partial(self._on_stiffness, i), DEEP, raw=True)
            self.create_subscription(
                Float64, topics.joint_topic(name, 'set_position'),
                functools.partial(self._on_set_position, i), DEEP, raw=True)

    # -- recording ------------------------------------------------------------------------

    def _on_joint_states(self, msg: JointState) -> None:
        t = _stamp_s(msg.header.stamp)
        k = self.data.row(t)
        if k is None:
            return
        self.sim_time_s = t
        self._row = k
        d = self.data
        names = list(msg.name)
        for i, name in enumerate(self.joints):
            if name not in names:
                continue
            j = names.index(name)
            d.position_rad[k, i] = msg.position[j]
            if msg.velocity:
                d.velocity_rad_s[k, i] = msg.velocity[j]
            if msg.effort:
                d.effort_nm[k, i] = msg.effort[j]
        d.seen[k] = True
        d.mode[k] = self._mode_code.get(self.mode, -1)
        d.command_rad[k] = self._command
        self.cycles += 1
        self._run_script(t)
        d.patient_active[k] = self._patient_on
        if t + 1e-9 >= self._next_progress_s:
            self._report_progress(t)

    def _on_interaction(self, msg: JointState) -> None:
        k = self.data.row(_stamp_s(msg.header.stamp))
        if k is None:
            return
        names = list(msg.name)
        for i, name in enumerate(self.joints):
            if name in names and msg.effort:
                self.data.interaction_nm[k, i] = msg.effort[names.index(name)]

    def _on_pressure(self, i: int, field: str, data: bytes) -> None:
        sec, nanosec, value, _ = cdr.unpack_fluid_pressure(data)
        k = self.data.row(sec + 1e-9 * nanosec)
        if k is not None:
            getattr(self.data, field)[k, i] = value

    def _on_stiffness(self, i: int, data: bytes) -> None:
        self.data.stiffness_nm_per_rad[self._row, i] = cdr.unpack_float64(data)

    def _on_set_position(self, i: int, data: bytes) -> None:
        self.data.set_position_rad[self._row, i] = cdr.unpack_float64(data)
        self.data.set_position_sampled[self._row, i] = True

    def _on_mode(self, msg: String) -> None:
        if msg.data != self.mode:
            self.mode = msg.data
            self.mode_changes.append((self.sim_time_s, msg.data))

    # -- the script ---------------------------------------------------------------------------

    def _run_script(self, t: float) -> None:
        phase = self.scenario.phase_at(t)
        while self._phase < phase:
            self._phase += 1
            if self._air is not None:
                self.air_at_phase_start.append(np.array(self._air(), dtype=float))
        while self._requests and t + 1e-9 >= self._requests[0][0]:
            _, mode = self._requests.pop(0)
            self._pub_request.publish(String(data=mode))
            if mode == PATIENT_IN_CHARGE:
                self._command[:] = np.nan
        while self._commands and t + 1e-9 >= self._commands[0][0]:
            _, positions = self._commands.pop(0)
            names = list(positions)
            self._pub_command.publish(JointState(
                name=names, position=[float(positions[n]) for n in names]))
            for name in names:
                self._command[self._index[name]] = positions[name]
        exercise = self.scenario.exercise_reference(t)
        if exercise is not None:
            self._pub_command.publish(JointState(
                name=list(exercise), position=[float(v) for v in exercise.values()]))
            for name, value in exercise.items():
                self._command[self._index[name]] = value
        targets = self.scenario.patient_targets(t)
        if targets is not None:
            self._pub_patient.publish(JointState(
                name=list(targets), position=[float(v) for v in targets.values()]))
            self._patient_on = True
        elif self._patient_on:
            self._pub_patient.publish(JointState(
                name=list(self.scenario.moved), position=[math.nan] * len(self.scenario.moved)))
            self._patient_on = False

    def finish(self) -> None:
        """Record the air used at the end (closes the last phase)."""
        if self._air is not None:
            self.air_at_phase_start.append(np.array(self._air(), dtype=float))

    def _report_progress(self, t: float) -> None:
        now = time.monotonic()
        rate = (self.cycles - self._cycles_at_progress) / max(now - self._wall_at_progress, 1e-9)
        self._cycles_at_progress = self.cycles
        self._wall_at_progress = now
        name = self.scenario.phases[self.scenario.phase_at(t)][0]
        self._progress('session: t = {:6.1f} s sim  phase {:<9}  mode {:<17}  wall {:6.1f} s  '
                       '{:5.0f} cycles/s'.format(t, name, self.mode or '-',
                                                 now - self._wall_start, rate))
        while self._next_progress_s <= t + 1e-9:
            self._next_progress_s += self._progress_period_s

    @property
    def done(self) -> bool:
        """Return True once the scenario's simulated duration has been recorded."""
        return self.sim_time_s >= self.scenario.duration_s - 1e-9
