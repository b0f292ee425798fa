"""
``check_driver`` against the simulated plant and against broken stand-in drivers.

In this process (a private Context each, one EventsExecutor spun in bounded rounds): the
check beside ``sim_plant`` on the ``lab`` profile, every clause passing and the profile it
writes recovering the plant's figures; beside the driver template on miswired simulated boards
(a swapped line, a stuck supply valve, no watchdog, stamps that run back, a joint not served,
pressures in kPa), each failure named with its clause; beside a drive, a refusal.  In real
processes: a stop signal in the middle of a pulse leaves both valves closed.
"""

import collections
import signal
import time

from builtin_interfaces.msg import Time
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.plant import hardware
from exo_pneumatic.ros.check_driver import CheckDriver
from exo_pneumatic.ros.check_driver import EXIT_FAILED
from exo_pneumatic.ros.check_driver import EXIT_INTERRUPTED
from exo_pneumatic.ros.check_driver import EXIT_PASSED
from exo_pneumatic.ros.check_driver import EXIT_REFUSED
from exo_pneumatic.ros.check_driver import profile_text
from exo_pneumatic.ros.check_driver import table
from exo_pneumatic.ros.driver_template import DriverTemplate
from exo_pneumatic.ros.simulated_board import SimulatedBoard
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.runtime.spinning import make_executor
from exo_pneumatic.wire import topics
import lab_graph
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray

DEAD_TIME_TOLERANCE_S = 0.001
NOISE_TOLERANCE = 0.1
LATENCY_TOLERANCE_S = 0.002
QUICK = [Parameter('discovery_s', value=0.8), Parameter('rest_s', value=0.6)]
"""A shorter discovery and rest than the defaults: the tests' drivers are up at once."""
MESSAGE_BYTES = len(serialize_message(UInt8MultiArray(data=bytes((CLOSED, CLOSED)))))
"""The serialized size of a well-formed valve command."""
BACK_NS = 20_000_000
"""How far the stamps that run back go back, ns."""
CLOSED_WITHIN_S = 0.15
"""After the stop signal the check's last command, both valves closed, arrives within this, s."""


def run_check(context, nodes, joints=None, overrides=(), timeout_s=40.0):
    """Run a check beside ``nodes`` in one executor; return ``(report, status)``."""
    check = CheckDriver(joints=joints, context=context,
                        parameter_overrides=QUICK + list(overrides))
    executor = make_executor([check] + list(nodes), context=context)
    timeout_s += 6.0  # the discovery waits for a driver that is still starting
    try:
        deadline = time.monotonic() + timeout_s
        while not check.finished and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.005)
        check.close_valves()
        assert check.finished, 'the check did not end within {} s'.format(timeout_s)
        if check.report is not None:
            print(table(check.report['rows']))
        return check.report, check.status
    finally:
        executor.shutdown()
        check.destroy_node()


def failures(report):
    """Return ``{(clause, subject)}`` of the failed rows."""
    return {(row['clause'], row['subject']) for row in report['rows'] if not row['passed']}


