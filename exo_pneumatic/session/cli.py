"""
``session``: the main job, a simulated exoskeleton session from start to summary.

One process runs the plant, the drives of the chosen arms and the mode manager
(:class:`exo_pneumatic.ros.bringup.Stack`), the MCAP recorder, and the session script
(:mod:`exo_pneumatic.session.script`), which plays the scenario
(:mod:`exo_pneumatic.session.scenario`: settle, patient_1, robot, assist, patient_2) only
through the
package's topics, as a lab user would.  This module holds the command: its options, the
output folder and the bag, the run and its summary.

Every phase scales with ``--duration``.  ``--exercise FILE`` plays an exercise file in the
robot phase (:mod:`exo_pneumatic.session.exercise_play`, docs/exercises.md); ``--subject ID``
puts a patient or subject id into the bag's metadata and ``summary.json``; ``--from-bag DIR``
re-runs a recorded session with its recorded options and parameter files
(:mod:`exo_pneumatic.session.from_bag`).  The summary (per mode and joint: interaction torque,
stiffness measured from the motion, tracking error, peak pressures, air used; per switch:
torque step and excursion; per phase: the drive stiffness at start / max / end and the
tracking RMS) is printed, written to ``summary.json``, plotted and put on one HTML page,
``report.html`` (:mod:`exo_pneumatic.session.report_page`); see
:mod:`exo_pneumatic.session.report` and docs/session.md.  The bag is stamped with the
simulated time in lockstep and records the setup (:mod:`exo_pneumatic.bag.provenance`).
"""

import argparse
import json
import math
import os
import sys
import textwrap
import time
from typing import Any
from typing import Callable
from typing import Mapping
from typing import Optional
from typing import Sequence
from typing import TYPE_CHECKING

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag import provenance
from exo_pneumatic.bag.lock import BagLockedError
from exo_pneumatic.bag.metadata import validate_subject_id
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.stack_options import add_hardware_argument
from exo_pneumatic.ros.stack_options import add_live_view_arguments
from exo_pneumatic.ros.stack_options import already_running
from exo_pneumatic.ros.stack_options import default_params_file
from exo_pneumatic.ros.stack_options import find_running_stack
from exo_pneumatic.ros.stack_options import hardware_file
from exo_pneumatic.ros.stack_options import stack_parameters_help
from exo_pneumatic.ros.stack_options import start_live_view
from exo_pneumatic.ros.stack_options import with_default_params_file
from exo_pneumatic.runtime import discovery
from exo_pneumatic.runtime import spinning
from exo_pneumatic.session import exercise_play
from exo_pneumatic.session import from_bag
from exo_pneumatic.session import report as session_report
from exo_pneumatic.session import report_page
from exo_pneumatic.session.scenario import MIN_DURATION_S
from exo_pneumatic.session.scenario import Scenario
from exo_pneumatic.session.script import SessionScript
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args

if TYPE_CHECKING:
    from exo_pneumatic.bag.record_node import Recorder


