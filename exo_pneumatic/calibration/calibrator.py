"""
The calibration node: it holds joints at set points through the stack's own interfaces.

:class:`Calibrator` is a plain client of a running stack (the simulated plant or the
hardware, the drives and the mode manager): it switches to robot_in_charge with the mode
manager's service ``/exo/set_mode/robot_in_charge``, moves one joint at a time with
``/exo/joint_command``, and reads ``/joint_states`` (the angle), the joint's
``pressure_a`` / ``pressure_b`` (the static pneumatic torque, through
:func:`exo_pneumatic.model.chamber.torque_at_pressures_nm`), its ``set_position`` (the drive
has reached the command) and its ``drive_state``.  The settle detection and the fit are
:mod:`exo_pneumatic.control.gravity_calibration`'s.  It spins the executor it is given (its
own in ``calibrate``; the stack's in the tests), one thread, bounded waits.
"""

from collections.abc import Callable
from collections.abc import Mapping
import dataclasses
import functools
import math
import time
from typing import Any

from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.gravity_calibration import approach_sequence
from exo_pneumatic.control.gravity_calibration import CalibrationError
from exo_pneumatic.control.gravity_calibration import fit_gravity
from exo_pneumatic.control.gravity_calibration import GravityFit
from exo_pneumatic.control.gravity_calibration import RestSample
from exo_pneumatic.control.gravity_calibration import set_points
from exo_pneumatic.control.gravity_calibration import SettleConfig
from exo_pneumatic.control.gravity_calibration import SettleDetector
from exo_pneumatic.model.chamber import torque_at_pressures_nm
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.qos import COMMAND_QOS
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.runtime.qos import SENSOR_QOS
from exo_pneumatic.wire import topics
from rclpy.executors import Executor
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import String
from std_srvs.srv import Trigger

GRAPH_WAIT_S = 10.0
"""How long the calibrator waits for the graph (joint states, mode, service, drives), wall s."""

STREAM_GAP_S = 5.0
"""``/joint_states`` silent this long (wall s) during a wait: the graph is gone, an error."""

COMMAND_REPEAT_S = 0.5
"""A pending joint command is published again this often (measurement time), s."""

SET_POSITION_REACHED_RAD = 1e-4
"""The drive's set position counts as at the command within this distance, rad."""

TRANSIENT_HOLD_S = 2.0
"""A drive that holds on its inputs (stale, the valve link settling) resumes by itself: the
calibrator waits this long (measurement time) for it, restarting the set point's settle,
before it gives up, s.  A fault, a degradation or a conflict ends the calibration at once."""

TRANSIENT_HOLD_WORDS = ('stale', 'settling', 'retrying', 'waiting')
"""Hold reasons a drive leaves by itself: a busy PC or a lossy link, not a fault."""


def transient_hold(state: str) -> bool:
    """Return True if ``state`` is a hold the drive leaves by itself (see above)."""
    return (state.startswith('hold: ') and not state.startswith('hold: fault')
            and 'conflict' not in state and any(w in state for w in TRANSIENT_HOLD_WORDS))


@dataclasses.dataclass(frozen=True)
class CalibrationPlan:
    """
    What to do per joint.

    :param positions: set points per joint (>= 2).
    :param margin_rad: distance of the outer set points from the ends of the range, rad.
    :param approach_rad: each set point is approached from this far below and above, rad
        (at most a quarter of the joint's range).
    :param settle: the :class:`~exo_pneumatic.control.gravity_calibration.SettleConfig`.
    :param max_residual_nm: the largest RMS fit residual accepted, N m.
    :param graph_wait_s: how long to wait for the graph (joint states, mode, services, a
        drive's switch), wall s.
    """

    positions: int = 5
    margin_rad: float = 0.1
    approach_rad: float = 0.1
    settle: SettleConfig = SettleConfig()
    max_residual_nm: float = 0.1
    graph_wait_s: float = GRAPH_WAIT_S


@dataclasses.dataclass
class JointResult:
    """
    One joint's calibration: its samples, its fit, the time it took.

    :param joint: the joint name.
    :param samples: ``(set point, via, RestSample)`` per approach.
    :param fit: the :class:`~exo_pneumatic.control.gravity_calibration.GravityFit` (None
        until fitted).
    :param sim_s: measurement (stamp) time the joint took, s.
    :param wall_s: wall time the joint took, s.
    """

    joint: str
    samples: list[tuple[float, float, RestSample]] = dataclasses.field(default_factory=list)
    fit: GravityFit | None = None
    sim_s: float = 0.0
    wall_s: float = 0.0


