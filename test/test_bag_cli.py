"""
The ``bag`` tool (info / export / plot / recover) on our bags and on rosbags-written ones.

Bags are filled with messages serialized by rosbags' CDR serializer, so the tool's decoding
(rclpy) is checked against an independent encoder.
"""

import builtins
import csv
import errno
import io
import os
import shutil

from exo_pneumatic.bag import cli as bag_cli
from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.writer import BagWriter
import numpy as np
import pytest

rosbags_typesys = pytest.importorskip('rosbags.typesys')
rosbags_rosbag2 = pytest.importorskip('rosbags.rosbag2')
pytest.importorskip('rclpy')

TYPESTORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
T0_NS = 1_750_000_000_000_000_000
JOINTS = ['left_j5', 'right_j5']
N = 30


def _msg(type_name, **fields):
    return TYPESTORE.types[type_name](**fields)


def _header(i):
    stamp = _msg('builtin_interfaces/msg/Time', sec=i, nanosec=0)
    return _msg('std_msgs/msg/Header', stamp=stamp, frame_id='')


def joint_state(i):
    return _msg('sensor_msgs/msg/JointState', header=_header(i), name=JOINTS,
                position=np.array([0.1 * i, -0.05 * i]), velocity=np.array([1.0, -1.0]),
                effort=np.array([2.0 * i, 3.0]))


def pressure(i, offset):
    return _msg('sensor_msgs/msg/FluidPressure', header=_header(i),
                fluid_pressure=offset + 250.0 * i, variance=0.0)


def float64(value):
    return _msg('std_msgs/msg/Float64', data=value)


def diagnostics(i):
    status = _msg('diagnostic_msgs/msg/DiagnosticStatus', level=0, name='left_j5',
                  message='ok {}'.format(i), hardware_id='',
                  values=[_msg('diagnostic_msgs/msg/KeyValue', key='k', value=str(i))])
    return _msg('diagnostic_msgs/msg/DiagnosticArray', header=_header(i), status=[status])


STREAMS = [
    ('/joint_states', 'sensor_msgs/msg/JointState', joint_state),
    ('/exo/left_j5/pressure_a', 'sensor_msgs/msg/FluidPressure', lambda i: pressure(i, 300e3)),
    ('/exo/left_j5/pressure_b', 'sensor_msgs/msg/FluidPressure', lambda i: pressure(i, 60e3)),
    ('/exo/left_j5/effort', 'std_msgs/msg/Float64', lambda i: float64(0.25 * i)),
    ('/exo/left_j5/stiffness', 'std_msgs/msg/Float64', lambda i: float64(2.5 + i)),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', diagnostics),
]


def time_of(i, k):
    return T0_NS + i * 10_000_000 + k


@pytest.fixture
def bag(tmp_path):
    """Return a bag of N messages per stream written with BagWriter."""
    path = str(tmp_path / 'session')
    qos = bag_metadata.qos_yaml([{
        'history': 'unknown', 'depth': 0, 'reliability': 'reliable', 'durability': 'volatile',
        'deadline': 0, 'lifespan': 0, 'liveliness': 'automatic',
        'liveliness_lease_duration': 0, 'avoid_ros_namespace_conventions': False}])
    with BagWriter(path, chunk_size_bytes=2048) as writer:
        for topic, type_name, _ in STREAMS:
            writer.add_topic(topic, type_name, qos)
        for i in range(N):
            for k, (topic, type_name, make) in enumerate(STREAMS):
                writer.write(topic, TYPESTORE.serialize_cdr(make(i), type_name), time_of(i, k))
    return path


def run(capsys, *argv):
    status = bag_cli.main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def read_csv(path):
    with open(path, newline='', encoding='utf-8') as stream:
        return list(csv.DictReader(stream))


