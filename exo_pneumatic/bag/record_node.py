"""
The recorder node: record matching topics, as received CDR bytes, into a rosbag2 MCAP bag.

Executable ``record``::

    exo-pneumatic record --ros-args -p output:=/tmp/run1 -p topics:="['/joint_states', '/exo/*']"

It records until SIGINT (Ctrl-C), SIGTERM or SIGHUP (its terminal closed), then finalises the bag
and exits with status 0; further signals during finalisation are ignored. ``record -h`` prints
the usage and the parameters and exits without touching the ROS graph or the disk. While the bag
is written, ``<output>/recording.lock`` holds the recorder's PID (see
:mod:`exo_pneumatic.bag.lock`), and ``bag recover`` refuses the bag.

In-process API (any executor, next to other nodes)::

    from exo_pneumatic.bag.record_node import Recorder

    recorder = Recorder(context=context, output='/tmp/run1', topics=['/exo/*'])
    executor.add_node(recorder)
    ...                                # spin
    recorder.message_counts            # {'/exo/left_j5/pressure_a': 1234, ...}
    recorder.close()                   # finalise the bag (idempotent); destroy_node() and
                                       # the context's shutdown also do

Parameters (keyword overrides of the constructor, or ``--ros-args -p``):

- ``topics`` (string array, default ``['/joint_states', '/exo/*', '/diagnostics']``): exact
  names, fnmatch patterns (``*``, ``?``, ``[...]``; ``*`` also matches ``/``, so ``/exo/*`` is
  everything under ``/exo/``) or regular expressions written ``re:<regex>`` (full match).
- ``output`` (string): bag directory to create; default ``rosbag2_<date>-<time>`` in the current
  directory, as ``ros2 bag record`` names it.
- ``compression`` (``zstd`` | ``lz4`` | ``none``), ``chunk_size_bytes``, ``chunk_max_age_s``,
  ``max_bag_size_bytes`` (0 = no split), ``max_bag_duration_s`` (0 = no split): see
  :class:`exo_pneumatic.bag.writer.BagWriter`.
- ``discovery_period_s`` (default 0.5): how often the graph is polled for new topics.
- ``queue_depth`` (default 5000): keep-last depth of each subscription: messages a topic may
  queue while the recorder is busy (Fast DDS also caps a reader's history at 5000 samples by
  default).
- ``subject_id``, ``exercise`` (default empty: none): the patient or subject id
  (:func:`exo_pneumatic.bag.metadata.validate_subject_id`) and the exercise name
  (:func:`exo_pneumatic.bag.metadata.validate_metadata_text`), written into the bag's
  ``custom_data`` and its MCAP metadata record ``exo_pneumatic``.
- ``use_sim_time`` (rclpy's own, default false): on a graph with simulated time, each message
  is stamped with the ``/clock`` time at which it was received, as ``ros2 bag record
  --use-sim-time`` does (0 before the first ``/clock``); else with the system clock.

The bag's ``custom_data`` also holds ``time_base`` (``simulated`` or ``wall``) and ``setup``:
the process's setup as JSON (:mod:`exo_pneumatic.bag.provenance`: package version and git
commit, command, rclpy arguments, every parameter file with its digest and contents, the
recorder's parameters); the ``record`` executable records its own, a session passes its
(``setup=``).

Topics are subscribed as they appear (``raw=True``: the bytes written are those that came off the
wire), with the QoS their publishers offer: reliable if every publisher is reliable (else best
effort), transient-local if every publisher is (so latched topics such as ``/exo/mode`` are
recorded), like ``ros2 bag record``. A message's log time is the time the recorder received it
(``/clock`` time with ``use_sim_time``, else system time).
A subscription is not changed when publishers with other QoS appear later.
"""

import argparse
import fnmatch
import re
import struct
import sys
import textwrap
import time
from typing import Any
from typing import Callable
from typing import Mapping
from typing import Optional
from typing import Sequence

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag import provenance
from exo_pneumatic.bag.reader import message_class
from exo_pneumatic.bag.writer import BagWriter
from exo_pneumatic.bag.writer import COMPRESSIONS
from exo_pneumatic.bag.writer import DEFAULT_CHUNK_SIZE_BYTES
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.package_data import package_file
from exo_pneumatic.wire import topics as topic_names
import rclpy
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.context import Context
import rclpy.exceptions
from rclpy.executors import Executor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMessage

