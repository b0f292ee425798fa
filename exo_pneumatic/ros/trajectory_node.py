"""
``trajectory_follower``: ``/exo/joint_trajectory`` followed through ``/exo/joint_command``.

The topic interface of a joint_trajectory_controller for the drives: a
``trajectory_msgs/JointTrajectory`` naming any of the joints is validated and interpolated
(:mod:`exo_pneumatic.control.trajectory`), and in robot_in_charge and assist_as_needed (the
commanded modes, ``COMMANDED_MODES``) the follower publishes its
positions, sampled on the node clock (simulated time under ``use_sim_time``), on
``/exo/joint_command`` every control period (``control_rate_hz``, 200 Hz).  The drives move
their set positions to each command within their own velocity and deceleration limits, so a
trajectory within those limits is tracked with the lag those limits imply.

* **Start.** The trajectory starts from where the joints' commands are: the running
  trajectory's position and velocity for its joints, else the last command seen on
  ``/exo/joint_command`` since a commanded mode began (the follower's own or anyone's), else
  the drive's ``/exo/<joint>/set_position``; an implicit first point at ``t = 0``.
* **Stamp.** ``header.stamp`` zero: now.  In the future (at most ``max_start_delay_s``): the
  trajectory waits and the running one goes on until then; it then starts from where the
  commands are at its stamp.  In the past: it starts now, shifted (logged), never joined
  part-way (that would jump).
* **Replacement.** A new trajectory replaces the running one (and a waiting one) from the
  commands' position and velocity at its start; joints of the old one it does not name stop
  where their command is.  No points: the running trajectory stops where it is.
* **Refusals** (logged through :class:`exo_pneumatic.runtime.rejections.RejectionLog`, nothing
  moves, a running trajectory goes on): anything
  :func:`exo_pneumatic.control.trajectory.make_waypoints` and
  :func:`~exo_pneumatic.control.trajectory.check_limits` refuse, any trajectory while the
  mode (latched ``/exo/mode``) is not a commanded mode, a start too far in the future, and a
  joint with no known set position.
* **Aborts.** Leaving the commanded modes stops everything (a switch between
  robot_in_charge and assist_as_needed goes on: the drives keep their command); a direct
  ``/exo/joint_command`` from another publisher for a joint of the running trajectory ends it
  (the others stop where they are).  While idle the follower publishes nothing: direct commands
  work as before.

Run alone: ``ros2 run exo_pneumatic trajectory_follower --ros-args --params-file ...``;
``bringup`` composes it.
"""

import collections
from collections.abc import Collection
import functools
import math
from typing import Any

from exo_pneumatic.control import trajectory
from exo_pneumatic.control.drive_control import COMMANDED_MODES
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.ros.drive_parameters import TUNING
from exo_pneumatic.runtime import authority
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.node_parameters import declare_joint
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from rclpy.clock import ClockType
from rclpy.clock import JumpHandle
from rclpy.clock import JumpThreshold
from rclpy.clock import ROSClock
from rclpy.clock import TimeJump
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

LIMIT_PARAMETERS = ('robot_max_velocity_rad_s', 'robot_max_acceleration_rad_s2')
"""The drive parameters the follower reads too (same names, defaults and ranges)."""

SHARED_PARAMETERS = LIMIT_PARAMETERS + ('control_rate_hz',)

SENT_HISTORY = 200
"""How many of its own commands the follower remembers, to tell them from others'."""

TICK_TOLERANCE_NS = 1000
"""A clock update this close to the next period runs it (rounding of simulated time), ns."""

NODE_NAME = 'trajectory_follower'

DISCOVERY_WAIT_S = 2.5
"""How long ``trajectory_follower`` looks for another follower on the domain first, s."""


