"""The struct CDR codecs against the middleware's own serialiser (rclpy.serialization)."""

import math
import struct

from exo_pneumatic.runtime import raw_topics
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import cdr
from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import MultiArrayDimension
from std_msgs.msg import UInt8MultiArray

FAST = settings(max_examples=60, deadline=None, derandomize=True, database=None)
floats = st.floats(allow_nan=False, width=64)
names = st.text(alphabet=st.characters(blacklist_categories=('Cs',), blacklist_characters='\x00'),
                min_size=0, max_size=12)
secs = st.integers(0, 2 ** 31 - 1)
nanosecs = st.integers(0, 999999999)


def _same(a, b):
    return a == b or (math.isnan(a) and math.isnan(b))


def _big_endian(data, fields):
    """Re-encode little-endian CDR ``data`` big-endian, given its field layout (fmt list)."""
    out, offset = bytearray(cdr.CDR_BE), 4
    for fmt in fields:
        size = struct.calcsize('<' + fmt)
        out += struct.pack('>' + fmt, *struct.unpack_from('<' + fmt, data, offset))
        offset += size
    return bytes(out)


@FAST
@given(st.floats(width=64))
def test_float64_matches_rclpy(value):
    ours = cdr.pack_float64(value)
    assert ours == serialize_message(Float64(data=value))
    assert _same(deserialize_message(ours, Float64).data, value)
    assert _same(cdr.unpack_float64(serialize_message(Float64(data=value))), value)


@FAST
@given(secs, nanosecs, floats, st.floats(0.0, 1e12), names)
def test_fluid_pressure_round_trips_both_ways(sec, nanosec, pressure, variance, frame):
    ours = cdr.FluidPressureEncoder(frame, variance).pack(sec, nanosec, pressure)
    msg = deserialize_message(ours, FluidPressure)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nanosec)
    assert msg.header.frame_id == frame
    assert (msg.fluid_pressure, msg.variance) == (pressure, variance)
    theirs = serialize_message(msg)
    assert cdr.unpack_fluid_pressure(theirs) == (sec, nanosec, pressure, variance)
    assert len(theirs) >= len(ours)  # the padding bytes of rclpy's output are not zeroed


@FAST
@given(st.lists(st.integers(0, 255), max_size=8),
       st.lists(st.tuples(names, st.integers(0, 2 ** 32 - 1), st.integers(0, 2 ** 32 - 1)),
                max_size=3))
def test_uint8_array_reads_any_layout(values, dims):
    msg = UInt8MultiArray(data=bytes(values))
    assert cdr.pack_uint8_array(values) == serialize_message(msg)[:16 + len(values)]
    back = deserialize_message(cdr.pack_uint8_array(values), UInt8MultiArray)
    assert bytes(back.data) == bytes(values)
    assert list(back.layout.dim) == []
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = 7
    assert cdr.unpack_uint8_array(serialize_message(msg)) == bytes(values)


@FAST
@given(st.integers(0, 12).flatmap(lambda n: st.tuples(
    st.lists(names, min_size=n, max_size=n),
    st.lists(floats, min_size=n, max_size=n),
    st.lists(floats, min_size=n, max_size=n),
    st.lists(floats, min_size=n, max_size=n))), secs, nanosecs, names,
    st.sets(st.sampled_from(cdr.JointStateEncoder.FIELDS)))
def test_joint_state_round_trips_both_ways(arrays, sec, nanosec, frame, fields):
    joint_names, position, velocity, effort = arrays
    values = {'position': position, 'velocity': velocity, 'effort': effort}
    encoder = cdr.JointStateEncoder(joint_names, fields=fields, frame_id=frame)
    ours = encoder.pack(sec, nanosec, *[values[f] for f in encoder.fields])
    msg = deserialize_message(ours, JointState)
    assert list(msg.name) == joint_names
    assert msg.header.frame_id == frame
    for field in cdr.JointStateEncoder.FIELDS:
        assert list(getattr(msg, field)) == (values[field] if field in fields else [])
    decoder = cdr.JointStateDecoder()
    for data in (serialize_message(msg), ours):
        view = decoder.decode(data)
        assert (view.sec, view.nanosec, view.name) == (sec, nanosec, tuple(joint_names))
        for field in cdr.JointStateEncoder.FIELDS:
            assert list(getattr(view, field)) == list(getattr(msg, field))


