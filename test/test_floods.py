"""
A flood of garbage ``/joint_states`` at the real stack: held, back within a second, no leak.

``bringup`` (plant, twelve drives, mode manager, real time) runs in one process, the flooding
publisher (``test/flood.py``) in another, the watcher in the test process; loopback only, on
the test's ``ROS_DOMAIN_ID``.  The watcher follows ``/clock`` (the plant's simulated time) and
every ``drive_state``, and samples ``/joint_states`` before and after the flood (not during
it: its own subscription would be flooded too).  The RSS of the bringup process is read from
``/proc``.
"""

import os
import queue
import signal
import subprocess
import sys
import threading
import time

from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.wire import topics
import pytest
import rclpy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

FLOOD_S = 3.0
RECOVERY_S = 1.5
RATE_WINDOW_S = 3.0
MIN_RATE_SHARE = 0.5
"""The plant's rate after the flood, as a share of its rate before it, that means no backlog."""
"""The plant's rate after the recovery is taken over this long, s (a backlog lasts; the
memory given back after a quiet second is a moment's pause, not one)."""
"""Control must be back this long after the flood has ended, s (about a second)."""
HELD_RAD = 0.1
RSS_TOLERANCE = 0.10
MIN_FLOOD_RATE_HZ = 10000.0
"""Below this the flooder did not flood (a sanity bound, far below what it publishes)."""

HERE = os.path.dirname(os.path.abspath(__file__))


def ros_env():
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['PYTHONUNBUFFERED'] = '1'
    return env


def rss_bytes(pid):
    """Return the resident set size of process ``pid``, bytes."""
    with open('/proc/{}/status'.format(pid)) as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
    raise RuntimeError('no VmRSS for process {}'.format(pid))


class Lines:
    """The stdout lines of a child process, read by a thread, taken with a timeout."""

    def __init__(self, stream):
        self._lines = queue.Queue()
        self.all = []
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream):
        for line in stream:
            self.all.append(line)
            self._lines.put(line.strip())
        self._lines.put(None)

    def take(self, timeout_s):
        """Return the next line, or None at the end of the stream or after ``timeout_s``."""
        try:
            return self._lines.get(timeout=timeout_s)
        except queue.Empty:
            return None


