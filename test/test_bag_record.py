"""
The recorder, in-process and as the ``record`` executable in a subprocess.

In-process: topics that come and go, a burst without drops. Subprocess: stopped by SIGINT /
SIGTERM (finalised) or SIGKILL (recovered).

Every bag is read back with rosbags (``AnyReader``, Jazzy typestore) and mcap + mcap_ros2, and
the decoded values are compared with what was published.
"""

import json
import os
import signal
import subprocess
import sys
import time

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.recovery import has_summary
from exo_pneumatic.bag.recovery import recover
import pytest

rosbags_typesys = pytest.importorskip('rosbags.typesys')
rosbags_highlevel = pytest.importorskip('rosbags.highlevel')
mcap_reader = pytest.importorskip('mcap.reader')
mcap_ros2_decoder = pytest.importorskip('mcap_ros2.decoder')
rclpy = pytest.importorskip('rclpy')

TYPESTORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
JOINTS = ['left_j{}'.format(i) for i in range(1, 7)] + ['right_j{}'.format(i) for i in range(1, 7)]


def read_rosbags(bag_dir):
    """Return {topic: [decoded rosbags messages]} in log-time order, and the connections."""
    from pathlib import Path
    found = {}
    with rosbags_highlevel.AnyReader([Path(bag_dir)], default_typestore=TYPESTORE) as reader:
        for connection, _, raw in reader.messages():
            found.setdefault(connection.topic, []).append(
                reader.deserialize(raw, connection.msgtype))
        return found, {c.topic: c for c in reader.connections}


def read_mcap_ros2(bag_dir):
    """Return {topic: [messages decoded by mcap_ros2]} over all files of the bag."""
    found = {}
    for name in sorted(os.listdir(bag_dir)):
        if name.endswith('.mcap'):
            with open(os.path.join(bag_dir, name), 'rb') as stream:
                reader = mcap_reader.make_reader(
                    stream, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
                for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=True):
                    found.setdefault(channel.topic, []).append(msg)
    return found