def test_joint_state_decoder_reuses_names_only_for_the_same_bytes():
    decoder = cdr.JointStateDecoder()
    first = decoder.decode(serialize_message(JointState(name=['a', 'b'], position=[1.0, 2.0])))
    again = decoder.decode(serialize_message(JointState(name=['a', 'b'], position=[3.0, 4.0])))
    assert again.name is first.name and again.position == (3.0, 4.0)
    other = decoder.decode(serialize_message(JointState(name=['a', 'c'], position=[5.0, 6.0])))
    assert other.name == ('a', 'c')
    # A longer frame id shifts the names block: the same name bytes, another alignment.
    shifted = JointState(name=['a', 'c'], position=[7.0, 8.0])
    shifted.header.frame_id = 'xyz'
    assert decoder.decode(serialize_message(shifted)).position == (7.0, 8.0)


def test_big_endian_messages_are_read():
    le = cdr.pack_float64(-2.5)
    assert cdr.unpack_float64(_big_endian(le, ['d'])) == -2.5
    le = cdr.FluidPressureEncoder().pack(3, 4, 101325.0)
    be = _big_endian(le, ['i', 'I', 'I', 'c', '3x', 'd', 'd'])
    assert cdr.unpack_fluid_pressure(be) == (3, 4, 101325.0, 0.0)


def test_clock_and_split_time():
    sec, nanosec = cdr.split_time(12.3456789)
    assert (sec, nanosec) == (12, 345678900)
    assert cdr.split_time(0.9999999999) == (1, 0)
    msg = deserialize_message(cdr.pack_clock(sec, nanosec), Clock)
    assert (msg.clock.sec, msg.clock.nanosec) == (12, 345678900)


@pytest.mark.parametrize('time_s', [-1.0, math.nan, math.inf])
def test_split_time_rejects(time_s):
    with pytest.raises(ValueError):
        cdr.split_time(time_s)


@pytest.mark.parametrize('data, match', [
    (b'', 'shorter'),
    (b'\x00\x01', 'shorter'),
    (b'\x00\x07\x00\x00' + b'\x00' * 8, 'encapsulation'),
    (b'\x00\x01\x00\x00\x00\x00', 'truncated'),
])
def test_float64_rejects_malformed(data, match):
    with pytest.raises(ValueError, match=match):
        cdr.unpack_float64(data)


def _fp_with_string_length(length):
    return cdr.CDR_LE + struct.pack('<iII', 0, 0, length) + b'\x00' * 24


@pytest.mark.parametrize('data, match', [
    (_fp_with_string_length(0), 'string length'),
    (_fp_with_string_length(10 ** 6), 'string length'),
    (cdr.CDR_LE + struct.pack('<iII', 0, 0, 2) + b'ab' + b'\x00' * 22, 'NUL'),
    (cdr.FluidPressureEncoder().pack(0, 0, 1e5)[:-3], 'truncated'),
])
def test_fluid_pressure_rejects_malformed(data, match):
    with pytest.raises(ValueError, match=match):
        cdr.unpack_fluid_pressure(data)


def test_joint_state_rejects_huge_and_truncated():
    good = cdr.JointStateEncoder(['a']).pack(0, 0, [1.0], [2.0], [3.0])
    decoder = cdr.JointStateDecoder()
    with pytest.raises(ValueError, match='truncated'):
        decoder.decode(good[:-4])
    huge = cdr.CDR_LE + struct.pack('<iII', 0, 0, 1) + b'\x00' * 4 + struct.pack('<I', 10 ** 6)
    with pytest.raises(ValueError, match='sequence'):
        decoder.decode(huge)


