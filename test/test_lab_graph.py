"""
A lab's shared ROS graph, in real processes: start orders, restarts, second authorities.

Each scenario runs the executables as a lab does (``sim_plant`` and ``bringup --no-plant``
in two processes, default parameters, loopback discovery on the test's domain) and measures
from an independent observer what the arm did: no latched fault, no joint moving more than
``BOUND_RAD`` from where it was, the drives back to ``ok`` (docs/reliability.md lists each
scenario with its figure).
"""

import signal
import time

from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.stack_options import default_params_file
from exo_pneumatic.runtime import authority
from exo_pneumatic.runtime.qos import COMMAND_QOS
from exo_pneumatic.runtime.qos import STATE_QOS
from exo_pneumatic.wire import topics
import lab_graph
from lab_graph import start
from lab_graph import stop
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray
import yaml

BOUND_RAD = 0.1
"""No joint moves more than this in any scenario, rad."""

RIGHT = arm_joints(['right'])
PLANT_RIGHT = ['-p', 'joint_names:=[{}]'.format(', '.join(RIGHT))]

pytestmark = pytest.mark.slow


@pytest.fixture
def busy_core():
    """Keep one core busy by another process for the test (:class:`lab_graph.BusyCore`)."""
    with lab_graph.BusyCore() as busy:
        yield busy


@pytest.fixture
def lab():
    """Yield an observer of all twelve joints on a private context."""
    lab = lab_graph.Lab(JOINT_NAMES)
    try:
        yield lab
    finally:
        lab.close()


def _report(lab, since_s=-1.0):
    excursion = lab.observer.excursion_rad(since_s)
    print('largest excursion: {:.3f} rad ({})'.format(
        max(excursion.values()), max(excursion, key=excursion.get)))
    return excursion


def _no_fault_and_held(lab, since_s=-1.0, joints=JOINT_NAMES):
    assert lab.observer.latched_faults() == {}
    excursion = _report(lab, since_s)
    assert set(joints) <= set(excursion)
    assert max(excursion[j] for j in joints) < BOUND_RAD, excursion


def _states(lab, joints=JOINT_NAMES):
    return '\n'.join('{}: {}'.format(j, lab.observer.state(j)) for j in joints)


def _stop_all(procs):
    for proc in reversed(procs):
        if proc.poll() is None:
            stop(proc)


def _start_in_order(lab, procs, first, second):
    """
    Start ``first``, ``second`` 3 s later (appended to ``procs``): the order does not matter.

    Every drive ``ok`` within 40 s of the second start; past the plant's startup brake, no
    latched fault and no joint moved more than :data:`BOUND_RAD`.
    """
    procs.append(start(*first))
    lab.spin_for(3.0)
    procs.append(start(*second))
    assert lab.spin_until(lab.all_ok, 40.0), _states(lab)
    lab.spin_for(4.0)  # past the plant's startup brake
    _no_fault_and_held(lab)


def test_drives_first_then_the_plant_restarted_under_them(lab, busy_core):
    procs = []
    try:
        _start_in_order(lab, procs, ('bringup', '--no-plant'), ('sim_plant',))
        assert stop(procs[1])[0] == 0
        # The drives hold without their plant (valves closed, nothing to act on) ...
        assert lab.spin_until(lambda: all(
            (lab.observer.state(j) or '').startswith('hold') for j in JOINT_NAMES), 10.0)
        restarted = time.monotonic()
        procs[1] = start('sim_plant')
        # ... and take the new one as a fresh start: resynchronised, no fault.
        assert lab.spin_until(lambda: lab.all_ok() and lab.observer.samples[-1][0] > restarted,
                              40.0), _states(lab)
        lab.spin_for(4.0)
        _no_fault_and_held(lab, since_s=restarted)
    finally:
        _stop_all(procs)


def test_plant_first_then_the_drives_restarted_under_it(lab, busy_core):
    procs = []
    try:
        _start_in_order(lab, procs, ('sim_plant',), ('bringup', '--no-plant'))
        assert stop(procs[1])[0] == 0
        lab.spin_for(1.0)  # the plant closes the valves of silent drives: the arm is held
        procs[1] = start('bringup', '--no-plant')
        restarted = time.monotonic()
        assert lab.spin_until(
            lambda: lab.all_ok() and any(t > restarted for t, _ in lab.observer.states[
                JOINT_NAMES[0]]), 40.0), _states(lab)
        lab.spin_for(2.0)
        _no_fault_and_held(lab)
    finally:
        _stop_all(procs)


