"""
BagWriter, msgdefs, metadata and recover(), checked through independent readers.

Messages are serialized with rosbags' CDR serializer (not ours), read back with rosbags'
``AnyReader`` (Jazzy typestore) and with ``mcap`` + ``mcap_ros2``; schemas are compared with the
installed ``.msg`` files and type hashes with rosbags' own REP-2011 implementation.
"""

import io
import os
import random
import shutil

from exo_pneumatic.bag import lock as bag_lock
from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.recovery import has_summary
from exo_pneumatic.bag.recovery import recover
from exo_pneumatic.bag.writer import BagWriter
from exo_pneumatic.bag.writer import LIBRARY
from exo_pneumatic.wire import msgdefs
import numpy as np
import pytest
from test_mcap_records import check_file_indexes
import yaml

rosbags_typesys = pytest.importorskip('rosbags.typesys')
rosbags_highlevel = pytest.importorskip('rosbags.highlevel')
mcap_reader = pytest.importorskip('mcap.reader')
mcap_ros2_decoder = pytest.importorskip('mcap_ros2.decoder')
mcap_writer = pytest.importorskip('mcap.writer')
mcap_stream_reader = pytest.importorskip('mcap.stream_reader')
mcap_records = pytest.importorskip('mcap.records')
mcap_exceptions = pytest.importorskip('mcap.exceptions')

TYPESTORE = rosbags_typesys.get_typestore(rosbags_typesys.Stores.ROS2_JAZZY)
T0_NS = 1_700_000_000_000_000_000
SEPARATOR = '=' * 80

QOS_RELIABLE = [{
    'history': 3, 'depth': 0, 'reliability': 1, 'durability': 2,
    'deadline': 2 ** 63 - 1, 'lifespan': 2 ** 63 - 1, 'liveliness': 1,
    'liveliness_lease_duration': 2 ** 63 - 1, 'avoid_ros_namespace_conventions': False}]
QOS_LATCHED = [dict(QOS_RELIABLE[0], durability=1)]


def _ts(type_name, **fields):
    return TYPESTORE.types[type_name](**fields)


def _header(i):
    stamp = _ts('builtin_interfaces/msg/Time', sec=i, nanosec=7 * i)
    return _ts('std_msgs/msg/Header', stamp=stamp, frame_id='base')


def sample(type_name, i):
    """Return (rosbags message, dict of expected field values) number ``i`` of a type."""
    if type_name == 'sensor_msgs/msg/JointState':
        position = np.array([0.1 * i, -0.2 * i])
        msg = _ts(type_name, header=_header(i), name=['left_j5', 'right_j5'],
                  position=position, velocity=np.array([1.0, 2.0]),
                  effort=np.array([0.5 * i, 0.25]))
        return msg, {'name': ['left_j5', 'right_j5'], 'position': list(position),
                     'effort': [0.5 * i, 0.25], 'stamp_sec': i}
    if type_name == 'sensor_msgs/msg/FluidPressure':
        msg = _ts(type_name, header=_header(i), fluid_pressure=100e3 + i, variance=0.0)
        return msg, {'fluid_pressure': 100e3 + i}
    if type_name == 'std_msgs/msg/Float64':
        return _ts(type_name, data=i / 3.0), {'data': i / 3.0}
    if type_name == 'std_msgs/msg/String':
        return _ts(type_name, data='mode-{}'.format(i)), {'data': 'mode-{}'.format(i)}
    if type_name == 'std_msgs/msg/UInt8MultiArray':
        layout = _ts('std_msgs/msg/MultiArrayLayout', dim=[], data_offset=0)
        data = np.array([i % 4, (i + 1) % 4], dtype=np.uint8)
        return _ts(type_name, layout=layout, data=data), {'data': [i % 4, (i + 1) % 4]}
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        value = _ts('diagnostic_msgs/msg/KeyValue', key='p_a', value=str(i))
        status = _ts('diagnostic_msgs/msg/DiagnosticStatus', level=b'\x01'[0], name='left_j5',
                     message='ok {}'.format(i), hardware_id='valve', values=[value])
        return _ts(type_name, header=_header(i), status=[status]), {
            'status_name': 'left_j5', 'status_message': 'ok {}'.format(i), 'value': str(i)}
    raise AssertionError(type_name)


