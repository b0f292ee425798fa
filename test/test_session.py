"""
The main job, ``session``: its timeline, its metrics, and the command end to end.

The end-to-end run is the real command in a subprocess (``python -m exo_pneumatic session
--duration 26 --arms right --subject P017``, about 25-35 s on two cores); its bag is read back
with rosbags and the package's bag tools (simulated time, ``/diagnostics``, the setup, the
per-joint tables against the summary), its ``report.html`` rendered in headless Chromium, and
``session --from-bag`` re-runs it (another 25-35 s) and must find the same session.
"""

import json
import math
import os
import shutil
import subprocess
import sys

from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.plant import hardware
from exo_pneumatic.session import cli
from exo_pneumatic.session import report as session_report
from exo_pneumatic.session.data import SessionData
from exo_pneumatic.session.scenario import Scenario
import numpy as np
import pytest

PATIENT = 'patient_in_charge'
ROBOT = 'robot_in_charge'
ASSIST = 'assist_as_needed'
DURATION_S = 26.0
TRANSPARENCY_RMS_NM = 0.19
MAX_SWITCH_EXCURSION_RAD = 0.07
"""How far a joint may move within the window after a mode switch of the session, rad."""
"""The interaction torque RMS the patient may feel on a moving joint in patient_in_charge."""
PLOTS = ('positions', 'pressures', 'effort', 'stiffness', 'interaction_torque')
CYCLE_S = 0.005
SUBJECT = 'P017'
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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


@pytest.mark.parametrize('name', sorted(hardware.PROFILES))
def test_hardware_option_loads_the_profile_into_the_sessions_plant(name):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from exo_pneumatic.ros.plant_node import SimPlant
    args = cli.ros_args(
        ['--hardware', name, '--ros-args', '-p', 'hardware.pressure_noise_std_pa:=0.0'])
    files = [args[i + 1] for i, a in enumerate(args) if a == '--params-file']
    assert [os.path.basename(f) for f in files] == ['exo_pneumatic.yaml', name + '.yaml']
    context = Context()
    rclpy.init(args=args, context=context)
    try:
        plant = SimPlant(context=context, parameter_overrides=[
            Parameter('joint_names', value=['right_j5'])])
        try:
            # the profile's figures, and the user's -p after it wins
            expected = hardware.PROFILES[name].parameters()
            expected['pressure_noise_std_pa'] = 0.0
            assert plant.plant.hardware.parameters() == expected
        finally:
            plant.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_hardware_option_takes_a_file_and_refuses_what_is_not_a_profile(tmp_path, capsys):
    own = tmp_path / 'our_valves.yaml'
    own.write_text('sim_plant:\n  ros__parameters:\n    hardware:\n'
                   '      valve_open_dead_time_s: 0.008\n')
    args = cli.ros_args(['--hardware', str(own)])
    assert args[args.index(str(own)) - 1] == '--params-file'
    with pytest.raises(ValueError, match='ideal, lab, slow_lab'):
        cli.ros_args(['--hardware', 'fast_lab'])
    bad = tmp_path / 'bad.yaml'
    bad.write_text('sim_plant:\n  ros__parameters:\n    hardware:\n'
                   '      valve_open_dead_time: 0.008\n')
    for value, message in (('fast_lab', 'neither a hardware profile'),
                           (str(bad), 'valve_open_dead_time')):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(['--hardware', value, '--out', str(tmp_path / 'out')])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


@pytest.mark.slow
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


SESSION_ARGS = ['--duration', str(DURATION_S), '--arms', 'right', '--subject', SUBJECT]


@pytest.fixture(scope='module')
def session_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('session') / 'out'
    proc = subprocess.run(
        [sys.executable, '-m', 'exo_pneumatic', 'session'] + SESSION_ARGS + ['--out', str(out)],
        capture_output=True, text=True, timeout=300)
    summary = None
    if (out / 'summary.json').is_file():
        summary = json.loads((out / 'summary.json').read_text())
    return proc, out, summary


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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
        # the lab plant's bound (docs/session.md, the figures on the lab profile)
        assert switch['max_excursion_rad'] <= MAX_SWITCH_EXCURSION_RAD, switch
    assert [m['mode'] for m in summary['mode_changes']] == [PATIENT, ASSIST, ROBOT, PATIENT]


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


# -- the bag of the session: simulated time, every topic, the setup, the tables -----------------


