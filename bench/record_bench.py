"""
Part e: recording: writer throughput, and the recorder node on the running stack.

Run as a child of ``bench/run.py``::

    python bench/record_bench.py --case throughput --messages 100000
    python bench/record_bench.py --case stack --duration 5

``throughput``: one ``/joint_states``-sized JointState (12 joints) is serialised once with
``rclpy.serialization.serialize_message`` and its bytes written ``messages`` times (5 ms apart
in log time) through the package's ``BagWriter`` (zstd and none) and through
``rosbags.rosbag2.Writer`` (version 9, storage mcap; ``CompressionMode.STORAGE`` = zstd chunks,
or none), in the same process, interleaved, best of three each; the time includes ``close()`` (the
summary).  MB/s counts the
CDR payload bytes (10^6 bytes).

``stack``: the real-time 200 Hz stack (part a) runs a window without recorder, then the
``Recorder`` node (default topics: ``/joint_states``, ``/exo/*``, ``/diagnostics``) is added to
the same executor and a second window runs.  The recorder's CPU is the difference of the
process CPU per stack cycle between the two windows (times the rate: percent of one core at
that rate; the plain difference of percentages understates it once the core is saturated and
the stack slows down).  Drops: every ``Publisher.publish`` of the process is counted by
topic while counting is on; the plant's timer and the drives' watchdogs are paused before and
after the window and the executor drained, so the recorder's count over the same span must
equal the published count on every recorded topic.
"""

import argparse
import collections
from collections.abc import Callable
from collections.abc import Sequence
import os
import shutil
import sys
import tempfile
import time
from typing import Any
from typing import TYPE_CHECKING

import common

if TYPE_CHECKING:  # rclpy and the stack are imported in the child only
    from exo_pneumatic.ros.bringup import Stack


