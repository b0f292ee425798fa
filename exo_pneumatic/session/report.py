"""
The session's summary metrics, table, JSON, CSV and plots (numpy; matplotlib only in plots).

Metrics, per mode and joint (see docs/session.md):

* interaction torque ``|Q_h|`` (what the patient feels: ``/exo/interaction_torque``): RMS and
  maximum over the samples where the patient moves in that mode;
* stiffness measured from the motion: the least-squares slope of ``Q_p`` against
  ``q - theta_s`` within each stretch of constant set position, over the same samples
  (``Q_p`` the plant's pneumatic torque on ``/joint_states``, ``theta_s`` the drive's set
  position), with the drive's own figure (the median of ``/exo/<joint>/stiffness``) next
  to it;
* tracking error in robot_in_charge, ``command - q``: RMS and maximum while holding (from
  ``settle`` after each command), the final error of each hold and the time to come within
  :data:`REACH_TOLERANCE_RAD` for good;
* peak line pressures, air drawn from the supply;

and per mode switch: the largest per-cycle change of ``Q_p`` and the largest excursion of the
joint from where it was at the switch, within the switch window; per phase (and per part of
the assist phase: passive, active) and joint: the drive's stiffness ``/exo/<joint>/stiffness``
at the start, its maximum and at the end, and the tracking RMS ``command - q`` where a command
stands; and per patient phase and moving joint: ``Q_h`` RMS and peak while he moves, and the
interaction impedance at :data:`IMPEDANCE_FREQUENCY_HZ` (:func:`interaction_impedance`).
"""

import csv
import json
import math
from typing import Any
from typing import Mapping
from typing import Sequence
from typing import TypeAlias

from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.model.gravity import GravityModel
from exo_pneumatic.session.data import SessionData
from exo_pneumatic.session.scenario import Scenario
import numpy as np
import numpy.typing as npt

FloatArray: TypeAlias = npt.NDArray[np.float64]
BoolArray: TypeAlias = npt.NDArray[np.bool_]

REACH_TOLERANCE_RAD = 0.05
MIN_SPAN_RAD = 0.02
"""Least deviation span (5th to 95th percentile) for a stiffness estimate, rad."""
IMPEDANCE_FREQUENCY_HZ = 1.0
"""Frequency at which the summary states the interaction impedance, Hz."""
MIN_IMPEDANCE_SAMPLES = 50
"""Least number of valid samples for an impedance fit."""


def _f(value: float | None, digits: int | None = None) -> float | None:
    """Return a JSON-safe float (None for NaN or inf)."""
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        return None
    return round(value, digits) if digits is not None else value


def _time_mask(data: SessionData, start_s: float, end_s: float) -> BoolArray:
    return (data.time_s >= start_s - 1e-9) & (data.time_s < end_s - 1e-9) & data.seen


def set_position_valid(data: SessionData) -> tuple[FloatArray, BoolArray]:
    """
    Return the forward-filled set position and a mask of rows where it is exact.

    The drives publish their set position every few cycles; a row between two samples is
    exact when both samples agree (the set position did not move in between).
    """
    sp = data.set_position_rad.copy()
    valid = np.zeros(sp.shape, dtype=bool)
    for i in range(sp.shape[1]):
        rows = np.flatnonzero(data.set_position_sampled[:, i])
        if rows.size == 0:
            continue
        values = data.set_position_rad[rows, i]
        filled = np.full(sp.shape[0], np.nan)
        for j, k in enumerate(rows):
            end = rows[j + 1] if j + 1 < rows.size else sp.shape[0]
            filled[k:end] = values[j]
            same = j + 1 < rows.size and values[j + 1] == values[j]
            valid[k:end, i] = same
        sp[:, i] = filled
    return sp, valid


