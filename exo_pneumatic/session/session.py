"""
``session``: the main job, a simulated exoskeleton session from start to summary.

One process runs the plant, the drives of the chosen arms and the mode manager
(:class:`exo_pneumatic.bringup.Stack`), the MCAP recorder, and a session script that drives
the scenario only through the package's topics, as a lab user would:

* **settle**: the stack starts in ``patient_in_charge`` (the mode manager's default
  ``initial_mode``) with the arm on the plant's startup brake (``startup_brake_s``) while the
  drives build their pressures from atmosphere, then rests on the drives for a second;
* **patient_1**: the simulated patient moves the shoulders (J3) and elbows (J5): smooth
  sinusoids of a few tenths of a rad on ``/exo/patient_target``;
* **robot**: ``robot_in_charge`` requested, the patient relaxed (targets cleared); a reach
  (J3, J5 to a reach pose, the other joints home) and back on ``/exo/joint_command``; then
  the patient tries his phase-1 motion against the stiff robot (the paper's comparison);
* **patient_2**: ``patient_in_charge`` again, the patient moving again.

Every phase scales with ``--duration``.  The summary (per mode and joint: interaction torque,
stiffness measured from the motion, tracking error, peak pressures, air used; per switch:
torque step and excursion) is printed, written to ``summary.json`` and plotted; see
:mod:`exo_pneumatic.session_report` and docs/session.md.
"""

import argparse
import math
import os
import sys
import time

from exo_pneumatic.bag.lock import BagLockedError
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.model.joints import arm_joints
from exo_pneumatic.ros import cdr
from exo_pneumatic.ros import spinning
from exo_pneumatic.ros import topics
from exo_pneumatic.ros.bringup import add_live_view_arguments
from exo_pneumatic.ros.bringup import Stack
from exo_pneumatic.ros.bringup import start_live_view
from exo_pneumatic.ros.bringup import with_default_params_file
from exo_pneumatic.ros.qos import COMMAND_QOS
from exo_pneumatic.ros.qos import LATCHED_QOS
from exo_pneumatic.session import session_report
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import String

RATE_HZ = 200.0
MOVED = (3, 5)
"""Joint numbers the simulated patient moves: shoulder J3, elbow J5."""
AMPLITUDE_RAD = {3: 0.3, 5: 0.4}
FREQUENCY_HZ = {3: 0.25, 5: 0.3}
REACH_POSE_RAD = {3: 0.5, 5: 0.8}
"""Robot phase reach pose; the other joints of the arm are commanded home (0 rad)."""
PATIENT_STIFFNESS_NM_PER_RAD = 30.0
PATIENT_DAMPING_NMS_PER_RAD = 2.0
MIN_DURATION_S = 6.0
DEEP = QoSProfile(depth=1000)


def _stamp_s(stamp):
    return stamp.sec + 1e-9 * stamp.nanosec


