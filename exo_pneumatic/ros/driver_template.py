"""
``driver_template``: a hardware driver that keeps the contract; a lab writes only its I/O.

The driver publishes ``/joint_states``, both line pressures of every joint and the echo of the
applied valves (``/exo/valve_states``) at ``rate_hz``, and takes the drives' valve commands,
with the names, types and QoS of :mod:`exo_pneumatic.wire.contract` (docs/hardware.md).  It
keeps the contract's obligations itself, whatever the boards are:

* both valves of every joint closed at start, before anything is published;
* a joint whose last valve command is older than ``valve_timeout_s`` (0.1 s) closed, and one
  in a pulse (a valve that moves its line) after ``open_valve_timeout_s`` (0.02 s: the drives
  renew such a command every cycle), checked every cycle; a malformed command (not two codes
  0-3) closes that joint at once;
* both valves of every joint closed at exit (Ctrl-C, SIGTERM, an error of the boards);
* one stamp per cycle, from the monotonic clock (wall time at the start plus the monotonic
  time since), so stamps never run back even when the system clock is set back;
* pressures passed on in Pa absolute as the boards read them: a reading outside
  [0, 2 MPa] is logged, and the drives hold on it.

What talks to the boards is a :class:`DriverIO`: read the encoders, read the pressures, set
the valves of a joint.  A lab subclasses it and names its class in the read-only parameter
``io_class`` (``module:Class``, importable on the ``PYTHONPATH``); the default is
:class:`exo_pneumatic.ros.simulated_board.SimulatedBoard`, the package's plant behind the same
interface, so the template runs as it is::

    ros2 run exo_pneumatic driver_template
    ros2 run exo_pneumatic driver_template --ros-args -p io_class:=lab_boards:LabBoards
    ros2 run exo_pneumatic bringup --no-plant        # the drives against it

Run on wall time (no ``use_sim_time``); the drives judge staleness on arrival.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
import functools
import importlib
import math
import time
from typing import Any

from exo_pneumatic.model.geometry import P_ATM_PA
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import watchdog_closes
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import raw_topics
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure
from sensor_msgs.msg import JointState

DEFAULT_IO_CLASS = 'exo_pneumatic.ros.simulated_board:SimulatedBoard'
"""The I/O the template runs on unless ``io_class`` names another."""


class DriverIO(abc.ABC):
    """
    The boards of a lab: what a driver reads and sets, in SI units, joint by joint.

    A subclass implements the three abstract methods (and :meth:`close` if its boards need
    it); every list is in the order of ``joints``.  The driver calls them from one thread,
    once per cycle for the reads.

    :param joints: the joints the boards serve, e.g. ``('right_j1', ..., 'right_j6')``.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(joints)

    @abc.abstractmethod
    def read_encoders(self) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        """
        Return ``(positions rad, velocities rad/s, efforts N m)`` of every joint.

        The efforts are the pneumatic torque if the boards know it; an empty sequence if not.
        """

    @abc.abstractmethod
    def read_pressures(self) -> tuple[Sequence[float], Sequence[float]]:
        """Return ``(line a, line b)``: every joint's line pressures, Pa absolute."""

    @abc.abstractmethod
    def set_valves(self, joint: int, code_a: int, code_b: int) -> None:
        """
        Apply the valve codes of one joint's two lines now.

        :param joint: the joint's index in ``joints``.
        :param code_a: line a: 0 closed, 1 supply, 2 vacuum, 3 atmosphere.
        :param code_b: line b, the same codes.
        """

    def pressure_variance_pa2(self) -> float:
        """Return the variance of a pressure reading, Pa^2 (0: unknown)."""
        return 0.0

    def close(self) -> None:
        """Release the boards (the driver has closed every valve before)."""


def load_io_class(spec: str) -> type[DriverIO]:
    """
    Return the :class:`DriverIO` subclass ``spec`` names (``package.module:Class``).

    :raises ValueError: when it cannot be imported or is not a :class:`DriverIO`.
    """
    module_name, _, class_name = spec.partition(':')
    try:
        value = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError) as error:
        raise ValueError('io_class {!r}: {}'.format(spec, error)) from None
    if not (isinstance(value, type) and issubclass(value, DriverIO)):
        raise ValueError('io_class {!r} is not a DriverIO subclass'.format(spec))
    return value