def stiffness_from_motion(position_rad: npt.ArrayLike, set_position_rad: npt.ArrayLike,
                          effort_nm: npt.ArrayLike, compensation_nm: npt.ArrayLike,
                          min_segment: int = 10) -> float | None:
    """
    Return the stiffness felt in the motion: the slope of ``Q_p`` against ``q - theta_s``.

    A least-squares slope within each stretch of constant set position (every stretch gets
    its own intercept, so a re-trap, which moves ``theta_s`` and re-references the torque,
    adds nothing); ``Q_comp(theta_s)`` is subtracted first.  Stretches shorter than
    ``min_segment`` samples are left out.

    :returns: the slope, N m/rad, or None when the deviation spans less than
        :data:`MIN_SPAN_RAD`.
    """
    q = np.asarray(position_rad, dtype=float)
    sp = np.asarray(set_position_rad, dtype=float)
    x = q - sp
    y = np.asarray(effort_nm, dtype=float) - np.asarray(compensation_nm, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < min_segment or (np.percentile(x[ok], 95) - np.percentile(x[ok], 5)
                                  < MIN_SPAN_RAD):
        return None
    # stretches: consecutive valid samples with the same set position
    breaks = np.flatnonzero(~ok[1:] | ~ok[:-1] | (sp[1:] != sp[:-1])) + 1
    sxy = 0.0
    sxx = 0.0
    for segment in np.split(np.arange(x.size), breaks):
        segment = segment[ok[segment]]
        if segment.size < min_segment:
            continue
        dx = x[segment] - x[segment].mean()
        dy = y[segment] - y[segment].mean()
        sxy += float(dx @ dy)
        sxx += float(dx @ dx)
    if sxx <= 0.0 or sxx < (MIN_SPAN_RAD / 4.0) ** 2 * 10:
        return None
    return sxy / sxx


def interaction_impedance(time_s: npt.ArrayLike, position_rad: npt.ArrayLike,
                          velocity_rad_s: npt.ArrayLike, torque_nm: npt.ArrayLike,
                          frequency_hz: float = IMPEDANCE_FREQUENCY_HZ
                          ) -> dict[str, float] | None:
    """
    Fit ``Q_h ~ K (q - mean q) + B q' + M q'' + Q_0`` and return the impedance at a frequency.

    A linear least-squares fit (:func:`numpy.linalg.lstsq`) over the samples given, with
    ``q''`` differentiated from the velocity (:func:`numpy.gradient` against ``time_s``) and
    a constant ``Q_0`` (an offset, such as a gravity compensation error, is no stiffness);
    then ``|Z(f)| = |K - M w^2 + j B w|`` at ``w = 2 pi f``.  Non-finite samples are left
    out.  A motion at one frequency ``w_0`` alone determines ``K - M w_0^2`` and ``B`` but
    not ``K`` and ``M`` apart: ``condition`` (the condition number of the normalised
    regressors) says how well they are separated.

    :param time_s: sample times, s (increasing).
    :param position_rad: joint angle ``q``, rad.
    :param velocity_rad_s: joint velocity ``q'``, rad/s.
    :param torque_nm: the interaction torque ``Q_h``, N m.
    :param frequency_hz: the frequency of ``|Z|``, Hz.
    :returns: dict with ``stiffness_nm_per_rad`` (K), ``damping_nms_per_rad`` (B),
        ``inertia_kgm2`` (M), ``offset_nm`` (Q_0), ``impedance_nm_per_rad`` (``|Z(f)|``),
        ``frequency_hz``, ``condition`` and ``samples``; None with fewer than
        :data:`MIN_IMPEDANCE_SAMPLES` valid samples or regressors that do not vary
        independently (no motion).
    """
    t = np.asarray(time_s, dtype=float)
    q = np.asarray(position_rad, dtype=float)
    v = np.asarray(velocity_rad_s, dtype=float)
    y = np.asarray(torque_nm, dtype=float)
    if t.size < 3:
        return None
    a = np.gradient(v, t)
    ok = np.isfinite(t) & np.isfinite(q) & np.isfinite(v) & np.isfinite(a) & np.isfinite(y)
    n = int(ok.sum())
    if n < MIN_IMPEDANCE_SAMPLES:
        return None
    q, v, a, y = q[ok], v[ok], a[ok], y[ok]
    regressors = np.column_stack([q - q.mean(), v, a, np.ones(n)])
    norms = np.linalg.norm(regressors, axis=0)
    if np.any(norms <= 0.0):
        return None
    coefficients, _, rank, singular = np.linalg.lstsq(regressors / norms, y, rcond=None)
    if rank < regressors.shape[1]:
        return None
    k, b, m, offset = coefficients / norms
    w = 2.0 * math.pi * frequency_hz
    return {'stiffness_nm_per_rad': float(k), 'damping_nms_per_rad': float(b),
            'inertia_kgm2': float(m), 'offset_nm': float(offset),
            'impedance_nm_per_rad': float(abs(complex(k - m * w * w, b * w))),
            'frequency_hz': float(frequency_hz),
            'condition': float(singular[0] / singular[-1]), 'samples': n}


def _patient_phases(data: SessionData, scenario: Scenario) -> list[dict[str, Any]]:
    """Return, per patient_in_charge phase, Q_h RMS, peak and impedance per moving joint."""
    phases = []
    for name, mode, start, end in scenario.phases:
        if mode != PATIENT_IN_CHARGE or name == 'settle':
            continue
        mask = np.zeros(data.rows, dtype=bool)
        for m_start, m_end, motion_mode in scenario.motion:
            if motion_mode == PATIENT_IN_CHARGE and m_start < end and m_end > start:
                mask |= _time_mask(data, max(m_start, start), min(m_end, end))
        rows = np.flatnonzero(mask)
        joints: dict[str, dict[str, float | None]] = {}
        for joint in scenario.moved:
            i = data.joints.index(joint)
            fit = interaction_impedance(data.time_s[rows], data.position_rad[rows, i],
                                        data.velocity_rad_s[rows, i],
                                        data.interaction_nm[rows, i])
            entry = {'interaction_rms_nm': _f(_rms(data.interaction_nm[rows, i]), 4),
                     'interaction_max_nm': _f(_max_abs(data.interaction_nm[rows, i]), 4),
                     'impedance_nm_per_rad': None, 'stiffness_nm_per_rad': None,
                     'damping_nms_per_rad': None, 'inertia_kgm2': None,
                     'impedance_condition': None}
            if fit is not None:
                entry.update({'impedance_nm_per_rad': _f(fit['impedance_nm_per_rad'], 4),
                              'stiffness_nm_per_rad': _f(fit['stiffness_nm_per_rad'], 4),
                              'damping_nms_per_rad': _f(fit['damping_nms_per_rad'], 4),
                              'inertia_kgm2': _f(fit['inertia_kgm2'], 5),
                              'impedance_condition': _f(fit['condition'], 1)})
            joints[joint] = entry
        phases.append({'phase': name, 'start_s': _f(data.time_s[rows[0]], 3) if rows.size
                       else None, 'end_s': _f(data.time_s[rows[-1]], 3) if rows.size else None,
                       'impedance_frequency_hz': IMPEDANCE_FREQUENCY_HZ, 'joints': joints})
    return phases


def _rms(values: npt.ArrayLike) -> float | None:
    values = np.asarray(values)
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values ** 2))) if values.size else None


