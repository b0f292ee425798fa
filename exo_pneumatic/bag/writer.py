"""
A rosbag2-Jazzy-compatible MCAP bag directory writer.

No rclpy. Public API::

    from exo_pneumatic.bag.writer import BagWriter

    writer = BagWriter('/tmp/run1', compression='zstd')   # creates the directory
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', qos_profiles_yaml)
    writer.write('/joint_states', cdr_bytes, log_time_ns)  # CDR bytes as they came off the wire
    writer.close()                                         # summary section + metadata.yaml
    writer.message_counts                                  # {'/joint_states': 1}

The directory holds ``<name>_0.mcap`` (``_1``, ``_2`` ... when split by
``max_bag_size_bytes`` / ``max_bag_duration_s``), ``recording.lock`` while the bag is written
(:mod:`exo_pneumatic.bag.lock`), and ``metadata.yaml``
(``rosbag2_bagfile_information`` version 9, ``storage_identifier: mcap``). Each MCAP file has
profile ``ros2``, one schema per type (encoding ``ros2msg``, the full definition text rosbag2
writes, see :mod:`exo_pneumatic.wire.msgdefs`), one channel per topic (message encoding ``cdr``,
metadata ``offered_qos_profiles`` and ``topic_type_hash``), chunks compressed with zstd (default),
lz4 or none, chunk and message indexes, statistics and a ``rosbag2`` metadata record, so
``ros2 bag info``, Foxglove, PlotJuggler, ``rosbags`` and ``mcap`` read it.

The records are encoded by :class:`exo_pneumatic.bag.mcap_records.McapWriter`: the bytes
``mcap.writer.Writer`` would write for the same calls, at a fraction of its cost per message
(one ``struct`` pack and a few appends; indexes, statistics and compression once per chunk).

Each finished chunk goes straight to the operating system (the stream is unbuffered), so a
hard-killed writer (SIGKILL, power kept) loses at most the chunk it was filling: up to
``chunk_size_bytes`` of data or ``chunk_max_age_s`` seconds, whichever comes first.
:func:`exo_pneumatic.bag.recovery.recover` rewrites such a file from its intact chunks.
"""

from collections.abc import Iterable
from collections.abc import Mapping
from collections.abc import Sequence
import os
import threading
import time
from typing import Any

from exo_pneumatic import __version__
from exo_pneumatic.bag import lock as bag_lock
from exo_pneumatic.bag import mcap_records
from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.wire import msgdefs

COMPRESSIONS = mcap_records.COMPRESSIONS
DEFAULT_CHUNK_SIZE_BYTES = 1024 * 1024
LIBRARY = 'exo_pneumatic {}'.format(__version__)


class _UnbufferedFile:
    """A write-through file: every write reaches the OS before it returns."""

    def __init__(self, path: str) -> None:
        self._file = open(path, 'xb', buffering=0)
        self._position = 0

    def write(self, data: mcap_records.BytesLike) -> int:
        view = memoryview(data)
        while view:
            written = self._file.write(view)
            view = view[written:]
            self._position += written
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._file.close()


class _Topic:
    __slots__ = ('name', 'type_name', 'qos_profiles_yaml', 'type_hash', 'definition',
                 'count', 'channel_id')

    def __init__(self, name: str, type_name: str, qos_profiles_yaml: str, type_hash: str,
                 definition: str) -> None:
        self.name = name
        self.type_name = type_name
        self.qos_profiles_yaml = qos_profiles_yaml
        self.type_hash = type_hash
        self.definition = definition
        self.count = 0
        self.channel_id = 0  # set by _File.add_topic (MCAP channel ids start at 1)

    def topic_metadata(self) -> dict[str, Any]:
        return {
            'name': self.name,
            'type': self.type_name,
            'serialization_format': 'cdr',
            'offered_qos_profiles': bag_metadata.parse_qos(self.qos_profiles_yaml),
            'type_description_hash': self.type_hash,
        }