class Scenario:
    """
    The session's timeline, a pure function of the simulated time.

    :param duration_s: total simulated time, s (>= :data:`MIN_DURATION_S`).
    :param joints: joint names run.
    :param seed: varies the patient's amplitudes and frequencies by up to +-10 %.
    :param brake_s: the plant's startup brake, s; the settle phase lasts at least 1 s more.
    :raises ValueError: for a too short duration.
    """

    def __init__(self, duration_s, joints, seed=0, brake_s=2.0):
        if not math.isfinite(duration_s) or duration_s < MIN_DURATION_S:
            raise ValueError('duration must be >= {:g} s, got {!r}'.format(
                MIN_DURATION_S, duration_s))
        self.duration_s = float(duration_s)
        self.joints = tuple(joints)
        settle = max(brake_s + 1.0, 0.1 * duration_s)
        if duration_s - settle < 0.5 * duration_s:
            raise ValueError('duration must be at least twice the settle time {:g} s (the '
                             'startup brake + 1 s), got {!r}'.format(settle, duration_s))
        # patient phases 5/18 and the robot phase 8/18 of the rest
        length = (duration_s - settle) * 5.0 / 18.0
        robot = (duration_s - settle) * 8.0 / 18.0
        self.switch_window_s = min(2.0, 0.2 * length)
        t1, t2, t3 = settle, settle + length, settle + length + robot
        self.phases = [('settle', PATIENT_IN_CHARGE, 0.0, t1),
                       ('patient_1', PATIENT_IN_CHARGE, t1, t2),
                       ('robot', ROBOT_IN_CHARGE, t2, t3),
                       ('patient_2', PATIENT_IN_CHARGE, t3, duration_s)]
        self.mode_requests = [(t2, ROBOT_IN_CHARGE), (t3, PATIENT_IN_CHARGE)]
        w = self.switch_window_s
        # Patient motion segments: (start, end, the mode he moves in); he is relaxed for a
        # switch window before and after every switch.
        self.motion = [(t1, t2 - w, PATIENT_IN_CHARGE),
                       (t2 + 0.6 * robot, t3 - w, ROBOT_IN_CHARGE),
                       (t3 + w, duration_s, PATIENT_IN_CHARGE)]
        reach = {}
        home = {}
        for name in self.joints:
            k = int(name[-1])
            reach[name] = REACH_POSE_RAD.get(k, 0.0)
            home[name] = 0.0
        # Robot phase: quiet switch window, reach, home, then the patient against the robot.
        self.reach_start_s = t2 + w
        self.reach_end_s = t2 + 0.6 * robot
        self.commands = [(self.reach_start_s, reach),
                         (0.5 * (self.reach_start_s + self.reach_end_s), home)]
        rng = np.random.default_rng(seed)
        self.moved = tuple(name for name in self.joints if int(name[-1]) in MOVED)
        self.amplitude_rad = {}
        self.frequency_hz = {}
        for name in self.moved:
            k = int(name[-1])
            self.amplitude_rad[name] = AMPLITUDE_RAD[k] * (1.0 + 0.1 * rng.uniform(-1, 1))
            self.frequency_hz[name] = FREQUENCY_HZ[k] * (1.0 + 0.1 * rng.uniform(-1, 1))

    def phase_at(self, time_s):
        """Return the index of the phase at ``time_s``."""
        for i, (_, _, start, end) in enumerate(self.phases):
            if time_s < end:
                return i
        return len(self.phases) - 1

    def motion_at(self, time_s):
        """Return the index of the patient-motion segment at ``time_s``, or None."""
        for i, (start, end, _) in enumerate(self.motion):
            if start <= time_s < end:
                return i
        return None

    def patient_targets(self, time_s):
        """
        Return ``{joint: target_rad}`` of the moving patient, or None when he is relaxed.

        Each segment starts at 0 rad and fades in over 1 s (``0.5 - 0.5 cos``).
        """
        segment = self.motion_at(time_s)
        if segment is None:
            return None
        t = time_s - self.motion[segment][0]
        envelope = 0.5 - 0.5 * math.cos(math.pi * min(t, 1.0))
        return {name: envelope * self.amplitude_rad[name] * math.sin(
            2.0 * math.pi * self.frequency_hz[name] * t) for name in self.moved}

    def to_dict(self):
        """Return the timeline as plain data (for summary.json)."""
        return {
            'phases': [{'name': n, 'mode': m, 'start_s': s, 'end_s': e}
                       for n, m, s, e in self.phases],
            'mode_requests': [{'time_s': t, 'mode': m} for t, m in self.mode_requests],
            'patient_motion': [{'start_s': s, 'end_s': e, 'mode': m} for s, e, m in self.motion],
            'commands': [{'time_s': t, 'positions_rad': dict(c)} for t, c in self.commands],
            'patient': {name: {'amplitude_rad': self.amplitude_rad[name],
                               'frequency_hz': self.frequency_hz[name]}
                        for name in self.moved},
            'switch_window_s': self.switch_window_s,
        }


