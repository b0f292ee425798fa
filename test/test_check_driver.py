"""
``check_driver`` against the simulated plant and against broken stand-in drivers.

In this process (a private Context each, one EventsExecutor spun in bounded rounds): the
check beside ``sim_plant`` on the ``lab`` profile, every clause passing and the profile it
writes recovering the plant's figures; beside the driver template on miswired simulated boards
(a swapped line, a stuck supply valve, no watchdog, stamps that run back, a joint not served,
pressures in kPa), each failure named with its clause; beside a drive, a refusal.  In real
processes: a stop signal in the middle of a pulse leaves both valves closed.
"""

import signal
import time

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
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray

DEAD_TIME_TOLERANCE_S = 0.001
NOISE_TOLERANCE = 0.1
LATENCY_TOLERANCE_S = 0.002
QUICK = [Parameter('discovery_s', value=0.8), Parameter('rest_s', value=0.6)]
"""A shorter discovery and rest than the defaults: the tests' drivers are up at once."""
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
            'latency'} <= clauses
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
    """The driver template with its watchdog off, or with stamps that run back now and then."""

    def __init__(self, io, watchdog=True, back_every=0, **kwargs):
        self.watchdog_on = watchdog
        self.back_every = back_every
        super().__init__(io=io, **kwargs)

    def check_watchdog(self, now_s):
        if self.watchdog_on:
            super().check_watchdog(now_s)

    def next_stamp_ns(self):
        stamp = super().next_stamp_ns()
        if self.back_every and self.cycles % self.back_every == self.back_every - 1:
            return stamp - 20_000_000
        return stamp


class MiswiredBoard(SimulatedBoard):
    """Simulated boards with a joint's lines swapped, a supply valve stuck, or kPa readings."""

    def __init__(self, joints, swapped=(), stuck_supply_a=(), scale=1.0):
        super().__init__(joints, brake_s=60.0)
        self.swapped = set(swapped)
        self.stuck = set(stuck_supply_a)
        self.scale = scale

    def set_valves(self, joint, code_a, code_b):
        name = self.joints[joint]
        if name in self.swapped:
            code_a, code_b = code_b, code_a
        if name in self.stuck and code_a == SUPPLY:
            code_a = CLOSED
        super().set_valves(joint, code_a, code_b)

    def read_pressures(self):
        line_a, line_b = super().read_pressures()
        return [v * self.scale for v in line_a], [v * self.scale for v in line_b]


@pytest.fixture(scope='module')
def miswired_report():
    """Yield the report of one check of a miswired driver: right_j3 swapped, right_j5 stuck."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    try:
        board = MiswiredBoard(('right_j3', 'right_j5'), swapped=('right_j3',),
                              stuck_supply_a=('right_j5',))
        driver = BrokenDriver(board, watchdog=False, back_every=40, context=context)
        try:
            report, status = run_check(context, [driver],
                                       joints=['right_j3', 'right_j5', 'right_j6'])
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
    assert report['joints'] == ['right_j3', 'right_j5']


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


@pytest.mark.slow
def test_a_stop_signal_in_a_pulse_leaves_both_valves_closed(ros_context):
    plant = lab_graph.start('sim_plant', ros_args=[
        '-p', 'joint_names:=[right_j5]', '-p', 'startup_brake_s:=60.0'])
    check = None
    observer = Node('check_observer', context=ros_context)
    commands, echo = [], []
    observer.create_subscription(
        UInt8MultiArray, topics.joint_topic('right_j5', 'valves'),
        lambda msg: commands.append((time.monotonic(), tuple(msg.data))), QoSProfile(depth=100))
    observer.create_subscription(
        JointState, topics.VALVE_STATES,
        lambda msg: echo.append((time.monotonic(), tuple(msg.position))), QoSProfile(depth=100))
    executor = make_executor([observer], context=ros_context)
    try:
        deadline = time.monotonic() + 30.0
        while not echo and time.monotonic() < deadline:  # the plant is up
            executor.spin_once(timeout_sec=0.01)
        assert echo, 'sim_plant did not start'
        check = lab_graph.start('check_driver', '--joints', 'right_j5', ros_args=[
            '-p', 'discovery_s:=1.0', '-p', 'rest_s:=0.5', '-p', 'pulse_s:=0.3',
            '-p', 'pulse_delta_pa:=150000.0'])
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline and not any(
                codes[0] == SUPPLY for _, codes in commands):
            executor.spin_once(timeout_sec=0.01)
        if not any(codes[0] == SUPPLY for _, codes in commands):
            print(lab_graph.stop(check, signal.SIGINT))
            check = None
            raise AssertionError('no pulse started')
        settle = time.monotonic() + 0.05  # inside the 0.3 s pulse
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.005)
        assert commands[-1][1] == (SUPPLY, CLOSED), 'the pulse is not open'
        stopped = time.monotonic()
        check.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 15.0
        while check.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.005)
        tail = time.monotonic() + 0.3
        while time.monotonic() < tail:
            executor.spin_once(timeout_sec=0.005)
        status, output = lab_graph.finish(check, 5.0)
        check = None
        print(output)
        assert status == EXIT_INTERRUPTED, output
        last_time, last = commands[-1]
        assert last == (CLOSED, CLOSED)
        closes = [t for t, codes in commands if t >= stopped and codes == (CLOSED, CLOSED)]
        assert closes and closes[0] - stopped <= CLOSED_WITHIN_S, (stopped, commands[-8:])
        assert echo and echo[-1][1][:2] == (0.0, 0.0)
    finally:
        executor.shutdown()
        observer.destroy_node()
        if check is not None:
            lab_graph.stop(check, signal.SIGKILL)
        lab_graph.stop(plant, signal.SIGINT)
