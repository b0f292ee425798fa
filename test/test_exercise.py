"""
Exercise files (exo_pneumatic/control/exercise.py), without ROS.

Parsing, every class of bad file, the trajectory, and the closed-loop play in the plant
(exo_pneumatic/sim/loop.py).
"""

import os
import textwrap

from exo_pneumatic.control import exercise
from exo_pneumatic.control import trajectory
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.sim.loop import ClosedLoop
import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = sorted(os.path.join(REPO, 'config', 'exercises', name)
                  for name in os.listdir(os.path.join(REPO, 'config', 'exercises'))
                  if name.endswith('.yaml'))

GOOD = """\
name: Elbow, short
description: one bend and back
mode: {mode}
joints: [right_j5, right_j3]
repetitions: 2
waypoints:
  - positions_rad: [0.5, 0.1]
    duration_s: 2
    hold_s: 0.5
  - {{positions_rad: [0.0, 0.1], duration_s: 2.0}}
"""


def parse(text, **kwargs):
    return exercise.parse_exercise(textwrap.dedent(text), 'ex.yaml', **kwargs)


@pytest.mark.parametrize('mode', [ROBOT_IN_CHARGE, ASSIST_AS_NEEDED])
def test_a_valid_file_parses_in_both_modes(mode):
    ex = parse(GOOD.format(mode=mode))
    assert ex.name == 'Elbow, short' and ex.description == 'one bend and back'
    assert ex.mode == mode
    assert ex.joints == ('right_j5', 'right_j3')
    assert ex.repetitions == 2
    assert ex.waypoints == (
        exercise.ExerciseWaypoint((0.5, 0.1), 2.0, 0.5, line=7),
        exercise.ExerciseWaypoint((0.0, 0.1), 2.0, 0.0, line=10))
    assert ex.repetition_s == 4.5 and ex.duration_s == 9.0
    assert isinstance(ex.waypoints[0].duration_s, float)


def test_the_defaults_one_repetition_no_hold_no_description():
    ex = parse("""\
        name: x
        mode: robot_in_charge
        joints: [left_j3]
        waypoints: [{positions_rad: [0.3], duration_s: 3}]
        """)
    assert ex.repetitions == 1 and ex.description == '' and ex.waypoints[0].hold_s == 0.0
    assert ex.duration_s == 3.0


def test_repetitions_are_unrolled_into_points_at_rest():
    ex = parse(GOOD.format(mode=ROBOT_IN_CHARGE))
    times, positions = ex.points()
    # each repetition: arrive (2 s), hold (0.5 s), back (2 s)
    np.testing.assert_allclose(times, [2.0, 2.5, 4.5, 6.5, 7.0, 9.0])
    np.testing.assert_allclose(positions[:, 0], [0.5, 0.5, 0.0, 0.5, 0.5, 0.0])
    arrivals, at = ex.arrivals()
    np.testing.assert_allclose(arrivals, [2.0, 4.5, 6.5, 9.0])
    np.testing.assert_allclose(at[:, 0], [0.5, 0.0, 0.5, 0.0])
    request = ex.waypoints_request(exercise.default_ranges())
    assert request.joint_names == ('right_j5', 'right_j3')
    np.testing.assert_allclose(request.velocities_rad_s, 0.0)


def test_the_trajectory_passes_every_waypoint_at_its_time_at_rest():
    ex = parse(GOOD.format(mode=ROBOT_IN_CHARGE))
    plan = ex.trajectory([0.0, 0.0])
    assert plan.duration_s == pytest.approx(9.0)
    for t, positions in zip(*ex.points()):
        np.testing.assert_allclose(plan.positions_at(t - 1e-9), positions, atol=1e-6)
        np.testing.assert_allclose(plan.velocities_at(t - 1e-9), 0.0, atol=1e-6)
    # rest to rest in 2 s over 0.5 rad: the Hermite peak is 1.5 x 0.5 / 2 rad/s, mid-way
    assert plan.peak_velocities_rad_s()[0] == pytest.approx(0.375)
    assert abs(plan.velocities_at(1.0)[0]) == pytest.approx(0.375)
    np.testing.assert_allclose(plan.positions_at(2.25), [0.5, 0.1])  # held
    assert plan.positions_at(3.5)[0] == pytest.approx(0.25)  # half-way back
    # and from elsewhere (where the session starts it): still at the waypoints on time
    plan = ex.trajectory([0.2, 0.0])
    np.testing.assert_allclose(plan.positions_at(2.0), [0.5, 0.1])


