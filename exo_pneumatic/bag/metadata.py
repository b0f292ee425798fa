"""
rosbag2 Jazzy ``metadata.yaml`` (version 9) and QoS-profile YAML, written as rosbag2 writes them.

No rclpy. QoS profiles are plain dicts (:func:`qos_dict` converts an ``rclpy.qos.QoSProfile``
or anything with the same attributes)::

    {'history': 'unknown', 'depth': 0, 'reliability': 'reliable', 'durability': 'volatile',
     'deadline': {'sec': 9223372036, 'nsec': 854775807}, 'lifespan': {...},
     'liveliness': 'automatic', 'liveliness_lease_duration': {...},
     'avoid_ros_namespace_conventions': False}

- :func:`qos_yaml` gives the block-style YAML text of a list of such dicts: the MCAP channel
  metadata value ``offered_qos_profiles``; in ``metadata.yaml`` (version 9) the same list is a
  real YAML sequence under ``topic_metadata.offered_qos_profiles``.
- :func:`validate_subject_id` and :func:`validate_metadata_text` check a patient or subject
  id and an exercise's name before they go into a bag's ``custom_data`` and its MCAP metadata
  record :data:`SESSION_RECORD` (``subject_id``, ``exercise``).
- :func:`metadata_yaml` renders a ``rosbag2_bagfile_information`` document from a dict with the
  keys rosbag2 uses; :func:`read_metadata` loads one (any version rosbag2 writes), normalising
  ``offered_qos_profiles`` to a list of dicts.
"""

import os
import re
from typing import Any
from typing import Iterable
from typing import Mapping

import yaml

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807

# rmw enum value -> rmw_qos_*_policy_to_str text (version 9 metadata writes the names).
HISTORY_NAMES = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
RELIABILITY_NAMES = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                     4: 'best_available'}
DURABILITY_NAMES = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                    4: 'best_available'}
LIVELINESS_NAMES = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                    5: 'best_available'}

SESSION_RECORD = 'exo_pneumatic'
"""Name of the MCAP metadata record that holds the bag's ``custom_data`` in every file."""
SUBJECT_KEY = 'subject_id'
EXERCISE_KEY = 'exercise'
TIME_BASE_KEY = 'time_base'
"""``custom_data`` key: the clock of the log times, :data:`SIMULATED_TIME` or :data:`WALL_TIME`."""
SIMULATED_TIME = 'simulated'
"""Log times are the ``/clock`` time at reception (a graph with ``use_sim_time``), ns."""
WALL_TIME = 'wall'
"""Log times are the system clock at reception, ns since the Unix epoch."""
SETUP_KEY = 'setup'
"""``custom_data`` key: the setup that made the bag, JSON (:mod:`exo_pneumatic.bag.provenance`)."""
PHASES_KEY = 'session_phases'
"""``custom_data`` key: a session's timeline, JSON ``[{name, mode, start_s, end_s}, ...]``."""
MAX_SUBJECT_ID_LENGTH = 64
_SUBJECT_ID = re.compile(r'[A-Za-z0-9][A-Za-z0-9._-]*')


def validate_subject_id(subject_id: Any) -> str:
    """
    Return ``subject_id`` if it is a valid patient or subject id.

    Accepted: 1 to :data:`MAX_SUBJECT_ID_LENGTH` ASCII letters, digits, ``.``, ``_`` and ``-``,
    starting with a letter or a digit (``P017``, ``subject-3``, ``2026.12_A``): safe in a file
    or folder name, a YAML scalar, a shell and a log line.  No names: an id keeps the bag
    pseudonymous.

    :raises ValueError: naming the problem (empty, a control character, another character
        not allowed, a leading ``.`` or ``-``, too long).
    """
    if not isinstance(subject_id, str):
        raise ValueError('subject id must be text, got {}'.format(type(subject_id).__name__))
    if not subject_id:
        raise ValueError('subject id must not be empty')
    for index, char in enumerate(subject_id):
        if not char.isprintable():
            raise ValueError('subject id {!r}: control character {!r} at position {}'.format(
                subject_id, char, index + 1))
    if len(subject_id) > MAX_SUBJECT_ID_LENGTH:
        raise ValueError('subject id: {} characters, at most {}'.format(
            len(subject_id), MAX_SUBJECT_ID_LENGTH))
    if not _SUBJECT_ID.fullmatch(subject_id):
        if subject_id[0] in '.-':
            raise ValueError('subject id {!r} must start with a letter or a digit'.format(
                subject_id))
        bad = next(c for c in subject_id if not re.fullmatch(r'[A-Za-z0-9._-]', c))
        raise ValueError('subject id {!r}: {!r} is not allowed; use ASCII letters, digits, '
                         '".", "_" and "-"'.format(subject_id, bad))
    return subject_id


def validate_metadata_text(text: Any, what: str, max_length: int = 200) -> str:
    """
    Return ``text`` if it may go into a bag's metadata as a value (an exercise's name).

    Not blank, printable characters only (no control characters: they would corrupt
    ``metadata.yaml`` and log lines), at most ``max_length`` characters.

    :param what: its name in the error message.
    :raises ValueError: naming the problem.
    """
    if not isinstance(text, str):
        raise ValueError('{} must be text, got {}'.format(what, type(text).__name__))
    if not text.strip():
        raise ValueError('{} must not be empty'.format(what))
    for index, char in enumerate(text):
        if not char.isprintable():
            raise ValueError('{} {!r}: control character {!r} at position {}'.format(
                what, text, char, index + 1))
    if len(text) > max_length:
        raise ValueError('{}: {} characters, at most {}'.format(what, len(text), max_length))
    return text


