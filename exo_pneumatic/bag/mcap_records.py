"""
MCAP records packed with precompiled ``struct`` formats, and a chunked MCAP file writer.

:class:`McapWriter` writes what ``mcap.writer.Writer`` (mcap 1.x, default options) writes for
the same calls, byte for byte: header; schema and channel records inside the chunk being
filled; chunks (zstd, lz4 or uncompressed, with the CRC-32 of the uncompressed data) each
followed by one message index record per channel; metadata records outside chunks; then
data end, a summary section (schemas, channels, statistics, chunk indexes, an empty
attachment index group, metadata indexes, summary offsets), the footer (with the summary
CRC) and the closing magic. See https://mcap.dev/spec.

What it does per message is one ``struct`` pack, two appends to a ``bytearray`` (the record
header and the data) and one to a list (the record's offset in the chunk); everything else
happens once per chunk: the message indexes are built with numpy from those offsets (channel
id and log time are read back from the record headers), the chunk is compressed, and the chunk
and its message indexes are handed to the stream at once.
"""

from collections.abc import Callable
from collections.abc import Mapping
from collections.abc import Sequence
import struct
from typing import Any
from typing import Protocol
from typing import TypeAlias
import zlib

import numpy as np
import numpy.typing as npt

BytesLike: TypeAlias = bytes | bytearray | memoryview
"""Record fields and message data: ``bytes``, ``bytearray`` or ``memoryview``."""

ChannelIndex: TypeAlias = tuple[int, npt.NDArray[np.uint64], npt.NDArray[np.uint64]]
"""One channel's message index of a chunk: (channel id, log times, offsets), see
:func:`chunk_message_indexes`."""


class BinaryStream(Protocol):
    """What :class:`McapWriter` writes to: ``write(bytes-like)`` (``flush()`` if it has one)."""

    def write(self, data: BytesLike, /) -> object:
        """Write ``data``."""


MAGIC = b'\x89MCAP0\r\n'
COMPRESSIONS = ('zstd', 'lz4', 'none')
ZSTD_LEVEL = 3  # zstandard.compress()'s default, which mcap.writer uses

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

MESSAGE_HEADER_SIZE = 31  # opcode, length, channel id, sequence, log time, publish time

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_U64_PAIR = struct.Struct('<QQ')
_RECORD = struct.Struct('<BQ')
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_INDEX = struct.Struct('<BQHI')
_CHUNK = struct.Struct('<BQQQQI')
_CHUNK_INDEX = struct.Struct('<QQQQI')
_CHANNEL_OFFSET = struct.Struct('<HQ')
_CHANNEL_IDS = struct.Struct('<HH')
_STATISTICS = struct.Struct('<QHIIIIQQI')
_CHANNEL_COUNT = struct.Struct('<HQ')
_SUMMARY_OFFSET = struct.Struct('<BQBQQ')
_FOOTER_FIELDS = struct.Struct('<BQQQ')
_DATA_END = struct.Struct('<BQI')

_pack_message = _MESSAGE.pack
# Where a Message record's channel id and log time are, from the record's start.
_CHANNEL_ID_AT = 9
_LOG_TIME_BYTES = np.arange(15, 23)


# -- record encoding ----------------------------------------------------------------------------
def string(text: str) -> bytes:
    """
    Return an MCAP string field: uint32 byte length, then the UTF-8 bytes.

    :param text: a ``str``.
    """
    data = text.encode('utf-8')
    return _U32.pack(len(data)) + data


def string_map(mapping: Mapping[str, str]) -> bytes:
    """
    Return an MCAP ``Map<string, string>`` field, in the mapping's iteration order.

    :param mapping: a ``str`` -> ``str`` mapping.
    """
    body = b''.join(string(key) + string(value) for key, value in mapping.items())
    return _U32.pack(len(body)) + body


def record(opcode: int, payload: BytesLike) -> bytes:
    """
    Return a whole record: opcode byte, uint64 payload length, payload.

    :param opcode: the record's opcode, e.g. :data:`OP_SCHEMA`.
    :param payload: the record's fields, encoded (bytes-like).
    """
    return _RECORD.pack(opcode, len(payload)) + payload


def header_record(profile: str, library: str) -> bytes:
    """Return a Header record."""
    return record(OP_HEADER, string(profile) + string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: BytesLike) -> bytes:
    """Return a Schema record (``data``: the schema bytes)."""
    return record(OP_SCHEMA, _U16.pack(schema_id) + string(name) + string(encoding)
                  + _U32.pack(len(data)) + bytes(data))


