"""
The ``bag`` tool: inspect, export, plot and recover rosbag2 MCAP bags (ours or rosbag2's).

::

    exo-pneumatic bag info DIR
    exo-pneumatic bag export DIR --topic /joint_states --csv out.csv
    exo-pneumatic bag plot DIR --out plots/
    exo-pneumatic bag recover DIR

``export`` writes one row per message: ``log_time_ns``, ``time_s`` (seconds since the bag's
first message) and the flattened fields (see :func:`exo_pneumatic.bag.reader.flatten`).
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

from exo_pneumatic.bag.lock import BagLockedError
from exo_pneumatic.bag.reader import bag_summary
from exo_pneumatic.bag.reader import BagError
from exo_pneumatic.bag.reader import flatten
from exo_pneumatic.bag.reader import iter_messages
from exo_pneumatic.bag.recovery import recover
from exo_pneumatic.bag.recovery import RecoveryError

PLOT_GROUPS = (
    # (file stem, title, y label, topic patterns, scale)
    ('pressures', 'Chamber pressures', 'absolute pressure [kPa]',
     ('/exo/*/pressure_a', '/exo/*/pressure_b'), 1e-3),
    ('effort', 'Joint effort', 'torque [N m]', ('/exo/*/effort',), 1.0),
    ('stiffness', 'Joint stiffness', 'stiffness [N m/rad]', ('/exo/*/stiffness',), 1.0),
)


def _format_time(ns):
    seconds, rest = divmod(int(ns), 1000000000)
    text = time.strftime('%b %d %Y %H:%M:%S', time.localtime(seconds))
    return '{}.{:09d} ({}.{:09d})'.format(text, rest, seconds, rest)


def _format_size(size):
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return '{:.1f} {}'.format(size, unit) if unit != 'B' else '{} B'.format(size)
        size /= 1024.0


def info_text(path):
    """
    Return the ``ros2 bag info``-like description of a bag.

    :param path: a bag directory or one ``.mcap`` file.
    :raises BagError: when the bag is unreadable.
    """
    summary = bag_summary(path)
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
        'Start:             {}'.format(_format_time(summary['start_ns'])),
        'End:               {}'.format(_format_time(summary['end_ns'])),
        'Messages:          {}'.format(summary['message_count']),
    ]
    custom = summary.get('custom_data') or {}
    for index, key in enumerate(sorted(custom)):
        lines.append('{}{}: {}'.format('Custom data:       ' if index == 0 else ' ' * 19, key,
                                       custom[key]))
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


def export_csv(path, topic, csv_path):
    """
    Write the messages of one topic as CSV (two passes: the columns are the union of fields).

    :param path: a bag directory or one ``.mcap`` file.
    :param topic: the topic to export.
    :param csv_path: output file.
    :returns: number of rows written.
    :raises BagError: when the bag is unreadable or the topic is not in it.
    """
    start = bag_summary(path)['start_ns']
    columns = {}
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


def _numeric_series(msg, type_name):
    """Return {label suffix: value} of the plottable scalars of one message."""
    if type_name == 'sensor_msgs/msg/FluidPressure':
        return {'': float(msg.fluid_pressure)}
    values = {key: value for key, value in flatten(msg, type_name).items()
              if isinstance(value, (int, float)) and not isinstance(value, bool)
              and not key.startswith('header.') and 'variance' not in key}
    if len(values) == 1:
        return {'': float(next(iter(values.values())))}
    return {':' + key: float(value) for key, value in values.items()}


def _collect(path, topics, start):
    series = {}
    for topic, type_name, log_time, msg in iter_messages(path, topics):
        t = (log_time - start) / 1e9
        for suffix, value in _numeric_series(msg, type_name).items():
            times, values = series.setdefault(topic + suffix, ([], []))
            times.append(t)
            values.append(value)
    return series


def _joint_series(path, start):
    positions, efforts = {}, {}
    for _, type_name, log_time, msg in iter_messages(path, ['/joint_states']):
        t = (log_time - start) / 1e9
        for key, value in flatten(msg, type_name).items():
            field, _, joint = key.partition('.')
            target = {'position': positions, 'effort': efforts}.get(field)
            if target is not None:
                times, values = target.setdefault(joint, ([], []))
                times.append(t)
                values.append(value)
    return positions, efforts


def _figure(plt, series, title, ylabel, scale, out_path):
    figure, axes = plt.subplots(figsize=(10, 5))
    for label, (times, values) in sorted(series.items()):
        axes.plot(times, [v * scale for v in values], label=label, linewidth=0.8)
    axes.set_title(title)
    axes.set_xlabel('time since bag start [s]')
    axes.set_ylabel(ylabel)
    axes.grid(True, alpha=0.3)
    if len(series) <= 24:
        axes.legend(fontsize='x-small', ncol=2 if len(series) > 8 else 1, loc='best')
    figure.tight_layout()
    figure.savefig(out_path, dpi=100)
    plt.close(figure)
    return out_path


def plot_bag(path, out_dir):
    """
    Write PNG time series of the bag's joint, pressure, effort and stiffness topics.

    :param path: a bag directory or one ``.mcap`` file.
    :param out_dir: output directory (created).
    :returns: list of the PNG paths written (empty when nothing plottable is in the bag).
    :raises BagError: when the bag is unreadable.
    :raises ImportError: when matplotlib is not installed.
    """
    summary = bag_summary(path)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    os.makedirs(out_dir, exist_ok=True)
    start = summary['start_ns']
    written = []
    if summary['topics'].get('/joint_states', {}).get('count'):
        positions, efforts = _joint_series(path, start)
        if positions:
            written.append(_figure(plt, positions, 'Joint positions (/joint_states)',
                                   'position [rad]', 1.0,
                                   os.path.join(out_dir, 'joint_positions.png')))
        if efforts:
            written.append(_figure(plt, efforts, 'Joint efforts (/joint_states)',
                                   'effort [N m]', 1.0,
                                   os.path.join(out_dir, 'joint_efforts.png')))
    for stem, title, ylabel, patterns, scale in PLOT_GROUPS:
        topics = sorted(name for name, entry in summary['topics'].items()
                        if entry['count'] and any(fnmatch.fnmatchcase(name, p)
                                                  for p in patterns))
        if topics:
            series = _collect(path, topics, start)
            if series:
                written.append(_figure(plt, series, title, ylabel, scale,
                                       os.path.join(out_dir, stem + '.png')))
    return written


EXAMPLES = """examples:
  bag info out/session/bag
  bag export out/session/bag --topic /joint_states --csv joints.csv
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


def _parser():
    parser = argparse.ArgumentParser(
        prog='bag', description='Inspect, export, plot and recover rosbag2 MCAP bags.',
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest='command', required=True)
    raw = argparse.RawDescriptionHelpFormatter
    info = commands.add_parser('info', help='duration, start, counts and types per topic',
                               epilog='example: bag info out/session/bag', formatter_class=raw)
    info.add_argument('bag', help='bag directory (or one .mcap file)')
    export = commands.add_parser(
        'export', help='one topic as CSV (flattened fields)', formatter_class=raw,
        epilog='example: bag export out/session/bag --topic /joint_states --csv joints.csv')
    export.add_argument('bag', help='bag directory (or one .mcap file)')
    export.add_argument('--topic', required=True, help='topic to export')
    export.add_argument('--csv', required=True, help='output CSV file')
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


def main(argv=None):
    """Run the ``bag`` tool; return the exit status (2 on error)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else 2
    try:
        if args.command == 'info':
            print(info_text(args.bag))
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
