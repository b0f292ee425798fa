"""
Read rosbag2 MCAP bags: ours, ``ros2 bag record``'s (possibly split), or a single ``.mcap`` file.

Messages are decoded with ``rclpy.serialization.deserialize_message`` into the installed
message classes (any installed interface type, e.g. all of common_interfaces). API::

    from exo_pneumatic.bag.reader import bag_summary, iter_messages, flatten

    summary = bag_summary('/tmp/run1')   # dict: files, start_ns, end_ns, topics {name: {...}}
    for topic, type_name, log_time_ns, msg in iter_messages('/tmp/run1', topics=['/a']):
        row = flatten(msg, type_name)      # {'header.stamp.sec': 1, 'position.left_j5': 0.1}
"""

import glob
import heapq
import importlib
import os
from typing import Any
from typing import Collection
from typing import Iterable
from typing import Iterator
from typing import Mapping
from typing import Optional

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.recovery import file_order
from exo_pneumatic.bag.recovery import session_record


class BagError(Exception):
    """The path is not a readable rosbag2 MCAP bag, or a requested topic is not in it."""


def bag_files(path: str) -> list[str]:
    """
    Return the MCAP file paths of a bag, in order.

    :param path: a bag directory (with or without ``metadata.yaml``) or one ``.mcap`` file.
    :raises BagError: when nothing readable is there.
    """
    if os.path.isfile(path):
        if not path.endswith('.mcap'):
            raise BagError('{} is not an .mcap file'.format(path))
        return [path]
    if not os.path.isdir(path):
        raise BagError('bag {} does not exist'.format(path))
    try:
        info = bag_metadata.read_metadata(path)
    except FileNotFoundError:
        info = None
    except (ValueError, OSError) as error:
        raise BagError('cannot read metadata of {}: {}'.format(path, error))
    if info is not None:
        storage = info.get('storage_identifier', '')
        if storage != 'mcap':
            raise BagError('bag {} has storage {!r}; only mcap is supported'.format(
                path, storage))
        files = [os.path.join(path, name) for name in info.get('relative_file_paths') or []]
        missing = [name for name in files if not os.path.isfile(name)]
        if missing:
            raise BagError('bag {} lists missing files: {}'.format(path, ', '.join(missing)))
        if files:
            return files
    files = sorted(glob.glob(os.path.join(path, '*.mcap')),
                   key=lambda name: file_order(os.path.basename(name)))
    if not files:
        raise BagError('no .mcap file in {}'.format(path))
    return files


def _live_recording(path: str) -> Optional[BagError]:
    """Return a BagError if a live process is writing the bag of file ``path``, else None."""
    from exo_pneumatic.bag import lock as bag_lock
    bag_dir = os.path.dirname(os.path.abspath(path))
    try:
        info = bag_lock.probe(bag_dir)
    except OSError:
        return None
    if info is None or not info['held']:
        return None
    return BagError('{} has no summary yet: {}'.format(
        path, bag_lock.BagLockedError(bag_dir, info)))


def _summary(path: str) -> Any:
    from exo_pneumatic.bag.recovery import corrupt_errors
    from exo_pneumatic.bag.recovery import MIN_FINISHED_SIZE
    from exo_pneumatic.bag.recovery import seeking_reader
    summary = damage = None
    try:
        with open(path, 'rb') as stream:
            size = os.fstat(stream.fileno()).st_size
            if size < MIN_FINISHED_SIZE:
                damage = 'only {} bytes'.format(size)
            else:
                summary = seeking_reader(stream, size).get_summary()
    except OSError as error:
        raise BagError('cannot read {}: {}'.format(path, error.strerror or error))
    except corrupt_errors() as error:
        damage = str(error)
    if summary is None:
        live = _live_recording(path)
        if live is not None:
            raise live
    if damage is not None:
        raise BagError('{} is not a readable MCAP file ({}); try `bag recover`'.format(
            path, damage))
    if summary is None:
        raise BagError('{} has no summary section (recorder killed?); run `bag recover` on '
                       'its directory'.format(path))
    return summary


