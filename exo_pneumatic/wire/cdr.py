"""
Serialised (CDR) forms of the control loop's messages, packed and parsed with ``struct``.

No rclpy.  The drives and the plant publish and take their per-cycle messages as bytes
(``Publisher.publish(bytes)``, ``create_subscription(..., raw=True)``): building and reading
rclpy message objects costs about twice the whole publish-and-take of the bytes (the README's
benchmarks).  What the network carries is unchanged: the standard OMG CDR encoding of the
standard messages, which every ROS 2 node reads and writes.

Layout (XCDR1 "plain CDR", as rmw_fastrtps and rmw_cyclonedds use for ROS 2 messages): a
4-byte encapsulation header (``00 01 00 00`` little-endian, ``00 00 00 00`` big-endian), then
the fields in order, each aligned to its own size (at most 8) counted from the end of the
header; a string is a uint32 length that includes its NUL, the bytes and the NUL; a sequence
is a uint32 count and the elements.

Encoders write little-endian.  Decoders read both byte orders and raise :class:`ValueError`
for anything else: :class:`UnknownEncapsulation` for another encapsulation (callers may then
fall back to the middleware's deserialiser, ``rclpy.serialization``), :class:`OversizedMessage`
for a message beyond the bounds below (rejected without reading further, never handed to a
fallback), a plain ``ValueError`` for a truncated or inconsistent message.

Bounds: the control loop's messages are small and their sizes known, so whatever is larger is
garbage, and parsing it would cost time in proportion to its size.  ``*_MAX_BYTES`` bound the
serialised size of each message type (checked before anything is parsed); a JointState carries
at most :data:`MAX_JOINTS` joints.
"""

from collections.abc import Collection
from collections.abc import Iterable
from collections.abc import Sequence
import struct
from typing import Any
from typing import TypeAlias

BytesLike: TypeAlias = bytes | bytearray | memoryview
"""What the decoders read: serialised data as ``bytes``, ``bytearray`` or ``memoryview``."""

CDR_LE = b'\x00\x01\x00\x00'
"""Encapsulation header of little-endian plain CDR."""

CDR_BE = b'\x00\x00\x00\x00'
"""Encapsulation header of big-endian plain CDR."""

_HEADER = 4
_U32 = {'<': struct.Struct('<I'), '>': struct.Struct('>I')}
_STAMP = {'<': struct.Struct('<iI'), '>': struct.Struct('>iI')}
_DOUBLE = {'<': struct.Struct('<d'), '>': struct.Struct('>d')}
_TWO_DOUBLES = {'<': struct.Struct('<dd'), '>': struct.Struct('>dd')}
_FLOAT64 = struct.Struct('<4sd')
_CLOCK = struct.Struct('<4siI')
MAX_STRING_BYTES = 4096
"""Longest string (frame id, joint name) a decoder accepts, bytes."""
MAX_SEQUENCE = 1024
"""Longest sequence (joint names, array values) a decoder accepts."""
MAX_JOINTS = 64
"""Most joints a ``sensor_msgs/JointState`` may carry (the exoskeleton has twelve)."""
MAX_NAME_BYTES = 256
"""Joint name and frame id budget of the size bounds, UTF-8 bytes each (NUL excluded)."""


class UnknownEncapsulation(ValueError):
    """Serialised data in an encapsulation other than plain CDR (a fallback may read it)."""


class OversizedMessage(ValueError):
    """A message beyond the bounds of its type: garbage, rejected before it is parsed."""


def _string_max_bytes(text_bytes: int) -> int:
    # Length, text, NUL, and at most 3 bytes of padding before the next 4-byte field.
    return 4 + text_bytes + 1 + 3


def _doubles_max_bytes(count: int) -> int:
    # Count, at most 4 bytes of padding to the 8-byte alignment, the values.
    return 4 + 4 + 8 * count


def joint_state_max_bytes(joints: int = MAX_JOINTS, name_bytes: int = MAX_NAME_BYTES) -> int:
    """
    Return the most bytes a plain-CDR ``sensor_msgs/JointState`` of ``joints`` joints needs.

    :param joints: number of joints (names, and as many positions, velocities, efforts).
    :param name_bytes: length of each joint name and of the frame id, UTF-8 bytes.
    """
    string = _string_max_bytes(name_bytes)
    return _HEADER + 8 + string + 4 + joints * string + 3 * _doubles_max_bytes(joints)


def fluid_pressure_max_bytes(name_bytes: int = MAX_NAME_BYTES) -> int:
    """Return the most bytes a plain-CDR ``sensor_msgs/FluidPressure`` needs (frame id given)."""
    return _HEADER + 8 + _string_max_bytes(name_bytes) + 4 + 16


