"""
Part a: the twelve-joint stack (plant + 12 drives + mode manager) on one EventsExecutor.

Run as a child of ``bench/run.py``::

    python bench/stack_bench.py --case realtime --rate 200 --duration 5
    python bench/stack_bench.py --case lockstep --duration 5
    python bench/stack_bench.py --case realtime --rate 200 --live-view   # part f

With ``--live-view`` the stack also runs the live view (``exo_pneumatic.live.view``) on a
free loopback port, and ``bench/live_client.py``, in another process, subscribes to every
channel before the window starts; the result then has the client's message count.

Method: the plant's ``/joint_states`` publisher and every drive's effort publisher are wrapped
(:class:`common.PublishProxy`) so that each publication is stamped with
``time.perf_counter()`` in the process: ``/joint_states`` just before its ``publish`` (the
wrapper decodes the message's stamp first, a few microseconds), an
effort just after its ``publish`` returns, keyed by the cycle's header stamp (the drive's
``_last_cycle_stamp``).  Latency of a cycle = last drive's effort - ``/joint_states``.  CPU =
``time.process_time()`` (all threads of the process, DDS included) over the window.
"""

import argparse
from collections.abc import Iterable
from collections.abc import Sequence
import functools
import math
import os
import subprocess
import sys
import time
from typing import Any
from typing import TYPE_CHECKING

import common

if TYPE_CHECKING:  # rclpy and the stack are imported in the child only
    from exo_pneumatic.live.view import LiveView
    from exo_pneumatic.ros.bringup import Stack
    from exo_pneumatic.ros.drive_node import JointDrive
    from rclpy.context import Context


def _stamp_key(data: bytes) -> float:
    """Return the header stamp (s) of a serialised JointState, as the drives compute it."""
    from exo_pneumatic.wire import cdr
    sec, nanosec = cdr.Reader(data).stamp()
    key: float = sec + 1e-9 * nanosec
    return key


VARIANTS = {
    'no_clock': 'plant publish_clock:=false (nothing uses /clock in real time)',
    'aggregate_pressures': 'the 24 pressures in one message per cycle (plant: 1 publish '
                           'instead of 24; one subscription feeding the drives)',
    'stiffness_aux': 'stiffness published every 10th cycle, like the aux topics',
}
"""Local experiments beyond the topic contract (none edits the package)."""

AGGREGATE_TOPIC = '/bench/line_pressures'


def apply_variants(stack: 'Stack', variants: Iterable[str]) -> None:
    """
    Apply the experiments named in ``variants`` to a built stack (monkeypatching only).

    :param stack: the :class:`exo_pneumatic.ros.bringup.Stack` (executor not spun yet).
    :param variants: iterable of :data:`VARIANTS` keys ('no_clock' is applied at build).
    """
    drives = list(stack.drives.values())
    if 'stiffness_aux' in variants:
        for drive in drives:
            setattr(drive, 'stiffness_publisher', _EveryNth(drive.stiffness_publisher, 10))
    if 'aggregate_pressures' in variants:
        _aggregate_pressures(stack, drives)


class _EveryNth(common.PublishProxy):
    """A publisher stand-in that publishes every ``n``-th message only."""

    def __init__(self, publisher: Any, n: int) -> None:
        super().__init__(publisher)
        self.n, self.count = n, 0

    def publish(self, msg: Any) -> None:
        """Publish every ``n``-th ``msg``."""
        self.count += 1
        if self.count % self.n == 0:
            self.publisher.publish(msg)


