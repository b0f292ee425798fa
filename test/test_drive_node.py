"""
The drive node alone against fake inputs: bad input is rejected, stale input holds.

The test plays the plant: it publishes ``/joint_states`` and both pressures for one joint and
reads what the drive commands.  Every rejection must be logged (counted per cause), the drive
must never crash, and its documented safe state is both valves closed (``hold: <reason>``).
"""

import math
import struct
import time

from exo_pneumatic.ros.drive_node import JointDrive
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.runtime.spinning import make_executor
from exo_pneumatic.wire import topics
from probe import Probe
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray

JOINT = 'right_j5'


class FakePlant:
    """Publish one joint's measurements and spin the drive until it answers."""

    def __init__(self, context):
        self.drive = JointDrive(node_name='drive_under_test', joint=JOINT, context=context)
        self.probe = Probe(context, {
            topics.joint_topic(JOINT, 'valves'): UInt8MultiArray,
            topics.joint_topic(JOINT, 'drive_state'): String})
        self.executor = make_executor([self.drive, self.probe], context=context)
        self.js = self.probe.publisher(JointState, topics.JOINT_STATES)
        self.pa = self.probe.publisher(FluidPressure, topics.joint_topic(JOINT, 'pressure_a'))
        self.pb = self.probe.publisher(FluidPressure, topics.joint_topic(JOINT, 'pressure_b'))
        self.time_s = 0.0

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def send(self, position=0.0, pa=150e3, pb=100e3, names=None, positions=None,
             velocities=None, stamped=True):
        """Publish one cycle and spin until the drive's cycle count or state changes."""
        self.time_s += 0.005
        stamp = self.drive.get_clock().now().to_msg()
        stamp.sec, stamp.nanosec = int(self.time_s), int((self.time_s % 1.0) * 1e9)
        if not stamped:
            stamp.sec, stamp.nanosec = 0, 0
        for pub, value in ((self.pa, pa), (self.pb, pb)):
            msg = FluidPressure(fluid_pressure=float(value))
            msg.header.stamp = stamp
            pub.publish(msg)
        js = JointState(name=names or [JOINT],
                        position=positions if positions is not None else [position],
                        velocity=velocities if velocities is not None else [0.0])
        js.header.stamp = stamp
        before = self.drive.joint_states_received
        self.js.publish(js)
        deadline = time.monotonic() + 2.0
        while self.drive.joint_states_received == before and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def connect(self):
        """Re-publish good cycles until the drive runs (discovery), bounded."""
        deadline = time.monotonic() + 10.0
        while self.drive.cycles < 3 and time.monotonic() < deadline:
            self.send()
        assert self.drive.cycles >= 3, 'drive never received the fake plant'

    def last_valves(self):
        return tuple(self.probe.last(topics.joint_topic(JOINT, 'valves')).data)

    def close(self):
        self.executor.shutdown()
        self.drive.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def fake(ros_context):
    plant = FakePlant(ros_context)
    try:
        plant.connect()
        yield plant
    finally:
        plant.close()


BAD_CYCLES = {
    'nan position': ({'position': math.nan}, 'joint_states: non-finite position or velocity'),
    'inf velocity': ({'velocities': [math.inf]},
                     'joint_states: non-finite position or velocity'),
    'mismatched lengths': ({'positions': [0.0, 0.1], 'names': [JOINT]},
                           'joint_states: array lengths do not match names'),
    'negative pressure': ({'pa': -5e3}, 'pressure_a: pressure outside [0, 2000000] Pa'),
    'nan pressure': ({'pb': math.nan}, 'pressure_b: non-finite pressure'),
    'huge pressure': ({'pa': 1e9}, 'pressure_a: pressure outside [0, 2000000] Pa'),
    'duplicate joint': ({'names': [JOINT, JOINT], 'positions': [0.0, 0.0],
                         'velocities': [0.0, 0.0]}, 'joint_states: duplicate joint name'),
}


@pytest.mark.parametrize('case', sorted(BAD_CYCLES))
def test_bad_input_is_rejected_logged_and_holds_then_resumes(fake, case):
    kwargs, cause = BAD_CYCLES[case]
    for _ in range(20):
        fake.send(**kwargs)
    assert fake.drive.rejections.counts.get(cause, 0) >= 1, fake.drive.rejections.counts
    if case != 'duplicate joint':
        assert fake.drive.state.startswith('hold'), fake.drive.state
        assert fake.last_valves() == (0, 0)
    # Good input again: the drive resumes by itself.
    deadline = time.monotonic() + 5.0
    while not fake.drive.state.startswith('ok') and time.monotonic() < deadline:
        fake.send()
    assert fake.drive.state == 'ok: patient_in_charge'


