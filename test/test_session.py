"""
The main job, ``session``: its timeline, its metrics, and the command end to end.

The end-to-end run is the real command in a subprocess (``python -m exo_pneumatic session
--duration 26 --arms right``, about 25-35 s on two cores); its bag is read back with rosbags.
"""

import json
import math
import os
import subprocess
import sys

from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.session import cli
from exo_pneumatic.session import session_report
from exo_pneumatic.session.data import SessionData
from exo_pneumatic.session.scenario import Scenario
import numpy as np
import pytest

PATIENT = 'patient_in_charge'
ROBOT = 'robot_in_charge'
ASSIST = 'assist_as_needed'
DURATION_S = 26.0
TRANSPARENCY_RMS_NM = 0.19
"""The interaction torque RMS the patient may feel on a moving joint in patient_in_charge."""
PLOTS = ('positions', 'pressures', 'effort', 'stiffness', 'interaction_torque')


# -- the timeline and the metrics (no ROS) ------------------------------------------------------


@pytest.mark.parametrize('duration_s, brake_s, settle_s', [
    (6.0, 2.0, 3.0), (16.0, 2.0, 3.0), (30.0, 2.0, 3.0), (120.0, 2.0, 12.0), (6.0, 0.0, 1.0)])
def test_scenario_phases_tile_the_duration_and_scale(duration_s, brake_s, settle_s):
    scenario = Scenario(duration_s, arm_joints(['left', 'right']), brake_s=brake_s)
    names = [p[0] for p in scenario.phases]
    assert names == ['settle', 'patient_1', 'assist', 'robot', 'patient_2']
    assert [p[1] for p in scenario.phases] == [PATIENT, PATIENT, ASSIST, ROBOT, PATIENT]
    assert scenario.phases[0][2] == 0.0 and scenario.phases[-1][3] == duration_s
    assert scenario.phases[0][3] == pytest.approx(settle_s)
    for before, after in zip(scenario.phases[:-1], scenario.phases[1:]):
        assert before[3] == pytest.approx(after[2])
    lengths = [p[3] - p[2] for p in scenario.phases[1:]]
    assert lengths[0] == pytest.approx(lengths[3])
    assert lengths[1] == pytest.approx(1.6 * lengths[0])
    assert lengths[2] == pytest.approx(1.6 * lengths[0])
    assert scenario.mode_requests == [(scenario.phases[2][2], ASSIST),
                                      (scenario.phases[3][2], ROBOT),
                                      (scenario.phases[4][2], PATIENT)]
    # assist: the exercise from a switch window after the request to one before the next,
    # the patient relaxed in the first half (passive) and tracking it in the second (active)
    assist = scenario.phases[2]
    w = scenario.switch_window_s
    assert scenario.assist_start_s == pytest.approx(assist[2] + w)
    assert scenario.assist_end_s == pytest.approx(assist[3] - w)
    (passive, p0, p1), (active, a0, a1) = scenario.assist_parts
    assert (passive, active) == ('assist_passive', 'assist_active')
    assert p0 == scenario.assist_start_s and p1 == a0 and a1 == scenario.assist_end_s
    assert p1 - p0 == pytest.approx(a1 - a0)
    assert scenario.exercise_reference(assist[2] + 0.5 * w) is None
    assert scenario.exercise_reference(a1) is None
    assert scenario.patient_targets(0.5 * (p0 + p1)) is None
    middle = 0.5 * (a0 + a1)
    assert scenario.patient_targets(middle) == scenario.exercise_reference(middle)
    assert set(scenario.exercise_reference(middle)) == set(scenario.moved)
    robot = scenario.phases[3]
    assert robot[2] < scenario.reach_start_s < scenario.commands[1][0] < scenario.reach_end_s
    assert scenario.reach_end_s <= robot[3]
    assert scenario.moved == ('left_j3', 'left_j5', 'right_j3', 'right_j5')
    # the patient is relaxed around every switch and during the reach
    for t, _ in scenario.mode_requests:
        for dt in (0.0, 0.5 * scenario.switch_window_s, scenario.switch_window_s - 1e-3):
            assert scenario.patient_targets(t + dt) is None
    assert scenario.patient_targets(0.5 * (scenario.reach_start_s + scenario.reach_end_s)) \
        is None


