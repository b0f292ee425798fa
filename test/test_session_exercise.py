"""
``session --exercise FILE --subject ID``: the timeline, the play on the stack, the metadata.

The timeline is checked without ROS; one in-process lockstep session (right arm, an example
exercise, about 20 s simulated) is shared by the tests of the play and of the metadata, which
read the bag back with the ``mcap`` package's own reader and PyYAML, not the package's code.
"""

import json
import math
import os

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.writer import BagWriter
from exo_pneumatic.control import exercise as exercise_file
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.session import cli
from exo_pneumatic.session import exercise_play
from exo_pneumatic.session.scenario import Scenario
import pytest
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHOULDER = os.path.join(REPO, 'config', 'exercises', 'shoulder_flexion.yaml')
ELBOW = os.path.join(REPO, 'config', 'exercises', 'elbow_flexion_extension.yaml')


# -- the timeline (no ROS) ----------------------------------------------------------------------


@pytest.mark.parametrize('path', [SHOULDER, ELBOW], ids=os.path.basename)
def test_the_exercise_replaces_the_reach_and_sets_the_robot_phase(path):
    ex = exercise_file.load_exercise(path)
    plain = Scenario(30.0, arm_joints(['right']))
    scenario = Scenario(30.0, arm_joints(['right']))
    start_s, end_s = exercise_play.fit_exercise(scenario, ex)
    names = [p[0] for p in scenario.phases]
    assert names == [p[0] for p in plain.phases]
    robot = names.index('robot')
    _, mode, t2, t3 = scenario.phases[robot]
    assert mode == ex.mode and t2 == plain.phases[robot][2]
    assert start_s == pytest.approx(t2 + plain.switch_window_s)
    assert end_s == pytest.approx(start_s + ex.duration_s)
    against = plain.phases[robot][3] - plain.reach_end_s
    assert t3 == pytest.approx(end_s + exercise_play.TAIL_S + against)
    shift = t3 - plain.phases[robot][3]
    assert scenario.duration_s == pytest.approx(30.0 + shift)
    # the phases still tile the session; those before keep their times, those after move
    for before, after in zip(scenario.phases[:-1], scenario.phases[1:]):
        assert before[3] == pytest.approx(after[2])
    assert scenario.phases[:robot] == plain.phases[:robot]
    assert scenario.phases[-1][3] == pytest.approx(scenario.duration_s)
    plain_end = plain.phases[robot][3]
    assert scenario.mode_requests == [
        (t + shift if t >= plain_end else t, ex.mode if t == t2 else mode)
        for t, mode in plain.mode_requests]
    assert (t3, PATIENT_IN_CHARGE) in scenario.mode_requests
    # no reach: nothing on /exo/joint_command from the script; the patient against the robot
    # as long as before, after the exercise
    assert scenario.commands == []
    against_robot = [i for i, segment in enumerate(plain.motion) if t2 <= segment[0] < plain_end]
    assert len(against_robot) == 1
    i = against_robot[0]
    r_start, r_end, r_mode = scenario.motion[i]
    assert r_mode == ex.mode and r_start == pytest.approx(end_s + exercise_play.TAIL_S)
    assert r_end - r_start == pytest.approx(plain.motion[i][1] - plain.motion[i][0])
    assert scenario.motion[:i] == plain.motion[:i]
    for after, before in zip(scenario.motion[i + 1:], plain.motion[i + 1:]):
        assert after[:2] == pytest.approx((before[0] + shift, before[1] + shift))
        assert after[2] == before[2]
    assert scenario.patient_targets(0.5 * (start_s + end_s)) is None  # relaxed meanwhile


def test_an_exercise_of_a_joint_not_run_is_refused():
    with pytest.raises(ValueError, match=r'moves right_j3, not run in this session.*--arms'):
        exercise_play.fit_exercise(Scenario(30.0, arm_joints(['left'])),
                                   exercise_file.load_exercise(SHOULDER))


def test_the_trajectory_message_is_the_exercise_unrolled_at_rest():
    ex = exercise_file.load_exercise(ELBOW)
    message = exercise_play.trajectory_message(ex)
    times, positions = ex.points()
    assert list(message.joint_names) == ['right_j3', 'right_j5']
    assert len(message.points) == len(times) == 8  # 2 repetitions x 2 waypoints x 2 (hold)
    for point, t, row in zip(message.points, times, positions):
        assert point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec == \
            pytest.approx(t, abs=1e-9)
        assert list(point.positions) == list(row) and list(point.velocities) == [0.0, 0.0]
    assert message.points[0].time_from_start.sec == 3
    assert message.points[0].time_from_start.nanosec == 500_000_000


