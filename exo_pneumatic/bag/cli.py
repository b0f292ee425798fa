"""
The ``bag`` tool: inspect, export, plot and recover rosbag2 MCAP bags (ours or rosbag2's).

::

    exo-pneumatic bag info [--setup] DIR
    exo-pneumatic bag export DIR --topic /joint_states --csv out.csv
    exo-pneumatic bag export DIR --out tables/ [--joint J ...] [--format csv|parquet]
    exo-pneumatic bag plot DIR --out plots/
    exo-pneumatic bag recover DIR

``info`` also prints the bag's time base and its recorded setup
(:mod:`exo_pneumatic.bag.provenance`; ``--setup`` adds the parameter files' contents).
``export --topic`` writes one row per message: ``log_time_ns``, ``time_s`` (simulated time in a
bag recorded on simulated time, else seconds since the bag's first message) and the flattened
fields (see :func:`exo_pneumatic.bag.reader.flatten`); ``export --out`` one tidy table per
joint at the control rate (:mod:`exo_pneumatic.bag.tables`).
``plot`` writes PNG time series of joint positions / efforts (``/joint_states``), chamber
pressures (``/exo/*/pressure_a|b``), effort (``/exo/*/effort``) and stiffness
(``/exo/*/stiffness``), whichever exist. ``recover`` makes a hard-killed recording readable
(see :func:`exo_pneumatic.bag.recovery.recover`); it refuses a bag a live recorder is writing.
Errors go to stderr with exit status 2.
"""

import argparse
import csv
import fnmatch
import os
import sys
import time
from typing import Any
from typing import Optional
from typing import Sequence

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag import provenance
from exo_pneumatic.bag import tables
from exo_pneumatic.bag.lock import BagLockedError
from exo_pneumatic.bag.reader import bag_summary
from exo_pneumatic.bag.reader import BagError
from exo_pneumatic.bag.reader import flatten
from exo_pneumatic.bag.reader import iter_messages
from exo_pneumatic.bag.reader import require_clock
from exo_pneumatic.bag.reader import simulated_time
from exo_pneumatic.bag.reader import time_origin_ns
from exo_pneumatic.bag.recovery import recover
from exo_pneumatic.bag.recovery import RecoveryError

Series = dict[str, tuple[list[float], list[float]]]

PLOT_GROUPS = (
    # (file stem, title, y label, topic patterns, scale)
    ('pressures', 'Chamber pressures', 'absolute pressure [kPa]',
     ('/exo/*/pressure_a', '/exo/*/pressure_b'), 1e-3),
    ('effort', 'Joint effort', 'torque [N m]', ('/exo/*/effort',), 1.0),
    ('stiffness', 'Joint stiffness', 'stiffness [N m/rad]', ('/exo/*/stiffness',), 1.0),
)


def _format_time(ns: int, sim: bool = False) -> str:
    seconds, rest = divmod(int(ns), 1000000000)
    if sim:
        return '{}.{:09d} s simulated time'.format(seconds, rest)
    text = time.strftime('%b %d %Y %H:%M:%S', time.localtime(seconds))
    return '{}.{:09d} ({}.{:09d})'.format(text, rest, seconds, rest)


def _format_size(size: float) -> str:
    for unit in ('B', 'KiB', 'MiB'):
        if size < 1024:
            return '{:.1f} {}'.format(size, unit) if unit != 'B' else '{} B'.format(int(size))
        size /= 1024.0
    return '{:.1f} GiB'.format(size)