@pytest.mark.slow
def test_every_clause_passes_on_the_lab_profile_and_the_profile_recovers_it(ros_context,
                                                                            tmp_path):
    true = hardware.LAB.parameters()
    # The plant in its own process, as a lab's driver: in this one its timer would share an
    # executor with the check, and its samples' receive times that executor's delays.
    plant = lab_graph.start('sim_plant', ros_args=[
        '-p', 'joint_names:=[right_j5]', '-p', 'startup_brake_s:=60.0'])
    try:
        report, status = run_check(ros_context, [], overrides=[
            Parameter('rest_s', value=1.5), Parameter('discovery_s', value=1.0)])
    finally:
        lab_graph.stop(plant, signal.SIGINT)
    assert status == EXIT_PASSED, failures(report)
    assert report['complete'] and report['joints'] == ['right_j5']
    clauses = {row['clause'] for row in report['rows']}
    assert {'joints', 'qos', 'rate', 'rate_jitter', 'stamps', 'noise', 'response', 'valve_codes',
            'leak', 'pressure_units', 'valve_watchdog', 'open_valve_watchdog', 'bounds',
            'latency', 'closed_at_start', 'malformed_command'} <= clauses
    figures = {name: f['value'] for name, f in report['figures'].items()}
    for name, value in sorted(figures.items()):
        print('{:28s} {:12.6g} true {:12.6g}'.format(name, value, true[name]))
    for name in ('valve_open_dead_time_s', 'valve_close_dead_time_s'):
        assert abs(figures[name] - true[name]) <= DEAD_TIME_TOLERANCE_S, name
    assert abs(figures['pressure_noise_std_pa'] / true['pressure_noise_std_pa'] - 1.0) \
        <= NOISE_TOLERANCE
    assert abs(figures['command_delay_s'] - true['command_delay_s']) <= LATENCY_TOLERANCE_S
    assert figures['pressure_resolution_pa'] == pytest.approx(true['pressure_resolution_pa'],
                                                              rel=1e-6)
    path = tmp_path / 'lab.yaml'
    path.write_text(profile_text(report['figures'], 'sim_plant'))
    written = hardware.load_profile(path, base=hardware.IDEAL)
    assert written.valves.open_dead_time_s == pytest.approx(
        figures['valve_open_dead_time_s'], abs=1e-6)
    assert written.command.delay_s == pytest.approx(figures['command_delay_s'], abs=1e-6)


class BrokenDriver(DriverTemplate):
    """
    The driver template broken in chosen ways.

    Its watchdog off; the stamps of ``/joint_states`` and the pressures (not the echo's) that
    run back now and then; one line's pressures unstamped
    (``header.stamp`` zero) now and then; a joint's valves also taken with TRANSIENT_LOCAL
    durability, which no drive's volatile command matches; joints whose line b starts open to
    the atmosphere; joints that ignore a malformed command.
    """

    def __init__(self, io, watchdog=True, back_every=0, unstamped=None, unstamped_every=0,
                 latched_valves=(), open_at_start=(), ignore_malformed=(), **kwargs):
        self.watchdog_on = watchdog
        self.back_every = back_every
        self.ignore_malformed = set(ignore_malformed)
        super().__init__(io=io, **kwargs)
        if back_every:
            self.joint_states_publisher = StampFault(self.joint_states_publisher, back_every,
                                                     BACK_NS)
            self.pressure_publishers = [
                tuple(StampFault(publisher, back_every, BACK_NS) for publisher in pair)
                for pair in self.pressure_publishers]
        for joint in open_at_start:
            self.apply(self.joint_names.index(joint), CLOSED, ATMOSPHERE)
        if unstamped is not None:
            joint, line = unstamped
            index = self.joint_names.index(joint)
            pair = list(self.pressure_publishers[index])
            pair['ab'.index(line)] = StampFault(pair['ab'.index(line)], unstamped_every)
            self.pressure_publishers[index] = tuple(pair)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for joint in latched_valves:
            self.create_subscription(UInt8MultiArray, topics.joint_topic(joint, 'valves'),
                                     lambda msg: None, latched)

    def on_valves(self, joint, data):
        if self.joint_names[joint] in self.ignore_malformed and len(data) != MESSAGE_BYTES:
            return
        super().on_valves(joint, data)

    def check_watchdog(self, now_s):
        if self.watchdog_on:
            super().check_watchdog(now_s)


class StampFault:
    """A publisher that sends every ``every``-th message ``back_ns`` back, or unstamped (0)."""

    def __init__(self, publisher, every, back_ns=None):
        self.publisher = publisher
        self.every = every
        self.back_ns = back_ns
        self.count = 0

    def publish(self, msg):
        self.count += 1
        if self.count % self.every == 0:
            stamp = Time()  # a new one: the cycle's messages share theirs
            if self.back_ns is not None:
                ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                stamp.sec, stamp.nanosec = divmod(ns - self.back_ns, 1_000_000_000)
            msg.header.stamp = stamp
        self.publisher.publish(msg)


