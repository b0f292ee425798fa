"""
``joint_drive``: one joint's pneumatic drive as a ROS 2 node.

A thin node around the drive's ROS-free parts: :class:`~exo_pneumatic.control.drive_inputs.
DriveInputs` checks, pairs and times what arrives, :class:`~exo_pneumatic.control.
drive_control.DriveController` runs one control cycle per ``/joint_states`` sample (at most
``control_rate_hz``), and its :class:`~exo_pneumatic.control.fault_monitor.FaultMonitor`
checks every sample (leaks, stuck valves, lost supply or vacuum, sensor faults: hold, degrade
or compensate, latched until ``/exo/<joint>/reset_faults``) by the valve state in force at the
plant, which its :class:`~exo_pneumatic.control.command_path.CommandPath` knows from the
plant's echo (``/exo/valve_states``) or measures from the pressure response.  The node
publishes the effort and stiffness of every cycle, the valve command whenever it changes (and
in the next cycles, at least every ``valve_keepalive_s``, and at once where the plant's echo
shows it lost: :class:`~exo_pneumatic.control.valve_sender.ValveSender`), and
``/diagnostics`` about once a second (docs/reliability.md).  The per-cycle topics are
published and taken as serialised bytes (:mod:`exo_pneumatic.wire.cdr`).  Any stale or invalid
input puts the drive in its safe state (both valves closed: the trapped air holds the torque
and the stiffness of that moment; venting would drop the arm), publishes the reason on
``/exo/<joint>/drive_state``, and it resumes bumplessly once the inputs are good again.

A managed (lifecycle) node: unconfigured and inactive mean valves closed and ``drive_state``
``hold: inactive``; ``activate`` resynchronises to the measured pressures (bumpless: an old
reference is never resumed) and starts control; ``deactivate``, ``cleanup``, errors and
``shutdown`` close the valves.  With ``autostart`` (default true) the drive configures and
activates itself; with ``autostart:=false`` it waits for a lifecycle manager
(``ros2 lifecycle set /right_j5_drive activate``).

The parameters (names, defaults, ranges, and what a set changes) are
:mod:`exo_pneumatic.ros.drive_parameters`; this module is the node's wiring and its cycle.

Run: ``ros2 run exo_pneumatic joint_drive --ros-args -p joint:=right_j5
--params-file install/exo_pneumatic/share/exo_pneumatic/config/exo_pneumatic.yaml``.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import re
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveOutput
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_cycle import drive_cycle
from exo_pneumatic.control.drive_cycle import hold_drive
from exo_pneumatic.control.drive_inputs import DriveInputs
from exo_pneumatic.control.drive_inputs import InputSettings
from exo_pneumatic.control.drive_inputs import PRESSURE_NAMES
from exo_pneumatic.control.drive_inputs import Sample
from exo_pneumatic.control.fault_monitor import ERROR
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.valve_sender import renewal_due
from exo_pneumatic.control.valve_sender import ValveSender
from exo_pneumatic.model import valve_codes as valves
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros import diagnostics
from exo_pneumatic.ros.drive_parameters import DriveParameters
from exo_pneumatic.runtime import authority
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import raw_topics
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.flood_guard import GuardedSubscription
from exo_pneumatic.runtime.flood_guard import without_events
from exo_pneumatic.runtime.qos import subscriber_qos
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from exo_pneumatic.wire.cdr import JointStateView
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.event_handler import QoSPublisherMatchedInfo
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode
from rclpy.lifecycle import LifecycleState
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String
from std_srvs.srv import Trigger

PRESSURE_TOPICS = ('pressure_a', 'pressure_b')
"""The leaf names of a joint's two pressure topics, line a then line b."""

HOLD_LOG_PERIOD_S = 5.0
"""A hold reason is logged at most this often (``drive_state`` carries every change), s."""
HOLD_REPORT_MIN_S = 0.1
"""A hold at least this long is logged when it ends, with its length and first reason, s
(shorter ones are the flicker the throttle above is for)."""

VALVE_MESSAGES = {(a, b): cdr.pack_uint8_array((a, b))
                  for a in valves.VALVE_NAMES for b in valves.VALVE_NAMES}
"""The serialised valve command of every pair of codes."""

FINAL_VALVE_COPIES = 3
"""The closed valves of a stopping drive are sent this many times (best-effort takers)."""