class SessionData:
    """
    Per-cycle arrays of the session, one row per plant cycle (row = round(stamp x rate)).

    Stamped messages (``/joint_states``, interaction torque, pressures) go to the row of their
    stamp; the drives' unstamped outputs (stiffness, set position) to the row of the last
    ``/joint_states`` received, which the plant publishes before the drives answer.
    """

    FIELDS = ('position_rad', 'velocity_rad_s', 'effort_nm', 'interaction_nm', 'pressure_a_pa',
              'pressure_b_pa', 'stiffness_nm_per_rad', 'set_position_rad', 'command_rad')

    def __init__(self, joints, duration_s, rate_hz=RATE_HZ):
        self.joints = tuple(joints)
        self.rate_hz = rate_hz
        self.rows = int(math.ceil(duration_s * rate_hz)) + 2
        n = len(self.joints)
        for field in self.FIELDS:
            setattr(self, field, np.full((self.rows, n), np.nan))
        self.time_s = np.arange(self.rows) / rate_hz
        self.seen = np.zeros(self.rows, dtype=bool)
        self.mode = np.full(self.rows, -1, dtype=np.int8)
        self.patient_active = np.zeros(self.rows, dtype=bool)
        self.set_position_sampled = np.zeros((self.rows, n), dtype=bool)

    def row(self, time_s):
        """Return the row of simulated ``time_s`` (None beyond the end)."""
        k = int(round(time_s * self.rate_hz))
        return k if 0 <= k < self.rows else None

    def trim(self):
        """Cut every array to the rows up to the last ``/joint_states`` seen."""
        last = int(np.flatnonzero(self.seen)[-1]) + 1 if self.seen.any() else 0
        for field in self.FIELDS + ('time_s', 'seen', 'mode', 'patient_active',
                                    'set_position_sampled'):
            setattr(self, field, getattr(self, field)[:last])
        self.rows = last