def _max_abs(values: npt.ArrayLike) -> float | None:
    values = np.asarray(values)
    values = values[np.isfinite(values)]
    return float(np.max(np.abs(values))) if values.size else None


def _tracking(data: SessionData, scenario: Scenario, i: int,
              settle_s: float = 1.5) -> dict[str, float | None]:
    """Return the robot_in_charge tracking metrics of joint ``i``."""
    commands = [t for t, _ in scenario.commands] + [scenario.reach_end_s]
    hold: list[FloatArray] = []
    finals: list[float] = []
    reach_times: list[float] = []
    for start, end in zip(commands[:-1], commands[1:]):
        mask = _time_mask(data, start, end)
        rows = np.flatnonzero(mask)
        if rows.size == 0:
            continue
        error = data.command_rad[rows, i] - data.position_rad[rows, i]
        if not np.isfinite(error).any():
            continue
        allow = min(settle_s, 0.5 * (end - start))
        hold.append(error[data.time_s[rows] >= start + allow])
        finals.append(abs(error[np.isfinite(error)][-1]))
        outside = np.flatnonzero(~(np.abs(error) < REACH_TOLERANCE_RAD))
        if outside.size == 0:
            reach_times.append(0.0)
        elif outside[-1] + 1 < rows.size:
            reach_times.append(float(data.time_s[rows[outside[-1] + 1]] - start))
        else:
            reach_times.append(math.inf)
    if not hold:
        return {}
    held = np.concatenate(hold)
    return {'tracking_rms_rad': _f(_rms(held), 5), 'tracking_max_rad': _f(_max_abs(held), 5),
            'tracking_final_rad': _f(max(finals), 5),
            'reach_time_s': _f(max(reach_times), 3)}


