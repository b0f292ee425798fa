"""
``calibrate``: fit each joint's gravity model on a running stack and write a parameter file.

Per joint (one at a time, the others hold where they are) the arm is held in robot_in_charge
at ``--positions`` set points across the range, each approached from below and from above;
at rest the static pneumatic torque from the measured line pressures is taken, and
``m g l cos(theta - horizontal)`` is fitted (:mod:`exo_pneumatic.control.gravity_calibration`).
The result is a ROS parameter file (``/**: ros__parameters: <joint>: {mass_kg,
horizontal_rad}``, the mass for the ``com_m`` the drives use) to load after the package's
parameter file.  Afterwards the joints go back to where they were and the mode manager back
to the mode it was in.  A joint that does not settle, or a fit that does not explain its
data, is an error: exit status 1, no file.  See docs/calibration.md.
"""

import argparse
from collections.abc import Callable
from collections.abc import Mapping
from collections.abc import Sequence
import dataclasses
import datetime
import os
import sys
import tempfile
import textwrap
import time
from typing import Any

from exo_pneumatic.calibration.calibrator import CalibrationPlan
from exo_pneumatic.calibration.calibrator import Calibrator
from exo_pneumatic.calibration.calibrator import GRAPH_WAIT_S
from exo_pneumatic.calibration.calibrator import JointResult
from exo_pneumatic.control.gravity_calibration import CalibrationError
from exo_pneumatic.control.gravity_calibration import SettleConfig
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.ros.stack_options import default_params_file
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.node_parameters import JOINT_FIELDS
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
import yaml

DEFAULT_OUT = os.path.join('out', 'calibration', 'gravity.yaml')

DISCOVERY_WAIT_S = 3.0
"""How long ``calibrate`` looks for the running drives when ``--joints`` is not given, s."""

SPEC_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(JointSpec) if f.name != 'name')


def _flatten(values: Mapping[str, Any] | None, prefix: str = '') -> dict[str, Any]:
    # the values of a parsed YAML file: any YAML scalar or list
    flat: dict[str, Any] = {}
    for key, value in (values or {}).items():
        name = prefix + str(key)
        if isinstance(value, dict):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def drive_parameters(paths: Sequence[str], joint: str) -> dict[str, Any]:
    """
    Return the parameters the drive of ``joint`` gets from parameter files, flattened.

    The files are read in order, later values winning, each as rcl reads it: the ``/**``
    section, then the drive's own (``<joint>_drive``).

    :param paths: parameter files (YAML).
    :param joint: the joint name.
    :returns: ``{name: value}``, e.g. ``{'geometry.s1_m2': 0.000804, 'right_j5.com_m': 0.15}``.
    :raises ValueError: for a file that is not a ROS parameter file.
    """
    values: dict[str, Any] = {}
    for path in paths:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream) or {}
        if not isinstance(data, dict):
            raise ValueError('{}: not a ROS parameter file'.format(path))
        for section in ('/**', joint + '_drive', '/' + joint + '_drive'):
            params = data.get(section)
            params = params.get('ros__parameters') if isinstance(params, dict) else None
            if isinstance(params, dict):
                values.update(_flatten(params))
    return values


def drive_model(paths: Sequence[str], joint: str) -> tuple[JointSpec, DriveGeometry]:
    """
    Return the ``(JointSpec, DriveGeometry)`` the drive of ``joint`` runs with.

    :param paths: the parameter files the drives load, in order.
    :raises ValueError: for an invalid file or values.
    """
    values = drive_parameters(paths, joint)
    spec = default_spec(joint)
    overrides: dict[str, Any] = {  # JointSpec fields (floats), for dataclasses.replace
        field: float(values[joint + '.' + field]) for field in SPEC_FIELD_NAMES
        if joint + '.' + field in values}
    spec = dataclasses.replace(spec, **overrides)
    base = DriveGeometry()
    geometry = DriveGeometry(**{
        field.name: float(values.get('geometry.' + field.name, getattr(base, field.name)))
        for field in dataclasses.fields(DriveGeometry)})
    return spec, geometry


