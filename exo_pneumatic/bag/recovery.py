"""
Recovery of a hard-killed bag, and the checks on a bag directory (no rclpy).

:func:`recover` rewrites a file without its summary section (the writer was killed) from its
intact chunks and rebuilds ``metadata.yaml``; it also rebuilds a missing ``metadata.yaml`` of
intact files. It refuses a bag whose lock a live writer holds (:mod:`exo_pneumatic.bag.lock`),
and it replaces a file only by a rewrite it has read back in full. Only a truncated or corrupt
MCAP file is recoverable: a file that cannot be read (permissions, I/O errors) is reported as
such. :func:`check_bag_dir` and :func:`remove_bag` recognise and delete a finalised bag
directory and nothing else.

    from exo_pneumatic.bag.recovery import recover
    recover('/tmp/run1')                                   # after a SIGKILL of the recorder
"""

from __future__ import annotations

from collections.abc import Mapping
import os
import shutil
from typing import Any
from typing import BinaryIO
from typing import TYPE_CHECKING

from exo_pneumatic.bag import lock as bag_lock
from exo_pneumatic.bag import mcap_records
from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag import writer

if TYPE_CHECKING:  # the annotations only (mcap is imported where it is used)
    from mcap.reader import SeekingReader


class RecoveryError(Exception):
    """:func:`recover` could not repair a bag; the message says what, and nothing was replaced."""


def corrupt_errors() -> tuple[type[Exception], ...]:
    """Return the exceptions by which mcap's readers report damaged (not unreadable) data."""
    import struct

    from mcap.exceptions import McapError
    errors = [McapError, ValueError, EOFError, RuntimeError, struct.error, OverflowError,
              IndexError, KeyError]
    try:
        import zstandard
        errors.append(zstandard.ZstdError)
    except ImportError:
        pass
    return tuple(errors)


# The smallest file with a summary section: magic, header, data end, footer, magic.
MIN_FINISHED_SIZE = 2 * len(mcap_records.MAGIC) + 9 + 4 + 13 + 29


def seeking_reader(stream: BinaryIO, size: int) -> SeekingReader:
    from mcap.reader import SeekingReader
    # No record is larger than the file: a garbage length is an error, never a huge read.
    return SeekingReader(stream, validate_crcs=True, record_size_limit=max(size, 1))


def session_record(path: str) -> dict[str, str]:
    """
    Return the ``exo_pneumatic`` metadata record of one MCAP file, or ``{}``.

    The writer puts it right after the header, so only the start of the file is read: this
    works on a finalised file and on one cut off by a kill.
    """
    from mcap.records import Header
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader
    try:
        with open(path, 'rb') as stream:
            size = os.fstat(stream.fileno()).st_size
            for record in StreamReader(stream, record_size_limit=max(size, 1)).records:
                if isinstance(record, Metadata):
                    if record.name == bag_metadata.SESSION_RECORD:
                        return dict(record.metadata)
                elif not isinstance(record, Header):
                    break
    except (OSError,) + tuple(corrupt_errors()):
        return {}
    return {}


def _file_state(path: str) -> str:
    """
    Return ``'intact'`` (readable summary section) or ``'damaged'`` (truncated or corrupt).

    :raises OSError: when the file cannot be opened or read (never taken for damage).
    :raises RecoveryError: when the file does not start with the MCAP magic.
    """
    with open(path, 'rb') as stream:
        size = os.fstat(stream.fileno()).st_size
        if stream.read(len(mcap_records.MAGIC)) != mcap_records.MAGIC:
            raise RecoveryError('{} is not an MCAP file (no MCAP magic at its start); nothing '
                                'was rewritten'.format(path))
        if size < MIN_FINISHED_SIZE:
            return 'damaged'
        stream.seek(0)
        try:
            summary = seeking_reader(stream, size).get_summary()
        except corrupt_errors():
            return 'damaged'
    return 'intact' if summary is not None else 'damaged'


