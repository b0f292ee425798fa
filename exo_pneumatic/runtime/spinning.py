"""
Running nodes: an EventsExecutor spin loop and clean stops on SIGINT, SIGTERM and SIGHUP.

``EventsExecutor().spin()`` hung in the rclpy 7.1.6 wheel (no timer fired, SIGINT ignored), so
every executable spins with bounded ``spin_until_future_complete`` calls: the executor's C++
loop dispatches the events (8 % less CPU per control cycle than a Python loop of ``spin_once``
calls, measured on the 200 Hz stack) and returns to Python every ``timeout_sec`` to let
signals and shutdown through.  Its own timeout is honoured only while it waits: a lockstep
stack, never idle, would keep it forever; so a steady-clock timer completes the future.

rclpy's own signal handlers shut the context down before ``finally`` runs, so a drive could no
longer command its valves closed; the executables therefore init with
``SignalHandlerOptions.NO`` and note SIGINT, SIGTERM and SIGHUP (the terminal closed)
themselves: the spin loop (and the stack's own loops) turn the first into a
``KeyboardInterrupt`` between two rounds, with the context still valid in ``finally``; any
further signal is only noted, so that a second Ctrl-C cannot interrupt the drives while they
send their closed valves, nor the recorder while it finalises its bag.  Every executable that
runs nodes (the nodes, ``bringup``, ``session``, ``record``) stops through this one module.

:func:`request_reset` ends the current round at once and has the loop register the executor's
callbacks anew before the next: the middleware events still queued for a node taken out of the
executor then run nothing.  The executor's queue is first in, first out and unbounded, and
taking a node out takes effect only when that request's turn in the queue comes; a flooded
subscription (:mod:`exo_pneumatic.runtime.flood_guard`) cannot wait that long.
"""

from collections.abc import Callable
from collections.abc import Iterable
import os
import signal
import sys
import time
from types import FrameType
from typing import Any
from typing import TypedDict
from typing import TypeVar

from exo_pneumatic.runtime import node_help
import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None
"""What ``signal.signal`` takes and returns."""

# signal: the first stop signal received; count: the stop signals received; raised:
# check_stop() has raised its KeyboardInterrupt; exit: the status request_exit() asked for.
_StopState = TypedDict('_StopState', {'signal': int | None, 'count': int, 'raised': bool,
                                      'exit': int | None})


