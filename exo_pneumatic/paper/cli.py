"""
``paper``: reproduce the paper's tables and figures from the drive model, and solve for drives.

Subcommands: ``profiles`` (Figures 3-6), ``deviation`` (Figure 7), ``gravity`` (Figures 8, 9
and the transparency figure of merit), ``solve`` (the inverse solver), ``envelope`` (the
achievable torque-stiffness set) and ``figures --out DIR`` (PNG plots; needs matplotlib).
The data commands take ``--format table|csv|json``.  With no subcommand it prints the profile
table, the transparency comparison and a summary.  Errors print a message on stderr and exit 2.
"""

import argparse
from collections.abc import Callable
from collections.abc import Mapping
from collections.abc import Sequence
import csv
import io
import json
import sys
from typing import TextIO

from exo_pneumatic.model import gravity as gravity_mod
from exo_pneumatic.model import profiles as profiles_mod
from exo_pneumatic.model import solver
from exo_pneumatic.model.geometry import DriveGeometry
from exo_pneumatic.model.profiles import ProfilePoint
from exo_pneumatic.model.solver import ChamberConfig
from exo_pneumatic.paper import figures

PROG = 'paper'

# Rounding of the printed values (stiffness to 1 mN m/rad so that 2.5051 prints as 2.505).
Row = Mapping[str, object]
"""One row of a table: column -> value."""
Command = Callable[[argparse.Namespace, TextIO], None]
"""A command's function: ``func(args, out)``."""

_DIGITS = {'pa_pa': 1, 'pb_pa': 1, 'torque_nm': 4, 'stiffness_nm_per_rad': 3}


def _r(value: float, digits: int) -> float:
    return round(float(value), digits) + 0.0  # + 0.0 turns -0.0 into 0.0


def _state(is_open: bool) -> str:
    return 'open' if is_open else 'closed'


def _cell(value: object, column: str) -> str:
    if not isinstance(value, float):
        return str(value)
    if column.endswith('_pa'):
        return '{:.1f}'.format(value)
    if column.startswith('stiffness'):
        return '{:.3f}'.format(value)
    return '{:.4f}'.format(value)


