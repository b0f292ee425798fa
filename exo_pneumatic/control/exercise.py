"""
Exercise files without ROS: parse, validate and turn into a trajectory.

An exercise file is a YAML mapping a therapist writes by hand (docs/exercises.md)::

    name: Shoulder flexion
    mode: robot_in_charge
    joints: [right_j3]
    repetitions: 3
    waypoints:
      - {positions_rad: [0.6], duration_s: 2.5, hold_s: 1.0}
      - {positions_rad: [0.0], duration_s: 2.5}

Each waypoint is reached ``duration_s`` after the previous one (the first from where the
joints are when the exercise starts), at rest (zero velocity), and held ``hold_s``; the
waypoints are played ``repetitions`` times in a row.  Every problem of a file raises an
:class:`ExerciseError` naming the file, the line and column (1-based, from the YAML node
marks of :func:`yaml.compose`) and the field.

The trajectory is that of :mod:`exo_pneumatic.control.trajectory`: a cubic Hermite spline with
zero velocity at every waypoint, checked against the joints' ranges and the drives' motion
limits (:func:`~exo_pneumatic.control.trajectory.check_limits`) segment by segment, so that a
segment too fast for the drives is named by its line.  Only PyYAML, numpy and scipy: no
rclpy, no messages.
"""

from __future__ import annotations

from collections.abc import Iterator
from collections.abc import Mapping
from collections.abc import Sequence
import dataclasses
import math
import os
from typing import Any
from typing import Optional
from typing import Union

from exo_pneumatic.control import trajectory
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
import numpy as np
import yaml

EXERCISE_MODES = (ROBOT_IN_CHARGE, ASSIST_AS_NEEDED)
"""The modes an exercise may be played in."""

HOME_RAD = 0.0
"""Where the first segment is checked from (the stroke centre, a drive's initial set position)."""

MAX_NAME_LENGTH = 80
MAX_REPETITIONS = 1000
MAX_SEGMENT_S = 600.0
"""Longest duration_s or hold_s of one waypoint, s (a longer one is surely a typo)."""

TOP_KEYS = ('name', 'description', 'mode', 'joints', 'repetitions', 'waypoints')
REQUIRED_TOP_KEYS = ('name', 'mode', 'joints', 'waypoints')
WAYPOINT_KEYS = ('positions_rad', 'duration_s', 'hold_s')
REQUIRED_WAYPOINT_KEYS = ('positions_rad', 'duration_s')

_INT_TAG = 'tag:yaml.org,2002:int'
_FLOAT_TAG = 'tag:yaml.org,2002:float'
_STR_TAG = 'tag:yaml.org,2002:str'


class ExerciseError(ValueError):
    """
    A refused exercise file.

    :param message: what is wrong and what is allowed.
    :param source: the file name (or ``<string>``).
    :param line: 1-based line, or None when the problem has no place in the file.
    :param column: 1-based column, or None.
    :param field: the field, e.g. ``waypoints[2].duration_s``, or ``''``.
    """

    def __init__(self, message: str, source: str = '<string>', line: Optional[int] = None,
                 column: Optional[int] = None, field: str = '') -> None:
        where = source
        if line is not None:
            where += ':{}'.format(line)
            if column is not None:
                where += ':{}'.format(column)
        super().__init__('{}: {}{}'.format(where, field + ': ' if field else '', message))
        self.source = source
        self.line = line
        self.column = column
        self.field = field
        self.reason = message


def validate_exercise_name(name: object) -> str:
    """
    Return ``name`` if it is a valid exercise name.

    1 to :data:`MAX_NAME_LENGTH` characters, any printable text (spaces too), not only
    white space, no control characters (they would corrupt logs and metadata).

    :raises ValueError: naming the problem.
    """
    if not isinstance(name, str):
        raise ValueError('must be text, got {}'.format(type(name).__name__))
    if not name.strip():
        raise ValueError('must not be empty')
    for index, char in enumerate(name):
        if not char.isprintable():
            raise ValueError('control character {!r} at position {}'.format(char, index + 1))
    if len(name) > MAX_NAME_LENGTH:
        raise ValueError('{} characters, at most {}'.format(len(name), MAX_NAME_LENGTH))
    return name