def test_an_assist_as_needed_file_is_loaded_in_its_mode(tmp_path):
    # The session plays every mode a file may name: they are all modes of the drives.
    assert set(exercise_file.EXERCISE_MODES) <= set(MODES)
    path = tmp_path / 'aan.yaml'
    path.write_text(open(SHOULDER).read().replace('mode: robot_in_charge',
                                                  'mode: assist_as_needed'))
    assert exercise_play.load(path).mode == ASSIST_AS_NEEDED


# -- the command line ---------------------------------------------------------------------------


@pytest.mark.parametrize('argv, words', [
    (['--subject', ''], '--subject: subject id must not be empty'),
    (['--subject', 'P01\n7'], "control character '\\n' at position 4"),
    (['--subject', '../etc'], 'must start with a letter or a digit'),
    (['--subject', 'P 17'], "' ' is not allowed"),
    (['--subject', 'a/b'], "'/' is not allowed"),
    (['--subject', 'x' * 65], '65 characters, at most 64'),
    (['--exercise', 'no-such-file.yaml'], '--exercise: no-such-file.yaml: cannot read'),
])
def test_bad_subject_or_exercise_exits_2_before_anything_starts(argv, words, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(argv + ['--out', str(tmp_path / 'out')])
    assert info.value.code == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_a_bad_exercise_file_exits_2_naming_its_line(tmp_path, capsys):
    path = tmp_path / 'bad.yaml'
    path.write_text(open(SHOULDER).read().replace('duration_s: 2.5  ', 'duration_s: 0.5  '))
    with pytest.raises(SystemExit) as info:
        cli.main(['--exercise', str(path)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert '{}:10:17: waypoints[0].duration_s: too fast for the drives'.format(path) in err


def test_help_names_the_options(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(['--help'])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert '--exercise FILE' in out and '--subject ID' in out
    assert 'shoulder_flexion.yaml' in out


@pytest.mark.parametrize('subject', ['P017', 'subject-3', '2026.12_A', 'x' * 64])
def test_subject_ids_accepted(subject):
    assert bag_metadata.validate_subject_id(subject) == subject


# -- the metadata in a bag, read back by the mcap package ---------------------------------------


def _mcap_metadata(path):
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        return {record.name: dict(record.metadata)
                for record in make_reader(stream).iter_metadata()}


def test_the_writer_puts_the_metadata_in_every_file_even_unfinished(tmp_path):
    from mcap.exceptions import EndOfFile
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader
    custom = {'subject_id': 'P017', 'exercise': 'Shoulder flexion'}
    writer = BagWriter(str(tmp_path / 'bag'), custom_data=custom)
    writer.add_topic('/x', 'std_msgs/msg/Float64', '', definition='float64 data')
    writer.write('/x', b'\x00\x01\x00\x00' + bytes(8), 1)
    name = os.path.join(str(tmp_path / 'bag'), 'bag_0.mcap')
    # not closed: a killed recorder's file still holds it (read as a stream, no summary)
    records = []
    with open(name, 'rb') as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Metadata):
                    records.append((record.name, dict(record.metadata)))
        except EndOfFile:
            pass  # where the file ends while it is written
    assert records == [('exo_pneumatic', custom)]
    writer.close()
    assert _mcap_metadata(name)['exo_pneumatic'] == custom
    info = yaml.safe_load(open(tmp_path / 'bag' / 'metadata.yaml'))
    assert info['rosbag2_bagfile_information']['custom_data'] == custom


def test_a_killed_recording_keeps_the_metadata_through_recover(tmp_path):
    import shutil
    from exo_pneumatic.bag.recovery import recover
    custom = {'subject_id': 'P017', 'exercise': 'Elbow flexion-extension'}
    writer = BagWriter(str(tmp_path / 'live'), custom_data=custom, chunk_size_bytes=64)
    writer.add_topic('/x', 'std_msgs/msg/Float64', '', definition='float64 data')
    for k in range(20):
        writer.write('/x', b'\x00\x01\x00\x00' + bytes(8), 1000 + k)
    writer.flush()
    # what a SIGKILL leaves: the file as written so far, no summary, no metadata.yaml
    (tmp_path / 'killed').mkdir()
    shutil.copy(tmp_path / 'live' / 'live_0.mcap', tmp_path / 'killed' / 'killed_0.mcap')
    writer.close()
    result = recover(str(tmp_path / 'killed'))
    assert result['repaired'] == ['killed_0.mcap']
    info = yaml.safe_load((tmp_path / 'killed' / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['custom_data'] == custom
    assert _mcap_metadata(str(tmp_path / 'killed' / 'killed_0.mcap'))['exo_pneumatic'] == custom


def test_the_recorder_refuses_a_bad_subject_id(ros_context, tmp_path):
    from exo_pneumatic.bag.record_node import Recorder
    with pytest.raises(ValueError, match="'/' is not allowed"):
        Recorder(context=ros_context, output=str(tmp_path / 'bag'), subject_id='P0/x')
    with pytest.raises(ValueError, match='exercise .*: control character'):
        Recorder(context=ros_context, output=str(tmp_path / 'bag2'), exercise='a\x1bb')
    assert not (tmp_path / 'bag').exists() and not (tmp_path / 'bag2').exists()


# -- one session with an example exercise --------------------------------------------------------


@pytest.fixture(scope='module')
def exercise_session(tmp_path_factory):
    import rclpy
    from rclpy.context import Context
    out = tmp_path_factory.mktemp('exercise') / 'out'
    options = cli.build_parser().parse_args(
        ['--duration', '8', '--arms', 'right', '--out', str(out), '--subject', 'P017',
         '--exercise', SHOULDER])
    context = Context()
    rclpy.init(context=context)
    lines = []
    try:
        summary = cli.run_session(context, options, out=lines.append)
    finally:
        rclpy.try_shutdown(context=context)
    return summary, out, lines


@pytest.mark.slow
def test_the_session_plays_the_exercise_and_the_joint_follows(exercise_session):
    summary, out, lines = exercise_session
    ex = summary['exercise']
    assert ex['name'] == 'Shoulder flexion' and ex['mode'] == ROBOT_IN_CHARGE
    assert ex['played'] is True and ex['file'] == SHOULDER
    assert ex['sent_at_s'] == pytest.approx(ex['start_s'], abs=0.01)
    robot = [p for p in summary['scenario']['phases'] if p['name'] == 'robot'][0]
    assert robot['start_s'] < ex['start_s'] < ex['end_s'] < robot['end_s']
    assert summary['duration_s'] == pytest.approx(summary['scenario']['phases'][-1]['end_s'])
    assert summary['cycles'] == math.ceil(summary['duration_s'] * 200 - 1e-6) + 1
    joint = ex['joints']['right_j3']
    # lockstep, right arm; the figures measured and the bounds: docs/exercises.md
    assert joint['max_rad'] > 0.57 and joint['min_rad'] < 0.03  # it went up and down
    assert joint['tracking_rms_rad'] < 0.04, joint
    assert joint['tracking_max_rad'] < 0.08, joint
    assert joint['waypoint_error_max_rad'] < 0.02, joint
    assert joint['final_error_rad'] < 0.02, joint
    assert list(ex['joints']) == ['right_j3']
    assert any(line.startswith("exercise 'Shoulder flexion'") for line in lines)
    assert json.loads((out / 'summary.json').read_text())['exercise'] == ex


@pytest.mark.slow
def test_the_subject_and_exercise_are_in_the_summary_and_the_bag(exercise_session):
    from mcap.reader import make_reader
    summary, out, lines = exercise_session
    assert summary['subject_id'] == 'P017'
    bag = out / 'bag'
    expected = {'subject_id': 'P017', 'exercise': 'Shoulder flexion'}
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert {k: info['custom_data'][k] for k in expected} == expected
    files = sorted(str(path) for path in bag.glob('*.mcap'))
    assert files
    for name in files:
        records = _mcap_metadata(name)
        assert {k: records['exo_pneumatic'][k] for k in expected} == expected
        serialized = yaml.safe_load(records['rosbag2']['serialized_metadata'])
        assert {k: serialized['custom_data'][k] for k in expected} == expected
    # the trajectory went through the follower's topic, once
    with open(files[0], 'rb') as stream:
        summary_section = make_reader(stream).get_summary()
    channels = {c.id: c.topic for c in summary_section.channels.values()}
    counts = {channels[k]: v
              for k, v in summary_section.statistics.channel_message_counts.items()}
    assert counts['/exo/joint_trajectory'] == 1
    from exo_pneumatic.bag.cli import info_text
    text = info_text(str(bag))
    assert 'Custom data:       exercise: Shoulder flexion' in text
    assert 'subject_id: P017' in text
