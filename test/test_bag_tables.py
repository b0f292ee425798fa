"""
``bag export --out``: one tidy table per joint at the control rate, CSV and Parquet.

A synthetic bag with the session's topics, in the order and with the log times a lockstep
session's recorder gives them (the plant's cycle stamped with the previous ``/clock`` tick,
the drives' answers with the current one), is exported and read back with the csv module,
pyarrow and pandas (the pandas example of docs/recording.md runs here).  Bad input exits 2
with a message: an unknown joint, a bag without ``/joint_states``, a bag recorded on
simulated time without a clock, Parquet without pyarrow.  No ROS graph (rclpy serialises).
"""

import contextlib
import csv
import io
import json
import math
import os
import re
import sys

from exo_pneumatic.bag import cli as bag_cli
from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag import tables
from exo_pneumatic.bag.writer import BagWriter
import pytest

serialization = pytest.importorskip('rclpy.serialization')

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
JOINTS = ['right_j{}'.format(k) for k in range(1, 7)]
CYCLES = 40
CYCLE_NS = 5000000
PHASES = [{'name': 'settle', 'mode': 'patient_in_charge', 'start_s': 0.0, 'end_s': 0.1},
          {'name': 'patient_1', 'mode': 'patient_in_charge', 'start_s': 0.1, 'end_s': 0.2}]


def stamped(cls, t_ns, **fields):
    """Return a message of ``cls`` with its header stamped ``t_ns``."""
    msg = cls(**fields)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1000000000)
    return msg


def write_session_like_bag(path, time_base=bag_metadata.SIMULATED_TIME, clock=True,
                           joint_states=True):
    """Write a bag with a lockstep session's topics and order; return the expected values."""
    from sensor_msgs.msg import FluidPressure
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from std_msgs.msg import Float64MultiArray
    from std_msgs.msg import String
    from std_msgs.msg import UInt8MultiArray
    types = {FluidPressure: 'sensor_msgs/msg/FluidPressure', JointState:
             'sensor_msgs/msg/JointState', Float64: 'std_msgs/msg/Float64',
             Float64MultiArray: 'std_msgs/msg/Float64MultiArray', String: 'std_msgs/msg/String',
             UInt8MultiArray: 'std_msgs/msg/UInt8MultiArray'}
    custom = {bag_metadata.TIME_BASE_KEY: time_base,
              bag_metadata.PHASES_KEY: json.dumps(PHASES)}
    with BagWriter(str(path), custom_data=custom) as writer:
        added = set()

        def put(topic, msg, log_ns):
            if topic not in added:
                writer.add_topic(topic, types[type(msg)])
                added.add(topic)
            writer.write(topic, serialization.serialize_message(msg),
                         log_ns if clock else 0)

        put('/exo/mode', String(data='patient_in_charge'), 0)
        for joint in JOINTS:
            put('/exo/{}/drive_state'.format(joint), String(data='hold: waiting'), 0)
        for k in range(CYCLES):
            t = k * CYCLE_NS
            before = max(0, t - CYCLE_NS)  # the plant's cycle arrives before its /clock tick
            for i, joint in enumerate(JOINTS):
                for line, offset in (('a', 0.0), ('b', 1.0)):
                    put('/exo/{}/pressure_{}'.format(joint, line), stamped(
                        FluidPressure, t, fluid_pressure=1e5 + 1e3 * k + 100 * i + offset),
                        before)
            if joint_states:
                put('/joint_states', stamped(
                    JointState, t, name=JOINTS, position=[0.01 * k + i for i in range(6)],
                    velocity=[0.1 * k] * 6, effort=[-0.5 * k] * 6), before)
            put('/exo/interaction_torque', stamped(
                JointState, t, name=JOINTS, effort=[0.2 * k + i for i in range(6)]), before)
            if k == 7:
                put('/exo/mode', String(data='robot_in_charge'), t)
            for i, joint in enumerate(JOINTS):
                put('/exo/{}/effort'.format(joint), Float64(data=float(k) + i), t)
                put('/exo/{}/stiffness'.format(joint), Float64(data=2.0 * k), t)
                if k % 10 == 0:
                    put('/exo/{}/set_position'.format(joint), Float64(data=0.1 * k), t)
                if k in (0, 12):
                    put('/exo/{}/valves'.format(joint),
                        UInt8MultiArray(data=[1, 2] if k == 0 else [0, 3]), t)
                if k % 4 == 0:
                    put('/exo/{}/pressure_targets'.format(joint),
                        Float64MultiArray(data=[2e5 + k, math.nan]), t)
                if k == 3:
                    put('/exo/{}/drive_state'.format(joint), String(data='ok: x'), t)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('tables') / 'bag'
    write_session_like_bag(path)
    return str(path)


