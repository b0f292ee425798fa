"""
``bringup``: the plant, the drives and the mode manager in one process, one EventsExecutor.

Separate processes, or the multi-threaded executor, cost far more on a small machine (see
docs/benchmarks.md), so the whole simulated exoskeleton is composed here.  The drives of
the process share one ``/joint_states`` subscription, one watchdog and one diagnostics timer
(:class:`DriveFanout`).  Each node still runs on its own too
(``ros2 run exo_pneumatic joint_drive ...``).

:class:`Stack` is the in-process API the session, the tests and the benchmarks use.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from collections.abc import Iterable
from collections.abc import Mapping
from collections.abc import Sequence
import sys
import textwrap
import time
from typing import Any
from typing import cast
from typing import TypeVar

from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.drive_node import JointDrive
from exo_pneumatic.ros.drive_node import shared_conflict
from exo_pneumatic.ros.mode_manager_node import ModeManager
from exo_pneumatic.ros.plant_node import SimPlant
from exo_pneumatic.ros.robot_description import RobotDescriptionPublisher
from exo_pneumatic.ros.stack_options import add_hardware_argument
from exo_pneumatic.ros.stack_options import add_live_view_arguments
from exo_pneumatic.ros.stack_options import already_running
from exo_pneumatic.ros.stack_options import find_running_stack
from exo_pneumatic.ros.stack_options import hardware_file
from exo_pneumatic.ros.stack_options import stack_parameters_help
from exo_pneumatic.ros.stack_options import start_live_view
from exo_pneumatic.ros.stack_options import with_default_params_file
from exo_pneumatic.ros.trajectory_node import shared_overrides
from exo_pneumatic.ros.trajectory_node import TrajectoryFollower
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import raw_topics
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.flood_guard import GuardedSubscription
from exo_pneumatic.runtime.qos import subscriber_qos
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import contract
import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.clock import ROSClock
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from rclpy.utilities import remove_ros_args

Result = TypeVar('Result')

STOP_ACK_TIMEOUT_S = 0.5
"""A stopping stack waits at most this long, in all, for its closed valves to be taken, s."""

DISCOVERY_WAIT_S = 2.5
"""How long bringup looks for a stack already running on the domain before starting, s."""


def _overrides(values: Mapping[str, Any] | None) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in (values or {}).items()]


class DriveFanout(Node):
    """
    One ``/joint_states`` subscription, one watchdog and one diagnostics timer for the drives.

    Each message is decoded once and handed to every drive
    (:meth:`~exo_pneumatic.ros.drive_node.JointDrive.handle_joint_states`), and so is the plant's
    echo of the applied valves (``/exo/valve_states``,
    :meth:`~exo_pneumatic.ros.drive_node.JointDrive.handle_valve_states`); the timer runs every
    drive's :meth:`~exo_pneumatic.ros.drive_node.JointDrive.check_watchdog` (steady clock: each
    drive judges staleness on its own clock) and another its ``/diagnostics``.

    The subscription is a :class:`~exo_pneumatic.runtime.flood_guard.GuardedSubscription`: a
    flood of ``/joint_states`` pauses it instead of queueing in the executor (the drives hold
    meanwhile).

    Add the drives (constructed with ``composed=True``) with :meth:`add_drive`, then call
    :meth:`start_timers`.  In a lockstep
    stack the fanout runs with ``use_sim_time``, and its clock is the drives' clock: one
    ``/clock`` subscription per process.

    :param node_name: node name.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    """

    def __init__(self, node_name: str = 'drive_fanout', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.drives: list[JointDrive] = []
        self.rejections = RejectionLog(self.get_logger().warning)
        self._decode = raw_topics.joint_state_decoder()
        self.joint_states = GuardedSubscription(
            self, endpoints.message_type(contract.JOINT_STATES), contract.JOINT_STATES.name(),
            self._on_joint_states, subscriber_qos(contract.JOINT_STATES), self.rejections,
            'joint_states')
        self._decode_echo = raw_topics.valve_state_decoder()
        self.valve_states = GuardedSubscription(
            self, endpoints.message_type(contract.VALVE_STATES), contract.VALVE_STATES.name(),
            self._on_valve_states, subscriber_qos(contract.VALVE_STATES), self.rejections,
            'valve_states')
        self.watchdog_timer: Timer | None = None
        self.diagnostics_timer: Timer | None = None
        self.graph_timer: Timer | None = None
        self._next_diagnostics = -1
        self._next_graph = -1

    def add_drive(self, drive: JointDrive) -> None:
        """Feed ``drive``; watch it once :meth:`start_watchdog` has been called."""
        self.drives.append(drive)

    def start_timers(self) -> None:
        """
        Start the watchdog and the diagnostics timers of the drives added.

        The watchdog runs at half the shortest stale timeout (steady clock).  The diagnostics
        timer publishes one drive's status per tick, in turn, so that each drive reports every
        shortest ``diagnostics_period_s`` (the node clock: simulated time in lockstep, as for
        a drive on its own with ``use_sim_time``) and no cycle carries all twelve statuses
        (about a millisecond: at 500 Hz a missed cycle).
        """
        if self.watchdog_timer is None and self.drives:
            self.watchdog_timer = self.create_timer(
                min(d.stale_timeout_s for d in self.drives) / 2.0, self._on_watchdog,
                clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.diagnostics_timer = self.create_timer(
                min(d.diagnostics_period_s for d in self.drives) / len(self.drives),
                self._on_diagnostics)
            # The graph in turn too: one drive's own topics per tick, the shared ones a round.
            self.graph_timer = self.create_timer(
                min(d.graph_check_period_s for d in self.drives) / len(self.drives),
                self._on_graph, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def check_shared_topics(self) -> None:
        """Check ``/joint_states`` and ``/exo/mode`` for a second publisher, for every drive."""
        problem = shared_conflict(self)
        for drive in self.drives:
            drive.set_shared_problem(problem)

    def _on_graph(self) -> None:
        # One drive's own topics per tick, the shared ones once a round: each is then looked
        # at every graph_check_period_s (a graph query costs about as much as a drive cycle).
        if self.drives:
            self._next_graph = (self._next_graph + 1) % len(self.drives)
            if self._next_graph == 0:
                self.check_shared_topics()
            self.drives[self._next_graph].check_graph()

    def remove_drive(self, drive: JointDrive) -> None:
        """Stop feeding and watching ``drive``."""
        self.drives.remove(drive)

    def _on_joint_states(self, data: bytes) -> None:
        msg = raw_topics.decode(self._decode, data, self.rejections, 'joint_states')
        if msg is not None:
            for drive in self.drives:
                drive.handle_joint_states(msg)

    def _on_valve_states(self, data: bytes) -> None:
        msg = raw_topics.decode(self._decode_echo, data, self.rejections, 'valve_states')
        if msg is not None:
            for drive in self.drives:
                drive.handle_valve_states(msg)

    def destroy_node(self) -> None:
        """Destroy the ``/joint_states`` subscription's companion node, then this node."""
        for name in ('joint_states', 'valve_states'):
            subscription = getattr(self, name, None)
            if subscription is not None:
                subscription.destroy()
        super().destroy_node()

    def _on_watchdog(self) -> None:
        for drive in self.drives:
            drive.check_watchdog()

    def _on_diagnostics(self) -> None:
        if self.drives:
            self._next_diagnostics = (self._next_diagnostics + 1) % len(self.drives)
            self.drives[self._next_diagnostics].publish_diagnostics()


