"""
Decoding the control loop's raw (``raw=True``) subscriptions, with the middleware as fallback.

The fast decoders of :mod:`exo_pneumatic.cdr` read plain CDR in either byte order; a message
in another encapsulation goes through ``rclpy.serialization`` before it is rejected, so any
conforming publisher is understood.  The work per message is bounded: a message larger than
its type's bound (:data:`exo_pneumatic.cdr.JOINT_STATE_MAX_BYTES`, ...) is rejected on its
length alone, before any parsing, and a plain-CDR message the fast decoder finds malformed or
oversized is rejected as well (the middleware would parse it further only to fail, slower).
"""

from exo_pneumatic.ros import cdr
from exo_pneumatic.ros.cdr import JointStateView
from exo_pneumatic.ros.cdr import OversizedMessage
from exo_pneumatic.ros.cdr import UnknownEncapsulation
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray


class RawDecoder:
    """
    A fast decoder of one message type, with ``rclpy.serialization`` as fallback.

    :param fast: callable bytes -> value, raising :class:`exo_pneumatic.cdr.
        UnknownEncapsulation` for what the fallback may read and ValueError otherwise.
    :param msg_type: the rclpy message class of the topic.
    :param convert: callable message -> the same value ``fast`` returns.
    :param max_bytes: longer messages are rejected unread (:class:`exo_pneumatic.cdr.
        OversizedMessage`), bytes.
    """

    def __init__(self, fast, msg_type, convert, max_bytes):
        self.fast = fast
        self.msg_type = msg_type
        self.convert = convert
        self.max_bytes = max_bytes

    def __call__(self, data):
        """
        Return the value of serialised ``data``.

        :raises exo_pneumatic.cdr.OversizedMessage: for a message beyond the bounds.
        :raises ValueError: naming why, when neither decoder can read it.
        """
        if len(data) > self.max_bytes:
            raise OversizedMessage('{} bytes, more than the {} this type may take'.format(
                len(data), self.max_bytes))
        try:
            return self.fast(data)
        except UnknownEncapsulation as error:
            try:
                msg = deserialize_message(data, self.msg_type)
            except Exception:  # the middleware raises several types, none documented
                raise ValueError(str(error)) from None
            return self.convert(msg)


def _view_of(msg):
    return JointStateView(msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.name),
                          tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


def _pressure_of(msg):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.fluid_pressure, msg.variance)


def _view_of_bounded(msg):
    # The middleware reads any length: the same joint bound as the fast path.
    if len(msg.name) > cdr.MAX_JOINTS:
        raise OversizedMessage('{} joints (at most {})'.format(len(msg.name), cdr.MAX_JOINTS))
    return _view_of(msg)


def joint_state_decoder():
    """Return a :class:`RawDecoder` of ``sensor_msgs/JointState`` to :class:`JointStateView`."""
    return RawDecoder(cdr.JointStateDecoder().decode, JointState, _view_of_bounded,
                      cdr.JOINT_STATE_MAX_BYTES)


decode_fluid_pressure = RawDecoder(cdr.unpack_fluid_pressure, FluidPressure, _pressure_of,
                                   cdr.FLUID_PRESSURE_MAX_BYTES)
"""``sensor_msgs/FluidPressure`` -> ``(sec, nanosec, fluid_pressure Pa, variance Pa^2)``."""

decode_uint8_array = RawDecoder(cdr.unpack_uint8_array, UInt8MultiArray,
                                lambda msg: bytes(msg.data), cdr.VALVE_COMMAND_MAX_BYTES)
"""``std_msgs/UInt8MultiArray`` (a valve command) -> its ``data`` bytes."""


def decode(decoder, data, rejections, what):
    """
    Decode ``data``, or record a rejection and return None.

    :param decoder: a :class:`RawDecoder`.
    :param rejections: the node's :class:`exo_pneumatic.rejections.RejectionLog`.
    :param what: the topic's short name, for the log.
    """
    try:
        return decoder(data)
    except OversizedMessage as error:
        rejections.reject('{}: oversized message'.format(what), str(error))
    except ValueError as error:
        rejections.reject('{}: undecodable message'.format(what), str(error))
    return None