@dataclasses.dataclass(frozen=True)
class ExerciseWaypoint:
    """
    One waypoint: where to go, how fast, how long to stay.

    :param positions_rad: one position per joint of the exercise, rad.
    :param duration_s: time to reach it from the previous waypoint (at rest there), s.
    :param hold_s: time it is held once reached, s.
    :param line: 1-based line of the waypoint in its file (0: not from a file).
    """

    positions_rad: tuple[float, ...]
    duration_s: float
    hold_s: float = 0.0
    line: int = 0


@dataclasses.dataclass(frozen=True)
class Exercise:
    """
    A validated exercise.

    :param name: what the therapist calls it.
    :param mode: :data:`ROBOT_IN_CHARGE` or :data:`ASSIST_AS_NEEDED`.
    :param joints: the joints it moves, in the order of the positions.
    :param waypoints: the waypoints of one repetition.
    :param repetitions: how many times the waypoints are played in a row (>= 1).
    :param description: free text.
    :param source: the file it came from (``<string>`` if none).
    """

    name: str
    mode: str
    joints: tuple[str, ...]
    waypoints: tuple[ExerciseWaypoint, ...]
    repetitions: int = 1
    description: str = ''
    source: str = '<string>'

    @property
    def repetition_s(self) -> float:
        """Return the length of one repetition, s."""
        return float(sum(w.duration_s + w.hold_s for w in self.waypoints))

    @property
    def duration_s(self) -> float:
        """Return the length of the whole exercise (every repetition), s."""
        return self.repetitions * self.repetition_s

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the unrolled points: times from the start, s ``(n,)``, and positions, rad.

        A held waypoint gives two points (arrival, end of the hold); every point is at rest.
        """
        times = []
        positions = []
        for arrival_s, hold_s, position in self._timeline():
            times.append(arrival_s)
            positions.append(position)
            if hold_s > 0.0:
                times.append(arrival_s + hold_s)
                positions.append(position)
        return np.array(times, dtype=float), np.array(positions, dtype=float)

    def arrivals(self) -> tuple[np.ndarray, np.ndarray]:
        """Return each waypoint's arrival time from the start, s, and its positions, rad."""
        timeline = list(self._timeline())
        return (np.array([arrival for arrival, _, _ in timeline], dtype=float),
                np.array([position for _, _, position in timeline], dtype=float))

    def _timeline(self) -> Iterator[tuple[float, float, tuple[float, ...]]]:
        """Yield ``(arrival_s, hold_s, positions_rad)`` of every waypoint, repetitions unrolled."""
        t = 0.0
        for _ in range(self.repetitions):
            for waypoint in self.waypoints:
                t += waypoint.duration_s
                yield t, waypoint.hold_s, waypoint.positions_rad
                t += waypoint.hold_s

    def waypoints_request(self, ranges: Mapping[str, trajectory.JointRange]
                          ) -> trajectory.Waypoints:
        """
        Return the request of the whole exercise (repetitions unrolled), at rest everywhere.

        :param ranges: the joints' ranges.
        :raises trajectory.TrajectoryError: when the follower would refuse it.
        """
        times, positions = self.points()
        velocities = np.zeros_like(positions)
        return trajectory.make_waypoints(self.joints, times.tolist(), positions.tolist(),
                                         velocities.tolist(), ranges)

    def trajectory(self, start_positions_rad: Sequence[float],
                   ranges: Optional[Mapping[str, trajectory.JointRange]] = None,
                   limits: Optional[trajectory.MotionLimits] = None) -> trajectory.Trajectory:
        """
        Return the exercise's trajectory from ``start_positions_rad``, checked.

        :param start_positions_rad: where the joints' commands are at the start, rad.
        :param ranges: the joints' ranges (default: the package defaults).
        :param limits: the drives' motion limits (default: the drives' defaults).
        :raises trajectory.TrajectoryError: when the drives cannot follow it from there.
        """
        ranges = default_ranges(self.joints) if ranges is None else ranges
        limits = trajectory.MotionLimits() if limits is None else limits
        return trajectory.plan(self.waypoints_request(ranges), start_positions_rad, None,
                               ranges, limits)


