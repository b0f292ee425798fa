"""
Part b: the bare rclpy floor: a JointState source and twelve relays on one EventsExecutor.

Run as a child of ``bench/run.py``::

    python bench/floor_bench.py --case realtime --rate 200 --duration 5
    python bench/floor_bench.py --case pingpong --duration 5

The source publishes a ``/joint_states``-sized JointState (12 names, positions, velocities,
efforts) on ``/bench/joint_states`` at ``rate`` from a wall timer (``realtime``), or, in
``pingpong``, as soon as all twelve relays have answered the previous one.  Each relay node
subscribes to it with the drives' QoS (best effort) and republishes the message it received on
its own ``/bench/relay_<i>`` topic (the drives' reliable state QoS).  Latency and CPU are
measured exactly as for the stack (:mod:`stack_bench`): ``perf_counter`` stamps around the
publications, ``process_time`` over the window.

``--raw``: the same with serialised messages, as the stack sends its per-cycle topics: the
source packs its JointState with :class:`exo_pneumatic.wire.cdr.JointStateEncoder`, the relays take
bytes (``raw=True``) and republish them unchanged: the lowest cost rclpy offers.
"""

import argparse
from collections.abc import Sequence
import functools
import os
import sys
import time
from typing import Any
from typing import Protocol
from typing import TYPE_CHECKING

import common

if TYPE_CHECKING:  # rclpy is imported in the child only
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.node import Node

SOURCE_TOPIC = '/bench/joint_states'
RELAYS = 12
STALL_S = 0.02
"""Ping-pong: publish the next message anyway after this long without all answers, s."""


class FloorSource(Protocol):
    """What the measurement reads of the floor's source node."""

    cycles: int
    stalls: int


def _key(stamp: Any) -> int:
    return stamp.sec * 1000000000 + stamp.nanosec


def _key_of(msg: Any) -> int:
    """Return the stamp key of a JointState, or of its serialised bytes."""
    if isinstance(msg, bytes):
        from exo_pneumatic.wire import cdr
        sec, nanosec = cdr.Reader(msg).stamp()
        return sec * 1000000000 + nanosec
    return _key(msg.header.stamp)


def build_floor(context: 'Context', rate_hz: float, pingpong: bool, raw: bool = False
                ) -> 'tuple[list[Node], Executor, common.CycleTracker, FloorSource]':
    """
    Return ``(nodes, executor, tracker, source)`` of the floor.

    :param context: initialised rclpy context.
    :param rate_hz: source rate (realtime), Hz.
    :param pingpong: publish on the relays' answers instead of a timer.
    :param raw: serialised messages instead of rclpy message objects.
    """
    from exo_pneumatic.runtime import spinning
    from exo_pneumatic.runtime.qos import SENSOR_QOS
    from exo_pneumatic.runtime.qos import STATE_QOS
    from exo_pneumatic.wire import cdr
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    names = ['relay_{}'.format(i) for i in range(RELAYS)]
    tracker = common.CycleTracker(names)

    class Source(Node):
        """The JointState source (timer or ping-pong)."""

        def __init__(self) -> None:
            super().__init__('floor_source', context=context)
            self.msg = JointState(name=['joint_{}'.format(i) for i in range(12)])
            self.encoder = cdr.JointStateEncoder(self.msg.name)
            self.pub = common.PublishProxy(
                self.create_publisher(JointState, SOURCE_TOPIC, STATE_QOS),
                before=lambda msg: tracker.source(_key_of(msg)))
            self.count = 0
            self.stalls = 0
            self.cycles = 0
            self.answered: set[str] = set()
            self.last_publish = time.monotonic()
            if pingpong:
                for name in names:
                    self.create_subscription(
                        JointState, '/bench/' + name,
                        functools.partial(self.on_answer, name), STATE_QOS, raw=raw)
                self.create_timer(STALL_S / 2.0, self.on_stall)
            else:
                self.create_timer(1.0 / rate_hz, self.publish_next)

        def publish_next(self) -> None:
            self.count += 1
            msg = self.msg
            msg.header.stamp.sec = self.count // 1000000000
            msg.header.stamp.nanosec = self.count % 1000000000
            value = float(self.count)
            values = [value] * 12
            if raw:
                msg = self.encoder.pack(msg.header.stamp.sec, msg.header.stamp.nanosec, values,
                                        values, values)
            else:
                msg.position = values
                msg.velocity = values
                msg.effort = values
            self.answered = set()
            self.last_publish = time.monotonic()
            self.pub.publish(msg)
            self.cycles += 1

        def on_answer(self, name: str, msg: Any) -> None:
            if _key_of(msg) == self.count:
                self.answered.add(name)
                if len(self.answered) == RELAYS:
                    self.publish_next()

        def on_stall(self) -> None:
            if time.monotonic() - self.last_publish > STALL_S:
                self.stalls += 1
                self.publish_next()

    class Relay(Node):
        """A bare relay: republish what arrives on its own topic."""

        def __init__(self, name: str) -> None:
            super().__init__(name, context=context)
            real = self.create_publisher(JointState, '/bench/' + name, STATE_QOS)
            self.pub = common.PublishProxy(
                real, after=lambda msg: tracker.sink(_key_of(msg), name))
            self.create_subscription(JointState, SOURCE_TOPIC, self.pub.publish, SENSOR_QOS,
                                     raw=raw)

    source = Source()
    nodes: list[Node] = [source]
    nodes += [Relay(name) for name in names]
    executor = spinning.make_executor(nodes, context=context)
    return nodes, executor, tracker, source


def run_case(args: argparse.Namespace) -> common.Result:
    """Run one measurement and return its result dict."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    nodes: list[Node] = []
    executor: Executor | None = None
    try:
        pingpong = args.case == 'pingpong'
        nodes, executor, tracker, source = build_floor(context, args.rate, pingpong, args.raw)
        # Discovery: spin until the relays answer (ping-pong starts on the stall timer).
        common.spin_for(executor, context, args.warmup)
        cpu = common.CpuWindow()
        cycles0 = source.cycles
        stalls0 = source.stalls
        tracker.start()
        cpu.start()
        common.spin_for(executor, context, args.duration)
        cpu.stop()
        tracker.stop()
        cycles = source.cycles - cycles0
        out = tracker.results(None if pingpong else args.rate)
        out.update({'case': args.case, 'rate_hz': args.rate, 'raw': args.raw,
                    'cpu_percent': cpu.percent,
                    'cpu_ms_per_cycle': 1e3 * cpu.cpu_s / max(cycles, 1),
                    'loadavg_1min': os.getloadavg()[0]})
        if pingpong:
            out['max_cycle_rate_hz'] = cycles / cpu.wall_s
            out['stalls'] = source.stalls - stalls0
        return out
    finally:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the arguments, run one case, print its JSON result line."""
    parser = common.child_parser(__doc__)
    parser.add_argument('--case', choices=('realtime', 'pingpong'), required=True)
    parser.add_argument('--rate', type=float, default=200.0, help='source rate, Hz')
    parser.add_argument('--duration', type=float, default=5.0, help='window, wall s')
    parser.add_argument('--warmup', type=float, default=1.0, help='discovery, wall s')
    parser.add_argument('--raw', action='store_true',
                        help='serialised messages (raw=True subscriptions, bytes published)')
    return common.child_main(parser, argv, run_case)


if __name__ == '__main__':
    sys.exit(main())