def test_a_second_stack_is_refused_and_the_first_is_untouched(lab):
    first = start('bringup', '--arms', 'right')
    try:
        assert lab.spin_until(lambda: lab.all_ok(RIGHT), 40.0)
        lab.spin_for(4.0)
        code, output = lab_graph.finish(start('bringup', '--arms', 'right'))
        assert code == 2, output
        assert 'a stack already runs' in output and '/sim_plant' in output, output
        assert '/right_j5_drive' in output and '/mode_manager' in output, output
        code, output = lab_graph.finish(start('mode_manager'))
        assert code == 2, output
        assert 'another mode manager runs: /mode_manager' in output, output
        lab.spin_for(1.0)
        assert lab.all_ok(RIGHT)
        _no_fault_and_held(lab, joints=RIGHT)
    finally:
        stop(first)


def test_a_foreign_joint_states_publisher_makes_the_drives_hold(lab):
    stack = start('bringup', '--arms', 'right')
    try:
        assert lab.spin_until(lambda: lab.all_ok(RIGHT), 40.0)
        request = lab.observer.create_publisher(String, topics.MODE_REQUEST, COMMAND_QOS)
        assert lab.spin_until(lambda: request.get_subscription_count() > 0, 10.0)
        request.publish(String(data='robot_in_charge'))
        assert lab.spin_until(lambda: all(
            lab.observer.state(j) == 'ok: robot_in_charge' for j in RIGHT), 20.0)
        lab.spin_for(4.0)  # the stiffness ramp has ended
        before = time.monotonic()
        # Zeros with our joint names at 200 Hz, as joint_state_publisher sends.
        other = Node('joint_state_publisher', context=lab.context)
        pub = other.create_publisher(JointState, topics.JOINT_STATES, STATE_QOS)
        lab.executor.add_node(other)
        zeros = JointState(name=list(RIGHT), position=[0.0] * len(RIGHT),
                           velocity=[0.0] * len(RIGHT))
        active = [True]
        timer = other.create_timer(0.005, lambda: active[0] and pub.publish(zeros))
        assert lab.spin_until(lambda: all(
            'joint_state_publisher' in (lab.observer.state(j) or '') for j in RIGHT), 10.0), {
                j: lab.observer.state(j) for j in RIGHT}
        lab.spin_for(3.0)
        excursion = lab.observer.excursion_rad(before)
        print('foreign publisher: excursion {:.3f} rad'.format(max(
            excursion[j] for j in RIGHT)))
        active[0] = False
        lab.spin_for(0.1)  # timer events already queued find the flag down
        other.destroy_timer(timer)
        lab.executor.remove_node(other)
        other.destroy_node()
        assert lab.spin_until(lambda: lab.all_ok(RIGHT), 15.0), {
            j: lab.observer.state(j) for j in RIGHT}
        assert max(excursion[j] for j in RIGHT) < BOUND_RAD, excursion
        assert lab.observer.latched_faults() == {}
    finally:
        stop(stack)


@pytest.mark.parametrize('signals, busy', [
    ((signal.SIGINT,), False), ((signal.SIGTERM,), False), ((signal.SIGHUP,), False),
    ((signal.SIGINT, signal.SIGINT), False), ((signal.SIGINT,), True)],
    ids=['SIGINT', 'SIGTERM', 'SIGHUP', 'double-SIGINT', 'SIGINT, a core busy'])
