"""
``joint_drive``: one joint's pneumatic drive as a ROS 2 node.

A thin wrapper around :class:`exo_pneumatic.drive_control.DriveController`: it validates what
arrives, runs one control cycle per ``/joint_states`` sample (at most ``control_rate_hz``), and
publishes the effort and stiffness of every cycle, and the valve command whenever it changes
and at least every ``valve_keepalive_s``.  The per-cycle topics are published and taken as
serialised bytes (:mod:`exo_pneumatic.cdr`): the same standard messages on the wire, at half
the cost of rclpy message objects.  Any stale or invalid input
puts the drive in its safe state (both valves closed: the trapped air holds the torque and the
stiffness of that moment; venting would drop the arm), publishes the reason on
``/exo/<joint>/drive_state``, and it resumes bumplessly once the inputs are good again.
A :class:`~exo_pneumatic.fault_monitor.FaultMonitor` checks every cycle (leaks, stuck valves,
lost supply or vacuum, sensor faults: hold, degrade or compensate, latched until
``/exo/<joint>/reset_faults``), and ``/diagnostics`` carries the status about once a second
(docs/reliability.md).

A managed (lifecycle) node: unconfigured and inactive mean valves closed and ``drive_state``
``hold: inactive``; ``activate`` resynchronises to the measured pressures (bumpless: an old
reference is never resumed) and starts control; ``deactivate``, ``cleanup``, errors and
``shutdown`` close the valves.  With ``autostart`` (default true) the drive configures and
activates itself; with ``autostart:=false`` it waits for a lifecycle manager
(``ros2 lifecycle set /right_j5_drive activate``).

The parameters (names, defaults, ranges, and what a set changes) are
:mod:`exo_pneumatic.ros.drive_params`; this module is the node's wiring and its cycle.

Run: ``ros2 run exo_pneumatic joint_drive --ros-args -p joint:=right_j5
--params-file install/exo_pneumatic/share/exo_pneumatic/config/exo_pneumatic.yaml``.
"""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import supervised_step
from exo_pneumatic.model import valve_codes as valves
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros import authority
from exo_pneumatic.ros import cdr
from exo_pneumatic.ros import diagnostics
from exo_pneumatic.ros import raw_topics
from exo_pneumatic.ros import spinning
from exo_pneumatic.ros import topics
from exo_pneumatic.ros.drive_params import DriveParameters
from exo_pneumatic.ros.flood_guard import GuardedSubscription
from exo_pneumatic.ros.flood_guard import without_events
from exo_pneumatic.ros.qos import COMMAND_QOS
from exo_pneumatic.ros.qos import LATCHED_QOS
from exo_pneumatic.ros.qos import SENSOR_QOS
from exo_pneumatic.ros.qos import STATE_QOS
from exo_pneumatic.ros.rejections import RejectionLog
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode
from rclpy.lifecycle import LifecycleState
from rclpy.lifecycle import TransitionCallbackReturn
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray
from std_srvs.srv import Trigger

SENSOR_MAX_PA = 2e6
"""Highest pressure a line sensor may plausibly report, Pa absolute."""

PRESSURE_TOPICS = ('pressure_a', 'pressure_b')
"""The leaf names of a joint's two pressure topics, line a then line b."""

HOLD_LOG_PERIOD_S = 5.0
"""A hold reason is logged at most this often (``drive_state`` carries every change), s."""

INTERLEAVE_WINDOW_S = 1.0
"""Two breaks of the ``/joint_states`` stamps within this wall time: two sources, not a
restart; the drive holds until the stamps have run in order this long, s."""

STAMP_BACK_TOLERANCE_S = 1e-6
"""A stamp earlier than the last by more than this breaks the stream, s."""

NO_EFFECT_FAULTS = frozenset(('frozen', 'no_response', 'supply_lost', 'vacuum_lost'))
"""Fault kinds that a plant not yet applying the valve commands looks like."""

LINK_ATTEMPTS = 5
"""Starts without any response to the valve commands before such a fault latches."""