def test_unknown_joints_are_ignored(fake):
    cycles = fake.drive.cycles
    for _ in range(5):
        fake.send(names=['left_j9', 'nobody'], positions=[0.0, 0.0], velocities=[0.0, 0.0])
    assert fake.drive.cycles == cycles
    fake.send(names=['nobody', JOINT], positions=[1.0, 0.0], velocities=[0.0, 0.0])
    assert fake.drive.cycles == cycles + 1


def test_invalid_mode_strings_are_rejected(fake):
    # /exo/mode is latched: a transient-local publisher, as the mode manager's.
    pub = fake.probe.publisher(String, topics.MODE, LATCHED_QOS)
    deadline = time.monotonic() + 5.0
    while not fake.drive.rejections.counts and time.monotonic() < deadline:
        for bad in ('', 'ROBOT', 'robot_in_charge '):
            pub.publish(String(data=bad))
        fake.spin(0.05)
    assert fake.drive.rejections.counts.get('mode: unknown mode', 0) >= 1
    assert fake.drive.controller.mode == 'patient_in_charge'


def test_stale_pressures_hold(fake):
    # Joint states keep coming, the pressures stop: the drive holds, naming the stale line.
    deadline = time.monotonic() + 2.0
    while not fake.drive.state.startswith('hold') and time.monotonic() < deadline:
        stamp_time = time.monotonic()
        js = JointState(name=[JOINT], position=[0.0], velocity=[0.0])
        fake.js.publish(js)
        while time.monotonic() - stamp_time < 0.01:
            fake.executor.spin_once(timeout_sec=0.005)
    assert fake.drive.state.startswith('hold: pressure_'), fake.drive.state
    assert fake.drive.state.endswith('stale'), fake.drive.state
    assert fake.last_valves() == (0, 0)


def test_missing_joint_states_hold(fake):
    fake.spin(0.2)
    assert fake.drive.state == 'hold: joint_states stale'
    assert fake.last_valves() == (0, 0)


def test_parameters_out_of_range_are_refused(fake):
    results = fake.drive.set_parameters([
        Parameter('supply_ceiling_pa', value=5e6), Parameter('tolerance_pa', value=-1.0)])
    assert not any(result.successful for result in results)
    assert fake.drive.settings.p_ceil_pa == 600e3
    result, = fake.drive.set_parameters([Parameter('robot_stiffness_nm_per_rad', value=20.0)])
    assert result.successful
    assert fake.drive.controller.stiffness_targets['robot_in_charge'] == 20.0


def test_unknown_joint_parameter_fails_construction(ros_context):
    with pytest.raises(ValueError, match='unknown joint'):
        JointDrive(node_name='bad_drive', joint='left_j7', context=ros_context)


def _valve_messages_while(fake, seconds, **send):
    start, samples = fake.drive.valve_messages, fake.drive.joint_states_received
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        fake.send(**send)
    return fake.drive.valve_messages - start, fake.drive.joint_states_received - samples


def test_valves_are_sent_on_change_and_kept_alive(fake):
    # Bad samples hold the drive: valves closed, the same command for every sample.
    fake.drive.set_parameters([Parameter('valve_keepalive_s', value=0.05)])
    _valve_messages_while(fake, 0.1, position=math.nan)
    sent, samples = _valve_messages_while(fake, 1.0, position=math.nan)
    assert samples > 60, samples
    # About one keep-alive per 50 ms of (monotonic) drive time, not one per sample.
    assert 15 <= sent <= 25, (sent, samples)
    assert fake.last_valves() == (0, 0)
    # A change goes out in the cycle it happens: good input again opens a valve at once.
    for _ in range(100):
        before = fake.drive.valve_messages
        fake.send()
        if fake.drive.last_valves != (0, 0):
            break
    assert fake.drive.last_valves != (0, 0)
    assert fake.drive.valve_messages == before + 1
    fake.spin(0.05)
    assert fake.last_valves() == fake.drive.last_valves


def test_zero_keepalive_sends_valves_every_cycle(fake):
    fake.drive.set_parameters([Parameter('valve_keepalive_s', value=0.0)])
    sent, samples = _valve_messages_while(fake, 0.3, position=math.nan)
    # Every sample sends its hold command (the watchdog's holds add more).
    assert samples > 10 and sent >= samples


def _be_fluid_pressure(sec, nanosec, value):
    # Big-endian plain CDR (encapsulation 00 00), as a big-endian host would send it.
    return b'\x00\x00\x00\x00' + struct.pack('>iII', sec, nanosec, 1) + b'\x00' + b'\x00' * 3 \
        + struct.pack('>dd', value, 0.0)