def default_ranges(joints: Sequence[str] = JOINT_NAMES) -> dict[str, trajectory.JointRange]:
    """Return the package's default range of each joint."""
    ranges = {}
    for name in joints:
        spec = default_spec(name)
        ranges[name] = trajectory.JointRange(spec.lower_rad, spec.upper_rad)
    return ranges


# -- parsing ------------------------------------------------------------------------------------


class _Parser:
    """Walks the composed YAML nodes; every error names the node's line and column."""

    def __init__(self, loader: yaml.SafeLoader, source: str) -> None:
        self.loader = loader
        self.source = source

    def error(self, node: Optional[yaml.Node], field: str, message: str) -> ExerciseError:
        if node is None:
            return ExerciseError(message, self.source, field=field)
        mark = node.start_mark
        return ExerciseError(message, self.source, mark.line + 1, mark.column + 1, field)

    def mapping(self, node: yaml.Node, field: str, allowed: Sequence[str],
                required: Sequence[str]) -> dict[str, tuple[yaml.Node, yaml.Node]]:
        if not isinstance(node, yaml.MappingNode):
            raise self.error(node, field or 'file', 'must be a mapping of {} (key: value '
                             'lines), got {}'.format(', '.join(allowed), _kind(node)))
        entries: dict[str, tuple[yaml.Node, yaml.Node]] = {}
        for key, value in node.value:
            name = key.value if isinstance(key, yaml.ScalarNode) else None
            where = '{}.{}'.format(field, name) if field else str(name)
            if not isinstance(name, str) or name not in allowed:
                raise self.error(key, where, 'unknown key; allowed: {}'.format(
                    ', '.join(allowed)))
            if name in entries:
                raise self.error(key, where, 'given twice (first on line {})'.format(
                    entries[name][0].start_mark.line + 1))
            entries[name] = (key, value)
        for name in required:
            if name not in entries:
                raise self.error(node, field or 'file', 'missing required key {!r}'.format(
                    name))
        return entries

    def sequence(self, node: yaml.Node, field: str, what: str) -> list[yaml.Node]:
        if not isinstance(node, yaml.SequenceNode):
            raise self.error(node, field, 'must be a list of {}, got {}'.format(
                what, _kind(node)))
        if not node.value:
            raise self.error(node, field, 'must not be empty')
        return list(node.value)

    def text(self, node: yaml.Node, field: str) -> str:
        if not isinstance(node, yaml.ScalarNode) or node.tag != _STR_TAG:
            raise self.error(node, field, 'must be text, got {}'.format(_kind(node)))
        return str(node.value)

    def number(self, node: yaml.Node, field: str) -> float:
        if not isinstance(node, yaml.ScalarNode) or node.tag not in (_INT_TAG, _FLOAT_TAG):
            raise self.error(node, field, 'must be a number, got {}'.format(_kind(node)))
        value = float(self.loader.construct_object(node))
        if not math.isfinite(value):
            raise self.error(node, field, 'must be finite, got {}'.format(node.value))
        return value

    def integer(self, node: yaml.Node, field: str) -> int:
        if not isinstance(node, yaml.ScalarNode) or node.tag != _INT_TAG:
            raise self.error(node, field, 'must be a whole number, got {}'.format(
                _kind(node)))
        return int(self.loader.construct_object(node))


def _kind(node: yaml.Node) -> str:
    """Return what a node is, in words, for an error message."""
    if isinstance(node, yaml.MappingNode):
        return 'a mapping'
    if isinstance(node, yaml.SequenceNode):
        return 'a list'
    names = {_INT_TAG: 'the whole number', _FLOAT_TAG: 'the number', _STR_TAG: 'the text',
             'tag:yaml.org,2002:bool': 'the true/false value', 'tag:yaml.org,2002:null':
             'nothing (null)'}
    if node.tag == 'tag:yaml.org,2002:null':
        return names[node.tag]
    return '{} {}'.format(names.get(node.tag, 'the value'), node.value)