def observed(type_name, msg):
    """Return the dict of ``sample`` fields from a decoded message (rosbags or mcap_ros2)."""
    if type_name == 'sensor_msgs/msg/JointState':
        return {'name': list(msg.name), 'position': list(msg.position),
                'effort': list(msg.effort), 'stamp_sec': msg.header.stamp.sec}
    if type_name == 'sensor_msgs/msg/FluidPressure':
        return {'fluid_pressure': msg.fluid_pressure}
    if type_name == 'std_msgs/msg/UInt8MultiArray':
        return {'data': [int(v) for v in msg.data]}
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        status = msg.status[0]
        return {'status_name': status.name, 'status_message': status.message,
                'value': status.values[0].value}
    return {'data': msg.data}


TOPICS = [
    ('/joint_states', 'sensor_msgs/msg/JointState', QOS_RELIABLE),
    ('/exo/left_j5/pressure_a', 'sensor_msgs/msg/FluidPressure', QOS_RELIABLE),
    ('/exo/left_j5/effort', 'std_msgs/msg/Float64', QOS_RELIABLE),
    ('/exo/mode', 'std_msgs/msg/String', QOS_LATCHED),
    ('/exo/left_j5/valves', 'std_msgs/msg/UInt8MultiArray', QOS_RELIABLE),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', QOS_RELIABLE),
]


def write_bag(bag_dir, n=50, **options):
    """Write ``n`` messages per topic of TOPICS; return {topic: [expected dicts]}."""
    expected = {topic: [] for topic, _, _ in TOPICS}
    with BagWriter(str(bag_dir), **options) as writer:
        for topic, type_name, qos in TOPICS:
            writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
        for i in range(n):
            for k, (topic, type_name, _) in enumerate(TOPICS):
                msg, values = sample(type_name, i)
                writer.write(topic, TYPESTORE.serialize_cdr(msg, type_name),
                             T0_NS + i * 10_000_000 + k)
                expected[topic].append(values)
    return expected


def read_rosbags(bag_dir):
    """Decode every message with rosbags; return {topic: [observed dicts]}, connections."""
    from pathlib import Path
    found = {}
    with rosbags_highlevel.AnyReader([Path(bag_dir)], default_typestore=TYPESTORE) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            found.setdefault(connection.topic, []).append(observed(connection.msgtype, msg))
        connections = {c.topic: c for c in reader.connections}
    return found, connections


def mcap_files(bag_dir):
    return sorted(os.path.join(bag_dir, n) for n in os.listdir(bag_dir) if n.endswith('.mcap'))


def read_mcap_ros2(bag_dir):
    """Decode every message with mcap + mcap_ros2; return {topic: [observed dicts]}."""
    found = {}
    for path in mcap_files(bag_dir):
        with open(path, 'rb') as stream:
            reader = mcap_reader.make_reader(
                stream, decoder_factories=[mcap_ros2_decoder.DecoderFactory()])
            for schema, channel, _, msg in reader.iter_decoded_messages(log_time_order=True):
                found.setdefault(channel.topic, []).append(observed(schema.name, msg))
    return found