def test_the_trajectory_from_a_far_start_is_refused_as_the_follower_would():
    ex = parse(GOOD.format(mode=ROBOT_IN_CHARGE))
    with pytest.raises(trajectory.TrajectoryError) as info:
        ex.trajectory([-1.3, 0.0])  # 1.8 rad in 2 s
    assert info.value.cause == trajectory.VELOCITY_LIMIT


@pytest.mark.parametrize('path', EXAMPLES, ids=os.path.basename)
def test_the_examples_parse(path):
    ex = exercise.load_exercise(path)
    assert ex.mode == ROBOT_IN_CHARGE and ex.repetitions >= 2 and ex.source == path
    ex.trajectory([0.0] * len(ex.joints))
    assert len(EXAMPLES) == 2


# -- bad files: the line, the column and the field ---------------------------------------------

BASE = {
    'name': 'name: x',
    'mode': 'mode: robot_in_charge',
    'joints': 'joints: [right_j5]',
    'repetitions': 'repetitions: 2',
    'waypoints': 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: 2.0',
}


def with_line(key, line):
    """Return the base file with one top-level entry replaced (or added when new)."""
    entries = dict(BASE)
    entries[key] = line
    return '\n'.join(v for v in entries.values() if v is not None) + '\n'


BAD = [
    # (file text, line, column, field, words of the message)
    (with_line('colour', 'colour: red'), 8, 1, 'colour', 'unknown key; allowed: name'),
    (with_line('name', 'nam: x'), 1, 1, 'nam', 'unknown key'),
    (with_line('name', 'name: [x]'), 1, 7, 'name', 'must be text, got a list'),
    (with_line('name', 'name: "a\\tb"'), 1, 7, 'name', "control character '\\t'"),
    (with_line('name', 'name: " "'), 1, 7, 'name', 'must not be empty'),
    (with_line('name', 'name: ' + 'x' * 81), 1, 7, 'name', '81 characters, at most 80'),
    (with_line('name', None), 1, 1, 'file', "missing required key 'name'"),
    (with_line('mode', 'mode: robot'), 2, 7, 'mode', "unknown mode 'robot'; allowed: "
     'robot_in_charge, assist_as_needed'),
    (with_line('mode', 'mode: 3'), 2, 7, 'mode', 'must be text, got the whole number 3'),
    (with_line('joints', 'joints: right_j5'), 3, 9, 'joints', 'must be a list of joint names'),
    (with_line('joints', 'joints: []'), 3, 9, 'joints', 'must not be empty'),
    (with_line('joints', 'joints: [right_j9]'), 3, 10, 'joints[0]', "unknown joint 'right_j9'"),
    (with_line('joints', 'joints: [right_j5, right_j5]'), 3, 20, 'joints[1]', 'listed twice'),
    (with_line('repetitions', 'repetitions: 0'), 4, 14, 'repetitions', 'from 1 to 1000, got 0'),
    (with_line('repetitions', 'repetitions: 2.5'), 4, 14, 'repetitions',
     'must be a whole number, got the number 2.5'),
    (with_line('repetitions', 'repetitions: yes'), 4, 14, 'repetitions',
     'got the true/false value yes'),
    (with_line('waypoints', 'waypoints:'), 5, 11, 'waypoints',
     'must be a list of waypoints, got nothing (null)'),
    (with_line('waypoints', 'waypoints:\n  - [0.4]'), 6, 5, 'waypoints[0]',
     'must be a mapping of positions_rad, duration_s, hold_s'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration: 2'), 7, 5,
     'waypoints[0].duration', 'unknown key; allowed: positions_rad, duration_s, hold_s'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]'), 6, 5, 'waypoints[0]',
     "missing required key 'duration_s'"),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4, 0.1]\n    duration_s: 2'),
     6, 20, 'waypoints[0].positions_rad', '2 positions for 1 joints (right_j5)'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [1.4]\n    duration_s: 2'), 6, 21,
     'waypoints[0].positions_rad[0]', '1.4 rad is outside the range of right_j5, '
     '[-1.3090, 1.3090] rad'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [forty]\n    duration_s: 2'), 6, 21,
     'waypoints[0].positions_rad[0]', 'must be a number, got the text forty'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [.nan]\n    duration_s: 2'), 6, 21,
     'waypoints[0].positions_rad[0]', 'must be finite'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: 0'), 7, 17,
     'waypoints[0].duration_s', 'must be > 0 and at most 600 s, got 0'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: -1.0'), 7,
     17, 'waypoints[0].duration_s', 'must be > 0'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: 2\n'
               '    hold_s: -0.5'), 8, 13, 'waypoints[0].hold_s', 'must be >= 0'),
    # 0.4 rad from home in 0.5 s: 1.2 rad/s at the peak, the drives do 0.6
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: 0.5'), 7, 17,
     'waypoints[0].duration_s', 'too fast for the drives from home (0 rad, at rest)'),
    # 0.5 rad in 2 s is 0.375 rad/s from home, but the next repetition comes from -0.5 rad
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.5]\n    duration_s: 2.0\n'
               '  - positions_rad: [-0.5]\n    duration_s: 3.0'), 7, 17,
     'waypoints[0].duration_s', 'too fast for the drives from the last waypoint (the next '
     'repetition)'),
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.0]\n    duration_s: 2.6\n'
               '  - positions_rad: [1.0]\n    duration_s: 2.0'), 9, 17,
     'waypoints[1].duration_s', 'too fast for the drives from waypoints[0]: peak velocity'),
    # the acceleration too: 0.6 rad in 1.3 s is 0.69 rad/s ... and 2.1 rad/s^2
    (with_line('waypoints', 'waypoints:\n  - positions_rad: [0.3]\n    duration_s: 0.9'), 7, 17,
     'waypoints[0].duration_s', 'peak acceleration above robot_max_acceleration_rad_s2'),
    (with_line('repetitions', 'repetitions: 2\nrepetitions: 3'), 5, 1, 'repetitions',
     'given twice (first on line 4)'),
    ('name: x\nmode: robot_in_charge\n  joints: [right_j5]\n', 3, 9, '', 'not valid YAML'),
    ('name: [x\n', 2, 1, '', 'not valid YAML'),
    ('- name: x\n', 1, 1, 'file', 'must be a mapping of name, description'),
    ('', None, None, '', 'the file is empty'),
    ('a: 1\n---\nb: 2\n', 2, 1, '', 'not valid YAML: expected a single document'),
]