def test_scenario_patient_motion_starts_smoothly_and_stays_small():
    scenario = Scenario(30.0, arm_joints(['right']), seed=3)
    for start, end, mode in scenario.motion:
        if mode == ASSIST:
            # he takes up the exercise where it is, the arm there already
            assert scenario.patient_targets(start) == scenario.exercise_reference(start)
        else:
            assert scenario.patient_targets(start) == {'right_j3': 0.0, 'right_j5': 0.0}
        t = np.arange(start, end, 0.005)
        values = np.array([list(scenario.patient_targets(x).values()) for x in t])
        assert np.max(np.abs(values)) <= 0.45
        assert np.max(np.abs(np.diff(values, axis=0))) < 0.005  # smooth: < 1 rad/s
    # the exercise fades in from 0 rad and out to it, smoothly
    t = np.arange(scenario.assist_start_s, scenario.assist_end_s, 0.005)
    values = np.array([list(scenario.exercise_reference(x).values()) for x in t])
    assert np.all(values[0] == 0.0) and np.max(np.abs(values[-1])) < 1e-3
    assert np.max(np.abs(np.diff(values, axis=0))) < 0.005
    other = Scenario(30.0, arm_joints(['right']), seed=4)
    assert other.amplitude_rad != scenario.amplitude_rad
    assert Scenario(30.0, arm_joints(['right']), seed=3).to_dict() == scenario.to_dict()


@pytest.mark.parametrize('duration_s', [5.9, 0.0, -1.0, math.nan, math.inf])
def test_scenario_rejects_a_too_short_duration(duration_s):
    with pytest.raises(ValueError, match='duration must be >= 6'):
        Scenario(duration_s, ['right_j5'])


def test_scenario_rejects_a_brake_longer_than_the_session_allows():
    with pytest.raises(ValueError, match='at least twice the settle time 11 s'):
        Scenario(20.0, ['right_j5'], brake_s=10.0)


def test_bad_options_exit_with_status_2(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(['--duration', '1'])
    assert info.value.code == 2
    assert '--duration must be >= 6' in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        cli.main(['--arms', 'middle'])
    assert info.value.code == 2


@pytest.mark.parametrize('stiffness', [0.5, 2.5, 15.0])
def test_stiffness_from_motion_recovers_the_slope_despite_re_traps(stiffness):
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 6.0, 0.005)
    q = 0.4 * np.sin(2.0 * np.pi * 0.3 * t)
    set_position = np.round(q / 0.1) * 0.1  # re-trapped every 0.1 rad
    offset = rng.uniform(-1.0, 1.0, size=21)[np.round(set_position / 0.1).astype(int) + 10]
    effort = 2.0 + offset + stiffness * (q - set_position)
    assert session_report.stiffness_from_motion(q, set_position, effort, 2.0) == \
        pytest.approx(stiffness, rel=1e-9)
    assert session_report.stiffness_from_motion(
        np.full(t.size, 0.3), np.full(t.size, 0.3), effort, 0.0) is None


def _multi_tone(duration_s=20.0, rate_hz=200.0):
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    tones = ((0.3, 0.25, 0.0), (0.05, 1.3, 0.4), (0.02, 3.1, 1.0))
    q = sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in tones) + 0.1
    v = sum(a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + p) for a, f, p in tones)
    acc = sum(-a * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t + p) for a, f, p in tones)
    return t, q, v, acc