class MiswiredBoard(SimulatedBoard):
    """
    Simulated boards miswired: a joint's lines swapped, a supply valve stuck, kPa readings.

    Or a joint's valves applied ``late_s`` late, or noise added to every reading (``noise_pa``,
    ``noisy_pa`` for the ``noisy`` joints).
    """

    def __init__(self, joints, swapped=(), stuck_supply_a=(), scale=1.0, late=(), late_s=0.05,
                 noise_pa=0.0, noisy=(), noisy_pa=0.0):
        super().__init__(joints, brake_s=60.0)
        self.swapped = set(swapped)
        self.stuck = set(stuck_supply_a)
        self.scale = scale
        self.late = set(late)
        self.late_s = late_s
        self.pending = collections.deque()
        self.noise = np.array([noisy_pa if j in noisy else noise_pa for j in joints])
        self.rng = np.random.default_rng(5)

    def set_valves(self, joint, code_a, code_b):
        name = self.joints[joint]
        if name in self.swapped:
            code_a, code_b = code_b, code_a
        if name in self.stuck and code_a == SUPPLY:
            code_a = CLOSED
        if name in self.late:
            self.pending.append((time.monotonic() + self.late_s, joint, code_a, code_b))
            return
        super().set_valves(joint, code_a, code_b)

    def read_pressures(self):
        now = time.monotonic()
        while self.pending and self.pending[0][0] <= now:
            _, joint, code_a, code_b = self.pending.popleft()
            SimulatedBoard.set_valves(self, joint, code_a, code_b)
        line_a, line_b = super().read_pressures()
        line_a = np.asarray(line_a) + self.noise * self.rng.standard_normal(len(line_a))
        line_b = np.asarray(line_b) + self.noise * self.rng.standard_normal(len(line_b))
        return [v * self.scale for v in line_a], [v * self.scale for v in line_b]


NOISE_PA = 100.0
"""The readings' noise of the miswired boards, Pa (the lab profile's)."""
MAX_NOISE_PA = 300.0
"""The noise the miswired run accepts: three times the boards' own, not five."""
LATE_S = 0.05
"""How late the late joint's valves apply its commands, s."""
MAX_RESPONSE_S = 0.025
"""The response the miswired run accepts: the boards' own (a few ms) passes, LATE_S not."""


@pytest.fixture(scope='module')
def miswired_report():
    """
    Yield the report of one check of a miswired driver.

    right_j3 swapped and five times as noisy, right_j5 stuck, right_j4 applying its valves
    50 ms late, its valves also taken TRANSIENT_LOCAL and its line b open at start, right_j5
    ignoring a malformed command, right_j6 not served; no watchdog, stamps that run back,
    right_j3 b's pressures unstamped now and then.
    """
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    try:
        board = MiswiredBoard(('right_j3', 'right_j4', 'right_j5'), swapped=('right_j3',),
                              stuck_supply_a=('right_j5',), late=('right_j4',), late_s=LATE_S,
                              noise_pa=NOISE_PA, noisy=('right_j3',), noisy_pa=5 * NOISE_PA)
        driver = BrokenDriver(board, watchdog=False, back_every=40,
                              unstamped=('right_j3', 'b'), unstamped_every=97,
                              latched_valves=('right_j4',), open_at_start=('right_j4',),
                              ignore_malformed=('right_j5',), context=context)
        try:
            report, status = run_check(
                context, [driver], joints=['right_j3', 'right_j4', 'right_j5', 'right_j6'],
                overrides=[Parameter('max_noise_pa', value=MAX_NOISE_PA),
                           Parameter('max_response_s', value=MAX_RESPONSE_S)])
        finally:
            driver.destroy_node()
        yield report, status
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.slow
def test_a_miswired_driver_fails_and_exits_non_zero(miswired_report):
    report, status = miswired_report
    assert status == EXIT_FAILED
    assert not report['passed']


