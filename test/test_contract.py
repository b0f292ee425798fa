"""
The topic contract as code: its entries, the live stack's endpoints, docs/hardware.md.

The entries (:mod:`exo_pneumatic.wire.contract`) are checked against the figures the nodes
use (the plant's valve timeout, the drives' pressure range, stale timeout, keep-alive and
rate); a stack in this process (plant, two composed drives, one drive on its own, mode
manager, trajectory follower, robot description; lockstep, so ``/clock`` is taken) is
checked on the graph: every topic of the contract exists, every ``/exo`` topic is in the
contract, and every endpoint's type, reliability, durability and depth are the contract's
for its side.  The tables of docs/hardware.md are the contract's rendering.
"""

import dataclasses
import os
import time

from contract_check import depth_problems
from contract_check import graph_topics
from contract_check import qos_problems
from contract_check import wait_for_topics
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_inputs import SENSOR_MAX_PA
from exo_pneumatic.model.valve_codes import VALVE_NAMES
from exo_pneumatic.wire import contract
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HARDWARE_MD = os.path.join(REPO, 'docs', 'hardware.md')
STACK_JOINTS = ('right_j3', 'right_j5')
LONE_JOINT = 'left_j1'
OBSERVER = 'contract_observer'


# -- the entries ------------------------------------------------------------------------------


def test_every_key_is_unique_and_found():
    keys = [entry.key for entry in contract.TOPICS]
    assert len(keys) == len(set(keys))
    for entry in contract.TOPICS:
        assert contract.topic(entry.key) is entry
    with pytest.raises(KeyError):
        contract.topic('nothing')
    assert [o.key for o in contract.OBLIGATIONS] == [
        contract.obligation(o.key).key for o in contract.OBLIGATIONS]
    for entry in contract.OBLIGATIONS:
        for key in entry.topics:
            contract.topic(key)


def test_entries_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        contract.JOINT_STATES.pattern = '/other'
    with pytest.raises(dataclasses.FrozenInstanceError):
        contract.SENSOR.depth = 5


def test_names_and_matching():
    assert contract.PRESSURE_A.name(joint='right_j5') == '/exo/right_j5/pressure_a'
    assert contract.STIFFNESS_TARGETS.names(modes=MODES) == tuple(
        '/exo/stiffness_targets/' + mode for mode in MODES)
    assert len(contract.VALVES.names()) == 12
    assert contract.JOINT_STATES.names() == ('/joint_states',)
    with pytest.raises(ValueError):
        contract.VALVES.name()
    assert contract.find('/exo/left_j2/valves') is contract.VALVES
    assert contract.find('/exo/left_j2/pressure_b') is contract.PRESSURE_B
    assert contract.find('/exo/left_j2/nothing') is None
    assert contract.find('/exo/mode') is contract.MODE
    # Each name is one entry's only.
    for entry in contract.TOPICS:
        for name in entry.names(modes=MODES):
            assert [e.key for e in contract.TOPICS if e.matches(name)] == [entry.key]


def test_the_hardware_part_is_what_a_driver_serves():
    hardware = contract.topics_of(contract.Part.HARDWARE)
    assert [entry.key for entry in hardware] == [
        'joint_states', 'pressure_a', 'pressure_b', 'valves', 'valve_states']
    for entry in hardware:
        if entry.key == 'valves':
            assert entry.publisher == contract.DRIVE and entry.subscribers == (contract.DRIVER,)
            assert entry.subscriber_qos == contract.VALVE_TAKER
        else:
            assert entry.publisher == contract.DRIVER and entry.stamp is contract.Stamp.CYCLE
            assert entry.subscriber_qos == contract.SENSOR
            assert entry.rate_hz == contract.NOMINAL_RATE_HZ
    assert not contract.VALVE_STATES.required and contract.JOINT_STATES.required


def test_the_figures_are_the_nodes_own(ros_context):
    from exo_pneumatic.ros.drive_node import JointDrive
    from exo_pneumatic.ros.plant_node import SimPlant
    from exo_pneumatic.sim.loop import LossyLink
    assert contract.VALVE_CODES == tuple(sorted(VALVE_NAMES)) == (0, 1, 2, 3)
    assert contract.PRESSURE_RANGE_PA == (0.0, SENSOR_MAX_PA)
    from rclpy.parameter import Parameter
    drive = JointDrive(node_name='figures_drive', joint='right_j5', context=ros_context,
                       parameter_overrides=[Parameter('autostart', value=False)])
    plant = SimPlant(node_name='figures_plant', context=ros_context)
    try:
        assert contract.VALVE_TIMEOUT_S == plant.valve_timeout_s == LossyLink().valve_timeout_s
        assert (contract.OPEN_VALVE_TIMEOUT_S == plant.open_valve_timeout_s
                == LossyLink().open_valve_timeout_s)
        assert contract.NOMINAL_RATE_HZ == plant.rate_hz == drive.control_rate_hz
        assert contract.STALE_TIMEOUT_S == drive.stale_timeout_s
        assert contract.KEEPALIVE_S == drive.valve_keepalive_s
    finally:
        drive.destroy_node()
        plant.destroy_node()


# -- docs/hardware.md ---------------------------------------------------------------------------


