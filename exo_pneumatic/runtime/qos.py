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
"""

from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = STATE_QOS
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
VALVE_TAKER_QOS = SENSOR_QOS