def _aggregate_pressures(stack: 'Stack', drives: Sequence['JointDrive']) -> None:
    """Replace the 24 pressure topics by one JointState (position = p_a, velocity = p_b)."""
    from exo_pneumatic.runtime.qos import SENSOR_QOS
    from exo_pneumatic.runtime.qos import STATE_QOS
    from exo_pneumatic.wire import cdr
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    plant = stack.plant
    assert plant is not None  # the stack runs its simulated plant
    names = list(plant.joint_names)
    values = [[0.0] * len(names), [0.0] * len(names)]

    class _Store:
        """Keeps what the plant would publish on one pressure topic."""

        def __init__(self, line: int, i: int) -> None:
            self.line, self.i = line, i

        def publish(self, data: bytes) -> None:
            values[self.line][self.i] = cdr.unpack_fluid_pressure(data)[2]

    setattr(plant, 'pressure_publishers',
            [(_Store(0, i), _Store(1, i)) for i in range(len(names))])
    pub = plant.create_publisher(JointState, AGGREGATE_TOPIC, STATE_QOS)
    encoder = cdr.JointStateEncoder(names, fields=('position', 'velocity'))
    real_js = plant.joint_states_publisher

    def publish_js(data: bytes) -> None:
        sec, nanosec = cdr.Reader(data).stamp()
        pub.publish(encoder.pack(sec, nanosec, values[0], values[1]))
        real_js.publish(data)
    proxy = common.PublishProxy(real_js)
    setattr(proxy, 'publish', publish_js)
    setattr(plant, 'joint_states_publisher', proxy)
    for drive in drives:
        for sub in list(drive.subscriptions):
            if sub.topic_name.endswith(('/pressure_a', '/pressure_b')):
                drive.destroy_subscription(sub)
    index = {drive.joint: names.index(drive.joint) for drive in drives}
    node = Node('pressure_fanout', context=stack.context)
    decoder = cdr.JointStateDecoder()

    def on_pressures(data: bytes) -> None:
        agg = decoder.decode(data)
        pa, pb = agg.position, agg.velocity
        for drive in drives:
            i = index[drive.joint]
            drive.on_pressure(0, pa[i])
            drive.on_pressure(1, pb[i])
    node.create_subscription(JointState, AGGREGATE_TOPIC, on_pressures, SENSOR_QOS, raw=True)
    stack.add_node(node)


def build_stack(context: 'Context', rate_hz: float, realtime: bool, brake_s: float,
                manager: bool = True,
                variants: Iterable[str] = ()) -> 'tuple[Stack, common.CycleTracker]':
    """
    Return the stack and a :class:`common.CycleTracker` wired into its publishers.

    :param context: initialised rclpy context.
    :param rate_hz: plant rate_hz and drive control_rate_hz.
    :param realtime: wall timer (True) or lockstep (False).
    :param brake_s: the plant's startup_brake_s (simulated s).
    :param manager: also run the mode manager.
    :param variants: optimisation experiments (:data:`VARIANTS` keys).
    """
    from exo_pneumatic.ros.bringup import Stack
    from exo_pneumatic.model.joints import JOINT_NAMES
    # A whole number of steps of at most 1 ms per cycle (the plant checks it).
    step_s = 1.0 / (rate_hz * math.ceil(1000.0 / rate_hz - 1e-9))
    plant_params: dict[str, float | bool]
    plant_params = {'rate_hz': float(rate_hz), 'step_s': step_s,
                    'startup_brake_s': float(brake_s)}
    if 'no_clock' in variants:
        plant_params['publish_clock'] = False
    stack = Stack(context=context, joints=JOINT_NAMES, realtime=realtime,
                  plant_params=plant_params,
                  drive_params={'control_rate_hz': float(rate_hz)},
                  manager_params={} if manager else None)
    apply_variants(stack, variants)
    tracker = common.CycleTracker(stack.joints)
    plant = stack.plant
    assert plant is not None  # the stack runs its simulated plant
    setattr(plant, 'joint_states_publisher', common.PublishProxy(
        plant.joint_states_publisher, before=lambda data: tracker.source(_stamp_key(data))))
    for joint, drive in stack.drives.items():
        setattr(drive, 'effort_publisher', common.PublishProxy(
            drive.effort_publisher, after=functools.partial(_sink, tracker, drive, joint)))
    return stack, tracker


def _sink(tracker: common.CycleTracker, drive: 'JointDrive', joint: str, msg: Any) -> None:
    tracker.sink(drive.last_stamp_s, joint)


def warm_up(stack: 'Stack', brake_s: float, timeout_s: float = 20.0) -> bool:
    """
    Spin until the brakes are released and every drive is ``ok``.

    :returns: True if reached within ``timeout_s``.
    """
    plant = stack.plant
    assert plant is not None  # the stack runs its simulated plant
    return stack.spin_until(
        lambda: (plant.plant.time_s >= brake_s + 0.3
                 and all((d.state or '').startswith('ok') for d in stack.drives.values())),
        timeout_s)


def _free_port() -> int:
    import socket
    with socket.socket() as sock:
        sock.bind(('127.0.0.1', 0))
        port: int = sock.getsockname()[1]
        return port