def _write_table(rows: Sequence[Row], columns: Sequence[str], out: TextIO,
                 title: str | None = None) -> None:
    """Write dict rows as an aligned text table (fixed decimals per column)."""
    if title:
        out.write(title + '\n')
    cells = [[_cell(row[c], c) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    out.write('  '.join(c.rjust(w) for c, w in zip(columns, widths)).rstrip() + '\n')
    for r in cells:
        out.write('  '.join(v.rjust(w) for v, w in zip(r, widths)).rstrip() + '\n')


def _write_csv(rows: Sequence[Row], columns: Sequence[str], out: TextIO) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator='\n',
                            extrasaction='ignore')
    writer.writeheader()
    writer.writerows(rows)
    out.write(buf.getvalue())


def _emit(args: argparse.Namespace, rows: Sequence[Row], columns: Sequence[str],
          json_obj: Mapping[str, object], out: TextIO, title: str | None = None) -> None:
    if args.format == 'json':
        out.write(json.dumps(json_obj) + '\n')
    elif args.format == 'csv':
        _write_csv(rows, columns, out)
    else:
        _write_table(rows, columns, out, title)


def _geometry(args: argparse.Namespace) -> DriveGeometry:
    return DriveGeometry(polytropic_n=args.polytropic_n,
                         dead_volume_a_m3=args.dead_volume_a_m3,
                         dead_volume_b_m3=args.dead_volume_b_m3)


def _gravity(args: argparse.Namespace) -> gravity_mod.GravityModel:
    return gravity_mod.GravityModel(mass_kg=args.mass_kg, com_m=args.com_m)


def _point_dict(p: ProfilePoint) -> dict[str, object]:
    return {'point': p.point, 'a': _state(p.a_open), 'b': _state(p.b_open),
            'pa_pa': _r(p.pa_pa, 1), 'pb_pa': _r(p.pb_pa, 1),
            'torque_nm': _r(p.torque_nm, 4),
            'stiffness_nm_per_rad': _r(p.stiffness_nm_per_rad, 3)}


PROFILE_COLUMNS = ('profile', 'point', 'a', 'b', 'pa_pa', 'pb_pa', 'torque_nm',
                   'stiffness_nm_per_rad')


def profiles_json(geometry: DriveGeometry) -> dict[str, dict[str, list[dict[str, object]]]]:
    """
    Return the ``profiles --format json`` object.

    :param geometry: the drive geometry.
    """
    tables = profiles_mod.all_profiles(geometry)
    return {'profiles': {name: [_point_dict(p) for p in table]
                         for name, table in tables.items()}}


def _cmd_profiles(args: argparse.Namespace, out: TextIO) -> None:
    obj = profiles_json(_geometry(args))
    rows = [dict(profile=name, **row) for name, table in obj['profiles'].items()
            for row in table]
    _emit(args, rows, PROFILE_COLUMNS, obj, out,
          title='Profiles A, B, C at x = 0 (pressures absolute, Pa)')


def _cmd_deviation(args: argparse.Namespace, out: TextIO) -> None:
    geometry = _geometry(args)
    data = figures.deviation_data(geometry, x_max_m=args.x_max_m, n_points=args.points)
    names = ['{}{}'.format(c['profile'], c['point']) for c in data['curves']]
    columns = ['x_m', 'q_rad'] + ['Q_{}_nm'.format(n) for n in names]
    rows: list[Row] = []
    for i, x in enumerate(data['x_m']):
        row = {'x_m': _r(x, 4), 'q_rad': _r(data['q_rad'][i], 4)}
        for name, curve in zip(names, data['curves']):
            row['Q_{}_nm'.format(name)] = _r(curve['torque_nm'][i], 4)
        rows.append(row)
    obj = {'deviation': {
        'x_m': [_r(x, 6) for x in data['x_m']],
        'q_rad': [_r(q, 6) for q in data['q_rad']],
        'curves': [{'profile': c['profile'], 'point': c['point'],
                    'torque_nm': [_r(v, 4) for v in c['torque_nm']]}
                   for c in data['curves']]}}
    _emit(args, rows, columns, obj, out,
          title='Figure 7: Q_p (N m) vs piston deviation x from points {} of A, B, C'.format(
              ', '.join(str(p) for p in figures.DEVIATION_POINTS)))


def _gravity_summary(data: figures.GravityData) -> dict[str, dict[str, float]]:
    return {c['profile']: {'point': c['point'], 'torque_nm': _r(c['config'].torque_nm, 4),
                           'stiffness_nm_per_rad': _r(c['config'].stiffness_nm_per_rad, 3),
                           'rms_nm': _r(c['transparency']['rms_nm'], 4),
                           'max_abs_nm': _r(c['transparency']['max_abs_nm'], 4)}
            for c in data['cases']}


def _write_transparency(summary: Mapping[str, Mapping[str, float]], out: TextIO) -> None:
    rows = [dict(profile=name, **row) for name, row in summary.items()]
    _write_table(rows, ('profile', 'point', 'torque_nm', 'stiffness_nm_per_rad', 'rms_nm',
                        'max_abs_nm'), out,
                 title='Transparency: Q_h = Q_g + Q_p over q in [-0.436, 0.436] rad')


def _cmd_gravity(args: argparse.Namespace, out: TextIO) -> None:
    data = figures.gravity_data(_geometry(args), _gravity(args), n_points=args.points)
    columns = ['q_rad', 'Q_g_nm']
    for c in data['cases']:
        key = '{}{}'.format(c['profile'], c['point'])
        columns += ['Q_p_{}_nm'.format(key), 'Q_h_{}_nm'.format(key)]
    rows: list[Row] = []
    for i, q in enumerate(data['q_rad']):
        row = {'q_rad': _r(q, 4), 'Q_g_nm': _r(data['torque_g_nm'][i], 4)}
        for c in data['cases']:
            key = '{}{}'.format(c['profile'], c['point'])
            row['Q_p_{}_nm'.format(key)] = _r(c['torque_p_nm'][i], 4)
            row['Q_h_{}_nm'.format(key)] = _r(c['torque_h_nm'][i], 4)
        rows.append(row)
    summary = _gravity_summary(data)
    obj = {'gravity': {
        'mass_kg': args.mass_kg, 'com_m': args.com_m,
        'q_rad': [_r(q, 6) for q in data['q_rad']],
        'torque_g_nm': [_r(v, 4) for v in data['torque_g_nm']],
        'cases': [{'profile': c['profile'], 'point': c['point'],
                   'torque_p_nm': [_r(v, 4) for v in c['torque_p_nm']],
                   'torque_h_nm': [_r(v, 4) for v in c['torque_h_nm']]}
                  for c in data['cases']],
        'transparency': summary}}
    _emit(args, rows, columns, obj, out,
          title='Figures 8, 9: gravity compensation, Q_h = Q_g + Q_p (N m)')
    if args.format == 'table':
        out.write('\n')
        _write_transparency(summary, out)


def _config_dict(config: ChamberConfig) -> dict[str, object]:
    return {'a': _state(config.a_open), 'pa_pa': _r(config.pa0_pa, 1),
            'b': _state(config.b_open), 'pb_pa': _r(config.pb0_pa, 1),
            'torque_nm': _r(config.torque_nm, 4),
            'stiffness_nm_per_rad': _r(config.stiffness_nm_per_rad, 4)}


def _cmd_solve(args: argparse.Namespace, out: TextIO) -> None:
    geometry = _geometry(args)
    config = solver.solve(args.torque, args.stiffness, geometry, args.floor_pa, args.ceil_pa)
    k_min, k_max = solver.stiffness_range_nm_per_rad(args.torque, geometry, args.floor_pa,
                                                     args.ceil_pa)
    row = _config_dict(config)
    row.update(stiffness_min_nm_per_rad=_r(k_min, 4), stiffness_max_nm_per_rad=_r(k_max, 4))
    obj = {'request': {'torque_nm': args.torque, 'stiffness_nm_per_rad': args.stiffness,
                       'p_floor_pa': args.floor_pa, 'p_ceil_pa': args.ceil_pa},
           'config': _config_dict(config),
           'stiffness_range_nm_per_rad': [_r(k_min, 4), _r(k_max, 4)]}
    _emit(args, [row], list(row), obj, out,
          title='Chamber configuration for Q* = {:g} N m, K* = {:g} N m/rad'.format(
              args.torque, args.stiffness))


def _cmd_envelope(args: argparse.Namespace, out: TextIO) -> None:
    geometry = _geometry(args)
    env = solver.envelope(geometry, args.floor_pa, args.ceil_pa, n_points=args.points)
    columns = ('torque_nm', 'stiffness_min_nm_per_rad', 'stiffness_max_nm_per_rad')
    rows = [{c: _r(env[c][i], 4) for c in columns} for i in range(len(env['torque_nm']))]
    obj = {'envelope': {c: [row[c] for row in rows] for c in columns}}
    obj['envelope'].update(p_floor_pa=args.floor_pa, p_ceil_pa=args.ceil_pa)
    _emit(args, rows, columns, obj, out,
          title='Envelope at x = 0, floor {:g} Pa, ceiling {:g} Pa'.format(
              args.floor_pa, args.ceil_pa))


def _cmd_figures(args: argparse.Namespace, out: TextIO) -> None:
    try:
        paths = figures.write_figures(args.out, _geometry(args), _gravity(args),
                                      args.floor_pa, args.ceil_pa)
    except ImportError as exc:
        raise _UsageError('the figures need matplotlib, which is not installed ({}); '
                          'install it with `pip install matplotlib` (the [plots] extra of '
                          'exo_pneumatic)'.format(exc)) from None
    for path in paths:
        out.write(path + '\n')


def _cmd_default(args: argparse.Namespace, out: TextIO) -> None:
    geometry = _geometry(args)
    _cmd_profiles(args, out)
    data = figures.gravity_data(geometry, _gravity(args))
    summary = _gravity_summary(data)
    out.write('\n')
    _write_transparency(summary, out)
    tables = profiles_mod.all_profiles(geometry)
    least = ', '.join('{} {:.3f}'.format(name, profiles_mod.min_stiffness_point(t)
                                         .stiffness_nm_per_rad)
                      for name, t in tables.items())
    out.write('\nsummary: profiles A/B/C reproduced, least stiffness at point 5 ({} N m/rad); '
              'transparency RMS |Q_h| A {:.3f} vs C {:.3f} N m\n'.format(
                  least, summary['A']['rms_nm'], summary['C']['rms_nm']))


class _UsageError(ValueError):
    pass


def _default(value: float, top: bool) -> float | str:
    # Options exist on the top parser and on each subcommand; a subcommand's own default would
    # overwrite a value given before the subcommand, so only the top parser has defaults.
    return value if top else argparse.SUPPRESS


def _add_geometry(parser: argparse.ArgumentParser, top: bool = False) -> None:
    group = parser.add_argument_group('drive (beyond the paper, defaults reproduce it)')
    group.add_argument('--polytropic-n', type=float, default=_default(1.0, top),
                       help='polytropic exponent n (1 isothermal, 1.4 adiabatic)')
    group.add_argument('--dead-volume-a-m3', type=float, default=_default(0.0, top),
                       help='dead volume of line a, m^3')
    group.add_argument('--dead-volume-b-m3', type=float, default=_default(0.0, top),
                       help='dead volume of line b, m^3')


def _add_limits(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--floor-pa', type=float, default=solver.DEFAULT_FLOOR_PA,
                        help='vacuum floor, Pa absolute (default 0)')
    parser.add_argument('--ceil-pa', type=float, default=solver.DEFAULT_CEIL_PA,
                        help='supply ceiling, Pa absolute (default 600000)')


def _add_gravity(parser: argparse.ArgumentParser, top: bool = False) -> None:
    default = gravity_mod.DEFAULT_GRAVITY
    parser.add_argument('--mass-kg', type=float, default=_default(default.mass_kg, top),
                        help='segment mass, kg (default 2.0)')
    parser.add_argument('--com-m', type=float, default=_default(default.com_m, top),
                        help='centre-of-mass distance, m (default 0.25493: Q_g = -5 N m)')


EPILOG = """\
examples:
  paper                                  # profile table, transparency A vs C, summary
  paper profiles --format csv            # Figures 3-6 as CSV
  paper solve --torque 5 --stiffness 20  # a chamber configuration for Q* and K*
  paper figures --out plots/             # PNGs of Figures 3-9 and the envelope

Each command has its own --help (paper solve --help). No ROS parameters: the ROS
graph is not used. Bad input: a message on stderr, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    """Return the argparse parser of ``paper``."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Reproduce the paper (Venev, Chakarov, Veneva: joint stiffness '
        'adjustment of a pneumatic driven exoskeleton) and solve for drive configurations.',
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_geometry(parser, top=True)
    _add_gravity(parser, top=True)
    parser.set_defaults(func=_cmd_default, format='table')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')

    def data_command(name: str, func: Command, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument('--format', choices=('table', 'csv', 'json'), default='table',
                       help='output format (default table)')
        _add_geometry(p)
        p.set_defaults(func=func)
        return p

    data_command('profiles', _cmd_profiles, 'profiles A, B, C: states, pressures, torque, '
                 'stiffness at x = 0 (Figures 3-6)')
    p = data_command('deviation', _cmd_deviation, 'Q_p(x) from points 1, 5, 9 (Figure 7)')
    p.add_argument('--points', type=int, default=29, help='number of deviations (default 29)')
    p.add_argument('--x-max-m', type=float, default=figures.DEVIATION_X_MAX_M,
                   help='half-range of x, m (default 0.014)')
    p = data_command('gravity', _cmd_gravity, 'Q_h = Q_g + Q_p for A point 5 and C point 5 '
                     '(Figures 8, 9) and the transparency figure of merit')
    p.add_argument('--points', type=int, default=21, help='number of deviations (default 21)')
    _add_gravity(p)
    p = data_command('solve', _cmd_solve, 'chamber configuration for a torque and stiffness')
    p.add_argument('--torque', type=float, required=True, metavar='NM',
                   help='desired torque Q*, N m')
    p.add_argument('--stiffness', type=float, default=0.0, metavar='NM_PER_RAD',
                   help='desired stiffness K*, N m/rad (default 0: the least)')
    _add_limits(p)
    p = data_command('envelope', _cmd_envelope, 'achievable (torque, stiffness) set at x = 0')
    p.add_argument('--points', type=int, default=25, help='number of torques (default 25)')
    _add_limits(p)
    p = sub.add_parser('figures', help='write PNG plots of Figures 3-9 and the envelope')
    p.add_argument('--out', required=True, metavar='DIR', help='output directory')
    _add_geometry(p)
    _add_gravity(p)
    _add_limits(p)
    p.set_defaults(func=_cmd_figures)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """
    Run ``paper`` and return its exit status (0 ok, 2 on bad input).

    :param argv: arguments without the program name (default ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        args.func(args, sys.stdout)
    except ValueError as exc:
        print('{}: error: {}'.format(PROG, exc), file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    return 0


if __name__ == '__main__':
    sys.exit(main())