@pytest.mark.slow
def test_a_joint_not_served_fails_its_joints_clause(miswired_report):
    report, _ = miswired_report
    assert ('joints', 'right_j6') in failures(report)
    assert report['joints'] == ['right_j3', 'right_j4', 'right_j5']


@pytest.mark.slow
def test_a_swapped_line_fails_the_valve_codes_clause(miswired_report):
    failed = failures(miswired_report[0])
    assert ('valve_codes', 'right_j3 a supply') in failed
    assert ('valve_codes', 'right_j3 b vacuum') in failed
    assert ('response', 'right_j3 a supply') in failed


@pytest.mark.slow
def test_a_stuck_valve_fails_its_response_clause_only(miswired_report):
    failed = failures(miswired_report[0])
    assert ('response', 'right_j5 a supply') in failed
    assert ('response', 'right_j5 a vacuum') not in failed
    assert ('response', 'right_j5 b supply') not in failed


@pytest.mark.slow
def test_no_watchdog_fails_the_valve_watchdog_clause(miswired_report):
    report, _ = miswired_report
    # right_j5's supply valve of line a is stuck: the watchdog is tried on its line b.
    assert ('valve_watchdog', 'right_j5 b supply') in failures(report)
    assert ('open_valve_watchdog', 'right_j5 b supply') in failures(report)
    assert report['rows'] and all(row['clause'] != 'bounds' or row['passed']
                                  for row in report['rows'])


@pytest.mark.slow
def test_backward_stamps_fail_the_stamps_clause(miswired_report):
    failed = {subject for clause, subject in failures(miswired_report[0]) if clause == 'stamps'}
    assert '/joint_states monotonic' in failed
    assert any(subject.startswith('pressures monotonic') for subject in failed)


@pytest.mark.slow
def test_unstamped_messages_fail_the_stamps_clause(miswired_report):
    failed = {subject for clause, subject in failures(miswired_report[0]) if clause == 'stamps'}
    assert 'pressures present (right_j3 b present)' in failed
    assert '/joint_states present' not in failed
    assert '/exo/valve_states present' not in failed
    assert '/exo/valve_states monotonic' not in failed


@pytest.mark.slow
def test_valves_taken_transient_local_fail_the_qos_clause(miswired_report):
    failed = failures(miswired_report[0])
    rows = {row['subject']: row for row in miswired_report[0]['rows'] if row['clause'] == 'qos'}
    assert ('qos', '/exo/{joint}/valves') in failed
    assert '/exo/right_j4/valves: reliable transient_local' in rows['/exo/{joint}/valves'][
        'measured']
    assert ('qos', '/joint_states') not in failed


@pytest.mark.slow
def test_late_valves_fail_the_response_clause_of_their_joint(miswired_report):
    report, _ = miswired_report
    failed = failures(report)
    for line in 'ab':
        for valve in ('supply', 'atmosphere', 'vacuum'):
            assert ('response', 'right_j4 {} {}'.format(line, valve)) in failed
    assert not {subject for clause, subject in failed
                if clause == 'response' and subject.startswith('right_j5 b')}
    responses = [row['measured'] for row in report['rows']
                 if row['clause'] == 'response' and row['subject'].startswith('right_j4')]
    print(responses)


@pytest.mark.slow
def test_five_times_the_noise_fails_the_noise_clause(miswired_report):
    failed = failures(miswired_report[0])
    assert ('noise', 'right_j3') in failed
    assert ('noise', 'right_j5') not in failed
    assert ('noise', 'right_j4') not in failed