def has_summary(path: str) -> bool:
    """
    Return whether the MCAP file at ``path`` ends with a readable summary section.

    :raises OSError: when the file cannot be opened or read.
    """
    try:
        return _file_state(path) == 'intact'
    except RecoveryError:
        return False


def _cannot(what: str, name: str, error: OSError) -> RecoveryError:
    return RecoveryError('cannot {} {}: {}; nothing was rewritten'.format(
        what, name, error.strerror or error))


def _salvage(path: str, temporary: str) -> int:
    """
    Write the intact records of a damaged MCAP file to ``temporary``; return messages kept.

    :raises RecoveryError: when ``path`` cannot be read, ``temporary`` written, or ``path``
        holds no MCAP header.
    """
    try:
        source = open(path, 'rb')
    except OSError as error:
        raise _cannot('read', path, error) from error
    with source:
        try:
            target = open(temporary, 'wb')
        except OSError as error:
            raise _cannot('write', temporary, error) from error
        with target:
            kept = _copy_records(path, source, target)
            try:
                target.flush()
                os.fsync(target.fileno())
            except OSError as error:
                raise _cannot('write', temporary, error) from error
    return kept


def _copy_records(path: str, source: BinaryIO, target: BinaryIO) -> int:
    from mcap.records import Channel
    from mcap.records import Chunk
    from mcap.records import Header
    from mcap.records import Message
    from mcap.records import Metadata
    from mcap.records import Schema
    from mcap.stream_reader import breakup_chunk
    from mcap.stream_reader import StreamReader

    corrupt = corrupt_errors()
    kept = 0
    try:
        size = os.fstat(source.fileno()).st_size
        writer: mcap_records.McapWriter | None = None
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        records = StreamReader(source, emit_chunks=True, record_size_limit=max(size, 1)).records
    except OSError as error:
        raise _cannot('read', path, error) from error
    while True:
        try:
            record = next(records)
            inner = breakup_chunk(record, validate_crc=True) if isinstance(
                record, Chunk) else [record]
        except StopIteration:
            break
        except corrupt:  # where the writer was cut off (an OSError is no such thing)
            break
        except OSError as error:
            raise _cannot('read', path, error) from error
        try:
            for item in inner:
                if isinstance(item, Header):
                    writer = mcap_records.McapWriter(target, compression='zstd')
                    writer.start(profile=item.profile or 'ros2', library=item.library)
                elif writer is None:
                    continue
                elif isinstance(item, Schema) and item.id not in schema_ids:
                    schema_ids[item.id] = writer.register_schema(item.name, item.encoding,
                                                                 item.data)
                elif isinstance(item, Channel) and item.id not in channel_ids:
                    channel_ids[item.id] = writer.register_channel(
                        item.topic, item.message_encoding, schema_ids.get(item.schema_id, 0),
                        dict(item.metadata))
                elif isinstance(item, Message) and item.channel_id in channel_ids:
                    writer.add_message(channel_ids[item.channel_id], item.log_time, item.data,
                                       item.publish_time, item.sequence)
                    kept += 1
                elif isinstance(item, Metadata) and item.name != 'rosbag2':
                    writer.add_metadata(item.name, dict(item.metadata))
        except OSError as error:
            raise _cannot('write', target.name, error) from error
    if writer is None:
        raise RecoveryError('{} is not an MCAP file (no readable header); nothing was '
                            'rewritten'.format(path))
    try:
        writer.finish()
    except OSError as error:
        raise _cannot('write', target.name, error) from error
    return kept


def _verify(temporary: str, kept: int) -> None:
    """
    Read a rewrite back completely with mcap's own reader; raise unless it holds ``kept``.

    :raises ValueError: when the file is unreadable or its message count differs.
    """
    with open(temporary, 'rb') as stream:
        size = os.fstat(stream.fileno()).st_size
        reader = seeking_reader(stream, size)
        try:
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise ValueError('no summary section or statistics')
            count = sum(1 for _ in reader.iter_messages())
        except corrupt_errors() as error:
            raise ValueError('mcap cannot read it back: {}'.format(error)) from error
    if not count == summary.statistics.message_count == kept:
        raise ValueError('{} messages read back, {} in its statistics, {} recovered'.format(
            count, summary.statistics.message_count, kept))


