"""
Endpoints built from the contract: a topic's name, message class and QoS from its entry.

A node creates a publisher or a subscription of a topic of :mod:`exo_pneumatic.wire.contract`
with :func:`publisher` or :func:`subscription`: the name is the entry's for the joint or the
mode, the message class the entry's type (imported here, through its package), the QoS the
entry's for that side (:mod:`exo_pneumatic.runtime.qos`).  Whatever else the node passes
(``raw=True``, event callbacks) goes on to rclpy.
"""

from collections.abc import Callable
import importlib
from typing import Any

from exo_pneumatic.runtime import qos
from exo_pneumatic.wire import contract
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription


def message_type(topic: contract.Topic) -> Any:
    """
    Return the rclpy message class of a contract topic (``sensor_msgs/msg/JointState``).

    :raises ImportError: when the message package is not installed.
    """
    package, kind, name = topic.msg_type.split('/')
    return getattr(importlib.import_module('{}.{}'.format(package, kind)), name)


def publisher(node: Node, topic: contract.Topic, joint: str | None = None,
              mode: str | None = None, **kwargs: Any) -> Publisher:
    """
    Create ``node``'s publisher of a contract topic, with the publisher side's QoS.

    :param joint: the joint of a per-joint topic.
    :param mode: the mode of a per-mode topic.
    :param kwargs: passed to :meth:`rclpy.node.Node.create_publisher` (``event_callbacks``).
    """
    return node.create_publisher(message_type(topic), topic.name(joint, mode),
                                 qos.publisher_qos(topic), **kwargs)


def subscription(node: Node, topic: contract.Topic, callback: Callable[[Any], None],
                 joint: str | None = None, mode: str | None = None,
                 **kwargs: Any) -> Subscription:
    """
    Create ``node``'s subscription of a contract topic, with the subscriber side's QoS.

    :param callback: the message callback (bytes with ``raw=True``).
    :param joint: the joint of a per-joint topic.
    :param mode: the mode of a per-mode topic.
    :param kwargs: passed to :meth:`rclpy.node.Node.create_subscription` (``raw``,
        ``event_callbacks``).
    """
    return node.create_subscription(message_type(topic), topic.name(joint, mode), callback,
                                    qos.subscriber_qos(topic), **kwargs)
