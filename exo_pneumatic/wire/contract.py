"""
The topic contract as data: every topic of the hardware driver and of the drives, no ROS.

What a lab's valve-and-sensor driver publishes and takes (``/joint_states``, the line
pressures, the valve commands, the optional echo of the applied valves), the drives' public
interface (effort, stiffness, drive state, mode, stiffness targets, commands, diagnostics)
and the simulation's own topics, each a frozen :class:`Topic`: its name pattern, message
type, the QoS of its publisher and of its subscribers (:class:`QoS`, plain enums: the rclpy
profiles are built from them in :mod:`exo_pneumatic.runtime.qos`), nominal rate, who
publishes and who takes it, its stamp and its units.  The driver's duties beyond the topics
(the valve watchdog, the closed valves at start and at exit, stamps that never run back,
absolute pressures in Pa) are :data:`OBLIGATIONS`, with their bounds as numbers.

The nodes create their endpoints from these entries
(:mod:`exo_pneumatic.runtime.endpoints`), ``test/test_contract.py`` checks the live stack's
endpoints against them, and the tables of docs/hardware.md are :func:`render_tables`
(:func:`update_document` rewrites them in place).
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import enum
import re

from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.valve_codes import AT_ATMOSPHERE_PA
from exo_pneumatic.model.valve_codes import VALVE_NAMES
from exo_pneumatic.wire import topics


class Reliability(enum.Enum):
    """The DDS reliability of an endpoint."""

    RELIABLE = 'reliable'
    BEST_EFFORT = 'best_effort'


class Durability(enum.Enum):
    """The DDS durability of an endpoint."""

    VOLATILE = 'volatile'
    TRANSIENT_LOCAL = 'transient_local'


class Part(enum.Enum):
    """Which side of the system a topic belongs to."""

    HARDWARE = 'hardware'
    """Between the hardware driver (or ``sim_plant``) and the drives: what a lab implements."""
    DRIVES = 'drives'
    """The drives' and the mode manager's public interface."""
    SIMULATION = 'simulation'
    """Only the simulated plant has these; a hardware driver need not."""


class Stamp(enum.Enum):
    """What a message's ``header.stamp`` means."""

    CYCLE = 'cycle'
    """The time the sample was taken; one stamp for every topic of one cycle; never back."""
    PUBLISHED = 'published'
    """The publisher's clock when it published."""
    START = 'start'
    """When to start (0: now)."""
    IGNORED = 'ignored'
    """The message has a header; its receivers do not read the stamp."""
    NONE = 'none'
    """The message has no header."""


@dataclasses.dataclass(frozen=True)
class QoS:
    """
    The QoS of one endpoint, keep last ``depth``.

    :param reliability: reliable or best effort.
    :param durability: volatile or transient local.
    :param depth: the history depth (keep last).
    """

    reliability: Reliability
    durability: Durability
    depth: int

    def text(self) -> str:
        """Return the QoS in words, e.g. ``reliable, volatile, depth 10``."""
        return '{}, {}, depth {}'.format(self.reliability.value.replace('_', ' '),
                                         self.durability.value.replace('_', ' '), self.depth)

    def serves(self, requested: 'QoS') -> bool:
        """
        Return whether a publisher of this QoS serves a subscription of ``requested`` (DDS).

        A reliable subscription needs a reliable publisher, a transient-local one a
        transient-local publisher; the depth does not match endpoints.
        """
        return ((requested.reliability is not Reliability.RELIABLE
                 or self.reliability is Reliability.RELIABLE)
                and (requested.durability is not Durability.TRANSIENT_LOCAL
                     or self.durability is Durability.TRANSIENT_LOCAL))


SENSOR = QoS(Reliability.BEST_EFFORT, Durability.VOLATILE, 1)
"""Taking measurements: a control loop acts on the newest sample only."""
STATE = QoS(Reliability.RELIABLE, Durability.VOLATILE, 10)
"""Publishing what is measured or computed every cycle: a recorder gets every message."""
COMMAND = STATE
"""Commands (valves, joint commands, mode requests, patient torques)."""
LATCHED = QoS(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, 1)
"""A current value a late joiner gets at once (mode, stiffness targets, drive states)."""
VALVE_TAKER = SENSOR
"""Taking the valve commands: a lost command is superseded by the drive's next one."""
CLOCK_TAKER = QoS(Reliability.BEST_EFFORT, Durability.VOLATILE, 1)
"""rclpy's own ``/clock`` subscription under ``use_sim_time``."""