def bag_summary(path: str) -> dict[str, Any]:
    """
    Summarise a bag from its MCAP summary sections.

    :param path: a bag directory or one ``.mcap`` file.
    :returns: dict with ``files`` (paths), ``size_bytes``, ``start_ns``, ``end_ns``,
        ``duration_ns``, ``message_count``, ``topics`` (name -> dict with ``type``,
        ``count``, ``serialization_format``, ``offered_qos_profiles`` list, ``type_hash``),
        ``storage``, ``ros_distro`` and ``custom_data`` (from ``metadata.yaml`` when there is
        one; ``custom_data`` else from the first file's ``exo_pneumatic`` metadata record).
    :raises BagError: when the bag is unreadable.
    """
    files = bag_files(path)
    topics: dict[str, dict[str, Any]] = {}
    starts = []
    ends = []
    total = 0
    for name in files:
        summary = _summary(name)
        stats = summary.statistics
        counts = stats.channel_message_counts if stats else {}
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            entry = topics.setdefault(channel.topic, {
                'type': schema.name if schema else '',
                'count': 0,
                'serialization_format': channel.message_encoding,
                'offered_qos_profiles': bag_metadata.parse_qos(
                    channel.metadata.get('offered_qos_profiles', '')),
                'type_hash': channel.metadata.get('topic_type_hash', ''),
            })
            entry['count'] += counts.get(channel.id, 0)
        if stats and stats.message_count:
            starts.append(stats.message_start_time)
            ends.append(stats.message_end_time)
            total += stats.message_count
    distro = ''
    custom_data = None
    if os.path.isdir(path):
        try:
            info = bag_metadata.read_metadata(path)
            distro = info.get('ros_distro', '') or ''
            custom_data = info.get('custom_data')
        except (OSError, ValueError):
            distro = ''
    if not isinstance(custom_data, dict):
        custom_data = session_record(files[0]) if files else {}
    start = min(starts) if starts else 0
    end = max(ends) if ends else 0
    return {
        'files': files,
        'size_bytes': sum(os.path.getsize(name) for name in files),
        'storage': 'mcap',
        'ros_distro': distro,
        'start_ns': start,
        'end_ns': end,
        'duration_ns': end - start,
        'message_count': total,
        'topics': topics,
        'custom_data': {str(k): str(v) for k, v in custom_data.items()},
    }

    return {}


def simulated_time(summary: Mapping[str, Any]) -> bool:
    """Return whether the bag's log times are simulated time (recorded with use_sim_time)."""
    return (summary.get('custom_data') or {}).get(
        bag_metadata.TIME_BASE_KEY) == bag_metadata.SIMULATED_TIME


def time_origin_ns(summary: Mapping[str, Any]) -> int:
    """Return the log time that is 0 s: 0 on simulated time, else the bag's first message."""
    return 0 if simulated_time(summary) else int(summary['start_ns'])


def require_clock(summary: Mapping[str, Any], path: str) -> None:
    """
    Refuse a bag recorded on simulated time that holds no clock (every log time 0).

    :raises BagError: for such a bag.
    """
    if (simulated_time(summary)
            and summary.get('message_count', 0) > 1 and summary.get('duration_ns', 0) == 0):
        raise BagError(
            'bag {} has no clock: it was recorded with use_sim_time, but no /clock message '
            'reached the recorder, so every message is stamped 0 and the bag has no time axis '
            '(record beside a graph that publishes /clock, or without use_sim_time)'.format(path))


