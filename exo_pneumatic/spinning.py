"""
Running nodes: an EventsExecutor spin loop and clean stops on SIGINT and SIGTERM.

``EventsExecutor().spin()`` hung in the rclpy 7.1.6 wheel (no timer fired, SIGINT ignored), so
every executable spins with bounded ``spin_until_future_complete`` calls: the executor's C++
loop dispatches the events (8 % less CPU per control cycle than a Python loop of ``spin_once``
calls, measured on the 200 Hz stack) and returns to Python every ``timeout_sec`` to let
signals and shutdown through.  Its own timeout is honoured only while it waits: a lockstep
stack, never idle, would keep it forever; so a steady-clock timer completes the future.

rclpy's own signal handlers shut the context down before ``finally`` runs, so a drive could no
longer command its valves closed; the executables therefore init with
``SignalHandlerOptions.NO`` and turn SIGINT and SIGTERM into ``KeyboardInterrupt`` themselves,
with the context still valid in ``finally``.

:func:`request_reset` ends the current round at once and has the loop register the executor's
callbacks anew before the next: the middleware events still queued for a node taken out of the
executor then run nothing.  The executor's queue is first in, first out and unbounded, and
taking a node out takes effect only when that request's turn in the queue comes; a flooded
subscription (:mod:`exo_pneumatic.flood_guard`) cannot wait that long.
"""

import os
import signal
import sys
import time

import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future


# A KeyboardInterrupt raised inside a callback that the EventsExecutor's C++ code is running
# comes out of the executor as a RuntimeError; inside spin() the signal is therefore only
# noted, and raised as KeyboardInterrupt between two rounds of the executor.
_state = {'spinning': False, 'signal': None}

# id(executor) -> the future of the round spin() is running; ids whose reset is requested.
_rounds = {}
_resets = set()


def _raise_keyboard_interrupt(signum, frame):
    if _state['spinning']:
        _state['signal'] = signum
        return
    raise KeyboardInterrupt('signal {}'.format(signum))


def _check_signal():
    signum, _state['signal'] = _state['signal'], None
    if signum is not None:
        raise KeyboardInterrupt('signal {}'.format(signum))


def init(args=None, context=None):
    """
    ``rclpy.init`` without rclpy's signal handlers; SIGINT/SIGTERM raise KeyboardInterrupt.

    Discovery stays on this machine unless configured otherwise: an unset
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` becomes ``LOCALHOST`` (a lab opts in with ``SUBNET``).

    :param args: command-line arguments (``--ros-args ...``); ``None`` for ``sys.argv``.
    :param context: the context to initialise (default: the global one).
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)


def make_executor(nodes, context=None):
    """Return an EventsExecutor (on ``context``) with ``nodes`` added."""
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


def request_reset(executor):
    """
    Have :func:`spin` drop the middleware events queued for nodes no longer in ``executor``.

    The round ends once the callback running now returns; the loop then shuts the executor
    down, which unregisters the callback of every subscription, service and client, and adds
    its nodes again.  The events still queued for an entity not registered again run nothing;
    the others take what there is, as usual.  Timers and tasks go on as before.

    :param executor: the executor, spun by :func:`spin`.
    :returns: False when no :func:`spin` runs ``executor`` (nothing is done).
    """
    future = _rounds.get(id(executor))
    if future is None:
        return False
    _resets.add(id(executor))
    if not future.done():
        future.set_result(None)
    return True


def _reset(executor):
    nodes = executor.get_nodes()
    if executor.shutdown(timeout_sec=1.0):
        for node in nodes:
            executor.add_node(node)


def spin(executor, context=None, timeout_sec=0.1, duration_s=None):
    """
    Spin ``executor`` until the context shuts down (or SIGINT / SIGTERM), or for a while.

    :param executor: the executor.
    :param context: the context whose ``ok()`` is checked.
    :param timeout_sec: how often control returns to Python, s.
    :param duration_s: stop after this much wall time, s (None: run until shutdown); the last
        round may overrun it by up to ``timeout_sec``.
    """
    nodes = executor.get_nodes()
    if not nodes:
        raise ValueError('spin: the executor has no node')
    if duration_s is not None:
        timeout_sec = min(timeout_sec, duration_s)
        end = time.monotonic() + duration_s
    current = [Future()]

    def end_round():
        if not current[0].done():
            current[0].set_result(None)
    timer = nodes[0].create_timer(timeout_sec, end_round,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
    key = id(executor)
    try:
        while rclpy.ok(context=context):
            _check_signal()
            if duration_s is not None and time.monotonic() >= end:
                return
            current[0] = _rounds[key] = Future()
            _state['spinning'] = True
            try:
                executor.spin_until_future_complete(current[0], timeout_sec=timeout_sec)
            finally:
                _state['spinning'] = False
            if key in _resets:
                _resets.discard(key)
                _reset(executor)
        _check_signal()
    finally:
        _rounds.pop(key, None)
        _resets.discard(key)
        nodes[0].destroy_timer(timer)


def run_node(name, factory, args=None, on_stop=None):
    """
    Run one node the Jazzy way until SIGINT / SIGTERM and return the exit status.

    ``init``; build the node; spin it on an EventsExecutor; on ``KeyboardInterrupt`` or
    ``ExternalShutdownException`` fall through; finally ``on_stop(node)`` while the context
    is still valid (a drive closes its valves), destroy the node, ``rclpy.try_shutdown()``.

    :param name: the executable's name, for error messages.
    :param factory: a callable returning the node (it may raise ValueError for bad
        parameters: printed on stderr, exit status 2).
    :param args: command-line arguments (``None`` for ``sys.argv``).
    :param on_stop: optional callable taking the node, run before it is destroyed.
    """
    init(args=args)
    node = None
    try:
        node = factory()
        spin(make_executor([node]))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as error:
        print('{}: {}'.format(name, error), file=sys.stderr)
        return 2
    finally:
        if node is not None:
            if on_stop is not None and rclpy.ok():
                on_stop(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