@pytest.mark.slow
def test_a_valve_open_at_start_fails_the_closed_at_start_clause(miswired_report):
    report, _ = miswired_report
    rows = {row['subject']: row for row in report['rows'] if row['clause'] == 'closed_at_start'}
    assert set(rows) == {'right_j3', 'right_j4', 'right_j5'}
    assert not rows['right_j4']['passed']
    assert 'line b atmosphere' in rows['right_j4']['measured']
    assert rows['right_j3']['passed'] and rows['right_j5']['passed']


@pytest.mark.slow
def test_a_malformed_command_ignored_fails_the_malformed_command_clause(miswired_report):
    report, _ = miswired_report
    # the line of the watchdog's step: right_j5's line a does not move, right_j3's noise may
    # look like a response of either line
    rows = {row['subject'].split()[0]: row for row in report['rows']
            if row['clause'] == 'malformed_command'}
    assert set(rows) == {'right_j3', 'right_j4', 'right_j5'}
    assert rows['right_j5']['subject'] == 'right_j5 b atmosphere'
    assert not rows['right_j5']['passed']
    assert 'still open' in rows['right_j5']['measured'], rows
    assert rows['right_j3']['passed'], rows
    assert rows['right_j4']['passed'], rows


def test_pressures_in_kpa_fail_the_pressure_units_clause(ros_context):
    board = MiswiredBoard(('right_j5',), scale=1e-3)
    driver = DriverTemplate(io=board, context=ros_context)
    try:
        report, status = run_check(ros_context, [driver], overrides=[
            Parameter('pulse_s', value=0.03), Parameter('vent_s', value=0.05),
            Parameter('hold_s', value=0.05), Parameter('settle_s', value=0.02),
            Parameter('max_response_s', value=0.01)])
    finally:
        driver.destroy_node()
    assert status == EXIT_FAILED
    failed = failures(report)
    assert ('pressure_units', 'right_j5 a') in failed
    assert ('pressure_units', 'right_j5 b') in failed


def test_it_refuses_to_run_beside_a_drive(ros_context):
    board = SimulatedBoard(('right_j5',))
    driver = DriverTemplate(io=board, context=ros_context)
    drive = Node('right_j5_drive', context=ros_context)
    state = drive.create_publisher(String, topics.joint_topic('right_j5', 'drive_state'),
                                   LATCHED_QOS)
    state.publish(String(data='ok: patient_in_charge'))
    try:
        report, status = run_check(ros_context, [driver, drive])
    finally:
        drive.destroy_node()
        driver.destroy_node()
    assert status == EXIT_REFUSED
    assert report is None
    assert not board.calls or all(a == b == CLOSED for _, _, a, b in board.calls)