def test_pressures_in_either_byte_order_are_read(fake):
    fake.pa.publish(_be_fluid_pressure(1, 2, 123456.0))
    deadline = time.monotonic() + 2.0
    while fake.drive.pressures_pa[0] != 123456.0 and time.monotonic() < deadline:
        fake.executor.spin_once(timeout_sec=0.01)
    assert fake.drive.pressures_pa[0] == 123456.0


@pytest.mark.parametrize('data', [b'\x00\x01\x00\x00\x01', b'garbage!', b''])
def test_undecodable_messages_are_rejected_and_hold(fake, data):
    counts = fake.drive.rejections.counts
    for publisher, cause in ((fake.js, 'joint_states'), (fake.pa, 'pressure_a')):
        deadline = time.monotonic() + 2.0
        while not counts.get(cause + ': undecodable message') and time.monotonic() < deadline:
            publisher.publish(data)
            fake.spin(0.01)
        assert counts.get(cause + ': undecodable message', 0) >= 1, counts
    fake.js.publish(JointState(name=[JOINT], position=[0.0], velocity=[0.0]))
    fake.spin(0.01)
    assert fake.drive.state == 'hold: pressure_a undecodable', fake.drive.state
    deadline = time.monotonic() + 5.0
    while not fake.drive.state.startswith('ok') and time.monotonic() < deadline:
        fake.send()
    assert fake.drive.state == 'ok: patient_in_charge'


# -- parameters set at run time ----------------------------------------------------------------


def test_a_tuning_parameter_set_keeps_the_stiffness_targets_of_the_mode_manager(ros_context):
    drive = JointDrive(joint='right_j5', context=ros_context)
    try:
        # The mode manager asked for 22 N m/rad in robot_in_charge (its latched targets).
        drive.controller.set_stiffness_target('robot_in_charge', 22.0)
        result = drive.set_parameters([Parameter('tolerance_pa', value=2000.0)])
        assert result[0].successful
        assert drive.settings.tolerance_pa == 2000.0
        assert drive.controller.stiffness_targets['robot_in_charge'] == 22.0
        # Setting the drive's own stiffness parameter does change it.
        result = drive.set_parameters([Parameter('robot_stiffness_nm_per_rad', value=9.0)])
        assert result[0].successful
        assert drive.controller.stiffness_targets['robot_in_charge'] == 9.0
        assert drive.controller.stiffness_targets['patient_in_charge'] == 0.0
        # Outside its declared range: refused, nothing changes.
        result = drive.set_parameters([Parameter('tolerance_pa', value=1e9)])
        assert not result[0].successful
        assert drive.settings.tolerance_pa == 2000.0
    finally:
        drive.destroy_node()


def test_assist_parameters_are_declared_with_ranges_and_reach_the_controller(ros_context):
    drive = JointDrive(joint='right_j5', context=ros_context)
    try:
        assist = drive.controller.settings.assist
        assert drive.get_parameter('assist.forgetting_time_s').value == assist.forgetting_time_s
        descriptor, = drive.describe_parameters(['assist.forgetting_time_s'])
        assert descriptor.floating_point_range[0].from_value > 0.0
        result = drive.set_parameters_atomically([
            Parameter('assist.forgetting_time_s', value=5.0),
            Parameter('assist.gain_nm_per_rad2_s', value=80.0)])
        assert result.successful
        assist = drive.controller.settings.assist
        assert (assist.forgetting_time_s, assist.gain_nm_per_rad2_s) == (5.0, 80.0)
        assert drive.monitor.settings.assist is assist
        # out of range (no forgetting, a negative deadband): refused, nothing changes
        for name, value in (('assist.forgetting_time_s', 0.0), ('assist.deadband_rad', -0.1)):
            result, = drive.set_parameters([Parameter(name, value=value)])
            assert not result.successful, name
        assert drive.controller.settings.assist == assist
        # the ceiling is assist_as_needed's stiffness target, as the mode manager's is
        result, = drive.set_parameters([Parameter('assist.max_stiffness_nm_per_rad',
                                                  value=8.0)])
        assert result.successful
        assert drive.controller.stiffness_targets['assist_as_needed'] == 8.0
    finally:
        drive.destroy_node()


# -- the source of /joint_states ---------------------------------------------------------------


