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

Run: ``ros2 run exo_pneumatic joint_drive --ros-args -p joint:=right_j5
--params-file install/exo_pneumatic/share/exo_pneumatic/config/exo_pneumatic.yaml``.
"""

import dataclasses
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from exo_pneumatic import cdr
from exo_pneumatic import diagnostics
from exo_pneumatic import raw_topics
from exo_pneumatic import spinning
from exo_pneumatic import topics
from exo_pneumatic import valves
from exo_pneumatic.drive_control import DriveController
from exo_pneumatic.drive_control import DriveSettings
from exo_pneumatic.drive_control import MODES
from exo_pneumatic.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.fault_monitor import FaultConfig
from exo_pneumatic.fault_monitor import FaultMonitor
from exo_pneumatic.fault_monitor import supervised_step
from exo_pneumatic.flood_guard import GuardedSubscription
from exo_pneumatic.joints import JOINT_NAMES
from exo_pneumatic.joints import validate_joint_name
from exo_pneumatic.params import declare
from exo_pneumatic.params import declare_geometry
from exo_pneumatic.params import declare_joint
from exo_pneumatic.qos import COMMAND_QOS
from exo_pneumatic.qos import LATCHED_QOS
from exo_pneumatic.qos import SENSOR_QOS
from exo_pneumatic.qos import STATE_QOS
from exo_pneumatic.rejections import RejectionLog
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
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

# parameter -> (DriveSettings field, default, description, low, high)
TUNING = {
    'vacuum_floor_pa': ('p_floor_pa', 5e3, 'lowest line pressure ever commanded, Pa abs',
                        0.0, 99e3),
    'supply_ceiling_pa': ('p_ceil_pa', 600e3, 'highest line pressure ever commanded, Pa abs',
                          101e3, 1.0e6),
    'tolerance_pa': ('tolerance_pa', 1.5e3, 'a closed line further than this is re-trimmed, Pa',
                     100.0, 50e3),
    'patient_stiffness_nm_per_rad': ('patient_stiffness_nm_per_rad', 0.0,
                                     'stiffness asked for in patient_in_charge (0 = least)',
                                     0.0, 100.0),
    'robot_stiffness_nm_per_rad': ('robot_stiffness_nm_per_rad', 15.0,
                                   'stiffness asked for in robot_in_charge, N m/rad',
                                   0.0, 100.0),
    'robot_damping_nms_per_rad': ('robot_damping_nms_per_rad', 0.0,
                                  'damping added in robot_in_charge, N m s/rad', 0.0, 20.0),
    'follow_threshold_rad': ('follow_threshold_rad', 0.1,
                             'patient_in_charge re-traps beyond this deviation, rad', 0.005, 1.0),
    'max_torque_step_nm': ('max_torque_step_nm', 0.5,
                           'bound on the reference torque change per cycle, N m', 0.01, 5.0),
    'ramp_rate_pa_s': ('ramp_rate_pa_s', 100e3, 'rate of a line reference change, Pa/s',
                       1e3, 5e6),
    'robot_max_velocity_rad_s': ('robot_max_velocity_rad_s', 0.6,
                                 'speed of the robot_in_charge set position, rad/s', 0.01, 5.0),
    'robot_max_acceleration_rad_s2': ('robot_max_acceleration_rad_s2', 2.0,
                                      'the robot set position decelerates into its goal at '
                                      'this rate, rad/s^2 (0 = no ramp)', 0.0, 100.0),
    'slow_zone_rad': ('slow_zone_rad', 0.15,
                      'robot_in_charge slows within this distance of the range ends, rad',
                      0.0, 1.0),
}


VALVE_MESSAGES = {(a, b): cdr.pack_uint8_array((a, b))
                  for a in valves.VALVE_NAMES for b in valves.VALVE_NAMES}
"""The serialised valve command of every pair of codes."""


class JointDrive(Node):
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
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: when the joint or the parameters are invalid.
    """

    def __init__(self, node_name='joint_drive', joint='', composed=False, clock=None,
                 **kwargs):
        super().__init__(node_name, **kwargs)
        self.joint = declare(self, 'joint', joint,
                             'the joint this drive runs: left_j1 ... right_j6', read_only=True)
        validate_joint_name(self.joint)
        geometry = declare_geometry(self)
        self.spec = declare_joint(self, self.joint, fields=(
            'lower_rad', 'upper_rad', 'stroke_centre_rad', 'set_position_rad', 'mass_kg',
            'com_m', 'horizontal_rad'))
        self.control_rate_hz = declare(self, 'control_rate_hz', 200.0,
                                       'control rate, Hz (one cycle per joint state sample at '
                                       'most this often)', 1.0, 2000.0, read_only=True)
        self.stale_timeout_s = declare(self, 'stale_timeout_s', 0.025,
                                       'inputs older than this put the drive in its safe '
                                       'state, s (default 5 periods at 200 Hz)', 0.002, 10.0)
        self.aux_divider = declare(self, 'aux_publish_divider', 10,
                                   'publish pressure targets, set position and tracking '
                                   'error every N cycles', 1, 1000)
        self.valve_keepalive_s = declare(
            self, 'valve_keepalive_s', 0.04,
            'valve commands are published when they change and at least this often, s '
            '(0 = every cycle, as a lockstep plant needs; keep it below the valve timeout of '
            'the plant or driver, 0.1 s)', 0.0, 1.0)
        initial_mode = declare(self, 'initial_mode', PATIENT_IN_CHARGE,
                               'mode until /exo/mode says otherwise', read_only=True)
        tuning = {}
        for name, (field, default, text, low, high) in TUNING.items():
            tuning[field] = declare(self, name, default, text, low, high)
        self._tuning = dict(tuning)
        self.settings = DriveSettings(geometry=geometry,
                                      control_period_s=1.0 / self.control_rate_hz, **tuning)
        self.controller = DriveController(self.spec, self.settings, mode=initial_mode)
        defaults = FaultConfig()
        self.monitor = FaultMonitor(self.spec, self.settings, FaultConfig(**{
            field.name: declare(self, 'fault_monitor.' + field.name,
                                getattr(defaults, field.name),
                                'fault detection threshold (docs/reliability.md)',
                                read_only=True)
            for field in dataclasses.fields(FaultConfig)}))
        self.mode_received = False
        self.diagnostics_period_s = declare(
            self, 'diagnostics_period_s', 1.0, 'period of the /diagnostics status, s (node clock)',
            0.05, 60.0, read_only=True)
        self.rejections = RejectionLog(self.get_logger().warning)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        j = self.joint
        self._pub_valves = self.create_publisher(UInt8MultiArray, topics.joint_topic(j, 'valves'),
                                                 COMMAND_QOS)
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
        self.joint_states = None
        if not composed:
            decode = raw_topics.joint_state_decoder()
            self.joint_states = GuardedSubscription(
                self, JointState, topics.JOINT_STATES,
                lambda data: self.handle_joint_states(
                    raw_topics.decode(decode, data, self.rejections, 'joint_states')),
                SENSOR_QOS, self.rejections, 'joint_states')
        for line in (0, 1):
            self.create_subscription(
                FluidPressure, topics.joint_topic(j, PRESSURE_TOPICS[line]),
                lambda data, line=line: self._on_pressure_data(line, data), SENSOR_QOS,
                raw=True)
        self.create_subscription(String, topics.MODE, self._on_mode, LATCHED_QOS)
        for mode in MODES:
            self.create_subscription(
                JointState, topics.stiffness_targets(mode),
                lambda msg, mode=mode: self._on_stiffness_targets(mode, msg), LATCHED_QOS)
        self.create_subscription(JointState, topics.JOINT_COMMAND, self._on_command, COMMAND_QOS)

        # line -> (pressure Pa or None when invalid, node-clock receive time s)
        self._pressure = [(None, None), (None, None)]
        self._pressure_problem = [None, None]
        self._last_js_time = None
        self._last_cycle_stamp = None
        self._cycle = 0
        self._state = None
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
        self._publish_state('hold: waiting for /joint_states and pressures')
        self._watchdog = (None if composed else
                          self.create_timer(self.stale_timeout_s / 2.0, self.check_watchdog))
        self._diagnostics_timer = (None if composed else self.create_timer(
            self.diagnostics_period_s, self.publish_diagnostics))

    # -- parameters ---------------------------------------------------------------------------

    def _on_set_parameters(self, params):
        tuning = dict(self._tuning)
        for param in params:
            if param.name in TUNING:
                tuning[TUNING[param.name][0]] = param.value
            elif param.name in ('stale_timeout_s', 'valve_keepalive_s'):
                continue
        try:
            settings = DriveSettings(geometry=self.settings.geometry,
                                     control_period_s=self.settings.control_period_s, **tuning)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._tuning = tuning
        self.settings = settings
        self.controller.settings = settings
        self.monitor.settings = settings
        for mode, field in (('patient_in_charge', 'patient_stiffness_nm_per_rad'),
                            ('robot_in_charge', 'robot_stiffness_nm_per_rad')):
            self.controller.stiffness_targets[mode] = tuning[field]
        for param in params:
            if param.name == 'stale_timeout_s':
                self.stale_timeout_s = param.value
            elif param.name == 'valve_keepalive_s':
                self.valve_keepalive_s = param.value
        return SetParametersResult(successful=True)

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
        self._last_js_time = now
        stamp = msg.stamp_s or now
        if (self._last_cycle_stamp is not None
                and 0.0 <= stamp - self._last_cycle_stamp < 0.9 / self.control_rate_hz):
            return
        self._last_cycle_stamp = stamp
        problem = self._input_problem(now)
        if problem is not None:
            self._enter_hold(problem)
            return
        pa, pb = self._pressure[0][0], self._pressure[1][0]
        out, fault = supervised_step(self.controller, self.monitor, stamp, position, velocity,
                                     pa, pb)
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

    def _input_problem(self, now):
        for line in (0, 1):
            value, received = self._pressure[line]
            name = PRESSURE_TOPICS[line]
            if received is None:
                return 'no {} yet'.format(name)
            if value is None:
                return self._pressure_problem[line] or '{} invalid'.format(name)
            if now - received > self.stale_timeout_s:
                return '{} stale'.format(name)
        return None

    def _on_mode(self, msg):
        try:
            self.controller.set_mode(msg.data)
        except ValueError as error:
            self.rejections.reject('mode: unknown mode', str(error))
            return
        self.mode_received = True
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
        if now - self._last_js_time > self.stale_timeout_s:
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
    def state(self):
        """
        Return the drive state last published on ``drive_state``.

        ``ok: <mode>``, ``degraded: <mode>`` (a line lost), either followed by `` (<faults>)``
        while a fault is active, or ``hold: <reason>`` (``hold: fault: ...`` for a fault).
        """
        return self._state

    def destroy_node(self):
        """Destroy the ``/joint_states`` subscription's companion node (if any), then this node."""
        if getattr(self, 'joint_states', None) is not None:
            self.joint_states.destroy()
        super().destroy_node()

    def safe_stop(self, ack_timeout_s=0.5):
        """
        Command both valves closed (the safe state) before the node goes away.

        :param ack_timeout_s: wait at most this long for reliable subscribers (the plant) to
            acknowledge the command, so that a process exiting next does not lose it, s.
        """
        self.controller.hold()
        self._publish_valves(valves.CLOSED, valves.CLOSED, force=True)
        self._publish_state('hold: drive stopped')
        self._pub_valves.wait_for_all_acked(Duration(seconds=ack_timeout_s))


def main(args=None):
    """Run one joint drive (``ros2 run exo_pneumatic joint_drive --ros-args -p joint:=...``)."""
    return spinning.run_node('joint_drive', JointDrive, args=args, on_stop=JointDrive.safe_stop)