def message_class(type_name: str) -> Any:
    """
    Import the Python class of an installed message type.

    :param type_name: ``pkg/msg/Type``.
    :raises ImportError: when the interface package is not importable.
    :raises ValueError: when the name is not a message type.
    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError('type_name must be pkg/msg/Type, got {!r}'.format(type_name))
    module = importlib.import_module('{}.msg'.format(parts[0]))
    try:
        return getattr(module, parts[2])
    except AttributeError:
        raise ImportError('{} has no message {}'.format(module.__name__, parts[2]),
                          name=parts[0])


def _file_messages(path: str, topics: Optional[list[str]], raw_types: Collection[str] = (),
                   log_time_order: bool = True) -> Iterator[tuple[int, str, str, Any]]:
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    classes: dict[str, Any] = {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(
                topics=topics, log_time_order=log_time_order):
            type_name = schema.name if schema else ''
            if type_name in raw_types:
                yield message.log_time, channel.topic, type_name, message.data
                continue
            cls = classes.get(type_name)
            if cls is None:
                try:
                    cls = classes[type_name] = message_class(type_name)
                except (ImportError, ValueError) as error:
                    raise BagError('cannot decode {} ({}): {}'.format(
                        channel.topic, type_name, error))
            yield (message.log_time, channel.topic, type_name,
                   deserialize_message(message.data, cls))


def iter_messages(path: str, topics: Optional[Iterable[str]] = None,
                  raw_types: Collection[str] = (), summary: Optional[Mapping[str, Any]] = None,
                  written_order: bool = False) -> Iterator[tuple[str, str, int, Any]]:
    """
    Yield ``(topic, type_name, log_time_ns, decoded message)`` in log-time order.

    Messages of the same log time come in the order they were written (the recorder's order
    of reception).

    :param path: a bag directory or one ``.mcap`` file.
    :param topics: topic names to read; all when ``None``.
    :param raw_types: types (``pkg/msg/Type``) yielded as their CDR bytes, undecoded.
    :param summary: the bag's :func:`bag_summary`, if the caller has it already.
    :param written_order: yield the messages in the order they were written (the recorder's
        order of reception, file after file) instead: no sort, several times faster.
    :raises BagError: when the bag is unreadable or a requested topic is not in it.
    """
    if summary is None:
        summary = bag_summary(path)
    if topics is not None:
        topics = list(topics)
        unknown = [name for name in topics if name not in summary['topics']]
        if unknown:
            raise BagError('topic(s) not in bag {}: {} (topics: {})'.format(
                path, ', '.join(unknown), ', '.join(sorted(summary['topics']))))
    streams = [_file_messages(name, topics, raw_types, not written_order)
               for name in summary['files']]
    if written_order:
        for stream in streams:
            for log_time, topic, type_name, decoded in stream:
                yield topic, type_name, log_time, decoded
        return
    for log_time, topic, type_name, decoded in heapq.merge(*streams, key=lambda t: t[0]):
        yield topic, type_name, log_time, decoded


def field_names(msg: Any) -> Optional[list[str]]:
    """Return the field names of a decoded message object, or ``None`` for a non-message."""
    fields = getattr(msg, 'get_fields_and_field_types', None)
    if fields is not None:
        return list(fields())
    slots = getattr(type(msg), '__slots__', None)
    if slots and not isinstance(msg, (str, bytes)):
        return list(slots)
    return None


def _is_sequence(value: Any) -> bool:
    if isinstance(value, (str, bytes, bytearray)):
        return isinstance(value, (bytes, bytearray))
    return hasattr(value, '__len__') and hasattr(value, '__getitem__')


def _flatten(value: Any, prefix: str, out: dict[str, Any]) -> None:
    names = field_names(value)
    if names is not None:
        for name in names:
            _flatten(getattr(value, name), '{}.{}'.format(prefix, name) if prefix else name, out)
    elif isinstance(value, bytes) and len(value) == 1:
        out[prefix] = value[0]  # an rclpy ``byte``
    elif _is_sequence(value):
        for index, item in enumerate(value):
            _flatten(item, '{}[{}]'.format(prefix, index), out)
    else:
        if hasattr(value, 'item'):
            value = value.item()  # numpy scalar
        out[prefix] = value


def flatten(msg: Any, type_name: str = '') -> dict[str, Any]:
    """
    Flatten a decoded message into ``{column: scalar}``.

    One column per scalar field, dotted paths for nested messages (``header.stamp.sec``),
    ``name[i]`` for array elements. A ``sensor_msgs/msg/JointState`` uses the joint names
    instead: ``position.left_j5``, ``velocity.left_j5``, ``effort.left_j5`` (no ``name[i]``
    columns; an array entry without a name keeps its index).

    :param msg: a decoded rclpy message (or any message object with ``__slots__`` fields,
        e.g. one decoded by ``mcap_ros2``).
    :param type_name: its type, ``pkg/msg/Type``.
    """
    out: dict[str, Any] = {}
    if type_name in ('sensor_msgs/msg/JointState', 'sensor_msgs/JointState'):
        _flatten(msg.header, 'header', out)
        joint_names = list(msg.name)
        for field in ('position', 'velocity', 'effort'):
            for index, value in enumerate(getattr(msg, field)):
                key = joint_names[index] if index < len(joint_names) else '[{}]'.format(index)
                out['{}.{}'.format(field, key)] = float(value)
        return out
    _flatten(msg, '', out)
    return out
