"""
Restarts, stops and discovery defaults.

A drive recreated mid-session resynchronises without a torque step; SIGINT and SIGTERM stop
every executable cleanly, drives leaving their valves closed; nodes start with localhost-only
discovery unless configured otherwise.
"""

import json
import os
import signal
import subprocess
import sys
import time

from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.drive_node import JointDrive
from exo_pneumatic.runtime import spinning
from exo_pneumatic.wire import topics
from probe import Probe
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_msgs.msg import UInt8MultiArray

JOINT = 'right_j5'
SWITCHING_BOUND_NM = 0.5


def test_restarted_drive_resynchronises_without_a_torque_step(ros_context):
    # Without its drive the lockstep plant steps after lockstep_timeout_s of wall time.
    stack = Stack(context=ros_context, joints=[JOINT], realtime=False,
                  plant_params={'lockstep_timeout_s': 0.01})
    probe = Probe(ros_context, {topics.joint_topic(JOINT, 'drive_state'): String})
    stack.add_node(probe)
    try:
        assert stack.run_for(3.0)
        probe.publish_mode('robot_in_charge')
        assert stack.run_for(4.5)  # the stiffness ramp (about 3 s) has ended
        old = stack.drives[JOINT]
        assert old.state == 'ok: robot_in_charge'
        q_before = probe.joint_position(JOINT)
        t_kill = stack.plant.plant.time_s
        assert stack.remove_drive(JOINT) is old
        old.destroy_node()
        # The plant, without commands, closes the valves after valve_timeout_s.
        assert stack.run_for(0.3, timeout_s=30.0)
        # As the stack's lockstep drives: valves sent every cycle, which the plant waits for.
        new = JointDrive(node_name='{}_drive'.format(JOINT), joint=JOINT, context=ros_context,
                         parameter_overrides=[Parameter('use_sim_time', value=True),
                                              Parameter('valve_keepalive_s', value=0.0)])
        stack.drives[JOINT] = new
        stack.add_node(new)
        assert stack.spin_until(lambda: new.state == 'ok: robot_in_charge', 30.0), new.state
        assert stack.run_for(2.0)
        torques = [msg.effort[0] for msg in probe.since(topics.JOINT_STATES, t_kill - 0.5)]
        steps = [abs(b - a) for a, b in zip(torques, torques[1:])]
        print('largest torque step across the restart: {:.4f} N m'.format(max(steps)))
        assert max(steps) < SWITCHING_BOUND_NM
        # The latched mode reached the new drive; the arm stayed where it was.
        assert new.mode_received and new.controller.mode == 'robot_in_charge'
        assert abs(probe.joint_position(JOINT) - q_before) < 0.02
    finally:
        stack.shutdown()


def ros_env():
    env = dict(os.environ)
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.mark.slow
def test_discovery_defaults_to_localhost_in_a_fresh_process():
    env = ros_env()
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    code = ('import os, rclpy; from rclpy.context import Context; '
            'from exo_pneumatic.runtime import spinning; c = Context(); spinning.init(args=[], '
            'context=c); print(os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]); '
            'rclpy.shutdown(context=c)')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'LOCALHOST'
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.stdout.strip() == 'SUBNET', out.stderr


def test_init_sets_localhost_when_unset(monkeypatch):
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE')
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    context = Context()
    try:
        spinning.init(args=[], context=context)
        assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    finally:
        rclpy.try_shutdown(context=context)
        signal.signal(signal.SIGINT, handlers[0])
        signal.signal(signal.SIGTERM, handlers[1])