def channel_record(channel_id: int, schema_id: int, topic: str, message_encoding: str,
                   metadata: Mapping[str, str]) -> bytes:
    """Return a Channel record (``metadata``: a ``str`` -> ``str`` mapping)."""
    return record(OP_CHANNEL, _CHANNEL_IDS.pack(channel_id, schema_id) + string(topic)
                  + string(message_encoding) + string_map(metadata))


def message_record(channel_id: int, sequence: int, log_time: int, publish_time: int,
                   data: BytesLike) -> bytes:
    """Return a Message record (what :meth:`McapWriter.add_message` appends to the chunk)."""
    return _pack_message(OP_MESSAGE, MESSAGE_HEADER_SIZE - 9 + len(data), channel_id, sequence,
                         log_time, publish_time) + bytes(data)


def metadata_record(name: str, metadata: Mapping[str, str]) -> bytes:
    """Return a Metadata record (``metadata``: a ``str`` -> ``str`` mapping)."""
    return record(OP_METADATA, string(name) + string_map(metadata))


def metadata_index_record(offset: int, length: int, name: str) -> bytes:
    """Return a Metadata Index record."""
    return record(OP_METADATA_INDEX, _U64_PAIR.pack(offset, length) + string(name))


def summary_offset_record(group_opcode: int, group_start: int, group_length: int) -> bytes:
    """Return a Summary Offset record."""
    return _SUMMARY_OFFSET.pack(OP_SUMMARY_OFFSET, 17, group_opcode, group_start, group_length)


def compressor(compression: str) -> tuple[str, Callable[[BytesLike], bytes] | None]:
    """
    Return (chunk ``compression`` field, function bytes-like -> bytes, or None for none).

    :param compression: ``'zstd'``, ``'lz4'`` or ``'none'``.
    :raises ValueError: for another name, or ``'lz4'`` without the lz4 package.
    """
    if compression not in COMPRESSIONS:
        raise ValueError('compression must be one of {}, got {!r}'.format(
            ', '.join(COMPRESSIONS), compression))
    if compression == 'zstd':
        import zstandard
        return 'zstd', zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
    if compression == 'lz4':
        # lz4 is optional: mcap imports it when it is installed (and reads lz4 chunks with it).
        from mcap import writer as mcap_writer
        lz4 = getattr(mcap_writer, 'lz4', None)
        if lz4 is None:
            raise ValueError("compression 'lz4' needs the Python package lz4 (pip install lz4)")
        return 'lz4', lz4.frame.compress
    return '', None


def chunk_message_indexes(chunk: BytesLike, offsets: Sequence[int]) -> list[ChannelIndex]:
    """
    Return a chunk's message index entries, read back from its Message records.

    :param chunk: the uncompressed chunk records (bytes-like).
    :param offsets: the start of each Message record in ``chunk``, in chunk order.
    :returns: list of (channel id, log times, offsets) per channel, in the order of each
        channel's first message; log times and offsets are uint64 numpy arrays in chunk order.
    """
    if not len(offsets):
        return []
    starts: npt.NDArray[Any] = np.asarray(offsets, dtype=np.int64)  # uint64 once read
    raw = np.frombuffer(chunk, dtype=np.uint8)
    # Fancy indexing copies: nothing below keeps a view of ``chunk`` (which may grow later).
    channels = raw[starts + _CHANNEL_ID_AT].astype(np.uint16)
    channels |= raw[starts + (_CHANNEL_ID_AT + 1)].astype(np.uint16) << np.uint16(8)
    times = raw[starts[:, None] + _LOG_TIME_BYTES].view('<u8').reshape(-1)
    del raw
    starts = starts.astype(np.uint64)
    first = int(channels[0])
    if (channels == first).all():
        return [(first, times, starts)]
    order = np.argsort(channels, kind='stable')
    ordered = channels[order]
    bounds = np.flatnonzero(ordered[1:] != ordered[:-1]) + 1
    group_starts = np.concatenate(([0], bounds))
    group_ends = np.concatenate((bounds, [len(order)]))
    groups = []
    # Stable sort: order[group start] is the channel's first message in the chunk.
    for group in np.argsort(order[group_starts], kind='stable'):
        selected = order[group_starts[group]:group_ends[group]]
        groups.append((int(ordered[group_starts[group]]), times[selected], starts[selected]))
    return groups


def message_index_payload(times: npt.NDArray[np.uint64],
                          offsets: npt.NDArray[np.uint64]) -> bytes:
    """Return the (log time, offset) uint64 pairs of a Message Index record, encoded."""
    entries = np.empty((len(times), 2), dtype='<u8')
    entries[:, 0] = times
    entries[:, 1] = offsets
    return entries.tobytes()


