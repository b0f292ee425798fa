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

Topics are subscribed as they appear (``raw=True``: the bytes written are those that came off the
wire), with the QoS their publishers offer: reliable if every publisher is reliable (else best
effort), transient-local if every publisher is (so latched topics such as ``/exo/mode`` are
recorded), like ``ros2 bag record``. A message's log time is the time the recorder received it.
A subscription is not changed when publishers with other QoS appear later.
"""

import argparse
import fnmatch
import re
import sys
import textwrap
import time

from exo_pneumatic.bag import metadata as bag_metadata
from exo_pneumatic.bag.reader import message_class
from exo_pneumatic.bag.writer import BagWriter
from exo_pneumatic.bag.writer import COMPRESSIONS
from exo_pneumatic.bag.writer import DEFAULT_CHUNK_SIZE_BYTES
from exo_pneumatic.ros import spinning
import rclpy
import rclpy.exceptions
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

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


def build_parser():
    """Return the argument parser of ``record`` (it takes no options but ``-h``)."""
    width = max(len(name) for name in PARAMETERS) + 4
    lines = ['ROS parameters (--ros-args -p NAME:=VALUE):']
    for name, default in PARAMETERS.items():
        lines.append(textwrap.fill(
            '{} (default {!r})'.format(PARAMETER_HELP[name], default), 79,
            initial_indent='  ' + name.ljust(width - 2), subsequent_indent=' ' * width))
    lines += [
        '',
        'examples:',
        '  exo-pneumatic record --ros-args -p output:=/tmp/run1 \\',
        '      -p topics:="[\'/joint_states\', \'/exo/*\']"',
        '  exo-pneumatic record --ros-args -p output:=/tmp/p017 -p subject_id:=P017 \\',
        '      -p exercise:="Shoulder flexion"',
        '  ros2 run exo_pneumatic record --ros-args -p compression:=lz4 \\',
        '      -p max_bag_duration_s:=600.0',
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


def compile_patterns(patterns):
    """
    Return a predicate ``topic name -> bool`` for a list of names / patterns.

    :param patterns: exact names, fnmatch patterns, or ``re:<regex>`` entries.
    :raises ValueError: for an invalid regular expression.
    """
    exact = set()
    matchers = []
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


def subscription_qos(offered, depth):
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
    :param overrides: parameter values by name (``output='/tmp/x'``, ``topics=[...]`` ...),
        applied over the defaults and under ``--ros-args`` values of the same context.
    :raises ValueError: for an unknown parameter or an invalid value.
    :raises FileExistsError: when ``output`` exists and is not empty.
    """

    def __init__(self, node_name='recorder', *, context=None, namespace=None, **overrides):
        unknown = sorted(set(overrides) - set(PARAMETERS))
        if unknown:
            raise ValueError('unknown Recorder parameter(s): {}'.format(', '.join(unknown)))
        super().__init__(node_name, context=context, namespace=namespace)
        self._closed = True  # until the writer exists
        self.writer = None
        self._subscriptions_by_topic = {}
        self._skipped = set()
        try:
            self._configure(overrides)
        except (ValueError, TypeError, OSError, rclpy.exceptions.ParameterException):
            super().destroy_node()
            raise
        self.discover()

    def _configure(self, overrides):
        values = {}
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
        custom_data = {'recorder': 'exo_pneumatic.bag.record_node'}
        if values['subject_id']:
            custom_data[bag_metadata.SUBJECT_KEY] = bag_metadata.validate_subject_id(
                values['subject_id'])
        if values['exercise']:
            custom_data[bag_metadata.EXERCISE_KEY] = bag_metadata.validate_metadata_text(
                values['exercise'], 'exercise')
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
        self.get_logger().info('Recording to {} ({})'.format(output, values['compression']))
        self._discovery_timer = self.create_timer(values['discovery_period_s'], self.discover)
        if values['chunk_max_age_s'] > 0:
            self._flush_timer = self.create_timer(
                min(values['chunk_max_age_s'], 1.0) / 2, self.writer.flush_stale)

    @property
    def message_counts(self):
        """Return a dict: topic name -> number of messages recorded so far."""
        return self.writer.message_counts if self.writer is not None else {}

    @property
    def recorded_topics(self):
        """Sorted names of the topics subscribed so far."""
        return sorted(self._subscriptions_by_topic)

    def discover(self):
        """Subscribe to every matching topic that has a publisher and no subscription yet."""
        if self._closed:
            return
        own = set(self._subscriptions_by_topic)
        for name, types in self.get_topic_names_and_types():
            if name in own or not self._topic_filter(name):
                continue
            offered = self.get_publishers_info_by_topic(name)
            if not offered:
                continue
            self._subscribe(name, types, offered)

    def _subscribe(self, name, types, offered):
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
            self.writer.add_topic(name, type_name, bag_metadata.qos_yaml(profiles),
                                  type_hash=type_hash or None)
        except (LookupError, ValueError) as error:
            if name not in self._skipped:
                self._skipped.add(name)
                self.get_logger().warning('not recording {}: {}'.format(name, error))
            return
        write = self.writer.write

        def on_message(data, topic=name):
            if self._closed:
                return
            try:
                write(topic, data, time.time_ns())
            except ValueError:
                if not self.writer.closed:  # not a race with close() on another thread
                    raise

        self._subscriptions_by_topic[name] = self.create_subscription(
            msg_type, name, on_message, subscription_qos(profiles, self._queue_depth),
            raw=True)
        self.get_logger().info('Subscribed to {} ({})'.format(name, type_name))

    def close(self):
        """Stop recording and finalise the bag (summary and ``metadata.yaml``); idempotent."""
        if self._closed:
            return
        self._closed = True
        self.writer.close()
        counts = self.writer.message_counts
        self.get_logger().info('Closed {}: {} messages on {} topics'.format(
            self.output, sum(counts.values()), len(counts)))

    def destroy_node(self):
        """Close the bag, then destroy the node."""
        self.close()
        return super().destroy_node()


def drain(executor, recorder, timeout_s=2.0):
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


def main(args=None, restore_signals=False):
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
    recorder = None
    executor = None
    status = 0
    previous = {}
    try:
        previous = spinning.init(args=argv)
        spinning.check_stop()
        recorder = Recorder()
        executor = spinning.make_executor([recorder])
        spinning.spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        if recorder is not None and rclpy.ok():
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
