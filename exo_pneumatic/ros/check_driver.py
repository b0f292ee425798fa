"""
``check_driver``: the conformance check of a lab's hardware driver, and its hardware profile.

Started beside the lab's running driver (or ``sim_plant``, ``driver_template``), with no drive
running, the arm supported and no patient.  The node watches the graph and the driver's topics
for ``discovery_s``, refuses to go on while a drive is on the graph (a publisher of a valve
command or of a drive state other than itself), then runs the sequence of
:class:`exo_pneumatic.control.driver_check.DriverCheck` on the joints served (or ``--joints``):
the lines at rest, a short bounded pulse of every valve of every line, a hold, a vent, and the
watchdog.  It prints a table (clause, subject, measured, bound, pass/fail), writes it as JSON
(``--json``), writes the hardware profile of the measures (``--profile-out``: the ``hardware.*``
parameters of ``sim_plant``) and exits 0 when every clause passed, 1 when one failed, 2 when it
would not run (a drive on the graph, no driver, bad parameters), 130 on a stop signal.  On any
exit (Ctrl-C, SIGTERM, an error, a driver that is lost) both valves of every joint it commanded
are closed before it lets go.

The judging is :mod:`exo_pneumatic.control.driver_check` (no ROS); this node is the graph, the
subscriptions and the valves publishers, the contract's figures, and the files.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import datetime
import functools
import json
import math
import os
import sys
import time
from typing import Any

from exo_pneumatic.control import driver_check
from exo_pneumatic.control.driver_check import DriverCheck
from exo_pneumatic.control.driver_check import Limits
from exo_pneumatic.control.driver_check import Row
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.model.valve_codes import ATMOSPHERE
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.plant import hardware
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import node_help
from exo_pneumatic.runtime import qos
from exo_pneumatic.runtime import raw_topics
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from std_msgs.msg import UInt8MultiArray

NAME = 'check_driver'
"""The node's and the executable's name."""
LISTEN = contract.QoS(contract.Reliability.BEST_EFFORT, contract.Durability.VOLATILE, 50)
"""The check's subscriptions: best effort (any publisher matches), deep enough to miss nothing."""
CONTRACT = driver_check.Contract(
    nominal_rate_hz=contract.NOMINAL_RATE_HZ, valve_timeout_s=contract.VALVE_TIMEOUT_S,
    open_valve_timeout_s=contract.OPEN_VALVE_TIMEOUT_S,
    stale_timeout_s=contract.STALE_TIMEOUT_S, pressure_range_pa=contract.PRESSURE_RANGE_PA)
"""The contract's figures the check judges with."""
TICK_S = 0.02
"""The node's timer: phases, the lost driver, drives appearing, s."""
HEAR_S = 0.5
"""The discovery ends no sooner than this after the first ``/joint_states``, s."""
NO_DRIVER_WAIT_S = 5.0
"""With nothing on ``/joint_states`` the check waits this much past ``discovery_s``, s."""
GRAPH_CHECK_S = 0.5
"""How often the graph is looked at for drives while the check runs, s."""
EXIT_PASSED, EXIT_FAILED, EXIT_REFUSED, EXIT_INTERRUPTED = 0, 1, 2, 130
"""The exit statuses."""

# Limits field -> (description, low, high): the check's parameters.
LIMIT_PARAMETERS = {
    'pulse_s': ('the longest a valve is held open in a pulse, s', 0.01, 0.5),
    'pulse_delta_pa': ('a pulse stops when its line has moved this much, Pa', 2e3, 200e3),
    'supply_ceiling_pa': ('no line is taken above this, Pa absolute (stops a pulse that would)',
                          120e3, 1.2e6),
    'vacuum_floor_pa': ('no line is taken below this, Pa absolute (stops a pulse that would)',
                        0.0, 59e3),
    'settle_s': ('every valve closed this long after a pulse, plus the response time, s',
                 0.02, 1.0),
    'hold_s': ('a line held closed this long after its supply pulse (its leak), s', 0.05, 5.0),
    'vent_s': ('a line vented to the atmosphere this long at its end, s', 0.05, 5.0),
    'rest_s': ('every valve closed this long at the start (noise, rates, stamps), s', 0.2, 30.0),
    'max_noise_pa': ('the largest pressure noise at rest accepted (rms), Pa', 1.0, 1e5),
    'max_leak_pa_s': ('the largest pressure change of a closed line accepted, Pa/s', 1.0, 1e6),
    'max_response_s': ('the longest time from a command to the pressure response accepted, s',
                       0.005, 1.0),
    'rate_tolerance': ('the rates may differ from the nominal one by this share', 0.01, 0.5),
}