def test_the_tables_of_hardware_md_are_the_contracts():
    with open(HARDWARE_MD, encoding='utf-8') as stream:
        text = stream.read()
    for name in contract.render_tables():
        assert '<!-- contract:{} -->'.format(name) in text, name
    assert contract.update_document(text) == text, (
        'docs/hardware.md is out of date: run contract.write_document on it')
    for entry in contract.OBLIGATIONS:
        assert '### `{}`'.format(entry.key) in text, 'no prose on ' + entry.key


def test_update_document_rewrites_a_stale_table():
    stale = 'a\n<!-- contract:obligations -->\n| old |\n<!-- /contract -->\nb\n'
    updated = contract.update_document(stale)
    assert contract.render_obligations() in updated and '| old |' not in updated
    assert updated.startswith('a\n') and updated.endswith('b\n')
    with pytest.raises(ValueError):
        contract.update_document('<!-- contract:nothing -->\nx\n<!-- /contract -->')


# -- the live stack ---------------------------------------------------------------------------


@pytest.fixture(scope='module')
def live():
    """Yield ``(stack, observer, lone drive)``: a lockstep stack of two joints and one more."""
    import rclpy
    from exo_pneumatic.ros.bringup import Stack
    from exo_pneumatic.ros.drive_node import JointDrive
    from rclpy.context import Context
    from rclpy.node import Node
    context = Context()
    rclpy.init(context=context)
    stack = None
    try:
        stack = Stack(context=context, joints=STACK_JOINTS, realtime=False, manager_params={})
        lone = JointDrive(node_name='lone_drive', joint=LONE_JOINT, context=context)
        stack.add_node(lone)
        observer = Node(OBSERVER, context=context)
        stack.add_node(observer)
        assert stack.run_for(0.2)
        yield stack, observer, lone
    finally:
        if stack is not None:
            stack.shutdown()
        rclpy.try_shutdown(context=context)


def expected_names(joints=STACK_JOINTS + (LONE_JOINT,)):
    """Return ``{name: entry}`` of every contract topic the live stack has for ``joints``."""
    names = {}
    for entry in contract.TOPICS:
        for name in entry.names(joints=joints, modes=MODES):
            names[name] = entry
    return names


def test_every_contract_topic_is_on_the_live_graph(live):
    stack, observer, _ = live
    missing = wait_for_topics(observer, expected_names(),
                              spin=lambda: stack.executor.spin_once(timeout_sec=0.01))
    assert not missing, 'contract topics not on the graph: {}'.format(sorted(missing))
    for name, entry in expected_names(STACK_JOINTS).items():  # the plant's joints
        publishers = observer.get_publishers_info_by_topic(name)
        subscriptions = observer.get_subscriptions_info_by_topic(name)
        if entry.publisher != contract.USER:
            assert publishers, 'nobody publishes ' + name
        if entry.subscribers != (contract.ANYONE,):
            assert subscriptions, 'nobody takes ' + name


def test_every_exo_topic_of_the_live_graph_is_in_the_contract(live):
    stack, observer, _ = live
    wait_for_topics(observer, expected_names(),
                    spin=lambda: stack.executor.spin_once(timeout_sec=0.01))
    for name, types in graph_topics(observer).items():
        entry = contract.find(name)
        assert entry is not None or not name.startswith('/exo/'), (
            '{} is not in the contract'.format(name))
        if entry is not None:
            assert types == (entry.msg_type,), (name, types)


def test_every_live_endpoint_has_the_contracts_type_and_qos(live):
    stack, observer, lone = live
    wait_for_topics(observer, expected_names(),
                    spin=lambda: stack.executor.spin_once(timeout_sec=0.01))
    problems = []
    checked = 0
    for name in graph_topics(observer):
        entry = contract.find(name)
        if entry is not None:
            problems += qos_problems(observer, name, entry, ignore_nodes=(OBSERVER,))
            checked += 1
    assert checked >= len(expected_names())
    companions = [subscription.node for owner in (stack.fanout, lone)
                  for subscription in (owner.joint_states, owner.valve_states)
                  if subscription is not None]
    problems += depth_problems(list(stack.nodes) + companions)
    assert not problems, '\n'.join(problems)


def test_the_check_finds_a_wrong_qos(live):
    from exo_pneumatic.runtime.qos import SENSOR_QOS
    from rclpy.node import Node
    from std_msgs.msg import Float64
    stack, observer, _ = live
    name = contract.EFFORT.name(joint='right_j5')
    wrong = Node('wrong_qos', context=observer.context)
    wrong.create_publisher(Float64, name, SENSOR_QOS)
    try:
        deadline = time.monotonic() + 5.0
        while (len(observer.get_publishers_info_by_topic(name)) < 2
               and time.monotonic() < deadline):
            stack.executor.spin_once(timeout_sec=0.01)
        problems = qos_problems(observer, name, contract.EFFORT)
        assert problems == ['wrong_qos publisher of {}: reliability BEST_EFFORT (contract '
                            'reliable)'.format(name)]
        assert depth_problems([wrong]) == ['wrong_qos publisher of {}: depth 1 (contract '
                                           '10)'.format(name)]
    finally:
        wrong.destroy_node()


def test_a_publisher_serves_a_subscription_as_dds_matches_them():
    reliable, best_effort = contract.STATE, contract.SENSOR
    latched = contract.LATCHED
    assert reliable.serves(best_effort) and reliable.serves(reliable)
    assert not best_effort.serves(reliable)
    assert latched.serves(reliable) and latched.serves(latched)
    assert not reliable.serves(latched)  # a transient-local reader needs a transient-local writer
    assert best_effort.serves(best_effort)