DRIVER = 'driver'
"""The lab's hardware driver, or ``sim_plant`` in its place."""
PLANT = 'sim_plant'
"""The simulated plant only."""
DRIVE = 'drive'
"""Each ``joint_drive`` (``<joint>_drive`` in ``bringup``)."""
MODE_MANAGER = 'mode_manager'
TRAJECTORY_FOLLOWER = 'trajectory_follower'
ROBOT_DESCRIPTION = 'robot_description_publisher'
USER = 'user'
"""An operator, a user interface, a test or the session's script."""
ANYONE = 'anyone'
"""No node of the package takes it: for recorders, viewers, tools."""


@dataclasses.dataclass(frozen=True)
class Topic:
    """
    One topic of the contract.

    :param key: short identifier, e.g. ``pressure_a``.
    :param pattern: the name, with ``{joint}`` or ``{mode}`` where it varies.
    :param msg_type: the ROS 2 message type, e.g. ``sensor_msgs/msg/JointState``.
    :param part: which side it belongs to (:class:`Part`).
    :param publisher: who publishes it (a role: :data:`DRIVER`, :data:`DRIVE`, ...).
    :param subscribers: who takes it.
    :param publisher_qos: the QoS its publishers offer.
    :param subscriber_qos: the QoS its subscribers ask for.
    :param rate_hz: the nominal rate, Hz (None: on change or on request).
    :param rate: the rate in words.
    :param stamp: what ``header.stamp`` means (:class:`Stamp`).
    :param content: the fields and their units.
    :param required: False for a topic the publisher may leave out (the valve echo, ``/clock``).
    """

    key: str
    pattern: str
    msg_type: str
    part: Part
    publisher: str
    subscribers: tuple[str, ...]
    publisher_qos: QoS
    subscriber_qos: QoS
    rate_hz: float | None
    rate: str
    stamp: Stamp
    content: str
    required: bool = True

    @property
    def per_joint(self) -> bool:
        """Return True when the name holds ``{joint}``."""
        return '{joint}' in self.pattern

    @property
    def per_mode(self) -> bool:
        """Return True when the name holds ``{mode}``."""
        return '{mode}' in self.pattern

    def name(self, joint: str | None = None, mode: str | None = None) -> str:
        """
        Return the topic's name for ``joint`` or ``mode``.

        :raises ValueError: when the pattern needs a joint or a mode that is not given.
        """
        if self.per_joint and joint is None:
            raise ValueError('{} is per joint: give the joint'.format(self.pattern))
        if self.per_mode and mode is None:
            raise ValueError('{} is per mode: give the mode'.format(self.pattern))
        return self.pattern.format(joint=joint, mode=mode)

    def names(self, joints: Sequence[str] = JOINT_NAMES,
              modes: Sequence[str] = ()) -> tuple[str, ...]:
        """
        Return every name of the topic: one per joint, one per mode, or the one.

        :param joints: the joints (default the twelve).
        :param modes: the modes (the drives' ``MODES``) for a per-mode topic.
        """
        if self.per_joint:
            return tuple(self.name(joint=joint) for joint in joints)
        if self.per_mode:
            return tuple(self.name(mode=mode) for mode in modes)
        return (self.pattern,)

    def matches(self, name: str) -> bool:
        """Return True when ``name`` is this topic for some joint or mode."""
        regex = re.escape(self.pattern).replace(r'\{joint\}', '[^/]+').replace(
            r'\{mode\}', '[^/]+')
        return re.fullmatch(regex, name) is not None


@dataclasses.dataclass(frozen=True)
class Service:
    """
    One service of the drives' interface (``std_srvs/srv/Trigger`` all).

    :param pattern: the name, with ``{joint}`` or ``{mode}`` where it varies.
    :param srv_type: the service type.
    :param server: who offers it.
    :param what: what it does.
    """

    pattern: str
    srv_type: str
    server: str
    what: str


@dataclasses.dataclass(frozen=True)
class Obligation:
    """
    One duty of a hardware driver beyond its topics' names, types and QoS.

    :param key: short identifier, e.g. ``valve_watchdog``.
    :param clause: the duty in one sentence.
    :param topics: the keys of the topics it binds.
    :param bound: its figure (None: none).
    :param unit: the figure's unit.
    """

    key: str
    clause: str
    topics: tuple[str, ...]
    bound: float | None = None
    unit: str = ''