def sample_cdr() -> bytes:
    """Return the CDR bytes of a 12-joint JointState."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    msg = JointState(name=['left_j{}'.format(i) for i in range(1, 7)]
                     + ['right_j{}'.format(i) for i in range(1, 7)],
                     position=[0.1 * i for i in range(12)],
                     velocity=[0.01 * i for i in range(12)],
                     effort=[1.5 * i for i in range(12)])
    msg.header.stamp.sec = 12
    msg.header.stamp.nanosec = 345000000
    data: bytes = serialize_message(msg)
    return data


def _ours(path: str, data: bytes, n: int, compression: str) -> None:
    from exo_pneumatic.bag.writer import BagWriter
    writer = BagWriter(path, compression=compression, chunk_max_age_s=0.0)
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    write = writer.write
    t = 1_700_000_000_000_000_000
    for i in range(n):
        write('/joint_states', data, t + i * 5_000_000)
    writer.close()


def _rosbags(path: str, data: bytes, n: int, compression: str) -> None:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression == 'zstd':
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    conn = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                 typestore=get_typestore(Stores.ROS2_JAZZY))
    write = writer.write
    t = 1_700_000_000_000_000_000
    for i in range(n):
        write(conn, t + i * 5_000_000, data)
    writer.close()


def throughput(n: int, repeats: int = 3) -> common.Result:
    """Return messages/s and MB/s of both writers, zstd and none, as a flat dict."""
    data = sample_cdr()
    out: common.Result = {'message_bytes': len(data), 'messages': n}
    root = tempfile.mkdtemp(prefix='exo_bench_rec_')
    best: dict[str, float] = {}
    writers: tuple[tuple[str, Callable[[str, bytes, int, str], None]], ...] = (
        ('exo', _ours), ('rosbags', _rosbags))
    try:
        # Interleaved, best of ``repeats``: each writer sees the same load on the machine.
        for rep in range(repeats):
            for name, func in writers:
                for compression in ('zstd', 'none'):
                    key = '{}_{}'.format(name, compression)
                    path = os.path.join(root, '{}_{}'.format(key, rep))
                    t0 = time.perf_counter()
                    func(path, data, n, compression)
                    wall = time.perf_counter() - t0
                    size = sum(os.path.getsize(os.path.join(path, f))
                               for f in os.listdir(path))
                    shutil.rmtree(path, ignore_errors=True)
                    best[key] = min(best.get(key, wall), wall)
                    out[key + '_file_mb'] = size / 1e6
        for key, wall in best.items():
            out[key + '_msgs_per_s'] = n / wall
            out[key + '_mb_per_s'] = n * len(data) / wall / 1e6
        for compression in ('zstd', 'none'):
            out['exo_over_rosbags_' + compression] = (
                out['exo_{}_msgs_per_s'.format(compression)]
                / out['rosbags_{}_msgs_per_s'.format(compression)])
    finally:
        shutil.rmtree(root, ignore_errors=True)
    out['loadavg_1min'] = os.getloadavg()[0]
    return out


def _count_publishes(counts: collections.Counter[str], state: dict[str, bool]) -> None:
    from rclpy.publisher import Publisher
    real = Publisher.publish

    def publish(self: Publisher, msg: Any) -> None:
        if state['on']:
            counts[self.topic_name] += 1
        return real(self, msg)
    setattr(Publisher, 'publish', publish)


def _pause_and_drain(stack: 'Stack', drain_s: float) -> None:
    # Nothing publishes while paused: the plant's timer and the drives' watchdogs (a stale
    # drive re-publishes its closed valves on every watchdog tick) are cancelled.
    assert stack.plant is not None and stack.fanout is not None  # the whole stack runs
    assert stack.fanout.watchdog_timer is not None  # made with the first drive
    stack.plant.cycle_timer.cancel()
    stack.fanout.watchdog_timer.cancel()
    common.spin_for(stack.executor, stack.context, drain_s, timeout_sec=0.02)


def _resume(stack: 'Stack') -> None:
    assert stack.plant is not None and stack.fanout is not None  # the whole stack runs
    assert stack.fanout.watchdog_timer is not None  # made with the first drive
    stack.fanout.watchdog_timer.reset()
    stack.plant.cycle_timer.reset()


def stack_recording(args: argparse.Namespace) -> common.Result:
    """Run the stack with and without the recorder; return CPU, counts, drops."""
    import rclpy
    from rclpy.context import Context
    import stack_bench
    from exo_pneumatic.bag.record_node import Recorder
    counts: collections.Counter[str] = collections.Counter()
    state = {'on': False}
    _count_publishes(counts, state)
    context = Context()
    rclpy.init(context=context)
    stack: Stack | None = None
    bag_root = tempfile.mkdtemp(prefix='exo_bench_bag_')
    try:
        stack, _ = stack_bench.build_stack(context, args.rate, True, args.brake)
        stack_bench.warm_up(stack, args.brake)
        plant = stack.plant
        assert plant is not None  # the stack runs its simulated plant
        cycles0 = plant.cycles
        base = common.CpuWindow()
        base.start()
        common.spin_for(stack.executor, stack.context, args.duration)
        base.stop()
        base_cycles = plant.cycles - cycles0
        recorder = Recorder(context=context, output=os.path.join(bag_root, 'bag'),
                            compression=args.compression)
        stack.add_node(recorder)
        # The recorder discovers and subscribes.
        common.spin_for(stack.executor, stack.context, 1.5)
        _pause_and_drain(stack, 0.5)
        before = dict(recorder.message_counts)
        state['on'] = True
        _resume(stack)
        cycles0 = plant.cycles
        window = common.CpuWindow()
        window.start()
        common.spin_for(stack.executor, stack.context, args.duration)
        window.stop()
        cycles = plant.cycles - cycles0
        _pause_and_drain(stack, 1.0)
        state['on'] = False
        after = dict(recorder.message_counts)
        recorded = {t: after.get(t, 0) - before.get(t, 0) for t in recorder.recorded_topics}
        published = {t: counts.get(t, 0) for t in recorder.recorded_topics}
        drops = {t: published[t] - recorded[t] for t in recorded if published[t] != recorded[t]}
        recorder.close()
        per_cycle = 1e3 * (window.cpu_s / max(cycles, 1) - base.cpu_s / max(base_cycles, 1))
        out = {
            'rate_hz': args.rate, 'compression': args.compression,
            'cpu_percent_without': base.percent, 'cpu_percent_with': window.percent,
            'recorder_cpu_percent': window.percent - base.percent,
            'cpu_ms_per_cycle_without': 1e3 * base.cpu_s / max(base_cycles, 1),
            'cpu_ms_per_cycle_with': 1e3 * window.cpu_s / max(cycles, 1),
            'recorder_cpu_ms_per_cycle': per_cycle,
            'recorder_cpu_percent_at_rate': 0.1 * per_cycle * args.rate,
            'cycle_rate_without_hz': base_cycles / base.wall_s,
            'cycle_rate_with_hz': cycles / window.wall_s,
            'recorded_topics': len(recorded),
            'messages_published': sum(published.values()),
            'messages_recorded': sum(recorded.values()),
            'recorded_msgs_per_s': sum(recorded.values()) / window.wall_s,
            'messages_dropped': sum(published.values()) - sum(recorded.values()),
            'drops_by_topic': drops,
            'loadavg_1min': os.getloadavg()[0],
        }
        return out
    finally:
        if stack is not None:
            stack.shutdown()
        rclpy.try_shutdown(context=context)
        shutil.rmtree(bag_root, ignore_errors=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the arguments, run one case, print its JSON result line."""
    parser = common.child_parser(__doc__)
    parser.add_argument('--case', choices=('throughput', 'stack'), required=True)
    parser.add_argument('--messages', type=int, default=100000, help='throughput: count')
    parser.add_argument('--rate', type=float, default=200.0, help='stack: rate, Hz')
    parser.add_argument('--duration', type=float, default=5.0, help='stack: window, wall s')
    parser.add_argument('--brake', type=float, default=1.0, help='stack: startup brake, sim s')
    parser.add_argument('--compression', default='zstd', help='stack: recorder compression')
    return common.child_main(parser, argv, lambda args: throughput(args.messages)
                             if args.case == 'throughput' else stack_recording(args))


if __name__ == '__main__':
    sys.exit(main())