def parse_exercise(text: str, source: str = '<string>',
                   ranges: Optional[Mapping[str, trajectory.JointRange]] = None,
                   limits: Optional[trajectory.MotionLimits] = None) -> Exercise:
    """
    Parse and validate an exercise from YAML text.

    :param text: the YAML document.
    :param source: the name errors give for it (the file name).
    :param ranges: the joints' ranges (default: the package defaults of
        :mod:`exo_pneumatic.model.joints`).
    :param limits: the drives' motion limits (default: the drives' defaults).
    :raises ExerciseError: naming the line, the column and the field of the first problem.
    """
    ranges = default_ranges() if ranges is None else ranges
    limits = trajectory.MotionLimits() if limits is None else limits
    loader = yaml.SafeLoader(text)
    try:
        try:
            root = loader.get_single_node()
        except yaml.MarkedYAMLError as error:
            mark = error.problem_mark or error.context_mark
            problem = ' '.join(p for p in (error.context, error.problem) if p)
            raise ExerciseError('not valid YAML: {}'.format(problem), source,
                                mark.line + 1 if mark else None,
                                mark.column + 1 if mark else None) from None
        if root is None:
            raise ExerciseError('the file is empty; an exercise needs {}'.format(
                ', '.join(REQUIRED_TOP_KEYS)), source)
        return _parse_root(_Parser(loader, source), root, ranges, limits)
    finally:
        loader.dispose()


def load_exercise(path: Union[str, os.PathLike[str]],
                  ranges: Optional[Mapping[str, trajectory.JointRange]] = None,
                  limits: Optional[trajectory.MotionLimits] = None) -> Exercise:
    """
    Read, parse and validate an exercise file.

    :param path: the file.
    :param ranges: see :func:`parse_exercise`.
    :param limits: see :func:`parse_exercise`.
    :raises ExerciseError: for a file that cannot be read, or any problem in it.
    """
    source = os.fspath(path)
    try:
        with open(source, encoding='utf-8') as stream:
            text = stream.read()
    except (OSError, UnicodeDecodeError) as error:
        raise ExerciseError('cannot read: {}'.format(error), source) from None
    return parse_exercise(text, source, ranges, limits)


def _parse_root(p: _Parser, root: yaml.Node, ranges: Mapping[str, trajectory.JointRange],
                limits: trajectory.MotionLimits) -> Exercise:
    top = p.mapping(root, '', TOP_KEYS, REQUIRED_TOP_KEYS)
    name_node = top['name'][1]
    name = p.text(name_node, 'name')
    try:
        validate_exercise_name(name)
    except ValueError as error:
        raise p.error(name_node, 'name', str(error)) from None
    description = p.text(top['description'][1], 'description') if 'description' in top else ''
    mode_node = top['mode'][1]
    mode = p.text(mode_node, 'mode')
    if mode not in EXERCISE_MODES:
        raise p.error(mode_node, 'mode', 'unknown mode {!r}; allowed: {}'.format(
            mode, ', '.join(EXERCISE_MODES)))
    joints_node = top['joints'][1]
    joints = []
    for k, node in enumerate(p.sequence(joints_node, 'joints', 'joint names')):
        field = 'joints[{}]'.format(k)
        joint = p.text(node, field)
        if joint not in ranges:
            raise p.error(node, field, 'unknown joint {!r}; joints are {}'.format(
                joint, ', '.join(ranges)))
        if joint in joints:
            raise p.error(node, field, 'joint {} listed twice'.format(joint))
        joints.append(joint)
    repetitions = 1
    if 'repetitions' in top:
        node = top['repetitions'][1]
        repetitions = p.integer(node, 'repetitions')
        if not 1 <= repetitions <= MAX_REPETITIONS:
            raise p.error(node, 'repetitions', 'must be from 1 to {}, got {}'.format(
                MAX_REPETITIONS, repetitions))
    waypoints = []
    for k, node in enumerate(p.sequence(top['waypoints'][1], 'waypoints', 'waypoints')):
        waypoints.append(_parse_waypoint(p, node, 'waypoints[{}]'.format(k), joints, ranges))
    exercise = Exercise(name=name, mode=mode, joints=tuple(joints), waypoints=tuple(waypoints),
                        repetitions=repetitions, description=description, source=p.source)
    _check_segments(p, exercise, top['waypoints'][1], ranges, limits)
    return exercise


