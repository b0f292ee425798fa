"""
Part c: the stack distributed over processes, as on the lab's several machines.

Run as a child of ``bench/run.py``::

    python bench/dist_bench.py --layout two --rate 200 --duration 5
    python bench/dist_bench.py --layout per_node --rate 200 --duration 5

``two``: ``python -m exo_pneumatic sim_plant`` (real time) in one process and the twelve drives
plus the mode manager composed in another (:mod:`drives_proc`).  ``per_node``: one
``sim_plant`` and twelve ``joint_drive`` processes.  This process runs only a probe node that
subscribes to ``/joint_states`` and every ``/exo/<joint>/effort``: rates are counted there, and
the latency of a cycle is the probe's receipt of the last effort minus its receipt of that
``/joint_states`` (an effort is attributed to the latest ``/joint_states`` received before it;
both hops go through DDS between processes).  CPU of every process from /proc (user +
system) over the window; ``drive_holds`` counts the drives' warnings of entering the safe
state during the window, ``drive_fault_holds_total`` those caused by the fault monitor since
start-up (from their logs).
"""

import argparse
from collections.abc import Sequence
import dataclasses
import functools
import os
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any
from typing import TYPE_CHECKING

import common

if TYPE_CHECKING:  # rclpy is imported in the child only
    from rclpy.context import Context
    from rclpy.node import Node


@dataclasses.dataclass
class ProbeState:
    """What the probe saw: the last ``/joint_states`` stamp, s, and each drive's last effort."""

    latest: float | None = None
    seen: dict[str, float] = dataclasses.field(default_factory=dict)  # joint -> monotonic s


def _plant_cmd(rate_hz: float, brake_s: float) -> list[str]:
    return [sys.executable, '-m', 'exo_pneumatic', 'sim_plant', '--ros-args',
            '-p', 'realtime:=true', '-p', 'rate_hz:={:.1f}'.format(rate_hz),
            '-p', 'startup_brake_s:={:.1f}'.format(brake_s)]


def _drive_cmd(joint: str, rate_hz: float) -> list[str]:
    return [sys.executable, '-m', 'exo_pneumatic', 'joint_drive', '--ros-args',
            '-p', 'joint:={}'.format(joint), '-p', 'control_rate_hz:={:.1f}'.format(rate_hz)]


def start_processes(layout: str, rate_hz: float, brake_s: float,
                    log_dir: str) -> list[tuple[str, subprocess.Popen[bytes]]]:
    """
    Start the processes of ``layout``.

    :returns: list of ``(name, Popen)``.
    """
    from exo_pneumatic.model.joints import JOINT_NAMES
    cmds = [('sim_plant', _plant_cmd(rate_hz, brake_s))]
    if layout == 'two':
        cmds.append(('drives', [sys.executable, os.path.join(common.BENCH_DIR, 'drives_proc.py'),
                                '--rate', str(rate_hz),
                                '--domain', os.environ['ROS_DOMAIN_ID']]))
    else:
        cmds += [(joint, _drive_cmd(joint, rate_hz)) for joint in JOINT_NAMES]
    procs: list[tuple[str, subprocess.Popen[bytes]]] = []
    for name, cmd in cmds:
        log = open(os.path.join(log_dir, name + '.log'), 'w')
        procs.append((name, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                             cwd=common.REPO_DIR)))
        log.close()
    return procs


def stop_processes(procs: Sequence[tuple[str, subprocess.Popen[bytes]]],
                   timeout_s: float = 15.0) -> None:
    """
    SIGINT every process we started, then kill the ones still running after ``timeout_s``.

    A drive's stop waits up to 0.5 s for its closed-valves command to be acknowledged, so
    the twelve drives of one process may take 6 s.
    """
    for _, proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for _, proc in procs:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def count_holds(log_dir: str, what: str = 'safe state') -> int:
    """Return how many warnings containing ``what`` the processes logged so far."""
    holds = 0
    for name in os.listdir(log_dir):
        with open(os.path.join(log_dir, name), errors='replace') as log:
            holds += sum(what in line and 'WARN' in line for line in log)
    return holds