@pytest.mark.parametrize('arrays, match', [
    (([1.0],), 'need 3 arrays'),
    (([1.0], [2.0], [3.0, 4.0]), 'need 1 values'),
])
def test_joint_state_encoder_rejects_wrong_arrays(arrays, match):
    with pytest.raises(ValueError, match=match):
        cdr.JointStateEncoder(['a']).pack(0, 0, *arrays)


def test_joint_state_encoder_rejects_unknown_field():
    with pytest.raises(ValueError, match='unknown'):
        cdr.JointStateEncoder(['a'], fields=('torque',))


# -- bounded work per message ----------------------------------------------------------------

def _joint_state(names):
    zeros = [0.0] * len(names)
    return cdr.JointStateEncoder(names).pack(0, 0, zeros, zeros, zeros)


def test_the_largest_joint_state_within_the_bounds_decodes():
    names = ['j{:03d}'.format(i) + 'x' * (cdr.MAX_NAME_BYTES - 4) for i in range(cdr.MAX_JOINTS)]
    data = _joint_state(names)
    assert len(data) <= cdr.JOINT_STATE_MAX_BYTES
    assert raw_topics.joint_state_decoder()(data).name == tuple(names)
    msg = JointState(name=names)
    msg.header.frame_id = 'f' * cdr.MAX_NAME_BYTES
    assert len(serialize_message(msg)) <= cdr.JOINT_STATE_MAX_BYTES


def test_more_joints_than_the_bound_are_oversized_even_when_short():
    data = _joint_state(['j{}'.format(i) for i in range(cdr.MAX_JOINTS + 1)])
    assert len(data) < cdr.JOINT_STATE_MAX_BYTES
    with pytest.raises(cdr.OversizedMessage, match='sequence of 65'):
        raw_topics.joint_state_decoder()(data)


class _Spy:
    """A decoder stand-in that records its calls."""

    def __init__(self, result=None, error=None):
        self.calls, self.result, self.error = 0, result, error

    def __call__(self, *args):
        self.calls += 1
        if self.error is not None:
            raise self.error
        return self.result


def test_an_oversized_message_is_rejected_unread_and_never_reaches_the_fallback(monkeypatch):
    fallback = _Spy(error=AssertionError('the fallback must not be called'))
    monkeypatch.setattr(raw_topics, 'deserialize_message', fallback)
    huge = _joint_state(['flood_joint_{}'.format(i) for i in range(10000)])
    fast = _Spy(result='parsed')
    decoder = raw_topics.RawDecoder(fast, JointState, lambda msg: msg, cdr.JOINT_STATE_MAX_BYTES)
    with pytest.raises(cdr.OversizedMessage, match='bytes'):
        decoder(huge)
    assert fast.calls == 0
    with pytest.raises(cdr.OversizedMessage):
        raw_topics.joint_state_decoder()(huge)
    assert fallback.calls == 0


@pytest.mark.parametrize('decoder, largest, value, oversized', [
    (raw_topics.decode_fluid_pressure, cdr.FluidPressureEncoder('f' * cdr.MAX_NAME_BYTES).pack(
        1, 2, 1e5), (1, 2, 1e5, 0.0),
     cdr.FluidPressureEncoder('f' * cdr.MAX_NAME_BYTES).pack(0, 0, 1e5) + b'\x00' * 8),
    (raw_topics.decode_uint8_array, cdr.pack_uint8_array(bytes(cdr.VALVE_COMMAND_MAX_BYTES - 16)),
     bytes(cdr.VALVE_COMMAND_MAX_BYTES - 16),
     cdr.pack_uint8_array(bytes(cdr.VALVE_COMMAND_MAX_BYTES))),
], ids=['fluid_pressure', 'valve_command'])
def test_pressures_and_valve_commands_have_size_bounds(monkeypatch, decoder, largest, value,
                                                       oversized):
    monkeypatch.setattr(raw_topics, 'deserialize_message',
                        _Spy(error=AssertionError('the fallback must not be called')))
    assert decoder(largest) == value
    with pytest.raises(cdr.OversizedMessage, match='bytes'):
        decoder(oversized)