SHARED_DISCOVERY_WAIT_S = 5.0
"""How long ``session --graph shared`` looks for a running stack first, s (it stops looking as
soon as it finds one; bringup's 2.5 s once saw nothing on a loaded machine)."""


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``session``."""
    epilog = '\n'.join([
        stack_parameters_help(
            "session sets the joint names (--arms), the plant's realtime (--realtime) and "
            'seed (--seed), and in lockstep use_sim_time and valve_keepalive_s:=0.0.',
            extra=[('recorder', 'the MCAP recorder, unless --no-bag (record --help; session '
                                'sets its output, <out>/bag, use_sim_time in lockstep, its '
                                'subject_id and exercise from --subject and --exercise, and '
                                'records the setup: options, parameter files, commit)')]),
        '',
        'examples:',
        '  ./exo.sh session                               # 40 s, both arms, out/session/',
        '  exo-pneumatic session --duration 60 --arms right --out /tmp/run1 --seed 2',
        '  ros2 run exo_pneumatic session --ros-args -p ramp_rate_pa_s:=50000.0',
        '  ./exo.sh session --arms right --subject P017 \\',
        '      --exercise config/exercises/shoulder_flexion.yaml',
        '  ./exo.sh session --from-bag out/session/bag --out out/rerun   # re-run a session',
        '',
        'Exit status: 0 done, 1 interrupted or not completed in time, 2 bad options.',
    ])
    parser = argparse.ArgumentParser(
        prog='session', formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog,
        description=textwrap.fill(
            'The simulated exoskeleton session: settle, patient in charge, assist as needed '
            '(passive, then active), robot in charge (reach and back), patient in charge; '
            'records a bag, prints and writes a summary (summary.json) and plots. ROS '
            'arguments go after --ros-args; the package parameter file is loaded unless '
            '--params-file is given.', 79))
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated time, s (default 40; the phases scale with it; '
                             'at least {:g})'.format(MIN_DURATION_S))
    parser.add_argument('--arms', nargs='+', choices=('left', 'right'),
                        default=['left', 'right'], help='which arms to run (default both)')
    parser.add_argument('--out', default=os.path.join('out', 'session'), metavar='DIR',
                        help='output folder (default out/session; its summary.json and PNGs '
                             'are overwritten, its bag/ too if it is a finalised bag and '
                             'nothing else)')
    parser.add_argument('--realtime', action='store_true',
                        help='run the plant on the wall clock (default: lockstep, as fast '
                             'as possible)')
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the patient motion variation and the plant noise')
    parser.add_argument('--no-bag', action='store_true',
                        help='do not record a bag (write session.csv instead)')
    parser.add_argument('--exercise', metavar='FILE',
                        help='play this exercise file (YAML, docs/exercises.md) in the robot '
                             'phase, in its mode, instead of the reach; its length sets the '
                             "phase's length (the session lasts longer or shorter by the "
                             'difference)')
    parser.add_argument('--subject', metavar='ID',
                        help='patient or subject id, into the bag metadata and summary.json: '
                             '1-64 ASCII letters, digits, ".", "_", "-", starting with a '
                             'letter or digit')
    add_hardware_argument(parser)
    parser.add_argument('--graph', choices=('private', 'shared'), default='private',
                        help='private (default): ROS discovery off, the simulated stack '
                             "talks to no other process, so it can neither command a lab's "
                             'hardware on this domain nor be disturbed by another stack; '
                             'shared: on the ROS domain like bringup (ros2 topic echo, rviz), '
                             'refused while a stack already runs there')
    parser.add_argument('--from-bag', metavar='DIR',
                        help='re-run the session recorded in this bag: its recorded options '
                             'and parameter files (refused, saying what differs, when a '
                             'recorded file changed); only --out may be given with it')
    add_live_view_arguments(parser, '--live')
    return parser


def _refusal_to_share(context: Context, options: argparse.Namespace) -> Optional[str]:
    """Return why a shared session must not start (a stack runs on the domain), or None."""
    running = find_running_stack(context, arm_joints(options.arms), SHARED_DISCOVERY_WAIT_S)
    if running:
        return '{}. Stop it, use another domain or --graph private.'.format(
            already_running(running))
    return None


def _prepare_out(out_dir: str) -> None:
    """
    Create ``out_dir`` and delete the outputs of a previous session in it.

    ``<out_dir>/bag`` is deleted only when it is a finalised rosbag2 MCAP bag and nothing more
    (:func:`exo_pneumatic.bag.recovery.remove_bag`).

    :raises exo_pneumatic.bag.recovery.NotABagError: when ``<out_dir>/bag`` is anything else.
    :raises exo_pneumatic.bag.lock.BagLockedError: when a live process is writing it.
    """
    from exo_pneumatic.bag.recovery import remove_bag
    os.makedirs(out_dir, exist_ok=True)
    remove_bag(os.path.join(out_dir, 'bag'))
    ours = {name + '.png' for name, _ in session_report.PLOTS} | {
        'summary.json', 'session.csv', report_page.REPORT_FILE}
    for name in os.listdir(out_dir):
        if name in ours:
            os.remove(os.path.join(out_dir, name))


def _make_recorder(context: Context, out_dir: str, log: Callable[[str], Any],
                   use_sim_time: bool, setup: Mapping[str, Any],
                   custom_data: Mapping[str, str], **metadata: str) -> Optional['Recorder']:
    """
    Return a Recorder writing ``out_dir/bag``, or None (the reason is logged).

    It records the recorder's default topics (``/diagnostics`` too), stamped with the
    ``/clock`` time in lockstep.

    :param use_sim_time: stamp with the simulated time (lockstep), else the wall clock.
    :param setup: the session's setup (:func:`exo_pneumatic.bag.provenance.make_setup`).
    :param custom_data: more entries of the bag's ``custom_data`` (the timeline).
    :param metadata: ``subject_id``, ``exercise`` for the bag's metadata (empty: none).
    """
    try:
        from exo_pneumatic.bag.record_node import Recorder
    except ImportError as error:
        log('session: no recorder ({}); writing CSV instead'.format(error))
        return None
    return Recorder(context=context, output=os.path.join(out_dir, 'bag'),
                    use_sim_time=use_sim_time, setup=setup, custom_data=custom_data, **metadata)


def _without_contents(setup: Mapping[str, Any]) -> dict[str, Any]:
    """Return the setup without the files' contents (for summary.json; the bag has them)."""
    result = dict(setup)
    for key in ('params_files', 'files'):
        if result.get(key) is not None:
            result[key] = [{k: v for k, v in record.items() if k != 'contents'}
                           for record in result[key]]
    return result