class _File:
    """One MCAP file of the bag being written."""

    def __init__(self, path: str, compression: str, chunk_size_bytes: int) -> None:
        self.path = path
        self.stream = _UnbufferedFile(path)
        try:
            self.writer = mcap_records.McapWriter(self.stream, chunk_size=chunk_size_bytes,
                                                  compression=compression)
            self.writer.start(profile='ros2', library=LIBRARY)
        except BaseException:
            self.stream.close()
            raise
        self.schema_ids: dict[str, int] = {}
        self.channel_ids: dict[str, int] = {}
        self.start_ns: int | None = None  # earliest log time, kept only when the bag splits
        # log time of the first message of the chunk being filled
        self.chunk_start_ns: int | None = None

    def flush(self) -> None:
        """Write the chunk being filled, if it holds a message."""
        self.writer.flush()
        self.chunk_start_ns = None

    def add_topic(self, topic: _Topic) -> None:
        schema_id = self.schema_ids.get(topic.type_name)
        if schema_id is None:
            schema_id = self.writer.register_schema(
                name=topic.type_name, encoding='ros2msg',
                data=topic.definition.encode('utf-8'))
            self.schema_ids[topic.type_name] = schema_id
        channel_id = self.writer.register_channel(
            topic=topic.name, message_encoding='cdr', schema_id=schema_id,
            metadata={'offered_qos_profiles': topic.qos_profiles_yaml,
                      'topic_type_hash': topic.type_hash})
        self.channel_ids[topic.name] = channel_id
        topic.channel_id = channel_id  # every topic is registered in each new file

    def info(self) -> dict[str, Any]:
        writer = self.writer
        count = writer.message_count
        start = writer.message_start_time if count else 0
        return {
            'path': os.path.basename(self.path),
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': (writer.message_end_time - start) if count else 0},
            'message_count': count,
        }


def bag_information(files: Sequence[Mapping[str, Any]],
                    topics: Iterable[tuple[Mapping[str, Any], int]],
                    custom_data: Mapping[str, str] | None) -> dict[str, Any]:
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files if f['message_count']]
    ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in files if f['message_count']]
    start = min(starts) if starts else 0
    return {
        'version': bag_metadata.METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f['message_count'] for f in files),
        'topics_with_message_count': [
            {'topic_metadata': metadata, 'message_count': count} for metadata, count in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': dict(custom_data or {}),
        'ros_distro': 'jazzy',
    }