def test_every_stop_signal_leaves_every_valve_closed_within_a_second(lab, signals, busy):
    busy_core = lab_graph.BusyCore().__enter__() if busy else None
    plant = start('sim_plant')
    drives = start('bringup', '--no-plant')
    valves = {j: [] for j in JOINT_NAMES}  # joint -> [(wall receive s, codes)]
    for joint in JOINT_NAMES:
        lab.observer.create_subscription(
            UInt8MultiArray, topics.joint_topic(joint, 'valves'),
            lambda msg, joint=joint: valves[joint].append((time.monotonic(), tuple(msg.data))),
            COMMAND_QOS)
    try:
        assert lab.spin_until(lab.all_ok, 40.0), _states(lab)
        lab.spin_for(1.0)
        sent = time.monotonic()
        code, output = lab.stop(drives, signals)
        exited_s = time.monotonic() - sent
        assert code == 0, output
        assert 'Traceback' not in output, output
        lab.spin_for(0.5)
        assert all(valves[j] and valves[j][-1][1] == (0, 0) for j in JOINT_NAMES), {
            j: valves[j][-3:] for j in JOINT_NAMES}
        # The closed valves of the last of the twelve drives arrived within a second.
        closed_s = max(valves[j][-1][0] for j in JOINT_NAMES) - sent
        print('all valves closed {:.3f} s after the signal; process gone after {:.2f} s'.format(
            closed_s, exited_s))
        assert closed_s < 1.0
        assert {lab.observer.state(j) for j in JOINT_NAMES} == {'hold: drive stopped'}
        assert lab.observer.latched_faults() == {}
    finally:
        _stop_all([plant, drives])
        if busy_core is not None:
            busy_core.__exit__(None, None, None)


def test_calibrate_on_a_running_stack_writes_its_file_with_a_core_busy(
        lab, busy_core, tmp_path):
    # The lab's calibration of a segment 30 % heavier than the drives' model, on a running
    # real-time stack, while another process keeps a core busy.
    joint = 'right_j5'
    heavy = tmp_path / 'heavy_plant.yaml'
    mass = 1.3 * default_spec(joint).mass_kg
    heavy.write_text(yaml.safe_dump({'sim_plant': {'ros__parameters': {
        joint + '.mass_kg': mass}}}))
    stack = start('bringup', '--arms', 'right', '--discovery-wait', '0',
                  ros_args=('--params-file', default_params_file(), '--params-file',
                            str(heavy)))
    out = tmp_path / 'gravity.yaml'
    try:
        assert lab.spin_until(lambda: lab.all_ok(RIGHT), 40.0), _states(lab, RIGHT)
        lab.spin_for(4.0)  # past the startup brake
        calibrate = start('calibrate', '--joints', joint, '--positions', '3', '--out',
                          str(out))
        assert lab.spin_until(lambda: calibrate.poll() is not None, 240.0)
        code, output = lab_graph.finish(calibrate, 10.0)
        print(output[-2000:])
        assert code == 0, output
        assert lab.observer.latched_faults() == {}
    finally:
        _stop_all([stack])
    params = yaml.safe_load(out.read_text())['/**']['ros__parameters'][joint]
    print('calibrated {} mass {:.3f} kg (the plant: {:.3f} kg)'.format(
        joint, params['mass_kg'], mass))
    assert params['mass_kg'] == pytest.approx(mass, rel=0.1)


# -- simulated time -----------------------------------------------------------------------------


def test_sim_time_drive_holds_without_clock_and_when_the_clock_stops(lab):
    from exo_pneumatic.ros.drive_node import JointDrive
    from rclpy.parameter import Parameter
    joint = 'right_j5'
    drive = JointDrive(joint=joint, context=lab.context,
                       parameter_overrides=[Parameter('use_sim_time', value=True)])
    lab.executor.add_node(drive)
    # The plant without /clock: samples arrive, simulated time does not start.
    plant = start('sim_plant', ros_args=['-p', 'joint_names:=[{}]'.format(joint),
                                         '-p', 'publish_clock:=false'])
    try:
        assert lab.spin_until(lambda: drive.joint_states_received > 200, 30.0)
        lab.spin_for(1.0)
        assert drive.state == 'hold: no /clock', drive.state
        assert drive.cycles == 0 and not drive.monitor.faults
        assert stop(plant)[0] == 0
        # With /clock: the drive runs on simulated time ...
        plant = start('sim_plant', ros_args=['-p', 'joint_names:=[{}]'.format(joint)])
        assert lab.spin_until(lambda: drive.state == 'ok: patient_in_charge', 30.0), drive.state
        lab.spin_for(1.0)
        # ... and when the plant dies, /clock stops with it: simulated time stands still,
        # the wall clock judges the inputs stale.
        plant.kill()
        killed = time.monotonic()
        assert lab.spin_until(lambda: drive.state.startswith('hold'), 5.0), drive.state
        took_s = time.monotonic() - killed
        print('plant killed: drive holds after {:.3f} s ({})'.format(took_s, drive.state))
        assert 'stale' in drive.state
        assert took_s < drive.stale_timeout_s + 0.2
        assert lab.observer.latched_faults() == {} and not drive.monitor.faults
    finally:
        _stop_all([plant])
        lab.executor.remove_node(drive)
        drive.destroy_node()