NOMINAL_RATE_HZ = 200.0
"""The rate of ``/joint_states``, the pressures and the echo, Hz (the drives' control rate)."""
VALVE_TIMEOUT_S = 0.1
"""A joint whose last valve command is older than this has both valves closed, s."""
OPEN_VALVE_TIMEOUT_S = 0.02
"""A joint in a pulse whose last command is older than this is closed, s: a drive renews such
a command every cycle, so a link lost in the middle of a pulse ends the pulse within this
time, not the valve watchdog's (four periods of the nominal rate)."""
STALE_TIMEOUT_S = 0.025
"""A drive holds (valves closed) on an input older than this (its ``stale_timeout_s``), s."""
PRESSURE_RANGE_PA = (0.0, 2e6)
"""A pressure reading outside this range, Pa absolute, makes the drive hold."""
VALVE_CODES = tuple(sorted(VALVE_NAMES))
"""The valve codes of a line: 0 closed, 1 supply, 2 vacuum, 3 atmosphere."""
KEEPALIVE_S = 0.04
"""A drive sends its valve command on change and at least this often (``valve_keepalive_s``)."""

_HW = (Part.HARDWARE, DRIVER)

JOINT_STATES = Topic(
    'joint_states', topics.JOINT_STATES, 'sensor_msgs/msg/JointState', *_HW, (DRIVE,),
    STATE, SENSOR, NOMINAL_RATE_HZ, 'every cycle, 200 Hz', Stamp.CYCLE,
    '`name` the joints served; `position` rad (the encoder), `velocity` rad/s, `effort` the '
    'pneumatic torque Q_p, N m (empty if not known)')
PRESSURE_A = Topic(
    'pressure_a', topics.joint_topic('{joint}', 'pressure_a'), 'sensor_msgs/msg/FluidPressure',
    *_HW, (DRIVE,), STATE, SENSOR, NOMINAL_RATE_HZ, 'every cycle, 200 Hz', Stamp.CYCLE,
    '`fluid_pressure` of line a, Pa absolute, in [0, 2 MPa]; `variance` Pa^2 (0: unknown)')
PRESSURE_B = dataclasses.replace(
    PRESSURE_A, key='pressure_b', pattern=topics.joint_topic('{joint}', 'pressure_b'),
    content=PRESSURE_A.content.replace('line a', 'line b'))
VALVES = Topic(
    'valves', topics.joint_topic('{joint}', 'valves'), 'std_msgs/msg/UInt8MultiArray',
    Part.HARDWARE, DRIVE, (DRIVER,), COMMAND, VALVE_TAKER, None,
    'on change (and twice again), every cycle in a pulse, at least every 40 ms; every '
    'cycle in lockstep', Stamp.NONE,
    '`data` = [line_a, line_b], each 0 closed, 1 supply, 2 vacuum, 3 atmosphere')
VALVE_STATES = Topic(
    'valve_states', topics.VALVE_STATES, 'sensor_msgs/msg/JointState', *_HW, (DRIVE,),
    STATE, SENSOR, NOMINAL_RATE_HZ, 'every cycle, 200 Hz', Stamp.CYCLE,
    '`name` `<joint>/line_a`, `<joint>/line_b` per joint; `position` the valve code applied '
    '(0-3), `velocity` for how long, s', required=False)

EFFORT = Topic(
    'effort', topics.joint_topic('{joint}', 'effort'), 'std_msgs/msg/Float64', Part.DRIVES,
    DRIVE, (ANYONE,), STATE, STATE, NOMINAL_RATE_HZ, 'every cycle', Stamp.NONE,
    'Q_p (eq. 2) from the measured pressures, N m')
STIFFNESS = dataclasses.replace(
    EFFORT, key='stiffness', pattern=topics.joint_topic('{joint}', 'stiffness'),
    content='K (eq. 14) of the trapped air at the current deviation, N m/rad')
PRESSURE_TARGETS = Topic(
    'pressure_targets', topics.joint_topic('{joint}', 'pressure_targets'),
    'std_msgs/msg/Float64MultiArray', Part.DRIVES, DRIVE, (ANYONE,), STATE, STATE, 20.0,
    'every `aux_publish_divider` (10) cycles', Stamp.NONE,
    '`data` = [p_a, p_b] the drive regulates to, Pa (NaN: line open)')
