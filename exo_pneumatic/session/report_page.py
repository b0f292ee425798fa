"""
The session report a person reads: one self-contained HTML page, ``<out>/report.html``.

Built from the session's summary (:func:`exo_pneumatic.session.report.summarise`
plus what :func:`exo_pneumatic.session.cli.run_session` adds): the subject and the exercise,
the setup (package version and commit, command, seed, parameter files with their digests),
the phase table, transparency (patient phases, robot / patient ratio), tracking, stiffness,
the switches' torque steps and excursions, the exercise's tracking, and the plots inlined as
base64 PNG, so that the one file opens in any browser, mailed or archived, without the
folder.  No script, no external resource.  No ROS, no numpy: plain data in, text out.
"""

import base64
import html
import os
from typing import Any
from typing import Iterable
from typing import Mapping
from typing import Optional
from typing import Sequence

REPORT_FILE = 'report.html'
MOVED_JOINT_NUMBERS = ('3', '5')
"""The joints the scenario moves (J3, J5): the per-joint tables of phases list these."""

STYLE = """
body { font-family: sans-serif; margin: 2em; color: rgb(34, 34, 34); max-width: 80em; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }
th { background: #f0f0f0; } td.text, th.text { text-align: left; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.4em 0; }
code { font-size: 0.9em; } .note { color: rgb(85, 85, 85); font-size: 0.9em; }
"""


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _number(value: Any, fmt: str = '{:.3f}', scale: float = 1.0) -> str:
    if value is None or isinstance(value, bool):
        return '-'
    try:
        return fmt.format(float(value) * scale)
    except (TypeError, ValueError):
        return _e(value)


def _table(header: Sequence[str], rows: Iterable[Sequence[str]], text_columns: int = 1,
           table_id: Optional[str] = None) -> str:
    """Return an HTML table; the first ``text_columns`` cells of a row are left-aligned text."""
    def cells(tag: str, values: Sequence[str]) -> str:
        return ''.join('<{0}{1}>{2}</{0}>'.format(
            tag, ' class="text"' if i < text_columns else '', v) for i, v in enumerate(values))
    body = ''.join('<tr>{}</tr>'.format(cells('td', row)) for row in rows)
    return '<table{}><thead><tr>{}</tr></thead><tbody>{}</tbody></table>'.format(
        ' id="{}"'.format(table_id) if table_id else '', cells('th', [_e(h) for h in header]),
        body)


def _setup_section(summary: Mapping[str, Any]) -> str:
    setup = summary.get('setup') or {}
    package = setup.get('package') or {}
    commit = package.get('git_commit')
    rows = [
        ('package', _e('exo_pneumatic {}'.format(package.get('version', '?')))),
        ('commit', _e('{}{}'.format(commit, ' (uncommitted changes)' if package.get('git_dirty')
                                    else '')) if commit else _e(package.get('source', '?'))),
        ('command', '<code>{}</code>'.format(_e(' '.join(['session'] + list(setup['argv'])))
                                             if setup.get('argv') is not None else
                                             'run through the Python API')),
        ('seed', _e(summary.get('seed'))),
        ('simulated time', _e('{:g} s, {}'.format(
            summary.get('duration_s', 0.0), 'real time' if summary.get('realtime')
            else 'lockstep'))),
        ('arms', _e(' '.join(summary.get('arms') or []))),
        ('wall time', _e('{:.1f} s, {} cycles ({:.0f} cycles/s)'.format(
            summary.get('wall_time_s', 0.0), summary.get('cycles', 0),
            summary.get('cycles_per_s', 0.0)))),
        ('bag', _e(summary.get('bag') or 'none (--no-bag)')),
    ]
    if setup.get('rerun_of'):
        rows.append(('re-run of', _e(setup['rerun_of'])))
    text = _table(['item', 'value'], rows, text_columns=2, table_id='setup')
    files = list(setup.get('params_files') or []) + list(setup.get('files') or [])
    if files:
        text += _table(['role', 'file', 'sha256', 'bytes'], [
            (_e(f.get('role')), _e(f.get('path')), '<code>{}</code>'.format(
                _e(str(f.get('sha256', f.get('error', '')))[:16])), _e(f.get('size_bytes', '-')))
            for f in files], text_columns=3, table_id='files')
    else:
        text += '<p class="note">No parameter file recorded: every parameter at its declared '\
                'default, or the rclpy arguments unknown (Python API).</p>'
    return text