class Stack:
    """
    The simulated exoskeleton in one process: plant, drives, mode manager on one executor.

    The trajectory follower (``follower``, :mod:`exo_pneumatic.ros.trajectory_node`) runs with
    them, on the drives' clock, with the drives' motion limits and ranges.

    :param context: an initialised rclpy Context (its args may carry ``--params-file``).
    :param joints: joint names to run (default all twelve).
    :param realtime: wall-clock plant (True) or lockstep as fast as possible (False).
    :param plant_params: parameter overrides of the plant (dict).
    :param drive_params: parameter overrides of every drive (dict).
    :param manager_params: parameter overrides of the mode manager (dict), or None to run
        without a mode manager.
    :param with_plant: False for the drives (and mode manager) alone, against a hardware
        driver or a ``sim_plant`` in another process (``plant`` is then None; ``realtime``
        False means the drives judge staleness on ``/clock`` and send valves every cycle).
    :param with_description: publish the URDF on ``/robot_description``, latched
        (``description``: a :class:`~exo_pneumatic.ros.robot_description.
        RobotDescriptionPublisher`); False where the lab's robot_state_publisher does.
    """

    def __init__(self, context: Context | None = None, joints: Iterable[str] = JOINT_NAMES,
                 realtime: bool = False, plant_params: Mapping[str, Any] | None = None,
                 drive_params: Mapping[str, Any] | None = None,
                 manager_params: Mapping[str, Any] | None = None, with_plant: bool = True,
                 with_description: bool = True) -> None:
        self.context = context
        self.joints = tuple(joints)
        plant = dict(plant_params or {})
        plant.setdefault('joint_names', list(self.joints))
        plant.setdefault('realtime', realtime)
        drive_overrides = dict(drive_params or {})
        if not realtime:
            # The lockstep plant steps once every drive has sent its valves for the cycle.
            drive_overrides.setdefault('valve_keepalive_s', 0.0)
        self.nodes: list[Node] = []
        try:
            self.plant: SimPlant | None = None
            if with_plant:
                self.plant = SimPlant(context=context, parameter_overrides=_overrides(plant))
                self.nodes.append(self.plant)
            # Lockstep drives judge staleness on the plant's /clock (wall-time gaps are not
            # sensor dropouts), through the fanout's clock: one /clock subscription.
            self.fanout = DriveFanout(
                context=context, parameter_overrides=_overrides({'use_sim_time': not realtime}))
            self.nodes.append(self.fanout)
            # A node's clock is a ROSClock (rclpy's Node makes one; get_clock() says Clock).
            clock = None if realtime else cast(ROSClock, self.fanout.get_clock())
            self.drives: dict[str, JointDrive] = {}
            for joint in self.joints:
                # A lockstep plant in this process pauses with the drives: simulated time
                # alone judges staleness (a descheduled process is no sensor dropout).
                drive = JointDrive(node_name='{}_drive'.format(joint), joint=joint,
                                   context=context, composed=True, clock=clock,
                                   wall_watchdog=realtime or not with_plant,
                                   parameter_overrides=_overrides(drive_overrides))
                self.drives[joint] = drive
                self.nodes.append(drive)
                self.fanout.add_drive(drive)
            self.fanout.start_timers()
            self.mode_manager: ModeManager | None = None
            if manager_params is not None:
                manager = dict(manager_params)
                manager.setdefault('joint_names', list(self.joints))
                # In lockstep the switch interval and the dead-man run on simulated time too.
                manager.setdefault('use_sim_time', not realtime)
                self.mode_manager = ModeManager(context=context,
                                                parameter_overrides=_overrides(manager))
                self.nodes.append(self.mode_manager)
            # /exo/joint_trajectory, on the drives' clock, with their limits and ranges.
            follower = dict(shared_overrides(drive_overrides), joint_names=list(self.joints))
            self.follower = TrajectoryFollower(context=context, clock=clock,
                                               parameter_overrides=_overrides(follower))
            self.nodes.append(self.follower)
            # The URDF, latched on /robot_description as robot_state_publisher does.
            self.description: RobotDescriptionPublisher | None = None
            if with_description:
                self.description = RobotDescriptionPublisher(context=context)
                self.nodes.append(self.description)
            self.executor = spinning.make_executor(self.nodes, context=context)
        except Exception:
            for node in self.nodes:
                node.destroy_node()
            raise

    def add_node(self, node: Node) -> None:
        """Add another node (a recorder, a test probe) to the stack's executor."""
        self.executor.add_node(node)
        self.nodes.append(node)

    def remove_drive(self, joint: str) -> JointDrive:
        """
        Take the drive of ``joint`` out of the stack (as if its process had died).

        Events already queued for it are flushed, so nothing calls it once this returns.

        :returns: the drive node, not yet destroyed.
        """
        drive = self.drives.pop(joint)
        self.fanout.remove_drive(drive)
        self.executor.remove_node(drive)
        self.nodes.remove(drive)
        # The EventsExecutor still dispatches events queued before the removal.
        for _ in range(20):
            self.executor.spin_once(timeout_sec=0.005)
        return drive

    def spin_until(self, predicate: Callable[[], Result], timeout_s: float,
                   spin_timeout_s: float = 0.05) -> Result | bool:
        """
        Spin until ``predicate()`` is true or ``timeout_s`` of wall time has passed.

        :returns: the predicate's last value.
        :raises KeyboardInterrupt: on a stop signal (:func:`spinning.check_stop`).
        """
        deadline = time.monotonic() + timeout_s
        while not predicate():
            spinning.check_stop()
            if time.monotonic() > deadline or not rclpy.ok(context=self.context):
                return predicate()
            self.executor.spin_once(timeout_sec=spin_timeout_s)
        return True

    def run_for(self, sim_seconds: float, timeout_s: float | None = None) -> bool:
        """
        Spin until the plant's simulated time has advanced by ``sim_seconds``.

        :param timeout_s: wall-time bound (default 30 s + 20 x sim_seconds).
        :returns: True when the simulated time was reached.
        :raises ValueError: for a stack without plant.
        """
        if self.plant is None:
            raise ValueError('run_for needs a stack with its plant (with_plant=True)')
        plant = self.plant.plant
        end = plant.time_s + sim_seconds
        if timeout_s is None:
            timeout_s = 30.0 + 20.0 * sim_seconds
        return self.spin_until(lambda: plant.time_s >= end - 1e-9, timeout_s)

    def shutdown(self, ack_timeout_s: float = STOP_ACK_TIMEOUT_S) -> None:
        """
        Leave every drive's valves closed, stop the executor, destroy the nodes.

        Every drive sends its closed valves first; then one wait, bounded by
        ``ack_timeout_s`` in all, for the plant or driver to acknowledge them.
        """
        try:
            if rclpy.ok(context=self.context):
                for drive in self.drives.values():
                    drive.command_safe_state()
                deadline = time.monotonic() + ack_timeout_s
                for drive in self.drives.values():
                    drive.wait_valves_acked(deadline - time.monotonic())
                for _ in range(5):
                    self.executor.spin_once(timeout_sec=0.01)
        finally:
            self.executor.shutdown()
            for node in self.nodes:
                node.destroy_node()


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``bringup``."""
    epilog = '\n'.join([
        stack_parameters_help(
            'bringup sets the joint names of the plant, the mode manager and the follower '
            "(--arms), the plant's realtime (not --fast), and with --fast use_sim_time and "
            'valve_keepalive_s:=0.0 (lockstep).'),
        '',
        'examples:',
        '  ros2 run exo_pneumatic bringup                 # both arms, real time',
        '  exo-pneumatic bringup --arms right --fast      # lockstep, as fast as possible',
        '  ros2 run exo_pneumatic bringup --no-plant --ros-args -p stale_timeout_s:=0.05',
        '                                                 # against the hardware driver',
    ])
    parser = argparse.ArgumentParser(
        prog='bringup', formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog,
        description=textwrap.fill(
            'Run the simulated plant (unless --no-plant), the drives and the mode manager in '
            'one process. ROS arguments go after --ros-args; the package parameter file is '
            'loaded unless --params-file is given.', 79))
    parser.add_argument('--arms', nargs='+', choices=('left', 'right'),
                        default=['left', 'right'], help='which arms to run (default both)')
    parser.add_argument('--fast', action='store_true',
                        help='lockstep, as fast as possible, instead of real time')
    parser.add_argument('--no-plant', action='store_true',
                        help='the drives and the mode manager only, for the hardware driver '
                             '(or a sim_plant in another process or on another machine)')
    add_hardware_argument(parser)
    parser.add_argument('--no-robot-description', action='store_true',
                        help='do not publish /robot_description (a robot_state_publisher of '
                             'the lab publishes it)')
    parser.add_argument('--allow-existing', action='store_true',
                        help='start even if a stack already runs on this ROS domain (its '
                             'drives and these then hold, each naming the other)')
    parser.add_argument('--discovery-wait', type=float, default=DISCOVERY_WAIT_S,
                        metavar='SECONDS',
                        help='how long to look for a running stack first (default %(default)s)')
    add_live_view_arguments(parser)
    return parser


def main(args: Sequence[str] | None = None) -> int:
    """Run the composed stack until SIGINT / SIGTERM."""
    argv = sys.argv if args is None else list(args)
    parser = build_parser()
    options = parser.parse_args(remove_ros_args(argv)[1:])
    extra_files: list[str] = []
    if options.hardware is not None:
        if options.no_plant:
            parser.error('--hardware sets the simulated plant: not with --no-plant')
        try:
            extra_files.append(hardware_file(options.hardware))
        except ValueError as error:
            parser.error('--hardware: {}'.format(error))
    spinning.init(args=with_default_params_file(argv, extra_files))
    stack = None
    try:
        joints = arm_joints(options.arms)
        if not options.allow_existing and options.discovery_wait > 0.0:
            running = find_running_stack(None, joints, options.discovery_wait,
                                         with_plant=not options.no_plant)
            spinning.check_stop()
            if running:
                print('bringup: {}. Stop it, use another domain, or pass --allow-existing '
                      '(both stacks then hold).'.format(already_running(running)),
                      file=sys.stderr)
                return 2
        stack = Stack(joints=arm_joints(options.arms), realtime=not options.fast,
                      manager_params={}, with_plant=not options.no_plant,
                      with_description=not options.no_robot_description)
        start_live_view(stack, options)
        stack.fanout.get_logger().info('bringup: {} joints, {}, {}'.format(
            len(stack.joints), 'lockstep' if options.fast else 'real time',
            'no plant' if options.no_plant else 'simulated plant'))
        spinning.spin(stack.executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as error:
        print('bringup: {}'.format(error), file=sys.stderr)
        return 2
    finally:
        if stack is not None:
            stack.shutdown()
        spinning.shut_down()
    return 0