JOINT_STATE_MAX_BYTES = joint_state_max_bytes()
"""Largest serialised ``sensor_msgs/JointState`` accepted, bytes."""
FLUID_PRESSURE_MAX_BYTES = fluid_pressure_max_bytes()
"""Largest serialised ``sensor_msgs/FluidPressure`` accepted, bytes."""
VALVE_COMMAND_MAX_BYTES = 64
"""Largest serialised valve command (``std_msgs/UInt8MultiArray``) accepted, bytes: ours are
18 (empty layout, two codes); 64 leaves room for a layout of one short-labelled dimension."""


def _pad(offset: int, alignment: int) -> int:
    """Return the padding that aligns ``offset`` (counted from the buffer start)."""
    return (-(offset - _HEADER)) % alignment


def _cdr_string(text: str) -> bytes:
    """Return the CDR bytes of a string without its uint32 length: UTF-8 and a NUL."""
    return text.encode('utf-8') + b'\x00'


def _endian(data: BytesLike) -> str:
    """Return the struct byte-order character of serialised ``data``, or raise ValueError."""
    head = bytes(data[:_HEADER])
    if len(head) < _HEADER:
        raise ValueError('CDR message shorter than its 4-byte header ({} bytes)'.format(
            len(data)))
    if head[0] != 0 or head[1] > 1:
        raise UnknownEncapsulation('not a plain CDR encapsulation: {}'.format(head.hex()))
    return '<' if head[1] == 1 else '>'


class Reader:
    """
    A cursor over one serialised message.

    :param data: the bytes, encapsulation header first.
    :raises ValueError: for an unknown encapsulation.
    """

    __slots__ = ('data', 'end', 'offset')

    def __init__(self, data: BytesLike) -> None:
        self.end = _endian(data)
        self.data = data
        self.offset = _HEADER

    def _take(self, codec: struct.Struct, alignment: int) -> tuple[Any, ...]:
        self.offset += _pad(self.offset, alignment)
        try:
            values = codec.unpack_from(self.data, self.offset)
        except struct.error:
            raise ValueError('CDR message truncated at byte {} of {}'.format(
                self.offset, len(self.data))) from None
        self.offset += codec.size
        return values

    def u32(self) -> int:
        """Read a uint32."""
        return self._take(_U32[self.end], 4)[0]

    def stamp(self) -> tuple[int, int]:
        """Read a ``builtin_interfaces/Time``: ``(sec, nanosec)``."""
        return self._take(_STAMP[self.end], 4)

    def double(self) -> float:
        """Read a float64."""
        return self._take(_DOUBLE[self.end], 8)[0]

    def string(self) -> str:
        """Read a UTF-8 string."""
        length = self.u32()
        if not 1 <= length <= MAX_STRING_BYTES:
            error = OversizedMessage if length else ValueError
            raise error('CDR string length {} outside [1, {}]'.format(length, MAX_STRING_BYTES))
        start = self.offset
        raw = bytes(self.data[start:start + length])
        if len(raw) != length or raw[-1] != 0:
            raise ValueError('CDR string truncated or not NUL-terminated')
        self.offset = start + length
        try:
            return raw[:-1].decode('utf-8')
        except UnicodeDecodeError as error:
            raise ValueError('CDR string is not UTF-8: {}'.format(error)) from None

    def count(self, limit: int = MAX_SEQUENCE) -> int:
        """
        Read a sequence length.

        :param limit: the most elements accepted (at most :data:`MAX_SEQUENCE`).
        :raises OversizedMessage: beyond ``limit``.
        """
        n = self.u32()
        if n > limit:
            raise OversizedMessage('CDR sequence of {} elements (at most {})'.format(n, limit))
        return n

    def doubles(self, limit: int = MAX_SEQUENCE) -> tuple[float, ...]:
        """Read a float64 sequence (at most ``limit`` values) as a tuple."""
        n = self.count(limit)
        if n == 0:
            return ()
        return self._take(struct.Struct(self.end + '{}d'.format(n)), 8)

    def octets(self) -> bytes:
        """Read a uint8 (or byte) sequence as bytes."""
        n = self.count()
        start = self.offset
        raw = bytes(self.data[start:start + n])
        if len(raw) != n:
            raise ValueError('CDR byte sequence truncated')
        self.offset = start + n
        return raw


# -- std_msgs/Float64 ------------------------------------------------------------------------

def pack_float64(value: float) -> bytes:
    """Return the CDR bytes of a ``std_msgs/Float64`` with ``data = value``."""
    return _FLOAT64.pack(CDR_LE, value)