@pytest.mark.parametrize('k, b, m', [(0.8, 0.15, 0.06), (15.0, 0.3, 0.12), (-0.5, 0.05, 0.02)])
def test_interaction_impedance_recovers_known_k_b_m(k, b, m):
    t, q, v, acc = _multi_tone()
    torque = k * (q - q.mean()) + b * v + m * acc + 0.3
    torque[100] = math.nan  # a lost sample is left out
    fit = session_report.interaction_impedance(t, q, v, torque)
    assert fit['stiffness_nm_per_rad'] == pytest.approx(k, abs=2e-3 * max(1.0, abs(k)))
    assert fit['damping_nms_per_rad'] == pytest.approx(b, rel=1e-3)
    assert fit['inertia_kgm2'] == pytest.approx(m, rel=5e-3)
    assert fit['offset_nm'] == pytest.approx(0.3, abs=1e-3)
    w = 2 * np.pi * 1.0
    assert fit['impedance_nm_per_rad'] == pytest.approx(abs(complex(k - m * w * w, b * w)),
                                                        rel=5e-3)
    assert fit['samples'] == t.size - 1


def test_interaction_impedance_needs_motion():
    t = np.arange(0.0, 5.0, 0.005)
    still = np.zeros_like(t)
    assert session_report.interaction_impedance(t, still, still, still + 0.1) is None
    assert session_report.interaction_impedance(t[:10], t[:10], t[:10], t[:10]) is None


def test_user_parameters_override_the_package_parameter_file():
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    args = cli.ros_args(['--duration', '6', '--ros-args', '-p', 'ramp_rate_pa_s:=50000.0'])
    assert args[:3] == ['session', '--ros-args', '--params-file']
    assert cli.build_parser().parse_args(
        rclpy.utilities.remove_ros_args(args)[1:]).duration == 6.0
    assert cli.ros_args(['--ros-args', '--params-file', 'x.yaml']) == [
        'session', '--ros-args', '--params-file', 'x.yaml']
    context = Context()
    rclpy.init(args=args, context=context)
    node = None
    try:
        node = Node('left_j5_drive', context=context)
        # the file sets both; the user's -p wins, the file's other values stay
        assert node.declare_parameter('ramp_rate_pa_s', 1.0).value == 50000.0
        assert node.declare_parameter('vacuum_floor_pa', 1.0).value == 5000.0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_realtime_session_without_bag_writes_csv_in_process(ros_context, tmp_path):
    import csv
    out = tmp_path / 'rt'
    options = cli.build_parser().parse_args(
        ['--duration', '8', '--arms', 'right', '--realtime', '--no-bag', '--out', str(out)])
    lines = []
    summary = cli.run_session(ros_context, options, out=lines.append)
    assert summary['realtime'] is True and summary['bag'] is None
    assert 8.0 <= summary['wall_time_s'] < 40.0  # the plant ran on the wall clock
    assert json.loads((out / 'summary.json').read_text())['csv'] == str(out / 'session.csv')
    with open(out / 'session.csv') as handle:
        rows = list(csv.reader(handle))
    assert rows[0][:3] == ['time_s', 'mode', 'right_j1.position_rad']
    assert len(rows[0]) == 2 + 6 * len(SessionData.FIELDS)
    assert len(rows) - 1 == summary['cycles'] >= 0.9 * 8 * 200
    modes = [row[1] for row in rows[1:]]
    assert set(modes) == {'', PATIENT, ASSIST, ROBOT} or set(modes) == {PATIENT, ASSIST, ROBOT}
    assert modes.count('') < 20  # before /exo/mode is first heard
    assert float(rows[-1][0]) == pytest.approx(8.0, abs=0.01)
    assert any(line.startswith('session summary') for line in lines)


# -- the command end to end ---------------------------------------------------------------------


@pytest.fixture(scope='module')
def session_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('session') / 'out'
    proc = subprocess.run(
        [sys.executable, '-m', 'exo_pneumatic', 'session', '--duration', str(DURATION_S),
         '--arms', 'right', '--out', str(out)],
        capture_output=True, text=True, timeout=300)
    summary = None
    if (out / 'summary.json').is_file():
        summary = json.loads((out / 'summary.json').read_text())
    return proc, out, summary