def parameter_file_text(results: Mapping[str, JointResult], specs: Mapping[str, JointSpec],
                        sources: Sequence[str] = ()) -> str:
    """
    Return the YAML text of the calibrated parameters.

    :param results: ``{joint: JointResult}`` with their fits.
    :param specs: ``{joint: JointSpec}`` the drives use (their ``com_m``).
    :param sources: the parameter files the drives' ``com_m`` came from, for the header.
    :raises CalibrationError: for a mass or an offset outside the drives' parameter ranges.
    """
    params: dict[str, dict[str, float]] = {}
    lines = ['# Gravity calibration written by `calibrate` on {} UTC.'.format(
        datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M:%S')),
        '# Load it after the package parameter file: --params-file <config> --params-file '
        '<this file>.',
        '# mass_kg is for the com_m of {}.'.format(', '.join(sources) or 'the defaults')]
    for joint, result in results.items():
        fit = result.fit
        assert fit is not None  # fitted by Calibrator.calibrate_joint
        com_m = specs[joint].com_m
        mass = fit.mass_kg(com_m)
        for field, value in (('mass_kg', mass), ('horizontal_rad', fit.horizontal_rad)):
            _, low, high = JOINT_FIELDS[field]
            if not low <= value <= high:
                raise CalibrationError('{}: the fitted {} {:.4g} is outside the range of the '
                                       'drive, [{}, {}]'.format(joint, field, value, low, high))
        params[joint] = {'mass_kg': round(mass, 6), 'horizontal_rad': round(
            fit.horizontal_rad, 6)}
        lines.append('# {}: m g l = {:.4f} N m (com_m {:g} m), horizontal {:+.4f} rad, {} '
                     'points over {:.3f} rad, RMS residual {:.4f} N m, largest {:.4f} N m'.format(
                         joint, fit.peak_torque_nm, com_m, fit.horizontal_rad, fit.points,
                         fit.span_rad, fit.residual_rms_nm, fit.residual_max_nm))
    body = yaml.safe_dump({'/**': {'ros__parameters': params}}, default_flow_style=False,
                          sort_keys=False)
    return '\n'.join(lines) + '\n' + body


def write_file(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file renamed), creating folders."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=folder, prefix='.calibrate-', suffix='.yaml')
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise


def running_drive_joints(node: Node, wait_s: float, quiet_s: float = 1.0,
                         poll_s: float = 0.05) -> tuple[str, ...]:
    """
    Return the joints whose drive (``<joint>_drive``) runs, as the graph shows them.

    Discovery is gradual: once a drive is seen, the set is taken when it has not grown for
    ``quiet_s`` (bounded by ``wait_s + 5 s``).

    :param node: a node on the graph.
    :param wait_s: how long to wait for a first drive, s.
    :returns: the joint names, in table order (empty: none seen).
    """
    start = time.monotonic()
    seen: tuple[str, ...] = ()
    changed = start
    while True:
        names = {name for name, _ in node.get_node_names_and_namespaces()}
        current = tuple(j for j in JOINT_NAMES if j + '_drive' in names)
        now = time.monotonic()
        if current != seen:
            seen, changed = current, now
        if (seen and now - changed >= quiet_s) or (not seen and now - start >= wait_s) or (
                now - start >= wait_s + 5.0):
            return seen
        time.sleep(poll_s)


def calibrate(context: Context | None, executor: Executor, joints: Sequence[str],
              params_files: Sequence[str], options: argparse.Namespace,
              log: Callable[[str], object] = print,
              node: Node | None = None) -> dict[str, JointResult]:
    """
    Calibrate ``joints`` on the graph of ``context`` and write ``options.out``.

    :param context: an initialised rclpy Context.
    :param executor: the executor to spin; the calibrator node is added to it (and removed).
    :param joints: the joints to calibrate.
    :param params_files: the parameter files the drives load (``com_m``, ranges, geometry).
    :param options: the parsed options (:func:`build_parser`).
    :param log: callable taking one line.
    :returns: ``{joint: JointResult}``; the file has been written.
    :raises CalibrationError: when a joint does not settle or a fit fails (no file).
    :raises ValueError: for invalid options or parameter files.
    """
    specs: dict[str, JointSpec] = {}
    geometries: dict[str, DriveGeometry] = {}
    for joint in joints:
        specs[joint], geometries[joint] = drive_model(params_files, joint)
    plan = CalibrationPlan(
        positions=options.positions, margin_rad=options.margin, approach_rad=options.approach,
        settle=SettleConfig(options.settle_tolerance, options.settle_window,
                            options.settle_timeout),
        max_residual_nm=options.max_residual, graph_wait_s=options.wait)
    calibrator = Calibrator(specs, geometries, plan, log=log, context=context)
    executor.add_node(calibrator)
    try:
        results = calibrator.run(executor)
    finally:
        executor.remove_node(calibrator)
        calibrator.destroy_node()
    for joint, result in results.items():
        fit = result.fit
        assert fit is not None  # fitted by Calibrator.calibrate_joint
        log('calibrate: {}: m g l {:.4f} N m, mass {:.4f} kg (com_m {:g} m), horizontal '
            '{:+.4f} rad; RMS residual {:.4f} N m over {} points; {:.1f} s ({:.1f} s wall)'.format(
                joint, fit.peak_torque_nm, fit.mass_kg(specs[joint].com_m), specs[joint].com_m,
                fit.horizontal_rad, fit.residual_rms_nm, fit.points, result.sim_s,
                result.wall_s))
    write_file(options.out, parameter_file_text(results, specs, params_files))
    log('calibrate: wrote {}'.format(options.out))
    return results


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``calibrate``."""
    epilog = '\n'.join([
        textwrap.fill(
            'ROS parameters: calibrate takes none (it is a client of the running stack); '
            'after --ros-args, --params-file FILE names the parameter file the drives load '
            '(their com_m, ranges and geometry are read from it; default the package '
            'parameter file; give several in the order the drives load them).', 79),
        '',
        'examples:',
        '  ./exo.sh calibrate --joints right_j3 right_j5 --out lab/gravity.yaml',
        '  ros2 run exo_pneumatic calibrate --positions 7 --ros-args --params-file my.yaml',
        '  ros2 run exo_pneumatic bringup --ros-args --params-file config/exo_pneumatic.yaml'
        ' \\',
        '      --params-file lab/gravity.yaml            # the drives with the new gravity',
        '',
        'Exit status: 0 written, 1 calibration failed (no file written), 2 bad options.',
    ])
    parser = argparse.ArgumentParser(
        prog='calibrate', formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog,
        description=textwrap.fill(
            'Gravity calibration on a running stack (simulated plant or hardware, the drives '
            'and the mode manager): per joint, hold the arm in robot_in_charge at set points '
            'across its range, approached from both sides; fit m g l and the horizontal '
            'offset to the static pneumatic torque; write a parameter file with '
            '<joint>.mass_kg and <joint>.horizontal_rad for the drives. The joints go back '
            'where they were, the mode back to what it was.', 79))
    parser.add_argument('--joints', nargs='+', metavar='JOINT',
                        help='joints to calibrate (default: every joint whose drive runs)')
    parser.add_argument('--out', default=DEFAULT_OUT, metavar='FILE',
                        help='the parameter file to write (default %(default)s)')
    parser.add_argument('--positions', type=int, default=5, metavar='N',
                        help='set points per joint (default %(default)s, at least 3)')
    parser.add_argument('--margin', type=float, default=0.1, metavar='RAD',
                        help='outer set points this far inside the range, rad (default '
                             '%(default)s; at most a fifth of the range)')
    parser.add_argument('--approach', type=float, default=0.1, metavar='RAD',
                        help='approach each set point from this far below and above, rad '
                             '(default %(default)s; at most a quarter of the range)')
    parser.add_argument('--settle-tolerance', type=float, default=0.003, metavar='RAD',
                        help='at rest: the position stays within this band, rad (default '
                             '%(default)s)')
    parser.add_argument('--settle-window', type=float, default=1.0, metavar='S',
                        help='... for this long, s (default %(default)s)')
    parser.add_argument('--settle-timeout', type=float, default=15.0, metavar='S',
                        help='a set point not settled after this long is an error, s '
                             '(default %(default)s)')
    parser.add_argument('--max-residual', type=float, default=0.1, metavar='NM',
                        help='the largest RMS fit residual accepted, N m (default '
                             '%(default)s)')
    parser.add_argument('--wait', type=float, default=GRAPH_WAIT_S, metavar='S',
                        help='how long to wait for the stack (joint states, the mode manager, '
                             'the drives), wall s (default %(default)s)')
    return parser


def check_options(options: argparse.Namespace) -> None:
    """
    Check the options that argparse cannot.

    :raises ValueError: naming the first bad one.
    """
    for joint in options.joints or ():
        validate_joint_name(joint)
    if options.joints and len(set(options.joints)) != len(options.joints):
        raise ValueError('--joints names a joint twice')
    if options.positions < 3:
        raise ValueError('--positions must be at least 3, got {}'.format(options.positions))
    for name in ('margin', 'approach', 'settle_tolerance', 'settle_window', 'settle_timeout',
                 'max_residual', 'wait'):
        value = getattr(options, name)
        if not (value == value and 0.0 <= value < float('inf')):
            raise ValueError('--{} must be a finite number >= 0, got {}'.format(
                name.replace('_', '-'), value))
    SettleConfig(options.settle_tolerance, options.settle_window, options.settle_timeout)
    if options.approach <= 0.0 or options.max_residual <= 0.0:
        raise ValueError('--approach and --max-residual must be > 0')


def params_files_of(argv: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` paths of the ROS arguments in ``argv``, in order."""
    return [argv[i + 1] for i, arg in enumerate(argv[:-1]) if arg == '--params-file']


def main(args: Sequence[str] | None = None) -> int:
    """Run ``calibrate``; return the exit status."""
    argv = sys.argv if args is None else list(args)
    parser = build_parser()
    options = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        check_options(options)
    except ValueError as error:
        parser.error(str(error))
    files = params_files_of(argv) or [path for path in [default_params_file()] if path]
    for path in files:
        if not os.path.isfile(path):
            parser.error('parameter file {} not found'.format(path))
    spinning.init(args=argv)
    node: Node | None = None
    executor: Executor | None = None
    try:
        joints = options.joints
        if not joints:
            node = Node('exo_calibrate_probe')
            joints = running_drive_joints(node, min(DISCOVERY_WAIT_S, options.wait))
            node.destroy_node()
            node = None
            if not joints:
                print('calibrate: no drive (<joint>_drive) runs on ROS_DOMAIN_ID {}; start '
                      'the stack or give --joints'.format(os.environ.get('ROS_DOMAIN_ID', '0')),
                      file=sys.stderr)
                return 1
        executor = SingleThreadedExecutor()
        calibrate(None, executor, joints, files, options)
    except (KeyboardInterrupt, ExternalShutdownException):
        print('calibrate: interrupted; no file written', file=sys.stderr)
        return 1
    except CalibrationError as error:
        print('calibrate: {}; no file written'.format(error), file=sys.stderr)
        return 1
    except ValueError as error:
        print('calibrate: {}'.format(error), file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        spinning.shut_down()
    return 0