DEFAULT_TOPICS = ['/joint_states', '/exo/*', '/diagnostics']

PARAMETERS = {
    'topics': DEFAULT_TOPICS,
    'output': '',
    'compression': 'zstd',
    'chunk_size_bytes': DEFAULT_CHUNK_SIZE_BYTES,
    'chunk_max_age_s': 1.0,
    'max_bag_size_bytes': 0,
    'max_bag_duration_s': 0.0,
    'discovery_period_s': 0.5,
    'queue_depth': 5000,
    'subject_id': '',
    'exercise': '',
}


PARAMETER_HELP = {
    'topics': 'string array: exact names, fnmatch patterns (* also matches /) or '
              're:<regex> (full match)',
    'output': 'string: bag directory to create (must not exist, or be empty); empty = '
              'rosbag2_<date>-<time> in the current directory',
    'compression': 'string: chunk compression, zstd | lz4 | none',
    'chunk_size_bytes': 'int: uncompressed chunk size at which a chunk is written',
    'chunk_max_age_s': 'double: a chunk is written at the latest this long after its first '
                       'message (bounds what a hard kill loses); 0 = by size only',
    'max_bag_size_bytes': 'int: start a new .mcap file at this size; 0 = never',
    'max_bag_duration_s': 'double: start a new .mcap file after this long; 0 = never',
    'discovery_period_s': 'double: how often the graph is polled for new topics',
    'queue_depth': 'int: keep-last depth of each subscription',
    'subject_id': "string: the patient or subject id, into the bag's metadata (letters, "
                  'digits, . _ -; docs/recording.md#session-metadata); empty = none',
    'exercise': "string: the exercise name, into the bag's metadata; empty = none",
}

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
"""The recorder's own ``/clock`` subscription: matches any publisher; deep, so that no tick
is skipped while the recorder is busy (the stamps follow every tick in order)."""
_CLOCK_LE = struct.Struct('<iI')
_CLOCK_BE = struct.Struct('>iI')


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``record`` (it takes no options but ``-h``)."""
    width = max(len(name) for name in PARAMETERS) + 4
    lines = ['ROS parameters (--ros-args -p NAME:=VALUE):']
    for name, default in PARAMETERS.items():
        lines.append(textwrap.fill(
            '{} (default {!r})'.format(PARAMETER_HELP[name], default), 79,
            initial_indent='  ' + name.ljust(width - 2), subsequent_indent=' ' * width))
    lines.append(textwrap.fill(
        '{} (default False): stamp each message with the /clock time at which it is received '
        '(a graph with simulated time), as ros2 bag record --use-sim-time'.format(
            'use_sim_time'.ljust(width - 2)), 79, initial_indent='  ',
        subsequent_indent=' ' * width))
    lines += [
        '',
        'examples:',
        '  exo-pneumatic record --ros-args -p output:=/tmp/run1 \\',
        '      -p topics:="[\'/joint_states\', \'/exo/*\']"',
        '  exo-pneumatic record --ros-args -p output:=/tmp/p017 -p subject_id:=P017 \\',
        '      -p exercise:="Shoulder flexion"',
        '  ros2 run exo_pneumatic record --ros-args -p compression:=lz4 \\',
        '      -p max_bag_duration_s:=600.0',
        '  exo-pneumatic record --ros-args -p use_sim_time:=true   # beside bringup --fast',
        '',
        textwrap.fill(
            'While recording, <output>/recording.lock holds the PID of the recorder, and `bag '
            'recover` refuses the bag. Ctrl-C (SIGINT), SIGTERM or SIGHUP (terminal closed) '
            'finalise the bag, exit status 0; further signals during finalisation are '
            'ignored. After a SIGKILL or a power loss: `bag recover <output>`.', 79),
    ]
    return argparse.ArgumentParser(
        prog='record', usage='%(prog)s [-h] [--ros-args -p NAME:=VALUE ...]',
        description='Record ROS 2 topics, as the CDR bytes received, into a rosbag2 (Jazzy) '
                    'MCAP bag directory.',
        epilog='\n'.join(lines), formatter_class=argparse.RawDescriptionHelpFormatter)


def compile_patterns(patterns: Sequence[str]) -> Callable[[str], bool]:
    """
    Return a predicate ``topic name -> bool`` for a list of names / patterns.

    :param patterns: exact names, fnmatch patterns, or ``re:<regex>`` entries.
    :raises ValueError: for an invalid regular expression.
    """
    exact: set[str] = set()
    matchers: list[Callable[[str], Any]] = []
    for pattern in patterns:
        if pattern.startswith('re:'):
            try:
                matchers.append(re.compile(pattern[3:]).fullmatch)
            except re.error as error:
                raise ValueError('topics: invalid regex {!r}: {}'.format(pattern, error))
        elif any(char in pattern for char in '*?['):
            matchers.append(re.compile(fnmatch.translate(pattern)).match)
        else:
            exact.add(pattern if pattern.startswith('/') else '/' + pattern)
    return lambda name: name in exact or any(match(name) for match in matchers)


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """
    Return the QoS to subscribe with, compatible with every offered publisher QoS.

    :param offered: the publishers' ``QoSProfile`` objects.
    :param depth: keep-last depth.
    """
    reliable = bool(offered) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder(Node):
    """
    Record topics matching ``topics`` into a rosbag2 MCAP bag directory.

    :param node_name: the node's name.
    :param context: rclpy context (default: the global one).
    :param namespace: node namespace.
    :param use_sim_time: stamp with the ``/clock`` time (None: the ``use_sim_time``
        parameter of ``--ros-args``, default false).
    :param setup: the setup that makes the bag (:func:`exo_pneumatic.bag.provenance.
        make_setup`; None: this process's, from ``sys.argv``); the recorder adds its
        parameters (``recorder_parameters``) and stores it as ``custom_data['setup']``.
    :param custom_data: more ``custom_data`` entries (text values), e.g. a session's phases.
    :param overrides: parameter values by name (``output='/tmp/x'``, ``topics=[...]`` ...),
        applied over the defaults and under ``--ros-args`` values of the same context.
    :raises ValueError: for an unknown parameter or an invalid value.
    :raises FileExistsError: when ``output`` exists and is not empty.
    """

    def __init__(self, node_name: str = 'recorder', *, context: Optional[Context] = None,
                 namespace: Optional[str] = None, use_sim_time: Optional[bool] = None,
                 setup: Optional[Mapping[str, Any]] = None,
                 custom_data: Optional[Mapping[str, str]] = None, **overrides: Any) -> None:
        unknown = sorted(set(overrides) - set(PARAMETERS))
        if unknown:
            raise ValueError('unknown Recorder parameter(s): {}'.format(', '.join(unknown)))
        sim = [] if use_sim_time is None else [Parameter('use_sim_time', value=use_sim_time)]
        super().__init__(node_name, context=context, namespace=namespace,
                         parameter_overrides=sim)
        self._closed = True  # until the writer exists
        self.writer: Optional[BagWriter] = None
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._skipped: set[Any] = set()
        self.clock_messages = 0
        """``/clock`` messages received (with ``use_sim_time``)."""
        self._clock_ns = 0
        self._warned_no_clock = False
        try:
            self._configure(overrides, setup, custom_data)
        except (ValueError, TypeError, OSError, rclpy.exceptions.ParameterException):
            super().destroy_node()
            raise
        self.discover()

    def _configure(self, overrides: Mapping[str, Any], setup: Optional[Mapping[str, Any]],
                   extra_custom_data: Optional[Mapping[str, str]]) -> None:
        values: dict[str, Any] = {}
        for name, default in PARAMETERS.items():
            value = overrides.get(name, default)
            if name in ('chunk_max_age_s', 'max_bag_duration_s', 'discovery_period_s'):
                value = float(value)
            elif name == 'topics':
                value = [str(pattern) for pattern in value]
            values[name] = self.declare_parameter(name, value).value
        self._topic_filter = compile_patterns(list(values['topics']))
        if values['compression'] not in COMPRESSIONS:
            raise ValueError('compression must be one of {}, got {!r}'.format(
                ', '.join(COMPRESSIONS), values['compression']))
        if values['discovery_period_s'] <= 0:
            raise ValueError('discovery_period_s must be > 0, got {}'.format(
                values['discovery_period_s']))
        if values['queue_depth'] < 1:
            raise ValueError('queue_depth must be >= 1, got {}'.format(values['queue_depth']))
        self._queue_depth = int(values['queue_depth'])
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        custom_data = {'recorder': 'exo_pneumatic.bag.record_node',
                       bag_metadata.TIME_BASE_KEY: (bag_metadata.SIMULATED_TIME
                                                    if self.use_sim_time
                                                    else bag_metadata.WALL_TIME)}
        if values['subject_id']:
            custom_data[bag_metadata.SUBJECT_KEY] = bag_metadata.validate_subject_id(
                values['subject_id'])
        if values['exercise']:
            custom_data[bag_metadata.EXERCISE_KEY] = bag_metadata.validate_metadata_text(
                values['exercise'], 'exercise')
        if setup is None:
            setup = provenance.make_setup(
                'record', sys.argv[1:], sys.argv,
                package_params_file=package_file('config', 'exo_pneumatic.yaml'))
        setup = dict(setup, recorder_parameters=dict(values, use_sim_time=self.use_sim_time))
        custom_data[bag_metadata.SETUP_KEY] = provenance.setup_json(setup)
        for key, text in (extra_custom_data or {}).items():
            custom_data[str(key)] = str(text)
        output = values['output'] or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        self.writer = BagWriter(
            output, compression=values['compression'],
            chunk_size_bytes=values['chunk_size_bytes'],
            max_bag_size_bytes=values['max_bag_size_bytes'],
            max_bag_duration_s=values['max_bag_duration_s'],
            chunk_max_age_s=values['chunk_max_age_s'],
            custom_data=custom_data)
        self._closed = False
        self.output = output
        self.context.on_shutdown(self.close)
        if self.use_sim_time:
            # Its own subscription, before any topic's: every tick is taken in order, and a
            # message is stamped with the last tick received before it.
            self.create_subscription(ClockMessage, topic_names.CLOCK, self._on_clock, CLOCK_QOS,
                                     raw=True)
        self.get_logger().info('Recording to {} ({}, {} time)'.format(
            output, values['compression'], custom_data[bag_metadata.TIME_BASE_KEY]))
        # Steady timers: on simulated time they would stop with the clock (or never start).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(values['discovery_period_s'], self.discover,
                                                  clock=steady)
        self._started = time.monotonic()
        if values['chunk_max_age_s'] > 0:
            self._flush_timer = self.create_timer(
                min(values['chunk_max_age_s'], 1.0) / 2, self._flush_stale, clock=steady)

    def _on_clock(self, data: bytes) -> None:
        unpack = _CLOCK_LE if data[1:2] == b'\x01' else _CLOCK_BE
        sec, nanosec = unpack.unpack_from(data, 4)
        self._clock_ns = sec * 1000000000 + nanosec
        self.clock_messages += 1

    def now_ns(self) -> int:
        """Return the time a message received now is stamped with, ns."""
        return self._clock_ns if self.use_sim_time else time.time_ns()

    def _flush_stale(self) -> None:
        if self.writer is not None:
            self.writer.flush_stale(self.now_ns())

    @property
    def message_counts(self) -> dict[str, int]:
        """Return a dict: topic name -> number of messages recorded so far."""
        return self.writer.message_counts if self.writer is not None else {}

    @property
    def recorded_topics(self) -> list[str]:
        """Sorted names of the topics subscribed so far."""
        return sorted(self._subscriptions_by_topic)

    def discover(self) -> None:
        """Subscribe to every matching topic that has a publisher and no subscription yet."""
        if self._closed:
            return
        if (self.use_sim_time and not self.clock_messages and not self._warned_no_clock
                and time.monotonic() - self._started > 2.0):
            self._warned_no_clock = True
            self.get_logger().warning(
                'use_sim_time, but no {} received yet: messages are stamped 0 until one '
                'is'.format(topic_names.CLOCK))
        own = set(self._subscriptions_by_topic)
        for name, types in self.get_topic_names_and_types():
            if name in own or not self._topic_filter(name):
                continue
            offered = self.get_publishers_info_by_topic(name)
            if not offered:
                continue
            self._subscribe(name, types, offered)

    def _subscribe(self, name: str, types: Sequence[str], offered: Sequence[Any]) -> None:
        writer = self.writer
        assert writer is not None
        type_name = types[0]
        if len(types) > 1 and (name, 'types') not in self._skipped:
            self._skipped.add((name, 'types'))
            self.get_logger().warning('topic {} has several types {}; recording {}'.format(
                name, types, type_name))
        try:
            msg_type = message_class(type_name)
        except (ImportError, ValueError) as error:
            if name not in self._skipped:
                self._skipped.add(name)
                self.get_logger().warning('not recording {}: {}'.format(name, error))
            return
        offered = [info for info in offered if info.topic_type == type_name]
        profiles = [info.qos_profile for info in offered]
        type_hash = ''
        for info in offered:
            if str(info.topic_type_hash).startswith('RIHS'):
                type_hash = str(info.topic_type_hash)
                break
        try:
            writer.add_topic(name, type_name, bag_metadata.qos_yaml(profiles),
                             type_hash=type_hash or None)
        except (LookupError, ValueError) as error:
            if name not in self._skipped:
                self._skipped.add(name)
                self.get_logger().warning('not recording {}: {}'.format(name, error))
            return
        write = writer.write
        stamp = self.now_ns

        def on_message(data: bytes, topic: str = name) -> None:
            if self._closed:
                return
            try:
                write(topic, data, stamp())
            except ValueError:
                if not writer.closed:  # not a race with close() on another thread
                    raise

        self._subscriptions_by_topic[name] = self.create_subscription(
            msg_type, name, on_message, subscription_qos(profiles, self._queue_depth),
            raw=True)
        self.get_logger().info('Subscribed to {} ({})'.format(name, type_name))

    def close(self) -> None:
        """Stop recording and finalise the bag (summary and ``metadata.yaml``); idempotent."""
        if self._closed or self.writer is None:
            return
        self._closed = True
        self.writer.close()
        counts = self.writer.message_counts
        self.get_logger().info('Closed {}: {} messages on {} topics'.format(
            self.output, sum(counts.values()), len(counts)))

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        super().destroy_node()


def drain(executor: Executor, recorder: Recorder, timeout_s: float = 2.0) -> None:
    """
    Spin until a pass records nothing more (or ``timeout_s``), to write what was received.

    :param executor: the executor the recorder is on.
    :param recorder: the :class:`Recorder`.
    :param timeout_s: upper bound of the time spent.
    """
    deadline = time.monotonic() + timeout_s
    previous = -1
    while time.monotonic() < deadline:
        total = sum(recorder.message_counts.values())
        if total == previous:
            return
        previous = total
        executor.spin_once(timeout_sec=0.05)


def main(args: Optional[Sequence[str]] = None, restore_signals: bool = False) -> int:
    """
    Run the recorder until SIGINT / SIGTERM / SIGHUP / shutdown, then finalise the bag.

    :param args: the command line, program name first (default ``sys.argv``).
    :param restore_signals: give the previous signal handlers back on return (for callers
        that go on running); by default SIGINT, SIGTERM and SIGHUP are ignored from the
        return on, so that a signal during the interpreter's exit, after the bag is
        finalised, cannot end the process with a traceback or a killed status.
    :returns: 0, or 2 for an invalid command line or parameter.
    """
    argv = list(sys.argv if args is None else args)
    from rclpy.utilities import remove_ros_args
    try:
        build_parser().parse_args(remove_ros_args(argv)[1:])
    except SystemExit as exit_:  # -h, or a usage error (already printed)
        return exit_.code if isinstance(exit_.code, int) else 2
    # Installed before anything else (spinning.init): from here on, every stop signal ends in a
    # finalised bag. The stop comes from the spin loop, never from inside a write.
    recorder: Optional[Recorder] = None
    executor: Optional[Executor] = None
    status = 0
    previous: Any = {}
    try:
        previous = spinning.init(args=argv)
        spinning.check_stop()
        recorder = Recorder(setup=provenance.make_setup(
            'record', argv[1:], argv,
            package_params_file=package_file('config', 'exo_pneumatic.yaml')))
        executor = spinning.make_executor([recorder])
        spinning.spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        if recorder is not None and executor is not None and rclpy.ok():
            drain(executor, recorder)
    except (OSError, ValueError, TypeError, rclpy.exceptions.ParameterException) as error:
        status = 2
        try:
            print('record: {}'.format(error), file=sys.stderr)
        except OSError:
            pass
    finally:
        if recorder is not None:
            recorder.close()
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.destroy_node()
        rclpy.try_shutdown()
        if restore_signals:
            spinning.restore_handlers(previous)
        else:
            spinning.ignore_stop_signals()
    return status