SET_POSITION = dataclasses.replace(
    PRESSURE_TARGETS, key='set_position', pattern=topics.joint_topic('{joint}', 'set_position'),
    msg_type='std_msgs/msg/Float64', subscribers=(TRAJECTORY_FOLLOWER,),
    content='where the chambers are trapped, rad')
TRACKING_ERROR = dataclasses.replace(
    SET_POSITION, key='tracking_error', pattern=topics.joint_topic('{joint}', 'tracking_error'),
    subscribers=(ANYONE,), rate='with `set_position`, in the commanded modes',
    content='command - position, rad (robot_in_charge, assist_as_needed)')
DRIVE_STATE = Topic(
    'drive_state', topics.joint_topic('{joint}', 'drive_state'), 'std_msgs/msg/String',
    Part.DRIVES, DRIVE, (MODE_MANAGER,), LATCHED, LATCHED, None, 'on change', Stamp.NONE,
    '`ok: <mode>`, `degraded: ...` or `hold: <reason>`')
DIAGNOSTICS = Topic(
    'diagnostics', topics.DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', Part.DRIVES,
    DRIVE, (ANYONE,), STATE, STATE, 1.0, 'one status per joint every `diagnostics_period_s` '
    '(1 s)', Stamp.PUBLISHED, 'one `DiagnosticStatus` per joint: OK / WARN / ERROR')
MODE = Topic(
    'mode', topics.MODE, 'std_msgs/msg/String', Part.DRIVES, MODE_MANAGER,
    (DRIVE, TRAJECTORY_FOLLOWER), LATCHED, LATCHED, None, 'on change', Stamp.NONE,
    'the active mode: `patient_in_charge`, `robot_in_charge` or `assist_as_needed`')
MODE_REQUEST = Topic(
    'mode_request', topics.MODE_REQUEST, 'std_msgs/msg/String', Part.DRIVES, USER,
    (MODE_MANAGER,), COMMAND, COMMAND, None, 'on request', Stamp.NONE, 'the mode wanted')
STIFFNESS_TARGETS = Topic(
    'stiffness_targets', topics.stiffness_targets('{mode}'), 'sensor_msgs/msg/JointState',
    Part.DRIVES, MODE_MANAGER, (DRIVE,), LATCHED, LATCHED, None, 'on change', Stamp.IGNORED,
    '`name` the joints, `effort` the stiffness asked for in that mode, N m/rad (0: the least)')
STOPPED = Topic(
    'stopped', topics.STOPPED, 'std_msgs/msg/Bool', Part.DRIVES, MODE_MANAGER, (DRIVE,),
    LATCHED, LATCHED, None, 'on change', Stamp.NONE,
    'true while `/exo/stop` holds every drive')
DEADMAN = Topic(
    'deadman', topics.DEADMAN, 'std_msgs/msg/Bool', Part.DRIVES, USER, (MODE_MANAGER,),
    COMMAND, SENSOR, None, 'at least every `deadman_timeout_s` (when > 0)', Stamp.NONE,
    'true: the operator holds the dead-man switch')
JOINT_COMMAND = Topic(
    'joint_command', topics.JOINT_COMMAND, 'sensor_msgs/msg/JointState', Part.DRIVES, USER,
    (DRIVE, TRAJECTORY_FOLLOWER), COMMAND, COMMAND, None,
    'on request; 200 Hz from the trajectory follower', Stamp.IGNORED,
    '`name`, `position` the desired positions, rad (a subset allowed)')
JOINT_TRAJECTORY = Topic(
    'joint_trajectory', topics.JOINT_TRAJECTORY, 'trajectory_msgs/msg/JointTrajectory',
    Part.DRIVES, USER, (TRAJECTORY_FOLLOWER,), COMMAND, COMMAND, None, 'on request',
    Stamp.START, 'waypoints by name: positions rad, velocities rad/s, `time_from_start` s')
ROBOT_DESCRIPTION_TOPIC = Topic(
    'robot_description', topics.ROBOT_DESCRIPTION, 'std_msgs/msg/String', Part.DRIVES,
    ROBOT_DESCRIPTION, (ANYONE,), LATCHED, LATCHED, None, 'once', Stamp.NONE,
    'the URDF of the two arms')

HUMAN_TORQUE = Topic(
    'human_torque', topics.HUMAN_TORQUE, 'sensor_msgs/msg/JointState', Part.SIMULATION, USER,
    (PLANT,), COMMAND, COMMAND, None, 'on request', Stamp.IGNORED,
    '`name`, `effort` the torque the simulated patient applies, N m')