def _phase_section(summary: Mapping[str, Any]) -> str:
    scenario = summary.get('scenario') or {}
    rows = [(_e(p['name']), _e(p['mode']), _number(p['start_s'], '{:.2f}'),
             _number(p['end_s'], '{:.2f}')) for p in scenario.get('phases', [])]
    rows += [(_e(p['name']), 'assist_as_needed', _number(p['start_s'], '{:.2f}'),
              _number(p['end_s'], '{:.2f}')) for p in scenario.get('assist_parts', [])]
    text = _table(['phase', 'mode', 'start s', 'end s'], rows, text_columns=2,
                  table_id='phases')
    changes = summary.get('mode_changes') or []
    if changes:
        text += '<p>Mode changes heard on <code>/exo/mode</code>: {}.</p>'.format(', '.join(
            '{} at {:.2f} s'.format(_e(c['mode']), c['time_s']) for c in changes))
    return text


def _transparency_section(summary: Mapping[str, Any]) -> str:
    rows: list[tuple[str, ...]] = []
    for phase in summary.get('patient_phases') or []:
        for joint, m in phase['joints'].items():
            rows.append((_e(phase['phase']), _e(joint), _number(m['interaction_rms_nm']),
                         _number(m['interaction_max_nm']),
                         _number(m['stiffness_nm_per_rad'], '{:.2f}'),
                         _number(m['damping_nms_per_rad']), _number(m['inertia_kgm2'], '{:.4f}'),
                         _number(m['impedance_nm_per_rad'], '{:.2f}')))
    text = ('<p>The interaction torque Q<sub>h</sub> the patient feels while he moves in '
            'patient_in_charge, and the interaction impedance |Z| = |K - M w<sup>2</sup> + j B w| '
            'at 1 Hz fitted to it.</p>')
    text += _table(['phase', 'joint', 'rms Qh N m', 'max Qh N m', 'K N m/rad', 'B N m s/rad',
                    'M kg m2', '|Z| N m/rad'], rows, text_columns=2, table_id='transparency')
    ratio = summary.get('transparency_ratio') or {}
    if ratio:
        text += '<p>Interaction torque RMS, robot / patient in charge, same patient motion: '\
                '{}.</p>'.format(', '.join('{} {:.1f}x'.format(_e(j), r)
                                           for j, r in ratio.items() if r is not None))
    rows = [(_e('{:.1f}-{:.1f} s'.format(s['start_s'], s['end_s'])), _e(s['mode'])) + tuple(
        '{} {}'.format(_e(j), _number(v)) for j, v in s['interaction_rms_nm'].items())
        for s in summary.get('motion_segments') or []]
    if rows:
        width = max(len(r) for r in rows)
        rows = [r + ('',) * (width - len(r)) for r in rows]
        text += _table(['patient moving', 'mode'] + ['rms Qh N m'] * (width - 2), rows,
                       text_columns=width, table_id='motion')
    return text


def _mode_rows(summary: Mapping[str, Any]) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    for mode, block in (summary.get('modes') or {}).items():
        for joint, m in block['joints'].items():
            rows.append((_e(mode), _e(joint), _number(m['interaction_rms_nm']),
                         _number(m['stiffness_measured_nm_per_rad'], '{:.2f}'),
                         _number(m['stiffness_drive_nm_per_rad'], '{:.2f}'),
                         _number(m.get('tracking_rms_rad'), '{:.4f}'),
                         _number(m.get('tracking_max_rad'), '{:.4f}'),
                         _number(m.get('tracking_final_rad'), '{:.4f}'),
                         _number(m.get('reach_time_s'), '{:.2f}'),
                         _number(m['peak_pressure_a_pa'], '{:.0f}', 1e-3),
                         _number(m['peak_pressure_b_pa'], '{:.0f}', 1e-3),
                         _number(m['air_used_kg'], '{:.3f}', 1e3)))
    return rows


def _tracking_section(summary: Mapping[str, Any]) -> str:
    robot = (summary.get('modes') or {}).get('robot_in_charge', {}).get('joints', {})
    rows = [(_e(j), _number(m.get('tracking_rms_rad'), '{:.4f}'),
             _number(m.get('tracking_max_rad'), '{:.4f}'),
             _number(m.get('tracking_final_rad'), '{:.4f}'),
             _number(m.get('reach_time_s'), '{:.2f}')) for j, m in robot.items()]
    text = '<p>robot_in_charge, command - q while holding each command:</p>'
    text += _table(['joint', 'rms rad', 'max rad', 'final rad', 'reach s'], rows,
                   table_id='tracking')
    exercise = summary.get('exercise')
    if exercise:
        text += '<p>Exercise {} ({}, {} repetitions){}:</p>'.format(
            _e(repr(exercise.get('name'))), _e(exercise.get('mode')),
            _e(exercise.get('repetitions')),
            '' if exercise.get('played') else ' <b>not played</b>')
        text += _table(['joint', 'rms rad', 'max rad', 'waypoint rad', 'final rad'], [
            (_e(j), _number(m['tracking_rms_rad'], '{:.4f}'),
             _number(m['tracking_max_rad'], '{:.4f}'),
             _number(m['waypoint_error_max_rad'], '{:.4f}'),
             _number(m['final_error_rad'], '{:.4f}'))
            for j, m in (exercise.get('joints') or {}).items()], table_id='exercise')
    return text


