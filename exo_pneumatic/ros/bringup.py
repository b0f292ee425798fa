"""
``bringup``: the plant, the drives and the mode manager in one process, one EventsExecutor.

Separate processes, or the multi-threaded executor, cost far more on a small machine (see
the README's benchmarks), so the whole simulated exoskeleton is composed here.  The drives of
the process share one ``/joint_states`` subscription, one watchdog and one diagnostics timer
(:class:`DriveFanout`).  Each node still runs on its own too
(``ros2 run exo_pneumatic joint_drive ...``).

:class:`Stack` is the in-process API the session, the tests and the benchmarks use.
"""

import argparse
import os
import sys
import textwrap
import time

from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros import authority
from exo_pneumatic.ros import raw_topics
from exo_pneumatic.ros import spinning
from exo_pneumatic.ros import topics
from exo_pneumatic.ros.drive_node import JointDrive
from exo_pneumatic.ros.drive_node import shared_conflict
from exo_pneumatic.ros.flood_guard import GuardedSubscription
from exo_pneumatic.ros.mode_manager_node import ModeManager
from exo_pneumatic.ros.params import package_file
from exo_pneumatic.ros.plant_node import SimPlant
from exo_pneumatic.ros.qos import SENSOR_QOS
from exo_pneumatic.ros.rejections import RejectionLog
from exo_pneumatic.ros.robot_description import RobotDescriptionPublisher
from exo_pneumatic.ros.trajectory_node import shared_overrides
from exo_pneumatic.ros.trajectory_node import TrajectoryFollower
import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

PARAMS_FILE_NAME = 'exo_pneumatic.yaml'

STOP_ACK_TIMEOUT_S = 0.5
"""A stopping stack waits at most this long, in all, for its closed valves to be taken, s."""

DISCOVERY_WAIT_S = 2.5
"""How long bringup looks for a stack already running on the domain before starting, s."""


def default_params_file():
    """
    Return the package's parameter file: the source tree's if run from one, else share/'s.

    :returns: a path, or None when neither exists.
    """
    return package_file('config', PARAMS_FILE_NAME)


def with_default_params_file(argv):
    """
    Return rclpy init arguments: the package parameter file first, then ``argv[1:]``.

    The file comes first so that ``--ros-args -p name:=value`` given by the user overrides it
    (rcl lets the later value win); nothing is added when ``argv`` has ``--params-file``.

    :param argv: the program name followed by its arguments.
    """
    argv = list(argv)
    path = None if '--params-file' in argv else default_params_file()
    if path is None:
        return argv
    return argv[:1] + ['--ros-args', '--params-file', path, '--'] + argv[1:]


def _overrides(values):
    return [Parameter(name, value=value) for name, value in (values or {}).items()]


