"""
A raw subscription that a flood of messages cannot turn into a backlog of the executor.

rclpy's ``EventsExecutor`` queues one event for every message the middleware announces, in one
first-in first-out queue shared by every timer and subscription of the process, whatever the
subscription's QoS depth (keep-last-1 bounds the messages kept, not the events queued); each
event, when its turn comes, tries to take as many messages as the middleware announced with
it.  Under a flood from two writers or more (the plant and the flooder) rmw_fastrtps announces
counts far above the one message a keep-last-1 reader holds, and the executor spends its time
in failed takes: the queue grows faster than it drains, every timer of the process waits
behind it, it outlives the flood by much more than the flood lasted, and the memory it took
stays with the process.

:class:`GuardedSubscription` puts the subscription on a companion node of its own, which it
adds to the owner's executor once the owner spins.  Every :data:`WINDOW` messages it sends a
probe task through the executor's queue.  A probe that is still queued when
:data:`FLOOD_MESSAGES` more of the subscription's messages have been dispatched was queued
behind them: the messages arrive faster than the executor dispatches them, a backlog is
building.  The guard then pauses the subscription: it takes the companion node out of the
executor, destroys the subscription, and has the spin loop drop the events still queued for it
(:func:`exo_pneumatic.runtime.spinning.request_reset`; under another loop they run out, their
messages dropped, which takes as long as they took to queue).  After ``pause_s`` (steady clock) it
subscribes again, with a new reader (a flooded reader's count of unread messages, which the
executor's events rely on, stays inflated).  Meanwhile the owner sees no message: a drive holds
(its watchdog) until the flood has ended.  A second after the last pause or rejected message,
the memory freed meanwhile is given back to the system (:func:`release_memory`).

Normal traffic has few messages ahead of a probe: a stalled process queues one event per
message it missed, but the first takes the newest message and the others find none, so no
callback runs for them.  Over UDP (a lab's two PCs) a busy process does see one message per
datagram while a probe waits behind other events, at the topic's own rate; so the messages
ahead must also have come at :data:`FLOOD_MIN_RATE_HZ` or faster (a flood from another writer
comes at tens of kHz), and a lockstep stack running as fast as it can does not trip it.  Per
message the guard costs a counter; per :data:`WINDOW` messages a task.
"""

from collections.abc import Callable
import ctypes
import time
from typing import Any

from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.rejections import RejectionLog
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Timer

WINDOW = 32
"""Messages between two probes."""

FLOOD_MESSAGES = 16
"""Messages dispatched ahead of a probe that make a flood ..."""

FLOOD_MIN_RATE_HZ = 1000.0
"""... when they came at least this fast (five times the control rate), Hz."""

PAUSE_S = 0.25
"""Default time a flooded subscription stays out of the executor, s (steady clock)."""

QUIET_S = 1.0
"""Memory freed during a flood is given back after this long without a pause or a rejected
message on the topic, s (steady clock)."""


def without_events() -> SubscriptionEventCallbacks:
    """
    Return event callbacks that create no event handler, not even rclpy's default ones.

    For a subscription destroyed while the EventsExecutor runs: destroying an entity with
    event handlers then can crash the process (an open rclpy bug, 'EventsExecutor segmentation
    faults due to pub/sub destruction with event_callbacks'; seen here under a flood whose
    subscription was paused and made anew).  Its graph checks are polled instead of following
    matched events.
    """
    return SubscriptionEventCallbacks(use_default_callbacks=False)


def release_memory() -> bool:
    """
    Give the memory freed since the flood back to the system (glibc only; else nothing).

    The events of a flood, the buffers of its messages and the readers created and destroyed
    meanwhile were allocated partly by the middleware's threads, in glibc arenas of their own,
    which glibc does not shrink by itself.

    :returns: True when memory was given back.
    """
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (AttributeError, OSError):
        return False
    return bool(trim(0))