def stiffness_by_phase(data: SessionData,
                       scenario: Scenario) -> dict[str, dict[str, dict[str, float | None]]]:
    """
    Return, per phase (settle excluded) and assist part, per joint: the drive's stiffness.

    :returns: ``{part: {joint: {'stiffness_start_nm_per_rad', 'stiffness_max_nm_per_rad',
        'stiffness_end_nm_per_rad', 'tracking_rms_rad'}}}`` (None where nothing was seen; the
        tracking RMS only in the commanded modes, where a command stands).
    """
    parts = [(name, mode, start, end) for name, mode, start, end in scenario.phases
             if name != 'settle']
    parts += [(name, ASSIST_AS_NEEDED, start, end) for name, start, end in scenario.assist_parts]
    result = {}
    for part, mode, start, end in parts:
        rows = np.flatnonzero(_time_mask(data, start, end))
        per_joint: dict[str, dict[str, float | None]] = {}
        for i, name in enumerate(data.joints):
            k = data.stiffness_nm_per_rad[rows, i]
            k = k[np.isfinite(k)]
            per_joint[name] = {
                'stiffness_start_nm_per_rad': _f(k[0], 3) if k.size else None,
                'stiffness_max_nm_per_rad': _f(k.max(), 3) if k.size else None,
                'stiffness_end_nm_per_rad': _f(k[-1], 3) if k.size else None,
                'tracking_rms_rad': _f(_rms(data.command_rad[rows, i]
                                            - data.position_rad[rows, i]), 5)
                if mode != PATIENT_IN_CHARGE else None,
            }
        result[part] = per_joint
    return result


