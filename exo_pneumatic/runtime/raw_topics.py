"""
Decoding the control loop's raw (``raw=True``) subscriptions, with the middleware as fallback.

The fast decoders of :mod:`exo_pneumatic.wire.cdr` read plain CDR in either byte order; a message
in another encapsulation goes through ``rclpy.serialization`` before it is rejected, so any
conforming publisher is understood.  The work per message is bounded: a message larger than
its type's bound (:data:`exo_pneumatic.wire.cdr.JOINT_STATE_MAX_BYTES`, ...) is rejected on its
length alone, before any parsing, and a plain-CDR message the fast decoder finds malformed or
oversized is rejected as well (the middleware would parse it further only to fail, slower).
"""

from __future__ import annotations

from collections.abc import Callable
import math
from typing import Any
from typing import Generic
from typing import TYPE_CHECKING
from typing import TypeAlias
from typing import TypeVar

from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import topics
from exo_pneumatic.wire.cdr import JointStateView
from exo_pneumatic.wire.cdr import OversizedMessage
from exo_pneumatic.wire.cdr import UnknownEncapsulation
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray

if TYPE_CHECKING:  # the annotations only
    from exo_pneumatic.runtime.rejections import RejectionLog

Value = TypeVar('Value')
"""What a :class:`RawDecoder` makes of a message."""

ValveStates: TypeAlias = dict[str, tuple[tuple[int, float], tuple[int, float]]]
"""``{joint: ((code_a, dwell_a_s), (code_b, dwell_b_s))}``: see :func:`valve_states_of`."""


class RawDecoder(Generic[Value]):
    """
    A fast decoder of one message type, with ``rclpy.serialization`` as fallback.

    :param fast: callable bytes -> value, raising
        :class:`exo_pneumatic.wire.cdr.UnknownEncapsulation` for what the fallback may read and
        ValueError otherwise.
    :param msg_type: the rclpy message class of the topic.
    :param convert: callable message -> the same value ``fast`` returns.
    :param max_bytes: longer messages are rejected unread
        (:class:`exo_pneumatic.wire.cdr.OversizedMessage`), bytes.
    """

    def __init__(self, fast: Callable[[bytes], Value], msg_type: Any,
                 convert: Callable[[Any], Value], max_bytes: int) -> None:
        self.fast = fast
        self.msg_type = msg_type
        self.convert = convert
        self.max_bytes = max_bytes

    def __call__(self, data: bytes) -> Value:
        """
        Return the value of serialised ``data``.

        :raises exo_pneumatic.wire.cdr.OversizedMessage: for a message beyond the bounds.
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


def _view_of(msg: JointState) -> JointStateView:
    return JointStateView(msg.header.stamp.sec, msg.header.stamp.nanosec, tuple(msg.name),
                          tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


def _pressure_of(msg: FluidPressure) -> tuple[int, int, float, float]:
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.fluid_pressure, msg.variance)


def _view_of_bounded(msg: JointState) -> JointStateView:
    # The middleware reads any length: the same joint bound as the fast path.
    if len(msg.name) > cdr.MAX_JOINTS:
        raise OversizedMessage('{} joints (at most {})'.format(len(msg.name), cdr.MAX_JOINTS))
    return _view_of(msg)


def joint_state_decoder() -> RawDecoder[JointStateView]:
    """Return a :class:`RawDecoder` of ``sensor_msgs/JointState`` to :class:`JointStateView`."""
    return RawDecoder(cdr.JointStateDecoder().decode, JointState, _view_of_bounded,
                      cdr.JOINT_STATE_MAX_BYTES)


def valve_states_of(view: JointStateView) -> ValveStates:
    """
    Return what a :data:`~exo_pneumatic.wire.topics.VALVE_STATES` message says, by joint.

    :param view: the message's :class:`JointStateView`.
    :returns: ``{joint: ((code_a, dwell_a_s), (code_b, dwell_b_s))}``: the valve code each
        line's drivers apply (0-3) and for how long they have, s, at the message's stamp.
    :raises ValueError: for names other than ``<joint>/line_a|b`` pairs, codes other than
        0-3, or a dwell that is negative or not finite.
    """
    count = len(view.name)
    if len(view.position) != count or len(view.velocity) != count:
        raise ValueError('valve states need one position (code) and one velocity (dwell) per '
                         'name: {} names, {} positions, {} velocities'.format(
                             count, len(view.position), len(view.velocity)))
    lines: dict[tuple[str, str], tuple[int, float]] = {}
    for name, code, dwell in zip(view.name, view.position, view.velocity):
        joint, _, line = name.rpartition('/line_')
        if not joint or line not in ('a', 'b') or topics.valve_state_name(joint, line) != name:
            raise ValueError('valve state name {!r} is not <joint>/line_a or /line_b'.format(
                name))
        if code not in (0.0, 1.0, 2.0, 3.0):
            raise ValueError('valve state {}: code {!r} is not 0-3'.format(name, code))
        if not (math.isfinite(dwell) and dwell >= 0.0):
            raise ValueError('valve state {}: dwell {!r} s is not finite and >= 0'.format(
                name, dwell))
        if (joint, line) in lines:
            raise ValueError('valve state {} given twice'.format(name))
        lines[joint, line] = (int(code), dwell)
    states: ValveStates = {}
    for (joint, line), value in lines.items():
        other = (joint, 'b' if line == 'a' else 'a')
        if other not in lines:
            raise ValueError('valve state of {} has line {} without line {}'.format(
                joint, line, other[1]))
        states[joint] = (lines[joint, 'a'], lines[joint, 'b'])
    return states


def _stamped_valve_states(view: JointStateView) -> tuple[int, int, ValveStates]:
    return view.sec, view.nanosec, valve_states_of(view)


def valve_state_decoder() -> RawDecoder[tuple[int, int, ValveStates]]:
    """
    Return a :class:`RawDecoder` of :data:`~exo_pneumatic.wire.topics.VALVE_STATES`.

    Its value is ``(sec, nanosec, states)``: the header stamp and :func:`valve_states_of` the
    message (a malformed message raises ValueError).
    """
    fast = cdr.JointStateDecoder()
    return RawDecoder(lambda data: _stamped_valve_states(fast.decode(data)), JointState,
                      lambda msg: _stamped_valve_states(_view_of_bounded(msg)),
                      cdr.JOINT_STATE_MAX_BYTES)


decode_fluid_pressure = RawDecoder(cdr.unpack_fluid_pressure, FluidPressure, _pressure_of,
                                   cdr.FLUID_PRESSURE_MAX_BYTES)
"""``sensor_msgs/FluidPressure`` -> ``(sec, nanosec, fluid_pressure Pa, variance Pa^2)``."""

decode_uint8_array = RawDecoder(cdr.unpack_uint8_array, UInt8MultiArray,
                                lambda msg: bytes(msg.data), cdr.VALVE_COMMAND_MAX_BYTES)
"""``std_msgs/UInt8MultiArray`` (a valve command) -> its ``data`` bytes."""


def decode(decoder: RawDecoder[Value], data: bytes, rejections: RejectionLog,
           what: str) -> Value | None:
    """
    Decode ``data``, or record a rejection and return None.

    :param decoder: a :class:`RawDecoder`.
    :param rejections: the node's :class:`exo_pneumatic.runtime.rejections.RejectionLog`.
    :param what: the topic's short name, for the log.
    """
    try:
        return decoder(data)
    except OversizedMessage as error:
        rejections.reject('{}: oversized message'.format(what), str(error))
    except ValueError as error:
        rejections.reject('{}: undecodable message'.format(what), str(error))
    return None