PATIENT_TARGET = dataclasses.replace(
    HUMAN_TORQUE, key='patient_target', pattern=topics.PATIENT_TARGET,
    content='`name`, `position` where the simulated patient wants the joint, rad (NaN: '
            'releases)')
INTERACTION_TORQUE = Topic(
    'interaction_torque', topics.INTERACTION_TORQUE, 'sensor_msgs/msg/JointState',
    Part.SIMULATION, PLANT, (ANYONE,), STATE, STATE, NOMINAL_RATE_HZ, 'every cycle',
    Stamp.CYCLE, "`name`, `effort` the patient's torque applied (Q_h), N m")
CLOCK = Topic(
    'clock', topics.CLOCK, 'rosgraph_msgs/msg/Clock', Part.SIMULATION, PLANT, (DRIVE,),
    STATE, CLOCK_TAKER, NOMINAL_RATE_HZ, 'every cycle', Stamp.NONE,
    '`clock` the simulated time of the cycle (nodes with `use_sim_time`)', required=False)

TOPICS = (JOINT_STATES, PRESSURE_A, PRESSURE_B, VALVES, VALVE_STATES, EFFORT, STIFFNESS,
          PRESSURE_TARGETS, SET_POSITION, TRACKING_ERROR, DRIVE_STATE, DIAGNOSTICS, MODE,
          MODE_REQUEST, STIFFNESS_TARGETS, STOPPED, DEADMAN, JOINT_COMMAND, JOINT_TRAJECTORY,
          ROBOT_DESCRIPTION_TOPIC, HUMAN_TORQUE, PATIENT_TARGET, INTERACTION_TORQUE, CLOCK)
"""Every topic of the contract."""

SERVICES = (
    Service(topics.joint_topic('{joint}', 'reset_faults'), 'std_srvs/srv/Trigger', DRIVE,
            "clears the drive's latched faults; it resynchronises to the measured pressures"),
    Service(topics.set_mode_service('{mode}'), 'std_srvs/srv/Trigger', MODE_MANAGER,
            'switches to the mode (the answer says whether, and why not)'),
    Service(topics.STOP_SERVICE, 'std_srvs/srv/Trigger', MODE_MANAGER,
            'every drive to its safe state, latched on `/exo/stopped`'),
    Service(topics.RESUME_SERVICE, 'std_srvs/srv/Trigger', MODE_MANAGER,
            'the drives resynchronise and run on'),
)
"""The services of the drives' interface."""

OBLIGATIONS = (
    Obligation('closed_at_start', 'Both valves of every joint are closed from the start of the '
               'driver until a drive commands otherwise.', ('valves',)),
    Obligation('valve_watchdog', 'A joint whose last valve command is older than {:g} s has '
               'both valves closed, until the next command.'.format(VALVE_TIMEOUT_S),
               ('valves',), VALVE_TIMEOUT_S, 's'),
    Obligation('open_valve_watchdog', 'A joint in a pulse (supply or vacuum open, or '
               'atmosphere on a line more than {:g} kPa from it) whose last valve command is '
               'older than {:g} s has both valves closed: the drives renew such a command '
               'every cycle.'.format(1e-3 * AT_ATMOSPHERE_PA, OPEN_VALVE_TIMEOUT_S),
               ('valves',), OPEN_VALVE_TIMEOUT_S, 's'),
    Obligation('malformed_command', 'A valve command that is not two codes 0-3 closes both '
               'valves of that joint.', ('valves',)),
    Obligation('closed_at_exit', 'Both valves of every joint are closed when the driver stops '
               '(Ctrl-C, SIGTERM, an error).', ('valves',)),
    Obligation('valve_codes', 'A line applies the code it was given: 0 closed, 1 supply, '
               '2 vacuum, 3 atmosphere; the echo reports the code applied.',
               ('valves', 'valve_states')),
    Obligation('rate', 'Every joint served is in each `/joint_states` and has both pressures, '
               'at the nominal rate; a drive holds on an input older than {:g} s.'.format(
                   STALE_TIMEOUT_S), ('joint_states', 'pressure_a', 'pressure_b'),
               STALE_TIMEOUT_S, 's'),
    Obligation('stamps', 'Every message of a cycle carries the time its sample was taken; '
               'stamps never run back and the pressures carry the stamp of their '
               '`/joint_states`.', ('joint_states', 'pressure_a', 'pressure_b',
                                    'valve_states')),
    Obligation('pressure_units', 'Pressures are absolute, in Pa, within [{:g}, {:g}] Pa; a '
               'reading outside makes the drive hold.'.format(*PRESSURE_RANGE_PA),
               ('pressure_a', 'pressure_b'), PRESSURE_RANGE_PA[1], 'Pa'),
    Obligation('one_driver', 'One publisher per topic: a drive holds while a second node '
               'publishes its pressures, `/joint_states` or its valves.',
               ('joint_states', 'pressure_a', 'pressure_b', 'valves')),
)
"""The hardware driver's duties, in the order of docs/hardware.md."""