def _policy_name(value: Any, names: Mapping[int, str]) -> str:
    if isinstance(value, str):
        return value
    return names.get(int(getattr(value, 'value', value)), 'unknown')


def _time_dict(value: Any) -> dict[str, int]:
    if isinstance(value, dict):
        return {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
    nanoseconds = int(getattr(value, 'nanoseconds', value))
    return {'sec': nanoseconds // 1000000000, 'nsec': nanoseconds % 1000000000}


def qos_dict(profile: Any) -> dict[str, Any]:
    """
    Return the rosbag2 (version 9) dict of one QoS profile.

    :param profile: an ``rclpy.qos.QoSProfile`` (or an object with its attributes, enums as
        ints or names, durations as ``rclpy.duration.Duration``, ns ints or sec/nsec dicts), or a
        dict already in the rosbag2 form.
    """
    get = profile.get if isinstance(profile, dict) else (
        lambda key: getattr(profile, key))
    return {
        'history': _policy_name(get('history'), HISTORY_NAMES),
        'depth': int(get('depth') or 0),
        'reliability': _policy_name(get('reliability'), RELIABILITY_NAMES),
        'durability': _policy_name(get('durability'), DURABILITY_NAMES),
        'deadline': _time_dict(get('deadline')),
        'lifespan': _time_dict(get('lifespan')),
        'liveliness': _policy_name(get('liveliness'), LIVELINESS_NAMES),
        'liveliness_lease_duration': _time_dict(get('liveliness_lease_duration')),
        'avoid_ros_namespace_conventions': bool(get('avoid_ros_namespace_conventions')),
    }


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper; a text of several lines is written as a literal block."""


def _represent_text(dumper: yaml.SafeDumper, text: str) -> yaml.ScalarNode:
    # A literal block keeps a parameter file's contents readable in metadata.yaml; PyYAML
    # falls back to a quoted style by itself where a block cannot hold the text exactly.
    style = '|' if '\n' in text else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', text, style=style)


_Dumper.add_representer(str, _represent_text)

_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""libyaml's safe loader where PyYAML has it (a bag's QoS texts, parsed per channel, take
seconds with the pure-Python one), else PyYAML's own."""


def load(text: Any) -> Any:
    """Return the data of a YAML text or stream (``yaml.safe_load``, with libyaml if there)."""
    return yaml.load(text, Loader=_LOADER)


def dump(value: Any) -> str:
    """
    Return block-style YAML text (no trailing newline) of nested dicts, lists and scalars.

    ``yaml.safe_dump`` with the keys in their order (rosbag2's), no line folding, and texts of
    several lines as literal blocks; yaml-cpp (rosbag2's reader) and PyYAML read it
    (docs/recording.md, test/test_bag_metadata.py).
    """
    text = yaml.dump(value, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 30)
    return text[:-1] if text.endswith('\n') else text


def qos_yaml(profiles: Iterable[Any]) -> str:
    """
    Return the YAML text of a list of QoS profiles, as rosbag2 stores ``offered_qos_profiles``.

    :param profiles: iterable of QoS profiles (see :func:`qos_dict`).
    """
    return dump([qos_dict(profile) for profile in profiles])


def parse_qos(value: Any) -> list[Any]:
    """
    Return ``offered_qos_profiles`` as a list of dicts.

    :param value: a YAML string (metadata versions 4-8 and MCAP channel metadata), a list
        (version 9), or ``None``/``''``.
    """
    if not value:
        return []
    if isinstance(value, str):
        value = load(value) or []
    return list(value)


def metadata_yaml(info: Mapping[str, Any]) -> str:
    """
    Return the ``metadata.yaml`` text of a bag.

    :param info: dict with the ``rosbag2_bagfile_information`` keys (``version``,
        ``storage_identifier``, ``duration``, ...), in rosbag2's order.
    """
    return dump({'rosbag2_bagfile_information': info}) + '\n'


def write_metadata(bag_dir: str, info: Mapping[str, Any]) -> None:
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, fsync, then rename)."""
    path = os.path.join(bag_dir, METADATA_FILE)
    temporary = path + '.tmp'
    try:
        with open(temporary, 'w', encoding='utf-8') as stream:
            stream.write(metadata_yaml(info))
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        try:
            os.unlink(temporary)
        except OSError:
            pass
        raise


def read_metadata(bag_dir: str) -> dict[str, Any]:
    """
    Load ``bag_dir/metadata.yaml``.

    :returns: the ``rosbag2_bagfile_information`` dict, with every topic's
        ``offered_qos_profiles`` normalised to a list of dicts.
    :raises FileNotFoundError: when there is no ``metadata.yaml``.
    :raises ValueError: when the file is not rosbag2 metadata.
    """
    path = os.path.join(bag_dir, METADATA_FILE)
    with open(path, encoding='utf-8') as stream:
        document = load(stream)
    if not isinstance(document, dict) or 'rosbag2_bagfile_information' not in document:
        raise ValueError('{} has no rosbag2_bagfile_information'.format(path))
    info = document['rosbag2_bagfile_information']
    for entry in info.get('topics_with_message_count') or []:
        topic = entry['topic_metadata']
        topic['offered_qos_profiles'] = parse_qos(topic.get('offered_qos_profiles'))
    return info