class PulseRig:
    """
    ``sim_plant`` and ``check_driver`` in their own processes, an observer in this one.

    :meth:`start` returns once the check's supply pulse of right_j5's line a is open (a 0.3 s
    pulse); :meth:`close` stops whatever is still running.
    """

    def __init__(self, context, check_args=()):
        self.plant = lab_graph.start('sim_plant', ros_args=[
            '-p', 'joint_names:=[right_j5]', '-p', 'startup_brake_s:=60.0'])
        self.check = None
        self.check_args = list(check_args)
        self.observer = Node('check_observer', context=context)
        self.commands, self.echo = [], []
        self.observer.create_subscription(
            UInt8MultiArray, topics.joint_topic('right_j5', 'valves'),
            lambda msg: self.commands.append((time.monotonic(), tuple(msg.data))),
            QoSProfile(depth=100))
        self.observer.create_subscription(
            JointState, topics.VALVE_STATES,
            lambda msg: self.echo.append((time.monotonic(), tuple(msg.position))),
            QoSProfile(depth=100))
        self.executor = make_executor([self.observer], context=context)

    def spin_for(self, duration_s):
        """Spin the observer for ``duration_s``."""
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def pulsing(self):
        """Return True when the check has opened the supply valve of line a."""
        return any(codes[0] == SUPPLY for _, codes in self.commands)

    def start(self):
        """Start the check once the plant is up; return when its pulse is open."""
        deadline = time.monotonic() + 30.0
        while not self.echo and time.monotonic() < deadline:  # the plant is up
            self.executor.spin_once(timeout_sec=0.01)
        assert self.echo, 'sim_plant did not start'
        self.check = lab_graph.start('check_driver', '--joints', 'right_j5', ros_args=[
            '-p', 'discovery_s:=1.0', '-p', 'rest_s:=0.5', '-p', 'pulse_s:=0.3',
            '-p', 'pulse_delta_pa:=150000.0'] + self.check_args)
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline and not self.pulsing():
            self.executor.spin_once(timeout_sec=0.01)
        if not self.pulsing():
            print(lab_graph.stop(self.check, signal.SIGINT))
            self.check = None
            raise AssertionError('no pulse started')
        self.spin_for(0.05)  # inside the 0.3 s pulse
        assert self.commands[-1][1] == (SUPPLY, CLOSED), 'the pulse is not open'

    def wait_for_check(self, timeout_s=15.0):
        """Spin until the check exits (bounded), then 0.3 s more; return its status, output."""
        deadline = time.monotonic() + timeout_s
        while self.check.poll() is None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
        self.spin_for(0.3)
        status, output = lab_graph.finish(self.check, 5.0)
        self.check = None
        print(output)
        return status, output

    def close(self):
        """Stop the observer and every process still running."""
        self.executor.shutdown()
        self.observer.destroy_node()
        if self.check is not None:
            lab_graph.stop(self.check, signal.SIGKILL)
        if self.plant.poll() is None:
            lab_graph.stop(self.plant, signal.SIGINT)
        else:
            lab_graph.finish(self.plant, 5.0)


@pytest.mark.slow
def test_a_stop_signal_in_a_pulse_leaves_both_valves_closed(ros_context):
    rig = PulseRig(ros_context)
    try:
        rig.start()
        stopped = time.monotonic()
        rig.check.send_signal(signal.SIGINT)
        status, output = rig.wait_for_check()
        assert status == EXIT_INTERRUPTED, output
        assert rig.commands[-1][1] == (CLOSED, CLOSED)
        closes = [t for t, codes in rig.commands if t >= stopped and codes == (CLOSED, CLOSED)]
        assert closes and closes[0] - stopped <= CLOSED_WITHIN_S, (stopped, rig.commands[-8:])
        assert rig.echo and rig.echo[-1][1][:2] == (0.0, 0.0)
    finally:
        rig.close()


LOST_DRIVER_S = 0.3
"""The lost-driver test's ``lost_driver_s``, s."""
LOST_NOTICED_S = 0.15
"""The check's closes arrive within this past ``LOST_DRIVER_S`` after the driver died, s."""
IN_FLIGHT_S = 0.02
"""A pulse command sent just before the driver died may arrive this much after it, s."""


@pytest.mark.slow
def test_a_driver_lost_in_a_pulse_stops_the_check_with_both_valves_closed(ros_context):
    rig = PulseRig(ros_context, ['-p', 'lost_driver_s:={}'.format(LOST_DRIVER_S)])
    try:
        rig.start()
        killed = time.monotonic()
        rig.plant.send_signal(signal.SIGKILL)
        status, output = rig.wait_for_check()
        assert status == EXIT_FAILED, output
        assert 'driver is lost' in output and 'no /joint_states for' in output, output
        after = [(t - killed, codes) for t, codes in rig.commands if t >= killed]
        print(after)
        assert rig.commands[-1][1] == (CLOSED, CLOSED), after
        assert all(codes == (CLOSED, CLOSED) for t, codes in after if t > IN_FLIGHT_S), after
        closes = [t for t, codes in after if t > IN_FLIGHT_S]
        assert closes and LOST_DRIVER_S - 0.05 <= closes[0] <= LOST_DRIVER_S + LOST_NOTICED_S, \
            after
    finally:
        rig.close()