def _stiffness_section(summary: Mapping[str, Any]) -> str:
    rows = []
    for part, joints in (summary.get('stiffness_by_phase') or {}).items():
        for joint, v in joints.items():
            if joint[-1] not in MOVED_JOINT_NUMBERS:
                continue
            rows.append((_e(part), _e(joint), _number(v['stiffness_start_nm_per_rad'], '{:.2f}'),
                         _number(v['stiffness_max_nm_per_rad'], '{:.2f}'),
                         _number(v['stiffness_end_nm_per_rad'], '{:.2f}'),
                         _number(v['tracking_rms_rad'], '{:.4f}')))
    text = '<p>The drive stiffness K (eq. 14) by phase, at its start, its maximum and its end, '\
           'and the tracking RMS where a command stands (J3 and J5).</p>'
    return text + _table(['phase', 'joint', 'K start N m/rad', 'K max', 'K end', 'trk rms rad'],
                         rows, text_columns=2, table_id='stiffness')


def _switch_section(summary: Mapping[str, Any]) -> str:
    rows = []
    for s in summary.get('switches') or []:
        joints = s['joints']
        step_joint = max(joints, key=lambda j: joints[j]['max_torque_step_nm'])
        excursion_joint = max(joints, key=lambda j: joints[j]['max_excursion_rad'])
        rows.append((_e(s['to']), _number(s['time_s'], '{:.2f}'),
                     _number(s['max_torque_step_nm']), _e(step_joint),
                     _number(s['max_excursion_rad']), _e(excursion_joint),
                     _number(s['window_s'], '{:.1f}')))
    return _table(['switch to', 'at s', 'torque step N m/cycle', 'joint', 'excursion rad',
                   'joint', 'window s'], rows, text_columns=1, table_id='switches')


def _plot_section(plots: Sequence[str], titles: Mapping[str, str]) -> str:
    parts = []
    for path in plots:
        name = os.path.splitext(os.path.basename(path))[0]
        try:
            with open(path, 'rb') as stream:
                data = base64.b64encode(stream.read()).decode('ascii')
        except OSError as error:
            parts.append('<p class="note">{}: not readable ({})</p>'.format(_e(path), _e(error)))
            continue
        title = titles.get(name, name)
        parts.append('<figure><img id="plot-{0}" alt="{1}" src="data:image/png;base64,{2}">'
                     '<figcaption>{1}</figcaption></figure>'.format(_e(name), _e(title), data))
    if not parts:
        return '<p class="note">No plots (matplotlib missing: the plots extra).</p>'
    return ''.join(parts)


def report_html(summary: Mapping[str, Any], plot_titles: Optional[Mapping[str, str]] = None
                ) -> str:
    """
    Return the report page of a session summary.

    :param summary: the summary ``run_session`` returns (its ``plots`` are read and inlined).
    :param plot_titles: plot name (file stem) -> caption.
    """
    if plot_titles is None:
        from exo_pneumatic.session.report import PLOTS
        plot_titles = dict(PLOTS)
    subject = summary.get('subject_id')
    exercise = summary.get('exercise')
    exercise_name = exercise.get('name') if exercise else None
    heading = 'Session report: subject {}, exercise {}'.format(
        subject or '(none given)', exercise_name or '(the default reach)')
    sections = [
        ('setup', 'Setup', _setup_section(summary)),
        ('phases', 'Phases', _phase_section(summary)),
        ('transparency', 'Transparency (patient in charge)', _transparency_section(summary)),
        ('tracking', 'Tracking', _tracking_section(summary)),
        ('stiffness', 'Stiffness', _stiffness_section(summary)),
        ('switches', 'Mode switches: torque steps and excursions', _switch_section(summary)),
        ('modes', 'By mode and joint', _table(
            ['mode', 'joint', 'rms Qh N m', 'K meas N m/rad', 'K drv N m/rad', 'trk rms rad',
             'trk max rad', 'trk end rad', 'reach s', 'pa max kPa', 'pb max kPa', 'air g'],
            _mode_rows(summary), text_columns=2, table_id='modes')),
        ('plots', 'Plots (simulated time)', _plot_section(summary.get('plots') or [],
                                                          plot_titles)),
    ]
    body = ''.join('<section id="section-{}"><h2>{}</h2>{}</section>'.format(key, _e(title), text)
                   for key, title, text in sections)
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<title>{title}</title><style>{style}</style></head><body>'
            '<h1 id="title">{title}</h1>{body}</body></html>\n').format(
                title=_e(heading), style=STYLE, body=body)


def write_report(summary: Mapping[str, Any], path: str) -> str:
    """Write the report page of ``summary`` to ``path`` and return the path."""
    text = report_html(summary)
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(text)
    return path