def shared_overrides(drive_params: dict[str, Any] | None) -> dict[str, Any]:
    """
    Return the entries of a drive's parameter overrides that the follower must share.

    :param drive_params: dict of drive parameter overrides (``bringup.Stack``'s).
    :returns: the motion limits, the control rate and the joints' ranges among them.
    """
    return {name: value for name, value in (drive_params or {}).items()
            if name in SHARED_PARAMETERS or name.endswith(('.lower_rad', '.upper_rad'))}


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _seconds(duration: Any) -> float:
    return duration.sec + 1e-9 * duration.nanosec


class _Running:
    """A started trajectory: where its time starts on the follower's clock."""

    def __init__(self, plan: trajectory.Trajectory, origin_ns: int) -> None:
        self.plan = plan
        self.origin_ns = origin_ns
        self.index = {name: j for j, name in enumerate(plan.joint_names)}

    def time_s(self, now_ns: int) -> float:
        return (now_ns - self.origin_ns) * 1e-9


class TrajectoryFollower(Node):
    """
    Follow ``/exo/joint_trajectory`` by publishing ``/exo/joint_command`` every period.

    :param node_name: node name.
    :param clock: the :class:`rclpy.clock.ROSClock` to sample and time by (default the node's:
        simulated time under ``use_sim_time``); a lockstep stack passes its drives' clock.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: for an unknown joint or inconsistent parameters.
    """

    def __init__(self, node_name: str = NODE_NAME, clock: ROSClock | None = None,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        names = declare(self, 'joint_names', list(JOINT_NAMES),
                        'joints a trajectory may name', read_only=True)
        for name in names:
            validate_joint_name(name)
        self.joint_names = tuple(names)
        self.ranges: dict[str, trajectory.JointRange] = {}
        for name in self.joint_names:
            spec = declare_joint(self, name, fields=('lower_rad', 'upper_rad'))
            self.ranges[name] = trajectory.JointRange(spec.lower_rad, spec.upper_rad)
        self.control_rate_hz = declare(self, 'control_rate_hz', 200.0,
                                       'rate of the published commands, Hz (that of the '
                                       'drives)', 1.0, 2000.0, read_only=True)
        limits: dict[str, float] = {}
        for name in LIMIT_PARAMETERS:
            _, default, text, low, high = TUNING[name]
            limits[name] = declare(self, name, default, text + ' (as the drives: a faster '
                                   'trajectory is refused)', low, high)
        self.limits = trajectory.MotionLimits(limits['robot_max_velocity_rad_s'],
                                              limits['robot_max_acceleration_rad_s2'])
        self.max_start_delay_s = declare(
            self, 'max_start_delay_s', 10.0,
            'a trajectory stamped later than this from now is refused, s', 0.0, 3600.0)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.rejections = RejectionLog(self.get_logger().warning)
        # rclpy's Node keeps its clock in _clock (what get_clock() returns); a given clock
        # replaces it, so that get_clock() and the follower's timing agree.
        if clock is not None:
            self._clock = clock

        self.mode: str | None = None
        self.running: _Running | None = None
        # a trajectory stamped to start later: (its waypoints, its start on the clock, ns)
        self.pending: tuple[trajectory.Waypoints, int] | None = None
        self.last_started: tuple[float, trajectory.Trajectory] | None = None
        self.started = 0
        self.completed = 0
        self.stopped = 0
        self._holds: dict[str, float] = {}
        self._last_command: dict[str, float] = {}
        self._set_position_data: dict[str, bytes] = {}
        self._sent: collections.deque[tuple[tuple[str, ...], tuple[float, ...]]] = (
            collections.deque(maxlen=SENT_HISTORY))

        self._pub_command = endpoints.publisher(self, contract.JOINT_COMMAND)
        endpoints.subscription(self, contract.JOINT_TRAJECTORY, self._on_trajectory)
        endpoints.subscription(self, contract.MODE, self._on_mode)
        endpoints.subscription(self, contract.JOINT_COMMAND, self._on_command)
        for name in self.joint_names:
            # Kept as bytes, decoded only when a trajectory needs it (20 Hz per joint).
            endpoints.subscription(self, contract.SET_POSITION,
                                   functools.partial(self._on_set_position, name), joint=name,
                                   raw=True)
        self._period_ns = int(round(1e9 / self.control_rate_hz))
        self._next_tick_ns = 0
        self._timer: Timer | None = None
        self._jump_handle: JumpHandle | None = None
        if self._clock.clock_type == ClockType.ROS_TIME and self._clock.ros_time_is_active:
            # Simulated time: a period on each /clock update that reaches it.  (A timer on
            # simulated time fires only on every other /clock update of the lockstep plant
            # in the rclpy 7.1.6 EventsExecutor: 100 Hz, measured.)
            self._jump_handle = self._clock.create_jump_callback(
                JumpThreshold(min_forward=Duration(nanoseconds=1),
                              min_backward=Duration(nanoseconds=-1), on_clock_change=False),
                post_callback=self._on_clock_jump)
        else:
            self._timer = self.create_timer(self._period_ns * 1e-9, self._on_timer,
                                            clock=self._clock)
            self._timer.cancel()  # runs only while a trajectory runs or waits

    def destroy_node(self) -> None:
        """Leave the clock's jump callbacks (the clock may be another node's), then go."""
        if self._jump_handle is not None:
            self._jump_handle.unregister()
            self._jump_handle = None
        super().destroy_node()

    # -- parameters and inputs ---------------------------------------------------------------

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        values = {name: getattr(self.limits, field) for name, field in zip(
            LIMIT_PARAMETERS, ('max_velocity_rad_s', 'max_acceleration_rad_s2'))}
        for param in params:
            if param.name in values:
                values[param.name] = param.value
            elif param.name == 'max_start_delay_s':
                self.max_start_delay_s = param.value
        self.limits = trajectory.MotionLimits(*values.values())

    def _now_ns(self) -> int:
        return self._clock.now().nanoseconds

    def _on_mode(self, msg: String) -> None:
        if msg.data not in MODES:
            self.rejections.reject('mode: unknown mode', repr(msg.data))
            return
        if msg.data == self.mode:
            return  # re-asserted: the drives change nothing either
        entered = self.mode not in COMMANDED_MODES
        self.mode = msg.data
        if entered:
            # Entering a commanded mode resets every drive's goal to its set position.
            self._last_command.clear()
        if msg.data not in COMMANDED_MODES and (self.running or self.pending):
            self.get_logger().warning('joint_trajectory: stopped, mode {}'.format(msg.data))
            self.running = self.pending = None
            self._holds.clear()
            self.stopped += 1

    def _on_command(self, msg: JointState) -> None:
        names = tuple(msg.name)
        positions = tuple(msg.position)
        key = (names, positions)
        if key in self._sent:
            # One of ours coming back: forget it and everything older.
            while self._sent.popleft() != key:
                pass
            return
        if self.mode not in COMMANDED_MODES or len(positions) != len(names):
            return  # the drives ignore it too
        taken = []
        for name, position in zip(names, positions):
            if name in self.ranges and names.count(name) == 1 and math.isfinite(position):
                self._last_command[name] = self.ranges[name].clamp(position)
                taken.append(name)
        running = self.running
        if running is not None and any(name in running.index for name in taken):
            self.get_logger().warning('joint_trajectory: stopped, another node commands {} '
                                      'on {}'.format(', '.join(taken), topics.JOINT_COMMAND))
            now = self._now_ns()
            self._stop(now, exclude=taken)
            # Said once more, after every sample of ours that may still be on its way: the
            # drives' last command is the one that took over.
            self._holds.update({name: self._last_command[name] for name in taken})
            self._wake(now)

    def _on_set_position(self, name: str, data: bytes) -> None:
        self._set_position_data[name] = data

    def _set_position(self, name: str) -> float | None:
        data = self._set_position_data.get(name)
        if data is None:
            return None
        try:
            value = cdr.unpack_float64(data)
        except ValueError as error:
            self.rejections.reject('set_position: undecodable message', str(error))
            return None
        return self.ranges[name].clamp(value) if math.isfinite(value) else None

    # -- trajectories ------------------------------------------------------------------------

    def _reject(self, error: trajectory.TrajectoryError, when: str = '') -> None:
        self.rejections.reject('joint_trajectory: ' + error.cause,
                               error.detail + (when and '; ' + when))

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        now = self._now_ns()
        if not msg.points:
            if self.running or self.pending:
                self.get_logger().info('joint_trajectory: no points, stopping where it is')
                self._stop(now)
            return
        if self.mode not in COMMANDED_MODES:
            self.rejections.reject('joint_trajectory: not in a commanded mode',
                                   'mode {}'.format(self.mode or 'unknown (no /exo/mode yet)'))
            return
        if now == 0:
            self.rejections.reject('joint_trajectory: no clock yet', 'use_sim_time and no '
                                   '/clock')
            return
        try:
            waypoints = trajectory.make_waypoints(
                msg.joint_names, [_seconds(p.time_from_start) for p in msg.points],
                [p.positions for p in msg.points], [p.velocities for p in msg.points],
                self.ranges)
        except trajectory.TrajectoryError as error:
            self._reject(error)
            return
        stamp = _stamp_ns(msg.header.stamp)
        origin = now
        if stamp > now:
            if (stamp - now) * 1e-9 > self.max_start_delay_s:
                self.rejections.reject('joint_trajectory: start too far in the future',
                                       '{:.3f} s from now > max_start_delay_s {:g} s'.format(
                                           (stamp - now) * 1e-9, self.max_start_delay_s))
                return
            origin = stamp
        elif stamp != 0 and stamp < now:
            self.get_logger().info('joint_trajectory: stamped {:.3f} s ago, starting now'.format(
                (now - stamp) * 1e-9))
        try:
            plan = self._plan(waypoints, origin)
        except trajectory.TrajectoryError as error:
            self._reject(error)
            return
        if origin > now:
            self.pending = (waypoints, origin)
            self._wake(now)
            return
        self.pending = None
        self._start(plan, origin)

    def _plan(self, waypoints: trajectory.Waypoints, origin_ns: int) -> trajectory.Trajectory:
        """Plan ``waypoints`` from where the commands are at ``origin_ns``."""
        positions: list[float] = []
        velocities: list[float] = []
        running = self.running
        sampled = None
        for name in waypoints.joint_names:
            if running is not None and name in running.index:
                if sampled is None:
                    t = running.time_s(origin_ns)
                    sampled = (running.plan.positions_at(t), running.plan.velocities_at(t))
                positions.append(float(sampled[0][running.index[name]]))
                velocities.append(float(sampled[1][running.index[name]]))
                continue
            position = self._holds.get(name, self._last_command.get(name))
            if position is None:
                position = self._set_position(name)
            if position is None:
                raise trajectory.TrajectoryError('no set position known', '{}: no {} yet'.format(
                    name, topics.joint_topic(name, 'set_position')))
            positions.append(position)
            velocities.append(0.0)
        return trajectory.plan(waypoints, positions, velocities, self.ranges, self.limits)

    def _start(self, plan: trajectory.Trajectory, origin_ns: int) -> None:
        """Replace the running trajectory by ``plan``; the joints it drops stop."""
        running = self.running
        if running is not None:
            dropped = [name for name in running.index if name not in plan.joint_names]
            if dropped:
                at = running.plan.positions_at(running.time_s(origin_ns))
                self._holds.update({name: float(at[running.index[name]]) for name in dropped})
        for name in plan.joint_names:
            self._holds.pop(name, None)
        self.running = _Running(plan, origin_ns)
        self.last_started = (origin_ns * 1e-9, plan)
        self.started += 1
        self._wake(origin_ns)

    def _stop(self, now_ns: int, exclude: Collection[str] = ()) -> None:
        """Stop the running trajectory where its commands are now, and drop a waiting one."""
        running = self.running
        if running is not None:
            at = running.plan.positions_at(running.time_s(now_ns))
            self._holds.update({name: float(at[j]) for name, j in running.index.items()
                                if name not in exclude})
            self.stopped += 1
        self.running = None
        self.pending = None
        self._wake(now_ns)

    # -- the control period ------------------------------------------------------------------

    def _busy(self) -> bool:
        return self.running is not None or self.pending is not None or bool(self._holds)

    def _wake(self, now_ns: int) -> None:
        """Run the period from the next tick on (after a start, a wait or a stop)."""
        if self._timer is not None:
            if self._timer.is_canceled():
                self._timer.reset()
        else:
            self._next_tick_ns = min(self._next_tick_ns, now_ns + self._period_ns)

    def _on_timer(self) -> None:
        assert self._timer is not None  # this is its callback
        self._cycle(self._now_ns())
        if not self._busy():
            self._timer.cancel()

    def _on_clock_jump(self, jump: TimeJump) -> None:
        if not self._busy():
            return
        now = self._now_ns()
        if jump.delta.nanoseconds < 0:
            self.get_logger().warning('joint_trajectory: stopped, the clock went back')
            self.running = self.pending = None
            self._holds.clear()
            self.stopped += 1
            return
        if now + TICK_TOLERANCE_NS < self._next_tick_ns:
            return
        # Phase-locked to the period; after a gap, from now.
        late = now - self._next_tick_ns >= self._period_ns
        self._next_tick_ns = (now if late else self._next_tick_ns) + self._period_ns
        self._cycle(now)

    def _cycle(self, now: int) -> None:
        """One control period: start a waiting trajectory that is due, publish the commands."""
        if self.pending is not None and now >= self.pending[1]:
            waypoints, origin = self.pending
            self.pending = None
            try:
                plan = self._plan(waypoints, origin)
            except trajectory.TrajectoryError as error:
                self._reject(error, 'at its start time')
            else:
                self._start(plan, origin)
        names: list[str] = []
        positions: list[float] = []
        running = self.running
        if running is not None:
            t = running.time_s(now)
            names.extend(running.plan.joint_names)
            positions.extend(float(p) for p in running.plan.positions_at(t))
            if t >= running.plan.duration_s:
                self.running = None
                self.completed += 1
        for name, position in self._holds.items():
            names.append(name)
            positions.append(position)
        self._holds.clear()
        if names:
            self._publish(names, positions, now)

    def _publish(self, names: list[str], positions: list[float], now_ns: int) -> None:
        msg = JointState(name=names, position=positions)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        self._sent.append((tuple(names), tuple(positions)))
        for name, position in zip(names, positions):
            self._last_command[name] = position
        self._pub_command.publish(msg)


def _refuse_a_second_follower() -> str | None:
    probe = Node('exo_trajectory_follower_probe')
    try:
        others = authority.wait_for_discovery(
            lambda: authority.nodes_named(probe, [NODE_NAME]), DISCOVERY_WAIT_S)
    finally:
        probe.destroy_node()
    if others:
        return ('another {} runs on the domain: {} (bringup composes one). Two would '
                'command the same joints: stop it first.'.format(NODE_NAME, ', '.join(others)))
    return None


def main(args: list[str] | None = None) -> int:
    """Run the follower (``ros2 run exo_pneumatic trajectory_follower``)."""
    return spinning.run_node(
        NODE_NAME, TrajectoryFollower, args=args, preflight=_refuse_a_second_follower,
        description='Follows /exo/joint_trajectory (trajectory_msgs/JointTrajectory) in '
                    'robot_in_charge and assist_as_needed by publishing its sampled positions on '
                    '/exo/joint_command every control period. bringup composes one: run this '
                    'only without bringup (refuses to start next to another follower).',
        example='ros2 run exo_pneumatic trajectory_follower --ros-args --params-file '
                'install/exo_pneumatic/share/exo_pneumatic/config/exo_pneumatic.yaml')