def summarise(data: SessionData, scenario: Scenario, gravity: Mapping[str, GravityModel],
              air_at_phase_start: Sequence[FloatArray] | None = None) -> dict[str, Any]:
    """
    Return the session summary (plain data, JSON-ready).

    :param data: the :class:`exo_pneumatic.session.data.SessionData` (trimmed).
    :param scenario: the :class:`exo_pneumatic.session.scenario.Scenario`.
    :param gravity: dict joint -> :class:`GravityModel` of its drive.
    :param air_at_phase_start: air used per joint (kg) at the start of every phase and at the
        end (len = phases + 1), or None.
    """
    joints = data.joints
    sp, sp_valid = set_position_valid(data)
    phases = scenario.phases
    air_phase: dict[str, FloatArray] = {}
    if air_at_phase_start is not None and len(air_at_phase_start) == len(phases) + 1:
        for p, (name, _, _, _) in enumerate(phases):
            air_phase[name] = air_at_phase_start[p + 1] - air_at_phase_start[p]
    modes: dict[str, dict[str, Any]] = {}
    for mode in MODES:
        phase_mask = np.zeros(data.rows, dtype=bool)
        air = np.zeros(len(joints))
        for name, phase_mode, start, end in phases:
            if phase_mode == mode and name != 'settle':
                phase_mask |= _time_mask(data, start, end)
                if name in air_phase:
                    air += air_phase[name]
        motion_mask = np.zeros(data.rows, dtype=bool)
        for start, end, motion_mode in scenario.motion:
            if motion_mode == mode:
                motion_mask |= _time_mask(data, start, end)
        per_joint: dict[str, dict[str, float | None]] = {}
        for i, name in enumerate(joints):
            rows = np.flatnonzero(motion_mask)
            entry: dict[str, float | None] = {
                'interaction_rms_nm': _f(_rms(data.interaction_nm[rows, i]), 4),
                'interaction_max_nm': _f(_max_abs(data.interaction_nm[rows, i]), 4),
            }
            valid = rows[sp_valid[rows, i]]
            comp = gravity[name].compensation_nm(np.nan_to_num(sp[valid, i])) if valid.size \
                else np.zeros(0)
            # only where the patient moves the joint: elsewhere no motion excites the spring
            entry['stiffness_measured_nm_per_rad'] = _f(stiffness_from_motion(
                data.position_rad[valid, i], sp[valid, i], data.effort_nm[valid, i], comp),
                3) if name in scenario.moved else None
            k_drive = data.stiffness_nm_per_rad[rows, i]
            k_drive = k_drive[np.isfinite(k_drive)]
            entry['stiffness_drive_nm_per_rad'] = _f(np.median(k_drive), 3) if k_drive.size \
                else None
            deviation = data.position_rad[rows, i] - sp[rows, i]
            entry['deviation_span_rad'] = _f(
                np.nanpercentile(deviation, 95) - np.nanpercentile(deviation, 5), 4) \
                if np.isfinite(deviation).any() else None
            prow = np.flatnonzero(phase_mask)
            entry['peak_pressure_a_pa'] = _f(np.nanmax(data.pressure_a_pa[prow, i]), 0) \
                if prow.size else None
            entry['peak_pressure_b_pa'] = _f(np.nanmax(data.pressure_b_pa[prow, i]), 0) \
                if prow.size else None
            entry['air_used_kg'] = _f(air[i]) if air_phase else None
            if mode == ROBOT_IN_CHARGE:
                entry.update(_tracking(data, scenario, i))
            per_joint[name] = entry
        modes[mode] = {'joints': per_joint,
                       'air_used_kg': _f(air.sum()) if air_phase else None}
    switches = []
    window = scenario.switch_window_s
    for t, mode in scenario.mode_requests:
        rows = np.flatnonzero(_time_mask(data, t, t + window))
        if rows.size < 2:
            continue
        switch: dict[str, Any] = {'time_s': t, 'to': mode, 'window_s': window, 'joints': {}}
        start = rows[0]
        for i, name in enumerate(joints):
            effort = data.effort_nm[rows, i]
            position = data.position_rad[rows, i]
            switch['joints'][name] = {
                'max_torque_step_nm': _f(np.nanmax(np.abs(np.diff(effort))), 4),
                'max_excursion_rad': _f(np.nanmax(np.abs(position - data.position_rad[start, i])),
                                        4)}
        switch['max_torque_step_nm'] = max(v['max_torque_step_nm'] for v in
                                           switch['joints'].values())
        switch['max_excursion_rad'] = max(v['max_excursion_rad'] for v in
                                          switch['joints'].values())
        switches.append(switch)
    segments = []
    for start, end, motion_mode in scenario.motion:
        rows = np.flatnonzero(_time_mask(data, start, end))
        segments.append({'start_s': start, 'end_s': end, 'mode': motion_mode,
                         'interaction_rms_nm': {
                             name: _f(_rms(data.interaction_nm[rows, data.joints.index(name)]),
                                      4) for name in scenario.moved}})
    ratio: dict[str, float | None] = {}
    for name in scenario.moved:
        patient = modes[PATIENT_IN_CHARGE]['joints'][name]['interaction_rms_nm']
        robot = modes[ROBOT_IN_CHARGE]['joints'][name]['interaction_rms_nm']
        if patient and robot is not None:
            ratio[name] = _f(robot / patient, 3)
    return {
        'modes': modes, 'switches': switches, 'transparency_ratio': ratio,
        'motion_segments': segments,
        'patient_phases': _patient_phases(data, scenario),
        'air_used_kg': {name: _f(value) for name, value in
                        zip(joints, air_at_phase_start[-1])} if air_at_phase_start else None,
        'air_used_by_phase_kg': {name: _f(v.sum()) for name, v in air_phase.items()},
        'stiffness_by_phase': stiffness_by_phase(data, scenario),
    }