def spin_until(executor, predicate, timeout_s, what):
    """Spin ``executor`` until ``predicate()`` holds; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail('timed out after {} s waiting for {}'.format(timeout_s, what))
        executor.spin_once(timeout_sec=0.02)


def values_of(msgs, field):
    return [getattr(m, field) for m in msgs]


class Graph:
    """A test node with an executor, publishers created on demand."""

    def __init__(self, context, recorder=None):
        from rclpy.experimental import EventsExecutor
        self.node = rclpy.create_node('bag_test_publisher', context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        if recorder is not None:
            self.executor.add_node(recorder)

    def publisher(self, msg_type, topic, depth=10, latched=False, best_effort=False):
        from rclpy.qos import DurabilityPolicy
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        qos = QoSProfile(
            depth=depth,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            reliability=(ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE))
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_matched(self, publisher, timeout_s=10.0):
        spin_until(self.executor, lambda: publisher.get_subscription_count() >= 1, timeout_s,
                   'a subscriber on {}'.format(publisher.topic_name))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def test_in_process_recording_while_topics_come_and_go(ros_context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostic_msgs.msg import KeyValue
    from exo_pneumatic.bag.record_node import Recorder
    from sensor_msgs.msg import FluidPressure
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from std_msgs.msg import String
    from std_msgs.msg import UInt8MultiArray

    bag = str(tmp_path / 'session')
    graph = Graph(ros_context)
    # Latched before the recorder exists: recorded thanks to transient-local matching.
    mode = graph.publisher(String, '/exo/mode', depth=1, latched=True)
    mode.publish(String(data='patient_in_charge'))
    recorder = Recorder(context=ros_context, output=bag, discovery_period_s=0.05,
                        topics=['/joint_states', '/exo/*', 're:/diag.*'])
    graph.executor.add_node(recorder)
    try:
        joints = graph.publisher(JointState, '/joint_states', depth=100)
        pressure = graph.publisher(FluidPressure, '/exo/left_j1/pressure_a', depth=100,
                                   best_effort=True)
        ignored = graph.publisher(Float64, '/not_recorded')
        for publisher in (joints, pressure):
            graph.wait_matched(publisher)
        spin_until(graph.executor, lambda: recorder.message_counts.get('/exo/mode') == 1, 10,
                   'the latched mode message')
        for i in range(20):
            joints.publish(JointState(name=JOINTS, position=[0.01 * i] * 12,
                                      velocity=[0.0] * 12, effort=[float(i)] * 12))
            pressure.publish(FluidPressure(fluid_pressure=100e3 + 1000 * i))
            ignored.publish(Float64(data=1.0))
        spin_until(graph.executor, lambda: recorder.message_counts.get(
            '/exo/left_j1/pressure_a', 0) == 20 and recorder.message_counts.get(
            '/joint_states', 0) == 20, 10, 'the first 20 messages')
        # The pressure topic goes away; three new topics appear during the recording.
        graph.node.destroy_publisher(pressure)
        effort = graph.publisher(Float64, '/exo/left_j1/effort')
        valves = graph.publisher(UInt8MultiArray, '/exo/left_j1/valves')
        diagnostics = graph.publisher(DiagnosticArray, '/diagnostics')
        for publisher in (effort, valves, diagnostics):
            graph.wait_matched(publisher)
        for i in range(10):
            effort.publish(Float64(data=i / 7.0))
            valves.publish(UInt8MultiArray(data=[i % 4, 3 - i % 4]))
            status = DiagnosticStatus(level=DiagnosticStatus.WARN, name='left_j1',
                                      message='tick {}'.format(i),
                                      values=[KeyValue(key='p_a', value=str(i))])
            diagnostics.publish(DiagnosticArray(status=[status]))
        spin_until(graph.executor, lambda: sum(recorder.message_counts.values()) == 71, 10,
                   '71 messages')
        hashes = {topic: str(graph.node.get_publishers_info_by_topic(topic)[0].topic_type_hash)
                  for topic in ('/joint_states', '/exo/left_j1/effort', '/diagnostics')}
        recorder.close()
        recorder.close()
        assert recorder.message_counts == {
            '/exo/mode': 1, '/joint_states': 20, '/exo/left_j1/pressure_a': 20,
            '/exo/left_j1/effort': 10, '/exo/left_j1/valves': 10, '/diagnostics': 10}
    finally:
        graph.close()
        recorder.destroy_node()

    for found in (read_rosbags(bag)[0], read_mcap_ros2(bag)):
        assert set(found) == set(recorder.message_counts)
        assert found['/exo/mode'][0].data == 'patient_in_charge'
        assert [list(m.name) for m in found['/joint_states']] == [JOINTS] * 20
        assert [list(m.position) for m in found['/joint_states']] == [
            [0.01 * i] * 12 for i in range(20)]
        assert [list(m.effort) for m in found['/joint_states']] == [
            [float(i)] * 12 for i in range(20)]
        assert values_of(found['/exo/left_j1/pressure_a'], 'fluid_pressure') == [
            100e3 + 1000 * i for i in range(20)]
        assert values_of(found['/exo/left_j1/effort'], 'data') == [i / 7.0 for i in range(10)]
        assert [[int(v) for v in m.data] for m in found['/exo/left_j1/valves']] == [
            [i % 4, 3 - i % 4] for i in range(10)]
        assert [m.status[0].message for m in found['/diagnostics']] == [
            'tick {}'.format(i) for i in range(10)]
        assert [m.status[0].values[0].value for m in found['/diagnostics']] == [
            str(i) for i in range(10)]
    meta = bag_metadata.read_metadata(bag)
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert {name: t['message_count'] for name, t in topics.items()} == recorder.message_counts
    assert meta['message_count'] == 71
    for topic, type_hash in hashes.items():
        assert topics[topic]['topic_metadata']['type_description_hash'] == type_hash
    offered = {name: t['topic_metadata']['offered_qos_profiles'][0]
               for name, t in topics.items()}
    assert offered['/exo/mode']['durability'] == 'transient_local'
    assert offered['/exo/left_j1/pressure_a']['reliability'] == 'best_effort'
    assert offered['/joint_states']['reliability'] == 'reliable'


def test_burst_of_joint_states_is_recorded_without_drops(ros_context, tmp_path):
    from exo_pneumatic.bag.record_node import Recorder
    from sensor_msgs.msg import JointState

    n = 4000
    bag = str(tmp_path / 'burst')
    recorder = Recorder(context=ros_context, output=bag, discovery_period_s=0.05)
    graph = Graph(ros_context, recorder)
    try:
        publisher = graph.publisher(JointState, '/joint_states', depth=n)
        graph.wait_matched(publisher)
        start = time.monotonic()
        for i in range(n):
            publisher.publish(JointState(name=JOINTS, position=[float(i)] * 12,
                                         velocity=[0.5] * 12, effort=[-float(i)] * 12))
            if i % 20 == 0:
                graph.executor.spin_once(timeout_sec=0)
        spin_until(graph.executor, lambda: recorder.message_counts.get('/joint_states') == n,
                   20, '{} recorded messages'.format(n))
        rate = n / (time.monotonic() - start)
        recorder.close()
    finally:
        graph.close()
        recorder.destroy_node()
    recorded = read_rosbags(bag)[0]['/joint_states']
    assert len(recorded) == n  # sent == recorded: nothing dropped
    assert [m.position[0] for m in recorded] == [float(i) for i in range(n)]
    assert rate > 1000, 'publish + record only {:.0f} msgs/s'.format(rate)


# -- the `record` executable in a subprocess --------------------------------------------------
def start_recorder(bag, *parameters):
    command = [sys.executable, '-m', 'exo_pneumatic', 'record', '--ros-args',
               '-p', 'output:={}'.format(bag), '-p', 'discovery_period_s:=0.05']
    for parameter in parameters:
        command += ['-p', parameter]
    env = dict(os.environ)
    return subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def wait_for_path(path, proc, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if proc.poll() is not None:
            pytest.fail('recorder exited early: {}'.format(proc.stdout.read().decode()))
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail('no {} after {} s'.format(path, timeout_s))
        time.sleep(0.05)


def publish_and_ack(graph, publishers, n):
    from rclpy.duration import Duration
    for i in range(n):
        for publisher, make in publishers:
            publisher.publish(make(i))
    for publisher, _ in publishers:
        assert publisher.wait_for_all_acked(Duration(seconds=10))


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.slow
def test_record_subprocess_finalises_on_signal(ros_context, tmp_path, signum):
    from sensor_msgs.msg import FluidPressure
    from sensor_msgs.msg import JointState

    bag = str(tmp_path / 'signalled')
    proc = start_recorder(bag)
    graph = Graph(ros_context)
    try:
        wait_for_path(bag, proc)
        joints = graph.publisher(JointState, '/joint_states', depth=1000)
        pressure = graph.publisher(FluidPressure, '/exo/right_j3/pressure_b', depth=1000)
        graph.wait_matched(joints, 20)
        graph.wait_matched(pressure, 20)
        publish_and_ack(graph, [
            (joints, lambda i: JointState(name=JOINTS, position=[i * 1e-3] * 12)),
            (pressure, lambda i: FluidPressure(fluid_pressure=50e3 + i)),
        ], 500)
        proc.send_signal(signum)
        output = proc.communicate(timeout=20)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        graph.close()
    assert proc.returncode == 0, output
    assert os.path.exists(os.path.join(bag, 'metadata.yaml')), output
    assert has_summary(os.path.join(bag, 'signalled_0.mcap'))
    found, _ = read_rosbags(bag)
    assert [m.position[0] for m in found['/joint_states']] == [i * 1e-3 for i in range(500)]
    assert values_of(found['/exo/right_j3/pressure_b'], 'fluid_pressure') == [
        50e3 + i for i in range(500)]
    meta = bag_metadata.read_metadata(bag)
    assert meta['message_count'] == 1000
    # the executable records its own setup and keeps the wall clock
    custom = meta['custom_data']
    assert custom['time_base'] == 'wall'
    setup = json.loads(custom['setup'])
    assert setup['program'] == 'record'
    assert setup['argv'][:3] == ['--ros-args', '-p', 'output:={}'.format(bag)]
    assert setup['params_files'] == [] and setup['package']['version'] == '0.1.0'
    assert setup['recorder_parameters']['output'] == bag
    assert setup['recorder_parameters']['use_sim_time'] is False


@pytest.mark.slow
def test_hard_killed_recorder_is_recovered(ros_context, tmp_path):
    from std_msgs.msg import Float64

    bag = str(tmp_path / 'killed')
    proc = start_recorder(bag, 'chunk_size_bytes:=2048', 'chunk_max_age_s:=0.2',
                          "topics:=['/exo/*']")
    graph = Graph(ros_context)
    path = os.path.join(bag, 'killed_0.mcap')
    try:
        wait_for_path(path, proc)
        effort = graph.publisher(Float64, '/exo/left_j2/effort', depth=1000)
        graph.wait_matched(effort, 20)
        publish_and_ack(graph, [(effort, lambda i: Float64(data=i * 0.5))], 600)
        # The flush timer writes the last chunk within chunk_max_age_s: wait for the file to
        # stop growing, then kill without any chance to finalise.
        deadline = time.monotonic() + 10
        size, stable_since = -1, time.monotonic()
        while time.monotonic() - stable_since < 1.0 and time.monotonic() < deadline:
            if os.path.getsize(path) != size:
                size, stable_since = os.path.getsize(path), time.monotonic()
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        graph.close()
    assert not os.path.exists(os.path.join(bag, 'metadata.yaml'))
    assert not has_summary(path)
    # The dead recorder's lock file stays, not held: the bag is recoverable.
    from exo_pneumatic.bag import lock as bag_lock
    assert bag_lock.probe(bag) == dict(bag_lock.probe(bag), pid=proc.pid, held=False)
    result = recover(bag)
    assert result['repaired'] == ['killed_0.mcap']
    assert result['stale_lock']['pid'] == proc.pid
    assert sorted(os.listdir(bag)) == ['killed_0.mcap', 'metadata.yaml']
    found, _ = read_rosbags(bag)
    got = values_of(found['/exo/left_j2/effort'], 'data')
    assert got == [i * 0.5 for i in range(600)][:len(got)]
    assert len(got) == 600  # every chunk had been flushed before the kill
    assert bag_metadata.read_metadata(bag)['message_count'] == 600


@pytest.mark.parametrize('overrides, match', [
    ({'compresion': 'zstd'}, 'unknown Recorder parameter'),
    ({'compression': 'gzip'}, 'compression'),
    ({'discovery_period_s': 0.0}, 'discovery_period_s'),
    ({'queue_depth': 0}, 'queue_depth'),
    ({'topics': ['re:(']}, 'invalid regex'),
])
def test_recorder_rejects_invalid_parameters(ros_context, tmp_path, overrides, match):
    from exo_pneumatic.bag.record_node import Recorder
    bag = tmp_path / 'never'
    with pytest.raises(ValueError, match=match):
        Recorder(context=ros_context, output=str(bag), **overrides)
    assert not bag.exists()


def test_topic_patterns():
    from exo_pneumatic.bag.record_node import compile_patterns
    match = compile_patterns(['/joint_states', '/exo/*', 're:/diag(nostics)?', 'plain'])
    assert match('/joint_states') and match('/exo/mode') and match('/exo/left_j5/pressure_a')
    assert match('/diagnostics') and match('/diag') and match('/plain')
    assert not match('/joint_states_raw') and not match('/exo') and not match('/diagnostics2')
    assert not match('/rosout')


def test_context_shutdown_finalises_the_bag(ros_context, tmp_path):
    from exo_pneumatic.bag.record_node import Recorder
    bag = tmp_path / 'shutdown'
    recorder = Recorder(context=ros_context, output=str(bag))
    assert not (bag / 'metadata.yaml').exists()
    rclpy.try_shutdown(context=ros_context)
    assert has_summary(str(bag / 'shutdown_0.mcap'))
    assert bag_metadata.read_metadata(str(bag))['message_count'] == 0
    recorder.destroy_node()


# -- a live recording is never recovered; every stop signal finalises ---------------------------
def read_mcap_count(path):
    """Return the number of messages mcap's seeking reader finds in one finalised file."""
    with open(path, 'rb') as stream:
        reader = mcap_reader.make_reader(stream, validate_crcs=True)
        assert reader.get_summary() is not None
        return sum(1 for _ in reader.iter_messages())