def run_cli(argv):
    """Run ``bag`` in-process; return (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = bag_cli.main(argv)
    return status, out.getvalue(), err.getvalue()


def test_tables_put_each_message_in_its_cycle(bag):
    result = tables.joint_tables(bag)
    assert sorted(result) == JOINTS
    j5 = result['right_j5']
    assert list(j5) == list(tables.COLUMNS)
    assert len(j5['time_s']) == CYCLES
    for k in range(CYCLES):
        assert j5['time_s'][k] == pytest.approx(k * 0.005, abs=1e-12)
        # stamped: by stamp
        assert j5['pressure_a_pa'][k] == 1e5 + 1e3 * k + 400
        assert j5['pressure_b_pa'][k] == 1e5 + 1e3 * k + 401
        assert j5['interaction_nm'][k] == pytest.approx(0.2 * k + 4)
        # the /joint_states values, j5 is index 4
        assert j5['position_rad'][k] == pytest.approx(0.01 * k + 4)
        assert j5['velocity_rad_s'][k] == pytest.approx(0.1 * k)
        assert j5['plant_effort_nm'][k] == pytest.approx(-0.5 * k)
        # the drive's answer to cycle k goes to row k, though its log time is a cycle later
        assert j5['effort_nm'][k] == float(k) + 4
        assert j5['stiffness_nm_per_rad'][k] == 2.0 * k
        # held: the last value published
        assert j5['set_position_rad'][k] == pytest.approx(0.1 * (k - k % 10))
        assert (j5['valve_a'][k], j5['valve_b'][k]) == ((1, 2) if k < 12 else (0, 3))
        assert j5['pressure_a_target_pa'][k] == 2e5 + (k - k % 4)
        assert math.isnan(j5['pressure_b_target_pa'][k])
        assert j5['mode'][k] == ('patient_in_charge' if k < 7 else 'robot_in_charge')
        assert j5['drive_state'][k] == ('hold: waiting' if k < 3 else 'ok: x')
        assert j5['phase'][k] == ('settle' if k < 20 else 'patient_1')
    assert result['right_j1']['effort_nm'][5] == 5.0


def test_csv_and_parquet_hold_the_same_table(bag, tmp_path):
    status, out, err = run_cli(['export', bag, '--out', str(tmp_path / 'csv')])
    assert status == 0, err
    assert out.splitlines() == ['wrote {}'.format(tmp_path / 'csv' / (j + '.csv'))
                                for j in JOINTS]
    with open(tmp_path / 'csv' / 'right_j5.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == list(tables.COLUMNS) and len(rows) == CYCLES
    assert rows[0]['set_position_rad'] == '0.0' and rows[0]['pressure_b_target_pa'] == ''
    assert rows[13]['valve_b'] == '3' and rows[13]['mode'] == 'robot_in_charge'
    pyarrow_parquet = pytest.importorskip('pyarrow.parquet')
    status, _, err = run_cli(['export', bag, '--out', str(tmp_path / 'pq'), '--format',
                              'parquet', '--joint', 'right_j5', '--joint', 'right_j3'])
    assert status == 0, err
    assert sorted(os.listdir(tmp_path / 'pq')) == ['right_j3.parquet', 'right_j5.parquet']
    table = pyarrow_parquet.read_table(str(tmp_path / 'pq' / 'right_j5.parquet'))
    assert table.column_names == list(tables.COLUMNS)
    assert str(table.schema.field('valve_a').type) == 'uint8'
    columns = table.to_pydict()
    expected = tables.joint_tables(bag, ['right_j5'])['right_j5']
    for name in tables.COLUMNS:
        for got, want in zip(columns[name], expected[name]):
            assert got == want or (isinstance(want, float) and math.isnan(want)
                                   and math.isnan(got)), name


def test_the_pandas_example_of_the_docs_runs(bag, tmp_path, monkeypatch, capsys):
    pytest.importorskip('pandas')
    with open(os.path.join(REPO, 'docs', 'recording.md'), encoding='utf-8') as stream:
        text = stream.read()
    blocks = re.findall(r'```python\n(.*?)```', text, flags=re.S)
    example = [b for b in blocks if 'import pandas' in b]
    assert len(example) == 1, 'docs/recording.md should hold one pandas example'
    assert 'bag export out/session/bag --out tables' in text
    monkeypatch.chdir(tmp_path)
    assert run_cli(['export', bag, '--out', 'tables'])[0] == 0
    namespace = {}
    exec(compile(example[0], 'docs/recording.md', 'exec'), namespace)
    printed = capsys.readouterr().out
    table = namespace['table']
    assert len(table) == CYCLES and list(table.columns) == list(tables.COLUMNS)
    assert 'settle' in printed and 'patient_1' in printed
    assert 'robot_in_charge' in printed


@pytest.mark.parametrize('make, argv, message', [
    (lambda p: write_session_like_bag(p), ['--out', 'T', '--joint', 'left_j9'],
     'joint(s) not in bag {bag}: left_j9 (joints: right_j1'),
    (lambda p: write_session_like_bag(p, joint_states=False), ['--out', 'T'],
     'bag {bag} has no /joint_states messages'),
    (lambda p: write_session_like_bag(p, clock=False), ['--out', 'T'],
     'bag {bag} has no clock: it was recorded with use_sim_time, but no /clock'),
    (lambda p: write_session_like_bag(p, clock=False), ['--topic', '/exo/mode', '--csv', 'x'],
     'bag {bag} has no clock'),
    (lambda p: write_session_like_bag(p), ['--topic', '/nope', '--csv', 'x'],
     'topic(s) not in bag {bag}: /nope'),
    (lambda p: write_session_like_bag(p), ['--out', 'T', '--format', 'xlsx'],
     "invalid choice: 'xlsx'"),
    (lambda p: write_session_like_bag(p), ['--topic', '/exo/mode'],
     'export needs --topic T --csv FILE, or --out DIR'),
], ids=['unknown-joint', 'no-joint-states', 'no-clock', 'no-clock-topic', 'unknown-topic',
        'format', 'half-an-option'])
def test_bad_input_exits_2_with_a_message(tmp_path, make, argv, message):
    path = tmp_path / 'bag'
    make(path)
    argv = [str(tmp_path / a) if a in ('T', 'x') else a for a in argv]
    status, out, err = run_cli(['export', str(path)] + argv)
    assert status == 2, (out, err)
    assert message.format(bag=path) in err, err
    assert 'Traceback' not in err
    assert not os.path.exists(tmp_path / 'T')


def test_a_clockless_bag_is_named_by_plot_and_info(tmp_path):
    write_session_like_bag(tmp_path / 'bag', clock=False)
    status, _, err = run_cli(['plot', str(tmp_path / 'bag'), '--out', str(tmp_path / 'p')])
    assert status == 2 and 'has no clock' in err
    status, out, _ = run_cli(['info', str(tmp_path / 'bag')])
    assert status == 0 and 'WARNING: bag' in out and 'has no clock' in out


def test_parquet_without_pyarrow_exits_2_before_reading(bag, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, 'pyarrow', None)  # import pyarrow raises ImportError
    monkeypatch.setitem(sys.modules, 'pyarrow.parquet', None)
    status, _, err = run_cli(['export', bag, '--out', str(tmp_path / 'pq'), '--format',
                              'parquet'])
    assert status == 2
    assert '--format parquet needs pyarrow' in err and 'pip install pyarrow' in err
    assert 'Traceback' not in err and not os.path.exists(tmp_path / 'pq')


def test_a_wall_clock_bag_keeps_its_stamps(tmp_path):
    # A bag of a real-time graph: the rows' time is the /joint_states stamp all the same.
    write_session_like_bag(tmp_path / 'bag', time_base=bag_metadata.WALL_TIME)
    j5 = tables.joint_tables(str(tmp_path / 'bag'), ['right_j5'])['right_j5']
    assert j5['time_s'][10] == pytest.approx(0.05)
    status, out, _ = run_cli(['info', str(tmp_path / 'bag')])
    assert 'Time base:         wall clock at reception' in out