class Calibrator(Node):
    """
    Hold joints at set points and fit their gravity model.

    :param specs: ``{joint: JointSpec}`` of the joints to calibrate (their ranges).
    :param geometries: ``{joint: DriveGeometry}`` of the drives (the torque from the
        pressures).
    :param plan: the :class:`CalibrationPlan`.
    :param log: callable taking one progress line.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``).
    """

    def __init__(self, specs: Mapping[str, JointSpec], geometries: Mapping[str, DriveGeometry],
                 plan: CalibrationPlan = CalibrationPlan(),
                 log: Callable[[str], object] = print, **kwargs: Any) -> None:
        super().__init__('exo_calibrate', **kwargs)
        self.specs = dict(specs)
        self.geometries = dict(geometries)
        self.plan = plan
        self.log = log
        # self.executor is rclpy's Node.executor (None until run() sets it)
        self.mode: str | None = None
        self.time_s: float | None = None  # the last /joint_states stamp, s
        self._js_wall: float | None = None
        self.position: dict[str, float] = {}
        self.torque: dict[str, float] = {}
        self._pressure: dict[str, list[float | None]] = {
            joint: [None, None] for joint in self.specs}
        self.set_position: dict[str, float] = {}
        self.drive_state: dict[str, str] = {}
        # while a joint is held: (joint, its target, rad, the detector of its rest)
        self._detector: tuple[str, float, SettleDetector] | None = None
        self._pub_command = self.create_publisher(JointState, topics.JOINT_COMMAND, COMMAND_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states,
                                 SENSOR_QOS)
        self.create_subscription(String, topics.MODE, self._on_mode, LATCHED_QOS)
        for joint in self.specs:
            for line in (0, 1):
                self.create_subscription(
                    FluidPressure, topics.joint_topic(joint, 'pressure_' + 'ab'[line]),
                    functools.partial(self._on_pressure, joint, line), SENSOR_QOS)
            self.create_subscription(
                Float64, topics.joint_topic(joint, 'set_position'),
                functools.partial(self._on_set_position, joint), SENSOR_QOS)
            self.create_subscription(
                String, topics.joint_topic(joint, 'drive_state'),
                functools.partial(self._on_drive_state, joint), LATCHED_QOS)
        self._mode_clients = {
            mode: self.create_client(Trigger, topics.set_mode_service(mode))
            for mode in (PATIENT_IN_CHARGE, ROBOT_IN_CHARGE)}

    # -- inputs -----------------------------------------------------------------------------

    def _on_mode(self, msg: String) -> None:
        self.mode = msg.data

    def _on_set_position(self, joint: str, msg: Float64) -> None:
        self.set_position[joint] = msg.data

    def _on_drive_state(self, joint: str, msg: String) -> None:
        self.drive_state[joint] = msg.data

    def _on_pressure(self, joint: str, line: int, msg: FluidPressure) -> None:
        self._pressure[joint][line] = msg.fluid_pressure

    def _on_joint_states(self, msg: JointState) -> None:
        stamp = msg.header.stamp
        self.time_s = stamp.sec + 1e-9 * stamp.nanosec
        self._js_wall = time.monotonic()
        names = list(msg.name)
        for joint in self.specs:
            if joint not in names or len(msg.position) != len(names):
                continue
            self.position[joint] = msg.position[names.index(joint)]
            pa, pb = self._pressure[joint]
            if pa is None or pb is None:
                continue
            try:
                self.torque[joint] = torque_at_pressures_nm(
                    float(pa), float(pb), self.geometries[joint])
            except ValueError:
                continue
            if self._detector is not None and self._detector[0] == joint:
                self._feed(joint)

    def _feed(self, joint: str) -> None:
        assert self._detector is not None and self.time_s is not None  # fed while held
        _, target, detector = self._detector
        reached = abs(self.set_position.get(joint, math.nan) - target) <= (
            SET_POSITION_REACHED_RAD)
        if reached:
            detector.add(self.time_s, self.position[joint], self.torque[joint])

    # -- waiting ----------------------------------------------------------------------------

    def spin_until(self, predicate: Callable[[], object], timeout_s: float, what: str) -> bool:
        """
        Spin the executor until ``predicate()`` holds.

        :param timeout_s: wall-time bound, s.
        :param what: what is awaited, for the error.
        :raises CalibrationError: on the timeout, or when ``/joint_states`` stops.
        :raises KeyboardInterrupt: on a stop signal.
        """
        deadline = time.monotonic() + timeout_s
        while not predicate():
            spinning.check_stop()
            now = time.monotonic()
            if now > deadline:
                raise CalibrationError('timed out after {:.1f} s waiting for {}'.format(
                    timeout_s, what))
            if self._js_wall is not None and now - self._js_wall > STREAM_GAP_S:
                raise CalibrationError('no /joint_states for {:.1f} s while waiting for '
                                       '{}'.format(STREAM_GAP_S, what))
            assert self.executor is not None  # set by run()
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def wait_for_graph(self) -> None:
        """
        Wait for the joint states, the pressures, the mode and the mode manager's services.

        :raises CalibrationError: naming what is missing.
        """
        for joint in self.specs:
            self.spin_until(functools.partial(self.torque.__contains__, joint),
                            self.plan.graph_wait_s,
                            'the /joint_states and the pressures of {}'.format(joint))
        self.spin_until(lambda: self.mode is not None, self.plan.graph_wait_s,
                        'the active mode on {} (is the mode manager running?)'.format(
                            topics.MODE))
        for mode, client in self._mode_clients.items():
            self.spin_until(client.service_is_ready, self.plan.graph_wait_s,
                            'the service {}'.format(topics.set_mode_service(mode)))

    def switch_mode(self, mode: str) -> None:
        """
        Ask the mode manager for ``mode`` and wait until it is active.

        :raises CalibrationError: when it refuses (its answer says why) or does not switch.
        """
        future = self._mode_clients[mode].call_async(Trigger.Request())
        self.spin_until(future.done, self.plan.graph_wait_s, 'the answer of {}'.format(
            topics.set_mode_service(mode)))
        answer = future.result()
        if answer is None or not answer.success:
            raise CalibrationError('the mode manager refused {}: {}'.format(
                mode, answer.message if answer is not None else 'no answer'))
        self.spin_until(lambda: self.mode == mode, self.plan.graph_wait_s,
                        '{} to become active'.format(mode))
        if mode == ROBOT_IN_CHARGE:
            for joint in self.specs:
                self.spin_until(
                    functools.partial(self._drive_is, joint, 'ok: ' + mode),
                    self.plan.graph_wait_s, 'the drive of {} to be "ok: {}" (it is "{}")'.format(
                        joint, mode, self.drive_state.get(joint, 'unknown')))

    def _drive_is(self, joint: str, state: str) -> bool:
        return self.drive_state.get(joint) == state

    def command(self, joint: str, position_rad: float) -> None:
        """Publish the robot_in_charge position of ``joint``, rad."""
        self._pub_command.publish(JointState(name=[joint], position=[float(position_rad)]))

    def hold_at(self, joint: str, target_rad: float) -> RestSample:
        """
        Command ``joint`` to ``target_rad`` and wait until it is at rest there.

        The settle timeout runs from the moment the drive's set position has reached the
        command (the set position itself must get there within the timeout too).

        :returns: the :class:`~exo_pneumatic.control.gravity_calibration.RestSample`.
        :raises CalibrationError: when the joint does not settle within the timeout, or its
            drive leaves robot_in_charge.
        """
        config = self.plan.settle
        detector = SettleDetector(config)
        target = self.specs[joint].clamp(target_rad)
        self._detector = (joint, target, detector)
        start_s = self.time_s
        assert start_s is not None  # after wait_for_graph
        sent: list[float | None] = [None]
        held_since: list[float | None] = [None]

        def done() -> bool:
            nonlocal detector
            assert self.time_s is not None
            state = self.drive_state.get(joint, '')
            if state and state != 'ok: ' + ROBOT_IN_CHARGE:
                if not transient_hold(state):
                    raise CalibrationError('{}: the drive is "{}" (not ok: {})'.format(
                        joint, state, ROBOT_IN_CHARGE))
                if held_since[0] is None:
                    held_since[0] = self.time_s
                elif self.time_s - held_since[0] > TRANSIENT_HOLD_S:
                    raise CalibrationError('{}: the drive has been "{}" for {:.1f} s (not ok: '
                                           '{})'.format(joint, state, TRANSIENT_HOLD_S,
                                                        ROBOT_IN_CHARGE))
                # Held: the rest so far is not the drive's; settle afresh once it runs.
                detector = SettleDetector(config)
                self._detector = (joint, target, detector)
                return False
            held_since[0] = None
            if sent[0] is None or self.time_s - sent[0] >= COMMAND_REPEAT_S:
                self.command(joint, target)
                sent[0] = self.time_s
            if detector.rest is not None:
                return True
            if detector.started_s is None and self.time_s - start_s > config.timeout_s:
                raise CalibrationError(
                    "{}: the drive's set position did not reach {:.3f} rad within {:.1f} s "
                    '(it is at {:.3f} rad)'.format(joint, target, config.timeout_s,
                                                   self.set_position.get(joint, math.nan)))
            if detector.timed_out(self.time_s):
                raise CalibrationError(
                    '{} did not settle at {:.3f} rad within {:.1f} s: position band {:.4f} '
                    'rad over the last {:.1f} s, more than {:.4f} rad'.format(
                        joint, target, config.timeout_s, detector.band_rad, config.window_s,
                        config.tolerance_rad))
            return False

        try:
            self.spin_until(done, 30.0 + 10.0 * config.timeout_s,
                            '{} to settle at {:.3f} rad'.format(joint, target))
        finally:
            self._detector = None
        assert detector.rest is not None  # spin_until returned: done() saw it
        return detector.rest

    # -- the procedure ----------------------------------------------------------------------

    def calibrate_joint(self, joint: str) -> JointResult:
        """
        Sample one joint at its set points, from both sides, and fit it.

        :returns: the :class:`JointResult`.
        :raises CalibrationError: when it does not settle, or the fit fails.
        """
        spec = self.specs[joint]
        plan = self.plan
        span = spec.upper_rad - spec.lower_rad
        margin = min(plan.margin_rad, 0.2 * span)
        approach = min(plan.approach_rad, 0.25 * span)
        points = set_points(spec.lower_rad, spec.upper_rad, plan.positions, margin)
        result = JointResult(joint)
        wall = time.monotonic()
        start_s = self.time_s
        for via, point in approach_sequence(points, approach, spec.lower_rad, spec.upper_rad):
            self.hold_at(joint, via)
            rest = self.hold_at(joint, point)
            result.samples.append((point, via, rest))
            self.log('calibrate: {} set {:+.3f} rad from {:+.3f}: at {:+.4f} rad, {:+.4f} N m '
                     '(settled in {:.1f} s)'.format(joint, point, via, rest.position_rad,
                                                    rest.torque_nm, rest.settle_time_s))
        assert self.time_s is not None and start_s is not None
        result.sim_s = self.time_s - start_s
        result.wall_s = time.monotonic() - wall
        result.fit = fit_gravity([s[2].position_rad for s in result.samples],
                                 [s[2].torque_nm for s in result.samples],
                                 max_residual_nm=plan.max_residual_nm)
        return result

    def run(self, executor: Executor) -> dict[str, JointResult]:
        """
        Calibrate every joint, then put the arm back where it was, in the mode it was in.

        :param executor: the executor to spin (this node must be in it).
        :returns: ``{joint: JointResult}``.
        :raises CalibrationError: on the first joint that fails; the arm is put back first.
        """
        self.executor = executor
        self.wait_for_graph()
        start_mode = self.mode
        start = {joint: self.position[joint] for joint in self.specs}
        results: dict[str, JointResult] = {}
        try:
            self.switch_mode(ROBOT_IN_CHARGE)
            for joint in self.specs:
                results[joint] = self.calibrate_joint(joint)
        except KeyboardInterrupt:
            # Stopped by the operator: no more motion, only the mode it was in.
            self.restore(start, start_mode, move=False)
            raise
        except BaseException:
            self.restore(start, start_mode)
            raise
        self.restore(start, start_mode)
        return results

    def restore(self, start: Mapping[str, float], mode: str | None, move: bool = True) -> None:
        """
        Command every joint back to its start position, then ask for the start mode.

        Best effort: a joint that does not settle there is logged, and the mode is asked for
        anyway (patient_in_charge is never refused).

        :param move: False to ask for the mode only (after a stop signal).
        """
        if move and self.mode == ROBOT_IN_CHARGE:
            for joint, position in start.items():
                try:
                    self.hold_at(joint, position)
                except CalibrationError as error:
                    self.log('calibrate: putting {} back: {}'.format(joint, error))
        if mode in self._mode_clients and self.mode != mode:
            try:
                self.switch_mode(mode)
            except (CalibrationError, KeyboardInterrupt) as error:
                self.log('calibrate: back to {}: {}'.format(mode, error))
        self.log('calibrate: back at the start position{}, mode {}'.format(
            's' if len(start) > 1 else '', self.mode))