class BagWriter:
    """
    Write a rosbag2 (Jazzy, storage ``mcap``) bag directory from serialized CDR messages.

    Thread-safe: ``add_topic``, ``write`` and ``close`` take one lock.

    :param bag_dir: the bag directory to create (must not exist, or be empty).
    :param compression: chunk compression, ``'zstd'`` (default), ``'lz4'`` or ``'none'``.
    :param chunk_size_bytes: uncompressed size at which a chunk is closed and written.
    :param max_bag_size_bytes: start a new file when the current one reaches this size;
        0 = never.
    :param max_bag_duration_s: start a new file when a message is this much later than the
        first of the current file; 0 = never.
    :param chunk_max_age_s: close a chunk whose first message is this old (bounds what a hard
        kill loses on slow topics); 0 = only by size.
    :param custom_data: str -> str dict stored as ``custom_data`` in ``metadata.yaml`` (and
        rosbag2's record) and as the MCAP metadata record
        :data:`exo_pneumatic.bag.metadata.SESSION_RECORD` at the start of every file (so that
        a killed recording keeps it too).
    :raises ValueError: for an invalid option.
    :raises FileExistsError: when ``bag_dir`` exists and is not empty.
    :raises exo_pneumatic.bag.lock.BagLockedError: when another writer starts in the same
        directory at the same moment.

    While the writer is open, ``bag_dir/recording.lock`` exists and is locked (see
    :mod:`exo_pneumatic.bag.lock`); :meth:`close` removes it once the bag is finalised.
    """

    def __init__(self, bag_dir: str, compression: str = 'zstd',
                 chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES, max_bag_size_bytes: int = 0,
                 max_bag_duration_s: float = 0.0, chunk_max_age_s: float = 1.0,
                 custom_data: Mapping[str, str] | None = None) -> None:
        mcap_records.compressor(compression)
        if int(chunk_size_bytes) <= 0:
            raise ValueError('chunk_size_bytes must be > 0, got {}'.format(chunk_size_bytes))
        if max_bag_size_bytes < 0:
            raise ValueError('max_bag_size_bytes must be >= 0, got {}'.format(
                max_bag_size_bytes))
        if max_bag_duration_s < 0:
            raise ValueError('max_bag_duration_s must be >= 0, got {}'.format(
                max_bag_duration_s))
        if chunk_max_age_s < 0:
            raise ValueError('chunk_max_age_s must be >= 0, got {}'.format(chunk_max_age_s))
        if not bag_dir:
            raise ValueError('bag_dir must not be empty')
        if os.path.exists(bag_dir) and (not os.path.isdir(bag_dir) or os.listdir(bag_dir)):
            raise FileExistsError('bag_dir {} exists and is not an empty directory'.format(
                bag_dir))
        os.makedirs(bag_dir, exist_ok=True)
        self.bag_dir = bag_dir
        self.compression = compression
        self.chunk_size_bytes = int(chunk_size_bytes)
        self.max_bag_size_bytes = int(max_bag_size_bytes)
        self.max_bag_duration_ns = int(max_bag_duration_s * 1e9)
        self.chunk_max_age_ns = int(chunk_max_age_s * 1e9)
        self._splits = bool(self.max_bag_size_bytes or self.max_bag_duration_ns)
        self.custom_data = dict(custom_data or {})
        self._name = os.path.basename(os.path.normpath(os.path.abspath(bag_dir)))
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._closed_files: list[dict[str, Any]] = []
        self._file: _File | None = None
        self._closed = False
        # Marks the bag as in progress until close(): `bag recover` and `session` leave it be.
        self._lock_file = bag_lock.create(bag_dir)
        try:
            self._open_file()
        except BaseException:
            self._lock_file.release()
            raise

    # -- public API -------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """Return True once :meth:`close` has run."""
        return self._closed

    @property
    def message_counts(self) -> dict[str, int]:
        """Return a dict: topic name -> number of messages written so far."""
        with self._lock:
            return {name: topic.count for name, topic in self._topics.items()}

    @property
    def paths(self) -> list[str]:
        """Paths of the bag's MCAP files so far (the last one still open unless closed)."""
        with self._lock:
            return [f['path'] for f in self._closed_files] + (
                [os.path.basename(self._file.path)] if self._file else [])

    def has_topic(self, name: str) -> bool:
        """Return whether topic ``name`` has been added."""
        with self._lock:
            return name in self._topics

    def add_topic(self, name: str, type_name: str, qos_profiles_yaml: str | Iterable[Any] = '',
                  type_hash: str | None = None, definition: str | None = None) -> None:
        """
        Declare a topic (an MCAP channel, with its type's schema).

        Adding a topic twice with the same type is a no-op.

        :param name: topic name, e.g. ``/joint_states``.
        :param type_name: ``pkg/msg/Type``.
        :param qos_profiles_yaml: offered QoS profiles as YAML text (see
            :func:`exo_pneumatic.bag.metadata.qos_yaml`), a list of profiles, or ``''``.
        :param type_hash: ``RIHS01_...``; looked up from the installed type when ``None``.
        :param definition: full ``ros2msg`` text; built from the installed ``.msg`` when
            ``None``.
        :raises ValueError: when the topic exists with another type, or the type is malformed.
        :raises exo_pneumatic.wire.msgdefs.DefinitionNotFoundError: type not installed and no
            ``definition`` given.
        """
        type_name = msgdefs.full_type_name(type_name)
        if not isinstance(qos_profiles_yaml, str):
            qos_profiles_yaml = bag_metadata.qos_yaml(qos_profiles_yaml)
        with self._lock:
            self._check_open()
            existing = self._topics.get(name)
            if existing is not None:
                if existing.type_name != type_name:
                    raise ValueError('topic {} already recorded as {}, not {}'.format(
                        name, existing.type_name, type_name))
                return
            if definition is None:
                definition = msgdefs.full_definition(type_name)
            if type_hash is None:
                type_hash = msgdefs.type_hash(type_name)
            topic = _Topic(name, type_name, qos_profiles_yaml or '', type_hash, definition)
            self._topics[name] = topic
            self._current().add_topic(topic)

    def write(self, topic: str, cdr_bytes: mcap_records.BytesLike, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """
        Append one serialized message.

        :param topic: a topic added with :meth:`add_topic`.
        :param cdr_bytes: the CDR-serialized message (bytes-like), written unchanged.
        :param log_time_ns: receive time, ns since the Unix epoch.
        :param publish_time_ns: send time, ns; defaults to ``log_time_ns``.
        :raises KeyError: when the topic was not added.
        :raises ValueError: when the writer is closed.
        """
        data = cdr_bytes if type(cdr_bytes) is bytes else bytes(cdr_bytes)
        if type(log_time_ns) is not int:
            log_time_ns = int(log_time_ns)
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        elif type(publish_time_ns) is not int:
            publish_time_ns = int(publish_time_ns)
        with self._lock:
            if self._closed:
                self._check_open()
            entry = self._topics[topic]
            current = self._current()
            if self._splits:
                if current.start_ns is not None and (
                        (self.max_bag_size_bytes
                         and current.writer.position >= self.max_bag_size_bytes)
                        or (self.max_bag_duration_ns
                            and log_time_ns - current.start_ns >= self.max_bag_duration_ns)):
                    # Split before this message, so that the last file is never empty.
                    self._split()
                    current = self._current()
            chunk_start = current.chunk_start_ns
            if (chunk_start is not None and self.chunk_max_age_ns
                    and log_time_ns - chunk_start >= self.chunk_max_age_ns):
                current.flush()
                chunk_start = None
            if current.writer.add_message(entry.channel_id, log_time_ns, data,
                                          publish_time_ns):
                current.chunk_start_ns = None  # the chunk holding this message was written
            elif chunk_start is None:
                current.chunk_start_ns = log_time_ns
            entry.count += 1
            if self._splits and (current.start_ns is None or log_time_ns < current.start_ns):
                current.start_ns = log_time_ns

    def flush_stale(self, now_ns: int | None = None) -> None:
        """
        Write the chunk being filled if its first message is older than ``chunk_max_age_s``.

        Call it periodically (the recorder does) so that slow topics reach the disk too.

        :param now_ns: current time in ns since the epoch; the system clock when ``None``.
        """
        now_ns = time.time_ns() if now_ns is None else int(now_ns)
        with self._lock:
            if self._closed or not self.chunk_max_age_ns:
                return
            current = self._current()
            start = current.chunk_start_ns
            if start is not None and now_ns - start >= self.chunk_max_age_ns:
                current.flush()

    def flush(self) -> None:
        """Write the chunk being filled now (costs compression ratio if done often)."""
        with self._lock:
            if not self._closed:
                self._current().flush()

    def close(self) -> None:
        """
        Finish the current file (summary section), write ``metadata.yaml``, drop the lock.

        Idempotent. When finishing fails (disk full ...), the lock file stays, not held.
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            finalised = False
            try:
                self._finish_file()
                bag_metadata.write_metadata(self.bag_dir, self._info())
                finalised = True
            finally:
                # A bag that could not be finalised keeps its (now stale) lock file: the mark
                # that it needs `bag recover`.
                self._lock_file.release(remove=finalised)

    def __enter__(self) -> 'BagWriter':
        """Return the writer (context manager use)."""
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Close the writer."""
        self.close()

    # -- internals --------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError('bag writer for {} is closed'.format(self.bag_dir))

    def _current(self) -> _File:
        # The file being written: none only after a split that failed (finishing a file or
        # opening the next raised), when nothing more can be written.
        if self._file is None:
            raise ValueError('bag writer for {}: no file open (a split failed); the bag '
                             'needs `bag recover`'.format(self.bag_dir))
        return self._file

    def _info(self) -> dict[str, Any]:
        files = list(self._closed_files)
        topics = [(t.topic_metadata(), t.count) for t in self._topics.values()]
        return bag_information(files, topics, self.custom_data)

    def _open_file(self) -> None:
        index = len(self._closed_files)
        path = os.path.join(self.bag_dir, '{}_{}.mcap'.format(self._name, index))
        self._file = _File(path, self.compression, self.chunk_size_bytes)
        if self.custom_data:
            self._file.writer.add_metadata(bag_metadata.SESSION_RECORD,
                                           {str(k): str(v) for k, v in self.custom_data.items()})
        for topic in self._topics.values():
            self._file.add_topic(topic)

    def _finish_file(self) -> None:
        current = self._current()
        self._file = None
        self._closed_files.append(current.info())
        info = self._info()
        current.writer.add_metadata('rosbag2', {
            'serialized_metadata': bag_metadata.dump(info),
            'ROS_DISTRO': 'jazzy'})
        current.writer.finish()
        current.stream.close()

    def _split(self) -> None:
        self._finish_file()
        self._open_file()


# -- recovery ---------------------------------------------------------------------------------