def _cell(value: float | None, scale: float = 1.0, fmt: str = '{:.3f}') -> str:
    return '-' if value is None else fmt.format(value * scale)


def format_summary(summary: Mapping[str, Any]) -> str:
    """Return the summary as text: a table per mode and joint, switches, totals."""
    lines = []
    header = ('{:<18} {:<9} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>6} {:>6} '
              '{:>7}').format('mode', 'joint', 'rmsQh', 'maxQh', 'K_meas', 'K_drv', 'trkRMS',
                              'trkMax', 'trkEnd', 'reach', 'pa_max', 'pb_max', 'air')
    units = ('{:<18} {:<9} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>6} {:>6} '
             '{:>7}').format('', '', 'N m', 'N m', 'Nm/rad', 'Nm/rad', 'rad', 'rad', 'rad', 's',
                             'kPa', 'kPa', 'g')
    lines += ['session summary', header, units, '-' * len(header)]
    for mode, block in summary['modes'].items():
        for joint, m in block['joints'].items():
            lines.append(('{:<18} {:<9} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6} {:>6} '
                          '{:>6} {:>7}').format(
                mode, joint, _cell(m['interaction_rms_nm']), _cell(m['interaction_max_nm']),
                _cell(m['stiffness_measured_nm_per_rad'], fmt='{:.2f}'),
                _cell(m['stiffness_drive_nm_per_rad'], fmt='{:.2f}'),
                _cell(m.get('tracking_rms_rad'), fmt='{:.4f}'),
                _cell(m.get('tracking_max_rad'), fmt='{:.4f}'),
                _cell(m.get('tracking_final_rad'), fmt='{:.4f}'),
                _cell(m.get('reach_time_s'), fmt='{:.2f}'),
                _cell(m['peak_pressure_a_pa'], 1e-3, '{:.0f}'),
                _cell(m['peak_pressure_b_pa'], 1e-3, '{:.0f}'),
                _cell(m['air_used_kg'], 1e3, '{:.3f}')))
    lines.append('')
    for s in summary['switches']:
        worst_step = max(s['joints'], key=lambda j: s['joints'][j]['max_torque_step_nm'])
        worst_exc = max(s['joints'], key=lambda j: s['joints'][j]['max_excursion_rad'])
        lines.append('switch to {:<17} at {:6.2f} s: largest torque step {:.3f} N m/cycle ({}), '
                     'largest excursion {:.3f} rad ({}) within {:.1f} s'.format(
                         s['to'], s['time_s'], s['max_torque_step_nm'], worst_step,
                         s['max_excursion_rad'], worst_exc, s['window_s']))
    if summary.get('transparency_ratio'):
        lines.append('interaction torque RMS, robot / patient in charge (same patient motion): '
                     + ', '.join('{} {:.1f}x'.format(j, r) for j, r in
                                 summary['transparency_ratio'].items() if r is not None))
    for s in summary.get('motion_segments', []):
        lines.append('patient moving {:5.1f}-{:5.1f} s in {:<17}: interaction RMS '.format(
            s['start_s'], s['end_s'], s['mode']) + ', '.join(
                '{} {:.3f} N m'.format(j, v) for j, v in s['interaction_rms_nm'].items()
                if v is not None))
    stiffness = summary.get('stiffness_by_phase') or {}
    if stiffness:
        lines.append('drive stiffness K_drv start / max / end, N m/rad, and tracking RMS, rad, '
                     'by phase:')
        for part, joints in stiffness.items():
            lines.append('  {:<15} '.format(part) + ', '.join(
                '{} {}/{}/{} trk {}'.format(
                    j, _cell(v['stiffness_start_nm_per_rad'], fmt='{:.1f}'),
                    _cell(v['stiffness_max_nm_per_rad'], fmt='{:.1f}'),
                    _cell(v['stiffness_end_nm_per_rad'], fmt='{:.1f}'),
                    _cell(v['tracking_rms_rad'], fmt='{:.3f}'))
                for j, v in joints.items() if j[-1] in '35'))
    phases = summary.get('patient_phases') or []
    if phases:
        head = '{:<10} {:<9} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7}'
        lines += ['', 'patient phases (while he moves): interaction torque and impedance '
                  '|Z| = |K - M w^2 + j B w| at {:g} Hz'.format(
                      phases[0]['impedance_frequency_hz']),
                  head.format('phase', 'joint', 'rmsQh', 'maxQh', 'K', 'B', 'M', '|Z|'),
                  head.format('', '', 'N m', 'N m', 'Nm/rad', 'Nms/rad', 'kgm2', 'Nm/rad')]
        for p in phases:
            for joint, m in p['joints'].items():
                lines.append(head.format(
                    p['phase'], joint, _cell(m['interaction_rms_nm']),
                    _cell(m['interaction_max_nm']), _cell(m['stiffness_nm_per_rad'], fmt='{:.2f}'),
                    _cell(m['damping_nms_per_rad'], fmt='{:.3f}'),
                    _cell(m['inertia_kgm2'], fmt='{:.4f}'),
                    _cell(m['impedance_nm_per_rad'], fmt='{:.2f}')))
    by_phase = summary.get('air_used_by_phase_kg') or {}
    if by_phase:
        lines.append('air used: ' + ', '.join('{} {:.3f} g'.format(name, 1e3 * v)
                                              for name, v in by_phase.items()))
    if 'wall_time_s' in summary:
        lines.append('{} cycles in {:.1f} s wall ({:.0f} cycles/s, {:.2f}x real time)'.format(
            summary['cycles'], summary['wall_time_s'], summary['cycles_per_s'],
            summary['duration_s'] / summary['wall_time_s']))
    outputs = [summary.get('bag'), summary.get('csv')] + list(summary.get('plots', [])) + [
        summary.get('report')]
    lines.append('wrote: ' + ', '.join(p for p in outputs if p))
    return '\n'.join(lines)