def _fsync_directory(path: str) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _file_contents(path: str) -> tuple[dict[str, Any], dict[str, tuple[dict[str, Any], int]]]:
    """
    Return (file info dict, {topic: (topic_metadata, count)}) from an intact MCAP file.

    :raises RecoveryError: when the file has no summary section after all.
    """
    from mcap.reader import make_reader
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:  # it had one when its state was read: changed meanwhile
        raise RecoveryError('{} has no summary section (changed while recovering?); nothing '
                            'was rewritten'.format(path))
    stats = summary.statistics
    topics: dict[str, tuple[dict[str, Any], int]] = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        count = stats.channel_message_counts.get(channel.id, 0) if stats else 0
        topics[channel.topic] = ({
            'name': channel.topic,
            'type': schema.name if schema else '',
            'serialization_format': channel.message_encoding,
            'offered_qos_profiles': bag_metadata.parse_qos(
                channel.metadata.get('offered_qos_profiles', '')),
            'type_description_hash': channel.metadata.get('topic_type_hash', ''),
        }, count)
    count = stats.message_count if stats else 0
    start = stats.message_start_time if stats and count else 0
    info = {
        'path': os.path.basename(path),
        'starting_time': {'nanoseconds_since_epoch': start},
        'duration': {'nanoseconds': (stats.message_end_time - start) if stats and count else 0},
        'message_count': count,
    }
    return info, topics


def file_order(name: str) -> tuple[str, int]:
    stem = name[:-len('.mcap')]
    head, _, tail = stem.rpartition('_')
    return (head, int(tail)) if tail.isdigit() else (stem, -1)


def _listed_files(bag_dir: str) -> tuple[Mapping[str, str], list[str] | None]:
    """Return (custom_data, listed file names) of a bag's metadata.yaml, or ({}, None)."""
    import yaml
    try:
        info = bag_metadata.read_metadata(bag_dir)
    except FileNotFoundError:
        return {}, None
    except (ValueError, KeyError, TypeError, yaml.YAMLError):
        return {}, None  # unparsable metadata: what recover rebuilds
    except OSError as error:
        raise RecoveryError('cannot read {}: {}; nothing was rewritten'.format(
            os.path.join(bag_dir, bag_metadata.METADATA_FILE), error)) from error
    storage = info.get('storage_identifier', '')
    if storage != 'mcap':
        raise RecoveryError('bag {} has storage {!r}, not mcap; nothing was rewritten'.format(
            bag_dir, storage))
    return info.get('custom_data') or {}, list(info.get('relative_file_paths') or [])