def test_stamped_and_unstamped_samples_never_mix(fake):
    drive = fake.drive
    restarts = drive.restarts_seen
    # One unstamped sample in a stamped stream: a break (taken as a restart, once) ...
    fake.send(stamped=False)
    assert drive.restarts_seen == restarts + 1
    # ... and the stamped stream again within a second: two sources, the drive holds.
    fake.send()
    assert drive.state == ('hold: conflict: joint_states from two sources (stamped and '
                           'unstamped samples)'), drive.state
    fake.spin(0.1)
    assert fake.last_valves() == (0, 0)
    # One source again for a second: it resumes.
    deadline = time.monotonic() + 5.0
    while not drive.state.startswith('ok') and time.monotonic() < deadline:
        fake.send()
    assert drive.state == 'ok: patient_in_charge'


def test_an_unstamped_source_is_timed_by_arrival(fake):
    drive = fake.drive
    restarts = drive.restarts_seen
    cycles = drive.cycles
    # The source switches to unstamped samples (one break), then stays unstamped: paced by
    # their arrival, the samples run cycles (the fake plant does not answer the valves, so
    # the drive also retries starts in between).
    for _ in range(40):
        fake.send(stamped=False)
        fake.spin(0.005)
        assert 'conflict' not in drive.state, drive.state
    assert drive.restarts_seen == restarts + 1
    assert drive.cycles > cycles, (drive.cycles, cycles, drive.state)


def test_stamps_going_back_once_are_a_restart_and_resynchronise(fake):
    drive = fake.drive
    restarts = drive.restarts_seen
    fake.time_s = 0.0  # the source restarted: stamps from 0 again
    fake.send()
    assert drive.restarts_seen == restarts + 1
    cycles = drive.cycles
    for _ in range(10):
        fake.send()
    assert drive.state == 'ok: patient_in_charge' and drive.cycles > cycles


# -- the lifecycle -----------------------------------------------------------------------------


def test_lifecycle_transitions_through_the_lifecycle_services(ros_context):
    from exo_pneumatic.ros.bringup import Stack
    from lifecycle_msgs.msg import State
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from lifecycle_msgs.srv import GetState
    stack = Stack(context=ros_context, joints=[JOINT], realtime=False,
                  drive_params={'autostart': False}, manager_params={})
    drive = stack.drives[JOINT]
    probe = Probe(ros_context, {})
    stack.add_node(probe)
    name = '/{}_drive'.format(JOINT)
    change = probe.create_client(ChangeState, name + '/change_state')
    get = probe.create_client(GetState, name + '/get_state')

    def transition(transition_id):
        assert stack.spin_until(change.service_is_ready, 10.0)
        future = change.call_async(ChangeState.Request(
            transition=Transition(id=transition_id)))
        assert stack.spin_until(future.done, 10.0)
        return future.result().success

    def lifecycle_state():
        assert stack.spin_until(get.service_is_ready, 10.0)
        future = get.call_async(GetState.Request())
        assert stack.spin_until(future.done, 10.0)
        return future.result().current_state.id

    try:
        # Unconfigured, then inactive: valves closed, hold: inactive, the arm on its brake.
        assert lifecycle_state() == State.PRIMARY_STATE_UNCONFIGURED
        assert stack.run_for(1.0)
        assert drive.state == 'hold: inactive' and drive.last_valves == (0, 0)
        assert drive.cycles == 0
        assert transition(Transition.TRANSITION_CONFIGURE)
        assert lifecycle_state() == State.PRIMARY_STATE_INACTIVE
        assert stack.run_for(0.5)
        assert drive.state == 'hold: inactive' and drive.cycles == 0
        # Active: control starts, resynchronised to the measured pressures.
        assert transition(Transition.TRANSITION_ACTIVATE)
        assert lifecycle_state() == State.PRIMARY_STATE_ACTIVE
        assert stack.spin_until(lambda: drive.state == 'ok: patient_in_charge', 10.0)
        assert stack.run_for(3.5)  # past the brake
        q_active = probe.joint_position(JOINT)
        # Inactive again: valves closed at once, the trapped air holds the arm.
        assert transition(Transition.TRANSITION_DEACTIVATE)
        assert drive.state == 'hold: inactive' and drive.last_valves == (0, 0)
        cycles = drive.cycles
        assert stack.run_for(2.0)
        assert drive.cycles == cycles
        assert abs(probe.joint_position(JOINT) - q_active) < 0.02
        # Active again: bumpless (no torque step beyond the switching bound).
        t_activate = probe.sim_time_s
        assert transition(Transition.TRANSITION_ACTIVATE)
        assert stack.spin_until(lambda: drive.state == 'ok: patient_in_charge', 10.0)
        assert stack.run_for(1.0)
        torques = [msg.effort[0] for msg in probe.since('/joint_states', t_activate)]
        steps = [abs(b - a) for a, b in zip(torques, torques[1:])]
        print('largest torque step across the activation: {:.4f} N m'.format(max(steps)))
        assert max(steps) < 0.6
        assert abs(probe.joint_position(JOINT) - q_active) < 0.05
        # Shutdown: valves closed for good.
        assert transition(Transition.TRANSITION_DEACTIVATE)
        assert transition(Transition.TRANSITION_INACTIVE_SHUTDOWN)
        assert lifecycle_state() == State.PRIMARY_STATE_FINALIZED
        assert drive.last_valves == (0, 0) and drive.state == 'hold: drive stopped'
    finally:
        stack.shutdown()