def write_json(summary: Mapping[str, Any], path: str) -> str:
    """Write ``summary`` as JSON to ``path`` and return the path."""
    with open(path, 'w') as handle:
        json.dump(summary, handle, indent=2, sort_keys=False, allow_nan=False)
        handle.write('\n')
    return path


def write_csv(data: SessionData, path: str) -> str:
    """Write the per-cycle arrays as CSV (one row per cycle, columns per joint)."""
    fields = data.FIELDS
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['time_s', 'mode'] + ['{}.{}'.format(j, f) for f in fields
                                              for j in data.joints])
        mode_names = dict(enumerate(MODES))
        for k in range(data.rows):
            if not data.seen[k]:
                continue
            row = ['{:.3f}'.format(data.time_s[k]), mode_names.get(int(data.mode[k]), '')]
            for f in fields:
                row += ['{:.6g}'.format(v) for v in getattr(data, f)[k]]
            writer.writerow(row)
    return path


PLOTS = (
    ('positions', 'joint angle q (solid), set position (dotted), command (dashed), rad'),
    ('pressures', 'line pressure a (solid), b (dashed), kPa abs'),
    ('effort', 'pneumatic torque Q_p, N m'),
    ('stiffness', 'drive stiffness K of the trapped air, N m/rad'),
    ('interaction_torque', 'interaction torque Q_h (patient), N m'),
)