def info_text(path: str, setup_contents: bool = False) -> str:
    """
    Return the ``ros2 bag info``-like description of a bag, with its time base and setup.

    :param path: a bag directory or one ``.mcap`` file.
    :param setup_contents: also print the recorded parameter files' contents.
    :raises BagError: when the bag is unreadable.
    """
    summary = bag_summary(path)
    sim = simulated_time(summary)
    files = [os.path.basename(name) for name in summary['files']]
    lines = [
        'Files:             {}'.format(files[0]),
    ]
    lines += ['                   {}'.format(name) for name in files[1:]]
    lines += [
        'Bag size:          {}'.format(_format_size(summary['size_bytes'])),
        'Storage id:        {}'.format(summary['storage']),
        'ROS Distro:        {}'.format(summary['ros_distro'] or 'unknown'),
        'Duration:          {:.9f}s'.format(summary['duration_ns'] / 1e9),
        'Start:             {}'.format(_format_time(summary['start_ns'], sim)),
        'End:               {}'.format(_format_time(summary['end_ns'], sim)),
        'Messages:          {}'.format(summary['message_count']),
    ]
    custom = dict(summary.get('custom_data') or {})
    time_base = custom.get(bag_metadata.TIME_BASE_KEY)
    if time_base is not None:
        lines.append('Time base:         {}'.format(
            'simulated (/clock at reception, use_sim_time)' if sim else
            'wall clock at reception' if time_base == bag_metadata.WALL_TIME else time_base))
    try:
        require_clock(summary, path)
    except BagError as error:
        lines.append('                   WARNING: {}'.format(error))
    setup_text = custom.pop(bag_metadata.SETUP_KEY, None)
    shown = {key: value for key, value in custom.items() if key != bag_metadata.TIME_BASE_KEY}
    for index, key in enumerate(sorted(shown)):
        lines.append('{}{}: {}'.format('Custom data:       ' if index == 0 else ' ' * 19, key,
                                       shown[key]))
    setup = None
    if setup_text is not None:
        try:
            setup = provenance.read_setup({bag_metadata.SETUP_KEY: setup_text})
        except ValueError as error:
            lines.append('Setup:             unreadable: {}'.format(error))
    elif time_base is not None or shown:
        lines.append('Setup:             not recorded')
    if setup is not None:
        for index, line in enumerate(provenance.format_setup(setup, setup_contents)):
            lines.append('{}{}'.format('Setup:             ' if index == 0 else ' ' * 19, line))
        if setup.get('program') == 'session' and setup.get('argv') is not None:
            lines.append(' ' * 19 + 're-run: session --from-bag {} --out DIR'.format(path))
    topics = sorted(summary['topics'].items())
    width = max([len(name) for name, _ in topics] or [0])
    for index, (name, entry) in enumerate(topics):
        head = 'Topic information: ' if index == 0 else ' ' * 19
        lines.append('{}Topic: {} | Type: {} | Count: {} | Serialization Format: {}'.format(
            head, name.ljust(width), entry['type'], entry['count'],
            entry['serialization_format']))
    if not topics:
        lines.append('Topic information: (none)')
    return '\n'.join(lines)


def export_csv(path: str, topic: str, csv_path: str) -> int:
    """
    Write the messages of one topic as CSV (two passes: the columns are the union of fields).

    :param path: a bag directory or one ``.mcap`` file.
    :param topic: the topic to export.
    :param csv_path: output file.
    :returns: number of rows written.
    :raises BagError: when the bag is unreadable, has no clock, or the topic is not in it.
    """
    summary = bag_summary(path)
    require_clock(summary, path)
    start = time_origin_ns(summary)
    columns: dict[str, None] = {}
    for _, type_name, _, msg in iter_messages(path, [topic]):
        for key in flatten(msg, type_name):
            columns.setdefault(key, None)
    header = ['log_time_ns', 'time_s'] + list(columns)
    rows = 0
    with open(csv_path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=header, restval='')
        writer.writeheader()
        for _, type_name, log_time, msg in iter_messages(path, [topic]):
            row = flatten(msg, type_name)
            row['log_time_ns'] = log_time
            row['time_s'] = '{:.9f}'.format((log_time - start) / 1e9)
            writer.writerow(row)
            rows += 1
    return rows


def _numeric_series(msg: Any, type_name: str) -> dict[str, float]:
    """Return {label suffix: value} of the plottable scalars of one message."""
    if type_name == 'sensor_msgs/msg/FluidPressure':
        return {'': float(msg.fluid_pressure)}
    values = {key: value for key, value in flatten(msg, type_name).items()
              if isinstance(value, (int, float)) and not isinstance(value, bool)
              and not key.startswith('header.') and 'variance' not in key}
    if len(values) == 1:
        return {'': float(next(iter(values.values())))}
    return {':' + key: float(value) for key, value in values.items()}


def _collect(path: str, topics: Sequence[str], start: int) -> Series:
    series: Series = {}
    for topic, type_name, log_time, msg in iter_messages(path, topics):
        t = (log_time - start) / 1e9
        for suffix, value in _numeric_series(msg, type_name).items():
            times, values = series.setdefault(topic + suffix, ([], []))
            times.append(t)
            values.append(value)
    return series


