"""
``--help`` of the node executables: usage, options, and the ROS parameters the node declares.

The parameter list is read from the node itself, so it cannot drift from the code: the node
is built on a private context with discovery off (``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``: no
other participant can see it, and it sees none), its declared parameters are listed with
their defaults, ranges and descriptions, and it is destroyed.  Nothing is published into the
lab's graph and nothing is written to disk (no log file: the logging library's file output is
off, :data:`HELP_ROS_ARGS`).
"""

import argparse
from collections.abc import Callable
from collections.abc import Sequence

from exo_pneumatic.runtime import discovery
from rclpy.context import Context
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

NodeFactory = Callable[..., Node]
"""``factory(context=...)`` building a node: a node class, or a function returning one."""

HELP_FLAGS = ('-h', '--help')

HELP_ROS_ARGS = ['help', '--ros-args', '--log-level', 'fatal', '--disable-external-lib-logs',
                 '--disable-rosout-logs']
"""The arguments of the help's context: quiet, and no log file or ``/rosout`` either."""


def wants_help(argv: Sequence[str]) -> bool:
    """Return True when the non-ROS arguments of ``argv`` (program name first) ask for help."""
    return any(arg in HELP_FLAGS for arg in remove_ros_args(list(argv))[1:])


def _value_text(value: object) -> str:
    if isinstance(value, float):
        return '{:g}'.format(value)
    if isinstance(value, (list, tuple)):
        return '[{}]'.format(', '.join(str(v) for v in value))
    return repr(value) if isinstance(value, str) else str(value)


def parameter_lines(node: Node) -> list[str]:
    """Return one line per declared parameter of ``node``: name, default, range, text."""
    names = sorted(node.list_parameters([], 0).names)
    lines = []
    for name, descriptor in zip(names, node.describe_parameters(names)):
        value = node.get_parameter(name).value
        ranges = list(descriptor.floating_point_range) + list(descriptor.integer_range)
        bounds = ' [{}, {}]'.format(_value_text(ranges[0].from_value),
                                    _value_text(ranges[0].to_value)) if ranges else ''
        flags = ' (read-only)' if descriptor.read_only else ''
        lines.append('  {} = {}{}{}\n      {}'.format(
            name, _value_text(value), bounds, flags, descriptor.description or ''))
    return lines


def describe_node(factory: NodeFactory) -> list[str]:
    """
    Build the node with discovery off, list its parameters, destroy it.

    :param factory: callable ``factory(context=...)`` returning the node.
    :returns: the lines of :func:`parameter_lines`.
    """
    import rclpy
    context = Context()
    # No log file (~/.ros/log) and no /rosout: the help writes nothing anywhere.
    with discovery.discovery_range('OFF'):
        rclpy.init(context=context, args=HELP_ROS_ARGS)
    try:
        node = factory(context=context)
        try:
            return parameter_lines(node)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def print_help(prog: str, description: str, example: str, factory: NodeFactory | None = None,
               parser: argparse.ArgumentParser | None = None) -> None:
    """
    Print the usage of a node executable (options, ROS parameters, an example).

    :param prog: the executable's name.
    :param description: what it does, one paragraph.
    :param example: a command line to show.
    :param factory: callable ``factory(context=...)`` building the node, for its parameters.
    :param parser: the executable's own :class:`argparse.ArgumentParser`, if it has options.
    """
    if parser is None:
        parser = argparse.ArgumentParser(prog=prog, description=description, add_help=True)
    print(parser.format_help().rstrip())
    print('\nROS arguments go after --ros-args (-p name:=value, --params-file FILE, '
          '-r __ns:=/ns).')
    if factory is not None:
        print('\nROS parameters (name = default [range], description):')
        print('\n'.join(describe_node(factory)))
    print('\nexample:\n  ' + example)