class Watcher:
    """The test's own node: simulated time, drive states, joint positions on request."""

    def __init__(self, context):
        self.node = rclpy.create_node('flood_watcher', context=context)
        self.clock = []
        self.states = {}
        self.positions = []
        self._js = None
        self.node.create_subscription(
            Clock, topics.CLOCK, self._on_clock,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
        for joint in JOINT_NAMES:
            self.node.create_subscription(
                String, topics.joint_topic(joint, 'drive_state'),
                lambda msg, joint=joint: self.states.__setitem__(joint, msg.data), LATCHED_QOS)
        self.executor = spinning.make_executor([self.node], context=context)

    def _on_clock(self, msg):
        self.clock.append((time.monotonic(), msg.clock.sec + 1e-9 * msg.clock.nanosec))

    def _on_js(self, msg):
        self.positions.append(dict(zip(msg.name, msg.position)))

    def watch_positions(self, on):
        """Subscribe to ``/joint_states`` (True) or drop the subscription (False)."""
        if on and self._js is None:
            self._js = self.node.create_subscription(JointState, topics.JOINT_STATES,
                                                     self._on_js, QoSProfile(depth=100))
        elif not on and self._js is not None:
            self.node.destroy_subscription(self._js)
            self._js = None

    def spin_until(self, predicate, timeout_s):
        """Spin until ``predicate()`` holds or ``timeout_s`` has passed; return its value."""
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def all_ok(self):
        return (len(self.states) == len(JOINT_NAMES)
                and all(state.startswith('ok') for state in self.states.values()))

    def sim_rate(self, since_s, until_s):
        """Return simulated seconds per wall second over the wall interval, or 0.0."""
        window = [c for c in self.clock if since_s <= c[0] <= until_s]
        if len(window) < 2 or window[-1][0] - window[0][0] < 0.5 * (until_s - since_s):
            return 0.0
        return (window[-1][1] - window[0][1]) / (window[-1][0] - window[0][0])

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def test_a_lockstep_stack_at_full_speed_is_not_a_flood(ros_context):
    # The fastest legitimate traffic: every /joint_states answered before the next is sent.
    stack = Stack(context=ros_context, joints=['right_j5', 'left_j3'], realtime=False)
    try:
        assert stack.run_for(2.0)
        guard = stack.fanout.joint_states
        assert guard.probes > 10, guard.probes
        assert guard.pauses == 0 and guard.attached
    finally:
        stack.shutdown()


@pytest.mark.parametrize('reset', [True, False], ids=['reset', 'remove_node only'])
def test_a_reset_drops_the_events_queued_for_a_node_taken_out(ros_context, reset):
    node = rclpy.create_node('reset_probe', context=ros_context)
    flooded = rclpy.create_node('reset_flooded', context=ros_context)
    received, ticks = [], []
    flooded.create_subscription(String, '/reset_probe', lambda msg: received.append(msg.data),
                                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub = node.create_publisher(String, '/reset_probe', 10)
    executor = spinning.make_executor([node, flooded], context=ros_context)

    def on_timer():
        ticks.append(time.monotonic())
        if len(ticks) == 5:
            # Each message queues an event behind this callback; then the node goes.
            for i in range(200):
                pub.publish(String(data=str(i)))
            executor.remove_node(flooded)
            if reset:
                assert spinning.request_reset(executor)
    try:
        assert not spinning.request_reset(executor)
        node.create_timer(0.01, on_timer)
        spinning.spin(executor, context=ros_context, duration_s=0.5)
        assert len(ticks) > 20, len(ticks)
        assert executor.get_nodes() == [node]
        # Without the reset the queued events run before the removal does.
        assert bool(received) != reset, received[:5]
    finally:
        executor.shutdown()
        flooded.destroy_node()
        node.destroy_node()


def _stop(proc, timeout_s=15.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    return proc.returncode


@pytest.mark.slow
def test_a_garbage_flood_holds_the_arm_and_leaves_no_backlog(ros_context):
    env = ros_env()
    # Nothing else runs on the test's domain: no look for a running stack first (2.5 s).
    bringup = subprocess.Popen(
        [sys.executable, '-m', 'exo_pneumatic', 'bringup', '--discovery-wait', '0'], env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = Lines(bringup.stdout)
    watcher = Watcher(ros_context)
    flood = None
    try:
        # Up: every drive running, the startup brakes released, then a second of settling.
        assert watcher.spin_until(
            lambda: watcher.all_ok() and watcher.clock and watcher.clock[-1][1] > 4.0, 60.0), \
            'the stack never came up: {}'.format(watcher.states)
        flood = subprocess.Popen(
            [sys.executable, os.path.join(HERE, 'flood.py'), '--kind', 'garbage',
             '--duration-s', str(FLOOD_S)], env=env, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True)
        flood_out = Lines(flood.stdout)
        assert flood_out.take(30.0) == 'ready', 'the flooder never matched the stack'
        watcher.watch_positions(True)
        assert watcher.spin_until(lambda: len(watcher.positions) > 100, 10.0)
        held = dict(watcher.positions[-1])
        watcher.watch_positions(False)
        watcher.spin_for(0.5)
        # The stack's own rate before the flood, the yardstick of "no backlog" after it (whether
        # it keeps real time on this machine at all is a benchmark's question).
        baseline_from = time.monotonic()
        watcher.spin_for(2.0)
        baseline = watcher.sim_rate(baseline_from, time.monotonic())
        rss_before = rss_bytes(bringup.pid)

        flood.stdin.write('go\n')
        flood.stdin.flush()
        start_s = time.monotonic()
        done = None
        while done is None and time.monotonic() < start_s + FLOOD_S + 10.0:
            watcher.spin_for(0.05)
            done = flood_out.take(0.0)
        end_s = time.monotonic()
        assert done is not None and done.startswith('done'), done
        sent = int(done.split()[1])
        print('flood: {} messages in {:.2f} s'.format(sent, end_s - start_s))
        assert sent / (end_s - start_s) > MIN_FLOOD_RATE_HZ
        assert bringup.poll() is None, 'bringup died in the flood'
        # The flooder leaves the graph: while it published /joint_states beside the plant the
        # drives held for the conflict too; the recovery is counted from its exit.
        flood.stdin.close()
        flood.wait(timeout=10)
        end_s = time.monotonic()

        # Control back: every drive ok, the plant's simulated time at real-time rate.
        assert watcher.spin_until(watcher.all_ok, RECOVERY_S), \
            'drives not back {} s after the flood: {}'.format(RECOVERY_S, watcher.states)
        back_s = time.monotonic() - end_s
        watcher.positions = []
        watcher.watch_positions(True)
        watcher.spin_for(max(0.0, end_s + RECOVERY_S - time.monotonic()))
        watcher.spin_for(RATE_WINDOW_S)
        rate = watcher.sim_rate(end_s + RECOVERY_S, time.monotonic())
        print('drives ok {:.2f} s after the flood; then {:.2f} simulated s per s (before the '
              'flood {:.2f})'.format(back_s, rate, baseline))
        # A backlog collapses the rate and keeps it down (before the guard: the queue outgrew
        # the executor); a stack that already takes a whole core may run at 0.62-0.98 of its
        # own rate for seconds after the flood on the 2-core VM, which a benchmark, not this
        # test, must bound.
        assert MIN_RATE_SHARE * baseline < rate < 1.1, (rate, baseline)
        # The arm was held: nothing moved further than HELD_RAD from where it was.
        assert len(watcher.positions) > 50, 'no /joint_states after the flood'
        moved = max(abs(sample[joint] - held[joint]) for sample in watcher.positions
                    for joint in held)
        print('largest joint motion across the flood: {:.4f} rad'.format(moved))
        assert moved < HELD_RAD

        # The memory of the flood is given back (within a few seconds of quiet).
        watcher.spin_until(lambda: rss_bytes(bringup.pid) < (1.0 + RSS_TOLERANCE) * rss_before,
                           5.0)
        rss_after = rss_bytes(bringup.pid)
        print('RSS {:.1f} MB before, {:.1f} MB after'.format(rss_before / 1e6, rss_after / 1e6))
        assert rss_after < (1.0 + RSS_TOLERANCE) * rss_before
        assert any('rejected: joint_states' in line for line in log.all), \
            'the flood was not logged'
        assert bringup.poll() is None
    finally:
        if flood is not None and flood.poll() is None:
            flood.stdin.close()
            try:
                flood.wait(timeout=10)
            except subprocess.TimeoutExpired:
                flood.kill()
        returncode = _stop(bringup)
        watcher.close()
    assert returncode == 0, ''.join(log.all[-30:])