def bag_messages(bag, topics):
    """Return ``{topic: [(log_time_s, decoded message), ...]}`` through the package's reader."""
    from exo_pneumatic.bag.reader import iter_messages
    found = {topic: [] for topic in topics}
    for topic, _, log_time, msg in iter_messages(str(bag), topics):
        found[topic].append((log_time * 1e-9, msg))
    return found


def test_session_bag_is_on_simulated_time_and_its_times_are_the_summarys(session_run):
    from exo_pneumatic.bag.reader import bag_summary
    _, out, summary = session_run
    info = bag_summary(str(out / 'bag'))
    assert info['custom_data']['time_base'] == 'simulated'
    # the simulated duration within one cycle, whatever the wall time it took
    assert info['start_ns'] == 0
    assert abs(info['duration_ns'] * 1e-9 - DURATION_S) <= CYCLE_S + 1e-9, info['duration_ns']
    assert summary['wall_time_s'] > 0.0
    found = bag_messages(out / 'bag', ['/exo/mode_request', '/exo/mode', '/joint_states'])
    requests = summary['scenario']['mode_requests']
    assert [m.data for _, m in found['/exo/mode_request']] == [r['mode'] for r in requests]
    for (t, _), request in zip(found['/exo/mode_request'], requests):
        assert abs(t - request['time_s']) <= CYCLE_S + 1e-6, (t, request)
    changes = summary['mode_changes']
    assert [m.data for _, m in found['/exo/mode']] == [c['mode'] for c in changes]
    for (t, _), change in zip(found['/exo/mode'], changes):
        assert abs(t - change['time_s']) <= CYCLE_S + 1e-6, (t, change)
    # every cycle's /joint_states carries the tick before its own, at most one cycle early
    lags = [stamp.header.stamp.sec + 1e-9 * stamp.header.stamp.nanosec - t
            for t, stamp in found['/joint_states']]
    assert -1e-9 <= min(lags) and max(lags) <= CYCLE_S + 1e-9


def test_session_bag_holds_the_diagnostics_of_every_drive(session_run):
    _, out, _ = session_run
    found = bag_messages(out / 'bag', ['/diagnostics'])['/diagnostics']
    per_joint = {}
    for t, msg in found:
        for status in msg.status:
            per_joint.setdefault(status.hardware_id, []).append((t, status))
    assert sorted(per_joint) == list(arm_joints(['right']))
    for joint, statuses in per_joint.items():
        # each drive reports about once a second of simulated time
        assert len(statuses) >= DURATION_S - 2, joint
        assert statuses[-1][1].name == 'exo_pneumatic/{}'.format(joint)
        level = statuses[-1][1].level  # an rclpy byte
        assert level in (0, b'\x00'), (joint, level, statuses[-1][1].message)
        assert statuses[-1][0] > DURATION_S - 1.5


def test_session_bag_records_the_setup(session_run):
    import hashlib

    from exo_pneumatic.bag import cli as bag_cli
    from exo_pneumatic.bag.provenance import read_setup
    from exo_pneumatic.bag.reader import bag_summary
    _, out, summary = session_run
    custom = bag_summary(str(out / 'bag'))['custom_data']
    assert custom['subject_id'] == SUBJECT
    setup = read_setup(custom)
    assert setup['program'] == 'session'
    assert setup['argv'] == SESSION_ARGS + ['--out', str(out)]
    assert setup['seed'] == 0 and setup['options']['duration'] == DURATION_S
    assert setup['recorder_parameters']['use_sim_time'] is True
    package_file = os.path.join(REPO, 'config', 'exo_pneumatic.yaml')
    with open(package_file, 'rb') as stream:
        data = stream.read()
    [params] = setup['params_files']
    assert params['role'] == 'package' and params['path'] == package_file
    assert params['sha256'] == hashlib.sha256(data).hexdigest()
    assert params['contents'] == data.decode()
    if os.path.exists(os.path.join(REPO, '.git')) and shutil.which('git'):
        head = subprocess.run(['git', '-C', REPO, 'rev-parse', 'HEAD'], capture_output=True,
                              text=True).stdout.strip()
        assert setup['package']['git_commit'] == head
    assert json.loads(custom['session_phases']) == summary['scenario']['phases']
    assert summary['setup']['params_files'][0]['sha256'] == params['sha256']
    assert 'contents' not in summary['setup']['params_files'][0]
    text = bag_cli.info_text(str(out / 'bag'))
    assert 'Time base:         simulated' in text
    assert 'params file (package): {} sha256 {}'.format(
        package_file, params['sha256'][:16]) in text
    assert 're-run: session --from-bag {} --out DIR'.format(out / 'bag') in text


