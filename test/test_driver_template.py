"""
The driver template on the simulated boards: the contract's obligations, and a drive on it.

Everything in this process: the template (:mod:`exo_pneumatic.ros.driver_template`) over a
:class:`~exo_pneumatic.ros.simulated_board.SimulatedBoard` (the plant behind the I/O
interface, in real time), a probe that records what the template publishes and sends valve
commands as a drive would, and, for the last test, a drive of ``bringup --no-plant``'s kind
(:class:`exo_pneumatic.ros.bringup.Stack` without its plant) against it.
"""

import math
import time

from contract_check import depth_problems
from contract_check import qos_problems
from contract_check import wait_for_topics
from exo_pneumatic.ros.driver_template import DriverIO
from exo_pneumatic.ros.driver_template import DriverTemplate
from exo_pneumatic.ros.driver_template import load_io_class
from exo_pneumatic.ros.simulated_board import SimulatedBoard
from exo_pneumatic.runtime.spinning import make_executor
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from probe import Probe
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray

JOINTS = ('right_j3', 'right_j5')
JOINT = 'right_j5'
WATCHDOG_SLACK_S = 0.1
"""A watchdog closes within its timeout plus this (a cycle, and a loaded machine), s."""


class Rig:
    """The template on simulated boards, a probe, one executor."""

    def __init__(self, context, joints=JOINTS):
        self.board = SimulatedBoard(joints)
        self.driver = DriverTemplate(io=self.board, context=context)
        self.probe = Probe(context, {
            topics.joint_topic(JOINT, 'pressure_a'): FluidPressure,
            topics.joint_topic(JOINT, 'pressure_b'): FluidPressure,
            topics.VALVE_STATES: JointState})
        self.executor = make_executor([self.driver, self.probe], context=context)
        self.valves = self.probe.publisher(UInt8MultiArray, topics.joint_topic(JOINT, 'valves'))

    def spin_until(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def spin(self, seconds):
        self.spin_until(lambda: False, seconds)

    def applied(self, joint=JOINT):
        return tuple(int(code) for code in self.board.plant.applied_valves[JOINTS.index(joint)])

    def send(self, codes):
        self.valves.publish(UInt8MultiArray(data=bytes(codes)))

    def close(self):
        self.executor.shutdown()
        self.driver.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def rig(ros_context):
    rig = Rig(ros_context)
    try:
        assert rig.spin_until(lambda: len(rig.probe.messages[topics.JOINT_STATES]) >= 5, 10.0)
        yield rig
    finally:
        rig.close()


def test_valves_are_closed_at_start_before_anything_is_published(ros_context):
    class Recording(SimulatedBoard):

        def __init__(self, joints):
            super().__init__(joints)
            self.reads_before_close = None

        def read_pressures(self):
            if self.reads_before_close is None:
                self.reads_before_close = len(self.calls)
            return super().read_pressures()

    board = Recording(JOINTS)
    driver = DriverTemplate(io=board, context=ros_context)
    try:
        # Every joint closed in the constructor: before the first cycle, timer or message.
        assert [(joint, a, b) for _, joint, a, b in board.calls] == [(0, 0, 0), (1, 0, 0)]
        assert driver.cycles == 0
        executor = make_executor([driver], context=ros_context)
        deadline = time.monotonic() + 5.0
        while driver.cycles < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert board.reads_before_close == 2
        executor.shutdown()
    finally:
        driver.destroy_node()


def test_the_watchdog_closes_a_joint_whose_commands_stop(rig):
    # A valve open: the drives renew the command every cycle, so the open-valve watchdog
    # (shorter than the joint's valve watchdog) is the one that acts.
    rig.send((1, 2))
    assert rig.spin_until(lambda: rig.applied() == (1, 2), 5.0)
    opened = time.monotonic()
    assert rig.applied('right_j3') == (0, 0)
    assert rig.spin_until(lambda: rig.applied() == (0, 0), 2.0)
    closed_after = time.monotonic() - opened
    print('closed {:.3f} s after the last command'.format(closed_after))
    assert contract.OPEN_VALVE_TIMEOUT_S - 0.01 <= closed_after
    assert closed_after <= contract.OPEN_VALVE_TIMEOUT_S + WATCHDOG_SLACK_S
    assert rig.driver.watchdog_closures == 1
    # The echo reports the closed codes.
    rig.spin(0.05)
    echo = rig.probe.last(topics.VALVE_STATES)
    assert list(echo.position[echo.name.index(topics.valve_state_name(JOINT, 'a')):][:2]) == [
        0.0, 0.0]


def test_commands_renewed_every_cycle_keep_the_valves_open(rig):
    rig.send((1, 1))
    assert rig.spin_until(lambda: rig.applied() == (1, 1), 5.0)
    period = 1.0 / contract.NOMINAL_RATE_HZ
    for _ in range(80):  # 0.4 s: twenty open-valve watchdog periods
        rig.spin(period)
        assert rig.applied() == (1, 1)
        rig.send((1, 1))
    assert rig.driver.watchdog_closures == 0


@pytest.mark.parametrize('data', [b'\x01', b'\x01\x02\x03', b'\x01\x04'],
                         ids=['one code', 'three codes', 'code 4'])
def test_a_malformed_command_closes_the_joint_at_once(rig, data):
    rig.send((2, 2))
    assert rig.spin_until(lambda: rig.applied() == (2, 2), 5.0)
    rig.valves.publish(UInt8MultiArray(data=data))
    assert rig.spin_until(lambda: rig.applied() == (0, 0), 0.05)
    assert rig.driver.rejections.counts


def test_the_valves_are_closed_at_exit_and_the_boards_released(ros_context):
    rig = Rig(ros_context)
    try:
        assert rig.spin_until(lambda: rig.probe.publisher(
            UInt8MultiArray, topics.joint_topic(JOINT, 'valves')).get_subscription_count(), 5.0)
        rig.send((1, 3))
        assert rig.spin_until(lambda: rig.applied() == (1, 3), 5.0)
    finally:
        rig.close()
    assert rig.applied() == (0, 0) and rig.board.closed


def test_stamps_run_forward_and_a_cycle_shares_one(rig):
    assert rig.spin_until(lambda: len(rig.probe.messages[topics.JOINT_STATES]) >= 40, 10.0)

    def stamps(topic):
        return [msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
                for _, msg in rig.probe.messages[topic]]
    joint_states = stamps(topics.JOINT_STATES)
    assert all(b > a for a, b in zip(joint_states, joint_states[1:]))
    assert abs(joint_states[-1] - time.time()) < 1.0  # wall time, near now
    for topic in (topics.joint_topic(JOINT, 'pressure_a'), topics.VALVE_STATES):
        assert set(stamps(topic)[-20:-3]) <= set(joint_states), topic
    low, high = contract.PRESSURE_RANGE_PA
    for _, msg in rig.probe.messages[topics.joint_topic(JOINT, 'pressure_b')]:
        assert low <= msg.fluid_pressure <= high
        assert abs(msg.fluid_pressure - 100e3) < 5e3  # closed valves: the atmosphere, in Pa
    msg = rig.probe.last(topics.JOINT_STATES)
    assert list(msg.name) == list(JOINTS) and len(msg.position) == len(JOINTS)
    first = rig.driver.next_stamp_ns()
    assert rig.driver.next_stamp_ns() > first


def test_the_template_endpoints_are_the_contracts(rig):
    names = [name for entry in contract.topics_of(contract.Part.HARDWARE)
             for name in entry.names(joints=JOINTS)]
    assert not wait_for_topics(rig.probe, names)
    problems = []
    for name in names:
        problems += qos_problems(rig.probe, name, contract.find(name), ignore_nodes=('probe',))
        assert rig.probe.get_publishers_info_by_topic(name) or name.endswith('/valves')
    problems += depth_problems([rig.driver])
    assert not problems, '\n'.join(problems)


def test_io_class_is_loaded_from_its_parameter(ros_context):
    assert load_io_class('exo_pneumatic.ros.simulated_board:SimulatedBoard') is SimulatedBoard
    for bad in ('exo_pneumatic.ros.simulated_board:Nothing', 'no_such_module:X',
                'exo_pneumatic.ros.driver_template:DriverTemplate'):
        with pytest.raises(ValueError):
            load_io_class(bad)
    driver = DriverTemplate(context=ros_context, parameter_overrides=[
        Parameter('joint_names', value=['left_j2'])])
    try:
        assert isinstance(driver.io, SimulatedBoard) and driver.io.joints == ('left_j2',)
    finally:
        driver.destroy_node()


def test_a_board_that_fails_closes_every_valve(ros_context):
    class Failing(SimulatedBoard):

        fail = False

        def read_encoders(self):
            if self.fail:
                raise OSError('bus error')
            return super().read_encoders()

    board = Failing(JOINTS)
    driver = DriverTemplate(io=board, context=ros_context)
    executor = make_executor([driver], context=ros_context)
    try:
        driver.apply(1, 1, 1)
        board.fail = True
        published = driver.cycles
        deadline = time.monotonic() + 2.0
        while not driver.rejections.counts and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert driver.applied == [(0, 0), (0, 0)] and driver.cycles == published
    finally:
        executor.shutdown()
        driver.destroy_node()


def test_a_lab_io_needs_only_the_three_methods():
    class Minimal(DriverIO):

        def read_encoders(self):
            return [0.0], [0.0], []

        def read_pressures(self):
            return [100e3], [100e3]

        def set_valves(self, joint, code_a, code_b):
            pass

    io = Minimal(['right_j1'])
    assert io.joints == ('right_j1',) and io.pressure_variance_pa2() == 0.0
    io.close()
    with pytest.raises(TypeError):
        DriverIO(['right_j1'])


def test_a_drive_runs_on_the_template(ros_context):
    from exo_pneumatic.ros.bringup import Stack
    board = SimulatedBoard([JOINT], brake_s=1.5)
    driver = DriverTemplate(io=board, context=ros_context)
    stack = Stack(context=ros_context, joints=[JOINT], realtime=True, with_plant=False,
                  manager_params=None, with_description=False)
    stack.add_node(driver)
    drive = stack.drives[JOINT]
    try:
        assert stack.spin_until(lambda: drive.state == 'ok: patient_in_charge', 10.0), (
            drive.state)
        start = time.monotonic()
        cycles = drive.cycles
        assert stack.spin_until(lambda: time.monotonic() - start > 3.0, 10.0)
        rate = (drive.cycles - cycles) / (time.monotonic() - start)
        plant = board.plant
        print('drive: {}, {:.0f} cycles/s; line a {:.0f} Pa, line b {:.0f} Pa, q {:.3f} rad, '
              'watchdog closures {}'.format(drive.state, rate, plant.pressures_a_pa[0],
                                            plant.pressures_b_pa[0], plant.positions_rad[0],
                                            driver.watchdog_closures))
        assert drive.state == 'ok: patient_in_charge'
        assert rate > 0.5 * contract.NOMINAL_RATE_HZ
        assert any(a or b for _, _, a, b in board.calls)  # the drive built its pressures
        assert not plant.braked[0]
        assert abs(plant.positions_rad[0]) < 0.1 and math.isfinite(plant.positions_rad[0])
    finally:
        stack.shutdown()
    assert tuple(board.plant.applied_valves[0]) == (0, 0)