def _parse_waypoint(p: _Parser, node: yaml.Node, field: str, joints: Sequence[str],
                    ranges: Mapping[str, trajectory.JointRange]) -> ExerciseWaypoint:
    entries = p.mapping(node, field, WAYPOINT_KEYS, REQUIRED_WAYPOINT_KEYS)
    positions_node = entries['positions_rad'][1]
    where = field + '.positions_rad'
    items = p.sequence(positions_node, where, 'positions, one per joint, rad')
    if len(items) != len(joints):
        raise p.error(positions_node, where, '{} positions for {} joints ({}); give one per '
                      'joint, in the order of joints'.format(len(items), len(joints),
                                                             ', '.join(joints)))
    positions = []
    for j, item in enumerate(items):
        value = p.number(item, '{}[{}]'.format(where, j))
        span = ranges[joints[j]]
        if not span.lower_rad <= value <= span.upper_rad:
            raise p.error(item, '{}[{}]'.format(where, j), '{:g} rad is outside the range of '
                          '{}, [{:.4f}, {:.4f}] rad'.format(value, joints[j], span.lower_rad,
                                                            span.upper_rad))
        positions.append(value)
    durations = {}
    for key in ('duration_s', 'hold_s'):
        if key not in entries:
            continue
        value_node = entries[key][1]
        value = p.number(value_node, '{}.{}'.format(field, key))
        positive = key == 'duration_s'
        if (value <= 0.0 if positive else value < 0.0) or value > MAX_SEGMENT_S:
            raise p.error(value_node, '{}.{}'.format(field, key), 'must be {} 0 and at most '
                          '{:g} s, got {:g}'.format('>' if positive else '>=', MAX_SEGMENT_S,
                                                    value))
        durations[key] = value
    return ExerciseWaypoint(tuple(positions), durations['duration_s'],
                            durations.get('hold_s', 0.0), node.start_mark.line + 1)


def _check_segments(p: _Parser, exercise: Exercise, waypoints_node: yaml.Node,
                    ranges: Mapping[str, trajectory.JointRange],
                    limits: trajectory.MotionLimits) -> None:
    """
    Refuse a segment the drives cannot follow, naming its waypoint.

    Every point is at rest, so the segments of the Hermite spline are independent: each is
    checked alone, with the follower's own check, from the previous waypoint (the first
    from :data:`HOME_RAD`, and again from the last waypoint when it repeats).
    """
    nodes = list(waypoints_node.value)
    home = [HOME_RAD] * len(exercise.joints)
    first = [(home, 'from home ({:g} rad, at rest), where it is checked from'.format(
        HOME_RAD))]
    if exercise.repetitions > 1:
        first.append((list(exercise.waypoints[-1].positions_rad),
                      'from the last waypoint (the next repetition)'))
    rest = [0.0] * len(exercise.joints)
    for k, waypoint in enumerate(exercise.waypoints):
        starts = first if k == 0 else [(list(exercise.waypoints[k - 1].positions_rad),
                                        'from waypoints[{}]'.format(k - 1))]
        request = trajectory.make_waypoints(exercise.joints, [waypoint.duration_s],
                                            [list(waypoint.positions_rad)], [rest], ranges)
        for start, origin in starts:
            try:
                trajectory.plan(request, start, None, ranges, limits)
            except trajectory.TrajectoryError as error:
                raise p.error(_duration_node(nodes[k]), 'waypoints[{}].duration_s'.format(k),
                              'too fast for the drives {}: {}; make duration_s '
                              'longer'.format(origin, error)) from None


def _duration_node(node: yaml.Node) -> yaml.Node:
    for key, value in node.value:
        if key.value == 'duration_s':
            return value
    return node


def summary_dict(exercise: Exercise) -> dict[str, Any]:
    """Return the exercise as plain data (for summary.json)."""
    return {
        'name': exercise.name, 'mode': exercise.mode, 'joints': list(exercise.joints),
        'repetitions': exercise.repetitions, 'duration_s': exercise.duration_s,
        'file': exercise.source,
        'waypoints': [{'positions_rad': list(w.positions_rad), 'duration_s': w.duration_s,
                       'hold_s': w.hold_s} for w in exercise.waypoints],
    }