def test_session_tables_agree_with_the_summary(session_run):
    from exo_pneumatic.bag.tables import joint_tables
    _, out, summary = session_run
    j5 = joint_tables(str(out / 'bag'), ['right_j5'])['right_j5']
    assert len(j5['time_s']) == summary['cycles']
    assert j5['time_s'][-1] == pytest.approx(DURATION_S, abs=1e-9)
    assert np.allclose(np.diff(j5['time_s']), CYCLE_S)
    phases = [p['name'] for p in summary['scenario']['phases']]
    assert [p for i, p in enumerate(j5['phase']) if i == 0 or j5['phase'][i - 1] != p] == phases
    t = np.array(j5['time_s'])
    for phase in summary['patient_phases']:
        # the summary's figure (the script's data) from the bag's table
        rows = (t >= phase['start_s'] - 1e-9) & (t <= phase['end_s'] + 1e-9)
        q_h = np.array(j5['interaction_nm'])[rows]
        assert np.sqrt(np.mean(q_h ** 2)) == pytest.approx(
            phase['joints']['right_j5']['interaction_rms_nm'], abs=2e-4)
    for column in ('position_rad', 'pressure_a_pa', 'pressure_b_pa', 'effort_nm',
                   'stiffness_nm_per_rad', 'interaction_nm', 'valve_a', 'mode'):
        # from the drives' start (they wait for their inputs) to the last cycle but one (the
        # session ends before the drives and the plant's torque report answer the last one)
        assert all(v is not None for v in j5[column][30:-1]), column


# -- the report page, rendered in headless Chromium ---------------------------------------------


CHROMIUM_FLAGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
                  '--disable-component-update', '--disable-sync', '--no-first-run']
PROBE = """<script>
window.addEventListener('load', function () {
  var loaded = Array.prototype.filter.call(document.images, function (img) {
    return img.complete && img.naturalWidth > 500; });
  document.body.setAttribute('data-images-loaded', String(loaded.length));
});
</script>"""


def chromium():
    """Return the Chromium executable, or skip."""
    for name in ('chromium', 'chromium-browser', 'google-chrome'):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip('Chromium is not installed (Debian: apt-get install chromium); .ci/run '
                'installs it')