def test_session_command_succeeds_and_prints_progress_and_summary(session_run):
    proc, out, summary = session_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    progress = [line for line in lines if line.startswith('session: t =')]
    assert len(progress) >= 5
    assert any('patient_in_charge' in line for line in progress)
    assert any('robot_in_charge' in line for line in progress)
    assert any('assist_as_needed' in line for line in progress)
    assert 'session summary' in proc.stdout
    for mode in (PATIENT, ROBOT, ASSIST):
        for joint in arm_joints(['right']):
            assert any(line.startswith(mode) and joint in line for line in lines), (mode, joint)
    assert 'switch to robot_in_charge' in proc.stdout
    assert 'switch to assist_as_needed' in proc.stdout
    assert any(line.strip().startswith('assist_passive') for line in lines)
    assert summary is not None


def test_session_writes_summary_plots_and_bag(session_run):
    _, out, summary = session_run
    assert summary['joints'] == list(arm_joints(['right']))
    assert summary['cycles'] == int(DURATION_S * 200) + 1
    assert summary['bag'] == str(out / 'bag')
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert sorted(os.path.basename(p) for p in summary['plots']) == sorted(
        name + '.png' for name in PLOTS)
    for name in PLOTS:
        data = (out / (name + '.png')).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10000, name


def test_session_summary_numbers_are_sane(session_run):
    _, _, summary = session_run
    patient = summary['modes'][PATIENT]['joints']
    robot = summary['modes'][ROBOT]['joints']
    for joint in ('right_j3', 'right_j5'):
        # transparency: the same patient motion costs him less in patient_in_charge
        assert 0.0 < patient[joint]['interaction_rms_nm'] < robot[joint]['interaction_rms_nm']
        assert robot[joint]['stiffness_measured_nm_per_rad'] == pytest.approx(15.0, rel=0.2)
        assert patient[joint]['stiffness_measured_nm_per_rad'] is not None
        assert summary['transparency_ratio'][joint] > 1.0
    for joint in summary['joints']:
        assert robot[joint]['stiffness_drive_nm_per_rad'] == pytest.approx(15.0, rel=0.1)
        assert patient[joint]['stiffness_drive_nm_per_rad'] < 3.0
        # robot_in_charge reached the reach pose and came back home
        assert robot[joint]['tracking_final_rad'] < 0.05, joint
        assert robot[joint]['reach_time_s'] < 3.0, joint
        for mode in (PATIENT, ROBOT):
            m = summary['modes'][mode]['joints'][joint]
            assert 5e3 <= m['peak_pressure_a_pa'] <= 600e3
            assert 5e3 <= m['peak_pressure_b_pa'] <= 600e3
        if joint not in ('right_j3', 'right_j5'):
            assert patient[joint]['interaction_max_nm'] == 0.0
    assert summary['modes'][ROBOT]['air_used_kg'] > 0.0
    assert sum(summary['air_used_kg'].values()) == pytest.approx(
        sum(summary['air_used_by_phase_kg'].values()))
    assert [s['to'] for s in summary['switches']] == [ASSIST, ROBOT, PATIENT]
    for switch in summary['switches']:
        assert switch['max_torque_step_nm'] <= 0.6
    assert [m['mode'] for m in summary['mode_changes']] == [PATIENT, ASSIST, ROBOT, PATIENT]