def _joint_series(path: str, start: int) -> tuple[Series, Series]:
    positions: Series = {}
    efforts: Series = {}
    for _, type_name, log_time, msg in iter_messages(path, ['/joint_states']):
        t = (log_time - start) / 1e9
        for key, value in flatten(msg, type_name).items():
            field, _, joint = key.partition('.')
            target: Optional[Series] = {'position': positions, 'effort': efforts}.get(field)
            if target is not None:
                times, values = target.setdefault(joint, ([], []))
                times.append(t)
                values.append(value)
    return positions, efforts


def _figure(plt: Any, series: Series, title: str, ylabel: str, xlabel: str, scale: float,
            out_path: str) -> str:
    figure, axes = plt.subplots(figsize=(10, 5))
    for label, (times, values) in sorted(series.items()):
        axes.plot(times, [v * scale for v in values], label=label, linewidth=0.8)
    axes.set_title(title)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.grid(True, alpha=0.3)
    if len(series) <= 24:
        axes.legend(fontsize='x-small', ncol=2 if len(series) > 8 else 1, loc='best')
    figure.tight_layout()
    figure.savefig(out_path, dpi=100)
    plt.close(figure)
    return out_path


def plot_bag(path: str, out_dir: str) -> list[str]:
    """
    Write PNG time series of the bag's joint, pressure, effort and stiffness topics.

    :param path: a bag directory or one ``.mcap`` file.
    :param out_dir: output directory (created).
    :returns: list of the PNG paths written (empty when nothing plottable is in the bag).
    :raises BagError: when the bag is unreadable or has no clock.
    :raises ImportError: when matplotlib is not installed.
    """
    summary = bag_summary(path)
    require_clock(summary, path)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    start = time_origin_ns(summary)
    xlabel = 'simulated time [s]' if simulated_time(summary) else 'time since bag start [s]'
    written = []
    if summary['topics'].get('/joint_states', {}).get('count'):
        positions, efforts = _joint_series(path, start)
        if positions:
            written.append(_figure(plt, positions, 'Joint positions (/joint_states)',
                                   'position [rad]', xlabel, 1.0,
                                   os.path.join(out_dir, 'joint_positions.png')))
        if efforts:
            written.append(_figure(plt, efforts, 'Joint efforts (/joint_states)',
                                   'effort [N m]', xlabel, 1.0,
                                   os.path.join(out_dir, 'joint_efforts.png')))
    for stem, title, ylabel, patterns, scale in PLOT_GROUPS:
        topics = sorted(name for name, entry in summary['topics'].items()
                        if entry['count'] and any(fnmatch.fnmatchcase(name, p)
                                                  for p in patterns))
        if topics:
            series = _collect(path, topics, start)
            if series:
                written.append(_figure(plt, series, title, ylabel, xlabel, scale,
                                       os.path.join(out_dir, stem + '.png')))
    return written


EXAMPLES = """examples:
  bag info out/session/bag
  bag info --setup out/session/bag         # with the recorded parameter files
  bag export out/session/bag --topic /joint_states --csv joints.csv
  bag export out/session/bag --out tables/  # one table per joint, CSV
  bag export out/session/bag --out tables/ --joint right_j5 --format parquet
  bag plot out/session/bag --out plots/
  bag recover rosbag2_2025_06_01-14_03_07   # after the recorder was killed (SIGKILL, power)

Errors go to stderr with exit status 2. No ROS parameters; the ROS graph is not used."""