@pytest.mark.parametrize('text, line, column, field, words', BAD)
def test_every_bad_file_names_the_line_column_and_field(text, line, column, field, words):
    with pytest.raises(exercise.ExerciseError) as info:
        exercise.parse_exercise(text, 'bad.yaml')
    error = info.value
    assert words in str(error), str(error)
    assert (error.line, error.column, error.field) == (line, column, field), str(error)
    where = 'bad.yaml' if line is None else 'bad.yaml:{}:{}'.format(line, column)
    assert str(error).startswith(where + ': ' + (field + ': ' if field else '')), str(error)


def test_the_velocity_figure_is_named():
    with pytest.raises(exercise.ExerciseError, match=r'right_j5 1\.200 rad/s > 0\.600 rad/s'):
        exercise.parse_exercise(with_line(
            'waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: 0.5'))


def test_the_drives_limits_and_ranges_are_parameters():
    text = with_line('waypoints', 'waypoints:\n  - positions_rad: [0.4]\n    duration_s: 2.0')
    exercise.parse_exercise(text)  # 0.3 rad/s
    with pytest.raises(exercise.ExerciseError, match='peak velocity'):
        exercise.parse_exercise(text, limits=trajectory.MotionLimits(0.2, 2.0))
    ranges = exercise.default_ranges()
    ranges['right_j5'] = trajectory.JointRange(-0.2, 0.2)
    with pytest.raises(exercise.ExerciseError, match=r'outside the range of right_j5, '
                       r'\[-0\.2000, 0\.2000\]'):
        exercise.parse_exercise(text, ranges=ranges)