def unpack_float64(data: BytesLike) -> float:
    """
    Return the ``data`` field of a serialised ``std_msgs/Float64``.

    :raises ValueError: for a malformed message.
    """
    return Reader(data).double()


# -- builtin_interfaces/Time, rosgraph_msgs/Clock --------------------------------------------

def split_time(time_s: float) -> tuple[int, int]:
    """
    Return ``(sec, nanosec)`` of a non-negative time in seconds (nanosec rounded, < 10^9).

    :raises ValueError: for a negative or non-finite time.
    """
    if not time_s >= 0.0 or time_s == float('inf'):
        raise ValueError('time must be finite and >= 0 s, got {!r}'.format(time_s))
    sec = int(time_s)
    nanosec = int(round((time_s - sec) * 1e9))
    if nanosec >= 1000000000:
        sec, nanosec = sec + 1, nanosec - 1000000000
    return sec, nanosec


def pack_clock(sec: int, nanosec: int) -> bytes:
    """Return the CDR bytes of a ``rosgraph_msgs/Clock``."""
    return _CLOCK.pack(CDR_LE, sec, nanosec)


# -- sensor_msgs/FluidPressure ---------------------------------------------------------------

class FluidPressureEncoder:
    """
    Packs ``sensor_msgs/FluidPressure`` messages of one frame id and variance.

    :param frame_id: the header's frame id.
    :param variance_pa2: the ``variance`` field, Pa^2.
    """

    def __init__(self, frame_id: str = '', variance_pa2: float = 0.0) -> None:
        frame = _cdr_string(frame_id)
        offset = _HEADER + 8 + 4 + len(frame)
        pad = _pad(offset, 8)
        self._struct = struct.Struct('<4siII{}s{}xdd'.format(len(frame), pad))
        self._frame = frame
        self.variance_pa2 = float(variance_pa2)

    def pack(self, sec: int, nanosec: int, pressure_pa: float) -> bytes:
        """Return the CDR bytes of one message stamped ``sec``, ``nanosec``."""
        return self._struct.pack(CDR_LE, sec, nanosec, len(self._frame), self._frame,
                                 pressure_pa, self.variance_pa2)


_EMPTY_FRAME_PRESSURE = struct.Struct('<4siI4s4xdd')
_EMPTY_FRAME = struct.pack('<I', 1)


def unpack_fluid_pressure(data: BytesLike) -> tuple[int, int, float, float]:
    """
    Return ``(sec, nanosec, fluid_pressure Pa, variance Pa^2)`` of a serialised FluidPressure.

    :raises ValueError: for a malformed message.
    """
    if len(data) >= 36:
        # The common case, little-endian with an empty frame id, in one unpack.
        head, sec, nanosec, frame, pressure, variance = _EMPTY_FRAME_PRESSURE.unpack_from(data)
        if head == CDR_LE and frame == _EMPTY_FRAME and data[16] == 0:
            return sec, nanosec, pressure, variance
    reader = Reader(data)
    sec, nanosec = reader.stamp()
    reader.string()
    pressure, variance = reader._take(_TWO_DOUBLES[reader.end], 8)
    return sec, nanosec, pressure, variance


# -- std_msgs/UInt8MultiArray ----------------------------------------------------------------

_VALVES = struct.Struct('<4sIII2s')


def pack_uint8_array(values: Iterable[int]) -> bytes:
    """
    Return the CDR bytes of a ``std_msgs/UInt8MultiArray`` with an empty layout.

    :param values: the ``data`` bytes (iterable of ints 0-255).
    """
    octets = bytes(values)
    if len(octets) == 2:
        return _VALVES.pack(CDR_LE, 0, 0, 2, octets)
    return CDR_LE + struct.pack('<III', 0, 0, len(octets)) + octets


def unpack_uint8_array(data: BytesLike) -> bytes:
    """
    Return the ``data`` bytes of a serialised ``std_msgs/UInt8MultiArray`` (layout skipped).

    :raises ValueError: for a malformed message.
    """
    reader = Reader(data)
    for _ in range(reader.count()):
        reader.string()
        reader.u32()
        reader.u32()
    reader.u32()
    return reader.octets()


# -- sensor_msgs/JointState ------------------------------------------------------------------