# A signal handler never raises: a KeyboardInterrupt raised inside a callback that the
# EventsExecutor's C++ code is running comes out of the executor as a RuntimeError, and one
# raised in the middle of a bag write would leave a file without its summary.  The handler
# notes the signal; check_stop() (between two rounds of spin(), and in the stack's own loops)
# raises KeyboardInterrupt once.
_state: _StopState = {'signal': None, 'count': 0, 'raised': False, 'exit': None}

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals that stop an executable cleanly."""

# id(executor) -> the future of the round spin() is running; ids whose reset is requested.
_rounds: dict[int, Future] = {}
_resets: set[int] = set()


def _note_signal(signum: int, frame: FrameType | None) -> None:
    _state['count'] += 1
    if _state['signal'] is None:
        _state['signal'] = signum
    elif _state['count'] == 2:
        try:  # os.write: a print() here could re-enter a print the signal interrupted
            os.write(2, b'stopping: the safe stop runs to its end, further signals are '
                        b'ignored\n')
        except OSError:  # the terminal is gone (SIGHUP)
            pass


def check_stop() -> None:
    """Raise KeyboardInterrupt, once, if a stop signal has been received."""
    if _state['signal'] is not None and not _state['raised']:
        _state['raised'] = True
        raise KeyboardInterrupt('signal {}'.format(_state['signal']))


def request_exit(status: int) -> None:
    """
    Make :func:`spin` return after its current round, and :func:`run_node` return ``status``.

    For a node that finds it must not run on (another authority appeared): the executable then
    stops as on a signal, through its ``finally``.
    """
    _state['exit'] = int(status)


def take_exit_request() -> int | None:
    """Return the status of :func:`request_exit` (None: none) and clear it."""
    status, _state['exit'] = _state['exit'], None
    return status


def ignore_stop_signals() -> None:
    """
    Ignore stop signals from now on (the stop is done, the process is exiting).

    The interpreter's exit resets Python-level handlers to the default action (death by the
    signal) but leaves ``SIG_IGN`` alone: a late Ctrl-C then cannot turn a clean exit into a
    killed status.
    """
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def shut_down() -> None:
    """End a main: ``rclpy.try_shutdown()``, then ignore stop signals after one was received."""
    rclpy.try_shutdown()
    if stopping():
        ignore_stop_signals()


def stopping() -> bool:
    """Return True once a stop signal has been received (later signals are only noted)."""
    return _state['signal'] is not None


def install_stop_handlers() -> dict[int, Handler]:
    """
    Note SIGINT, SIGTERM and SIGHUP from now on (see :func:`check_stop`).

    :returns: the previous handlers, ``{signum: handler}``, for :func:`restore_handlers`.
    """
    _state.update({'signal': None, 'count': 0, 'raised': False})
    return {signum: signal.signal(signum, _note_signal) for signum in STOP_SIGNALS}


def restore_handlers(previous: dict[int, Handler]) -> None:
    """Give back the handlers :func:`install_stop_handlers` returned."""
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def init(args: list[str] | None = None,
         context: Context | None = None) -> dict[int, Handler]:
    """
    ``rclpy.init`` without rclpy's signal handlers; stop signals are noted (:func:`check_stop`).

    Discovery stays on this machine unless configured otherwise: an unset
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` becomes ``LOCALHOST`` (a lab opts in with ``SUBNET``).

    :param args: command-line arguments (``--ros-args ...``); ``None`` for ``sys.argv``.
    :param context: the context to initialise (default: the global one).
    :returns: the previous signal handlers (:func:`restore_handlers`).
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    previous = install_stop_handlers()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    return previous


def make_executor(nodes: Iterable[Node], context: Context | None = None) -> Executor:
    """Return an EventsExecutor (on ``context``) with ``nodes`` added."""
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


def request_reset(executor: Executor) -> bool:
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


def _reset(executor: Executor) -> None:
    nodes = executor.get_nodes()
    if executor.shutdown(timeout_sec=1.0):
        for node in nodes:
            executor.add_node(node)


def spin(executor: Executor, context: Context | None = None, timeout_sec: float = 0.1,
         duration_s: float | None = None) -> None:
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

    def end_round() -> None:
        if not current[0].done():
            current[0].set_result(None)
    timer = nodes[0].create_timer(timeout_sec, end_round,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
    key = id(executor)
    try:
        while rclpy.ok(context=context):
            check_stop()
            if _state['exit'] is not None:
                return
            if duration_s is not None and time.monotonic() >= end:
                return
            current[0] = _rounds[key] = Future()
            executor.spin_until_future_complete(current[0], timeout_sec=timeout_sec)
            if key in _resets:
                _resets.discard(key)
                _reset(executor)
        check_stop()
    finally:
        _rounds.pop(key, None)
        _resets.discard(key)
        nodes[0].destroy_timer(timer)


NodeT = TypeVar('NodeT', bound=Node)


def run_node(name: str, factory: Callable[[], NodeT], args: list[str] | None = None,
             on_stop: Callable[[NodeT], object] | None = None, description: str = '',
             example: str = '', help_factory: node_help.NodeFactory | None = None,
             preflight: Callable[[], str | None] | None = None) -> int:
    """
    Run one node the Jazzy way until a stop signal and return the exit status.

    ``init``; build the node; spin it on an EventsExecutor; on ``KeyboardInterrupt`` or
    ``ExternalShutdownException`` fall through; finally ``on_stop(node)`` while the context
    is still valid (a drive closes its valves), destroy the node, ``rclpy.try_shutdown()``.

    :param name: the executable's name, for error messages.
    :param factory: a callable returning the node (it may raise ValueError for bad
        parameters: printed on stderr, exit status 2).
    :param args: command-line arguments (``None`` for ``sys.argv``).
    :param on_stop: optional callable taking the node, run before it is destroyed.
    :param description: what the executable does, for ``--help``.
    :param example: a command line, for ``--help``.
    :param help_factory: ``help_factory(context=...)`` builds the node whose parameters
        ``--help`` lists (default ``factory``).
    :param preflight: optional callable run after ``init``, before the node is built: a
        string it returns is printed as the reason not to start (exit status 2).
    """
    argv = sys.argv if args is None else list(args)
    if node_help.wants_help(argv):
        node_help.print_help(name, description, example, help_factory or factory)
        return 0
    init(args=args)
    node = None
    take_exit_request()
    try:
        refusal = preflight() if preflight is not None else None
        check_stop()
        if refusal is not None:
            print('{}: {}'.format(name, refusal), file=sys.stderr)
            return 2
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
        shut_down()
    return take_exit_request() or 0
