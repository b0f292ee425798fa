"""
A flooding publisher: garbage ``/joint_states`` as fast as one Python process can publish.

Run as a child process of a test (``python test/flood.py --kind garbage``): it creates its
publisher, waits (bounded) until a subscription has matched, prints ``ready``, waits for a
line on stdin, floods for ``--duration-s`` of wall time, prints ``done <count>`` and exits when
stdin closes (so that its participant does not leave the graph in the middle of a
measurement).

Kinds:

* ``garbage``: short messages that are not a JointState (a plain CDR header and random bytes,
  some claiming sequences of millions of elements);
* ``names``: well-formed JointStates of ``--names`` joint names (default 10 000), which a
  decoder without a size bound parses string by string;
* ``mixed``: the two in turn, nine garbage messages to one ``names``.
"""

import argparse
import random
import struct
import sys
import time

from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import topics
import rclpy
from rclpy.context import Context
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState

KINDS = ('garbage', 'names', 'mixed')


def garbage_messages(count, seed=0):
    """Return ``count`` distinct short byte strings that no decoder reads as a JointState."""
    rng = random.Random(seed)
    out = []
    for i in range(count):
        body = bytes(rng.getrandbits(8) for _ in range(rng.randrange(8, 120)))
        if i % 2:
            # A stamp, an empty frame id, then a names count no message of ours has.
            body = struct.pack('<iII', 0, 0, 1) + b'\x00\x00\x00\x00' + struct.pack(
                '<I', rng.randrange(65, 1 << 31)) + body
        out.append(cdr.CDR_LE + body)
    return out


def names_message(names):
    """Return a well-formed JointState of ``names`` joints (positions, velocities, efforts)."""
    joint_names = ['flood_joint_{}'.format(i) for i in range(names)]
    encoder = cdr.JointStateEncoder(joint_names)
    zeros = [0.0] * names
    return encoder.pack(0, 0, zeros, zeros, zeros)


def messages(kind, names=10000):
    """Return the cycle of messages a flood of ``kind`` publishes in turn."""
    if kind == 'garbage':
        return garbage_messages(64)
    big = names_message(names)
    if kind == 'names':
        return [big]
    return garbage_messages(9) + [big]


def main(argv=None):
    """Flood ``/joint_states``; see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--kind', choices=KINDS, default='garbage')
    parser.add_argument('--duration-s', type=float, default=3.0)
    parser.add_argument('--names', type=int, default=10000)
    parser.add_argument('--discovery-timeout-s', type=float, default=20.0)
    options = parser.parse_args(argv)
    context = Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node('flood', context=context)
    try:
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        pub = node.create_publisher(JointState, topics.JOINT_STATES, qos)
        deadline = time.monotonic() + options.discovery_timeout_s
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        print('ready' if pub.get_subscription_count() else 'unmatched', flush=True)
        sys.stdin.readline()
        cycle = messages(options.kind, options.names)
        n = len(cycle)
        publish = pub.publish
        count = 0
        end = time.monotonic() + options.duration_s
        while time.monotonic() < end:
            for i in range(256):
                publish(cycle[(count + i) % n])
            count += 256
        print('done {}'.format(count), flush=True)
        sys.stdin.read()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
