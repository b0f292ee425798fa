"""
The live view (``exo_pneumatic.live.view``) against a lockstep stack, over loopback.

A WebSocket client (``websockets``, subprotocol ``foxglove.websocket.v1``) checks what the
Foxglove app relies on: the advertised channels (``cdr``, ``ros2msg``, the schema text of the
installed definitions), ``/joint_states`` forwarded as CDR that ``rclpy`` decodes, a mode switch
by client publishing on ``/exo/mode_request``, and a refused client publish on a topic the stack
does not take as a command.  Waits are bounded; no timing is asserted.
"""

import json
import socket
import struct
import time

from exo_pneumatic.live.view import LiveView
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.runtime.qos import STATE_QOS
from exo_pneumatic.wire import msgdefs
from exo_pneumatic.wire import topics
import pytest
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

connect = pytest.importorskip('websockets.sync.client',
                              reason='the test client needs websockets').connect

SUBPROTOCOLS = ['foxglove.websocket.v1', 'foxglove.sdk.v1']
"""The protocol the Foxglove app speaks, by its old and its new name (foxglove-sdk 0.30 takes
only the new one)."""
MESSAGE_DATA = 0x01


def free_port():
    """Return a TCP port free on the loopback interface now."""
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        return sock.getsockname()[1]


class Client:
    """A minimal Foxglove WebSocket client driven from the test's thread with the stack."""

    def __init__(self, stack, ws):
        self.stack = stack
        self.ws = ws
        self.channels = {}
        self.data = []
        self.info = None

    def pump(self, predicate, timeout_s):
        """Spin the stack and read frames until ``predicate()`` or ``timeout_s`` (wall)."""
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            self.stack.executor.spin_once(timeout_sec=0.005)
            try:
                while True:
                    self.handle(self.ws.recv(timeout=0))
            except TimeoutError:
                pass
        return predicate()

    def handle(self, frame):
        """Keep what the server sent: its info, the channels, the message data."""
        if isinstance(frame, bytes):
            assert frame[0] == MESSAGE_DATA
            sub_id, log_time = struct.unpack_from('<IQ', frame, 1)
            self.data.append((sub_id, log_time, frame[13:]))
            return
        msg = json.loads(frame)
        if msg['op'] == 'serverInfo':
            self.info = msg
        elif msg['op'] == 'advertise':
            for channel in msg['channels']:
                self.channels[channel['topic']] = channel
        elif msg['op'] == 'unadvertise':
            for channel_id in msg['channelIds']:
                self.channels = {t: c for t, c in self.channels.items() if c['id'] != channel_id}

    def send(self, **msg):
        """Send one JSON operation."""
        self.ws.send(json.dumps(msg))

    def publish(self, channel_id, payload):
        """Send one client message data frame."""
        self.ws.send(struct.pack('<BI', MESSAGE_DATA, channel_id) + payload)


@pytest.fixture
def live(ros_context):
    """Yield (stack, view, client): a lockstep right-arm stack with the live view, connected."""
    stack = Stack(context=ros_context, joints=[j for j in JOINT_NAMES if j.startswith('right')],
                  realtime=False, manager_params={})
    try:
        view = LiveView(port=free_port(), context=ros_context, graph_period_s=0.2)
        stack.add_node(view)
        with connect('ws://127.0.0.1:{}'.format(view.port), subprotocols=SUBPROTOCOLS,
                     open_timeout=5.0) as ws:
            yield stack, view, Client(stack, ws)
    finally:
        stack.shutdown()


