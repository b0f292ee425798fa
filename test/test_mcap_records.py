"""
McapWriter checked against mcap's own writer (byte for byte) and read back with mcap's readers.

Every index the file claims (chunk indexes, message indexes, statistics, summary offsets) is
followed to the records it points at by :func:`check_file_indexes`, which test_bag_writer uses
too.
"""

import io
import random
import struct
import zlib

from exo_pneumatic.bag import mcap_records
from exo_pneumatic.bag.mcap_records import McapWriter
import pytest

mcap_writer = pytest.importorskip('mcap.writer')
mcap_reader = pytest.importorskip('mcap.reader')
mcap_lib_records = pytest.importorskip('mcap.records')
mcap_stream_reader = pytest.importorskip('mcap.stream_reader')
mcap_data_stream = pytest.importorskip('mcap.data_stream')

T0_NS = 1_700_000_000_000_000_000
LZ4 = pytest.param('lz4', marks=pytest.mark.skipif(
    getattr(mcap_writer, 'lz4', None) is None, reason='the lz4 package is not installed'))
COMPRESSIONS = ['zstd', 'none', LZ4]


def library_writer(stream, chunk_size, compression):
    """Return mcap's own Writer with the given options (the reference)."""
    kind = {'zstd': mcap_writer.CompressionType.ZSTD, 'lz4': mcap_writer.CompressionType.LZ4,
            'none': mcap_writer.CompressionType.NONE}[compression]
    return mcap_writer.Writer(stream, chunk_size=chunk_size, compression=kind)


def script(seed, n=2000):
    """
    Return (calls, messages): writer calls as (method, args), and the messages they add.

    Three channels (one registered late, two sharing a schema), payloads of 0..600 bytes, log
    times out of order, publish times and sequence numbers of their own, flushes (one right
    after another) and metadata records between the messages.
    """
    rng = random.Random(seed)
    metadata = {'offered_qos_profiles': '- depth: 1', 'topic_type_hash': 'RIHS01_\u00e9'}
    calls = [('start', ('ros2', 'test library')),
             ('register_schema', ('pkg_a/msg/A', 'ros2msg', b'float64 x\n')),
             ('register_channel', ('/a', 'cdr', 1, metadata))]
    channels = [1]
    messages = []
    for i in range(n):
        if i == n // 3:
            calls.append(('register_schema', ('pkg_b/msg/B', 'ros2msg', b'string s\n')))
            calls.append(('register_channel', ('/b', 'cdr', 2, {})))
            calls.append(('register_channel', ('/c', 'cdr', 1, {'k': 'v'})))
            channels = [1, 2, 3]
        if i == n // 2:
            calls.append(('flush', ()))
            calls.append(('flush', ()))
            calls.append(('add_metadata', ('extra', {'key': 'value'})))
        channel_id = rng.choice(channels)
        log_time = T0_NS + i * 1_000_000 + rng.randint(-5_000_000, 5_000_000)
        publish_time = log_time - rng.randint(0, 10 ** 6)
        sequence = rng.randint(0, 2 ** 32 - 1)
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 600)))
        calls.append(('add_message', (channel_id, log_time, data, publish_time, sequence)))
        messages.append((channel_id, sequence, log_time, publish_time, data))
    calls.append(('add_metadata', ('rosbag2', {'serialized_metadata': 'a: 1\n',
                                               'ROS_DISTRO': 'jazzy'})))
    calls.append(('finish', ()))
    return calls, messages


def run(writer, calls):
    for method, args in calls:
        getattr(writer, method)(*args)


def written(factory, calls, chunk_size, compression):
    stream = io.BytesIO()
    run(factory(stream, chunk_size, compression), calls)
    return stream.getvalue()


def ours(stream, chunk_size, compression):
    return McapWriter(stream, chunk_size=chunk_size, compression=compression)


