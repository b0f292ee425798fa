"""
Decoding the control loop's raw (``raw=True``) subscriptions, with the middleware as fallback.

The fast decoders of :mod:`exo_pneumatic.cdr` read plain CDR in either byte order; a message
they cannot read (another encapsulation) goes through ``rclpy.serialization`` before it is
rejected, so any conforming publisher is understood.
"""

from exo_pneumatic.ros import cdr
from exo_pneumatic.ros.cdr import JointStateView
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray


class RawDecoder:
    """
    A fast decoder of one message type, with ``rclpy.serialization`` as fallback.

    :param fast: callable bytes -> value, raising ValueError for what it cannot read.
    :param msg_type: the rclpy message class of the topic.
    :param convert: callable message -> the same value ``fast`` returns.
    """

    def __init__(self, fast, msg_type, convert):
        self.fast = fast
        self.msg_type = msg_type
        self.convert = convert

    def __call__(self, data):
        """
        Return the value of serialised ``data``.

        :raises ValueError: naming why, when neither decoder can read it.
        """
        try:
            return self.fast(data)
        except ValueError as error:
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


def joint_state_decoder():
    """Return a :class:`RawDecoder` of ``sensor_msgs/JointState`` to :class:`JointStateView`."""
    return RawDecoder(cdr.JointStateDecoder().decode, JointState, _view_of)


decode_fluid_pressure = RawDecoder(cdr.unpack_fluid_pressure, FluidPressure, _pressure_of)
"""``sensor_msgs/FluidPressure`` -> ``(sec, nanosec, fluid_pressure Pa, variance Pa^2)``."""

decode_uint8_array = RawDecoder(cdr.unpack_uint8_array, UInt8MultiArray,
                                lambda msg: bytes(msg.data))
"""``std_msgs/UInt8MultiArray`` -> its ``data`` bytes."""


def decode(decoder, data, rejections, what):
    """
    Decode ``data``, or record a rejection and return None.

    :param decoder: a :class:`RawDecoder`.
    :param rejections: the node's :class:`exo_pneumatic.rejections.RejectionLog`.
    :param what: the topic's short name, for the log.
    """
    try:
        return decoder(data)
    except ValueError as error:
        rejections.reject('{}: undecodable message'.format(what), str(error))
        return None