RECOVER_HELP = """Rewrite the .mcap files of a recording that was killed before it
could finalise (no summary section) from their intact chunks; rebuild metadata.yaml.

Refused (exit status 2, nothing changed) when a live recorder holds the bag's
recording.lock, when a file cannot be read (permission, I/O error), when a file
listed in metadata.yaml is missing, or when a file is not MCAP. A rewrite
replaces its file only once it has been read back completely. A stale
recording.lock (the recorder was killed) is removed once the bag is repaired."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='bag', description='Inspect, export, plot and recover rosbag2 MCAP bags.',
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest='command', required=True)
    raw = argparse.RawDescriptionHelpFormatter
    info = commands.add_parser(
        'info', help='duration, start, counts and types per topic, time base, setup',
        epilog='example: bag info out/session/bag', formatter_class=raw)
    info.add_argument('bag', help='bag directory (or one .mcap file)')
    info.add_argument('--setup', action='store_true',
                      help="also print the recorded parameter files' contents")
    export = commands.add_parser(
        'export', formatter_class=raw,
        help='one topic as CSV (flattened fields), or one table per joint (CSV, Parquet)',
        description='--topic T --csv FILE: one row per message of T, its fields flattened. '
                    '--out DIR: one tidy table per joint, DIR/<joint>.csv (or .parquet), one '
                    'row per /joint_states message: time_s, phase, mode, drive_state, '
                    'position_rad, velocity_rad_s, plant_effort_nm, set_position_rad, '
                    'pressure_a_pa, pressure_b_pa, pressure_a_target_pa, '
                    'pressure_b_target_pa, valve_a, valve_b, effort_nm, '
                    'stiffness_nm_per_rad, interaction_nm.',
        epilog='examples:\n  bag export out/session/bag --topic /joint_states --csv '
               'joints.csv\n  bag export out/session/bag --out tables/ --format parquet')
    export.add_argument('bag', help='bag directory (or one .mcap file)')
    export.add_argument('--topic', help='topic to export (with --csv)')
    export.add_argument('--csv', help='output CSV file of --topic')
    export.add_argument('--out', metavar='DIR', help='folder of the per-joint tables')
    export.add_argument('--joint', action='append', metavar='J',
                        help='a joint to export (repeat; default every joint of the bag)')
    export.add_argument('--format', choices=tables.FORMATS, default='csv',
                        help='table format (default csv; parquet needs pyarrow)')
    plot = commands.add_parser('plot', help='PNG time series of positions, pressures, ...',
                               epilog='example: bag plot out/session/bag --out plots/',
                               formatter_class=raw)
    plot.add_argument('bag', help='bag directory (or one .mcap file)')
    plot.add_argument('--out', required=True, help='output directory for the PNG files')
    recover_cmd = commands.add_parser(
        'recover', help='rewrite files of a killed recording and rebuild metadata.yaml',
        description=RECOVER_HELP, epilog='example: bag recover rosbag2_2025_06_01-14_03_07',
        formatter_class=raw)
    recover_cmd.add_argument('bag', help='bag directory')
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the ``bag`` tool; return the exit status (2 on error)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser()
    try:
        args = parser.parse_args(argv)
        if args.command == 'export':
            if args.out is None and (args.topic is None or args.csv is None):
                parser.error('export needs --topic T --csv FILE, or --out DIR')
            if args.out is not None and (args.topic is not None or args.csv is not None):
                parser.error('export takes --topic T --csv FILE or --out DIR, not both')
            if args.out is None and (args.joint or args.format != 'csv'):
                parser.error('--joint and --format go with --out DIR')
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else 2
    try:
        if args.command == 'info':
            print(info_text(args.bag, args.setup))
        elif args.command == 'export' and args.out is not None:
            for name in tables.write_tables(args.bag, args.out, args.joint, args.format):
                print('wrote {}'.format(name))
        elif args.command == 'export':
            rows = export_csv(args.bag, args.topic, args.csv)
            print('wrote {} rows of {} to {}'.format(rows, args.topic, args.csv))
        elif args.command == 'plot':
            written = plot_bag(args.bag, args.out)
            if not written:
                print('bag: nothing to plot in {} (no /joint_states, /exo/*/pressure_a|b, '
                      '/exo/*/effort or /exo/*/stiffness messages)'.format(args.bag),
                      file=sys.stderr)
                return 2
            for name in written:
                print('wrote {}'.format(name))
        else:
            result = recover(args.bag)
            stale = result['stale_lock']
            print('recovered {}: {} messages{}{}'.format(
                args.bag, result['metadata']['message_count'],
                '; rewrote ' + ', '.join(result['repaired']) if result['repaired'] else '',
                '; removed the stale lock of PID {} (started {})'.format(
                    stale.get('pid', '?'), stale.get('started', '?')) if stale else ''))
    except ImportError as error:
        print('bag: {} needs the Python package {!r} (pip install {}): {}'.format(
            args.command, error.name, error.name, error), file=sys.stderr)
        return 2
    except (BagError, BagLockedError, RecoveryError, OSError, ValueError) as error:
        print('bag: {}'.format(error), file=sys.stderr)
        return 2
    return 0