def test_only_another_encapsulation_goes_to_the_fallback(monkeypatch):
    fallback = _Spy(result=JointState(name=['a'], position=[1.0]))
    monkeypatch.setattr(raw_topics, 'deserialize_message', fallback)
    decoder = raw_topics.joint_state_decoder()
    truncated = _joint_state(['a'])[:-4]
    with pytest.raises(ValueError, match='truncated'):
        decoder(truncated)
    assert fallback.calls == 0
    xcdr2 = b'\x00\x07\x00\x00' + _joint_state(['a'])[4:]
    assert decoder(xcdr2).position == (1.0,)
    assert fallback.calls == 1
    fallback.result = JointState(name=['a'] * (cdr.MAX_JOINTS + 1))
    with pytest.raises(cdr.OversizedMessage, match='65 joints'):
        decoder(xcdr2)


def test_rejections_name_oversized_and_undecodable_messages_apart():
    log = []
    rejections = RejectionLog(log.append, clock=lambda: 0.0)
    decoder = raw_topics.joint_state_decoder()
    huge = _joint_state(['j{}'.format(i) for i in range(cdr.MAX_JOINTS + 1)])
    for data in (huge, huge, b'\x00\x01\x00\x00\x01'):
        assert raw_topics.decode(decoder, data, rejections, 'joint_states') is None
    assert rejections.counts == {'joint_states: oversized message': 2,
                                 'joint_states: undecodable message': 1}
    assert len(log) == 2


def _valve_states(names, positions, velocities):
    msg = JointState(name=names, position=positions, velocity=velocities)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 5000000
    return msg


def test_valve_states_decode_by_joint_both_ways():
    decode = raw_topics.valve_state_decoder()
    encoder = cdr.JointStateEncoder(['right_j5/line_a', 'right_j5/line_b', 'left_j3/line_a',
                                     'left_j3/line_b'], fields=('position', 'velocity'))
    fast = encoder.pack(12, 5000000, [1.0, 0.0, 3.0, 2.0], [0.002, 1.5, 0.0, 0.25])
    middleware = serialize_message(_valve_states(
        ['right_j5/line_a', 'right_j5/line_b', 'left_j3/line_a', 'left_j3/line_b'],
        [1.0, 0.0, 3.0, 2.0], [0.002, 1.5, 0.0, 0.25]))
    expected = (12, 5000000, {'right_j5': ((1, 0.002), (0, 1.5)),
                              'left_j3': ((3, 0.0), (2, 0.25))})
    assert decode(fast) == expected
    assert decode(middleware) == expected
    assert decode(b'\x00\x03\x00\x00' + middleware[4:]) == expected  # through the fallback


@pytest.mark.parametrize('names, positions, velocities, match', [
    (['j/line_a'], [1.0], [0.1], 'without line b'),
    (['j/line_a', 'j/line_c'], [1.0, 0.0], [0.1, 0.1], 'not <joint>/line_a'),
    (['j', 'j/line_b'], [1.0, 0.0], [0.1, 0.1], 'not <joint>/line_a'),
    (['j/line_a', 'j/line_b'], [4.0, 0.0], [0.1, 0.1], 'not 0-3'),
    (['j/line_a', 'j/line_b'], [1.5, 0.0], [0.1, 0.1], 'not 0-3'),
    (['j/line_a', 'j/line_b'], [1.0, 0.0], [-0.1, 0.1], 'dwell'),
    (['j/line_a', 'j/line_b'], [1.0, 0.0], [math.inf, 0.1], 'dwell'),
    (['j/line_a', 'j/line_b'], [1.0, 0.0], [0.1], 'one position'),
    (['j/line_a', 'j/line_a'], [1.0, 0.0], [0.1, 0.1], 'twice'),
])
def test_malformed_valve_states_are_rejected(names, positions, velocities, match):
    data = serialize_message(_valve_states(names, positions, velocities))
    with pytest.raises(ValueError, match=match):
        raw_topics.valve_state_decoder()(data)
    log = RejectionLog(lambda text: None)
    assert raw_topics.decode(raw_topics.valve_state_decoder(), data, log, 'valve_states') is None