def write_plots(data: SessionData, scenario: Scenario, out_dir: str) -> list[str]:
    """
    Write one PNG per quantity against time, one panel per arm, robot and assist shaded.

    matplotlib is imported here, with the Agg canvas and no pyplot (no global state).

    :returns: the paths written.
    :raises ImportError: without matplotlib.
    """
    import os

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    arms = sorted({name.split('_')[0] for name in data.joints})
    sp, _ = set_position_valid(data)
    t = data.time_s
    colours = {1: 'tab:gray', 2: 'tab:brown', 3: 'tab:blue', 4: 'tab:purple', 5: 'tab:orange',
               6: 'tab:green'}
    paths = []
    for name, title in PLOTS:
        fig = Figure(figsize=(11, 3.2 * len(arms)), dpi=90)
        FigureCanvasAgg(fig)
        axes = fig.subplots(len(arms), 1, sharex=True, squeeze=False)[:, 0]
        for ax, arm in zip(axes, arms):
            for i, joint in enumerate(data.joints):
                if not joint.startswith(arm + '_'):
                    continue
                colour = colours[int(joint[-1])]
                label = joint
                if name == 'positions':
                    ax.plot(t, data.position_rad[:, i], color=colour, lw=1.0, label=label)
                    ax.plot(t, sp[:, i], color=colour, lw=0.8, ls=':')
                    ax.plot(t, data.command_rad[:, i], color=colour, lw=0.8, ls='--')
                elif name == 'pressures':
                    ax.plot(t, data.pressure_a_pa[:, i] * 1e-3, color=colour, lw=1.0,
                            label=label)
                    ax.plot(t, data.pressure_b_pa[:, i] * 1e-3, color=colour, lw=0.8, ls='--')
                elif name == 'effort':
                    ax.plot(t, data.effort_nm[:, i], color=colour, lw=1.0, label=label)
                elif name == 'stiffness':
                    ax.plot(t, data.stiffness_nm_per_rad[:, i], color=colour, lw=1.0,
                            label=label)
                else:
                    ax.plot(t, data.interaction_nm[:, i], color=colour, lw=1.0, label=label)
            for phase, mode, start, end in scenario.phases:
                if mode == ROBOT_IN_CHARGE:
                    ax.axvspan(start, end, color='tab:red', alpha=0.08, lw=0)
                elif mode == ASSIST_AS_NEEDED:
                    ax.axvspan(start, end, color='tab:green', alpha=0.08, lw=0)
                    ax.axvline(scenario.assist_active_s, color='tab:green', lw=0.8, ls='--')
                ax.axvline(start, color='k', lw=0.5, alpha=0.4)
                ax.text(start, 1.0, ' ' + phase, transform=ax.get_xaxis_transform(),
                        va='top', fontsize=7)
            ax.set_ylabel(arm)
            ax.grid(True, alpha=0.3)
            ax.legend(loc='upper right', fontsize=7, ncol=6)
        axes[0].set_title(title + ' (shaded: robot_in_charge red, assist_as_needed green, '
                          'dashed: passive | active)', fontsize=9)
        axes[-1].set_xlabel('simulated time, s')
        fig.tight_layout()
        path = os.path.join(out_dir, name + '.png')
        fig.savefig(path)
        paths.append(path)
    return paths