# -- message definitions and hashes -----------------------------------------------------------
@pytest.mark.parametrize('type_name, nested', [
    ('std_msgs/msg/Float64', []),
    ('sensor_msgs/msg/JointState', ['std_msgs/Header', 'builtin_interfaces/Time']),
    ('sensor_msgs/msg/FluidPressure', ['std_msgs/Header', 'builtin_interfaces/Time']),
    ('std_msgs/msg/UInt8MultiArray', ['std_msgs/MultiArrayLayout',
                                      'std_msgs/MultiArrayDimension']),
    ('diagnostic_msgs/msg/DiagnosticArray', ['diagnostic_msgs/DiagnosticStatus',
                                             'diagnostic_msgs/KeyValue', 'std_msgs/Header',
                                             'builtin_interfaces/Time']),
])
def test_full_definition_is_installed_msg_files_depth_first(type_name, nested):
    from ament_index_python.packages import get_package_share_directory

    def installed(name):
        package, _, base = name.replace('/msg/', '/').partition('/')
        path = os.path.join(get_package_share_directory(package), 'msg', base + '.msg')
        with open(path, encoding='utf-8') as stream:
            return stream.read()

    expected = installed(type_name) + ''.join(
        '\n{}\nMSG: {}\n{}'.format(SEPARATOR, name, installed(name)) for name in nested)
    text = msgdefs.full_definition(type_name)
    assert text == expected
    # rosbags parses the concatenated text into every type it names.
    types = rosbags_typesys.get_types_from_msg(text, type_name)
    assert type_name in types
    assert len(types) == 1 + len(nested)


@pytest.mark.parametrize('type_name', [t for _, t, _ in TOPICS])
def test_type_hash_equals_rosbags_rihs01(type_name):
    assert msgdefs.type_hash(type_name) == TYPESTORE.hash_rihs01(type_name)
    assert msgdefs.type_hash(type_name).startswith('RIHS01_')


@pytest.mark.parametrize('bad', ['JointState', 'sensor_msgs/srv/X/Y', '', 'a/b/c/d'])
def test_malformed_type_name_is_rejected(bad):
    with pytest.raises(ValueError, match='type_name'):
        msgdefs.split_type_name(bad)


def test_missing_type_raises_definition_not_found():
    with pytest.raises(msgdefs.DefinitionNotFoundError):
        msgdefs.full_definition('std_msgs/msg/NoSuchType')
    assert msgdefs.type_hash('no_such_pkg/msg/X') == ''


# -- QoS and metadata YAML --------------------------------------------------------------------
def test_qos_yaml_is_rosbag2_sequence_text():
    text = bag_metadata.qos_yaml(QOS_LATCHED)
    assert text.startswith('- history: unknown\n  depth: 0\n  reliability: reliable\n'
                           '  durability: transient_local\n  deadline:\n    sec: 9223372036\n'
                           '    nsec: 854775807\n')
    parsed = yaml.safe_load(text)
    assert isinstance(parsed, list) and len(parsed) == 1
    assert parsed[0]['liveliness'] == 'automatic'
    assert parsed[0]['avoid_ros_namespace_conventions'] is False
    assert bag_metadata.qos_yaml([]) == '[]'
    qos = rosbags_rosbag2_metadata().parse_qos(text)[0]
    assert qos.durability.name == 'TRANSIENT_LOCAL'


def rosbags_rosbag2_metadata():
    return pytest.importorskip('rosbags.rosbag2.metadata')


# -- round trips -------------------------------------------------------------------------------
@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_round_trip_through_rosbags_and_mcap_ros2(tmp_path, compression):
    bag = tmp_path / 'bag'
    expected = write_bag(bag, n=40, compression=compression, chunk_size_bytes=4096)
    assert sorted(os.listdir(bag)) == ['bag_0.mcap', 'metadata.yaml']
    by_rosbags, connections = read_rosbags(bag)
    assert by_rosbags == expected
    assert read_mcap_ros2(bag) == expected
    for topic, type_name, qos in TOPICS:
        connection = connections[topic]
        assert connection.msgtype == type_name
        assert connection.ext.offered_qos_profiles[0].durability.value == qos[0]['durability']
    with open(bag / 'bag_0.mcap', 'rb') as stream:
        reader = mcap_reader.make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == 'ros2'
        assert summary.statistics.message_count == 40 * len(TOPICS)
        assert len(summary.chunk_indexes) > 1
        wanted = '' if compression == 'none' else compression
        assert {c.compression for c in summary.chunk_indexes} == {wanted}
        assert all(c.message_index_length > 0 for c in summary.chunk_indexes)
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == 'cdr'
            assert schema.encoding == 'ros2msg'
            assert schema.data.decode() == msgdefs.full_definition(schema.name)
            assert channel.metadata['topic_type_hash'] == TYPESTORE.hash_rihs01(schema.name)
            assert isinstance(yaml.safe_load(channel.metadata['offered_qos_profiles']), list)
        names = [m.name for m in reader.iter_metadata()]
        assert names == ['rosbag2']