LINK_RETRY_S = 0.3
"""Hold this long (drive clock) between two such starts, s."""

LINK_CONFIRM_PA = 2e3
"""A line moving this far while the drive runs confirms that its commands are applied, Pa."""

VALVE_MESSAGES = {(a, b): cdr.pack_uint8_array((a, b))
                  for a in valves.VALVE_NAMES for b in valves.VALVE_NAMES}
"""The serialised valve command of every pair of codes."""


class JointDrive(LifecycleNode):
    """
    The drive of one joint.

    :param node_name: node name (default ``joint_drive``; bringup uses ``<joint>_drive``).
    :param joint: joint name, overriding the ``joint`` parameter's default.
    :param composed: True when an owner in the same process (:class:`exo_pneumatic.bringup.
        Stack`) feeds it ``/joint_states`` (:meth:`handle_joint_states`) and runs its watchdog
        (:meth:`check_watchdog`) and diagnostics (:meth:`publish_diagnostics`): one
        subscription and two timers per process instead of one and two per drive.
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

    def __init__(self, node_name='joint_drive', joint='', composed=False, clock=None,
                 wall_watchdog=True, **kwargs):
        super().__init__(node_name, **kwargs)
        # The schema (drive_params) sets the attributes its tables name: control_rate_hz,
        # stale_timeout_s, aux_divider, valve_keepalive_s, initial_mode, diagnostics_period_s,
        # valve_link_settle_s, graph_check_period_s, autostart; a set updates the writable
        # ones and the settings.
        self.parameters = DriveParameters(self, joint)
        self.joint = self.parameters.joint
        self.spec = self.parameters.spec
        self.settings = self.parameters.settings
        self.controller = DriveController(self.spec, self.settings, mode=self.initial_mode)
        self.monitor = FaultMonitor(self.spec, self.settings, self.parameters.fault_config)
        self.mode_received = False
        self.rejections = RejectionLog(self.get_logger().warning)
        self.add_on_set_parameters_callback(self.parameters.validate)
        self.add_post_set_parameters_callback(self.parameters.apply)

        j = self.joint
        # Graph state first: the matched events below may fire while subscribing.
        self._valve_subscribers = 0
        self._link_up_s = None
        self._graph_problem = None
        self._shared_problem = None
        self._valves_topic = topics.joint_topic(j, 'valves')
        self._pub_valves = self.create_publisher(
            UInt8MultiArray, self._valves_topic, COMMAND_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self._on_valves_matched))
        self._pub_effort = self.create_publisher(Float64, topics.joint_topic(j, 'effort'),
                                                 STATE_QOS)
        self._pub_stiffness = self.create_publisher(
            Float64, topics.joint_topic(j, 'stiffness'), STATE_QOS)
        self._pub_targets = self.create_publisher(
            Float64MultiArray, topics.joint_topic(j, 'pressure_targets'), STATE_QOS)
        self._pub_set_position = self.create_publisher(
            Float64, topics.joint_topic(j, 'set_position'), STATE_QOS)
        self._pub_tracking = self.create_publisher(
            Float64, topics.joint_topic(j, 'tracking_error'), STATE_QOS)
        self._pub_state = self.create_publisher(String, topics.joint_topic(j, 'drive_state'),
                                                LATCHED_QOS)
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                      STATE_QOS)
        self.create_service(Trigger, topics.joint_topic(j, 'reset_faults'), self._on_reset)

        self.composed = composed
        graph_events = SubscriptionEventCallbacks(matched=lambda info: self.check_graph())
        self.joint_states = None
        if not composed:
            decode = raw_topics.joint_state_decoder()
            self.joint_states = GuardedSubscription(
                self, JointState, topics.JOINT_STATES,
                lambda data: self.handle_joint_states(
                    raw_topics.decode(decode, data, self.rejections, 'joint_states')),
                SENSOR_QOS, self.rejections, 'joint_states')
        self._pressure_topics = [topics.joint_topic(j, leaf) for leaf in PRESSURE_TOPICS]
        for line in (0, 1):
            self.create_subscription(
                FluidPressure, self._pressure_topics[line],
                lambda data, line=line: self._on_pressure_data(line, data), SENSOR_QOS,
                raw=True, event_callbacks=graph_events)
        self._mode_subscription = self._subscribe_mode()
        self.stopped = False
        self.create_subscription(Bool, topics.STOPPED, self._on_stopped, LATCHED_QOS)
        for mode in MODES:
            self.create_subscription(
                JointState, topics.stiffness_targets(mode),
                lambda msg, mode=mode: self._on_stiffness_targets(mode, msg), LATCHED_QOS)
        self.create_subscription(JointState, topics.JOINT_COMMAND, self._on_command, COMMAND_QOS)

        # line -> (pressure Pa or None when invalid, node-clock receive time s)
        self._pressure = [(None, None), (None, None)]
        self._pressure_problem = [None, None]
        self._last_js_time = None
        self._last_js_wall = None
        self._pressure_wall = [None, None]
        self.wall_watchdog = wall_watchdog
        self._last_cycle_stamp = None
        self._stamped = None
        self._stream_break_wall = -math.inf
        self._stream_conflict = None
        self._link_confirmed = False
        self._link_failures = 0
        self._link_retry_at = None
        self._link_start_pressures = None
        self.restarts_seen = 0
        self._cycle = 0
        self._state = None
        self._stopped_for_good = False  # command_safe_state ran: the process is going away
        self.last_output = None
        self.cycles = 0
        self.joint_states_received = 0
        if clock is None and self.get_parameter('use_sim_time').value:
            clock = self.get_clock()
        self._stale_clock = clock
        self.last_valves = None
        self._valves_sent_s = -math.inf
        self.valve_messages = 0
        self._names_seen = None
        self._hold_logged = {}
        # The drives of a stack publish their aux topics in different cycles.
        self._aux_phase = JOINT_NAMES.index(self.joint) % self.aux_divider
        self._index_seen = None
        self.active = False
        self._inactive_reason = 'inactive'
        self._publish_state('hold: inactive' if not self.autostart
                            else 'hold: waiting for /joint_states and pressures')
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
        if self.autostart:
            self.trigger_configure()
            self.trigger_activate()

    # -- lifecycle ----------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Configure: everything is built at construction; the drive stays inactive."""
        self.active = False  # its valves are closed: it has opened none since it was built
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start control, resynchronised to the measured pressures at the next sample."""
        self.restart_source('activated')
        self.active = True
        if not self._state.startswith('hold: waiting'):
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

    def _deactivate(self, reason):
        self.active = False
        self._inactive_reason = reason
        self._enter_hold(reason)

    # -- inputs -------------------------------------------------------------------------------

    def _now_s(self):
        # Monotonic wall time, or simulated time (then a paused simulation does not look like
        # a sensor dropout).  rclpy's clock costs ~7 % of a 200 Hz cycle: only when needed.
        if self._stale_clock is not None:
            return self._stale_clock.now().nanoseconds * 1e-9
        return time.monotonic()

    def _on_pressure_data(self, line, data):
        name = PRESSURE_TOPICS[line]
        sample = raw_topics.decode(raw_topics.decode_fluid_pressure, data, self.rejections, name)
        if sample is None:
            self._pressure_problem[line] = '{} undecodable'.format(name)
            self._pressure[line] = (None, self._now_s())
            self._pressure_wall[line] = time.monotonic()
        else:
            self.on_pressure(line, sample[2])

    def on_pressure(self, line, value):
        """
        Take one line pressure sample (what a ``pressure_a`` / ``pressure_b`` message carries).

        :param line: 0 for line a, 1 for line b.
        :param value: the pressure, Pa absolute (validated here).
        """
        if not 0.0 <= value <= SENSOR_MAX_PA:  # False for NaN too
            self._reject_pressure(line, value)
        else:
            self._pressure_problem[line] = None
            self._pressure[line] = (value, self._now_s())
            self._pressure_wall[line] = time.monotonic()

    def _reject_pressure(self, line, value):
        name = PRESSURE_TOPICS[line]
        if not math.isfinite(value):
            self._pressure_problem[line] = '{} not finite'.format(name)
            self.rejections.reject('{}: non-finite pressure'.format(name), repr(value))
        else:
            self._pressure_problem[line] = '{} out of range ({:.0f} Pa)'.format(name, value)
            self.rejections.reject('{}: pressure outside [0, {:.0f}] Pa'.format(
                name, SENSOR_MAX_PA), '{:.1f} Pa'.format(value))
        self._pressure[line] = (None, self._now_s())
        self._pressure_wall[line] = time.monotonic()

    def _joint_index(self, msg, what):
        """Return the index of this joint in ``msg.name``, or None (rejected or absent)."""
        try:
            index = msg.name.index(self.joint)
        except ValueError:
            return None
        if msg.name.count(self.joint) > 1:
            self.rejections.reject('{}: duplicate joint name'.format(what), self.joint)
            return None
        return index

    def handle_joint_states(self, msg):
        """
        Run a control cycle for one ``/joint_states`` sample.

        :param msg: a :class:`exo_pneumatic.cdr.JointStateView` (None: an undecodable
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
        n = len(msg.name)
        if len(msg.position) != n or (msg.velocity and len(msg.velocity) != n):
            self.rejections.reject('joint_states: array lengths do not match names',
                                   'names {}, positions {}, velocities {}'.format(
                                       n, len(msg.position), len(msg.velocity)))
            self._enter_hold('joint_states malformed')
            return
        position = msg.position[index]
        velocity = msg.velocity[index] if msg.velocity else 0.0
        if not (math.isfinite(position) and math.isfinite(velocity)):
            self.rejections.reject('joint_states: non-finite position or velocity',
                                   '{!r}, {!r}'.format(position, velocity))
            self._enter_hold('joint_states not finite')
            return
        now = self._now_s()
        wall = time.monotonic()
        self._last_js_time = now
        self._last_js_wall = wall
        # An unstamped source (stamp 0) is timed by its arrival on the drive's clock; the
        # stamps of one source never mix with arrival times.
        stamped = msg.stamp_s > 0.0
        stamp = msg.stamp_s if stamped else now
        last = self._last_cycle_stamp
        if last is not None:
            if stamped != self._stamped:
                self._stream_break('stamped and unstamped samples', wall)
            elif stamp < last - STAMP_BACK_TOLERANCE_S:
                self._stream_break('stamps went back {:.3f} s'.format(last - stamp), wall)
            elif stamp - last < 0.9 / self.control_rate_hz:
                return
        self._last_cycle_stamp = stamp
        self._stamped = stamped
        problem = self._input_problem(now, wall)
        if problem is not None:
            self._enter_hold(problem)
            return
        pa, pb = self._pressure[0][0], self._pressure[1][0]
        out, fault = supervised_step(self.controller, self.monitor, stamp, position, velocity,
                                     pa, pb)
        if not self._link_confirmed:
            if self._no_effect_fault():
                # Until a command has shown in the pressures, a line that does not answer
                # may be a plant or driver that does not take the commands yet.
                self._link_failed(now)
                return
            if out is not None:
                self._confirm_link(pa, pb)
        if out is None:
            self._enter_hold('fault: ' + fault)
            return
        self.last_output = out
        self.cycles += 1
        self._publish_valves(out.valve_a, out.valve_b, now)
        self._pub_effort.publish(cdr.pack_float64(out.effort_nm))
        self._pub_stiffness.publish(cdr.pack_float64(out.stiffness_nm_per_rad))
        self._cycle += 1
        if (self._cycle + self._aux_phase) % self.aux_divider == 0:
            self._pub_targets.publish(Float64MultiArray(data=[out.target_pa_pa, out.target_pb_pa]))
            self._pub_set_position.publish(Float64(data=out.set_position_rad))
            if not math.isnan(out.tracking_error_rad):
                self._pub_tracking.publish(Float64(data=out.tracking_error_rad))
        self._publish_state(self._running_state())

    def _running_state(self):
        if self.controller.lost_lines:
            state = 'degraded: ' + self.controller.mode
        else:
            state = 'ok: ' + self.controller.mode
        summary = self.monitor.summary() if self.monitor.faults else ''
        return state + ' ({})'.format(summary) if summary else state

    def _input_problem(self, now, wall):
        """Return why the drive may not act on this sample (None: it may), in hold words."""
        if not self.active:
            return self._inactive_reason
        if self.stopped:
            return 'stopped'
        if self._stream_conflict is not None:
            if wall - self._stream_break_wall < INTERLEAVE_WINDOW_S:
                return self._stream_conflict
            self.get_logger().info('joint_states from one source again')
            self._stream_conflict = None
        problem = self._graph_problem or self._shared_problem
        if problem is not None:
            return problem
        if now == 0.0 and self._stale_clock is not None:
            return 'no /clock'  # use_sim_time, and simulated time has not started
        for line in (0, 1):
            value, received = self._pressure[line]
            name = PRESSURE_TOPICS[line]
            if received is None:
                return 'no {} yet'.format(name)
            if value is None:
                return self._pressure_problem[line] or '{} invalid'.format(name)
            if now - received > self.stale_timeout_s or (
                    self.wall_watchdog and wall - self._pressure_wall[line]
                    > self.stale_timeout_s):
                return '{} stale'.format(name)
        if self._valve_subscribers == 0:
            return 'nobody takes {} (plant or hardware driver not up)'.format(
                self._valves_topic)
        if self._link_up_s is None:
            self._link_up_s = now
        if now - self._link_up_s < self.valve_link_settle_s:
            return 'valve link settling'
        if self._link_retry_at is not None:
            if now < self._link_retry_at:
                return 'no response to the valve commands yet (retrying)'
            self._link_retry_at = None
        return None

    # -- the sources: restarts, second publishers, the valve link -----------------------------

    def _stream_break(self, what, wall):
        """Handle broken stamps: a restarted source, or (twice within a window) two sources."""
        if wall - self._stream_break_wall < INTERLEAVE_WINDOW_S:
            if self._stream_conflict is None:
                self.get_logger().warning(
                    'joint_states from two sources ({}); holding until one is left'.format(what))
            self._stream_conflict = 'conflict: joint_states from two sources ({})'.format(what)
        else:
            self.restart_source('joint_states restarted ({})'.format(what))
        self._stream_break_wall = wall

    def restart_source(self, why):
        """
        Treat the plant or hardware driver as new: resynchronise, never fault on the change.

        The reference is dropped (the next cycle re-traps at the measured pressures), the
        fault monitor forgets its last sample, and the valve link must show again that the
        commands are applied before a no-response fault can latch.
        """
        self.restarts_seen += 1
        self.controller.hold()
        self.monitor.interrupt()
        self._link_confirmed = False
        self._link_failures = 0
        self._link_start_pressures = None
        self.get_logger().info('{}: resynchronising'.format(why))

    def _no_effect_fault(self):
        faults = self.monitor.faults.values()
        return bool(faults) and all(f.kind in NO_EFFECT_FAULTS for f in faults)

    def _link_failed(self, now):
        """Retry a start that saw no effect of its commands; latch only when that persists."""
        self._link_failures += 1
        if self._link_failures >= LINK_ATTEMPTS:
            # As often as this, the commands must be arriving: the fault is real and stays.
            self._link_confirmed = True
            reason = self.monitor.hold_reason
            if reason is not None:
                self._enter_hold('fault: ' + reason)
            return
        self.monitor.reset()
        self.controller.set_lost_lines(())
        self._link_retry_at = now + LINK_RETRY_S
        self._link_start_pressures = None
        self._enter_hold('no response to the valve commands yet (retrying)')

    def _confirm_link(self, pa, pb):
        start = self._link_start_pressures
        if start is None:
            self._link_start_pressures = (pa, pb)
        elif abs(pa - start[0]) > LINK_CONFIRM_PA or abs(pb - start[1]) > LINK_CONFIRM_PA:
            self._link_confirmed = True
            self._link_failures = 0

    def _on_valves_matched(self, info):
        count = info.current_count
        if count and not self._valve_subscribers:
            self._link_up_s = None  # set at the next sample, on the drive's clock
        elif not count and self._valve_subscribers:
            self.restart_source('nobody takes the valve commands any more')
        self._valve_subscribers = count

    def check_graph(self, check_shared=False):
        """
        Look for a second publisher of this drive's topics (see :mod:`exo_pneumatic.authority`).

        :param check_shared: check ``/joint_states`` and ``/exo/mode`` too (a drive on its
            own; in a stack the fanout checks them once, :meth:`set_shared_problem`).
        """
        problem = (authority.conflict(self, self._valves_topic, own=True)
                   or authority.conflict(self, self._pressure_topics[0], same_name_is_ghost=True)
                   or authority.conflict(self, self._pressure_topics[1], same_name_is_ghost=True))
        if check_shared:
            self.set_shared_problem(shared_conflict(self))
        self._set_graph_problem(problem)

    def set_shared_problem(self, problem):
        """Set (or clear, None) a conflict on a topic the drives share."""
        if problem != self._shared_problem:
            if problem is None and topics.MODE in self._shared_problem:
                # The mode may have come from the publisher that left: subscribing anew
                # delivers the latched mode of the one that stays.
                self.destroy_subscription(self._mode_subscription)
                self._mode_subscription = self._subscribe_mode()
            self._shared_problem = problem
            self._announce_conflict(problem)

    def _subscribe_mode(self):
        # Destroyed and made anew while spinning: no event handler (see flood_guard).
        return self.create_subscription(String, topics.MODE, self._on_mode, LATCHED_QOS,
                                        event_callbacks=without_events())

    def _set_graph_problem(self, problem):
        if problem != self._graph_problem:
            self._graph_problem = problem
            self._announce_conflict(problem)

    def _announce_conflict(self, problem):
        if problem is not None:
            self.get_logger().error(problem + ' -- holding (valves closed)')
            self._enter_hold(problem)
        else:
            self.get_logger().info('one publisher per topic again')

    def _on_stopped(self, msg):
        if bool(msg.data) != self.stopped:
            self.stopped = bool(msg.data)
            if self.stopped:
                self._enter_hold('stopped')  # at once, not at the next sample
            else:
                self.get_logger().info('resumed: resynchronising to the measured pressures')

    def _on_mode(self, msg):
        previous = self.controller.mode if self.mode_received else None
        try:
            self.controller.set_mode(msg.data)
        except ValueError as error:
            self.rejections.reject('mode: unknown mode', str(error))
            return
        self.mode_received = True
        if msg.data != previous:  # a re-asserted mode is no news
            self.get_logger().info('mode: {}'.format(msg.data))

    def _on_stiffness_targets(self, mode, msg):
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

    def _on_command(self, msg):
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

    def check_watchdog(self):
        """Put the drive in its safe state if ``/joint_states`` has gone stale."""
        if self._last_js_time is None:
            return
        now = self._now_s()
        if now - self._last_js_time > self.stale_timeout_s or (
                self.wall_watchdog
                and time.monotonic() - self._last_js_wall > self.stale_timeout_s):
            self._enter_hold('joint_states stale')

    # -- outputs ------------------------------------------------------------------------------

    def _publish_valves(self, code_a, code_b, now=None, force=False):
        """Publish a valve command if it changed or the keep-alive period has passed."""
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
        if (force or codes != self.last_valves
                or not now - self._valves_sent_s < self.valve_keepalive_s):
            self._pub_valves.publish(message)
            self._valves_sent_s = now
            self.valve_messages += 1
        self.last_valves = codes

    def _enter_hold(self, reason):
        self.controller.hold()
        # The valves may have been open until now: the next sample starts a new comparison.
        self.monitor.interrupt()
        self.monitor.commanded(valves.CLOSED, valves.CLOSED)
        self._publish_valves(valves.CLOSED, valves.CLOSED)
        self._publish_state('hold: ' + reason)

    def _on_reset(self, request, response):
        summary = self.monitor.summary()
        self.monitor.reset()
        self.controller.set_lost_lines(())
        self.controller.hold()
        response.success = True
        response.message = 'cleared: {}'.format(summary) if summary else 'no faults'
        self.get_logger().info('faults reset ({})'.format(response.message))
        return response

    def publish_diagnostics(self):
        """Publish this joint's ``DiagnosticStatus`` on ``/diagnostics``."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [diagnostics.drive_status(self)]
        self._pub_diagnostics.publish(msg)

    def _publish_state(self, state):
        if self._stopped_for_good:
            return  # 'hold: drive stopped' is the last word, whatever the ack wait still runs
        if state != self._state:
            self._state = state
            self._pub_state.publish(String(data=state))
            if state.startswith('hold: waiting') or state == 'hold: drive stopped':
                self.get_logger().info('safe state (valves closed): ' + state[6:])
            elif state.startswith('hold'):
                # Input flickering between two faults (a NaN sample, then the watchdog's
                # stale) would log every few ms: each reason at most every 5 s.
                now = time.monotonic()
                if now - self._hold_logged.get(state, -math.inf) >= HOLD_LOG_PERIOD_S:
                    self._hold_logged[state] = now
                    self.get_logger().warning('safe state (valves closed): ' + state[6:])

    @property
    def pressures_pa(self):
        """Return the last valid pressure of lines a and b, Pa (None: none, or invalid)."""
        return self._pressure[0][0], self._pressure[1][0]

    @property
    def state(self):
        """
        Return the drive state last published on ``drive_state``.

        ``ok: <mode>``, ``degraded: <mode>`` (a line lost), either followed by `` (<faults>)``
        while a fault is active, or ``hold: <reason>`` (``hold: fault: ...`` for a fault).
        """
        return self._state

    def command_safe_state(self):
        """Command both valves closed (the safe state) before the node goes away."""
        self.controller.hold()
        self._publish_valves(valves.CLOSED, valves.CLOSED, force=True)
        self._publish_state('hold: drive stopped')
        # The ack wait that follows still runs callbacks (a stack spins its executor for the
        # plant's acknowledgements): no sample, watchdog or fault may reopen a valve or
        # publish another state.
        self._stopped_for_good = True

    def wait_valves_acked(self, timeout_s):
        """
        Wait up to ``timeout_s`` for every reliable subscriber to acknowledge the valves.

        :returns: True when all have.
        """
        return self._pub_valves.wait_for_all_acked(Duration(seconds=max(timeout_s, 0.0)))

    def destroy_node(self):
        """Destroy the ``/joint_states`` subscription's companion node (if any), then this node."""
        if getattr(self, 'joint_states', None) is not None:
            self.joint_states.destroy()
        # rclpy 7.1.6's LifecycleNode never releases its state machine, which holds the node
        # handle: the destroyed node would stay in the graph (a later bringup would take it
        # for a running stack) until the process exits.
        self._state_machine.destroy_when_not_in_use()
        super().destroy_node()

    def safe_stop(self, ack_timeout_s=0.5):
        """
        Command both valves closed and wait (bounded) until the plant has them.

        :param ack_timeout_s: wait at most this long for reliable subscribers (the plant) to
            acknowledge the command, so that a process exiting next does not lose it, s.
        """
        self.command_safe_state()
        self.wait_valves_acked(ack_timeout_s)


def shared_conflict(node):
    """Return a conflict on ``/joint_states`` or ``/exo/mode`` that ``node`` sees, or None."""
    return (authority.conflict(node, topics.JOINT_STATES, same_name_is_ghost=True)
            or authority.conflict(node, topics.MODE))


def _help_factory(context):
    return JointDrive(joint='right_j5', context=context)


def main(args=None):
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
