"""
``mode_manager``: patient in charge, robot in charge or assist as needed, for every drive.

Users request a mode on ``/exo/mode_request`` (``std_msgs/String``: ``patient_in_charge``,
``robot_in_charge`` or ``assist_as_needed``); anything else is rejected with a log line naming
the allowed values and the active mode does not change.  The active mode is latched on
``/exo/mode`` (reliable, transient local, depth 1), so a late joiner or a restarted drive
learns it at once.

The targets of each mode are split between the manager and the drives:

* the manager publishes, latched, the stiffness each joint must have in each mode on
  ``/exo/stiffness_targets/<mode>`` (``sensor_msgs/JointState``: ``name`` = joints,
  ``effort`` = stiffness in N m/rad; 0 = the least the drive can make); in
  assist_as_needed the target is the ceiling of the stiffness the drives adapt (from the
  patient_in_charge target up);
* each drive computes its torque target from its own gravity model (compensation at its set
  position) and, in robot_in_charge, from the commanded position.

Switching is bumpless in the drives: their chamber references ramp from the measured state
at a bounded torque change per cycle, and a request during a transition retargets the ramp
from wherever it is.

A burst of requests costs one switch: a switch is followed by at least
``min_switch_interval_s`` without another; requests within it are coalesced, and when it ends
the last one is applied if it differs from the active mode (the last request wins).  One log
line per switch and one per coalesced burst.

One authority: a manager that finds another publisher of ``/exo/mode``, or another node of its
name, on the domain when it starts refuses to run (exit status 2, naming it); one that finds
one within ``authority_watch_s`` of its start (two started together, or one whose discovery
was slow) gives way the same way, so the one that ran first stays; the drives hold while two
publish.

Services (``std_srvs/Trigger``; the answer says whether it was done and, when not, why):

* ``/exo/set_mode/patient_in_charge``, ``/exo/set_mode/robot_in_charge`` and
  ``/exo/set_mode/assist_as_needed``: as a request on ``/exo/mode_request``; the two modes in
  which the drives move the arm (robot_in_charge, assist_as_needed) are refused while the
  exoskeleton is stopped, while the dead-man input is enabled and not held, or while a drive
  holds with a latched fault, is degraded or sees a conflict (the answer names the joint and
  its state);
* ``/exo/stop``: every drive to its safe state (both valves closed), latched on
  ``/exo/stopped`` (``std_msgs/Bool``) so that a drive started later holds too, until
* ``/exo/resume``: the drives resynchronise to the measured pressures (bumpless) and run on.

Dead-man (``deadman_timeout_s`` > 0): in robot_in_charge and assist_as_needed an operator must
keep publishing ``true`` on ``/exo/deadman`` (``std_msgs/Bool``); when no ``true`` has come for
the timeout (or a ``false`` comes) the manager falls back to patient_in_charge, bumplessly, and
says so.
"""


import functools
import random
import time
from typing import Any

from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import COMMANDED_MODES
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.drive_control import validate_mode
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.runtime import authority
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_msgs.msg import String
from std_srvs.srv import Trigger

DEFAULT_STIFFNESS_NM_PER_RAD = {PATIENT_IN_CHARGE: 0.0, ROBOT_IN_CHARGE: 15.0,
                                ASSIST_AS_NEEDED: 15.0}
"""Stiffness targets per mode, N m/rad; assist_as_needed's is the ceiling it adapts up to."""

AUTHORITY_POLL_S = 0.25
"""How often the manager looks at the graph while it watches for another authority, s."""
AUTHORITY_WATCH_S = 10.0
"""How long the ``mode_manager`` executable watches for another mode authority after its
start, s (its ``authority_watch_s``)."""
DISCOVERY_WAIT_S = 5.0
"""How long ``mode_manager`` looks for another mode authority before starting, s (it stops
looking as soon as it finds one).  Longer than bringup's: on a loaded machine a full CI run
once saw no name of a running stack within 2.5 s, and a manager starts once a session."""

PENDING_CHECK_PERIOD_S = 0.02
"""How often a coalesced request and the dead-man are checked, s (node clock)."""