def test_session_assist_phase_stiffens_for_a_passive_patient_and_relaxes_for_an_active_one(
        session_run):
    _, _, summary = session_run
    phases = summary['stiffness_by_phase']
    assert list(phases) == ['patient_1', 'assist', 'robot', 'patient_2', 'assist_passive',
                            'assist_active']
    for joint in ('right_j3', 'right_j5'):
        passive = phases['assist_passive'][joint]
        active = phases['assist_active'][joint]
        # passive: from the least stiffness up, by several N m/rad
        assert passive['stiffness_start_nm_per_rad'] < 2.5, joint
        assert passive['stiffness_max_nm_per_rad'] > passive['stiffness_start_nm_per_rad'] + 4.0
        assert passive['stiffness_max_nm_per_rad'] < 15.5  # within the ceiling
        # active: the patient does the work, the stiffness decays, he tracks better
        assert active['stiffness_end_nm_per_rad'] < 0.6 * active['stiffness_start_nm_per_rad']
        assert active['tracking_rms_rad'] < 0.5 * passive['tracking_rms_rad'], joint
        # the stiffness stays low in patient_in_charge (no tracking figure there)
        assert phases['patient_1'][joint]['stiffness_max_nm_per_rad'] < 5.0
        assert phases['patient_1'][joint]['tracking_rms_rad'] is None
    for joint in ('right_j1', 'right_j2', 'right_j4', 'right_j6'):
        # not exercised: left at the least stiffness
        assert phases['assist_passive'][joint]['stiffness_max_nm_per_rad'] < 2.5, joint


def test_patient_in_charge_is_transparent_in_both_patient_phases(session_run):
    # The default scenario (30 s, seed 0), measured in the plant: /exo/interaction_torque.
    _, _, summary = session_run
    phases = summary['patient_phases']
    assert [p['phase'] for p in phases] == ['patient_1', 'patient_2']
    for phase in phases:
        assert sorted(phase['joints']) == ['right_j3', 'right_j5']
        for joint, m in phase['joints'].items():
            assert 0.0 < m['interaction_rms_nm'] <= TRANSPARENCY_RMS_NM, (phase['phase'], joint)
            assert m['interaction_rms_nm'] <= m['interaction_max_nm']
            # below the bare joint's |-J w^2 + j b w| at 1 Hz: the drive cancels part of it
            spec = default_spec(joint)
            w = 2.0 * math.pi * phase['impedance_frequency_hz']
            bare = abs(complex(-spec.inertia_kgm2 * w * w, spec.viscous_nms_per_rad * w))
            assert 0.0 < m['impedance_nm_per_rad'] < bare, (phase['phase'], joint)


def test_session_bag_holds_the_session(session_run):
    highlevel = pytest.importorskip('rosbags.highlevel')
    typesys = pytest.importorskip('rosbags.typesys')
    from pathlib import Path
    _, out, summary = session_run
    typestore = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    counts = {}
    requests = []
    stamps = []
    with highlevel.AnyReader([Path(out / 'bag')], default_typestore=typestore) as reader:
        for connection, _, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == '/exo/mode_request':
                requests.append(reader.deserialize(raw, connection.msgtype).data)
            elif connection.topic == '/joint_states':
                msg = reader.deserialize(raw, connection.msgtype)
                stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
    assert counts['/joint_states'] >= 0.95 * summary['cycles']
    assert max(stamps) == pytest.approx(DURATION_S, abs=0.01)
    assert requests == [ASSIST, ROBOT, PATIENT]
    # the reach and home, and the exercise every cycle of the assist phase's exercise
    scenario = summary['scenario']
    exercise_s = scenario['assist_parts'][1]['end_s'] - scenario['assist_parts'][0]['start_s']
    assert counts['/exo/joint_command'] == pytest.approx(2 + 200 * exercise_s, abs=3)
    assert counts['/exo/patient_target'] > 100
    assert counts['/exo/interaction_torque'] >= 0.95 * summary['cycles']
    for leaf in ('pressure_a', 'pressure_b', 'valves', 'effort', 'stiffness'):
        assert counts['/exo/right_j5/' + leaf] >= 0.95 * summary['cycles'], leaf


# -- the session deletes only a bag it recognises ---------------------------------------------