def start_live_view(stack: 'Stack', duration_s: float, timeout_s: float = 20.0
                    ) -> 'tuple[LiveView, subprocess.Popen[str]]':
    """
    Add the live view to ``stack`` and start a client subscribed to all of it.

    :param duration_s: how long the client runs, wall s.
    :returns: ``(view, client process)``; the client has subscribed to every channel once
        the view serves a subscription per channel (or ``timeout_s`` passed).
    """
    from exo_pneumatic.live.view import LiveView
    view = LiveView(port=_free_port(), context=stack.context)
    stack.add_node(view)
    client = subprocess.Popen(
        [sys.executable, os.path.join(common.BENCH_DIR, 'live_client.py'), '--port',
         str(view.port), '--duration', str(duration_s)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    stack.spin_until(lambda: view.channels and len(view.subscribers) >= len(view.channels),
                     timeout_s)
    return view, client


def run_case(args: argparse.Namespace) -> common.Result:
    """Run one measurement and return its result dict."""
    import json
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    stack: Stack | None = None
    client: subprocess.Popen[str] | None = None
    try:
        realtime = args.case == 'realtime'
        variants = [v for v in args.variants.split(',') if v]
        stack, tracker = build_stack(context, args.rate, realtime, args.brake,
                                     variants=variants)
        t_start = time.perf_counter()
        ready = warm_up(stack, args.brake)
        warm_s = time.perf_counter() - t_start
        plant = stack.plant
        assert plant is not None  # the stack runs its simulated plant
        view: LiveView | None = None
        if args.live_view:
            view, client = start_live_view(stack, args.duration + 30.0)
            forwarded0 = view.forwarded
        cpu = common.CpuWindow()
        sim0 = plant.plant.time_s
        cycles0 = plant.cycles
        drive0 = {j: d.cycles for j, d in stack.drives.items()}
        tracker.start()
        cpu.start()
        common.spin_for(stack.executor, stack.context, args.duration)
        cpu.stop()
        tracker.stop()
        # Let the in-flight cycle finish so its efforts are recorded for the grace window.
        out = tracker.results(args.rate if realtime else None)
        cycles = plant.cycles - cycles0
        out.update({
            'case': args.case, 'rate_hz': args.rate, 'variants': args.variants,
            'ready': ready, 'warmup_s': warm_s,
            'cpu_percent': cpu.percent, 'cpu_ms_per_cycle': 1e3 * cpu.cpu_s / max(cycles, 1),
            'plant_cycles': cycles, 'loadavg_1min': os.getloadavg()[0],
            'sim_per_wall': (plant.plant.time_s - sim0) / cpu.wall_s,
            'drive_cycles_min': min(d.cycles - drive0[j] for j, d in stack.drives.items()),
            'drives_ok': sum((d.state or '').startswith('ok') for d in stack.drives.values()),
        })
        if not realtime:
            out['max_cycle_rate_hz'] = cycles / cpu.wall_s
        if view is not None and client is not None:
            out.update({'live_channels': len(view.channels),
                        'live_subscribed': len(view.subscribers),
                        'live_forwarded_per_s': (view.forwarded - forwarded0) / cpu.wall_s})
            client.terminate()
            try:
                counts = json.loads((client.communicate(timeout=10.0)[0] or '{}').strip()
                                    .splitlines()[-1] or '{}')
            except (ValueError, IndexError, subprocess.TimeoutExpired):
                counts = {}  # the client's count is a cross-check; the view's own is above
            out['live_client_messages'] = counts.get('messages', 0)
        return out
    finally:
        if client is not None and client.poll() is None:
            client.kill()
        if stack is not None:
            stack.shutdown()
        rclpy.try_shutdown(context=context)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the arguments, run one case, print its JSON result line."""
    parser = common.child_parser(__doc__)
    parser.add_argument('--case', choices=('realtime', 'lockstep'), required=True)
    parser.add_argument('--rate', type=float, default=200.0, help='cycle rate, Hz')
    parser.add_argument('--duration', type=float, default=5.0, help='window, wall s')
    parser.add_argument('--brake', type=float, default=1.0, help='startup brake, sim s')
    parser.add_argument('--live-view', action='store_true',
                        help='also run the live view with one client subscribed to everything')
    parser.add_argument('--variants', default='',
                        help='comma-separated experiments: ' + ', '.join(VARIANTS))
    return common.child_main(parser, argv, run_case)


if __name__ == '__main__':
    sys.exit(main())
