"""
The QoS profiles of the package's topics, chosen per kind of data.

* ``SENSOR_QOS`` (subscriptions to measurements): best effort, keep last 1.  A control loop
  acts on the newest sample only: a backlog of old samples would put the drive cycles behind
  the plant (commands applied late), and a lost sample is superseded by the next one.  A
  best-effort subscription matches both reliable and best-effort publishers, so the drives
  work with any hardware driver.
* ``STATE_QOS`` (what the plant, the drives and the tools publish every cycle): reliable, keep
  last 10, volatile, so in-process consumers and recorders see every message.
* ``COMMAND_QOS`` (valve commands, joint commands, patient torques): reliable, keep last 10.
* ``VALVE_TAKER_QOS`` (the plant's, and by the contract a hardware driver's, subscription to
  the valve commands): best effort, keep last 1, as for measurements.  A drive sends a changed
  command again in the next cycles (and at least every keep-alive period): a lost datagram is
  superseded a cycle later, where a reliable reader would deliver every later command only
  after the lost one's repair, up to a heartbeat period late.  The drives still publish
  reliably, so a reliable reader (a recorder, a test's observer) gets every command.
* ``LATCHED_QOS`` (the mode, stiffness targets, drive states): reliable, transient local,
  depth 1: a late joiner or a restarted node gets the current value at once.

The settings are the contract's (:mod:`exo_pneumatic.wire.contract`: ``SENSOR``, ``STATE``,
``COMMAND``, ``LATCHED``, ``VALVE_TAKER``); :func:`profile` builds the rclpy profile of any
contract QoS, :func:`publisher_qos` and :func:`subscriber_qos` those of a contract topic.
"""

from exo_pneumatic.wire import contract
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

RELIABILITY = {contract.Reliability.RELIABLE: ReliabilityPolicy.RELIABLE,
               contract.Reliability.BEST_EFFORT: ReliabilityPolicy.BEST_EFFORT}
"""The rclpy reliability of each contract reliability."""
DURABILITY = {contract.Durability.VOLATILE: DurabilityPolicy.VOLATILE,
              contract.Durability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL}
"""The rclpy durability of each contract durability."""


def profile(qos: contract.QoS) -> QoSProfile:
    """Return the rclpy profile of a contract QoS (keep last ``depth``)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                      reliability=RELIABILITY[qos.reliability],
                      durability=DURABILITY[qos.durability])


def contract_qos(qos: QoSProfile) -> contract.QoS | None:
    """Return the contract QoS of an rclpy profile (one on the graph), None if it has none."""
    reliability = {value: key for key, value in RELIABILITY.items()}.get(qos.reliability)
    durability = {value: key for key, value in DURABILITY.items()}.get(qos.durability)
    if reliability is None or durability is None:
        return None
    return contract.QoS(reliability, durability, qos.depth)


def publisher_qos(topic: contract.Topic) -> QoSProfile:
    """Return the profile the publishers of a contract topic offer."""
    return profile(topic.publisher_qos)


def subscriber_qos(topic: contract.Topic) -> QoSProfile:
    """Return the profile the subscribers of a contract topic ask for."""
    return profile(topic.subscriber_qos)


SENSOR_QOS = profile(contract.SENSOR)
STATE_QOS = profile(contract.STATE)
COMMAND_QOS = STATE_QOS
LATCHED_QOS = profile(contract.LATCHED)
VALVE_TAKER_QOS = SENSOR_QOS