def test_an_unreadable_file_is_an_exercise_error(tmp_path):
    with pytest.raises(exercise.ExerciseError, match='missing.yaml: cannot read'):
        exercise.load_exercise(tmp_path / 'missing.yaml')
    (tmp_path / 'binary.yaml').write_bytes(b'\xff\xfe\x00')
    with pytest.raises(exercise.ExerciseError, match='cannot read'):
        exercise.load_exercise(tmp_path / 'binary.yaml')


@pytest.mark.parametrize('name', ['', '  ', 'a\nb', 'a\x00b', 'a\x1b[31m', 'x' * 81, 3, None])
def test_exercise_names_refused(name):
    with pytest.raises(ValueError):
        exercise.validate_exercise_name(name)


def test_exercise_names_accepted():
    for name in ('Shoulder flexion', 'Ellenbogen-Beugung (rechts) 2/3', 'x' * 80):
        assert exercise.validate_exercise_name(name) == name


# -- closed-loop play in the plant, without ROS -------------------------------------------------


def play(ex, settle_s=4.0, tail_s=1.5):
    """
    Play ``ex`` in robot_in_charge in the lockstep plant, as the follower does.

    The drives' commands are the trajectory's positions every cycle (200 Hz), from where the
    set positions are after the start; returns times from the exercise start, the
    trajectory's positions and the joints' measured positions.
    """
    loop = ClosedLoop(ex.joints, mode=ROBOT_IN_CHARGE, plant_kwargs={'seed': 1})
    loop.run(settle_s)
    columns = [loop.index(name) for name in ex.joints]
    start = [loop.controllers[i].set_position_rad for i in columns]
    plan = ex.trajectory(start)
    cycles = int(round((plan.duration_s + tail_s) * loop.rate_hz))
    times = np.arange(cycles) / loop.rate_hz
    wanted = np.zeros((cycles, len(columns)))
    measured = np.zeros((cycles, len(columns)))
    for k, t in enumerate(times):
        wanted[k] = plan.positions_at(t)
        for j, i in enumerate(columns):
            loop.controllers[i].set_command(float(wanted[k, j]))
        measured[k] = loop.plant.positions_rad[columns]
        loop.cycle()
    return times, wanted, measured


def test_the_joint_follows_the_waypoints_in_the_plant():
    ex = parse("""\
        name: short elbow
        mode: robot_in_charge
        joints: [right_j5]
        repetitions: 2
        waypoints:
          - {positions_rad: [0.5], duration_s: 2.0, hold_s: 0.5}
          - {positions_rad: [0.0], duration_s: 2.0, hold_s: 0.5}
        """)
    times, wanted, measured = play(ex)
    error = wanted[:, 0] - measured[:, 0]
    rms = float(np.sqrt(np.mean(error ** 2)))
    peak = float(np.max(np.abs(error)))
    arrivals, positions = ex.arrivals()
    at_arrival = [abs(measured[int(round(t * 200)), 0] - p[0])
                  for t, p in zip(arrivals, positions)]
    held = [abs(measured[int(round((t + 0.5) * 200)) - 1, 0] - p[0])
            for t, p in zip(arrivals, positions)]
    # it moved: the waypoints were reached, not just commanded
    assert np.max(measured[:, 0]) > 0.45 and np.min(measured[times > 3.0, 0]) < 0.05
    # the figures measured and the bounds: docs/exercises.md#measured-tracking
    assert rms < 0.035, rms
    assert peak < 0.06, peak
    assert max(at_arrival) < 0.01, at_arrival
    assert max(held) < 0.01, held


@pytest.mark.parametrize('path', EXAMPLES, ids=os.path.basename)
def test_the_examples_play_in_the_plant(path):
    ex = exercise.load_exercise(path)
    times, wanted, measured = play(ex, tail_s=1.0)
    error = np.abs(wanted - measured)
    arrivals, positions = ex.arrivals()
    rows = np.round(arrivals * 200).astype(int)
    at_arrival = np.abs(measured[rows] - positions)
    # docs/exercises.md#measured-tracking
    assert np.max(error) < 0.1, np.max(error, axis=0)
    assert np.max(at_arrival) < 0.01, np.max(at_arrival, axis=0)
    for j in range(len(ex.joints)):
        span = np.ptp(positions[:, j])
        assert np.ptp(measured[:, j]) > span - 0.06  # the whole motion, not a part of it
