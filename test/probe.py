"""
A test probe: a node that records what the stack publishes and publishes test inputs.

Subscribes (reliable, deep queues, so nothing is dropped in-process) to the topics a test
asks for and keeps every message with the plant's simulated time of the last
``/joint_states`` it saw.
"""

import collections
import threading
import time

from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.wire import topics
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String

DEEP = QoSProfile(depth=1000)


class Probe(Node):
    """
    Record topics and publish inputs.

    :param context: the rclpy context.
    :param subscriptions: dict topic -> message type to record.
    """

    def __init__(self, context, subscriptions=None, name='probe'):
        super().__init__(name, context=context)
        self.messages = collections.defaultdict(list)
        self.sim_time_s = 0.0
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_js, DEEP)
        for topic, msg_type in (subscriptions or {}).items():
            qos = LATCHED_QOS if topic == topics.MODE or 'drive_state' in topic \
                or topic.startswith(topics.stiffness_targets('')) else DEEP
            self.create_subscription(
                msg_type, topic, lambda msg, topic=topic: self._record(topic, msg), qos)
        self._test_publishers = {}
        self._discovery = threading.Event()

    def _on_js(self, msg):
        self.sim_time_s = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self._record(topics.JOINT_STATES, msg)

    def _record(self, topic, msg):
        self.messages[topic].append((self.sim_time_s, msg))

    def last(self, topic):
        """Return the last message on ``topic`` (None if none yet)."""
        items = self.messages.get(topic)
        return items[-1][1] if items else None

    def since(self, topic, time_s):
        """Return the messages on ``topic`` recorded at or after simulated ``time_s``."""
        return [msg for t, msg in self.messages.get(topic, []) if t >= time_s]

    def publisher(self, msg_type, topic, qos=None, discovery_timeout_s=2.0):
        """
        Return (creating once) a publisher of ``msg_type`` on ``topic``.

        A new publisher waits (bounded) until DDS has matched at least one subscription, so
        a first volatile message is not published into the void; discovery runs in the
        middleware's threads, no spinning is needed.
        """
        if topic not in self._test_publishers:
            pub = self.create_publisher(msg_type, topic, qos or DEEP)
            deadline = time.monotonic() + discovery_timeout_s
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                self._discovery.wait(0.002)
            self._test_publishers[topic] = pub
        return self._test_publishers[topic]

    def drop_publisher(self, topic):
        """Destroy the test publisher of ``topic`` (it leaves the graph)."""
        self.destroy_publisher(self._test_publishers.pop(topic))

    def publish_mode(self, mode):
        """Publish ``mode`` on ``/exo/mode`` as the mode manager would (latched)."""
        self.publisher(String, topics.MODE, LATCHED_QOS).publish(String(data=mode))

    def publish_human_torque(self, torques):
        """Publish ``{joint: torque_nm}`` on ``/exo/human_torque``."""
        self.publisher(JointState, topics.HUMAN_TORQUE).publish(
            JointState(name=list(torques), effort=[float(v) for v in torques.values()]))

    def joint_position(self, joint):
        """Return the last position of ``joint`` in ``/joint_states``."""
        msg = self.last(topics.JOINT_STATES)
        return msg.position[list(msg.name).index(joint)]