def qos_words(profile: Any) -> tuple[str, str]:
    """Return the contract's words of an rclpy QoS profile's reliability and durability."""
    found = qos.contract_qos(profile)
    if found is None:
        return str(profile.reliability), str(profile.durability)
    return found.reliability.value, found.durability.value


def combined(rows: Sequence[Row], subject: str) -> Row:
    """Return one row for several of one clause: passed if all did; the first failure shown."""
    failed = [row for row in rows if not row.passed]
    shown = failed[0] if failed else rows[0]
    names = ', '.join(row.subject for row in failed[:4]) + (' ...' if len(failed) > 4 else '')
    return Row(shown.clause, '{} ({})'.format(subject, names) if failed else subject,
               shown.measured, shown.bound, not failed)


class CheckDriver(Node):
    """
    The check's node: the driver's topics recorded, the sequence run, the verdicts kept.

    :param joints: the joints to check (None: every joint ``/joint_states`` names).
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: for an unknown joint or invalid parameters.
    """

    def __init__(self, joints: Sequence[str] | None = None, **kwargs: Any) -> None:
        super().__init__(NAME, **kwargs)
        for name in joints or ():
            validate_joint_name(name)
        self.requested = tuple(joints) if joints else None
        values = {field: declare(self, field, float(getattr(Limits(), field)), text, low, high)
                  for field, (text, low, high) in LIMIT_PARAMETERS.items()}
        self.limits = Limits(**values)
        self.discovery_s = declare(self, 'discovery_s', 2.0,
                                   'watch the graph and the topics this long before anything is '
                                   'sent, s', 0.2, 30.0, read_only=True)
        self.lost_driver_s = declare(self, 'lost_driver_s', 0.5,
                                     'no /joint_states for this long: the driver is lost, the '
                                     'check closes every valve and stops, s', 0.05, 5.0,
                                     read_only=True)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.rejections = RejectionLog(self.get_logger().warning)
        self._decode_js = raw_topics.joint_state_decoder()
        self._decode_echo = raw_topics.valve_state_decoder()
        listen = qos.profile(LISTEN)
        self.create_subscription(endpoints.message_type(contract.JOINT_STATES),
                                 topics.JOINT_STATES, self._on_joint_states, listen, raw=True)
        self.create_subscription(endpoints.message_type(contract.VALVE_STATES),
                                 topics.VALVE_STATES, self._on_echo, listen, raw=True)
        for joint in JOINT_NAMES:
            for line, entry in (('a', contract.PRESSURE_A), ('b', contract.PRESSURE_B)):
                self.create_subscription(
                    endpoints.message_type(entry), entry.name(joint=joint),
                    functools.partial(self._on_pressure, joint, line), listen, raw=True)
        self.latest: dict[tuple[str, str], float] = {}
        self.seen_pressures: dict[tuple[str, str], int] = {}
        self.js_names: set[str] = set()
        self.js_count = 0
        self.last_js_s = -math.inf
        self.first_js_s: float | None = None
        self.started_s = time.monotonic()
        self.phase = 'discovery'
        self.check: DriverCheck | None = None
        self.valve_publishers: dict[str, Any] = {}
        self.start_echo: dict[str, Any] | None = None
        """The last echo of the applied valves before the check commands anything."""
        self.pre_rows: list[Row] = []
        self.report: dict[str, Any] | None = None
        self.status: int | None = None
        self.refusal: str | None = None
        self.finished = False
        self._last_graph_s = time.monotonic()
        self.timer = self.create_timer(TICK_S, self._tick,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- parameters ------------------------------------------------------------------------

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = {field: getattr(self.limits, field) for field in LIMIT_PARAMETERS}
        values.update({p.name: float(p.value) for p in params if p.name in LIMIT_PARAMETERS})
        try:
            Limits(**values)
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        values = {field: getattr(self.limits, field) for field in LIMIT_PARAMETERS}
        values.update({p.name: float(p.value) for p in params if p.name in LIMIT_PARAMETERS})
        self.limits = Limits(**values)
        if self.check is not None:
            self.check.limits = self.limits

    # -- what arrives ----------------------------------------------------------------------

    def _on_pressure(self, joint: str, line: str, data: bytes) -> None:
        value = raw_topics.decode(raw_topics.decode_fluid_pressure, data, self.rejections,
                                  '{} pressure_{}'.format(joint, line))
        if value is None:
            return
        sec, nanosec, pressure, _ = value
        self.latest[joint, line] = pressure
        self.seen_pressures[joint, line] = self.seen_pressures.get((joint, line), 0) + 1
        if self.check is not None:
            self.check.record_pressure(joint, line, sec + 1e-9 * nanosec, time.monotonic(),
                                       pressure)

    def _on_echo(self, data: bytes) -> None:
        value = raw_topics.decode(self._decode_echo, data, self.rejections, 'valve_states')
        if value is None:
            return
        sec, nanosec, states = value
        if self.check is not None:
            self.check.record_echo(sec + 1e-9 * nanosec, time.monotonic(), states)
        else:  # before the check commands anything: closed_at_start
            self.start_echo = dict(states)

    def _on_joint_states(self, data: bytes) -> None:
        view = raw_topics.decode(self._decode_js, data, self.rejections, 'joint_states')
        if view is None:
            return
        now = time.monotonic()
        self.last_js_s = now
        self.js_count += 1
        self.js_names.update(view.name)
        check = self.check
        if check is None or self.finished:
            return
        positions = dict(zip(view.name, view.position))
        velocities = dict(zip(view.name, view.velocity))
        check.record_joint_states(view.stamp_s, now, positions, velocities)
        readings = {key: self.latest[key] for key in check.pressures if key in self.latest}
        for joint, code_a, code_b in check.on_cycle(view.stamp_s, now, readings):
            self.send(joint, code_a, code_b)
        if check.done:
            self.finish()

    # -- the valves ------------------------------------------------------------------------

    def send(self, joint: str, code_a: int, code_b: int) -> None:
        """Publish one joint's valve command (a joint the check commands only)."""
        publisher = self.valve_publishers.get(joint)
        if publisher is None:
            return
        if code_a == driver_check.MALFORMED:  # the malformed command's test: one byte
            publisher.publish(UInt8MultiArray(data=bytes((ATMOSPHERE,))))
        else:
            publisher.publish(UInt8MultiArray(data=bytes((code_a, code_b))))

    def close_valves(self, repeats: int = 3, pause_s: float = 0.005) -> None:
        """Send both valves closed to every joint the check commands, ``repeats`` times."""
        for i in range(repeats):
            for joint in self.valve_publishers:
                self.send(joint, CLOSED, CLOSED)
            if i + 1 < repeats:
                time.sleep(pause_s)

    # -- the graph -------------------------------------------------------------------------

    def _own(self, info: Any) -> bool:
        return bool(info.node_name == self.get_name()
                    and info.node_namespace == self.get_namespace())

    def drives_on_graph(self) -> list[str]:
        """Return ``node: topic`` of every drive-like publisher on the graph but this node."""
        found = []
        for name, _ in self.get_topic_names_and_types():
            if contract.VALVES.matches(name) or contract.DRIVE_STATE.matches(name):
                for info in self.get_publishers_info_by_topic(name):
                    if not self._own(info):
                        found.append('{}: {}'.format(
                            (info.node_namespace.rstrip('/') + '/' + info.node_name), name))
        return sorted(found)

    def _served(self) -> tuple[list[str], list[Row]]:
        """Return the joints to pulse and the ``joints`` verdicts."""
        names = {name for name, _ in self.get_topic_names_and_types()}
        candidates = self.requested or tuple(j for j in JOINT_NAMES if j in self.js_names)
        rows, pulsed = [], []
        for joint in candidates:
            missing = []
            if joint not in self.js_names:
                missing.append('not in /joint_states')
            for line, entry in (('a', contract.PRESSURE_A), ('b', contract.PRESSURE_B)):
                if not self.seen_pressures.get((joint, line)):
                    missing.append('no {}'.format(entry.name(joint=joint)))
            valves = contract.VALVES.name(joint=joint)
            takers = [info for info in self.get_subscriptions_info_by_topic(valves)
                      if not self._own(info)] if valves in names else []
            if not takers:
                missing.append('nothing takes {}'.format(valves))
            rows.append(Row('joints', joint, 'served' if not missing else '; '.join(missing),
                            '/joint_states, both pressures, its valves taken', not missing))
            if not any(m.startswith(('no ', 'nothing')) for m in missing):
                pulsed.append(joint)
        if not candidates:
            rows.append(Row('joints', '-', 'no joint in /joint_states', 'at least one', False))
        return pulsed, rows

    def qos_rows(self, joints: Sequence[str]) -> list[Row]:
        """Return the QoS and type verdicts of the driver's endpoints against the drives'."""
        rows = []
        checks = [(contract.JOINT_STATES, [topics.JOINT_STATES]),
                  (contract.PRESSURE_A, [contract.PRESSURE_A.name(joint=j) for j in joints]),
                  (contract.PRESSURE_B, [contract.PRESSURE_B.name(joint=j) for j in joints]),
                  (contract.VALVE_STATES, [topics.VALVE_STATES]),
                  (contract.VALVES, [contract.VALVES.name(joint=j) for j in joints])]
        for entry, names in checks:
            problems, seen = [], set()
            driver_side_publishes = entry.publisher == contract.DRIVER
            for name in names:
                infos = (self.get_publishers_info_by_topic(name) if driver_side_publishes
                         else self.get_subscriptions_info_by_topic(name))
                for info in infos:
                    if self._own(info):
                        continue
                    words = qos_words(info.qos_profile)
                    seen.add('{} {}'.format(*words).replace('_', ' '))
                    found = qos.contract_qos(info.qos_profile)
                    if found is None:
                        ok = False
                    elif driver_side_publishes:
                        ok = found.serves(entry.subscriber_qos)
                    else:
                        ok = entry.publisher_qos.serves(found)
                    if info.topic_type != entry.msg_type:
                        problems.append('{}: type {}'.format(name, info.topic_type))
                    if not ok:
                        problems.append('{}: {} {}'.format(name, *words))
            if not seen and not entry.required:
                continue
            side = 'the drives take' if driver_side_publishes else 'the drives send'
            qos_of = entry.subscriber_qos if driver_side_publishes else entry.publisher_qos
            rows.append(Row('qos', entry.pattern, '; '.join(problems[:3]) if problems else
                            ', '.join(sorted(seen)) or 'no endpoint',
                            '{} {} ({})'.format(entry.msg_type, side, qos_of.text()),
                            bool(seen) and not problems))
        return rows

    # -- the phases ------------------------------------------------------------------------

    def _tick(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        if self.phase == 'discovery':
            if self.first_js_s is None and self.js_count:
                self.first_js_s = now
            waited = now - self.started_s
            heard = self.first_js_s is not None and now - self.first_js_s >= HEAR_S
            if (waited >= self.discovery_s and heard) or \
                    waited >= self.discovery_s + NO_DRIVER_WAIT_S:
                self._start()
            return
        if now - self._last_graph_s >= GRAPH_CHECK_S:
            self._last_graph_s = now
            drives = self.drives_on_graph()
            if drives:
                self.close_valves()
                self.refuse('a drive appeared on the graph: {}'.format(', '.join(drives)))
                return
        if now - self.last_js_s > self.lost_driver_s:
            self.close_valves()
            measured = 'no /joint_states for {:.2f} s'.format(now - self.last_js_s)
            self.get_logger().error('the driver is lost ({}): every valve it commanded '
                                    'closed, the check stops'.format(measured))
            self.pre_rows.append(Row('driver', 'lost', measured, 'none missing for {:g} s'.format(
                self.lost_driver_s), False))
            self.finish()

    def refuse(self, reason: str) -> None:
        """Stop without checking (exit status 2), giving the reason."""
        self.refusal = reason
        self.status = EXIT_REFUSED
        self.finished = True
        self.get_logger().error('refused: {}'.format(reason))

    def _start(self) -> None:
        drives = self.drives_on_graph()
        if drives:
            self.refuse('drives are on the graph (stop them first): {}'.format(
                ', '.join(drives)))
            return
        if not self.js_count:
            self.refuse('no driver: nothing arrived on {} in {:g} s'.format(
                topics.JOINT_STATES, self.discovery_s + NO_DRIVER_WAIT_S))
            return
        joints, rows = self._served()
        self.pre_rows += rows
        if self.start_echo is not None:  # the echo is optional: without it, not judged
            self.pre_rows += driver_check.closed_at_start_rows(joints, self.start_echo)
        for joint in joints:
            self.valve_publishers[joint] = endpoints.publisher(self, contract.VALVES,
                                                               joint=joint)
        self.check = DriverCheck(joints, self.limits, CONTRACT,
                                 malformed=self.start_echo is not None)
        self.phase = 'check'
        self.last_js_s = time.monotonic()
        self.get_logger().info('checking {} (about {:.0f} s)'.format(
            ', '.join(joints) or 'no joint', self.limits.rest_s + 3.7 * len(joints)))

    def finish(self) -> None:
        """Judge everything and keep the report; the check is over."""
        if self.finished:
            return
        self.finished = True
        check = self.check
        rows = list(self.pre_rows)
        if check is not None:
            joints = check.joints
            rows += self.qos_rows(joints)
            rows += driver_check.stream_rows(topics.JOINT_STATES, check.joint_states, CONTRACT,
                                             self.limits.rate_tolerance)
            lines = [(key, trace) for key, trace in check.pressures.items()]
            per_line = [driver_check.stream_rows('{} {}'.format(*key), trace, CONTRACT,
                                                 self.limits.rate_tolerance)
                        for key, trace in lines]
            for k in range(len(per_line[0]) if per_line else 0):
                same = [group[k] for group in per_line if len(group) > k]
                kind = same[0].subject.split(' ', 2)[2:] if same else []
                rows.append(combined(same, ' '.join(['pressures'] + kind)))
            period = check.period_s()
            if lines:
                rows.append(combined([driver_check.paired_row(
                    '{} {}'.format(*key), trace, check.joint_states, period)
                    for key, trace in lines], 'pressures paired'))
            if check.echo_trace.stamps:
                rows += [row for row in driver_check.stream_rows(
                    topics.VALVE_STATES, check.echo_trace, CONTRACT, self.limits.rate_tolerance)
                    if row.clause != 'rate_jitter']
                rows.append(driver_check.paired_row(topics.VALVE_STATES, check.echo_trace,
                                                    check.joint_states, period))
            if check.done or check.phase == 'pulses':
                rows += check.rows()
        passed = bool(rows) and all(row.passed for row in rows)
        self.report = {
            'passed': passed, 'complete': check is not None and check.done,
            'joints': list(check.joints) if check is not None else [],
            'rows': [dataclasses_row(row) for row in rows],
            'limits': {field: getattr(self.limits, field) for field in LIMIT_PARAMETERS},
        }
        if check is not None and check.done:
            figures = check.profile_figures(hardware.LAB.parameters())
            self.report['figures'] = {name: {'value': f.value, 'measured': f.measured,
                                             'note': f.note} for name, f in figures.items()}
        if self.status is None:
            self.status = EXIT_PASSED if passed and check is not None and check.done \
                else EXIT_FAILED


def dataclasses_row(row: Row) -> dict[str, Any]:
    """Return a row as a JSON object."""
    return {'clause': row.clause, 'subject': row.subject, 'measured': row.measured,
            'bound': row.bound, 'passed': row.passed}


def table(rows: Sequence[dict[str, Any]]) -> str:
    """Return the report's rows as a text table: clause, subject, measured, bound, verdict."""
    head = ('clause', 'subject', 'measured', 'bound', '')
    cells = [head] + [(r['clause'], r['subject'], r['measured'], r['bound'],
                       'pass' if r['passed'] else 'FAIL') for r in rows]
    widths = [min(max(len(c[i]) for c in cells), 60) for i in range(len(head))]
    return '\n'.join('  '.join(c[i].ljust(widths[i]) for i in range(len(head))).rstrip()
                     for c in cells)


def profile_parameters(figures: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Return the ``hardware.*`` values of the report's figures, within each one's range."""
    values = {}
    for name, (_, _, _, low, high) in hardware.PARAMETERS.items():
        value = float(figures[name]['value']) if name in figures else \
            hardware.LAB.parameters()[name]
        value = min(max(value, low), high)
        values[name] = 0.0 if value < 1e-9 * high else value  # rounding of a zero figure
    values['command_jitter_s'] = min(values['command_jitter_s'], values['command_delay_s'])
    hardware.profile_from_parameters(values)  # valid, or ValueError
    return values


def profile_text(figures: dict[str, dict[str, Any]], source: str) -> str:
    """
    Return the hardware profile file of the report's figures (``config/hardware/*.yaml``'s form).

    :param figures: the report's ``figures``.
    :param source: what was checked, for the header.
    """
    values = profile_parameters(figures)
    lines = ['# Hardware profile written by check_driver from the measures of {}, {}.'.format(
        source, datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')),
        '# Each figure says whether it was measured or left at the lab default.',
        '# Simulate it: sim_plant --ros-args --params-file config/exo_pneumatic.yaml '
        '--params-file <this file>',
        '{}:'.format(hardware.ALL_NODES), '  ros__parameters:',
        '    {}:'.format(hardware.PREFIX)]
    for name, value in values.items():
        figure = figures.get(name, {'measured': False, 'note': 'default'})
        lines.append('      {}: {!r}  # {}: {}'.format(
            name, float('{:.6g}'.format(value)),
            'measured' if figure['measured'] else 'default', figure['note']))
    return '\n'.join(lines) + '\n'


def build_parser() -> argparse.ArgumentParser:
    """Return the options of ``check_driver``."""
    parser = argparse.ArgumentParser(
        prog=NAME, description='The conformance check of a hardware driver (docs/hardware.md): '
        'run beside the running driver with no drive running, the arm supported and no '
        'patient. Measures the joints served, the rates, stamps, QoS, noise, the response of '
        'every valve to a short bounded pulse, the leak and the watchdog; prints the table, exits '
        '0 when every clause passed, 1 when one failed, 2 when it refused to run.')
    parser.add_argument('--joints', nargs='+', metavar='J',
                        help='the joints to check (default: every joint /joint_states names)')
    parser.add_argument('--json', metavar='PATH', help='write the report as JSON to PATH')
    parser.add_argument('--profile-out', metavar='PATH',
                        help="write the hardware profile of the measures (sim_plant's "
                             'hardware.* parameters) to PATH')
    return parser


def write_outputs(node: CheckDriver, options: argparse.Namespace) -> None:
    """Print the table and write the JSON and the profile that the options ask for."""
    report = node.report
    if report is None:
        return
    print(table(report['rows']))
    failed = [row for row in report['rows'] if not row['passed']]
    print('\n{}: {} clauses, {} failed{}'.format(
        NAME, len(report['rows']), len(failed), '' if report['complete'] else
        ' (the check did not run to its end)'))
    if options.json:
        with open(options.json, 'w', encoding='utf-8') as stream:
            json.dump(report, stream, indent=1)
            stream.write('\n')
    if options.profile_out:
        if 'figures' not in report:
            print('{}: no profile written (the check did not run to its end)'.format(NAME),
                  file=sys.stderr)
            return
        directory = os.path.dirname(os.path.abspath(options.profile_out))
        os.makedirs(directory, exist_ok=True)
        with open(options.profile_out, 'w', encoding='utf-8') as stream:
            stream.write(profile_text(report['figures'], ', '.join(report['joints'])))
        print('{}: profile written to {}'.format(NAME, options.profile_out))


def main(args: Sequence[str] | None = None) -> int:
    """Run ``check_driver``; return the exit status."""
    argv = sys.argv if args is None else list(args)
    parser = build_parser()
    if node_help.wants_help(argv):
        node_help.print_help(
            NAME, parser.description or '',
            'ros2 run exo_pneumatic check_driver --joints right_j3 right_j5 --json check.json '
            '--profile-out lab.yaml', CheckDriver, parser)
        return 0
    options = parser.parse_args(remove_ros_args(argv)[1:])
    spinning.init(args=argv)
    node: CheckDriver | None = None
    status = EXIT_REFUSED
    try:
        node = CheckDriver(joints=options.joints)
        executor = spinning.make_executor([node])
        while not node.finished and rclpy.ok():
            spinning.spin(executor, timeout_sec=TICK_S, duration_s=0.25)
        node.close_valves()
        if node.refusal is not None:
            print('{}: refused: {}'.format(NAME, node.refusal), file=sys.stderr)
        write_outputs(node, options)
        status = node.status if node.status is not None else EXIT_FAILED
    except (KeyboardInterrupt, ExternalShutdownException):
        print('{}: interrupted; every valve it commanded closed'.format(NAME), file=sys.stderr)
        status = EXIT_INTERRUPTED
    except ValueError as error:
        print('{}: {}'.format(NAME, error), file=sys.stderr)
        status = EXIT_REFUSED
    finally:
        if node is not None:
            if rclpy.ok():
                node.close_valves()
                time.sleep(0.05)  # let the closes leave before the node goes
            node.destroy_node()
        spinning.shut_down()
    return status