def topic(key: str) -> Topic:
    """
    Return the topic of ``key``.

    :raises KeyError: for a key no topic has.
    """
    for entry in TOPICS:
        if entry.key == key:
            return entry
    raise KeyError(key)


def obligation(key: str) -> Obligation:
    """
    Return the obligation of ``key``.

    :raises KeyError: for a key no obligation has.
    """
    for entry in OBLIGATIONS:
        if entry.key == key:
            return entry
    raise KeyError(key)


def topics_of(part: Part) -> tuple[Topic, ...]:
    """Return the topics of one :class:`Part`, in the order of :data:`TOPICS`."""
    return tuple(entry for entry in TOPICS if entry.part is part)


def find(name: str) -> Topic | None:
    """Return the topic ``name`` is an instance of (None: not in the contract)."""
    for entry in TOPICS:
        if entry.matches(name):
            return entry
    return None


def _short_type(msg_type: str) -> str:
    return msg_type.replace('/msg/', '/')


def _row(cells: Sequence[str]) -> str:
    return '| ' + ' | '.join(cells) + ' |'


def render_topics(part: Part) -> str:
    """Return the Markdown table of the topics of ``part`` (docs/hardware.md)."""
    lines = [_row(('topic', 'type', 'publisher → subscribers', 'publisher QoS',
                   'subscriber QoS', 'rate', 'stamp', 'content, units')),
             _row(('---',) * 8)]
    for entry in topics_of(part):
        optional = '' if entry.required else ' (optional)'
        lines.append(_row((
            '`{}`{}'.format(entry.pattern.replace('{', '<').replace('}', '>'), optional),
            '`{}`'.format(_short_type(entry.msg_type)),
            '{} → {}'.format(entry.publisher, ', '.join(entry.subscribers)),
            entry.publisher_qos.text(), entry.subscriber_qos.text(), entry.rate,
            entry.stamp.value, entry.content)))
    return '\n'.join(lines)


def render_obligations() -> str:
    """Return the Markdown table of :data:`OBLIGATIONS` (docs/hardware.md)."""
    lines = [_row(('clause', 'duty', 'topics', 'bound')), _row(('---',) * 4)]
    for entry in OBLIGATIONS:
        bound = '' if entry.bound is None else '{:g} {}'.format(entry.bound, entry.unit)
        lines.append(_row(('`{}`'.format(entry.key), entry.clause,
                           ', '.join('`{}`'.format(key) for key in entry.topics), bound)))
    return '\n'.join(lines)


def render_tables() -> dict[str, str]:
    """Return every generated table of docs/hardware.md by its marker name."""
    tables = {'topics:' + part.value: render_topics(part) for part in Part}
    tables['obligations'] = render_obligations()
    return tables


_BLOCK_RE = re.compile(r'(<!-- contract:(?P<name>[a-z:]+) -->\n)(.*?)(\n<!-- /contract -->)',
                       re.DOTALL)


def update_document(text: str) -> str:
    """
    Return ``text`` with each generated table replaced by :func:`render_tables`'.

    A table sits between ``<!-- contract:<name> -->`` and ``<!-- /contract -->``.

    :raises ValueError: for a marker name :func:`render_tables` does not make.
    """
    tables = render_tables()

    def replace(match: re.Match[str]) -> str:
        name = match.group('name')
        if name not in tables:
            raise ValueError('unknown contract table {!r}'.format(name))
        return match.group(1) + tables[name] + match.group(4)
    return _BLOCK_RE.sub(replace, text)


def write_document(path: str) -> bool:
    """
    Rewrite the generated tables of the Markdown file ``path``.

    :returns: True when the file changed.
    """
    with open(path, encoding='utf-8') as stream:
        text = stream.read()
    updated = update_document(text)
    if updated != text:
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(updated)
    return updated != text