class Watcher:
    """A probe in the test process: feeds a lone drive, records valves and what is up."""

    def __init__(self, context, joints):
        subs = {topics.joint_topic(j, 'valves'): UInt8MultiArray for j in joints}
        subs[topics.MODE] = String
        self.probe = Probe(context, subs, name='stop_watcher')
        self.executor = spinning.make_executor([self.probe], context=context)
        self.joints = joints

    def spin_until(self, predicate, timeout_s, feed=None):
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            if feed is not None:
                feed()
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def feed_drive(self):
        # Pressures far from the drive's targets: it opens valves while it runs.
        probe = self.probe
        for joint in self.joints:
            for leaf, value in (('pressure_a', 150e3), ('pressure_b', 100e3)):
                probe.publisher(FluidPressure, topics.joint_topic(joint, leaf)).publish(
                    FluidPressure(fluid_pressure=value))
        probe.publisher(JointState, topics.JOINT_STATES).publish(
            JointState(name=list(self.joints), position=[0.0] * len(self.joints),
                       velocity=[0.0] * len(self.joints)))

    def valves(self, joint):
        return [tuple(m.data) for _, m in self.probe.messages.get(
            topics.joint_topic(joint, 'valves'), [])]

    def close(self):
        self.executor.shutdown()
        self.probe.destroy_node()


EXECUTABLES = {
    'joint_drive': ['-p', 'joint:={}'.format(JOINT), '-p', 'stale_timeout_s:=10.0'],
    'sim_plant': ['-p', 'joint_names:=[{}]'.format(JOINT)],
    'mode_manager': [],
    'bringup': [],
    # Lockstep: the executor is never idle, the spin loop must still come back for signals.
    'bringup --fast': [],
    # The drives alone, against the test playing the hardware driver.
    'bringup --no-plant': ['-p', 'stale_timeout_s:=10.0'],
}


@pytest.mark.slow
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM, signal.SIGHUP],
                         ids=['SIGINT', 'SIGTERM', 'SIGHUP'])
@pytest.mark.parametrize('exe', sorted(EXECUTABLES))
def test_signal_stops_cleanly(ros_context, exe, signum):
    bringup = exe.startswith('bringup')
    joints = ['left_j1', JOINT] if bringup else [JOINT]
    watcher = Watcher(ros_context, joints)
    # Nothing else runs on the test's domain: bringup need not look for a running stack
    # first (2.5 s of nothing to find; test_lab_graph.py runs that look and its refusal).
    extra = ['--arms', 'right', '--discovery-wait', '0'] if bringup else []
    proc = subprocess.Popen(
        [sys.executable, '-m', 'exo_pneumatic'] + exe.split() + extra + ['--ros-args']
        + EXECUTABLES[exe], env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        if exe in ('joint_drive', 'bringup --no-plant'):
            # The watcher plays the plant (or the hardware driver).
            up = watcher.spin_until(lambda: any(v != (0, 0) for v in watcher.valves(JOINT)),
                                    30.0, watcher.feed_drive)
        elif exe == 'sim_plant':
            up = watcher.spin_until(lambda: watcher.probe.last(topics.JOINT_STATES), 30.0)
        elif exe == 'mode_manager':
            up = watcher.spin_until(lambda: watcher.probe.last(topics.MODE), 30.0)
        else:
            up = watcher.spin_until(lambda: len(watcher.valves(JOINT)) > 50, 60.0)
        if not up:
            proc.kill()
            output, _ = proc.communicate(timeout=10)
            raise AssertionError('{} never came up:\n{}'.format(exe, output[-3000:]))
        proc.send_signal(signum)
        output, _ = proc.communicate(timeout=15)
        assert proc.returncode == 0, output
        if exe == 'joint_drive' or bringup:
            # The drive's 'finally' commands the safe state; let it arrive.
            watcher.spin_until(lambda: watcher.valves(JOINT)[-1] == (0, 0), 5.0)
            assert watcher.valves(JOINT)[-1] == (0, 0), watcher.valves(JOINT)[-5:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        watcher.close()


@pytest.mark.slow
def test_soak_smoke(tmp_path):
    out = tmp_path / 'soak.json'
    env = ros_env()
    env['EXO_BENCH_DOMAIN_ID'] = os.environ.get('ROS_DOMAIN_ID', '71')
    bench = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'bench',
                         'soak.py')
    done = subprocess.run([sys.executable, bench, '--minutes', '0.25', '--json', str(out)],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads(out.read_text())
    assert not any(report['cycles_missed'].values())
    assert all(r['published'] == r['counted'] for r in report['messages'].values())
    assert sum(report['faults_injected'].values()) > 0