class SessionScript(Node):
    """
    The session script: publishes the scenario's requests and records what the stack says.

    :param context: the rclpy context.
    :param scenario: the :class:`Scenario`.
    :param air_used_kg: optional callable returning the plant's air used per joint (kg).
    :param progress: callable taking one progress line (default ``print``).
    :param progress_period_s: simulated time between two progress lines, s.
    """

    def __init__(self, context, scenario, air_used_kg=None, progress=print,
                 progress_period_s=3.0):
        super().__init__('session_script', context=context)
        self.scenario = scenario
        self.joints = scenario.joints
        self.data = SessionData(self.joints, scenario.duration_s)
        self._index = {name: i for i, name in enumerate(self.joints)}
        self._air = air_used_kg
        self.air_at_phase_start = []
        self._progress = progress
        self._progress_period_s = progress_period_s
        self._next_progress_s = progress_period_s
        self._wall_start = time.monotonic()
        self._cycles_at_progress = 0
        self._wall_at_progress = self._wall_start
        self.cycles = 0
        self.sim_time_s = 0.0
        self._row = 0
        self.mode = None
        self.mode_changes = []
        self._mode_code = {mode: i for i, mode in enumerate(MODES)}
        self._phase = -1
        self._requests = list(scenario.mode_requests)
        self._commands = list(scenario.commands)
        self._command = np.full(len(self.joints), np.nan)
        self._patient_on = False

        self._pub_request = self.create_publisher(String, topics.MODE_REQUEST, COMMAND_QOS)
        self._pub_command = self.create_publisher(JointState, topics.JOINT_COMMAND, COMMAND_QOS)
        self._pub_patient = self.create_publisher(JointState, topics.PATIENT_TARGET,
                                                  COMMAND_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states, DEEP)
        self.create_subscription(JointState, topics.INTERACTION_TORQUE, self._on_interaction,
                                 DEEP)
        self.create_subscription(String, topics.MODE, self._on_mode, LATCHED_QOS)
        # The per-joint streams (4 x 200 Hz per joint) are taken raw and parsed with struct:
        # far cheaper than building message objects.
        for i, name in enumerate(self.joints):
            for line, field in (('a', 'pressure_a_pa'), ('b', 'pressure_b_pa')):
                self.create_subscription(
                    FluidPressure, topics.joint_topic(name, 'pressure_' + line),
                    lambda data, i=i, field=field: self._on_pressure(i, field, data), DEEP,
                    raw=True)
            self.create_subscription(
                Float64, topics.joint_topic(name, 'stiffness'),
                lambda data, i=i: self._on_stiffness(i, data), DEEP, raw=True)
            self.create_subscription(
                Float64, topics.joint_topic(name, 'set_position'),
                lambda data, i=i: self._on_set_position(i, data), DEEP, raw=True)

    # -- recording ------------------------------------------------------------------------

    def _on_joint_states(self, msg):
        t = _stamp_s(msg.header.stamp)
        k = self.data.row(t)
        if k is None:
            return
        self.sim_time_s = t
        self._row = k
        d = self.data
        names = list(msg.name)
        for i, name in enumerate(self.joints):
            if name not in names:
                continue
            j = names.index(name)
            d.position_rad[k, i] = msg.position[j]
            if msg.velocity:
                d.velocity_rad_s[k, i] = msg.velocity[j]
            if msg.effort:
                d.effort_nm[k, i] = msg.effort[j]
        d.seen[k] = True
        d.mode[k] = self._mode_code.get(self.mode, -1)
        d.command_rad[k] = self._command
        self.cycles += 1
        self._run_script(t)
        d.patient_active[k] = self._patient_on
        if t + 1e-9 >= self._next_progress_s:
            self._report_progress(t)

    def _on_interaction(self, msg):
        k = self.data.row(_stamp_s(msg.header.stamp))
        if k is None:
            return
        names = list(msg.name)
        for i, name in enumerate(self.joints):
            if name in names and msg.effort:
                self.data.interaction_nm[k, i] = msg.effort[names.index(name)]

    def _on_pressure(self, i, field, data):
        sec, nanosec, value, _ = cdr.unpack_fluid_pressure(data)
        k = self.data.row(sec + 1e-9 * nanosec)
        if k is not None:
            getattr(self.data, field)[k, i] = value

    def _on_stiffness(self, i, data):
        self.data.stiffness_nm_per_rad[self._row, i] = cdr.unpack_float64(data)

    def _on_set_position(self, i, data):
        self.data.set_position_rad[self._row, i] = cdr.unpack_float64(data)
        self.data.set_position_sampled[self._row, i] = True

    def _on_mode(self, msg):
        if msg.data != self.mode:
            self.mode = msg.data
            self.mode_changes.append((self.sim_time_s, msg.data))

    # -- the script ---------------------------------------------------------------------------

    def _run_script(self, t):
        phase = self.scenario.phase_at(t)
        while self._phase < phase:
            self._phase += 1
            if self._air is not None:
                self.air_at_phase_start.append(np.array(self._air(), dtype=float))
        while self._requests and t + 1e-9 >= self._requests[0][0]:
            _, mode = self._requests.pop(0)
            self._pub_request.publish(String(data=mode))
            if mode == PATIENT_IN_CHARGE:
                self._command[:] = np.nan
        while self._commands and t + 1e-9 >= self._commands[0][0]:
            _, positions = self._commands.pop(0)
            names = list(positions)
            self._pub_command.publish(JointState(
                name=names, position=[float(positions[n]) for n in names]))
            for name in names:
                self._command[self._index[name]] = positions[name]
        targets = self.scenario.patient_targets(t)
        if targets is not None:
            self._pub_patient.publish(JointState(
                name=list(targets), position=[float(v) for v in targets.values()]))
            self._patient_on = True
        elif self._patient_on:
            self._pub_patient.publish(JointState(
                name=list(self.scenario.moved), position=[math.nan] * len(self.scenario.moved)))
            self._patient_on = False

    def finish(self):
        """Record the air used at the end (closes the last phase)."""
        if self._air is not None:
            self.air_at_phase_start.append(np.array(self._air(), dtype=float))

    def _report_progress(self, t):
        now = time.monotonic()
        rate = (self.cycles - self._cycles_at_progress) / max(now - self._wall_at_progress, 1e-9)
        self._cycles_at_progress = self.cycles
        self._wall_at_progress = now
        name = self.scenario.phases[self.scenario.phase_at(t)][0]
        self._progress('session: t = {:6.1f} s sim  phase {:<9}  mode {:<17}  wall {:6.1f} s  '
                       '{:5.0f} cycles/s'.format(t, name, self.mode or '-',
                                                 now - self._wall_start, rate))
        while self._next_progress_s <= t + 1e-9:
            self._next_progress_s += self._progress_period_s

    @property
    def done(self):
        """Return True once the scenario's simulated duration has been recorded."""
        return self.sim_time_s >= self.scenario.duration_s - 1e-9