def finalised_bag(path, n=5):
    """Write a small finalised bag at ``path`` with the package's writer; return its files."""
    from exo_pneumatic.bag.writer import BagWriter
    with BagWriter(str(path)) as writer:
        writer.add_topic('/exo/left_j5/effort', 'std_msgs/msg/Float64')
        for i in range(n):
            writer.write('/exo/left_j5/effort', bytes(4) + bytes(8), 1_750_000_000 * 10 ** 9 + i)
    return sorted(os.listdir(path))


def test_prepare_out_replaces_a_finalised_bag_and_the_reports(tmp_path):
    out = tmp_path / 'out'
    assert finalised_bag(out / 'bag') == ['bag_0.mcap', 'metadata.yaml']
    (out / 'summary.json').write_text('{}')
    (out / 'notes.txt').write_text('mine')
    cli._prepare_out(str(out))
    assert sorted(os.listdir(out)) == ['notes.txt']


def _alien_metadata(bag):
    bag.mkdir(parents=True)
    (bag / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n'
        '  relative_file_paths:\n    - bag_0.db3\n')
    (bag / 'bag_0.db3').write_bytes(b'SQLite format 3\x00')


def _extra_file(bag):
    finalised_bag(bag)
    (bag / 'calibration.yaml').write_text('offset_rad: 0.01\n')


def _not_a_bag(bag):
    bag.mkdir(parents=True)
    (bag / 'patient_042.csv').write_text('t,q\n0,0\n')


def _killed_recording(bag):
    finalised_bag(bag)
    os.remove(bag / 'metadata.yaml')  # what a hard kill leaves: no metadata.yaml yet


def _listed_file_is_not_mcap(bag):
    finalised_bag(bag)
    (bag / 'bag_0.mcap').write_bytes(b'a text file that someone renamed\n')


def _symlink(bag):
    finalised_bag(bag.parent / 'elsewhere')
    bag.symlink_to(bag.parent / 'elsewhere', target_is_directory=True)


def _a_file(bag):
    bag.parent.mkdir(parents=True)
    bag.write_text('not a directory')


@pytest.mark.parametrize('make, message', [
    (_alien_metadata, "storage 'sqlite3'"),
    (_extra_file, 'calibration.yaml'),
    (_not_a_bag, 'no metadata.yaml'),
    (_killed_recording, 'no metadata.yaml'),
    (_listed_file_is_not_mcap, 'not an MCAP file'),
    (_symlink, 'symbolic link'),
    (_a_file, 'not a directory'),
], ids=['sqlite3', 'extra-file', 'csv-folder', 'killed-recording', 'renamed-file',
        'symlink', 'file'])
def test_prepare_out_refuses_what_is_not_its_bag(tmp_path, make, message):
    out = tmp_path / 'out'
    bag = out / 'bag'
    make(bag)
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob('*'))
    error = None
    try:
        cli._prepare_out(str(out))
    except ValueError as caught:
        error = caught
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob('*')) == before
    assert type(error).__name__ == 'NotABagError', error
    assert str(bag) in str(error) and message in str(error), str(error)


def test_prepare_out_refuses_a_bag_being_recorded(tmp_path):
    from exo_pneumatic.bag.lock import BagLockedError
    from exo_pneumatic.bag.writer import BagWriter
    out = tmp_path / 'out'
    writer = BagWriter(str(out / 'bag'))
    try:
        writer.add_topic('/exo/left_j5/effort', 'std_msgs/msg/Float64')
        with pytest.raises(BagLockedError, match='PID {}'.format(os.getpid())):
            cli._prepare_out(str(out))
        assert sorted(os.listdir(out / 'bag')) == ['bag_0.mcap', 'recording.lock']
    finally:
        writer.close()


def test_session_with_a_foreign_bag_folder_exits_2_and_deletes_nothing(tmp_path, capsys):
    out = tmp_path / 'out'
    _not_a_bag(out / 'bag')
    assert cli.main(['--duration', '6', '--arms', 'right', '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out / 'bag') in err and 'not deleted' in err, err
    assert os.listdir(out / 'bag') == ['patient_042.csv']