# -- the writer ---------------------------------------------------------------------------------
class McapWriter:
    """
    Write one chunked MCAP file to a stream, as ``mcap.writer.Writer`` does.

    The methods have ``mcap.writer.Writer``'s names and arguments. The stream only needs
    ``write``; :attr:`position` counts the bytes given to it. Not thread-safe.

    :param stream: a binary stream (``write(bytes-like)``; ``flush()`` is called if present).
    :param chunk_size: a chunk is closed once its uncompressed size exceeds this many bytes.
    :param compression: ``'zstd'``, ``'lz4'`` or ``'none'``.
    :raises ValueError: for an unknown or unavailable compression.
    """

    def __init__(self, stream: BinaryStream, chunk_size: int = 1024 * 1024,
                 compression: str = 'zstd') -> None:
        self._stream = stream
        self._write = stream.write
        self._compression, self._compress = compressor(compression)
        self._compression_field = string(self._compression)
        self.chunk_size = int(chunk_size)
        self.position = 0
        self._chunk = bytearray()
        self._offsets: list[int] = []  # where each Message record of the chunk starts
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}  # channel id -> messages in finished chunks
        self._message_count = 0
        self._start = 0
        self._end = 0
        self.chunk_count = 0
        self.metadata_count = 0
        self.finished = False

    # -- statistics (the chunk being filled included) ---------------------------------------
    @property
    def message_count(self) -> int:
        """Return the number of messages added."""
        return self._message_count + len(self._offsets)

    @property
    def message_start_time(self) -> int:
        """Return the earliest log time added, 0 when none."""
        start, _ = self._times()
        return start

    @property
    def message_end_time(self) -> int:
        """Return the latest log time added, 0 when none."""
        _, end = self._times()
        return end

    @property
    def channel_message_counts(self) -> dict[int, int]:
        """Return {channel id: messages added}, in order of each channel's first message."""
        counts = dict(self._counts)
        for channel_id, times, _ in self._pending():
            counts[channel_id] = counts.get(channel_id, 0) + len(times)
        return counts

    def _pending(self) -> list[ChannelIndex]:
        return chunk_message_indexes(bytes(self._chunk), self._offsets)

    def _times(self) -> tuple[int, int]:
        if not self._offsets:
            return self._start, self._end
        start, end = _chunk_times(self._pending())
        if self._message_count:
            return min(start, self._start), max(end, self._end)
        return start, end

    # -- records ----------------------------------------------------------------------------
    def _emit(self, data: BytesLike) -> None:
        self._write(data)
        self.position += len(data)

    def start(self, profile: str = '', library: str = 'exo_pneumatic') -> None:
        """
        Write the magic and the Header record.

        :param profile: the header's profile, e.g. ``'ros2'``.
        :param library: the header's library string.
        """
        self._emit(MAGIC)
        self._emit(header_record(profile, library))

    def register_schema(self, name: str, encoding: str, data: BytesLike) -> int:
        """
        Add a Schema record (to the chunk being filled); return its id (1, 2, ...).

        :param name: e.g. ``sensor_msgs/msg/JointState``.
        :param encoding: e.g. ``ros2msg``.
        :param data: the schema text, bytes.
        """
        schema_id = len(self._schemas) + 1
        encoded = schema_record(schema_id, name, encoding, data)
        self._schemas.append(encoded)
        self._add_to_chunk(encoded)
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        """
        Add a Channel record (to the chunk being filled); return its id (1, 2, ...).

        :param topic: the topic name.
        :param message_encoding: e.g. ``cdr``.
        :param schema_id: an id from :meth:`register_schema`, or 0.
        :param metadata: ``str`` -> ``str`` mapping, or None.
        """
        channel_id = len(self._channels) + 1
        encoded = channel_record(channel_id, schema_id, topic, message_encoding, metadata or {})
        self._channels.append(encoded)
        self._add_to_chunk(encoded)
        return channel_id

    def _add_to_chunk(self, encoded: bytes) -> None:
        self._chunk += encoded
        if len(self._chunk) > self.chunk_size:
            self._finish_chunk()

    def add_message(self, channel_id: int, log_time: int, data: BytesLike, publish_time: int,
                    sequence: int = 0) -> bool:
        """
        Append a Message record to the chunk being filled; close the chunk when it is full.

        :param channel_id: an id from :meth:`register_channel`.
        :param log_time: uint64, ns.
        :param data: the message bytes (``bytes`` or ``bytearray``).
        :param publish_time: uint64, ns.
        :param sequence: uint32.
        :returns: True when this call wrote a chunk to the stream.
        :raises struct.error: for a field out of its range (nothing is added then).
        """
        chunk = self._chunk
        offset = len(chunk)
        chunk += _pack_message(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                               publish_time)
        try:
            chunk += data
        except TypeError:
            del chunk[offset:]
            raise
        self._offsets.append(offset)
        if len(chunk) > self.chunk_size:
            return self._finish_chunk()
        return False

    def _finish_chunk(self) -> bool:
        """Write the chunk being filled and its message indexes; return whether it held any."""
        if not self._offsets:
            return False
        data = self._chunk
        index = chunk_message_indexes(data, self._offsets)
        start, end = _chunk_times(index)
        compressed = data if self._compress is None else self._compress(data)
        field = self._compression_field
        chunk_offset = self.position
        head = _CHUNK.pack(OP_CHUNK, 36 + len(field) + len(compressed), start, end, len(data),
                           zlib.crc32(data)) + field + _U64.pack(len(compressed))
        chunk_length = len(head) + len(compressed)
        index_offset = chunk_offset + chunk_length
        records = []
        offsets = []
        counts = self._counts
        added = 0
        for channel_id, times, starts in index:
            payload = message_index_payload(times, starts)
            offsets.append(_CHANNEL_OFFSET.pack(channel_id, index_offset))
            encoded = _MESSAGE_INDEX.pack(OP_MESSAGE_INDEX, 6 + len(payload), channel_id,
                                          len(payload)) + payload
            records.append(encoded)
            index_offset += len(encoded)
            count = len(times)
            counts[channel_id] = counts.get(channel_id, 0) + count
            added += count
        indexes = b''.join(records)
        self._emit(head)
        self._emit(compressed)
        self._emit(indexes)
        self._chunk_indexes.append(record(OP_CHUNK_INDEX, b''.join([
            _CHUNK_INDEX.pack(start, end, chunk_offset, chunk_length, 10 * len(offsets)),
            *offsets, _U64.pack(len(indexes)), field,
            _U64_PAIR.pack(len(compressed), len(data))])))
        if self._message_count:
            self._start = min(self._start, start)
            self._end = max(self._end, end)
        else:
            self._start, self._end = start, end
        self._message_count += added
        self.chunk_count += 1
        self._chunk = bytearray()
        self._offsets = []
        return True

    def flush(self) -> None:
        """Write the chunk being filled if it holds a message, and flush the stream."""
        self._finish_chunk()
        flush = getattr(self._stream, 'flush', None)
        if flush is not None:
            flush()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """
        Write a Metadata record now (outside chunks; the chunk being filled stays open).

        :param name: the metadata name, e.g. ``rosbag2``.
        :param data: ``str`` -> ``str`` mapping.
        """
        encoded = metadata_record(name, data)
        self._metadata_indexes.append(metadata_index_record(self.position, len(encoded), name))
        self.metadata_count += 1
        self._emit(encoded)

    def finish(self) -> None:
        """Write the last chunk, data end, the summary section, footer and magic."""
        self._finish_chunk()
        self._emit(_DATA_END.pack(OP_DATA_END, 4, 0))
        summary_start = self.position
        parts = []
        offsets = []
        length = 0
        statistics = record(OP_STATISTICS, _STATISTICS.pack(
            self._message_count, len(self._schemas), len(self._channels), 0,
            self.metadata_count, self.chunk_count, self._start, self._end,
            10 * len(self._counts)) + b''.join(
                _CHANNEL_COUNT.pack(channel_id, count)
                for channel_id, count in self._counts.items()))
        for opcode, group in ((OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels),
                              (OP_STATISTICS, [statistics]),
                              (OP_CHUNK_INDEX, self._chunk_indexes),
                              (OP_ATTACHMENT_INDEX, []),
                              (OP_METADATA_INDEX, self._metadata_indexes)):
            group_length = sum(len(r) for r in group)
            parts.extend(group)
            offsets.append(summary_offset_record(opcode, summary_start + length, group_length))
            length += group_length
        summary_offset_start = summary_start + length
        parts.extend(offsets)
        summary = b''.join(parts)
        footer = _FOOTER_FIELDS.pack(OP_FOOTER, 20, summary_start if summary else 0,
                                     summary_offset_start)
        crc = zlib.crc32(footer, zlib.crc32(summary))
        self._emit(summary)
        self._emit(footer + _U32.pack(crc) + MAGIC)
        self.finished = True


def _chunk_times(index: Sequence[ChannelIndex]) -> tuple[int, int]:
    """Return (min, max) log time of :func:`chunk_message_indexes` entries, as ints."""
    return (min(int(times.min()) for _, times, _ in index),
            max(int(times.max()) for _, times, _ in index))