class ModeManager(Node):
    """
    The mode manager.

    :param node_name: node name (default ``mode_manager``).
    :param authority_watch_s: the default of its ``authority_watch_s`` parameter, s (0: it
        never gives way; the ``mode_manager`` executable passes :data:`AUTHORITY_WATCH_S`).
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: for an invalid initial mode or joint list.
    """

    def __init__(self, node_name: str = 'mode_manager', authority_watch_s: float = 0.0,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        initial = declare(self, 'initial_mode', PATIENT_IN_CHARGE,
                          'mode at start-up: ' + ', '.join(MODES),
                          read_only=True)
        validate_mode(initial)
        names = declare(self, 'joint_names', list(JOINT_NAMES),
                        'joints the stiffness targets are published for', read_only=True)
        for name in names:
            validate_joint_name(name)
        self.joint_names = list(names)
        self.stiffness: dict[str, float] = {}
        for mode in MODES:
            self.stiffness[mode] = declare(
                self, '{}.stiffness_nm_per_rad'.format(mode), DEFAULT_STIFFNESS_NM_PER_RAD[mode],
                'stiffness every joint is asked for in {} (0 = least), N m/rad'.format(mode),
                0.0, 100.0)
        self.min_switch_interval_s = declare(
            self, 'min_switch_interval_s', 1.0,
            'a switch is followed by at least this long without another; requests within '
            'it are coalesced, the last one wins, s', 0.0, 60.0)
        self.deadman_timeout_s = declare(
            self, 'deadman_timeout_s', 0.0,
            'robot_in_charge and assist_as_needed need a true on /exo/deadman at least this '
            'often, else the manager falls back to patient_in_charge, s (0 = no dead-man)',
            0.0, 60.0)
        self.authority_watch_s = declare(
            self, 'authority_watch_s', authority_watch_s,
            'for this long after its start the manager gives way (exit status 2) when another '
            'mode authority appears, s (0 = never; the mode_manager executable: '
            '{:g})'.format(AUTHORITY_WATCH_S), 0.0, 600.0, read_only=True)
        self.gave_way_to: list[str] | None = None
        self.rejections = RejectionLog(self.get_logger().warning)
        self._pub_mode = endpoints.publisher(self, contract.MODE)
        self._pub_stopped = endpoints.publisher(self, contract.STOPPED)
        self.stopped = False
        self._deadman_s: float | None = None
        self.drive_states: dict[str, str] = {}
        for joint in self.joint_names:
            endpoints.subscription(self, contract.DRIVE_STATE,
                                   functools.partial(self._on_drive_state, joint), joint=joint)
        endpoints.subscription(self, contract.DEADMAN, self._on_deadman)
        for mode in MODES:
            self.create_service(Trigger, topics.set_mode_service(mode),
                                functools.partial(self._on_set_mode_service, mode))
        self.create_service(Trigger, topics.STOP_SERVICE, self._on_stop)
        self.create_service(Trigger, topics.RESUME_SERVICE, self._on_resume)
        self._pub_targets = {mode: endpoints.publisher(self, contract.STIFFNESS_TARGETS, mode=mode)
                             for mode in MODES}
        endpoints.subscription(self, contract.MODE_REQUEST, self._on_request)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.mode = initial
        self.switches = 0
        self.coalesced = 0
        self.deadman_fallbacks = 0
        self._pending: str | None = None
        self._last_switch_s = -float('inf')
        # The node clock, as the switch interval and the dead-man timeout.
        self.create_timer(PENDING_CHECK_PERIOD_S, self._apply_pending)
        self._watch_until = time.monotonic() + self.authority_watch_s
        self._watch_timer: Timer | None = None
        self._give_way_at: float | None = None
        if self.authority_watch_s > 0.0:
            # Wall time: the graph is real whatever clock the node runs on.
            self._watch_timer = self.create_timer(
                AUTHORITY_POLL_S, self._watch_authority,
                clock=Clock(clock_type=ClockType.STEADY_TIME))
        for mode in MODES:
            self._publish_targets(mode)
        self._pub_mode.publish(String(data=self.mode))
        self._pub_stopped.publish(Bool(data=False))
        self.get_logger().info('active mode: {}'.format(self.mode))

    def other_authorities(self) -> list[str]:
        """Return the names of the other mode authorities this node sees (sorted)."""
        mine = authority.full_name(self.get_namespace(), self.get_name())
        # Until its node's name has been discovered too, an endpoint has no name to give.
        publishers = authority.named_publishers(self, topics.MODE)
        others = {name for name in publishers if name != mine}
        nodes = [authority.full_name(namespace, name)
                 for name, namespace in self.get_node_names_and_namespaces()]
        if publishers.count(mine) > 1 or nodes.count(mine) > 1:
            others.add(mine)  # another node of this very name
        return sorted(others)

    def _watch_authority(self) -> None:
        now = time.monotonic()
        if now > self._watch_until and self._give_way_at is None:
            assert self._watch_timer is not None  # this is its callback
            self._watch_timer.cancel()
            return
        others = self.other_authorities()
        if not others or self.gave_way_to is not None:
            self._give_way_at = None
            return
        if self._give_way_at is None:
            # Two managers started together see each other at about the same moment: each
            # waits a random moment and looks again, so that usually one of them stays.
            self._give_way_at = now + random.uniform(0.0, 4.0 * AUTHORITY_POLL_S)
            return
        if now >= self._give_way_at:
            self.gave_way_to = others
            self.get_logger().error(
                'another mode authority appeared: {}; this manager started less than {:g} s '
                'ago and gives way (exit status 2): one mode authority per domain'.format(
                    ', '.join(others), self.authority_watch_s))
            spinning.request_exit(2)

    def _publish_targets(self, mode: str) -> None:
        self._pub_targets[mode].publish(JointState(
            name=self.joint_names, effort=[float(self.stiffness[mode])] * len(self.joint_names)))

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        for param in params:
            if param.name == 'min_switch_interval_s':
                self.min_switch_interval_s = param.value
            elif param.name == 'deadman_timeout_s':
                self.deadman_timeout_s = param.value
            for mode in MODES:
                if param.name == '{}.stiffness_nm_per_rad'.format(mode):
                    self.stiffness[mode] = float(param.value)
                    self._publish_targets(mode)

    def _on_request(self, msg: String) -> None:
        try:
            mode = validate_mode(msg.data)
        except ValueError:
            self.rejections.reject('mode_request: unknown mode',
                                   '{!r}; allowed values: {}'.format(msg.data, ', '.join(MODES)))
            return
        refusal = self.refusal(mode)
        if refusal is not None:
            self.rejections.reject('mode_request: refused', '{}: {}'.format(mode, refusal))
            return
        self._take(mode)

    def refusal(self, mode: str) -> str | None:
        """Return why a switch to ``mode`` is refused now, or None."""
        if mode not in COMMANDED_MODES:
            return None  # patient_in_charge is the way back: never refused
        if self.stopped:
            return 'the exoskeleton is stopped: call {} first'.format(topics.RESUME_SERVICE)
        if self.deadman_timeout_s > 0.0 and not self._deadman_held():
            return 'the dead-man input {} is not held'.format(topics.DEADMAN)
        for joint in self.joint_names:
            state = self.drive_states.get(joint, '')
            if state.startswith(('hold: fault', 'degraded', 'hold: conflict')):
                return '{} {}'.format(joint, state)
        return None

    def _take(self, mode: str) -> str:
        """Apply ``mode`` now, or coalesce it within the switch interval; return what happened."""
        if self._now_s() - self._last_switch_s < self.min_switch_interval_s:
            if self._pending is None:
                self.get_logger().info('mode requests within {:g} s of a switch are coalesced; '
                                       'the last one wins'.format(self.min_switch_interval_s))
            self._pending = mode
            self.coalesced += 1
            return 'queued: applied when the switch interval ends'
        if mode == self.mode:
            # A repeated request re-asserts the active mode (no switch): the manager is the
            # authority, so drives that another publisher of /exo/mode misled converge again.
            self._pub_mode.publish(String(data=mode))
            return 'already in {}'.format(mode)
        self.request(mode)
        return 'switched to {}'.format(mode)

    # -- services and the dead-man ------------------------------------------------------------

    def _on_drive_state(self, joint: str, msg: String) -> None:
        self.drive_states[joint] = msg.data

    def _on_set_mode_service(self, mode: str, request: Trigger.Request,
                             response: Trigger.Response) -> Trigger.Response:
        return self._on_set_mode(mode, response)

    def _on_set_mode(self, mode: str, response: Trigger.Response) -> Trigger.Response:
        refusal = self.refusal(mode)
        response.success = refusal is None
        response.message = 'refused: ' + refusal if refusal else self._take(mode)
        if refusal:
            self.get_logger().warning('set_mode {} refused: {}'.format(mode, refusal))
        return response

    def _on_stop(self, request: Trigger.Request,
                 response: Trigger.Response) -> Trigger.Response:
        if not self.stopped:
            self.stopped = True
            self._pub_stopped.publish(Bool(data=True))
            self.get_logger().warning('stop: every drive holds with its valves closed until '
                                      '{}'.format(topics.RESUME_SERVICE))
        response.success = True
        response.message = 'stopped: every drive holds with its valves closed'
        return response

    def _on_resume(self, request: Trigger.Request,
                   response: Trigger.Response) -> Trigger.Response:
        if self.stopped:
            self.stopped = False
            self._pub_stopped.publish(Bool(data=False))
            self.get_logger().info('resume: the drives resynchronise and run on')
            response.message = 'resumed in {}'.format(self.mode)
        else:
            response.message = 'not stopped'
        response.success = True
        return response

    def _on_deadman(self, msg: Bool) -> None:
        if msg.data:
            self._deadman_s = self._now_s()
        else:
            self._deadman_s = None
            self._check_deadman()

    def _deadman_held(self) -> bool:
        return (self._deadman_s is not None
                and self._now_s() - self._deadman_s <= self.deadman_timeout_s)

    def _check_deadman(self) -> None:
        if (self.deadman_timeout_s > 0.0 and self.mode in COMMANDED_MODES
                and not self._deadman_held()):
            self.get_logger().warning('dead-man {} lapsed: falling back to {}'.format(
                topics.DEADMAN, PATIENT_IN_CHARGE))
            self.deadman_fallbacks += 1
            self.request(PATIENT_IN_CHARGE)

    def _now_s(self) -> float:
        # The node's clock: simulated time under use_sim_time, so that the interval holds in
        # a simulation running faster than real time too.
        return self.get_clock().now().nanoseconds * 1e-9

    @property
    def pending(self) -> str | None:
        """Return the coalesced request that waits for the switch interval to end, or None."""
        return self._pending

    def _apply_pending(self) -> None:
        self._check_deadman()
        if self._pending is not None and self.refusal(self._pending) is not None:
            self._pending = None
        if (self._pending is not None
                and self._now_s() - self._last_switch_s >= self.min_switch_interval_s):
            mode, self._pending = self._pending, None
            if mode != self.mode:
                self.request(mode)
            else:
                self._pub_mode.publish(String(data=mode))  # re-asserted, as on a repeat

    def request(self, mode: str) -> None:
        """
        Switch to ``mode`` and publish it.

        :raises ValueError: for an unknown mode.
        """
        validate_mode(mode)
        self.mode = mode
        self.switches += 1
        self._last_switch_s = self._now_s()
        self._pending = None
        self._pub_mode.publish(String(data=mode))
        self.get_logger().info('active mode: {}'.format(mode))


def other_mode_publishers(context: Context | None, wait_s: float,
                          node_name: str = 'mode_manager') -> list[str]:
    """
    Look, for up to ``wait_s``, for another mode authority already on the domain.

    That is a publisher of ``/exo/mode``, or a node named ``node_name``: a stack's node names
    are known as soon as its participant is, its endpoints only once each has been announced,
    which for a whole stack can take seconds on a loaded machine.

    :returns: their full node names (empty: none seen).
    """
    probe = Node('exo_mode_manager_probe', context=context)

    def others() -> list[str]:
        # Until its node's name has been discovered too, an endpoint has no name to give.
        named = authority.named_publishers(probe, topics.MODE)
        return sorted(set(named) | set(authority.nodes_named(probe, [node_name])))
    try:
        # Seen, but not yet named (a loaded graph may take longer than the wait to tell).
        return (authority.wait_for_discovery(others, wait_s)
                or ['a node whose name is not discovered yet' if authority.UNKNOWN_NODE in name
                    else name for name in authority.publisher_names(probe, topics.MODE)])
    finally:
        probe.destroy_node()


def _refuse_a_second_authority() -> str | None:
    others = other_mode_publishers(None, DISCOVERY_WAIT_S)
    if others:
        return ('another mode manager runs: {} (it publishes {} or has this name). One mode '
                'authority per domain: stop it first.'.format(', '.join(others), topics.MODE))
    return None


def _standalone_manager(**kwargs: Any) -> ModeManager:
    return ModeManager(authority_watch_s=AUTHORITY_WATCH_S, **kwargs)


def main(args: list[str] | None = None) -> int:
    """Run the mode manager (``ros2 run exo_pneumatic mode_manager``)."""
    return spinning.run_node(
        'mode_manager', _standalone_manager, args=args, preflight=_refuse_a_second_authority,
        description='Patient in charge, robot in charge or assist as needed, for every drive '
                    'at once: takes '
                    '/exo/mode_request, latches /exo/mode and the stiffness targets. Refuses '
                    'to start (exit status 2) when another node publishes /exo/mode or is named '
                    'mode_manager, and gives way (exit status 2) to one that appears within '
                    'authority_watch_s of its start.',
        example='ros2 run exo_pneumatic mode_manager --ros-args '
                '-p initial_mode:=patient_in_charge')