class DriverTemplate(Node):
    """
    The hardware driver: the contract's topics and obligations over a :class:`DriverIO`.

    :param node_name: node name.
    :param io: the boards (default: the class of the ``io_class`` parameter, built with the
        joints of ``joint_names``).
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: for unknown joints or an ``io_class`` that cannot be loaded.
    """

    def __init__(self, node_name: str = 'driver_template', io: DriverIO | None = None,
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        names = declare(self, 'joint_names', list(JOINT_NAMES) if io is None else list(io.joints),
                        'joints the boards serve', read_only=True)
        for name in names:
            validate_joint_name(name)
        if not names or len(set(names)) != len(names):
            raise ValueError('joint_names must be non-empty and unique, got {}'.format(names))
        self.joint_names = tuple(names)
        self.rate_hz = declare(self, 'rate_hz', contract.NOMINAL_RATE_HZ,
                               'publication rate of the measurements, Hz', 50.0, 2000.0,
                               read_only=True)
        self.valve_timeout_s = declare(
            self, 'valve_timeout_s', contract.VALVE_TIMEOUT_S,
            'close a joint whose last valve command is older, s', 0.001,
            contract.VALVE_TIMEOUT_S, read_only=True)
        self.open_valve_timeout_s = declare(
            self, 'open_valve_timeout_s', contract.OPEN_VALVE_TIMEOUT_S,
            'close a joint in a pulse whose last valve command is older, s', 0.001,
            contract.OPEN_VALVE_TIMEOUT_S, read_only=True)
        self.publish_valve_state = declare(
            self, 'publish_valve_state', True,
            'publish {} (the codes applied and for how long)'.format(topics.VALVE_STATES),
            read_only=True)
        io_class = declare(self, 'io_class', DEFAULT_IO_CLASS,
                           'the DriverIO subclass of the boards, module:Class', read_only=True)
        self.io = io if io is not None else load_io_class(io_class)(self.joint_names)
        if self.io.joints != self.joint_names:
            raise ValueError('the I/O serves {}, joint_names is {}'.format(
                list(self.io.joints), list(self.joint_names)))
        self.rejections = RejectionLog(self.get_logger().warning)
        n = len(self.joint_names)
        self.applied = [(CLOSED, CLOSED)] * n
        self.last_pressures_pa = [(P_ATM_PA, P_ATM_PA)] * n
        """The lines' last readings, Pa (the open-valve watchdog judges a pulse on them)."""
        """The codes each joint's valves apply now, ``(line a, line b)``."""
        self.applied_since = [time.monotonic()] * n
        self.last_command = [-math.inf] * n
        """When each joint's last valid valve command arrived, monotonic s."""
        self.watchdog_closures = 0
        self.cycles = 0
        self.close_all_valves()  # the contract: closed at start, before anything else

        # Stamps: wall time at the start plus the monotonic time since, never back.
        self._stamp_origin_ns = self.get_clock().now().nanoseconds - time.monotonic_ns()
        self._last_stamp_ns = 0
        self.joint_states_publisher = endpoints.publisher(self, contract.JOINT_STATES)
        self.pressure_publishers = [
            (endpoints.publisher(self, contract.PRESSURE_A, joint=name),
             endpoints.publisher(self, contract.PRESSURE_B, joint=name))
            for name in self.joint_names]
        self.valve_states_publisher = (endpoints.publisher(self, contract.VALVE_STATES)
                                       if self.publish_valve_state else None)
        for i, name in enumerate(self.joint_names):
            endpoints.subscription(self, contract.VALVES,
                                   functools.partial(self.on_valves, i), joint=name,
                                   raw=True)
        self.timer = self.create_timer(1.0 / self.rate_hz, self.cycle)

    # -- the valves ------------------------------------------------------------------------

    def apply(self, joint: int, code_a: int, code_b: int) -> None:
        """Set one joint's valves through the I/O and note what is applied since when."""
        self.io.set_valves(joint, code_a, code_b)
        if self.applied[joint] != (code_a, code_b):
            self.applied[joint] = (code_a, code_b)
            self.applied_since[joint] = time.monotonic()

    def close_all_valves(self) -> None:
        """Close both valves of every joint (the safe state: the trapped air holds the arm)."""
        for i in range(len(self.joint_names)):
            self.apply(i, CLOSED, CLOSED)

    def on_valves(self, joint: int, data: bytes) -> None:
        """
        Take one joint's valve command (the raw ``valves`` message): apply it, or close.

        :param joint: the joint's index in ``joint_names``.
        :param data: the serialized message; anything but two codes 0-3 closes the joint.
        """
        codes = raw_topics.decode(raw_topics.decode_uint8_array, data, self.rejections,
                                  '{} valves'.format(self.joint_names[joint]))
        if codes is None or len(codes) != 2 or any(
                code not in contract.VALVE_CODES for code in codes):
            self.rejections.reject('valves: need [line_a, line_b] codes 0-3',
                                   None if codes is None else list(codes))
            self.apply(joint, CLOSED, CLOSED)
            return
        self.last_command[joint] = time.monotonic()
        self.apply(joint, codes[0], codes[1])

    def check_watchdog(self, now_s: float) -> None:
        """
        Close every joint whose last command is older than ``valve_timeout_s``.

        And every joint in a pulse (a valve that moves its line, on the last pressures read:
        ``moves_line``) whose last command is older than ``open_valve_timeout_s``: the drives
        renew such a command every cycle, so a lost link ends a pulse within a few cycles.
        """
        for i, sent in enumerate(self.last_command):
            codes = self.applied[i]
            if codes == (CLOSED, CLOSED):
                continue
            if watchdog_closes(now_s - sent, codes, self.last_pressures_pa[i], P_ATM_PA,
                               self.valve_timeout_s, self.open_valve_timeout_s):
                self.apply(i, CLOSED, CLOSED)
                self.watchdog_closures += 1

    # -- the cycle -------------------------------------------------------------------------

    def next_stamp_ns(self) -> int:
        """Return this cycle's stamp, ns: monotonic, later than the last one."""
        stamp = max(self._stamp_origin_ns + time.monotonic_ns(), self._last_stamp_ns + 1)
        self._last_stamp_ns = stamp
        return stamp

    def cycle(self) -> None:
        """Check the watchdog, read the boards, publish the pressures, echo, joint states."""
        now_s = time.monotonic()
        self.check_watchdog(now_s)
        try:
            positions, velocities, efforts = self.io.read_encoders()
            line_a, line_b = self.io.read_pressures()
            self.last_pressures_pa = [(float(a), float(b)) for a, b in zip(line_a, line_b)]
        except Exception as error:  # a board failed: the safe state, the drives go stale
            self.rejections.reject('boards: read failed, valves closed', repr(error))
            self.close_all_valves()
            return
        stamp_ns = self.next_stamp_ns()
        stamp = JointState().header.stamp
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        variance = self.io.pressure_variance_pa2()
        low, high = contract.PRESSURE_RANGE_PA
        for (pub_a, pub_b), value_a, value_b in zip(self.pressure_publishers, line_a, line_b):
            for publisher, value in ((pub_a, value_a), (pub_b, value_b)):
                if not low <= value <= high:  # NaN too: passed on, the drive holds
                    self.rejections.reject('pressure outside [0, 2 MPa] Pa', repr(value))
                msg = FluidPressure(fluid_pressure=float(value), variance=variance)
                msg.header.stamp = stamp
                publisher.publish(msg)
        if self.valve_states_publisher is not None:
            echo = JointState()
            echo.header.stamp = stamp
            for name, codes, since in zip(self.joint_names, self.applied, self.applied_since):
                for line, code in zip('ab', codes):
                    echo.name.append(topics.valve_state_name(name, line))
                    echo.position.append(float(code))
                    echo.velocity.append(max(now_s - since, 0.0))
            self.valve_states_publisher.publish(echo)
        msg = JointState(name=list(self.joint_names), position=[float(v) for v in positions],
                         velocity=[float(v) for v in velocities],
                         effort=[float(v) for v in efforts])
        msg.header.stamp = stamp
        self.joint_states_publisher.publish(msg)
        self.cycles += 1

    def destroy_node(self) -> None:
        """Close every valve, release the boards, then destroy the node."""
        if hasattr(self, 'io'):
            try:
                self.close_all_valves()
            finally:
                self.io.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the driver (``ros2 run exo_pneumatic driver_template``) until a stop signal."""
    return spinning.run_node(
        'driver_template', DriverTemplate, args=args,
        on_stop=lambda node: node.close_all_valves(),
        description='A hardware driver that keeps the topic contract (docs/hardware.md) over '
                    'a DriverIO class of the lab (parameter io_class; default: the simulated '
                    'board): publishes /joint_states, the line pressures and the valve echo, '
                    'takes the valve commands, closes a joint whose command is older than '
                    'valve_timeout_s, and every valve at start and exit.',
        example='ros2 run exo_pneumatic driver_template --ros-args -p '
                'io_class:=lab_boards:LabBoards')
