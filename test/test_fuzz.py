"""
Arbitrary messages at the drives, the plant and the mode manager (hypothesis, in-process).

Whatever arrives: no callback raises (the executor keeps running and every node still answers
afterwards), no valve command leaves a drive outside 0-3, no pressure target outside
[floor, ceiling], and every rejection cause is logged once (the rejection logs run on a
frozen clock here, so a second line for a cause would be a flood).
"""

import math

from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import topics
from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import settings
from hypothesis import strategies as st
from probe import Probe
import pytest
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray
from std_srvs.srv import Trigger

JOINTS = ['right_j5', 'left_j3']
FLOOR_PA, CEIL_PA = 5e3, 600e3

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                   st.sampled_from([0.0, -1.0, 1e300, -1e300, 5e3, 1e5, 6e5, 2e6]))
names = st.lists(st.sampled_from(JOINTS + ['left_j9', '', 'right_j5 ', 'x' * 300]),
                 max_size=4)
joint_states = st.builds(
    lambda n, p, v, e: JointState(name=n, position=p, velocity=v, effort=e),
    names, st.lists(floats, max_size=4), st.lists(floats, max_size=4),
    st.lists(floats, max_size=4))
pressures = st.builds(lambda p, v: FluidPressure(fluid_pressure=p, variance=v), floats, floats)
strings = st.builds(lambda t: String(data=t), st.one_of(
    st.text(max_size=40), st.sampled_from(['robot_in_charge', 'patient_in_charge', 'ROBOT', ''])))
valve_arrays = st.builds(lambda d: UInt8MultiArray(data=d),
                         st.lists(st.integers(0, 255), max_size=5))

JS_TOPICS = [topics.JOINT_STATES, topics.JOINT_COMMAND, topics.HUMAN_TORQUE,
             topics.PATIENT_TARGET, topics.stiffness_targets('robot_in_charge'),
             topics.stiffness_targets('patient_in_charge')]
PRESSURE_TOPICS = [topics.joint_topic(j, leaf) for j in JOINTS
                   for leaf in ('pressure_a', 'pressure_b')]
STRING_TOPICS = [topics.MODE, topics.MODE_REQUEST]
VALVE_TOPICS = [topics.joint_topic(j, 'valves') for j in JOINTS]

messages = st.lists(st.one_of(
    st.tuples(st.sampled_from(JS_TOPICS), joint_states),
    st.tuples(st.sampled_from(PRESSURE_TOPICS), pressures),
    st.tuples(st.sampled_from(STRING_TOPICS), strings),
    st.tuples(st.sampled_from(VALVE_TOPICS), valve_arrays)), min_size=1, max_size=12)


class Recorder:
    """Stands in for a drive publisher: keeps what the drive sends, then sends it."""

    def __init__(self, publisher, store):
        self._publisher = publisher
        self._store = store

    def publish(self, msg):
        data = cdr.unpack_uint8_array(msg) if isinstance(msg, bytes) else msg.data
        self._store.append(list(data))
        self._publisher.publish(msg)

    def __getattr__(self, name):
        """Delegate the rest (``wait_for_all_acked``, ...) to the publisher."""
        return getattr(self.__dict__['_publisher'], name)


@pytest.mark.slow
def test_arbitrary_messages_kill_no_node_and_break_no_limit(ros_context):
    # Drives that hold (a foreign /joint_states or valve command) skip some cycles; the
    # lockstep plant then steps after lockstep_timeout_s of wall time, which need not be the
    # default's half second in one process (the spin loop is the same either way).
    stack = Stack(context=ros_context, joints=JOINTS, realtime=False, manager_params={},
                  plant_params={'lockstep_timeout_s': 0.05})
    probe = Probe(ros_context, {topics.MODE: String})
    stack.add_node(probe)
    sent_valves = {j: [] for j in JOINTS}
    sent_targets = {j: [] for j in JOINTS}
    log_lines = []
    nodes = {node.get_name(): node
             for node in [stack.plant, stack.mode_manager] + list(stack.drives.values())}
    for name, node in nodes.items():
        node.rejections = RejectionLog(lambda text, name=name: log_lines.append((name, text)),
                                       clock=lambda: 0.0)
    for joint, drive in stack.drives.items():
        drive.valves_publisher = Recorder(drive.valves_publisher, sent_valves[joint])
        drive._pub_targets = Recorder(drive._pub_targets, sent_targets[joint])
    publishers = {}
    for topic in JS_TOPICS:
        publishers[topic] = probe.publisher(JointState, topic)
    for topic in PRESSURE_TOPICS:
        publishers[topic] = probe.publisher(FluidPressure, topic)
    publishers[topics.MODE] = probe.publisher(String, topics.MODE, LATCHED_QOS)
    publishers[topics.MODE_REQUEST] = probe.publisher(String, topics.MODE_REQUEST)
    for topic in VALVE_TOPICS:
        publishers[topic] = probe.publisher(UInt8MultiArray, topic)
    try:
        assert stack.run_for(0.5)

        @settings(max_examples=200, derandomize=True, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(messages)
        def fuzz(batch):
            for topic, msg in batch:
                publishers[topic].publish(msg)
            # Callbacks run inside spin_once: an exception there would surface here.
            assert stack.run_for(0.02)

        fuzz()
        # Stop the fuzzers (their reliable histories would keep feeding the plant foreign
        # valve commands, which the drives rightly see as stuck valves), let the queues
        # drain, then reset as an operator would: garbage pressures and foreign valve
        # commands may have latched faults (a hold).
        for topic in publishers:
            probe.drop_publisher(topic)
        assert stack.run_for(1.0)
        for joint in JOINTS:
            client = probe.create_client(Trigger, topics.joint_topic(joint, 'reset_faults'))
            assert stack.spin_until(client.service_is_ready, 10.0)
            future = client.call_async(Trigger.Request())
            assert stack.spin_until(future.done, 10.0) and future.result().success
        cycles = {j: d.cycles for j, d in stack.drives.items()}
        assert stack.run_for(0.5)
        assert all(d.cycles > cycles[j] for j, d in stack.drives.items()), {
            j: d.state for j, d in stack.drives.items()}
        request = probe.publisher(String, topics.MODE_REQUEST)
        for mode in ('robot_in_charge', 'patient_in_charge'):
            # A new publisher: re-publish until discovery has matched it (bounded).
            for _ in range(100):
                request.publish(String(data=mode))
                if stack.spin_until(lambda: stack.mode_manager.mode == mode, 0.1):
                    break
            assert stack.mode_manager.mode == mode
            assert stack.spin_until(
                lambda: all(d.controller.mode == mode for d in stack.drives.values()), 10.0)
    finally:
        stack.shutdown()
    for joint in JOINTS:
        assert sent_valves[joint]
        assert all(len(v) == 2 and set(v) <= {0, 1, 2, 3} for v in sent_valves[joint])
        targets = [p for v in sent_targets[joint] for p in v if not math.isnan(p)]
        assert all(FLOOR_PA <= p <= CEIL_PA for p in targets), (min(targets), max(targets))
    # Once per cause: as many log lines as causes, for every node.
    counted = 0
    for name, node in nodes.items():
        causes = node.rejections.counts
        lines = [text for who, text in log_lines if who == name]
        assert len(lines) == len(causes), (name, causes, lines)
        counted += sum(causes.values())
    print('rejections: {} in {} log lines'.format(counted, len(log_lines)))
    assert counted > len(log_lines)