def test_metadata_yaml_matches_files(tmp_path):
    bag = tmp_path / 'run'
    write_bag(bag, n=25)
    with open(bag / 'metadata.yaml', encoding='utf-8') as stream:
        raw = yaml.safe_load(stream)['rosbag2_bagfile_information']
    assert raw['version'] == 9
    assert raw['storage_identifier'] == 'mcap'
    assert raw['ros_distro'] == 'jazzy'
    assert raw['compression_format'] == '' and raw['compression_mode'] == ''
    assert raw['relative_file_paths'] == ['run_0.mcap']
    assert raw['message_count'] == 25 * len(TOPICS)
    assert raw['starting_time']['nanoseconds_since_epoch'] == T0_NS
    last = T0_NS + 24 * 10_000_000 + len(TOPICS) - 1
    assert raw['duration']['nanoseconds'] == last - T0_NS
    assert raw['files'] == [{
        'path': 'run_0.mcap', 'starting_time': {'nanoseconds_since_epoch': T0_NS},
        'duration': {'nanoseconds': last - T0_NS}, 'message_count': 25 * len(TOPICS)}]
    for entry, (topic, type_name, qos) in zip(raw['topics_with_message_count'], TOPICS):
        meta = entry['topic_metadata']
        assert entry['message_count'] == 25
        assert meta['name'] == topic and meta['type'] == type_name
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == TYPESTORE.hash_rihs01(type_name)
        assert isinstance(meta['offered_qos_profiles'], list)
        assert meta['offered_qos_profiles'] == [bag_metadata.qos_dict(qos[0])]
    with open(bag / 'run_0.mcap', 'rb') as stream:
        stats = mcap_reader.make_reader(stream).get_summary().statistics
    assert sum(stats.channel_message_counts.values()) == raw['message_count']


def test_split_by_size_and_duration(tmp_path):
    by_size = tmp_path / 'size'
    expected = write_bag(by_size, n=300, chunk_size_bytes=2048, max_bag_size_bytes=20_000)
    meta = bag_metadata.read_metadata(str(by_size))
    files = meta['relative_file_paths']
    assert len(files) >= 3
    assert files == ['size_{}.mcap'.format(i) for i in range(len(files))]
    assert sum(f['message_count'] for f in meta['files']) == meta['message_count'] == 1800
    assert read_rosbags(by_size)[0] == expected
    by_time = tmp_path / 'time'
    write_bag(by_time, n=300, max_bag_duration_s=1.0)  # 3 s of messages at 100 Hz
    meta = bag_metadata.read_metadata(str(by_time))
    assert len(meta['files']) == 3
    assert [f['message_count'] for f in meta['files']] == [600, 600, 600]
    assert all(f['duration']['nanoseconds'] < 1e9 for f in meta['files'])
    assert sum(len(v) for v in read_mcap_ros2(by_time).values()) == 1800