class GuardedSubscription:
    """
    A raw (``raw=True``) subscription of ``owner``'s that pauses itself while it floods.

    :param owner: the node the subscription serves; its executor runs the companion node,
        its timers start and resume the subscription.
    :param msg_type: the message class of the topic.
    :param topic: the topic.
    :param callback: callable taking the serialised message (bytes).
    :param qos: the subscription's QoS profile.
    :param rejections: the owner's :class:`exo_pneumatic.runtime.rejections.RejectionLog` (a
        pause is logged as a rejection, rate-limited).
    :param what: the topic's short name, for the log.
    :param pause_s: time out of the executor, s.
    """

    def __init__(self, owner: Node, msg_type: type[Any], topic: str,
                 callback: Callable[[bytes], None], qos: QoSProfile, rejections: RejectionLog,
                 what: str, pause_s: float = PAUSE_S) -> None:
        self.owner = owner
        self.callback = callback
        self.rejections = rejections
        self.what = what
        self.pause_s = pause_s
        self.pauses = 0
        self.probes = 0
        self.paused = False
        self._executor: Executor | None = None
        self._count = 0
        self._next_check = WINDOW
        # (probe id, messages counted when it was sent, monotonic s), while one waits
        self._probe: tuple[int, int, float] | None = None
        self._prefix = what + ':'
        self._rejected = 0
        self._untrimmed = False
        self._quiet_timer: Timer | None = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._subscribe = (msg_type, topic, qos)
        self.node = Node(
            '{}_{}'.format(owner.get_name(), topic.strip('/').replace('/', '_')),
            namespace=owner.get_namespace(), context=owner.context, enable_rosout=False,
            start_parameter_services=False,
            parameter_overrides=[Parameter('start_type_description_service', value=False)])
        # The executor holds a borrowed reference to the callback while it runs it: both
        # callbacks stay referenced here, so that swapping them inside a callback frees neither.
        self._callbacks: tuple[Callable[[bytes], None], Callable[[bytes], None]] = (
            self._on_message, self._drop)
        self.subscription: Subscription | None = None
        self._create_subscription()
        self._timer: Timer | None = owner.create_timer(0.001, self._attach, clock=self._steady)

    @property
    def attached(self) -> bool:
        """Return True while the companion node is in the owner's executor."""
        return self._executor is not None and self.node in self._executor.get_nodes()

    def _create_subscription(self) -> None:
        msg_type, topic, qos = self._subscribe
        self.subscription = self.node.create_subscription(
            msg_type, topic, self._callbacks[0], qos, raw=True,
            event_callbacks=without_events())

    def _on_message(self, data: bytes) -> None:
        self._count += 1
        if self._count >= self._next_check and self._check():
            return
        self.callback(data)

    def _check(self) -> bool:
        """Send or judge a probe; return True when the message must be dropped (paused)."""
        if self.paused:
            return True
        probe = self._probe
        if probe is None:
            self._send_probe()
            return False
        ahead = self._count - probe[1]
        if ahead < FLOOD_MESSAGES:
            return False
        waited_s = time.monotonic() - probe[2]
        if ahead < FLOOD_MIN_RATE_HZ * waited_s:
            # A late executor at the topic's own rate (a busy process; over UDP the reader
            # gets each datagram's message as it comes): no flood, and a pause would only
            # hold the drives.  Judged again FLOOD_MESSAGES messages on.
            self._next_check = self._count + FLOOD_MESSAGES
            return False
        self.pause('{} messages dispatched while a probe waited {:.3f} s in the executor'.format(
            ahead, waited_s))
        return True

    def _send_probe(self) -> None:
        assert self._executor is not None  # probes run only while attached
        self.probes += 1
        self._probe = (self.probes, self._count, time.monotonic())
        self._next_check = self._count + FLOOD_MESSAGES
        self._executor.create_task(self._on_probe, self.probes)

    def _on_probe(self, probe_id: int) -> None:
        if self._probe is not None and self._probe[0] == probe_id:
            self._probe = None
            self._next_check = self._count + WINDOW

    def _on_quiet_check(self) -> None:
        # Memory is given back after a second without a pause or a rejected message.
        rejected = sum(n for cause, n in self.rejections.counts.items()
                       if cause.startswith(self._prefix))
        if rejected != self._rejected or self.paused:
            self._rejected = rejected
            self._untrimmed = True
        elif self._untrimmed:
            self._untrimmed = False
            release_memory()

    def _drop(self, data: bytes) -> None:
        pass

    def pause(self, reason: str) -> None:
        """
        Take the subscription out of the executor for ``pause_s``.

        :param reason: why, for the log.
        """
        if self.paused or self._executor is None:
            return
        assert self.subscription is not None  # made at construction and on every resume
        self.paused = True
        self.pauses += 1
        self._probe = None
        # The executor may go on calling this callback for the messages it announced already.
        self._next_check = 0
        # Events queued before the executor takes the node out may still run: drop their messages.
        self.subscription.callback = self._callbacks[1]
        self._executor.remove_node(self.node)
        self.node.destroy_subscription(self.subscription)
        spinning.request_reset(self._executor)
        self._destroy_timer()
        self._timer = self.owner.create_timer(self.pause_s, self._resume, clock=self._steady)
        self.rejections.reject('{}: flood, subscription paused'.format(self.what),
                               '{}; back in {:g} s'.format(reason, self.pause_s))

    def _attach(self) -> None:
        self._destroy_timer()
        self._executor = self.owner.executor
        if self._executor is not None:
            self._executor.add_node(self.node)
            self._quiet_timer = self.owner.create_timer(QUIET_S, self._on_quiet_check,
                                                        clock=self._steady)

    def _resume(self) -> None:
        assert self._executor is not None  # a pause needs the executor
        self._destroy_timer()
        self._create_subscription()
        self.paused = False
        self._next_check = self._count + WINDOW
        self._executor.add_node(self.node)

    def _destroy_timer(self) -> None:
        if self._timer is not None:
            self.owner.destroy_timer(self._timer)
            self._timer = None

    def destroy(self) -> None:
        """Take the companion node out of the executor and destroy it (before the owner)."""
        self._destroy_timer()
        if self._quiet_timer is not None:
            self.owner.destroy_timer(self._quiet_timer)
            self._quiet_timer = None
        if self._executor is not None:
            self._executor.remove_node(self.node)
            self._executor = None
        self.node.destroy_node()