def build_parser():
    """Return the argument parser of ``session``."""
    parser = argparse.ArgumentParser(
        prog='session',
        description='The simulated exoskeleton session: settle, patient in charge, robot in '
                    'charge (reach and back), patient in charge; records a bag, prints and '
                    'writes a summary (summary.json) and plots. ROS arguments go after '
                    '--ros-args; the package parameter file is loaded unless --params-file '
                    'is given.')
    parser.add_argument('--duration', type=float, default=30.0, metavar='S',
                        help='simulated time, s (default 30; the phases scale with it; '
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
    add_live_view_arguments(parser, '--live')
    return parser


def _prepare_out(out_dir):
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
    ours = {name + '.png' for name, _ in session_report.PLOTS} | {'summary.json', 'session.csv'}
    for name in os.listdir(out_dir):
        if name in ours:
            os.remove(os.path.join(out_dir, name))


def _make_recorder(context, out_dir, log):
    """Return a Recorder writing ``out_dir/bag``, or None (the reason is logged)."""
    try:
        from exo_pneumatic.bag.record_node import Recorder
    except ImportError as error:
        log('session: no recorder ({}); writing CSV instead'.format(error))
        return None
    return Recorder(context=context, output=os.path.join(out_dir, 'bag'),
                    topics=['/joint_states', '/exo/*'])


def run_session(context, options, out=print):
    """
    Run a session on an initialised ``context`` and write its outputs.

    :param context: an initialised rclpy Context (its args may carry ``--params-file``).
    :param options: the parsed options (:func:`build_parser`).
    :param out: callable taking one line of output.
    :returns: the summary dict (also written to ``<out>/summary.json``).
    :raises ValueError: for invalid options.
    """
    joints = arm_joints(options.arms)
    out_dir = options.out
    _prepare_out(out_dir)
    stack = Stack(context=context, joints=joints, realtime=options.realtime,
                  plant_params={'seed': int(options.seed)}, manager_params={})
    try:
        scenario = Scenario(options.duration, joints, seed=options.seed,
                            brake_s=float(getattr(stack.plant, 'startup_brake_s', 0.0)))
    except ValueError:
        stack.shutdown()
        raise
    recorder = None
    script = None
    wall_start = time.monotonic()
    completed = False
    try:
        plant = stack.plant.plant
        script = SessionScript(context, scenario, air_used_kg=lambda: plant.air_used_kg,
                               progress=out,
                               progress_period_s=max(1.0, round(options.duration / 10.0)))
        stack.add_node(script)
        # After the script, so that its publishers are there when the recorder looks.
        if not options.no_bag:
            recorder = _make_recorder(context, out_dir, out)
            if recorder is not None:
                stack.add_node(recorder)
        start_live_view(stack, options)
        out('session: {} joints ({}), {:g} s simulated, {}, output {}'.format(
            len(joints), ' '.join(options.arms), options.duration,
            'real time' if options.realtime else 'lockstep', out_dir))
        timeout = 60.0 + (2.0 if options.realtime else 20.0) * options.duration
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
            '(reached {:.2f} s)'.format(options.duration, script.sim_time_s))
    data = script.data
    data.trim()
    gravity = {name: GravityModel(mass_kg=d.spec.mass_kg, com_m=d.spec.com_m,
                                  horizontal_rad=d.spec.horizontal_rad)
               for name, d in stack.drives.items()}
    summary = session_report.summarise(data, scenario, gravity, script.air_at_phase_start)
    summary.update({
        'duration_s': options.duration, 'arms': list(options.arms), 'joints': list(joints),
        'realtime': bool(options.realtime), 'seed': int(options.seed),
        'wall_time_s': wall, 'cycles': int(data.seen.sum()),
        'cycles_per_s': float(data.seen.sum() / wall),
        'mode_changes': [{'time_s': t, 'mode': m} for t, m in script.mode_changes],
        'scenario': scenario.to_dict(),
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
    session_report.write_json(summary, os.path.join(out_dir, 'summary.json'))
    out(session_report.format_summary(summary))
    return summary


def ros_args(argv):
    """Return the rclpy init arguments of ``session [argv]`` (the parameter file first)."""
    return with_default_params_file(['session'] + list(argv))


def main(argv=None):
    """
    Run the session (``ros2 run exo_pneumatic session [options] [--ros-args ...]``).

    :param argv: arguments without the program name (default ``sys.argv[1:]``).
    :returns: 0 on success, 1 when the session could not complete, 2 for bad options.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    options = parser.parse_args(remove_ros_args(['session'] + argv)[1:])
    if not math.isfinite(options.duration) or options.duration < MIN_DURATION_S:
        parser.error('--duration must be >= {:g} s, got {:g}'.format(
            MIN_DURATION_S, options.duration))
    context = Context()
    spinning.init(args=ros_args(argv), context=context)
    try:
        run_session(context, options)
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
