"""
``diagnostic_msgs/DiagnosticStatus`` of a drive, for ``/diagnostics``.

One status per joint, named ``exo_pneumatic/<joint>`` with ``hardware_id`` the joint, so
rqt_robot_monitor, Foxglove and PlotJuggler group them.  Level:

* ERROR: a fault the drive holds or degrades for (stuck valve, lost supply or vacuum, frozen,
  jumping or out-of-limits sensor), a leak it cannot keep up with, a hold on invalid input
  (a NaN pressure or position, mismatched arrays, ...), or a conflict (a second publisher of
  a topic the drive depends on: the message names the nodes);
* WARN: a compensated leak, or a hold on stale input (nothing arrives: the watchdog);
* OK otherwise, including the start-up wait for the first inputs.

Values (strings, as the message requires): mode, mode source, drive state, watchdog, each
line's state (open/closed) and valve command, pressures, targets, stiffness, effort, set
position, faults and the fault count; the command path (where its estimate comes from, the
latency, its jitter and the bounds the fault monitor judges with, the residual noise of each
line), the share of cycles the monitor could judge (both pressures of the sample's stamp), the
share of samples lost on the link, the valve commands sent again for the echo, and whether the
patient_in_charge torque servo is served.  WARN also when the command path keeps the torque
servo off in patient_in_charge (a measured path slower than the servo serves).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from exo_pneumatic.control import fault_monitor
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE

if TYPE_CHECKING:  # the annotation only (drive_node imports this module)
    from exo_pneumatic.ros.drive_node import JointDrive

VALVE_NAMES = ('closed', 'supply', 'vacuum', 'atmosphere')
LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)
INVALID = ('not finite', 'out of range', 'malformed', 'invalid', 'conflict')
"""Words of a hold reason that mean invalid input or a second authority on a topic (ERROR),
not merely stale input (WARN)."""
QUIET_HOLDS = ('hold: waiting', 'hold: drive stopped')
"""Holds that are part of normal operation (start-up, stop): OK."""


def _number(value: float | None, unit: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    return '{:.6g} {}'.format(value, unit)


def status_level(state: str, monitor_level: int) -> int:
    """
    Return the diagnostic level (0 OK, 1 WARN, 2 ERROR) of a drive.

    :param state: the drive state (``ok: ...``, ``degraded: ...``, ``hold: <reason>``).
    :param monitor_level: the fault monitor's level (0, 1, 2).
    """
    if state.startswith('degraded') or state.startswith('hold: fault') or (
            state.startswith('hold') and any(word in state for word in INVALID)):
        return fault_monitor.ERROR
    if state.startswith('hold') and not state.startswith(QUIET_HOLDS):
        return max(monitor_level, fault_monitor.WARN)
    return monitor_level


def drive_status(drive: JointDrive) -> DiagnosticStatus:
    """
    Return the ``DiagnosticStatus`` of a :class:`exo_pneumatic.ros.drive_node.JointDrive`.

    :param drive: the drive node (read only).
    """
    state = drive.state or ''
    monitor = drive.monitor
    level = status_level(state, monitor.level)
    path = monitor.path.estimate
    blocked = drive.controller.servo_blocked
    if (blocked is not None and path.measured and drive.controller.mode == PATIENT_IN_CHARGE
            and level == fault_monitor.OK):
        level = fault_monitor.WARN
    out = drive.last_output
    lost = drive.controller.lost_lines
    values = [
        ('mode', drive.controller.mode),
        ('mode_source', '/exo/mode' if drive.mode_received
         else 'initial_mode parameter (no /exo/mode received)'),
        ('drive_state', state),
        ('watchdog', 'hold' if state.startswith('hold') else 'ok'),
        ('stale_timeout_s', '{:g}'.format(drive.stale_timeout_s)),
    ]
    valves = drive.last_valves
    for k, line in enumerate('ab'):
        pressure = drive.pressures_pa[k]
        target = getattr(out, 'target_{}_pa'.format('pa' if k == 0 else 'pb')) if out else None
        if k in lost:
            chamber = 'lost'
        elif target is not None and math.isnan(target):
            chamber = 'open'
        else:
            chamber = 'closed'
        values += [
            ('line_{}_chamber'.format(line), chamber),
            ('line_{}_valve'.format(line), VALVE_NAMES[valves[k]] if valves else 'n/a'),
            ('line_{}_pressure'.format(line), _number(pressure, 'Pa')),
            ('line_{}_target'.format(line), _number(target, 'Pa')),
        ]
    values += [
        ('stiffness', _number(out.stiffness_nm_per_rad if out else None, 'N m/rad')),
        # the stiffness assist_as_needed adapts (what the drive asks for), n/a in other modes
        ('assist_stiffness', _number(drive.controller.assist_stiffness_nm_per_rad
                                     if drive.controller.mode == ASSIST_AS_NEEDED else None,
                                     'N m/rad')),
        ('effort', _number(out.effort_nm if out else None, 'N m')),
        ('set_position', _number(out.set_position_rad if out else None, 'rad')),
        ('faults', monitor.summary() or 'none'),
        ('fault_count', str(monitor.event_count)),
        ('command_path_source', path.source),
        ('command_latency', _number(path.latency_s, 's')),
        ('command_jitter', _number(path.jitter_s, 's')),
        ('command_latency_bounds', '{:.4f} .. {:.4f} s'.format(path.low_s, path.high_s)),
        ('command_latency_samples', str(path.samples)),
        ('line_a_residual_noise', _number(monitor.path.noise_pa(0), 'Pa')),
        ('line_b_residual_noise', _number(monitor.path.noise_pa(1), 'Pa')),
        ('judged_cycles', '{} of {}'.format(drive.inputs.paired_cycles, drive.inputs.cycles)),
        # the share of samples lost or incomplete on the link (a running mean)
        ('samples_lost', '{:.1f} %'.format(100.0 * drive.inputs.sample_loss_share)),
        ('samples_missed', '{:.1f} %'.format(100.0 * drive.inputs.missed_share)),
        ('valve_resends', str(drive.valve_sender.resends)),
        ('patient_servo', 'off: ' + blocked if blocked is not None else 'served'),
    ]
    if level == fault_monitor.OK:
        message = state or 'starting'
    elif monitor.summary():
        message = monitor.summary()
    elif blocked is not None and level == fault_monitor.WARN and not state.startswith('hold'):
        message = 'patient_in_charge torque servo off: ' + blocked
    else:
        message = state
    return DiagnosticStatus(
        level=LEVELS[level], name='exo_pneumatic/{}'.format(drive.joint),
        hardware_id=drive.joint, message=message,
        values=[KeyValue(key=key, value=value) for key, value in values])