def test_info_lists_topics_counts_types_and_duration(bag, capsys):
    status, out, err = run(capsys, 'info', bag)
    assert status == 0, err
    assert 'Files:             session_0.mcap' in out
    assert 'Storage id:        mcap' in out
    assert 'ROS Distro:        jazzy' in out
    duration_s = (time_of(N - 1, len(STREAMS) - 1) - T0_NS) / 1e9
    assert 'Duration:          {:.9f}s'.format(duration_s) in out
    assert '({}.{:09d})'.format(T0_NS // 10 ** 9, T0_NS % 10 ** 9) in out
    assert 'Messages:          {}'.format(N * len(STREAMS)) in out
    for topic, type_name, _ in STREAMS:
        line = [x for x in out.splitlines() if 'Topic: {} '.format(topic) in x]
        assert len(line) == 1, out
        assert '| Type: {} | Count: {} | Serialization Format: cdr'.format(
            type_name, N) in line[0]


def test_export_joint_states_csv_per_joint_columns(bag, capsys, tmp_path):
    out_csv = str(tmp_path / 'joints.csv')
    status, out, err = run(capsys, 'export', bag, '--topic', '/joint_states', '--csv', out_csv)
    assert status == 0, err
    rows = read_csv(out_csv)
    assert len(rows) == N
    assert list(rows[0])[:2] == ['log_time_ns', 'time_s']
    for i, row in enumerate(rows):
        assert int(row['log_time_ns']) == time_of(i, 0)
        assert float(row['time_s']) == pytest.approx(i * 0.01, abs=1e-9)
        assert float(row['position.left_j5']) == 0.1 * i
        assert float(row['position.right_j5']) == -0.05 * i
        assert float(row['velocity.right_j5']) == -1.0
        assert float(row['effort.left_j5']) == 2.0 * i
        assert int(row['header.stamp.sec']) == i
    assert not any(key.startswith('name') for key in rows[0])


def test_export_nested_arrays_and_scalars(bag, capsys, tmp_path):
    out_csv = str(tmp_path / 'diag.csv')
    assert run(capsys, 'export', bag, '--topic', '/diagnostics', '--csv', out_csv)[0] == 0
    rows = read_csv(out_csv)
    assert [r['status[0].message'] for r in rows] == ['ok {}'.format(i) for i in range(N)]
    assert [r['status[0].values[0].value'] for r in rows] == [str(i) for i in range(N)]
    assert rows[0]['status[0].level'] == '0'
    out_csv = str(tmp_path / 'pa.csv')
    assert run(capsys, 'export', bag, '--topic', '/exo/left_j5/pressure_a',
               '--csv', out_csv)[0] == 0
    assert [float(r['fluid_pressure']) for r in read_csv(out_csv)] == [
        300e3 + 250.0 * i for i in range(N)]


def test_plot_writes_pngs_of_what_exists(bag, capsys, tmp_path):
    pytest.importorskip('matplotlib')
    out_dir = tmp_path / 'plots'
    status, out, err = run(capsys, 'plot', bag, '--out', str(out_dir))
    assert status == 0, err
    names = sorted(os.listdir(out_dir))
    assert names == ['effort.png', 'joint_efforts.png', 'joint_positions.png',
                     'pressures.png', 'stiffness.png']
    for name in names:
        with open(out_dir / name, 'rb') as stream:
            assert stream.read(8) == b'\x89PNG\r\n\x1a\n'
        assert str(out_dir / name) in out


def test_plot_without_matplotlib_says_so(bag, capsys, tmp_path, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, 'matplotlib', None)
    status, _, err = run(capsys, 'plot', bag, '--out', str(tmp_path / 'p'))
    assert status == 2
    assert 'matplotlib' in err


@pytest.mark.parametrize('argv, message', [
    (['info', '/nonexistent/bag'], 'does not exist'),
    (['export', '{bag}', '--topic', '/nope', '--csv', '{tmp}/x.csv'], '/nope'),
    (['plot', '{empty}', '--out', '{tmp}/p'], 'no .mcap file'),
    (['recover', '/nonexistent/bag'], 'does not exist'),
])
def test_errors_go_to_stderr_with_status_2(bag, capsys, tmp_path, argv, message):
    (tmp_path / 'empty').mkdir()
    argv = [a.format(bag=bag, tmp=tmp_path, empty=tmp_path / 'empty') for a in argv]
    status, out, err = run(capsys, *argv)
    assert status == 2
    assert message in err
    assert out == ''


def test_usage_error_is_status_2(capsys):
    assert run(capsys, 'export', '/tmp')[0] == 2
    assert run(capsys)[0] == 2


def test_recover_command_on_a_killed_file(bag, capsys, tmp_path):
    killed = tmp_path / 'killed'
    shutil.copytree(bag, killed)
    os.remove(killed / 'metadata.yaml')
    path = killed / 'session_0.mcap'
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        last = make_reader(stream).get_summary().chunk_indexes[-1]
    with open(path, 'r+b') as stream:  # the summary and half the last chunk are gone
        stream.truncate(last.chunk_start_offset + last.chunk_length // 2)
    status, _, err = run(capsys, 'info', str(killed))
    assert status == 2 and 'recover' in err
    status, out, err = run(capsys, 'recover', str(killed))
    assert status == 0, err
    assert 'rewrote session_0.mcap' in out
    status, out, err = run(capsys, 'info', str(killed))
    assert status == 0, err
    count = bag_metadata.read_metadata(str(killed))['message_count']
    assert 0 < count < N * len(STREAMS)
    assert 'Messages:          {}'.format(count) in out


def test_rosbags_written_bag_is_read(tmp_path, capsys):
    """A bag written by rosbags' rosbag2 writer (version 9, mcap storage)."""
    path = tmp_path / 'theirs'
    writer = rosbags_rosbag2.Writer(path, version=9,
                                    storage_plugin=rosbags_rosbag2.StoragePlugin.MCAP)
    with writer:
        joints = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState',
                                       typestore=TYPESTORE)
        effort = writer.add_connection('/exo/left_j5/effort', 'std_msgs/msg/Float64',
                                       typestore=TYPESTORE)
        for i in range(N):
            writer.write(joints, time_of(i, 0), TYPESTORE.serialize_cdr(
                joint_state(i), 'sensor_msgs/msg/JointState'))
            writer.write(effort, time_of(i, 1), TYPESTORE.serialize_cdr(
                float64(0.25 * i), 'std_msgs/msg/Float64'))
    assert bag_metadata.read_metadata(str(path))['version'] == 9
    status, out, err = run(capsys, 'info', str(path))
    assert status == 0, err
    assert 'Messages:          {}'.format(2 * N) in out
    assert '| Type: sensor_msgs/msg/JointState | Count: {} |'.format(N) in out
    out_csv = str(tmp_path / 'theirs.csv')
    assert run(capsys, 'export', str(path), '--topic', '/joint_states', '--csv',
               out_csv)[0] == 0
    assert [float(r['position.right_j5']) for r in read_csv(out_csv)] == [
        -0.05 * i for i in range(N)]
    out_csv = str(tmp_path / 'effort.csv')
    assert run(capsys, 'export', str(path), '--topic', '/exo/left_j5/effort', '--csv',
               out_csv)[0] == 0
    assert [float(r['data']) for r in read_csv(out_csv)] == [0.25 * i for i in range(N)]


def test_split_bag_by_rosbag2_layout_without_metadata(tmp_path, capsys):
    """Split files are read in index order; without metadata.yaml the *.mcap files are used."""
    path = str(tmp_path / 'split')
    with BagWriter(path, max_bag_duration_s=0.1) as writer:
        writer.add_topic('/exo/left_j5/effort', 'std_msgs/msg/Float64')
        for i in range(N):
            writer.write('/exo/left_j5/effort', TYPESTORE.serialize_cdr(
                float64(float(i)), 'std_msgs/msg/Float64'), time_of(i, 0))
    files = bag_metadata.read_metadata(path)['relative_file_paths']
    assert len(files) == 3
    os.remove(os.path.join(path, 'metadata.yaml'))
    out_csv = str(tmp_path / 'e.csv')
    assert run(capsys, 'export', path, '--topic', '/exo/left_j5/effort', '--csv',
               out_csv)[0] == 0
    assert [float(r['data']) for r in read_csv(out_csv)] == [float(i) for i in range(N)]


# -- recover rewrites only a damaged MCAP file, never one it could not read --------------------
def snapshot(directory):
    """Return {name: bytes} of every file in ``directory``."""
    return {name: (directory / name).read_bytes() for name in sorted(os.listdir(directory))}


def killed_copy(bag, tmp_path):
    """Return a copy of ``bag`` as a hard kill leaves it: no summary, no metadata.yaml."""
    killed = tmp_path / 'killed'
    shutil.copytree(bag, killed)
    os.remove(killed / 'metadata.yaml')
    path = killed / 'session_0.mcap'
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        last = make_reader(stream).get_summary().chunk_indexes[-1]
    with open(path, 'r+b') as stream:
        stream.truncate(last.chunk_start_offset + last.chunk_length // 2)
    return killed


class FailingFile(io.FileIO):
    """A file whose reads fail with ``error`` from byte ``offset`` on (a failing disk)."""

    def __init__(self, path, error, offset):
        super().__init__(path, 'rb')
        self.error = error
        self.offset = offset

    def readinto(self, buffer):
        if self.tell() + len(buffer) > self.offset:
            raise OSError(self.error, os.strerror(self.error), self.name)
        return super().readinto(buffer)


def fail_reads(monkeypatch, path, error, offset=0):
    """Make every ``open(path, 'rb')`` of this process fail like a disk or a permission."""
    real_open = builtins.open
    path = os.path.abspath(path)

    def fake_open(file, mode='r', *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and os.path.abspath(file) == path \
                and mode == 'rb':
            if error == errno.EACCES:
                raise PermissionError(error, os.strerror(error), str(file))
            return io.BufferedReader(FailingFile(path, error, offset), buffer_size=512)
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, 'open', fake_open)


@pytest.mark.parametrize('damaged', [False, True], ids=['intact', 'killed'])
def test_recover_does_not_rewrite_a_file_it_cannot_read(bag, capsys, tmp_path, monkeypatch,
                                                        damaged):
    from pathlib import Path
    bag = killed_copy(bag, tmp_path) if damaged else Path(bag)
    before = snapshot(bag)
    size = os.path.getsize(bag / 'session_0.mcap')
    fail_reads(monkeypatch, bag / 'session_0.mcap', errno.EIO, offset=size // 2)
    status, out, err = run(capsys, 'recover', str(bag))
    monkeypatch.undo()
    assert snapshot(bag) == before  # no temporary file left, no byte changed
    assert status == 2, out
    assert 'cannot read' in err and 'session_0.mcap' in err and 'Input/output error' in err
    assert 'nothing was rewritten' in err
    assert out == ''


@pytest.mark.parametrize('damaged', [False, True], ids=['intact', 'killed'])
def test_recover_reports_a_permission_error_as_such(bag, capsys, tmp_path, monkeypatch,
                                                    damaged):
    from pathlib import Path
    bag = killed_copy(bag, tmp_path) if damaged else Path(bag)
    before = snapshot(bag)
    fail_reads(monkeypatch, bag / 'session_0.mcap', errno.EACCES)
    status, out, err = run(capsys, 'recover', str(bag))
    monkeypatch.undo()
    assert snapshot(bag) == before
    assert status == 2, out
    assert 'cannot read' in err and 'Permission denied' in err and 'session_0.mcap' in err
    assert 'nothing was rewritten' in err


def test_recover_reports_a_listed_file_that_is_missing(tmp_path, capsys):
    path = tmp_path / 'split'
    with BagWriter(str(path), max_bag_duration_s=0.1) as writer:
        writer.add_topic('/exo/left_j5/effort', 'std_msgs/msg/Float64')
        for i in range(N):
            writer.write('/exo/left_j5/effort', TYPESTORE.serialize_cdr(
                float64(float(i)), 'std_msgs/msg/Float64'), time_of(i, 0))
    os.remove(path / 'split_1.mcap')
    before = snapshot(path)
    status, out, err = run(capsys, 'recover', str(path))
    assert status == 2, out
    assert 'split_1.mcap' in err and 'missing' in err
    assert snapshot(path) == before  # metadata.yaml still lists the file


def test_recover_refuses_a_file_that_is_not_mcap(tmp_path, capsys):
    path = tmp_path / 'notes'
    path.mkdir()
    (path / 'notes_0.mcap').write_bytes(b'not an mcap file, a lab notebook\n' * 10)
    before = snapshot(path)
    status, out, err = run(capsys, 'recover', str(path))
    assert status == 2, out
    assert 'notes_0.mcap' in err and 'not an MCAP file' in err
    assert snapshot(path) == before


@pytest.mark.parametrize('fault', ['no_summary', 'drops_messages', 'raises'])
def test_recover_verifies_the_rewrite_before_replacing(bag, capsys, tmp_path, monkeypatch,
                                                       fault):
    killed = killed_copy(bag, tmp_path)
    before = snapshot(killed)
    from exo_pneumatic.bag import mcap_records
    add_message = mcap_records.McapWriter.add_message
    calls = []

    def every_other_message(self, *args, **kwargs):  # a writer bug that loses data silently
        calls.append(1)
        return add_message(self, *args, **kwargs) if len(calls) % 2 else False

    def unfinished(self):  # a writer bug that leaves the file without summary and footer
        self.flush()

    def disk_full(self):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    if fault == 'drops_messages':
        monkeypatch.setattr(mcap_records.McapWriter, 'add_message', every_other_message)
    else:
        monkeypatch.setattr(mcap_records.McapWriter, 'finish',
                            unfinished if fault == 'no_summary' else disk_full)
    status, out, err = run(capsys, 'recover', str(killed))
    monkeypatch.undo()
    assert status == 2, out
    assert 'session_0.mcap' in err and 'nothing was rewritten' in err, err
    assert snapshot(killed) == before
