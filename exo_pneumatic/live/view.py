"""
The live view: a Foxglove WebSocket server for the running stack, no ROS install needed.

:class:`LiveView` is a node composed into the stack's executor (``bringup --foxglove``,
``session --live``).  It serves every topic of the graph as a channel with message encoding
``cdr`` and schema encoding ``ros2msg`` (the full definition text rosbag2 writes,
:func:`exo_pneumatic.wire.msgdefs.full_definition`), and forwards the bytes as they came off the
wire (raw subscriptions, never re-encoded).  Topics that appear later are advertised at the next
poll of the graph (``graph_period_s``).

It never slows the control loop:

* a topic is subscribed only while a client is subscribed to its channel;
* every subscription is keep-last depth 1: best effort (:data:`~exo_pneumatic.runtime.qos.
  SENSOR_QOS`) for what is published every cycle, reliable transient local for the latched
  topics (their current value at once);
* the subscriptions are not the executor's: they sit on a companion node that no executor
  spins, and one steady-clock timer takes the newest message of each at ``rate_hz`` (20 Hz,
  in :data:`SLICES` slices:
  a 200 Hz topic is shown at 20 Hz, every message that is forwarded is whole and as it came);
  so the view costs a bounded number of takes per second, however fast the stack publishes;
* the server's threads only queue (bounded): what a client asks for is applied by that timer;
  a slow client loses messages in the server's bounded per-client backlog
  (``message_backlog_size``), the drives lose nothing.

Client publishing (the app's Publish panel) is allowed on the command topics only
(:data:`COMMAND_TOPICS`), in ``cdr`` with the topic's type; each message is checked with
``rclpy.serialization`` before it is published.  Anything else is refused and logged
(:class:`~exo_pneumatic.runtime.rejections.RejectionLog`).
"""

import collections
from collections.abc import Callable
import importlib
import time
from typing import Any
from typing import TypeAlias

from exo_pneumatic.runtime.qos import COMMAND_QOS
from exo_pneumatic.runtime.qos import SENSOR_QOS
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import msgdefs
from exo_pneumatic.wire import topics
import foxglove
from foxglove.websocket import Capability
from foxglove.websocket import ChannelView
from foxglove.websocket import Client
from foxglove.websocket import ClientChannel
from foxglove.websocket import WebSocketServer
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 20.0
"""How often a subscribed topic's newest message is forwarded, Hz (a plot's rate; a bag keeps
every sample).  At 30 Hz the view cost 15 % of a core on the 200 Hz stack, at 20 Hz 11 %."""
SLICES = 6
"""The topics are forwarded in this many slices, one per tick: no tick holds the executor long
(136 topics: about 23 takes a tick, at ``rate_hz`` x 6 ticks a second)."""

COMMAND_TOPICS = {
    topics.MODE_REQUEST: 'std_msgs/msg/String',
    topics.JOINT_COMMAND: 'sensor_msgs/msg/JointState',
    topics.JOINT_TRAJECTORY: 'trajectory_msgs/msg/JointTrajectory',
}
"""The topics a client may publish on, with their types: the stack's command inputs."""

MAX_CLIENT_MESSAGE_BYTES = 64 * 1024
"""A client message longer than this is refused unread, bytes."""

REQUEST_DEPTH = 1024
"""Bound of the queue of the clients' requests (subscribe, advertise, ...) to the executor."""
MESSAGE_DEPTH = 64
"""Bound of the queue of the clients' messages to the executor (the oldest is dropped)."""

LATCHED_VIEW_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)

Request: TypeAlias = tuple[Any, ...]
"""What a client asked for, queued: ``('subscribe', client id, topic)``, ``('unsubscribe',
client id, topic)``, ``('advertise', client id, channel id, topic, encoding, schema name)`` or
``('unadvertise', client id, channel id)``."""


def schema_of(type_name: str) -> foxglove.Schema:
    """
    Return the ``foxglove.Schema`` of a message type: ``ros2msg``, the full definition text.

    :param type_name: ``pkg/msg/Type``.
    :raises exo_pneumatic.wire.msgdefs.DefinitionNotFoundError: when it is not installed.
    """
    return foxglove.Schema(name=msgdefs.full_type_name(type_name), encoding='ros2msg',
                           data=msgdefs.full_definition(type_name).encode('utf-8'))


def message_class(type_name: str) -> Any:
    """Return the rclpy message class of ``pkg/msg/Type``."""
    package, name = msgdefs.split_type_name(type_name)
    return getattr(importlib.import_module('{}.msg'.format(package)), name)