def recover(bag_dir: str, custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
    """
    Make a bag directory readable after a hard kill, and (re)write its ``metadata.yaml``.

    Every ``*.mcap`` file without a summary section (the writer was killed) is rewritten from
    its intact chunks with mcap's non-seeking reader; the chunk that was being filled when the
    writer died is lost. A rewrite goes to ``<file>.recovering`` in the same directory, is
    fsynced and read back completely with mcap's seeking reader (CRCs checked, message count
    equal to what was recovered), and only then, once every damaged file has such a rewrite,
    replaces its file (``os.replace``). Then ``metadata.yaml`` is rebuilt from the files'
    summaries (counts, times, topics, QoS and type hashes from the channel metadata).

    The bag is locked meanwhile (:func:`exo_pneumatic.bag.lock.take`): a bag whose lock a live
    recorder holds is refused; a stale lock (the recorder was killed) is taken over and removed
    at the end. Only a truncated or corrupt file is rewritten: a file that cannot be read
    (permission, I/O error), a file listed in ``metadata.yaml`` but missing, or a file that is
    not MCAP stops the recovery with nothing replaced.

    :param bag_dir: the bag directory.
    :param custom_data: ``custom_data`` for the new metadata; kept from an old
        ``metadata.yaml`` when ``None``.
    :returns: dict with ``metadata`` (the new ``rosbag2_bagfile_information``), ``repaired``
        (file names rewritten), ``messages`` (message count per topic) and ``stale_lock``
        (the fields of the dead writer's lock file, or ``None``).
    :raises FileNotFoundError: when ``bag_dir`` is missing or holds no ``.mcap`` file.
    :raises exo_pneumatic.bag.lock.BagLockedError: when a live process is writing the bag.
    :raises RecoveryError: when a file cannot be read, rewritten or verified, or is missing;
        no file was replaced and ``metadata.yaml`` was not rewritten.
    """
    if not os.path.isdir(bag_dir):
        raise FileNotFoundError('bag directory {} does not exist'.format(bag_dir))
    try:
        lock = bag_lock.take(bag_dir)
    except OSError as error:
        raise RecoveryError('cannot lock bag {}: {}; nothing was rewritten'.format(
            bag_dir, error)) from error
    done = False
    try:
        result = _recover_locked(bag_dir, custom_data)
        done = True
    finally:
        # A stale lock stays until the bag is repaired; one we created goes in any case.
        lock.release(remove=done or lock.created)
    result['stale_lock'] = lock.previous or None
    return result


def _recover_locked(bag_dir: str, custom_data: Mapping[str, str] | None) -> dict[str, Any]:
    names = sorted((n for n in os.listdir(bag_dir) if n.endswith('.mcap')), key=file_order)
    if not names:
        raise FileNotFoundError('no .mcap file in {}'.format(bag_dir))
    old_custom_data, listed = _listed_files(bag_dir)
    missing = [name for name in listed or [] if name not in names]
    if missing:
        raise RecoveryError(
            'bag {}: {} listed in metadata.yaml but missing; nothing was rewritten (remove '
            'metadata.yaml to rebuild it from the files present)'.format(
                bag_dir, ', '.join(missing)))
    if custom_data is None:
        custom_data = old_custom_data
    states: dict[str, str] = {}
    for name in names:
        path = os.path.join(bag_dir, name)
        try:
            states[name] = _file_state(path)
        except OSError as error:
            raise _cannot('read', path, error) from error
    rewrites: dict[str, str] = {}
    files: list[dict[str, Any]] = []
    topics: dict[str, tuple[dict[str, Any], int]] = {}
    try:
        for name in names:
            path = os.path.join(bag_dir, name)
            source = path
            if states[name] == 'damaged':
                temporary = path + '.recovering'
                rewrites[name] = temporary
                kept = _salvage(path, temporary)
                try:
                    _verify(temporary, kept)
                except (OSError, ValueError) as error:
                    raise RecoveryError('the rewrite of {} failed its check ({}); nothing was '
                                        'rewritten'.format(path, error)) from error
                source = temporary
            try:
                info, file_topics = _file_contents(source)
            except OSError as error:
                raise _cannot('read', source, error) from error
            info['path'] = name
            files.append(info)
            for topic, (metadata, count) in file_topics.items():
                previous = topics.get(topic)
                topics[topic] = (metadata, count + (previous[1] if previous else 0))
    except BaseException:
        for temporary in rewrites.values():
            try:
                os.unlink(temporary)
            except OSError:
                pass
        raise
    replaced: list[str] = []
    try:
        for name, temporary in rewrites.items():
            os.replace(temporary, os.path.join(bag_dir, name))
            replaced.append(name)
        if rewrites:
            _fsync_directory(bag_dir)
        if not custom_data:
            # after a kill there is no metadata.yaml: the first file's own record has it
            custom_data = session_record(os.path.join(bag_dir, names[0]))
        info = writer.bag_information(files, list(topics.values()), custom_data)
        bag_metadata.write_metadata(bag_dir, info)
    except OSError as error:
        for name, temporary in rewrites.items():
            if name not in replaced:
                try:
                    os.unlink(temporary)
                except OSError:
                    pass
        raise RecoveryError('bag {}: {} (replaced by verified rewrites so far: {}); '
                            'metadata.yaml not rewritten'.format(
                                bag_dir, error, ', '.join(replaced) or 'none')) from error
    return {'metadata': info, 'repaired': list(rewrites),
            'messages': {topic: count for topic, (_, count) in topics.items()}}


# -- deleting a bag ---------------------------------------------------------------------------
class NotABagError(ValueError):
    """The directory is not recognisably a finalised rosbag2 MCAP bag; nothing was deleted."""


def check_bag_dir(bag_dir: str) -> list[str]:
    """
    Check that ``bag_dir`` is a finalised rosbag2 MCAP bag and nothing more.

    It is when it is a real directory (not a symbolic link) whose ``metadata.yaml`` is rosbag2
    metadata with ``storage_identifier: mcap``, and every entry in it is ``metadata.yaml`` or a
    file listed in ``relative_file_paths`` that starts with the MCAP magic.

    :param bag_dir: the directory.
    :returns: the entries of the directory.
    :raises NotABagError: when it is anything else (the message names the path and why).
    :raises exo_pneumatic.bag.lock.BagLockedError: when a live process is writing it.
    """
    import yaml

    def refuse(why: str) -> NotABagError:
        return NotABagError('{} is not a finalised rosbag2 MCAP bag ({}); not deleted'.format(
            bag_dir, why))

    if os.path.islink(bag_dir):
        raise refuse('it is a symbolic link')
    if not os.path.isdir(bag_dir):
        raise refuse('not a directory')
    held = bag_lock.probe(bag_dir)
    if held is not None and held['held']:
        raise bag_lock.BagLockedError(bag_dir, held)
    entries = sorted(os.listdir(bag_dir))
    try:
        info = bag_metadata.read_metadata(bag_dir)
    except FileNotFoundError:
        raise refuse('no metadata.yaml{}'.format(
            '; a killed recording? `bag recover` it, or move it away' if any(
                name.endswith('.mcap') for name in entries) else ''))
    except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as error:
        raise refuse('unreadable metadata.yaml: {}'.format(error))
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise refuse('metadata.yaml names storage {!r}, not mcap'.format(storage))
    listed = {str(name) for name in info.get('relative_file_paths') or []}
    unexpected = [name for name in entries
                  if name != bag_metadata.METADATA_FILE and name not in listed]
    if unexpected:
        raise refuse('it also holds {}'.format(', '.join(unexpected)))
    for name in entries:
        path = os.path.join(bag_dir, name)
        if os.path.islink(path) or not os.path.isfile(path):
            raise refuse('{} is not a regular file'.format(name))
        if name != bag_metadata.METADATA_FILE:
            with open(path, 'rb') as stream:
                if stream.read(len(mcap_records.MAGIC)) != mcap_records.MAGIC:
                    raise refuse('{} is not an MCAP file'.format(name))
    return entries


def remove_bag(bag_dir: str) -> bool:
    """
    Delete the finalised bag ``bag_dir`` (see :func:`check_bag_dir`); an empty one stays.

    :param bag_dir: the directory; nothing happens when it does not exist.
    :returns: whether something was deleted.
    :raises NotABagError: when it is not recognisably a finalised bag (nothing deleted).
    :raises exo_pneumatic.bag.lock.BagLockedError: when a live process is writing it.
    """
    if not os.path.lexists(bag_dir):
        return False
    if os.path.isdir(bag_dir) and not os.path.islink(bag_dir) and not os.listdir(bag_dir):
        return False
    check_bag_dir(bag_dir)
    shutil.rmtree(bag_dir)
    return True