def build_probe(context: 'Context',
                tracker: common.CycleTracker) -> 'tuple[Node, ProbeState]':
    """Return the probe node and what it saw (``/joint_states``, efforts: fed to ``tracker``)."""
    from exo_pneumatic.model.joints import JOINT_NAMES
    from exo_pneumatic.runtime.qos import STATE_QOS
    from exo_pneumatic.wire import topics
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    node = Node('bench_probe', context=context)
    state = ProbeState()

    def on_js(msg: Any) -> None:
        state.latest = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        tracker.source(state.latest)

    def on_effort(joint: str, msg: Any) -> None:
        state.seen[joint] = time.monotonic()
        tracker.sink(state.latest, joint)

    # Reliable (the plant offers reliable): the probe counts what the plant published.
    node.create_subscription(JointState, topics.JOINT_STATES, on_js, STATE_QOS)
    for joint in JOINT_NAMES:
        node.create_subscription(Float64, topics.joint_topic(joint, 'effort'),
                                 functools.partial(on_effort, joint), STATE_QOS)
    return node, state


def run_case(args: argparse.Namespace) -> common.Result:
    """Run one measurement and return its result dict."""
    from exo_pneumatic.model.joints import JOINT_NAMES
    from exo_pneumatic.runtime import spinning
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    tracker = common.CycleTracker(JOINT_NAMES)
    probe, probed = build_probe(context, tracker)
    executor = spinning.make_executor([probe], context=context)
    log_dir = tempfile.mkdtemp(prefix='exo_bench_dist_')
    procs: list[tuple[str, subprocess.Popen[bytes]]] = []
    try:
        t0 = time.perf_counter()
        procs = start_processes(args.layout, args.rate, args.brake, log_dir)

        deadline = time.monotonic() + args.startup_timeout
        ready = False
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if len(probed.seen) == len(JOINT_NAMES) and time.perf_counter() - t0 > args.brake:
                ready = True  # every drive has run a cycle
                break
        startup_s = time.perf_counter() - t0
        common.spin_for(executor, context, args.settle)
        holds0 = count_holds(log_dir)
        pids = {name: proc.pid for name, proc in procs}
        cpu0 = {name: common.proc_cpu_s(pid) for name, pid in pids.items()}
        probe_cpu = common.CpuWindow()
        tracker.start()
        probe_cpu.start()
        common.spin_for(executor, context, args.duration)
        probe_cpu.stop()
        tracker.stop()
        wall = probe_cpu.wall_s
        cpu = {name: 100.0 * (common.proc_cpu_s(pid) - cpu0[name]) / wall
               for name, pid in pids.items()}
        out = tracker.results(args.rate)
        total = sum(cpu.values())
        out.update({
            'layout': args.layout, 'rate_hz': args.rate, 'processes': len(procs),
            'ready': ready, 'startup_s': startup_s,
            'cpu_percent_total': total,
            'cpu_percent_plant': cpu['sim_plant'],
            'cpu_percent_drives': total - cpu['sim_plant'],
            'cpu_ms_per_cycle': 10.0 * total / max(out['source_rate_hz'], 1e-9),
            'cpu_percent_probe': probe_cpu.percent,
            'exited_early': sum(proc.poll() is not None for _, proc in procs),
            'drive_holds': count_holds(log_dir) - holds0,
            'drive_fault_holds_total': count_holds(log_dir, 'safe state (valves closed): fault'),
            'loadavg_1min': os.getloadavg()[0],
        })
        return out
    finally:
        stop_processes(procs)
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the arguments, run one case, print its JSON result line."""
    parser = common.child_parser(__doc__)
    parser.add_argument('--layout', choices=('two', 'per_node'), required=True)
    parser.add_argument('--rate', type=float, default=200.0, help='cycle rate, Hz')
    parser.add_argument('--duration', type=float, default=5.0, help='window, wall s')
    parser.add_argument('--brake', type=float, default=1.0, help='startup brake, sim s')
    parser.add_argument('--settle', type=float, default=1.0, help='after start-up, wall s')
    parser.add_argument('--startup-timeout', type=float, default=30.0, help='wall s')
    return common.child_main(parser, argv, run_case)


if __name__ == '__main__':
    sys.exit(main())