class JointDrive(LifecycleNode):
    """
    The drive of one joint.

    :param node_name: node name (default ``joint_drive``; bringup uses ``<joint>_drive``).
    :param joint: joint name, overriding the ``joint`` parameter's default.
    :param composed: True when an owner in the same process (:class:`exo_pneumatic.ros.
        bringup.Stack`) feeds it ``/joint_states`` (:meth:`handle_joint_states`) and
        ``/exo/valve_states`` (:meth:`handle_valve_states`) and runs its watchdog
        (:meth:`check_watchdog`) and diagnostics (:meth:`publish_diagnostics`): one
        subscription each and two timers per process instead of per drive.
    :param clock: an :class:`rclpy.clock.Clock` to judge input staleness by (default: the
        node's ROS clock under ``use_sim_time``, else the monotonic clock); a composed
        lockstep stack passes one simulated clock for all its drives.
    :param wall_watchdog: judge input staleness on the monotonic clock too (default True:
        a plant killed under a drive stops ``/clock`` as well, and simulated time would stand
        still); only a drive stepped in one process with its plant, which cannot die alone,
        passes False.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: when the joint or the parameters are invalid.
    """

    def __init__(self, node_name: str = 'joint_drive', joint: str = '', composed: bool = False,
                 clock: Clock | None = None, wall_watchdog: bool = True,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        # The schema (drive_parameters) sets the attributes its tables name: control_rate_hz,
        # stale_timeout_s, aux_divider, valve_keepalive_s, initial_mode, diagnostics_period_s,
        # valve_link_settle_s, graph_check_period_s, autostart; a set updates the writable
        # ones and the settings.
        self.control_rate_hz: float
        self.stale_timeout_s: float
        self.aux_divider: int
        self.valve_keepalive_s: float
        self.initial_mode: str
        self.diagnostics_period_s: float
        self.valve_link_settle_s: float
        self.graph_check_period_s: float
        self.autostart: bool
        self.parameters = DriveParameters(self, joint)
        self.joint = self.parameters.joint
        self.spec = self.parameters.spec
        self.settings = self.parameters.settings
        self.controller = DriveController(self.spec, self.settings, mode=self.initial_mode)
        self.monitor = FaultMonitor(self.spec, self.settings, self.parameters.fault_config)
        self.controller.command_path = self.monitor.path
        self.mode_received = False
        self.rejections = RejectionLog(self.get_logger().warning)
        self.add_on_set_parameters_callback(self.parameters.validate)
        self.add_post_set_parameters_callback(self.parameters.apply)

        j = self.joint
        self._valves_topic = topics.joint_topic(j, 'valves')
        if clock is None and self.get_parameter('use_sim_time').value:
            clock = self.get_clock()
        self._stale_clock = clock
        self.wall_watchdog = wall_watchdog
        # Input state first: the matched events below may fire while subscribing.
        self.inputs = DriveInputs(self._input_settings(), self._valves_topic)
        self.inputs.uses_sim_time = clock is not None
        self._create_publishers()
        self.composed = composed
        self._create_subscriptions(composed)
        self._init_cycle_state()
        self._publish_state('hold: inactive' if not self.autostart
                            else 'hold: waiting for /joint_states and pressures')
        self._create_timers(composed)
        if self.autostart:
            self.trigger_configure()
            self.trigger_activate()

    def _create_publishers(self) -> None:
        """Create the drive's publishers and its reset service."""
        j = self.joint
        # The three hot-path publishers are public: a probe (a benchmark, a test) may wrap one
        # to count or time what the drive sends.
        self.valves_publisher = endpoints.publisher(
            self, contract.VALVES, joint=j,
            event_callbacks=PublisherEventCallbacks(matched=self._on_valves_matched))
        self.effort_publisher = endpoints.publisher(self, contract.EFFORT, joint=j)
        self.stiffness_publisher = endpoints.publisher(self, contract.STIFFNESS, joint=j)
        self._pub_targets = endpoints.publisher(self, contract.PRESSURE_TARGETS, joint=j)
        self._pub_set_position = endpoints.publisher(self, contract.SET_POSITION, joint=j)
        self._pub_tracking = endpoints.publisher(self, contract.TRACKING_ERROR, joint=j)
        self._pub_state = endpoints.publisher(self, contract.DRIVE_STATE, joint=j)
        self._pub_diagnostics = endpoints.publisher(self, contract.DIAGNOSTICS)
        self.create_service(Trigger, topics.joint_topic(j, 'reset_faults'), self._on_reset)

    def _create_subscriptions(self, composed: bool) -> None:
        """Subscribe the drive's inputs (the shared ones only when not composed)."""
        j = self.joint
        graph_events = SubscriptionEventCallbacks(matched=lambda info: self.check_graph())
        self.joint_states: GuardedSubscription | None = None
        self.valve_states: GuardedSubscription | None = None
        if not composed:
            decode = raw_topics.joint_state_decoder()
            self.joint_states = GuardedSubscription(
                self, endpoints.message_type(contract.JOINT_STATES), contract.JOINT_STATES.name(),
                lambda data: self.handle_joint_states(
                    raw_topics.decode(decode, data, self.rejections, 'joint_states')),
                subscriber_qos(contract.JOINT_STATES), self.rejections, 'joint_states')
            echo_decode = raw_topics.valve_state_decoder()
            self.valve_states = GuardedSubscription(
                self, endpoints.message_type(contract.VALVE_STATES), contract.VALVE_STATES.name(),
                lambda data: self.handle_valve_states(
                    raw_topics.decode(echo_decode, data, self.rejections, 'valve_states')),
                subscriber_qos(contract.VALVE_STATES), self.rejections, 'valve_states')
        self._pressure_topics = [topics.joint_topic(j, leaf) for leaf in PRESSURE_TOPICS]
        for line, entry in enumerate((contract.PRESSURE_A, contract.PRESSURE_B)):
            endpoints.subscription(self, entry, self._pressure_callback(line), joint=j,
                                   raw=True, event_callbacks=graph_events)
        self._mode_subscription = self._subscribe_mode()
        endpoints.subscription(self, contract.STOPPED, self._on_stopped)
        for mode in MODES:
            endpoints.subscription(self, contract.STIFFNESS_TARGETS,
                                   self._stiffness_callback(mode), mode=mode)
        endpoints.subscription(self, contract.JOINT_COMMAND, self._on_command)

    def _init_cycle_state(self) -> None:
        """Set what the cycles, the valve link and the logs keep between samples."""
        self._cycle = 0
        self._state: str | None = None
        self._stopped_for_good = False  # command_safe_state ran: the process is going away
        self.last_output: DriveOutput | None = None
        self.last_stamp_s: float | None = None
        """The stamp of the newest sample a cycle ran on, s."""
        self.cycles = 0
        self.joint_states_received = 0
        self.valve_sender = ValveSender(self.valve_keepalive_s)
        self._names_seen: tuple[str, ...] | None = None
        self._index_seen: int | None = None
        self._hold_logged: dict[str, float] = {}
        self._hold_began: tuple[float, str] | None = None  # (monotonic s, first reason)
        self._faults_logged = 0  # the monitor's event_count already logged
        self._servo_note: str | None = None
        self._servo_text: str | None = None
        # The drives of a stack publish their aux topics in different cycles.
        self._aux_phase = JOINT_NAMES.index(self.joint) % self.aux_divider

    def _create_timers(self, composed: bool) -> None:
        """Create the watchdog, graph and diagnostics timers (none when composed)."""
        # Steady clock: under use_sim_time a node-clock timer would stop with /clock, exactly
        # when the watchdog is needed.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = (None if composed else self.create_timer(
            self.stale_timeout_s / 2.0, self.check_watchdog, clock=steady))
        self._graph_timer = (None if composed else self.create_timer(
            self.graph_check_period_s, lambda: self.check_graph(check_shared=True),
            clock=steady))
        self._diagnostics_timer = (None if composed else self.create_timer(
            self.diagnostics_period_s, self.publish_diagnostics))

    def _input_settings(self) -> InputSettings:
        return InputSettings(control_rate_hz=self.control_rate_hz,
                             stale_timeout_s=self.stale_timeout_s,
                             valve_link_settle_s=self.valve_link_settle_s,
                             wall_watchdog=self.wall_watchdog)

    def parameters_changed(self) -> None:
        """Take the writable cycle parameters that were set (called by the parameters)."""
        self.inputs.settings = self._input_settings()

    # -- lifecycle ----------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Configure: everything is built at construction; the drive stays inactive."""
        self.inputs.active = False  # its valves are closed: it has opened none since built
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start control, resynchronised to the measured pressures at the next sample."""
        self.restart_source('activated')
        self.inputs.active = True
        if not (self._state or '').startswith('hold: waiting'):
            self._publish_state('hold: activating: waiting for fresh inputs')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop control: valves closed, ``hold: inactive``."""
        self._deactivate('inactive')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Back to unconfigured: valves closed, faults forgotten."""
        self._deactivate('inactive')
        self.monitor.reset()
        self.controller.set_lost_lines(())
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Shut down: valves closed for good."""
        self._deactivate('drive stopped')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Handle an error in a transition: valves closed, back to unconfigured."""
        self._deactivate('inactive')
        return TransitionCallbackReturn.SUCCESS

    def _deactivate(self, reason: str) -> None:
        self.inputs.active = False
        self.inputs.inactive_reason = reason
        self._enter_hold(reason)

    @property
    def active(self) -> bool:
        """Return whether the lifecycle state is active."""
        return self.inputs.active

    @property
    def stopped(self) -> bool:
        """Return True while ``/exo/stop`` holds the drive."""
        return self.inputs.stopped

    # -- inputs -------------------------------------------------------------------------------

    def _now_s(self) -> float:
        # Monotonic wall time, or simulated time (then a paused simulation does not look like
        # a sensor dropout).  rclpy's clock costs ~7 % of a 200 Hz cycle: only when needed.
        if self._stale_clock is not None:
            return self._stale_clock.now().nanoseconds * 1e-9
        return time.monotonic()

    def _pressure_callback(self, line: int) -> Callable[[bytes], None]:
        return lambda data: self._on_pressure_data(line, data)

    def _stiffness_callback(self, mode: str) -> Callable[[JointState], None]:
        return lambda msg: self._on_stiffness_targets(mode, msg)

    def _on_pressure_data(self, line: int, data: bytes) -> None:
        sample = raw_topics.decode(raw_topics.decode_fluid_pressure, data, self.rejections,
                                   PRESSURE_NAMES[line])
        if sample is None:
            self.inputs.pressure_undecodable(line, self._now_s(), time.monotonic())
            return
        sec, nanosec, value, variance = sample
        self.on_pressure(line, value, sec + nanosec * 1e-9, variance)

    def on_pressure(self, line: int, value: float, stamp_s: float = 0.0,
                    variance_pa2: float = 0.0) -> None:
        """
        Take one line pressure sample (what a ``pressure_a`` / ``pressure_b`` message carries).

        :param line: 0 for line a, 1 for line b.
        :param value: the pressure, Pa absolute (validated here).
        :param stamp_s: its stamp, s (0: unstamped).
        :param variance_pa2: the variance the sensor states, Pa^2 (the monitor's noise prior
            until it has measured the noise).
        """
        cause = self.inputs.pressure(line, value, stamp_s, self._now_s(), time.monotonic())
        if cause is not None:
            self.rejections.reject(cause, repr(value) if not math.isfinite(value)
                                   else '{:.1f} Pa'.format(value))
        else:
            self.monitor.set_sensor(line, variance_pa2)

    def _joint_index(self, msg: Any, what: str) -> int | None:
        """Return the index of this joint in ``msg.name``, or None (rejected or absent)."""
        try:
            index = list(msg.name).index(self.joint)
        except ValueError:
            return None
        if list(msg.name).count(self.joint) > 1:
            self.rejections.reject('{}: duplicate joint name'.format(what), self.joint)
            return None
        return index

    def handle_valve_states(self, states: tuple[int, int, dict[str, Any]] | None) -> None:
        """
        Take the plant's or driver's echo of the applied valves (``/exo/valve_states``).

        :param states: what :func:`exo_pneumatic.runtime.raw_topics.valve_state_decoder` makes of
            a message, ``(sec, nanosec, {joint: ((code_a, dwell_a_s), (code_b, dwell_b_s))})``
            (None: undecodable, already rejected); an echo without this joint is ignored.
        """
        if states is None:
            return
        sec, nanosec, lines = states
        mine = lines.get(self.joint)
        if mine is not None:
            (code_a, dwell_a), (code_b, dwell_b) = mine
            self.monitor.path.echo(sec + 1e-9 * nanosec, (code_a, code_b), (dwell_a, dwell_b))

    def handle_joint_states(self, msg: JointStateView | None) -> None:
        """
        Run a control cycle for one ``/joint_states`` sample.

        :param msg: a :class:`exo_pneumatic.wire.cdr.JointStateView` (None: an undecodable
            message, already rejected).
        """
        if msg is None:
            return
        self.joint_states_received += 1
        if msg.name is self._names_seen:
            # The decoder hands back the same names tuple while the names do not change.
            index = self._index_seen
        else:
            index = self._joint_index(msg, 'joint_states')
            if index is None:
                return
            self._names_seen, self._index_seen = msg.name, index
        assert index is not None
        n = len(msg.name)
        if len(msg.position) != n or (msg.velocity and len(msg.velocity) != n):
            self.rejections.reject('joint_states: array lengths do not match names',
                                   'names {}, positions {}, velocities {}'.format(
                                       n, len(msg.position), len(msg.velocity)))
            self._enter_hold('joint_states malformed')
            return
        position = msg.position[index]
        velocity = msg.velocity[index] if msg.velocity else 0.0
        now = self._now_s()
        verdict = self.inputs.joint_state(msg.stamp_s, position, velocity, now,
                                          time.monotonic())
        self._log_notes()
        if verdict.restart is not None:
            self.monitor.restart()  # a new time base: nothing judged on the old one goes on
            self._resynchronise(verdict.restart)
        if verdict.hold is not None:
            if verdict.hold == 'joint_states not finite':
                self.rejections.reject('joint_states: non-finite position or velocity',
                                       '{!r}, {!r}'.format(position, velocity))
            self._enter_hold(verdict.hold)
            return
        if verdict.sample is not None:
            self._run_cycle(verdict.sample, now)

    def _run_cycle(self, sample: Sample, now: float) -> None:
        result = drive_cycle(self.controller, self.monitor, self.inputs, sample, now)
        if self.monitor.event_count != self._faults_logged:
            self._log_faults()
        out = result.output
        if out is None:
            assert result.hold is not None
            self._enter_hold(result.hold)
            return
        self.last_output = out
        self.last_stamp_s = sample.stamp_s
        self.cycles += 1
        self._publish_valves(out.valve_a, out.valve_b, now, renew=renewal_due(
            (out.valve_a, out.valve_b), (sample.pa_pa, sample.pb_pa),
            self.controller.settings.geometry.p_atm_pa))
        self.effort_publisher.publish(cdr.pack_float64(out.effort_nm))
        self.stiffness_publisher.publish(cdr.pack_float64(out.stiffness_nm_per_rad))
        self._cycle += 1
        if (self._cycle + self._aux_phase) % self.aux_divider == 0:
            self._pub_targets.publish(Float64MultiArray(data=[out.target_pa_pa, out.target_pb_pa]))
            self._pub_set_position.publish(Float64(data=out.set_position_rad))
            if not math.isnan(out.tracking_error_rad):
                self._pub_tracking.publish(Float64(data=out.tracking_error_rad))
        self._note_servo()
        self._publish_state(self._running_state())

    def _note_servo(self) -> None:
        """Log once when the command path turns the patient_in_charge torque servo off or on."""
        blocked = self.controller.servo_blocked
        if blocked == self._servo_text:
            return  # the common case, every cycle: nothing changed
        self._servo_text = blocked
        # The reason without its figures: a bound that moves is no news.
        kind = None if blocked is None else re.split(r'[0-9]', blocked, maxsplit=1)[0]
        if kind == self._servo_note:
            return
        measured = self.monitor.path.estimate.measured
        if blocked is not None and measured:
            self.get_logger().warning('patient_in_charge torque servo off: ' + blocked)
        elif blocked is None and self._servo_note is not None and measured:
            self.get_logger().info('patient_in_charge torque servo on again: the command path '
                                   'serves it')
        self._servo_note = kind

    def _log_faults(self) -> None:
        """Log the faults the monitor found since the last call, with the command path."""
        count = self.monitor.event_count
        new = list(self.monitor.events)[-min(count - self._faults_logged,
                                             len(self.monitor.events)):]
        self._faults_logged = count
        path = self.monitor.path.estimate
        where = 'command path {}: {:.1f} .. {:.1f} ms'.format(
            path.source, 1e3 * path.low_s, 1e3 * path.high_s)
        for found in new:
            text = 'fault {} ({}): {} [{}]'.format(found.key, found.action, found.message, where)
            # rclpy keeps one severity per call site: one call for each
            if found.level >= ERROR:
                self.get_logger().error(text)
            else:
                self.get_logger().warning(text)

    def _log_notes(self) -> None:
        for level, text in self.inputs.notes:
            # rclpy keeps one severity per call site: one call for each
            if level == 'warning':
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        self.inputs.notes.clear()

    def _running_state(self) -> str:
        if self.controller.lost_lines:
            state = 'degraded: ' + self.controller.mode
        else:
            state = 'ok: ' + self.controller.mode
        summary = self.monitor.summary() if self.monitor.faults else ''
        return state + ' ({})'.format(summary) if summary else state

    # -- the sources: restarts, second publishers, the valve link -----------------------------

    def restart_source(self, why: str) -> None:
        """
        Treat the plant or hardware driver as new: resynchronise, never fault on the change.

        The reference is dropped (the next cycle re-traps at the measured pressures), the
        fault monitor forgets its last sample, and the valve link must show again that the
        commands are applied before a no-response fault can latch.
        """
        self.inputs.restart()
        self.monitor.restart()
        self._resynchronise(why)

    def _resynchronise(self, why: str) -> None:
        self.controller.hold()
        self.monitor.interrupt()
        self.get_logger().info('{}: resynchronising'.format(why))

    @property
    def restarts_seen(self) -> int:
        """Return how often the source was taken as new (restarts, activations)."""
        return self.inputs.restarts_seen

    def _on_valves_matched(self, info: QoSPublisherMatchedInfo) -> None:
        if self.inputs.valve_subscribers(info.current_count):
            self._resynchronise('nobody takes the valve commands any more')

    def check_graph(self, check_shared: bool = False) -> None:
        """
        Look for a second publisher of the drive's topics (:mod:`exo_pneumatic.runtime.authority`).

        :param check_shared: check ``/joint_states`` and ``/exo/mode`` too (a drive on its
            own; in a stack the fanout checks them once, :meth:`set_shared_problem`).
        """
        problem = (authority.conflict(self, self._valves_topic, own=True)
                   or authority.conflict(self, self._pressure_topics[0], same_name_is_ghost=True)
                   or authority.conflict(self, self._pressure_topics[1], same_name_is_ghost=True))
        if check_shared:
            self.set_shared_problem(shared_conflict(self))
        self._set_graph_problem(problem)

    def set_shared_problem(self, problem: str | None) -> None:
        """Set (or clear, None) a conflict on a topic the drives share."""
        previous = self.inputs.shared_problem
        if problem != previous:
            if problem is None and previous is not None and topics.MODE in previous:
                # The mode may have come from the publisher that left: subscribing anew
                # delivers the latched mode of the one that stays.
                self.destroy_subscription(self._mode_subscription)
                self._mode_subscription = self._subscribe_mode()
            self.inputs.shared_problem = problem
            self._announce_conflict(problem)

    def _subscribe_mode(self) -> Any:
        # Destroyed and made anew while spinning: no event handler (see flood_guard).
        return endpoints.subscription(self, contract.MODE, self._on_mode,
                                      event_callbacks=without_events())

    def _set_graph_problem(self, problem: str | None) -> None:
        if problem != self.inputs.graph_problem:
            self.inputs.graph_problem = problem
            self._announce_conflict(problem)

    def _announce_conflict(self, problem: str | None) -> None:
        if problem is not None:
            self.get_logger().error(problem + ' -- holding (valves closed)')
            self._enter_hold(problem)
        else:
            self.get_logger().info('one publisher per topic again')

    def _on_stopped(self, msg: Bool) -> None:
        if bool(msg.data) != self.inputs.stopped:
            self.inputs.stopped = bool(msg.data)
            if self.inputs.stopped:
                self._enter_hold('stopped')  # at once, not at the next sample
            else:
                self.get_logger().info('resumed: resynchronising to the measured pressures')

    def _on_mode(self, msg: String) -> None:
        previous = self.controller.mode if self.mode_received else None
        try:
            self.controller.set_mode(msg.data)
        except ValueError as error:
            self.rejections.reject('mode: unknown mode', str(error))
            return
        self.mode_received = True
        if msg.data != previous:  # a re-asserted mode is no news
            self.get_logger().info('mode: {}'.format(msg.data))

    def _on_stiffness_targets(self, mode: str, msg: JointState) -> None:
        index = self._joint_index(msg, 'stiffness_targets')
        if index is None:
            return
        if len(msg.effort) != len(msg.name):
            self.rejections.reject('stiffness_targets: effort length does not match names')
            return
        try:
            self.controller.set_stiffness_target(mode, msg.effort[index])
        except ValueError as error:
            self.rejections.reject('stiffness_targets: invalid stiffness', str(error))

    def _on_command(self, msg: JointState) -> None:
        index = self._joint_index(msg, 'joint_command')
        if index is None:
            return
        if len(msg.position) != len(msg.name):
            self.rejections.reject('joint_command: position length does not match names')
            return
        if self.controller.mode == PATIENT_IN_CHARGE:
            self.rejections.reject('joint_command: ignored in patient_in_charge')
            return
        requested = msg.position[index]
        try:
            clamped = self.controller.set_command(requested)
        except ValueError as error:
            self.rejections.reject('joint_command: invalid position', str(error))
            return
        if clamped != requested:
            self.rejections.reject('joint_command: clamped to the range of motion',
                                   '{:.3f} rad -> {:.3f} rad'.format(requested, clamped))

    def check_watchdog(self) -> None:
        """Put the drive in its safe state if ``/joint_states`` has gone stale."""
        if self.inputs.stale(self._now_s(), time.monotonic()):
            self._enter_hold('joint_states stale')

    # -- outputs ------------------------------------------------------------------------------

    def _publish_valves(self, code_a: int, code_b: int, now: float | None = None,
                        force: bool = False, renew: bool = False) -> None:
        """Publish a valve command if it changed, is a repeat or a pulse, or is kept alive."""
        codes = (code_a, code_b)
        # type() is int: True and 1.0 would find the entry of 1.
        message = (VALVE_MESSAGES.get(codes) if type(code_a) is int and type(code_b) is int
                   else None)
        if message is None:  # not two plain ints 0-3: validate_code says which is wrong
            codes = (valves.validate_code(code_a), valves.validate_code(code_b))
            message = VALVE_MESSAGES[codes]
        if self._stopped_for_good and codes != (valves.CLOSED, valves.CLOSED):
            return  # after the last command (closed) nothing may open a valve again
        if now is None:
            now = self._now_s()
        path = self.monitor.path
        self.valve_sender.keepalive_s = self.valve_keepalive_s  # a parameter set may change it
        if self.valve_sender.decide(codes, now, force, path.echo_contradicts(),
                                    path.estimate.high_s, renew):
            self.valves_publisher.publish(message)

    @property
    def last_valves(self) -> tuple[int, int] | None:
        """Return the valve codes of the last command (None before the first)."""
        return self.valve_sender.last_codes

    @property
    def valve_messages(self) -> int:
        """Return how many valve commands were sent."""
        return self.valve_sender.messages

    def _enter_hold(self, reason: str) -> None:
        hold_drive(self.controller, self.monitor)
        self._publish_valves(valves.CLOSED, valves.CLOSED)
        self._publish_state('hold: ' + reason)

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        summary = self.monitor.summary()
        self.monitor.reset()
        self.controller.set_lost_lines(())
        self.controller.hold()
        response.success = True
        response.message = 'cleared: {}'.format(summary) if summary else 'no faults'
        self.get_logger().info('faults reset ({})'.format(response.message))
        return response

    def publish_diagnostics(self) -> None:
        """Publish this joint's ``DiagnosticStatus`` on ``/diagnostics``."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [diagnostics.drive_status(self)]
        self._pub_diagnostics.publish(msg)

    def _publish_state(self, state: str) -> None:
        if self._stopped_for_good:
            return  # 'hold: drive stopped' is the last word, whatever the ack wait still runs
        if state != self._state:
            self._state = state
            self._pub_state.publish(String(data=state))
            now = time.monotonic()
            if state.startswith('hold'):
                if self._hold_began is None:
                    self._hold_began = (now, state[6:])
            elif self._hold_began is not None:
                began_s, reason = self._hold_began
                self._hold_began = None
                if now - began_s >= HOLD_REPORT_MIN_S:
                    self.get_logger().info('left the safe state after {:.2f} s ({})'.format(
                        now - began_s, reason))
            if state.startswith('hold: waiting') or state == 'hold: drive stopped':
                self.get_logger().info('safe state (valves closed): ' + state[6:])
            elif state.startswith('hold'):
                # Input flickering between two faults (a NaN sample, then the watchdog's
                # stale) would log every few ms: each reason at most every 5 s.
                if now - self._hold_logged.get(state, -math.inf) >= HOLD_LOG_PERIOD_S:
                    self._hold_logged[state] = now
                    self.get_logger().warning('safe state (valves closed): ' + state[6:])

    @property
    def pressures_pa(self) -> tuple[float | None, float | None]:
        """Return the last valid pressure of lines a and b, Pa (None: none, or invalid)."""
        return self.inputs.pressures_pa

    @property
    def state(self) -> str | None:
        """
        Return the drive state last published on ``drive_state``.

        ``ok: <mode>``, ``degraded: <mode>`` (a line lost), either followed by `` (<faults>)``
        while a fault is active, or ``hold: <reason>`` (``hold: fault: ...`` for a fault).
        """
        return self._state

    def command_safe_state(self) -> None:
        """Command both valves closed (the safe state) before the node goes away."""
        self.controller.hold()
        for _ in range(FINAL_VALVE_COPIES):
            self._publish_valves(valves.CLOSED, valves.CLOSED, force=True)
        self._publish_state('hold: drive stopped')
        # The ack wait that follows still runs callbacks (a stack spins its executor for the
        # plant's acknowledgements): no sample, watchdog or fault may reopen a valve or
        # publish another state.
        self._stopped_for_good = True

    def wait_valves_acked(self, timeout_s: float) -> bool:
        """
        Wait up to ``timeout_s`` for every reliable subscriber to acknowledge the valves.

        :returns: True when all have.
        """
        return self.valves_publisher.wait_for_all_acked(Duration(seconds=max(timeout_s, 0.0)))

    def destroy_node(self) -> None:
        """Destroy the guarded subscriptions' companion nodes (if any), then this node."""
        for name in ('joint_states', 'valve_states'):
            subscription = getattr(self, name, None)
            if subscription is not None:
                subscription.destroy()
        # rclpy 7.1.6's LifecycleNode never releases its state machine, which holds the node
        # handle: the destroyed node would stay in the graph (a later bringup would take it
        # for a running stack) until the process exits.
        self._state_machine.destroy_when_not_in_use()
        super().destroy_node()

    def safe_stop(self, ack_timeout_s: float = 0.5) -> None:
        """
        Command both valves closed and wait (bounded) until the plant has them.

        :param ack_timeout_s: wait at most this long for reliable subscribers (the plant) to
            acknowledge the command, so that a process exiting next does not lose it, s.
        """
        self.command_safe_state()
        self.wait_valves_acked(ack_timeout_s)


def shared_conflict(node: Node) -> str | None:
    """Return a conflict on ``/joint_states`` or ``/exo/mode`` that ``node`` sees, or None."""
    return (authority.conflict(node, topics.JOINT_STATES, same_name_is_ghost=True)
            or authority.conflict(node, topics.MODE))


def _help_factory(context: Context) -> JointDrive:
    return JointDrive(joint='right_j5', context=context)


def main(args: list[str] | None = None) -> int:
    """Run one joint drive (``ros2 run exo_pneumatic joint_drive --ros-args -p joint:=...``)."""
    return spinning.run_node(
        'joint_drive', JointDrive, args=args, on_stop=JointDrive.safe_stop,
        description='The pneumatic drive of one joint: takes /joint_states and its line '
                    'pressures, publishes its valve commands, effort and stiffness. Its '
                    'safe state is both valves closed. (Parameters shown for right_j5.)',
        example='ros2 run exo_pneumatic joint_drive --ros-args -p joint:=right_j5 '
                '--params-file install/exo_pneumatic/share/exo_pneumatic/config/'
                'exo_pneumatic.yaml',
        help_factory=_help_factory)