class DriveFanout(Node):
    """
    One ``/joint_states`` subscription, one watchdog and one diagnostics timer for the drives.

    Each message is decoded once and handed to every drive
    (:meth:`~exo_pneumatic.drive_node.JointDrive.handle_joint_states`); the timer runs every
    drive's :meth:`~exo_pneumatic.drive_node.JointDrive.check_watchdog` (steady clock: each
    drive judges staleness on its own clock) and another its ``/diagnostics``.

    The subscription is a :class:`~exo_pneumatic.flood_guard.GuardedSubscription`: a flood of
    ``/joint_states`` pauses it instead of queueing in the executor (the drives hold meanwhile).

    Add the drives (constructed with ``composed=True``) with :meth:`add_drive`, then call
    :meth:`start_timers`.  In a lockstep
    stack the fanout runs with ``use_sim_time``, and its clock is the drives' clock: one
    ``/clock`` subscription per process.

    :param node_name: node name.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    """

    def __init__(self, node_name='drive_fanout', **kwargs):
        super().__init__(node_name, **kwargs)
        self.drives = []
        self.rejections = RejectionLog(self.get_logger().warning)
        self._decode = raw_topics.joint_state_decoder()
        self.joint_states = GuardedSubscription(
            self, JointState, topics.JOINT_STATES, self._on_joint_states, SENSOR_QOS,
            self.rejections, 'joint_states')
        self.watchdog_timer = None
        self.diagnostics_timer = None
        self.graph_timer = None
        self._next_diagnostics = -1
        self._next_graph = -1

    def add_drive(self, drive):
        """Feed ``drive``; watch it once :meth:`start_watchdog` has been called."""
        self.drives.append(drive)

    def start_timers(self):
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
            # The graph in turn too: the shared topics and one drive's own topics per tick.
            self.graph_timer = self.create_timer(
                min(d.graph_check_period_s for d in self.drives) / len(self.drives),
                self._on_graph, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def check_shared_topics(self):
        """Check ``/joint_states`` and ``/exo/mode`` for a second publisher, for every drive."""
        problem = shared_conflict(self)
        for drive in self.drives:
            drive.set_shared_problem(problem)

    def _on_graph(self):
        if self.drives:
            self.check_shared_topics()
            self._next_graph = (self._next_graph + 1) % len(self.drives)
            self.drives[self._next_graph].check_graph()

    def remove_drive(self, drive):
        """Stop feeding and watching ``drive``."""
        self.drives.remove(drive)

    def _on_joint_states(self, data):
        msg = raw_topics.decode(self._decode, data, self.rejections, 'joint_states')
        if msg is not None:
            for drive in self.drives:
                drive.handle_joint_states(msg)

    def destroy_node(self):
        """Destroy the ``/joint_states`` subscription's companion node, then this node."""
        if getattr(self, 'joint_states', None) is not None:
            self.joint_states.destroy()
        super().destroy_node()

    def _on_watchdog(self):
        for drive in self.drives:
            drive.check_watchdog()

    def _on_diagnostics(self):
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

    def __init__(self, context=None, joints=JOINT_NAMES, realtime=False, plant_params=None,
                 drive_params=None, manager_params=None, with_plant=True,
                 with_description=True):
        self.context = context
        self.joints = tuple(joints)
        plant = dict(plant_params or {})
        plant.setdefault('joint_names', list(self.joints))
        plant.setdefault('realtime', realtime)
        drive_overrides = dict(drive_params or {})
        if not realtime:
            # The lockstep plant steps once every drive has sent its valves for the cycle.
            drive_overrides.setdefault('valve_keepalive_s', 0.0)
        self.nodes = []
        try:
            self.plant = None
            if with_plant:
                self.plant = SimPlant(context=context, parameter_overrides=_overrides(plant))
                self.nodes.append(self.plant)
            # Lockstep drives judge staleness on the plant's /clock (wall-time gaps are not
            # sensor dropouts), through the fanout's clock: one /clock subscription.
            self.fanout = DriveFanout(
                context=context, parameter_overrides=_overrides({'use_sim_time': not realtime}))
            self.nodes.append(self.fanout)
            clock = None if realtime else self.fanout.get_clock()
            self.drives = {}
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
            self.mode_manager = None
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
            self.description = None
            if with_description:
                self.description = RobotDescriptionPublisher(context=context)
                self.nodes.append(self.description)
            self.executor = spinning.make_executor(self.nodes, context=context)
        except Exception:
            for node in self.nodes:
                node.destroy_node()
            raise

    def add_node(self, node):
        """Add another node (a recorder, a test probe) to the stack's executor."""
        self.executor.add_node(node)
        self.nodes.append(node)

    def remove_drive(self, joint):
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

    def spin_until(self, predicate, timeout_s, spin_timeout_s=0.05):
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

    def run_for(self, sim_seconds, timeout_s=None):
        """
        Spin until the plant's simulated time has advanced by ``sim_seconds``.

        :param timeout_s: wall-time bound (default 30 s + 20 x sim_seconds).
        :returns: True when the simulated time was reached.
        :raises ValueError: for a stack without plant.
        """
        if self.plant is None:
            raise ValueError('run_for needs a stack with its plant (with_plant=True)')
        end = self.plant.plant.time_s + sim_seconds
        if timeout_s is None:
            timeout_s = 30.0 + 20.0 * sim_seconds
        return self.spin_until(lambda: self.plant.plant.time_s >= end - 1e-9, timeout_s)

    def shutdown(self, ack_timeout_s=STOP_ACK_TIMEOUT_S):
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


def stack_parameters_help(sets, extra=()):
    """
    Return the ``--help`` text on the ROS parameters of a stack's nodes (bringup, session).

    :param sets: a sentence on the parameters the executable sets itself.
    :param extra: ``(node, what)`` of the executable's nodes beyond the stack's.
    """
    params_file = default_params_file()
    params_file = os.path.normpath(params_file) if params_file else '(not found)'
    lines = ['ROS parameters (after --ros-args; -p NAME:=VALUE sets one on every node of the',
             'process, --params-file FILE replaces the package parameter file): those of the',
             "stack's nodes, each listed by its executable's --help:"]
    for node, what in (('sim_plant', 'the simulated plant (sim_plant --help)'),
                       ('<joint>_drive', 'one drive per joint (joint_drive --help)'),
                       ('mode_manager', 'the active mode (mode_manager --help)'),
                       ('trajectory_follower', '/exo/joint_trajectory (trajectory_follower '
                                               '--help)')) + tuple(extra):
        lines.append(textwrap.fill(what, 79, initial_indent='  {:<22}'.format(node),
                                   subsequent_indent=' ' * 24))
    lines.append(textwrap.fill(
        '{} Everything else comes from the parameter file, {}, unless --params-file is '
        'given.'.format(sets, params_file), 79))
    return '\n'.join(lines)


def build_parser():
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


def add_live_view_arguments(parser, flag='--foxglove'):
    """
    Add the live view's options to ``parser``: ``flag``, ``--foxglove-port``, ``--foxglove-host``.

    :param flag: the option that turns the live view on (``--live`` for the session).
    """
    parser.add_argument(flag, dest='foxglove', action='store_true',
                        help='serve the live view, a Foxglove WebSocket server in this process '
                             '(docs/live_view.md; needs the live extra, foxglove-sdk)')
    parser.add_argument('--foxglove-port', type=int, default=8765, metavar='N',
                        help='its TCP port (default %(default)s)')
    parser.add_argument('--foxglove-host', default='127.0.0.1', metavar='H',
                        help='its address (default %(default)s, this machine only)')


def start_live_view(stack, options):
    """
    Compose the live view into ``stack`` if ``options.foxglove`` (see add_live_view_arguments).

    :returns: the :class:`~exo_pneumatic.ros.live_view.LiveView` node, or None.
    :raises ValueError: when foxglove-sdk is missing or the server cannot start.
    """
    if not getattr(options, 'foxglove', False):
        return None
    try:
        from exo_pneumatic.ros.live_view import LiveView
    except ImportError as error:
        raise ValueError('the live view needs foxglove-sdk (pip install foxglove-sdk, or the '
                         'live extra): {}'.format(error)) from None
    try:
        view = LiveView(host=options.foxglove_host, port=options.foxglove_port,
                        context=stack.context)
    except RuntimeError as error:
        raise ValueError('live view on {}:{}: {}'.format(
            options.foxglove_host, options.foxglove_port, error)) from None
    stack.add_node(view)
    return view


def already_running(running):
    """Say that the stack of nodes ``running`` (full names) runs on this ROS domain."""
    return 'a stack already runs on ROS_DOMAIN_ID {}: {}'.format(
        os.environ.get('ROS_DOMAIN_ID', '0'), ', '.join(running))


def find_running_stack(context, joints, wait_s, with_plant=True):
    """
    Look, for up to ``wait_s``, for nodes of a stack already running on the domain.

    :param with_plant: whether a running ``sim_plant`` counts (not for ``--no-plant``).
    :returns: their full names (empty: none seen).
    """
    probe = Node('exo_bringup_probe', context=context)
    try:
        return authority.wait_for_discovery(
            lambda: authority.running_stack(probe, joints, with_plant), wait_s)
    finally:
        probe.destroy_node()


def main(args=None):
    """Run the composed stack until SIGINT / SIGTERM."""
    argv = sys.argv if args is None else list(args)
    options = build_parser().parse_args(remove_ros_args(argv)[1:])
    spinning.init(args=with_default_params_file(argv))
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