# -- one authority per topic -------------------------------------------------------------------


@pytest.mark.parametrize('leaf, msg_type, expected', [
    ('valves', UInt8MultiArray,
     'hold: conflict: another publisher of /exo/right_j5/valves: /second_drive'),
    ('pressure_a', FluidPressure,
     'hold: conflict: 2 publishers of /exo/right_j5/pressure_a: /probe, /second_drive'),
], ids=['valves', 'pressure'])
def test_a_second_publisher_of_its_own_topics_makes_the_drive_hold(
        fake, leaf, msg_type, expected):
    from rclpy.node import Node
    other = Node('second_drive', context=fake.drive.context)
    publisher = other.create_publisher(msg_type, topics.joint_topic(JOINT, leaf), 10)
    try:
        deadline = time.monotonic() + 10.0
        while fake.drive.state != expected and time.monotonic() < deadline:
            fake.send()
        assert fake.drive.state == expected
        fake.spin(0.1)
        assert fake.last_valves() == (0, 0)
        # The other publisher gone, the drive resumes by itself.
        other.destroy_publisher(publisher)
        deadline = time.monotonic() + 10.0
        while not fake.drive.state.startswith('ok') and time.monotonic() < deadline:
            fake.send()
        assert fake.drive.state == 'ok: patient_in_charge'
    finally:
        other.destroy_node()


def test_a_destroyed_drive_leaves_the_graph(ros_context):
    from rclpy.node import Node
    observer = Node('graph_observer', context=ros_context)
    drive = JointDrive(node_name='leaving_drive', joint=JOINT, context=ros_context)

    def present():
        return ('leaving_drive', '/') in observer.get_node_names_and_namespaces()
    try:
        deadline = time.monotonic() + 10.0
        while not present() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert present()
        drive.destroy_node()
        deadline = time.monotonic() + 10.0
        while present() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not present()
    finally:
        observer.destroy_node()


def test_the_subscriptions_remade_while_spinning_have_no_event_handler(ros_context):
    # Destroying an entity with event handlers under the EventsExecutor can crash the
    # process (an open rclpy bug): a flooded /joint_states subscription is paused and made
    # anew, the /exo/mode subscription is made anew after a conflict.
    drive = JointDrive(joint='right_j5', context=ros_context)
    executor = make_executor([drive], context=ros_context)
    try:
        guard = drive.joint_states
        deadline = time.monotonic() + 5.0
        while not guard.attached and time.monotonic() < deadline:
            spinning.spin(executor, ros_context, duration_s=0.05)
        assert guard.attached
        first = guard.subscription
        guard.pause('test')
        assert guard.paused
        deadline = time.monotonic() + 5.0
        while guard.paused and time.monotonic() < deadline:
            spinning.spin(executor, ros_context, duration_s=0.05)
        assert not guard.paused and guard.subscription is not first
        remade = list(guard.node.subscriptions) + [
            sub for sub in drive.subscriptions if sub.topic_name == topics.MODE]
        assert len(remade) == 2
        assert all(sub.event_handlers == [] for sub in remade)
    finally:
        executor.shutdown()
        drive.destroy_node()


def test_after_the_last_command_nothing_reopens_a_valve_or_changes_the_state(fake):
    # A stopping stack spins its executor while it waits for the plant's acknowledgements:
    # samples, bad input and the watchdog still reach the drive then.
    fake.drive.command_safe_state()
    assert fake.drive.state == 'hold: drive stopped'
    fake.spin(0.05)
    assert fake.last_valves() == (0, 0)
    for kwargs in ({}, {'pa': 400e3}, {'position': math.nan}, {'pb': -1.0}):
        for _ in range(10):
            fake.send(**kwargs)
    fake.spin(fake.drive.stale_timeout_s * 2.0)  # the watchdog's time to call them stale
    assert fake.drive.state == 'hold: drive stopped'
    assert fake.last_valves() == (0, 0)
    states = [msg.data for _, msg in fake.probe.messages[topics.joint_topic(JOINT, 'drive_state')]]
    assert states[-1] == 'hold: drive stopped', states