def run_session(context: Context, options: argparse.Namespace,
                out: Callable[[str], Any] = print,
                setup: Optional[Mapping[str, Any]] = None) -> dict[str, Any]:
    """
    Run a session on an initialised ``context`` and write its outputs.

    :param context: an initialised rclpy Context (its args may carry ``--params-file``).
    :param options: the parsed options (:func:`build_parser`).
    :param out: callable taking one line of output.
    :param setup: the setup to record (:func:`exo_pneumatic.bag.provenance.make_setup`; None:
        the options only, the rclpy arguments being unknown here).
    :returns: the summary dict (also written to ``<out>/summary.json``).
    :raises ValueError: for invalid options.
    """
    if setup is None:
        setup = provenance.make_setup('session', None, None, options=vars(options))
    joints = arm_joints(options.arms)
    subject = getattr(options, 'subject', None)
    if subject is not None:
        validate_subject_id(subject)
    exercise_path = getattr(options, 'exercise', None)
    if exercise_path is not None:
        exercise_play.load(exercise_path)  # a bad file fails before anything starts
    out_dir = options.out
    _prepare_out(out_dir)
    stack = Stack(context=context, joints=joints, realtime=options.realtime,
                  plant_params={'seed': int(options.seed)}, manager_params={})
    try:
        scenario = Scenario(options.duration, joints, seed=options.seed,
                            brake_s=float(getattr(stack.plant, 'startup_brake_s', 0.0)))
        player = None
        if exercise_path is not None:
            player = exercise_play.make_player(context, stack, scenario, exercise_path)
    except ValueError:
        stack.shutdown()
        raise
    recorder: Optional['Recorder'] = None
    script: Optional[SessionScript] = None
    wall_start = time.monotonic()
    completed = False
    try:
        assert stack.plant is not None, 'the session runs its plant'
        plant = stack.plant.plant
        script = SessionScript(context, scenario, air_used_kg=lambda: plant.air_used_kg,
                               progress=out,
                               progress_period_s=max(1.0, round(options.duration / 10.0)))
        stack.add_node(script)
        if player is not None:
            stack.add_node(player)
        # After the script, so that its publishers are there when the recorder looks.
        if not options.no_bag:
            phases = [{'name': n, 'mode': m, 'start_s': s, 'end_s': e}
                      for n, m, s, e in scenario.phases]
            recorder = _make_recorder(
                context, out_dir, out, use_sim_time=not options.realtime, setup=setup,
                custom_data={bag_metadata.PHASES_KEY: json.dumps(phases)},
                subject_id=subject or '',
                exercise=player.exercise.name if player is not None else '')
            if recorder is not None:
                stack.add_node(recorder)
        start_live_view(stack, options)
        out('session: {} joints ({}), {:g} s simulated, {}, output {}'.format(
            len(joints), ' '.join(options.arms), scenario.duration_s,
            'real time' if options.realtime else 'lockstep', out_dir))
        timeout = 60.0 + (2.0 if options.realtime else 20.0) * scenario.duration_s
        completed = stack.spin_until(lambda: script.done, timeout)
        script.finish()
        if recorder is not None:
            from exo_pneumatic.bag.record_node import drain
            drain(stack.executor, recorder)
            recorder.close()
    finally:
        stack.shutdown()
    wall = time.monotonic() - wall_start
    if not completed:
        raise RuntimeError(
            'the session did not reach {:g} s of simulated time within the wall-time limit '
            '(reached {:.2f} s)'.format(scenario.duration_s, script.sim_time_s))
    data = script.data
    data.trim()
    gravity = {name: GravityModel(mass_kg=d.spec.mass_kg, com_m=d.spec.com_m,
                                  horizontal_rad=d.spec.horizontal_rad)
               for name, d in stack.drives.items()}
    summary = session_report.summarise(data, scenario, gravity, script.air_at_phase_start)
    summary.update({
        'duration_s': scenario.duration_s, 'arms': list(options.arms), 'joints': list(joints),
        'realtime': bool(options.realtime), 'seed': int(options.seed),
        'wall_time_s': wall, 'cycles': int(data.seen.sum()),
        'cycles_per_s': float(data.seen.sum() / wall),
        'mode_changes': [{'time_s': t, 'mode': m} for t, m in script.mode_changes],
        'scenario': scenario.to_dict(),
        'subject_id': subject,
        'exercise': player.summary() if player is not None else None,
        'setup': _without_contents(setup),
    })
    if recorder is not None:
        summary['bag'] = os.path.join(out_dir, 'bag')
        summary['bag_messages'] = int(sum(recorder.message_counts.values()))
    else:
        summary['bag'] = None
        summary['csv'] = session_report.write_csv(data, os.path.join(out_dir, 'session.csv'))
    try:
        summary['plots'] = session_report.write_plots(data, scenario, out_dir)
    except ImportError as error:
        summary['plots'] = []
        out('session: no plots ({}); install matplotlib (the plots extra)'.format(error))
    summary['report'] = os.path.join(out_dir, report_page.REPORT_FILE)
    session_report.write_json(summary, os.path.join(out_dir, 'summary.json'))
    report_page.write_report(summary, summary['report'])
    out(session_report.format_summary(summary))
    if player is not None:
        out(exercise_play.format_exercise(summary['exercise']))
    return summary