def _watch_session(lab, graph, out_dir):
    """Run a short one-arm session on ``graph``; return (exit status, output, stack nodes seen)."""
    proc = start('session', '--graph', graph, '--duration', '8', '--arms', 'right', '--no-bag',
                 '--out', str(out_dir))
    wanted = {'sim_plant', 'mode_manager', 'drive_fanout', 'right_j5_drive'}
    seen = set()
    deadline = time.monotonic() + 90.0
    while proc.poll() is None and time.monotonic() < deadline:
        lab.spin_for(0.2)
        seen |= wanted & set(lab.observer.get_node_names())
    code, output = lab_graph.finish(proc)
    return code, output, seen


def test_a_session_is_private_unless_asked_to_share_the_graph(lab, tmp_path):
    # Shared: on the domain like bringup, the observer sees its stack and its /joint_states.
    code, output, seen = _watch_session(lab, 'shared', tmp_path / 'shared')
    assert code == 0 and 'session summary' in output, output
    assert seen == {'sim_plant', 'mode_manager', 'drive_fanout', 'right_j5_drive'}, seen
    assert lab.observer.samples
    # Private (the default): discovery off, nothing of it on the graph, not one message.
    lab.observer.samples.clear()
    code, output, seen = _watch_session(lab, 'private', tmp_path / 'private')
    assert code == 0 and 'session summary' in output, output
    assert seen == set() and lab.observer.samples == []


def test_two_mode_managers_started_together_leave_one_authority(lab):
    # Started at once, a manager may not see the other before it starts (a look at the graph
    # cannot see a manager that does not exist yet); within its authority_watch_s (10 s by
    # default, 3 s here) one that sees another gives way, exit status 2.  Whichever sees the
    # other first leaves (before it starts or after), or both do if they look at the same
    # moment: at most one authority is left.  test_modes tests the watch in-process.
    watch = ['-p', 'authority_watch_s:=3.0']
    # A stack stopped by the test before may still be announced for a moment.
    assert lab.spin_until(lambda: not lab.observer.get_publishers_info_by_topic(topics.MODE)
                          and not authority.nodes_named(lab.observer, ['mode_manager']), 30.0)
    procs = [start('mode_manager', ros_args=watch), start('mode_manager', ros_args=watch)]
    try:
        assert lab.spin_until(lambda: any(p.poll() is not None for p in procs), 30.0), \
            'neither manager gave way'
        lab.spin_for(4.0)  # past the survivor's watch: it stays
        running = [p for p in procs if p.poll() is None]
        assert len(running) <= 1
        if running:
            names = [info.node_name for info in
                     lab.observer.get_publishers_info_by_topic(topics.MODE)]
            assert names == ['mode_manager'], names
    finally:
        results = [stop(p) if p.poll() is None else lab_graph.finish(p) for p in procs]
    gave_way = [(code, output) for proc, (code, output) in zip(procs, results)
                if proc not in running]
    print('{} of 2 gave way; exit statuses {}'.format(
        len(gave_way), [code for code, _ in results]))
    assert gave_way
    for code, output in gave_way:
        assert code == 2, output
        # the other named, or (a loaded graph) seen before its name was discovered
        assert ('another mode authority appeared: /mode_manager' in output
                or 'another mode manager runs: /mode_manager' in output
                or 'another mode manager runs: a node whose name is not discovered yet'
                in output), output
    for proc, (code, output) in zip(procs, results):
        if proc in running:
            assert code == 0, output


def test_a_shared_session_is_refused_while_a_stack_runs(lab, tmp_path):
    other = Node('mode_manager', context=lab.context)
    try:
        lab.spin_for(0.5)
        code, output = lab_graph.finish(start('session', '--graph', 'shared', '--out',
                                              str(tmp_path)))
        assert code == 2, output
        assert 'a stack already runs' in output and '/mode_manager' in output, output
        assert not (tmp_path / 'summary.json').exists()
    finally:
        other.destroy_node()