def test_channels_joint_states_and_a_mode_switch_from_the_client(live):
    stack, view, client = live
    assert client.pump(lambda: topics.JOINT_STATES in client.channels
                       and topics.MODE_REQUEST in client.channels, 15.0), client.channels
    assert 'clientPublish' in client.info['capabilities']
    channel = client.channels[topics.JOINT_STATES]
    assert channel['encoding'] == 'cdr'
    assert channel['schemaEncoding'] == 'ros2msg'
    assert channel['schemaName'] == 'sensor_msgs/msg/JointState'
    assert channel['schema'] == msgdefs.full_definition('sensor_msgs/msg/JointState')
    for joint in stack.joints:
        assert topics.joint_topic(joint, 'pressure_a') in client.channels

    client.send(op='subscribe', subscriptions=[{'id': 7, 'channelId': channel['id']}])
    assert client.pump(lambda: sum(1 for d in client.data if d[0] == 7) >= 5, 20.0)
    for _, log_time, payload in client.data[:5]:
        assert log_time > 0
        msg = deserialize_message(payload, JointState)
        assert list(msg.name) == list(stack.joints)
        assert len(msg.position) == len(stack.joints)

    assert stack.mode_manager.mode == 'patient_in_charge'
    client.send(op='advertise', channels=[{
        'id': 3, 'topic': topics.MODE_REQUEST, 'encoding': 'cdr',
        'schemaName': 'std_msgs/msg/String'}])
    sent = []

    def switched():
        # Until the view's publisher has matched the mode manager a message may be lost: resend.
        if not sent or time.monotonic() - sent[-1] > 0.5:
            client.publish(3, serialize_message(String(data='robot_in_charge')))
            sent.append(time.monotonic())
        return stack.mode_manager.mode == 'robot_in_charge'
    assert client.pump(switched, 20.0)
    assert view.client_messages >= 1


def test_client_publish_on_a_non_command_topic_is_refused(live):
    stack, view, client = live
    assert client.pump(lambda: topics.JOINT_STATES in client.channels, 15.0)
    seen = []
    sink = Node('live_view_test_sink', context=stack.context)
    sink.create_subscription(JointState, topics.JOINT_STATES, seen.append, STATE_QOS)
    stack.add_node(sink)
    client.send(op='advertise', channels=[{
        'id': 4, 'topic': topics.JOINT_STATES, 'encoding': 'cdr',
        'schemaName': 'sensor_msgs/msg/JointState'}])
    fake = serialize_message(JointState(name=['right_j5'], position=[1.0], velocity=[0.0],
                                        effort=[0.0]))
    client.publish(4, fake)
    cause = 'client publish: not a command topic'
    assert client.pump(lambda: view.rejections.counts.get(cause, 0) >= 1, 10.0)
    assert client.pump(
        lambda: view.rejections.counts.get('client publish: channel not allowed', 0) >= 1, 10.0)
    assert client.pump(lambda: False, 0.5) is False
    assert view.client_messages == 0
    assert topics.JOINT_STATES not in view.command_publishers
    assert not any(list(msg.name) == ['right_j5'] for msg in seen)


def test_bringup_and_session_options():
    from exo_pneumatic.ros.bringup import build_parser
    from exo_pneumatic.session.cli import build_parser as session_parser
    options = build_parser().parse_args(['--foxglove', '--foxglove-port', '9001',
                                         '--foxglove-host', '0.0.0.0'])
    assert (options.foxglove, options.foxglove_port, options.foxglove_host) == (
        True, 9001, '0.0.0.0')
    options = build_parser().parse_args([])
    assert (options.foxglove, options.foxglove_port, options.foxglove_host) == (
        False, 8765, '127.0.0.1')
    assert session_parser().parse_args(['--live']).foxglove is True
    assert session_parser().parse_args([]).foxglove is False


def test_a_taken_port_is_a_clear_error(live, capsys):
    from argparse import Namespace
    from exo_pneumatic.ros.stack_options import start_live_view
    stack, view, _ = live
    options = Namespace(foxglove=True, foxglove_host='127.0.0.1', foxglove_port=view.port)
    with pytest.raises(ValueError, match=str(view.port)):
        start_live_view(stack, options)
    assert start_live_view(stack, Namespace(foxglove=False)) is None