def ros_args(argv: Sequence[str]) -> list[str]:
    """
    Return the rclpy init arguments of ``session [argv]``.

    The package parameter file first, then the ``--hardware`` profile's, then the user's.

    :raises ValueError: for a ``--hardware`` that names no profile or a bad file.
    """
    # Read without rcl: a --params-file the user names may not exist (from_bag reports it).
    own = provenance.split_ros_args(['session'] + list(argv))[0]
    options, _ = build_parser().parse_known_args(own[1:])
    extra = [] if options.hardware is None else [hardware_file(options.hardware)]
    return with_default_params_file(['session'] + list(argv), extra)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the session (``ros2 run exo_pneumatic session [options] [--ros-args ...]``).

    :param argv: arguments without the program name (default ``sys.argv[1:]``).
    :returns: 0 on success, 1 when the session could not complete, 2 for bad options.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    options = parser.parse_args(remove_ros_args(['session'] + argv)[1:])
    rerun_of = None
    if options.from_bag is not None:
        try:
            argv, notes, rerun_of = from_bag.rerun_argv(argv, ros_args)
        except from_bag.RerunError as error:
            print('session: --from-bag: {}'.format(error), file=sys.stderr)
            return 2
        for note in notes:
            print('session: --from-bag: {}'.format(note))
        options = parser.parse_args(remove_ros_args(['session'] + argv)[1:])
    if not math.isfinite(options.duration) or options.duration < MIN_DURATION_S:
        parser.error('--duration must be >= {:g} s, got {:g}'.format(
            MIN_DURATION_S, options.duration))
    # Checked before anything starts; run_session checks them again (it is an API too).
    for option, check in (('subject', validate_subject_id), ('exercise', exercise_play.load),
                          ('hardware', hardware_file)):
        value = getattr(options, option)
        try:
            if value is not None:
                check(value)
        except ValueError as error:
            parser.error('--{}: {}'.format(option, error))
    setup = provenance.make_setup(
        'session', argv, ros_args(argv), options=vars(options),
        package_params_file=default_params_file(),
        files=[(provenance.EXERCISE_ROLE, options.exercise)])
    if rerun_of is not None:
        setup['rerun_of'] = rerun_of
    context = Context()
    with discovery.discovery_range('OFF' if options.graph == 'private' else None):
        spinning.init(args=ros_args(argv), context=context)
    try:
        if options.graph == 'shared':
            refusal = _refusal_to_share(context, options)
            if refusal is not None:
                print('session: {}'.format(refusal), file=sys.stderr)
                return 2
        run_session(context, options, setup=setup)
    except (KeyboardInterrupt, ExternalShutdownException):
        print('session: interrupted', file=sys.stderr)
        return 1
    except RuntimeError as error:
        print('session: {}'.format(error), file=sys.stderr)
        return 1
    except (ValueError, FileExistsError, BagLockedError) as error:
        print('session: error: {}'.format(error), file=sys.stderr)
        return 2
    finally:
        rclpy.try_shutdown(context=context)
    return 0