@pytest.mark.slow
def test_recover_refuses_a_bag_that_is_being_recorded(ros_context, tmp_path, capfd):
    from exo_pneumatic.bag import cli as bag_cli
    from std_msgs.msg import Float64

    bag = str(tmp_path / 'live')
    graph = Graph(ros_context)  # first: a failure here must not orphan the recorder
    proc = start_recorder(bag, 'chunk_size_bytes:=2048', 'chunk_max_age_s:=0.2',
                          "topics:=['/exo/*']")
    path = os.path.join(bag, 'live_0.mcap')
    sent = []

    def publish(effort):
        effort.publish(Float64(data=float(len(sent))))
        sent.append(float(len(sent)))

    try:
        wait_for_path(path, proc)
        effort = graph.publisher(Float64, '/exo/left_j2/effort', depth=5000)
        graph.wait_matched(effort, 20)
        for _ in range(300):
            publish(effort)
        from rclpy.duration import Duration
        assert effort.wait_for_all_acked(Duration(seconds=10))
        inode = os.stat(path).st_ino
        with open(path, 'rb') as stream:
            before = stream.read()
        recovering = subprocess.Popen(
            [sys.executable, '-m', 'exo_pneumatic', 'bag', 'recover', bag],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while True:  # the publisher stays live while `bag recover` runs
            publish(effort)
            try:
                out, err = recovering.communicate(timeout=0.005)
                break
            except subprocess.TimeoutExpired:
                if time.monotonic() > deadline:
                    recovering.kill()
                    pytest.fail('bag recover did not return within 60 s')
        assert recovering.returncode == 2, out + err
        assert 'being recorded' in err and 'PID {}'.format(proc.pid) in err, err
        assert 'recovered' not in out
        assert os.stat(path).st_ino == inode  # not replaced
        with open(path, 'rb') as stream:
            assert stream.read(len(before)) == before  # not rewritten, only appended to
        assert sorted(os.listdir(bag)) == ['live_0.mcap', 'recording.lock']
        # `bag info` says the bag is live, and does not send the operator to `bag recover`.
        assert bag_cli.main(['info', bag]) == 2
        err = capfd.readouterr().err
        assert 'being recorded by PID {}'.format(proc.pid) in err and 'run `bag' not in err
        for _ in range(200):
            publish(effort)
        assert effort.wait_for_all_acked(Duration(seconds=10))
        proc.send_signal(signal.SIGINT)
        output = proc.communicate(timeout=20)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        graph.close()
    assert proc.returncode == 0, output
    assert sorted(os.listdir(bag)) == ['live_0.mcap', 'metadata.yaml']  # the lock is gone
    assert read_mcap_count(path) == len(sent) == bag_metadata.read_metadata(bag)[
        'message_count']
    assert values_of(read_rosbags(bag)[0]['/exo/left_j2/effort'], 'data') == sent


@pytest.mark.parametrize('signals, n', [
    ([signal.SIGHUP], 2000), ([signal.SIGINT, signal.SIGINT], 2000),
    ([signal.SIGTERM, signal.SIGHUP], 2000), ([signal.SIGINT, 'until exit'], 200)],
    ids=['SIGHUP', 'SIGINT-SIGINT', 'SIGTERM-SIGHUP', 'SIGINT-every-10ms'])
@pytest.mark.slow
def test_record_finalises_on_hangup_and_on_a_second_signal(ros_context, tmp_path, signals, n):
    # 'until exit': Ctrl-C hammered every 10 ms, through finalisation and the interpreter's
    # exit (where Python resets its handlers to the default action).
    from sensor_msgs.msg import JointState

    bag = str(tmp_path / 'hup')
    graph = Graph(ros_context)
    proc = start_recorder(bag, "topics:=['/joint_states']")
    try:
        wait_for_path(os.path.join(bag, 'hup_0.mcap'), proc)
        if n:
            joints = graph.publisher(JointState, '/joint_states', depth=n)
            graph.wait_matched(joints, 20)
            publish_and_ack(graph, [
                (joints, lambda i: JointState(name=JOINTS, position=[i * 1e-3] * 12)),
            ], n)
        start = time.monotonic()
        proc.send_signal(signals[0])
        for signum in signals[1:]:
            if signum == 'until exit':
                deadline = time.monotonic() + 20
                while proc.poll() is None and time.monotonic() < deadline:
                    proc.send_signal(signal.SIGINT)
                    try:
                        proc.wait(timeout=0.01)
                    except subprocess.TimeoutExpired:
                        pass
            else:
                time.sleep(0.03)  # the operator's second key press, during finalisation
                proc.send_signal(signum)
        output = proc.communicate(timeout=20)[0].decode()
        elapsed_s = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        graph.close()
    assert proc.returncode == 0, output
    assert 'Traceback' not in output, output
    assert sorted(os.listdir(bag)) == ['hup_0.mcap', 'metadata.yaml'], output
    assert read_mcap_count(os.path.join(bag, 'hup_0.mcap')) == n
    assert bag_metadata.read_metadata(bag)['message_count'] == n
    assert [m.position[0] for m in read_rosbags(bag)[0].get('/joint_states', [])] == [
        i * 1e-3 for i in range(n)]
    print('finalised {} messages, exit {:.3f} s after {}'.format(
        n, elapsed_s, '+'.join(str(s) if isinstance(s, str) else signal.Signals(s).name
                               for s in signals)))


@pytest.mark.slow
def test_record_finalises_when_its_terminal_is_closed(ros_context, tmp_path):
    from std_msgs.msg import Float64

    bag = str(tmp_path / 'tty')
    graph = Graph(ros_context)
    master, slave = os.openpty()
    # The recorder becomes a session leader with the pty as controlling terminal, as a shell
    # in a terminal window is: closing the master hangs it up (SIGHUP, then EIO on writes).
    wrapper = ('import fcntl, os, sys, termios; os.setsid(); '
               'fcntl.ioctl(0, termios.TIOCSCTTY, 0); os.execv(sys.executable, sys.argv[1:])')
    proc = subprocess.Popen(
        [sys.executable, '-c', wrapper, sys.executable, '-m', 'exo_pneumatic', 'record',
         '--ros-args', '-p', 'output:={}'.format(bag), '-p', 'discovery_period_s:=0.05',
         '-p', "topics:=['/exo/*']"], stdin=slave, stdout=slave, stderr=slave)
    os.close(slave)
    try:
        wait_for_path(os.path.join(bag, 'tty_0.mcap'), proc)
        effort = graph.publisher(Float64, '/exo/left_j5/effort', depth=1000)
        graph.wait_matched(effort, 20)
        publish_and_ack(graph, [(effort, lambda i: Float64(data=i * 0.25))], 1000)
        os.set_blocking(master, False)
        try:
            os.read(master, 1 << 16)  # the log lines so far
        except OSError:
            pass
        start = time.monotonic()
        os.close(master)
        proc.wait(timeout=20)
        elapsed_s = time.monotonic() - start
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        graph.close()
    assert proc.returncode == 0
    assert sorted(os.listdir(bag)) == ['metadata.yaml', 'tty_0.mcap']
    assert read_mcap_count(os.path.join(bag, 'tty_0.mcap')) == 1000
    assert values_of(read_rosbags(bag)[0]['/exo/left_j5/effort'], 'data') == [
        i * 0.25 for i in range(1000)]
    print('terminal closed: finalised 1000 messages, exit {:.3f} s'.format(elapsed_s))


@pytest.mark.slow
def test_record_help_prints_usage_and_touches_nothing(tmp_path):
    for flag in ('--help', '-h'):
        try:
            done = subprocess.run(
                [sys.executable, '-m', 'exo_pneumatic', 'record', flag], cwd=str(tmp_path),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail('record {} did not exit within 30 s (it recorded?)'.format(flag))
        assert done.returncode == 0, done.stderr
        assert done.stdout.startswith('usage: record'), done.stdout
        for text in ('--ros-args', 'output', 'topics', 'compression', 'max_bag_size_bytes',
                     'example'):
            assert text in done.stdout, text
        assert os.listdir(tmp_path) == [], os.listdir(tmp_path)


def test_record_help_does_not_initialise_ros(monkeypatch, capsys, tmp_path):
    from exo_pneumatic.bag import record_node

    def refuse(*args, **kwargs):
        raise AssertionError('rclpy.init called for --help')

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(rclpy, 'init', refuse)
    assert record_node.main(['record', '--help']) == 0
    assert 'usage: record' in capsys.readouterr().out
    assert record_node.main(['record', 'stray_argument']) == 2
    assert 'stray_argument' in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


# -- the time base --------------------------------------------------------------------------------


def clock_message(time_s):
    """Return a ``rosgraph_msgs/Clock`` at ``time_s``."""
    from rosgraph_msgs.msg import Clock
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = int(time_s), int(round((time_s % 1.0) * 1e9))
    return msg


@pytest.mark.parametrize('use_sim_time', [True, False], ids=['sim-time', 'wall-clock'])
def test_log_times_are_the_clock_of_the_graph(ros_context, tmp_path, use_sim_time):
    from exo_pneumatic.bag.record_node import Recorder
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    bag = str(tmp_path / 'timed')
    graph = Graph(ros_context)
    clock = graph.publisher(Clock, '/clock', depth=1000)
    effort = graph.publisher(Float64, '/exo/right_j5/effort', depth=1000)
    recorder = Recorder(context=ros_context, output=bag, discovery_period_s=0.05,
                        use_sim_time=use_sim_time)
    graph.executor.add_node(recorder)
    before_ns = time.time_ns()
    try:
        graph.wait_matched(effort)
        if use_sim_time:
            graph.wait_matched(clock)
        # a message before the first tick, then ticks of a simulation slower than real time
        effort.publish(Float64(data=-1.0))
        spin_until(graph.executor, lambda: recorder.message_counts.get(
            '/exo/right_j5/effort') == 1, 10.0, 'the first message')
        for k in range(50):
            clock.publish(clock_message(100.0 + 0.005 * k))
            effort.publish(Float64(data=float(k)))
            spin_until(graph.executor, lambda: recorder.message_counts.get(
                '/exo/right_j5/effort') == k + 2, 10.0, 'message {}'.format(k))
    finally:
        recorder.close()
        after_ns = time.time_ns()
        graph.executor.remove_node(recorder)
        recorder.destroy_node()
        graph.close()
    times = {}
    with open(os.path.join(bag, 'timed_0.mcap'), 'rb') as stream:
        for _, channel, message in mcap_reader.make_reader(stream).iter_messages():
            times.setdefault(channel.topic, []).append(message.log_time)
    meta = bag_metadata.read_metadata(bag)
    if use_sim_time:
        # each message stamped with the last tick received before it; 0 before the first
        assert times['/exo/right_j5/effort'] == [0] + [
            100 * 10 ** 9 + 5000000 * k for k in range(50)]
        assert meta['custom_data']['time_base'] == 'simulated'
        assert recorder.clock_messages == 50
        assert '/clock' not in times  # the recorder's own subscription records nothing
    else:
        assert all(before_ns <= t <= after_ns for t in times['/exo/right_j5/effort'])
        assert meta['custom_data']['time_base'] == 'wall'
    assert json.loads(meta['custom_data']['setup'])['recorder_parameters'][
        'use_sim_time'] is use_sim_time


def test_sim_time_without_a_clock_is_named(ros_context, tmp_path):
    from exo_pneumatic.bag import cli as bag_cli
    from exo_pneumatic.bag.record_node import Recorder
    from std_msgs.msg import Float64

    bag = str(tmp_path / 'clockless')
    graph = Graph(ros_context)
    effort = graph.publisher(Float64, '/exo/right_j5/effort', depth=100)
    recorder = Recorder(context=ros_context, output=bag, discovery_period_s=0.05,
                        use_sim_time=True)
    graph.executor.add_node(recorder)
    try:
        graph.wait_matched(effort)
        for k in range(5):
            effort.publish(Float64(data=float(k)))
        spin_until(graph.executor, lambda: recorder.message_counts.get(
            '/exo/right_j5/effort') == 5, 10.0, 'five messages')
    finally:
        recorder.close()
        graph.executor.remove_node(recorder)
        recorder.destroy_node()
        graph.close()
    assert bag_cli.main(['export', bag, '--topic', '/exo/right_j5/effort', '--csv',
                         str(tmp_path / 'x.csv')]) == 2
    assert not os.path.exists(tmp_path / 'x.csv')
    assert 'has no clock' in bag_cli.info_text(bag)