def test_session_report_renders_in_headless_chromium(session_run, tmp_path):
    browser = chromium()
    _, out, summary = session_run
    assert summary['report'] == str(out / 'report.html')
    page = (out / 'report.html').read_text()
    assert '<script' not in page and 'http' not in page  # self-contained, no resource
    # the probe reports which inlined plots the browser decoded; the page itself has no script
    probed = tmp_path / 'report.html'
    probed.write_text(page.replace('</body>', PROBE + '</body>'))
    run = subprocess.run([browser] + CHROMIUM_FLAGS + [
        '--user-data-dir={}'.format(tmp_path / 'profile'), '--virtual-time-budget=5000',
        '--dump-dom', probed.as_uri()], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    import html.parser

    class Text(html.parser.HTMLParser):

        def __init__(self):
            super().__init__()
            self.text = []
            self.body = {}

        def handle_starttag(self, tag, attrs):
            if tag == 'body':
                self.body = dict(attrs)

        def handle_data(self, data):
            self.text.append(data)

    parser = Text()
    parser.feed(run.stdout)
    text = ' '.join(' '.join(parser.text).split())
    assert parser.body.get('data-images-loaded') == str(len(PLOTS)), parser.body
    assert 'Session report: subject {}, exercise (the default reach)'.format(SUBJECT) in text
    assert 'config/exo_pneumatic.yaml' in text and 'seed 0' in text
    assert 'session ' + ' '.join(SESSION_ARGS) in text
    for phase in summary['scenario']['phases']:
        assert '{} {} {:.2f} {:.2f}'.format(phase['name'], phase['mode'], phase['start_s'],
                                            phase['end_s']) in text
    for phase in summary['patient_phases']:
        m = phase['joints']['right_j5']
        assert '{} right_j5 {:.3f} {:.3f}'.format(phase['phase'], m['interaction_rms_nm'],
                                                  m['interaction_max_nm']) in text
    for switch in summary['switches']:
        assert '{} {:.2f} {:.3f}'.format(switch['to'], switch['time_s'],
                                         switch['max_torque_step_nm']) in text
    robot = summary['modes'][ROBOT]['joints']['right_j5']
    assert 'right_j5 {:.4f} {:.4f}'.format(robot['tracking_rms_rad'],
                                           robot['tracking_max_rad']) in text
    for title in ('Transparency (patient in charge)', 'Tracking', 'Stiffness',
                  'Mode switches: torque steps and excursions', 'Plots (simulated time)'):
        assert title in text


# -- session --from-bag ---------------------------------------------------------------------------


@pytest.mark.slow
def test_session_from_bag_reruns_the_recorded_session(session_run, tmp_path):
    _, out, summary = session_run
    rerun_out = tmp_path / 'rerun'
    proc = subprocess.run(
        [sys.executable, '-m', 'exo_pneumatic', 'session', '--from-bag', str(out / 'bag'),
         '--out', str(rerun_out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert 're-running {} as: session --out {} {}'.format(
        out / 'bag', rerun_out, ' '.join(SESSION_ARGS)) in proc.stdout
    again = json.loads((rerun_out / 'summary.json').read_text())
    assert again['setup']['rerun_of'] == str(out / 'bag')
    assert again['setup']['argv'] == ['--out', str(rerun_out)] + SESSION_ARGS
    # lockstep: the same session
    assert again['cycles'] == summary['cycles'] and again['subject_id'] == SUBJECT
    assert again['mode_changes'] == summary['mode_changes']
    for key in ('patient_phases', 'switches', 'stiffness_by_phase', 'transparency_ratio'):
        assert again[key] == summary[key], key


def recorded_bag(path, setup):
    """Write a small finalised bag with ``setup`` recorded; return its path."""
    from exo_pneumatic.bag.provenance import setup_json
    from exo_pneumatic.bag.writer import BagWriter
    custom = {} if setup is None else {'setup': setup_json(setup)}
    with BagWriter(str(path), custom_data=custom) as writer:
        writer.add_topic('/exo/mode', 'std_msgs/msg/String')
        writer.write('/exo/mode', bytes(4) + b'\x01\x00\x00\x00\x00', 1)
    return str(path)


def session_setup(tmp_path, params_text='/**:\n  ros__parameters:\n    seed: 0\n'):
    """Return a session's setup with a user parameter file of ``params_text``."""
    from exo_pneumatic.bag import provenance
    params = tmp_path / 'mine.yaml'
    params.write_text(params_text)
    argv = ['--duration', '8', '--ros-args', '--params-file', str(params)]
    return provenance.make_setup('session', argv, cli.ros_args(argv),
                                 options={'duration': 8.0}), params


@pytest.mark.parametrize('case, message', [
    ('changed', 'changed since the recording'),
    ('missing', 'No such file or directory'),
    ('no-setup', 'holds no recorded setup'),
    ('record', "was recorded by 'record', not by a session"),
    ('api', 'ran through the Python API'),
    ('options', 'only --out DIR may be given with --from-bag, not --duration 9'),
    ('own-bag', 'the re-run would overwrite the bag it re-runs'),
    ('not-a-bag', 'does not exist'),
])
def test_session_from_bag_refuses_what_it_cannot_rerun_as_recorded(
        tmp_path, capsys, case, message):
    setup, params = session_setup(tmp_path)
    out = tmp_path / 'out'
    bag = tmp_path / 'recorded' / 'bag'
    extra = []
    if case == 'changed':
        params.write_text('/**:\n  ros__parameters:\n    seed: 1\n')
    elif case == 'missing':
        os.remove(params)
    elif case == 'no-setup':
        setup = None
    elif case == 'record':
        setup['program'] = 'record'
    elif case == 'api':
        setup['argv'] = setup['rclpy_args'] = None
    elif case == 'options':
        extra = ['--duration', '9']
    elif case == 'own-bag':
        out = bag.parent
    path = recorded_bag(bag, setup) if case != 'not-a-bag' else str(bag)
    status = cli.main(['--from-bag', path, '--out', str(out)] + extra)
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.startswith('session: --from-bag: ') and message in err, err
    assert not out.exists() or case == 'own-bag'
    if case == 'changed':
        assert '-    seed: 0' in err and '+    seed: 1' in err