# -- hard kill and recover ----------------------------------------------------------------------
def test_recover_rewrites_truncated_file_from_intact_chunks(tmp_path):
    live = tmp_path / 'live'
    writer = BagWriter(str(live), chunk_size_bytes=4096)
    for topic, type_name, qos in TOPICS:
        writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
    sent = []
    for i in range(200):
        msg, values = sample('std_msgs/msg/Float64', i)
        writer.write('/exo/left_j5/effort', TYPESTORE.serialize_cdr(msg, msg.__msgtype__),
                     T0_NS + i * 1000)
        sent.append(values)
    # What a SIGKILL leaves: the finished chunks, no summary, no metadata.yaml.
    killed = tmp_path / 'killed'
    shutil.copytree(live, killed)
    writer.close()
    path = str(killed / 'live_0.mcap')
    assert not has_summary(path)
    assert not os.path.exists(killed / 'metadata.yaml')
    # And a chunk cut in the middle of its write.
    with open(path, 'r+b') as stream:
        stream.truncate(os.path.getsize(path) - 100)
    result = recover(str(killed))
    assert result['repaired'] == ['live_0.mcap']
    assert has_summary(path)
    recovered, connections = read_rosbags(killed)
    got = recovered['/exo/left_j5/effort']
    assert 0 < len(got) < 200
    assert got == sent[:len(got)]  # a prefix: nothing but the unfinished chunks lost
    assert 200 - len(got) <= 2 * (4096 // 30)  # two chunks of ~30-byte messages at most
    assert set(connections) == {topic for topic, _, _ in TOPICS}
    meta = bag_metadata.read_metadata(str(killed))
    assert meta['message_count'] == len(got)
    assert meta['relative_file_paths'] == ['live_0.mcap']
    latched = [t for t in meta['topics_with_message_count']
               if t['topic_metadata']['name'] == '/exo/mode'][0]
    assert latched['topic_metadata']['offered_qos_profiles'][0]['durability'] == \
        'transient_local'


def test_recover_of_intact_bag_only_rebuilds_metadata(tmp_path):
    bag = tmp_path / 'ok'
    write_bag(bag, n=10)
    before = bag_metadata.read_metadata(str(bag))
    os.remove(bag / 'metadata.yaml')
    result = recover(str(bag))
    assert result['repaired'] == []
    after = bag_metadata.read_metadata(str(bag))
    for key in ('message_count', 'duration', 'starting_time', 'files', 'relative_file_paths'):
        assert after[key] == before[key]
    assert sorted(after['topics_with_message_count'], key=lambda t: t['topic_metadata']['name']) \
        == sorted(before['topics_with_message_count'],
                  key=lambda t: t['topic_metadata']['name'])


# -- errors ------------------------------------------------------------------------------------
def test_writer_rejects_bad_use(tmp_path):
    with pytest.raises(ValueError, match='compression'):
        BagWriter(str(tmp_path / 'a'), compression='gzip')
    with pytest.raises(ValueError, match='chunk_size_bytes'):
        BagWriter(str(tmp_path / 'b'), chunk_size_bytes=0)
    with pytest.raises(ValueError, match='max_bag_size_bytes'):
        BagWriter(str(tmp_path / 'c'), max_bag_size_bytes=-1)
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(FileExistsError, match='full'):
        BagWriter(str(tmp_path / 'full'))
    writer = BagWriter(str(tmp_path / 'd'))
    writer.add_topic('/a', 'std_msgs/msg/Float64')
    with pytest.raises(ValueError, match='already recorded'):
        writer.add_topic('/a', 'std_msgs/msg/String')
    with pytest.raises(KeyError):
        writer.write('/b', b'', T0_NS)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(ValueError, match='closed'):
        writer.write('/a', b'', T0_NS)
    with pytest.raises(FileNotFoundError):
        recover(str(tmp_path / 'nothing'))


def test_failed_split_leaves_a_writer_that_says_so(tmp_path):
    # The next file cannot be created (its name is taken): the write that splits raises, and
    # every later use says that no file is open, rather than failing on a missing one; the
    # bag is not finalised (its lock file stays, not held: `bag recover`).
    bag = tmp_path / 'bag'
    writer = BagWriter(str(bag), max_bag_duration_s=1.0)
    writer.add_topic('/a', 'std_msgs/msg/Float64')
    writer.write('/a', b'\x00\x01\x00\x00' + bytes(8), T0_NS)
    (bag / 'bag_1.mcap').write_bytes(b'')
    with pytest.raises(FileExistsError):
        writer.write('/a', b'\x00\x01\x00\x00' + bytes(8), T0_NS + 2_000_000_000)
    for use in (lambda: writer.write('/a', b'\x00\x01\x00\x00' + bytes(8), T0_NS),
                writer.flush, writer.flush_stale, writer.close):
        with pytest.raises(ValueError, match='no file open'):
            use()
    assert writer.closed
    assert has_summary(str(bag / 'bag_0.mcap'))
    assert bag_lock.probe(str(bag)) is not None and not bag_lock.probe(str(bag))['held']


# -- the MCAP records, exactly ------------------------------------------------------------------
def random_messages(rng, topics, n):
    """Return n (topic, cdr bytes, log time, publish time): out-of-order log times, 0..2 KB."""
    out = []
    for i in range(n):
        topic, type_name, _ = rng.choice(topics)
        msg, _ = sample(type_name, i)
        data = TYPESTORE.serialize_cdr(msg, type_name)
        if type_name == 'std_msgs/msg/String':
            msg = _ts(type_name, data='x' * rng.randint(0, 2000))
            data = TYPESTORE.serialize_cdr(msg, type_name)
        log_time = T0_NS + i * 1_000_000 + rng.randint(-3_000_000, 3_000_000)
        out.append((topic, data, log_time, log_time - rng.randint(0, 500_000)))
    return out


def read_file_messages(path):
    """Return [(topic, sequence, log time, publish time, data)] of an MCAP file, file order."""
    with open(path, 'rb') as stream:
        reader = mcap_reader.make_reader(stream, validate_crcs=True)
        return [(c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                for _, c, m in reader.iter_messages(log_time_order=False)]


@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_file_is_what_mcap_writer_writes_for_the_same_calls(tmp_path, compression):
    # The file BagWriter wrote with mcap's own Writer (until 0.x): the same calls must give
    # the same bytes, records, order and indexes included.
    rng = random.Random(11)
    early, late = TOPICS[:4], TOPICS[4:]
    first = random_messages(rng, early, 300)
    second = random_messages(rng, TOPICS, 300)
    bag = tmp_path / 'same'
    with BagWriter(str(bag), compression=compression, chunk_size_bytes=4096,
                   chunk_max_age_s=0.0) as writer:
        for topic, type_name, qos in early:
            writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
        for topic, data, log_time, publish_time in first:
            writer.write(topic, data, log_time, publish_time)
        for topic, type_name, qos in late:  # registered in the chunk being filled
            writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
        for topic, data, log_time, publish_time in second:
            writer.write(topic, data, log_time, publish_time)
    with open(bag / 'same_0.mcap', 'rb') as stream:
        got = stream.read()
    embedded = {m.name: m.metadata for m in mcap_reader.make_reader(io.BytesIO(got))
                .iter_metadata()}['rosbag2']
    with open(bag / 'metadata.yaml', encoding='utf-8') as stream:
        assert yaml.safe_load(embedded['serialized_metadata']) == \
            yaml.safe_load(stream)['rosbag2_bagfile_information']
    assert embedded['ROS_DISTRO'] == 'jazzy'

    expected = io.BytesIO()
    kind = {'zstd': mcap_writer.CompressionType.ZSTD,
            'none': mcap_writer.CompressionType.NONE}[compression]
    reference = mcap_writer.Writer(expected, chunk_size=4096, compression=kind)
    reference.start(profile='ros2', library=LIBRARY)
    schemas, channels = {}, {}

    def register(topics):
        for topic, type_name, qos in topics:
            if type_name not in schemas:
                schemas[type_name] = reference.register_schema(
                    type_name, 'ros2msg', msgdefs.full_definition(type_name).encode())
            channels[topic] = reference.register_channel(
                topic, 'cdr', schemas[type_name],
                {'offered_qos_profiles': bag_metadata.qos_yaml(qos),
                 'topic_type_hash': TYPESTORE.hash_rihs01(type_name)})

    register(early)
    for topic, data, log_time, publish_time in first:
        reference.add_message(channels[topic], log_time, data, publish_time)
    register(late)
    for topic, data, log_time, publish_time in second:
        reference.add_message(channels[topic], log_time, data, publish_time)
    reference.add_metadata('rosbag2', embedded)
    reference.finish()
    assert got == expected.getvalue()


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_mcap_reader_reads_every_message_back_exactly(tmp_path, compression):
    rng = random.Random(3)
    messages = random_messages(rng, TOPICS, 1500)
    bag = tmp_path / 'exact'
    with BagWriter(str(bag), compression=compression, chunk_size_bytes=1024,
                   chunk_max_age_s=0.0) as writer:
        for topic, type_name, qos in TOPICS:
            writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
        for k, (topic, data, log_time, publish_time) in enumerate(messages):
            # Any bytes-like payload and integer-like times are accepted.
            payload = (data, bytearray(data), memoryview(data))[k % 3]
            writer.write(topic, payload, np.int64(log_time) if k % 2 else log_time,
                         publish_time)
    path = str(bag / 'exact_0.mcap')
    assert read_file_messages(path) == [
        (topic, 0, log_time, publish_time, data)
        for topic, data, log_time, publish_time in messages]
    with open(path, 'rb') as stream:
        summary = check_file_indexes(stream.read())
    assert len(summary.chunk_indexes) > 50
    assert {c.compression for c in summary.chunk_indexes} == {
        '' if compression == 'none' else compression}
    by_id = {c.id: c.topic for c in summary.channels.values()}
    counts = {by_id[i]: n for i, n in summary.statistics.channel_message_counts.items()}
    assert counts == writer.message_counts
    assert summary.statistics.message_start_time == min(m[2] for m in messages)
    assert summary.statistics.message_end_time == max(m[2] for m in messages)
    assert sum(len(v) for v in read_rosbags(bag)[0].values()) == len(messages)


@pytest.mark.parametrize('with_topics', [True, False])
def test_empty_bag_is_read(tmp_path, with_topics):
    bag = tmp_path / 'empty'
    with BagWriter(str(bag)) as writer:
        if with_topics:
            for topic, type_name, qos in TOPICS:
                writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
    assert sorted(os.listdir(bag)) == ['empty_0.mcap', 'metadata.yaml']
    found, connections = read_rosbags(bag)
    assert found == {}
    assert set(connections) == ({t for t, _, _ in TOPICS} if with_topics else set())
    with open(bag / 'empty_0.mcap', 'rb') as stream:
        summary = check_file_indexes(stream.read())
    assert summary.chunk_indexes == []
    assert summary.statistics.message_count == 0
    assert len(summary.channels) == (len(TOPICS) if with_topics else 0)
    meta = bag_metadata.read_metadata(str(bag))
    assert meta['message_count'] == 0
    assert meta['files'] == [{'path': 'empty_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': 0},
                              'duration': {'nanoseconds': 0}, 'message_count': 0}]
    assert read_file_messages(str(bag / 'empty_0.mcap')) == []


@pytest.mark.parametrize('options', [{'max_bag_size_bytes': 30_000},
                                     {'max_bag_duration_s': 0.4}])
def test_split_files_each_hold_complete_indexes(tmp_path, options):
    rng = random.Random(5)
    messages = random_messages(rng, TOPICS, 1200)
    messages.sort(key=lambda m: m[2])  # duration splits go by log time
    bag = tmp_path / 'split'
    with BagWriter(str(bag), chunk_size_bytes=2048, chunk_max_age_s=0.0, **options) as writer:
        for topic, type_name, qos in TOPICS:
            writer.add_topic(topic, type_name, bag_metadata.qos_yaml(qos))
        for topic, data, log_time, publish_time in messages:
            writer.write(topic, data, log_time, publish_time)
    meta = bag_metadata.read_metadata(str(bag))
    assert len(meta['files']) >= 3
    found = []
    for info in meta['files']:
        path = str(bag / info['path'])
        with open(path, 'rb') as stream:
            summary = check_file_indexes(stream.read())
        assert {c.topic for c in summary.channels.values()} == {t for t, _, _ in TOPICS}
        in_file = read_file_messages(path)
        assert info['message_count'] == len(in_file) > 0
        assert info['starting_time']['nanoseconds_since_epoch'] == min(m[2] for m in in_file)
        assert info['duration']['nanoseconds'] == max(m[2] for m in in_file) - min(
            m[2] for m in in_file)
        if 'max_bag_duration_s' in options:
            assert info['duration']['nanoseconds'] < 0.4e9
        found.extend(in_file)
    assert found == [(topic, 0, log_time, publish_time, data)
                     for topic, data, log_time, publish_time in messages]


def test_duration_split_counts_from_the_earliest_message_of_the_file(tmp_path):
    bag = tmp_path / 'late'
    with BagWriter(str(bag), max_bag_duration_s=1.0) as writer:
        writer.add_topic('/exo/left_j5/effort', 'std_msgs/msg/Float64')
        # 1.2 s is 1.2 s after the file's earliest message, but 0.7 s after its first.
        for t_s in (0.5, 0.0, 1.2, 1.3):
            writer.write('/exo/left_j5/effort', bytes(12), T0_NS + int(t_s * 1e9))
    meta = bag_metadata.read_metadata(str(bag))
    assert [(f['message_count'], f['starting_time']['nanoseconds_since_epoch'],
             f['duration']['nanoseconds']) for f in meta['files']] == [
        (2, T0_NS, 500_000_000), (2, T0_NS + 1_200_000_000, 100_000_000)]


def on_disk(path):
    """Return the messages a reader finds in a file being written (no summary yet)."""
    found = []
    with open(path, 'rb') as stream:
        records = mcap_stream_reader.StreamReader(stream, validate_crcs=True).records
        try:
            for item in records:
                if isinstance(item, mcap_records.Message):
                    found.append((item.log_time, item.data))
        except mcap_exceptions.EndOfFile:  # after the last finished chunk's message indexes
            pass
    return found


def test_finished_chunks_reach_the_os_before_close(tmp_path):
    bag = tmp_path / 'live'
    writer = BagWriter(str(bag), chunk_size_bytes=2048, chunk_max_age_s=0.5)
    writer.add_topic('/exo/left_j5/effort', 'std_msgs/msg/Float64')
    path = str(bag / 'live_0.mcap')
    sent = []
    largest_pending = 0
    for i in range(400):  # 10 ms apart: chunks close by size (2 KB, ~50 messages)
        data = TYPESTORE.serialize_cdr(sample('std_msgs/msg/Float64', i)[0],
                                       'std_msgs/msg/Float64')
        writer.write('/exo/left_j5/effort', data, T0_NS + i * 10_000_000)
        sent.append((T0_NS + i * 10_000_000, data))
        if i % 25 == 0:
            found = on_disk(path)
            assert found == sent[:len(found)]
            largest_pending = max(largest_pending, len(sent) - len(found))
    assert 0 < largest_pending <= 2048 // 40
    last = T0_NS + 399 * 10_000_000
    writer.flush_stale(now_ns=last + 100_000_000)  # the pending chunk is not stale yet
    assert len(on_disk(path)) < len(sent)
    writer.flush_stale(now_ns=last + 10 ** 9)
    assert on_disk(path) == sent
    # A chunk also closes when a message comes chunk_max_age_s after the chunk's first one.
    for i in range(10):
        writer.write('/exo/left_j5/effort', b'\x00\x01\x00\x00' + bytes(8),
                     last + 2 * 10 ** 9 + i * 200_000_000)
    writer.close()
    with open(path, 'rb') as stream:
        summary = check_file_indexes(stream.read())
    spans = [c.message_end_time - c.message_start_time for c in summary.chunk_indexes]
    assert max(spans[-4:]) < 0.5e9 and len(spans) >= 400 // 50 + 1 + 10 // 3