class JointStateEncoder:
    """
    Packs ``sensor_msgs/JointState`` messages of fixed joint names and filled fields.

    :param names: the joint names, in order.
    :param fields: which of ``position``, ``velocity``, ``effort`` carry one value per joint
        (the others are empty).
    :param frame_id: the header's frame id.
    """

    FIELDS = ('position', 'velocity', 'effort')

    def __init__(self, names: Iterable[str], fields: Collection[str] = FIELDS,
                 frame_id: str = '') -> None:
        unknown = set(fields) - set(self.FIELDS)
        if unknown:
            raise ValueError('unknown JointState fields {}'.format(sorted(unknown)))
        self.names = tuple(names)
        self.fields = tuple(f for f in self.FIELDS if f in fields)
        n = len(self.names)
        frame = _cdr_string(frame_id)
        fmt = ['<4siII{}s'.format(len(frame))]
        offset = _HEADER + 8 + 4 + len(frame)
        pad = _pad(offset, 4)
        block = b'\x00' * pad + struct.pack('<I', n)
        offset += pad + 4
        for name in self.names:
            text = _cdr_string(name)
            pad = _pad(offset, 4)
            block += b'\x00' * pad + struct.pack('<I', len(text)) + text
            offset += pad + 4 + len(text)
        fmt.append('{}s'.format(len(block)))
        for field in self.FIELDS:
            count = n if field in self.fields else 0
            pad = _pad(offset, 4)
            fmt.append('{}xI'.format(pad))
            offset += pad + 4
            if count:
                pad = _pad(offset, 8)
                fmt.append('{}x{}d'.format(pad, count))
                offset += pad + 8 * count
        self._struct = struct.Struct(''.join(fmt))
        self._prefix = (len(frame), frame, block)
        self._counts = tuple(n if f in self.fields else 0 for f in self.FIELDS)

    def pack(self, sec: int, nanosec: int, *arrays: Sequence[float]) -> bytes:
        """
        Return the CDR bytes of one message.

        :param arrays: one sequence of floats per filled field, in the order of
            :attr:`fields`, each with one value per joint.
        :raises ValueError: when the arrays do not match the fields and names.
        """
        if len(arrays) != len(self.fields):
            raise ValueError('need {} arrays ({}), got {}'.format(
                len(self.fields), ', '.join(self.fields), len(arrays)))
        args = [CDR_LE, sec, nanosec, *self._prefix]
        n = len(self.names)
        remaining = iter(arrays)
        for count in self._counts:
            args.append(count)
            if count:
                values = next(remaining)
                if len(values) != n:
                    raise ValueError('need {} values, got {}'.format(n, len(values)))
                args.extend(values)
        return self._struct.pack(*args)


class JointStateView:
    """
    What the drives read of a ``sensor_msgs/JointState``: plain tuples.

    :param sec: header stamp seconds.
    :param nanosec: header stamp nanoseconds.
    :param name: joint names (tuple).
    :param position: positions, rad (tuple).
    :param velocity: velocities, rad/s (tuple).
    :param effort: efforts, N m (tuple).
    """

    __slots__ = ('sec', 'nanosec', 'name', 'position', 'velocity', 'effort')

    def __init__(self, sec: int, nanosec: int, name: tuple[str, ...],
                 position: tuple[float, ...], velocity: tuple[float, ...],
                 effort: tuple[float, ...]) -> None:
        self.sec = sec
        self.nanosec = nanosec
        self.name = name
        self.position = position
        self.velocity = velocity
        self.effort = effort

    @property
    def stamp_s(self) -> float:
        """Return the header stamp in seconds."""
        return self.sec + 1e-9 * self.nanosec


class JointStateDecoder:
    """
    Parses serialised ``sensor_msgs/JointState`` messages into :class:`JointStateView`.

    A stream's joint names rarely change, so the names block of the last message is kept: a
    message whose bytes repeat it gets the same ``name`` tuple (the same object) back without
    parsing the strings again.

    :param max_joints: the most joints (names, values per array) accepted.
    """

    def __init__(self, max_joints: int = MAX_JOINTS) -> None:
        self.max_joints = max_joints
        self._names_block: tuple[str, int, bytes] | None = None
        self._names: tuple[str, ...] = ()

    def decode(self, data: BytesLike) -> JointStateView:
        """
        Return the :class:`JointStateView` of ``data``.

        :raises OversizedMessage: for more than ``max_joints`` joints.
        :raises ValueError: for a malformed message.
        """
        reader = Reader(data)
        sec, nanosec = reader.stamp()
        reader.string()
        start = reader.offset
        limit = self.max_joints
        block = self._names_block
        # Alignment counts from the header, so equal bytes parse alike only from equal starts.
        if (block is not None and reader.end == block[0] and start == block[1]
                and data[start:start + len(block[2])] == block[2]):
            names = self._names
            reader.offset = start + len(block[2])
        else:
            names = tuple(reader.string() for _ in range(reader.count(limit)))
            self._names_block = (reader.end, start, bytes(data[start:reader.offset]))
            self._names = names
        position = reader.doubles(limit)
        velocity = reader.doubles(limit)
        effort = reader.doubles(limit)
        return JointStateView(sec, nanosec, names, position, velocity, effort)
