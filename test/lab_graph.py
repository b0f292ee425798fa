"""
A lab's graph in real processes: executables started and stopped as a lab does, and an observer.

The observer runs in the test process on its own context: it records every ``/joint_states``
sample (wall receive time, positions) and every drive's latched ``drive_state``, so a test
can state what the arm did (rad moved from where it started) and what the drives said, as an
independent reader of the stack's topics.
"""

import collections
import os
import signal
import subprocess
import sys
import time

from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.qos import LATCHED_QOS
from exo_pneumatic.wire import topics
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String


def ros_env(**extra):
    """Return the environment of a child executable (the test's domain, localhost)."""
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['PYTHONUNBUFFERED'] = '1'
    env.update({k: str(v) for k, v in extra.items()})
    return env


def start(*args, ros_args=()):
    """
    Start ``exo-pneumatic <args>`` as a child process (stdout and stderr merged, text).

    :param args: the executable and its options, e.g. ``('bringup', '--no-plant')``.
    :param ros_args: arguments after ``--ros-args``.
    """
    command = [sys.executable, '-m', 'exo_pneumatic'] + list(args)
    if ros_args:
        command += ['--ros-args'] + list(ros_args)
    return subprocess.Popen(command, env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def stop(proc, signum=signal.SIGINT, timeout_s=15.0):
    """Send ``signum``, wait for the exit and return ``(returncode, output)``."""
    if proc.poll() is None:
        proc.send_signal(signum)
    return finish(proc, timeout_s)


def finish(proc, timeout_s=60.0):
    """
    Wait (bounded) for ``proc`` to exit; return ``(returncode, output)``.

    :returns: returncode None when it did not exit in time (it is then killed).
    """
    try:
        output, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        output, _ = proc.communicate(timeout=10)
        return None, output
    return proc.returncode, output


class BusyCore:
    """
    Keep one core busy while in the block: a process spinning at the stack's own priority.

    A lab's PC also runs a viewer, a recorder and a browser; the stack must not read what
    that does to its timing as hardware faults.  With ``EXO_TEST_BUSY_CORE_BESIDE`` set (by
    ``bench/lab_rounds.py``, which keeps a core busy beside every test) it adds none.
    """

    def __enter__(self):
        self.proc = None
        if not os.environ.get('EXO_TEST_BUSY_CORE_BESIDE'):
            self.proc = subprocess.Popen([sys.executable, '-c', 'while True: pass'])
        return self

    def __exit__(self, *exc_info):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait(timeout=10)


class Observer(Node):
    """Record ``/joint_states`` and the drive states of ``joints``."""

    def __init__(self, context, joints=JOINT_NAMES, name='lab_observer'):
        super().__init__(name, context=context)
        self.joints = tuple(joints)
        self.samples = []  # (wall s, {joint: position})
        self.states = collections.defaultdict(list)  # joint -> [(wall s, state)]
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_js,
                                 QoSProfile(depth=100))
        for joint in self.joints:
            self.create_subscription(
                String, topics.joint_topic(joint, 'drive_state'),
                lambda msg, joint=joint: self.states[joint].append((time.monotonic(), msg.data)),
                LATCHED_QOS)

    def _on_js(self, msg):
        names = list(msg.name)
        self.samples.append((time.monotonic(), {
            j: msg.position[names.index(j)] for j in self.joints if j in names}))

    def state(self, joint):
        """Return the last drive state of ``joint`` (None before any)."""
        return self.states[joint][-1][1] if self.states[joint] else None

    def all_states(self):
        """Return every state any drive has published, as a set."""
        return {state for history in self.states.values() for _, state in history}

    def latched_faults(self):
        """Return ``{joint: state}`` for every fault hold seen (a latched fault)."""
        return {joint: state for joint, history in self.states.items()
                for _, state in history if state.startswith('hold: fault')}

    def excursion_rad(self, since_s=-1.0):
        """Return ``{joint: largest |q - q_first|}`` over the samples since ``since_s``."""
        first = {}
        worst = {}
        for t, positions in self.samples:
            if t < since_s:
                continue
            for joint, q in positions.items():
                q0 = first.setdefault(joint, q)
                worst[joint] = max(worst.get(joint, 0.0), abs(q - q0))
        return worst


class Lab:
    """The observer on a private context with a spin helper; close() in ``finally``."""

    def __init__(self, joints=JOINT_NAMES):
        self.context = Context()
        rclpy.init(context=self.context)
        self.observer = Observer(self.context, joints)
        self.executor = spinning.make_executor([self.observer], context=self.context)

    def spin_for(self, seconds):
        """Spin the observer for ``seconds`` of wall time."""
        self.spin_until(lambda: False, seconds)

    def spin_until(self, predicate, timeout_s):
        """Spin until ``predicate()`` or ``timeout_s``; return the predicate's last value."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                return predicate()
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def stop(self, proc, signals=(signal.SIGINT,), gap_s=0.03, timeout_s=15.0):
        """
        Send ``signals`` (``gap_s`` apart), spinning the observer until ``proc`` exits.

        :returns: ``(returncode, output)``; returncode None when it had to be killed.
        """
        for i, signum in enumerate(signals):
            if i:
                self.spin_for(gap_s)
            proc.send_signal(signum)
        exited = self.spin_until(lambda: proc.poll() is not None, timeout_s)
        if not exited:
            proc.kill()
        output, _ = proc.communicate(timeout=10)
        return (proc.returncode if exited else None), output

    def all_ok(self, joints=None):
        """Return True when every drive of ``joints`` reports ``ok: ...``."""
        return all((self.observer.state(j) or '').startswith('ok')
                   for j in (joints or self.observer.joints))

    def close(self):
        """Shut the observer down."""
        self.executor.shutdown()
        self.observer.destroy_node()
        rclpy.try_shutdown(context=self.context)