def _never_called(data: bytes) -> None:
    """Stand in for a callback: the taps' subscriptions are taken by the timer, never spun."""


class _Listener(foxglove.websocket.ServerListener):
    """The server's callbacks (its threads): queue what the executor is to do, nothing more."""

    def __init__(self, view: 'LiveView') -> None:
        self.view = view

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        """Queue a subscription to ``channel``."""
        self.view.requests.append(('subscribe', client.id, channel.topic))

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        """Queue the end of a subscription to ``channel``."""
        self.view.requests.append(('unsubscribe', client.id, channel.topic))

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        """Queue a client channel to be checked."""
        self.view.requests.append(('advertise', client.id, channel.id, channel.topic,
                                   channel.encoding, channel.schema_name))

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        """Queue the end of a client channel."""
        self.view.requests.append(('unadvertise', client.id, client_channel_id))

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        """Queue a client message (bounded: the oldest is dropped)."""
        self.view.messages.append((client.id, client_channel_id, bytes(data)))


class LiveView(Node):
    """
    The Foxglove WebSocket server as a node: channels of the graph, raw CDR, command publishing.

    :param host: address to listen on (default loopback only).
    :param port: TCP port; 0 takes a free one (:attr:`port` tells which).
    :raises RuntimeError: when the server cannot listen there (the port is taken).
    :param graph_period_s: how often the graph is polled for new topics, s.
    :param rate_hz: how often the newest message of every subscribed topic is forwarded, and
        the clients' requests and messages are applied, Hz.
    :param message_backlog_size: messages buffered per client before the oldest is dropped.
    :param node_name: node name.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``).
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 graph_period_s: float = 1.0, rate_hz: float = DEFAULT_RATE_HZ,
                 message_backlog_size: int = 1024, node_name: str = 'live_view',
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        # The subscriptions' node: in no executor, its messages are taken by the timer.
        self.taps: Node | None  # None once destroyed
        self.taps = Node(node_name + '_taps', namespace=self.get_namespace(),
                         context=self.context, enable_rosout=False,
                         start_parameter_services=False, parameter_overrides=[
                             Parameter('start_type_description_service', value=False)])
        self.rejections = RejectionLog(self.get_logger().warning)
        self.requests: collections.deque[Request] = collections.deque(maxlen=REQUEST_DEPTH)
        self.messages: collections.deque[tuple[int, int, bytes]] = collections.deque(
            maxlen=MESSAGE_DEPTH)
        self.channels: dict[str, tuple[foxglove.Channel, str]] = {}
        """Advertised topics: ``{topic: (foxglove.Channel, type name)}``."""
        self.subscribers: dict[str, tuple[Subscription, set[int]]] = {}
        """Subscribed topics: ``{topic: (rclpy subscription, set of client ids)}``."""
        self.forwarded = 0
        self.client_messages = 0
        self._client_channels: dict[tuple[int, int], str] = {}
        # (subscription, its channel's log): what the timer takes and forwards
        self._taps: list[tuple[Subscription, Callable[..., None]]] = []
        self.command_publishers: dict[str, Publisher] = {}
        """Publishers of the command topics, created on a client's first valid message."""
        self._unknown_types: set[str] = set()
        self._fox_context = foxglove.Context()
        try:
            self.server: WebSocketServer | None = foxglove.start_server(
                name='exo_pneumatic', host=host, port=port, context=self._fox_context,
                capabilities=[Capability.ClientPublish], supported_encodings=['cdr'],
                server_listener=_Listener(self), message_backlog_size=message_backlog_size)
        except RuntimeError:  # FoxgloveError: the port is taken, the address is not ours
            self.taps.destroy_node()
            self.taps = None
            raise
        self.port = self.server.port
        self.host = host
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.poll_graph()
        self.graph_timer = self.create_timer(graph_period_s, self.poll_graph, clock=steady)
        self._slice = 0
        self.timer = self.create_timer(1.0 / (rate_hz * SLICES), self.tick, clock=steady)
        self.get_logger().info('live view: ws://{}:{} (Foxglove, {} topics)'.format(
            host, self.port, len(self.channels)))

    def poll_graph(self) -> None:
        """Advertise every topic of the graph not advertised yet (one type, installed)."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self.channels:
                continue
            if len(types) != 1:
                self.rejections.reject('live view: topic with several types', topic)
                continue
            try:
                schema = schema_of(types[0])
            except (msgdefs.DefinitionNotFoundError, ValueError) as error:
                if topic not in self._unknown_types:
                    self._unknown_types.add(topic)
                    self.get_logger().info('live view: not serving {}: {}'.format(topic, error))
                continue
            channel = foxglove.Channel(topic, schema=schema, message_encoding='cdr',
                                       context=self._fox_context)
            self.channels[topic] = (channel, msgdefs.full_type_name(types[0]))

    def _qos_for(self, topic: str) -> QoSProfile:
        """Return the view's QoS: latched for a transient-local publisher, else sensor QoS."""
        for info in self.get_publishers_info_by_topic(topic):
            if info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                return LATCHED_VIEW_QOS
        return SENSOR_QOS

    def _subscribe(self, client_id: int, topic: str) -> None:
        if topic in self.subscribers:
            self.subscribers[topic][1].add(client_id)
            return
        if topic not in self.channels:
            return
        assert self.taps is not None  # requests are applied only while the node lives
        channel, type_name = self.channels[topic]
        subscription = self.taps.create_subscription(
            message_class(type_name), topic, _never_called, self._qos_for(topic), raw=True)
        self.subscribers[topic] = (subscription, {client_id})
        self._taps.append((subscription, channel.log))

    def _unsubscribe(self, client_id: int, topic: str) -> None:
        entry = self.subscribers.get(topic)
        if entry is None:
            return
        entry[1].discard(client_id)
        if not entry[1]:
            assert self.taps is not None  # requests are applied only while the node lives
            self._taps = [tap for tap in self._taps if tap[0] is not entry[0]]
            self.taps.destroy_subscription(entry[0])
            del self.subscribers[topic]

    def _advertise(self, client_id: int, channel_id: int, topic: str, encoding: str,
                   schema_name: str) -> None:
        wanted = COMMAND_TOPICS.get(topic)
        if wanted is None:
            self.rejections.reject('client publish: not a command topic', topic)
            return
        if encoding != 'cdr':
            self.rejections.reject('client publish: encoding not cdr',
                                   '{} {}'.format(topic, encoding))
            return
        if schema_name and msgdefs.full_type_name(schema_name) != wanted:
            self.rejections.reject('client publish: wrong type',
                                   '{} {} (takes {})'.format(topic, schema_name, wanted))
            return
        self._client_channels[(client_id, channel_id)] = topic

    def _publish(self, client_id: int, channel_id: int, data: bytes) -> None:
        topic = self._client_channels.get((client_id, channel_id))
        if topic is None:
            self.rejections.reject('client publish: channel not allowed',
                                   'client {} channel {}'.format(client_id, channel_id))
            return
        if len(data) > MAX_CLIENT_MESSAGE_BYTES:
            self.rejections.reject('client publish: oversized', '{} {} bytes'.format(
                topic, len(data)))
            return
        msg_type = message_class(COMMAND_TOPICS[topic])
        try:
            deserialize_message(data, msg_type)
        except Exception as error:  # the middleware raises several types, none documented
            self.rejections.reject('client publish: malformed', '{}: {}'.format(topic, error))
            return
        publisher = self.command_publishers.get(topic)
        if publisher is None:
            publisher = self.create_publisher(msg_type, topic, COMMAND_QOS)
            self.command_publishers[topic] = publisher
        publisher.publish(data)
        self.client_messages += 1
        self.get_logger().info('live view: client {} published on {}'.format(client_id, topic))

    def tick(self) -> None:
        """Apply what the clients asked for, then forward the newest message of a slice."""
        self.drain()
        self._slice = (self._slice + 1) % SLICES
        for subscription, log in self._taps[self._slice::SLICES]:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, True)
            if taken is not None:
                log(taken[0], log_time=taken[1].get('received_timestamp') or time.time_ns())
                self.forwarded += 1

    def drain(self) -> None:
        """Apply what the clients asked for since the last call (executor thread)."""
        for _ in range(len(self.requests)):
            kind, *args = self.requests.popleft()
            if kind == 'subscribe':
                self._subscribe(*args)
            elif kind == 'unsubscribe':
                self._unsubscribe(*args)
            elif kind == 'advertise':
                self._advertise(*args)
            else:
                self._client_channels.pop(tuple(args), None)
        for _ in range(len(self.messages)):
            self._publish(*self.messages.popleft())

    def destroy_node(self) -> None:
        """Stop the server, close the channels, then destroy the node."""
        server = getattr(self, 'server', None)
        if server is not None:
            server.stop()
            self.server = None
            for channel, _ in self.channels.values():
                channel.close()
        taps = getattr(self, 'taps', None)
        if taps is not None:
            self._taps = []
            taps.destroy_node()
            self.taps = None
        super().destroy_node()