def read_messages(data):
    """Return [(channel id, sequence, log time, publish time, data)] in file order."""
    reader = mcap_reader.make_reader(io.BytesIO(data), validate_crcs=True)
    return [(m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
            for _, _, m in reader.iter_messages(log_time_order=False)]


def _record_at(data, offset, record_type):
    """Parse the record of ``record_type`` at ``offset`` of ``data``; return it and its size."""
    opcode, length = struct.unpack_from('<BQ', data, offset)
    names = {mcap_lib_records.Chunk: 0x06, mcap_lib_records.MessageIndex: 0x07,
             mcap_lib_records.Message: 0x05}
    assert opcode == names[record_type]
    stream = mcap_data_stream.ReadDataStream(io.BytesIO(data[offset + 9:offset + 9 + length]))
    if record_type is mcap_lib_records.Message:
        return record_type.read(stream, length), 9 + length
    return record_type.read(stream), 9 + length


def check_file_indexes(data):
    """
    Follow every index of an MCAP file to its records; return the summary.

    Checks: each chunk index points at its chunk (times, sizes, compression, CRC of the
    uncompressed records); each message index offset points at that channel's message index
    record, whose entries point at exactly the chunk's Message records of that channel (log
    times included, in chunk order); the statistics count those messages; the summary offsets
    cover the summary groups.

    :param data: the whole file, bytes.
    """
    assert data[:8] == mcap_records.MAGIC and data[-8:] == mcap_records.MAGIC
    reader = mcap_reader.make_reader(io.BytesIO(data), validate_crcs=True)
    summary = reader.get_summary()
    counts = {}
    times = []
    for index in summary.chunk_indexes:
        chunk, size = _record_at(data, index.chunk_start_offset, mcap_lib_records.Chunk)
        assert size == index.chunk_length
        assert chunk.compression == index.compression
        assert len(chunk.data) == index.compressed_size
        records, length = mcap_stream_reader.get_chunk_data_stream(chunk)
        inner = records.read(length)
        assert length == chunk.uncompressed_size == index.uncompressed_size
        assert chunk.uncompressed_crc == zlib.crc32(inner)
        # The chunk's own Message records, by walking it.
        expected = {}
        offset = 0
        while offset < len(inner):
            opcode, record_length = struct.unpack_from('<BQ', inner, offset)
            if opcode == 0x05:
                channel_id, _, log_time = struct.unpack_from('<HIQ', inner, offset + 9)
                expected.setdefault(channel_id, []).append((log_time, offset))
            offset += 9 + record_length
        assert offset == len(inner)
        assert list(index.message_index_offsets) == list(expected)
        position = index.chunk_start_offset + index.chunk_length
        for channel_id, offset in index.message_index_offsets.items():
            assert offset == position
            message_index, size = _record_at(data, offset, mcap_lib_records.MessageIndex)
            position += size
            assert message_index.channel_id == channel_id
            assert message_index.records == expected[channel_id]
            for log_time, at in message_index.records:
                message, _ = _record_at(inner, at, mcap_lib_records.Message)
                assert (message.channel_id, message.log_time) == (channel_id, log_time)
            counts[channel_id] = counts.get(channel_id, 0) + len(message_index.records)
            times.extend(t for t, _ in message_index.records)
        assert position - index.chunk_start_offset - index.chunk_length == \
            index.message_index_length
        chunk_times = [t for entries in expected.values() for t, _ in entries]
        assert (index.message_start_time, index.message_end_time) == (
            min(chunk_times), max(chunk_times))
    stats = summary.statistics
    assert stats.chunk_count == len(summary.chunk_indexes)
    assert dict(stats.channel_message_counts) == counts
    assert stats.message_count == sum(counts.values()) == len(times)
    assert (stats.message_start_time, stats.message_end_time) == (
        (min(times), max(times)) if times else (0, 0))
    assert stats.channel_count == len(summary.channels)
    assert stats.schema_count == len(summary.schemas)
    assert stats.metadata_count == len(summary.metadata_indexes)
    for metadata_index in summary.metadata_indexes:
        assert data[metadata_index.offset] == 0x0C
        assert struct.unpack_from('<Q', data, metadata_index.offset + 1)[0] + 9 == \
            metadata_index.length
    return summary


# -- byte for byte what mcap's writer writes ----------------------------------------------------
@pytest.mark.parametrize('compression', COMPRESSIONS)
@pytest.mark.parametrize('chunk_size', [1, 4096, 1024 * 1024])
def test_same_bytes_as_mcap_writer(compression, chunk_size):
    calls, messages = script(seed=chunk_size)
    expected = written(library_writer, calls, chunk_size, compression)
    got = written(ours, calls, chunk_size, compression)
    assert got == expected
    summary = check_file_indexes(got)
    if chunk_size == 1:
        assert len(summary.chunk_indexes) == len(messages)  # one chunk per message
    elif chunk_size == 4096:
        assert len(summary.chunk_indexes) > 100
    assert read_messages(got) == messages


@pytest.mark.parametrize('compression', COMPRESSIONS)
@pytest.mark.parametrize('calls', [
    [('start', ('ros2', 'x')), ('finish', ())],
    [('start', ('', '')), ('flush', ()), ('add_metadata', ('m', {})), ('finish', ())],
    [('start', ('ros2', 'x')), ('register_schema', ('a/msg/B', 'ros2msg', b'int8 x')),
     ('register_channel', ('/t', 'cdr', 1, {'a': 'b'})), ('flush', ()), ('finish', ())],
], ids=['nothing', 'metadata only', 'channel without messages'])
def test_files_without_messages_are_mcap_writers_bytes(compression, calls):
    got = written(ours, calls, 4096, compression)
    assert got == written(library_writer, calls, 4096, compression)
    summary = check_file_indexes(got)
    assert summary.chunk_indexes == []
    assert read_messages(got) == []


def test_schema_records_can_close_a_full_chunk():
    calls = [('start', ('ros2', 'x')), ('register_schema', ('a/msg/A', 'ros2msg', b'')),
             ('register_channel', ('/a', 'cdr', 1, {})),
             ('add_message', (1, T0_NS, b'x' * 90, T0_NS, 0)),
             ('register_schema', ('b/msg/B', 'ros2msg', b'y' * 200)),  # chunk over 100 bytes
             ('register_channel', ('/b', 'cdr', 2, {})),
             ('add_message', (2, T0_NS + 1, b'z', T0_NS + 1, 0)), ('finish', ())]
    got = written(ours, calls, 100, 'none')
    assert got == written(library_writer, calls, 100, 'none')
    assert len(check_file_indexes(got).chunk_indexes) == 2


# -- read back ------------------------------------------------------------------------------------
@pytest.mark.parametrize('compression', COMPRESSIONS)
def test_stream_reader_reads_every_record_back(compression):
    calls, messages = script(seed=7, n=600)
    data = written(ours, calls, 2048, compression)
    records = list(mcap_stream_reader.StreamReader(io.BytesIO(data), validate_crcs=True).records)
    found = [(r.channel_id, r.sequence, r.log_time, r.publish_time, r.data)
             for r in records if isinstance(r, mcap_lib_records.Message)]
    assert found == messages
    channels = {r.id: r for r in records if isinstance(r, mcap_lib_records.Channel)}
    assert {c.topic for c in channels.values()} == {'/a', '/b', '/c'}
    assert channels[1].metadata == {'offered_qos_profiles': '- depth: 1',
                                    'topic_type_hash': 'RIHS01_\u00e9'}
    metadata = [r for r in records if isinstance(r, mcap_lib_records.Metadata)]
    assert [(m.name, m.metadata) for m in metadata] == [
        ('extra', {'key': 'value'}),
        ('rosbag2', {'serialized_metadata': 'a: 1\n', 'ROS_DISTRO': 'jazzy'})]
    footer = records[-1]
    assert isinstance(footer, mcap_lib_records.Footer)
    summary = data[footer.summary_start:len(data) - 8 - 4]  # up to the footer's CRC
    assert footer.summary_crc == zlib.crc32(summary)


def test_statistics_include_the_chunk_being_filled():
    writer = McapWriter(io.BytesIO(), chunk_size=400, compression='none')
    writer.start('ros2', 'x')
    writer.register_schema('a/msg/A', 'ros2msg', b'')
    assert writer.register_channel('/a', 'cdr', 1) == 1
    assert writer.register_channel('/b', 'cdr', 1) == 2
    assert (writer.message_count, writer.message_start_time, writer.message_end_time) == (0, 0, 0)
    assert writer.channel_message_counts == {}
    written_chunks = [writer.add_message(channel_id, T0_NS + t, b'p' * 100, T0_NS)
                      for channel_id, t in [(2, 50), (1, 10), (2, 70), (2, 5), (1, 60)]]
    assert written_chunks == [False, False, True, False, False]
    assert writer.chunk_count == 1
    assert writer.message_count == 5
    assert (writer.message_start_time, writer.message_end_time) == (T0_NS + 5, T0_NS + 70)
    assert writer.channel_message_counts == {2: 3, 1: 2}
    position = writer.position
    writer.flush()
    assert writer.position > position and writer.chunk_count == 2
    writer.flush()  # nothing to write
    assert writer.chunk_count == 2
    assert writer.channel_message_counts == {2: 3, 1: 2}
    assert (writer.message_start_time, writer.message_end_time) == (T0_NS + 5, T0_NS + 70)


def test_chunk_message_indexes_group_by_channel_in_first_message_order():
    chunk = bytearray(mcap_records.schema_record(1, 'a/msg/A', 'ros2msg', b'int8 x'))
    offsets = []
    for channel_id, log_time in [(3, 30), (1, 10), (3, 5), (2, 20), (1, 2 ** 64 - 1)]:
        offsets.append(len(chunk))
        chunk += mcap_records.message_record(channel_id, 0, log_time, 0, b'abc')
    groups = mcap_records.chunk_message_indexes(chunk, offsets)
    assert [(c, list(t), list(o)) for c, t, o in groups] == [
        (3, [30, 5], [offsets[0], offsets[2]]),
        (1, [10, 2 ** 64 - 1], [offsets[1], offsets[4]]),
        (2, [20], [offsets[3]])]
    payload = mcap_records.message_index_payload(groups[0][1], groups[0][2])
    assert payload == struct.pack('<QQQQ', 30, offsets[0], 5, offsets[2])
    chunk += b'more'  # no view of the chunk is left behind: it can still grow
    assert mcap_records.chunk_message_indexes(chunk, []) == []


def test_bad_message_adds_nothing():
    calls, _ = script(seed=3, n=50)
    stream = io.BytesIO()
    writer = ours(stream, 1024, 'zstd')
    for method, args in calls[:-1]:
        getattr(writer, method)(*args)
    with pytest.raises(struct.error):
        writer.add_message(1, -1, b'abc', T0_NS)
    with pytest.raises(struct.error):
        writer.add_message(1, T0_NS, b'abc', T0_NS, 2 ** 32)
    with pytest.raises(struct.error):
        writer.add_message(70000, T0_NS, b'abc', T0_NS)
    with pytest.raises(TypeError):
        writer.add_message(1, T0_NS, 'not bytes', T0_NS)
    writer.finish()
    assert stream.getvalue() == written(library_writer, calls, 1024, 'zstd')


def test_unknown_compression_is_rejected():
    with pytest.raises(ValueError, match='compression'):
        McapWriter(io.BytesIO(), compression='gzip')
    with pytest.raises(ValueError, match='compression'):
        mcap_records.compressor('')
