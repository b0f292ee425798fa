"""
The command-line options the stack's executables share: ``bringup``, ``session``, ``calibrate``.

The package parameter file loaded first (:func:`default_params_file`,
:func:`with_default_params_file`), the simulated plant's hardware profile (``--hardware``),
the live view's options (``--foxglove`` / ``--live``), the ``--help`` text on the stack's ROS
parameters, and the check for a stack already running on the domain.  The live view is
imported only when it is asked for (:func:`start_live_view`): it needs the optional
foxglove-sdk.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
import os
import textwrap
from typing import TYPE_CHECKING

from exo_pneumatic.plant import hardware
from exo_pneumatic.runtime import authority
from exo_pneumatic.runtime.package_data import package_file
from rclpy.context import Context
from rclpy.node import Node

if TYPE_CHECKING:  # the annotations only: bringup imports this module, the live view is optional
    from exo_pneumatic.live.view import LiveView
    from exo_pneumatic.ros.bringup import Stack

PARAMS_FILE_NAME = 'exo_pneumatic.yaml'


def default_params_file() -> str | None:
    """
    Return the package's parameter file: the source tree's if run from one, else share/'s.

    :returns: a path, or None when neither exists.
    """
    return package_file('config', PARAMS_FILE_NAME)


def with_default_params_file(argv: Iterable[str], extra_files: Iterable[str] = ()) -> list[str]:
    """
    Return rclpy init arguments: the package parameter file first, then ``argv[1:]``.

    The file comes first so that ``--ros-args -p name:=value`` given by the user overrides it
    (rcl lets the later value win); nothing is added when ``argv`` has ``--params-file``.

    :param argv: the program name followed by its arguments.
    :param extra_files: parameter files loaded after the package's (a hardware profile) and
        before the user's arguments.
    """
    argv = list(argv)
    path = None if '--params-file' in argv else default_params_file()
    files = ([] if path is None else [path]) + list(extra_files)
    if not files:
        return argv
    loaded = ['--ros-args']
    for name in files:
        loaded += ['--params-file', name]
    return argv[:1] + loaded + ['--'] + argv[1:]


def hardware_file(value: str) -> str:
    """
    Return the plant's hardware profile file that ``--hardware VALUE`` names, checked.

    :param value: a profile of the package (``ideal``, ``lab``, ``slow_lab``:
        ``config/hardware/<name>.yaml``) or the path of a file of the same shape.
    :returns: the file's path.
    :raises ValueError: naming the profiles, for an unknown name; naming the figure, for a
        file that sets an unknown or invalid one.
    """
    path = value if os.sep in value or value.endswith(('.yaml', '.yml')) else \
        package_file(os.path.join('config', 'hardware'), value + '.yaml')
    if path is None or not os.path.isfile(path):
        raise ValueError('{!r} is neither a hardware profile of the package ({}) nor a '
                         'file'.format(value, ', '.join(sorted(hardware.PROFILES))))
    hardware.load_profile(path)
    return path


def stack_parameters_help(sets: str, extra: Iterable[tuple[str, str]] = ()) -> str:
    """
    Return the ``--help`` text on the ROS parameters of a stack's nodes (bringup, session).

    :param sets: a sentence on the parameters the executable sets itself.
    :param extra: ``(node, what)`` of the executable's nodes beyond the stack's.
    """
    params_file = default_params_file()
    params_file = os.path.normpath(params_file) if params_file else '(not found)'
    lines = ['ROS parameters (after --ros-args; -p NAME:=VALUE sets one on every node of the',
             'process, --params-file FILE replaces the package parameter file): those of the',
             "stack's nodes, each listed by its executable's --help:"]
    for node, what in (('sim_plant', 'the simulated plant (sim_plant --help)'),
                       ('<joint>_drive', 'one drive per joint (joint_drive --help)'),
                       ('mode_manager', 'the active mode (mode_manager --help)'),
                       ('trajectory_follower', '/exo/joint_trajectory (trajectory_follower '
                                               '--help)')) + tuple(extra):
        lines.append(textwrap.fill(what, 79, initial_indent='  {:<22}'.format(node),
                                   subsequent_indent=' ' * 24))
    lines.append(textwrap.fill(
        '{} Everything else comes from the parameter file, {}, unless --params-file is '
        'given.'.format(sets, params_file), 79))
    return '\n'.join(lines)


def add_hardware_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--hardware NAME|FILE``, the simulated plant's hardware profile, to ``parser``."""
    parser.add_argument('--hardware', metavar='NAME|FILE',
                        help="the simulated plant's valves, transducers, encoder and command "
                             'link (docs/plant.md#the-hardware-model): {} '
                             '(config/hardware/NAME.yaml) or a file of that shape, loaded '
                             "after the parameter file (default: lab, the plant's "
                             'defaults)'.format(', '.join(sorted(hardware.PROFILES))))


def add_live_view_arguments(parser: argparse.ArgumentParser, flag: str = '--foxglove') -> None:
    """
    Add the live view's options to ``parser``: ``flag``, ``--foxglove-port``, ``--foxglove-host``.

    :param flag: the option that turns the live view on (``--live`` for the session).
    """
    parser.add_argument(flag, dest='foxglove', action='store_true',
                        help='serve the live view, a Foxglove WebSocket server in this process '
                             '(docs/live_view.md; needs the live extra, foxglove-sdk)')
    parser.add_argument('--foxglove-port', type=int, default=8765, metavar='N',
                        help='its TCP port (default %(default)s)')
    parser.add_argument('--foxglove-host', default='127.0.0.1', metavar='H',
                        help='its address (default %(default)s, this machine only)')


def start_live_view(stack: Stack, options: argparse.Namespace) -> LiveView | None:
    """
    Compose the live view into ``stack`` if ``options.foxglove`` (see add_live_view_arguments).

    :returns: the :class:`~exo_pneumatic.live.view.LiveView` node, or None.
    :raises ValueError: when foxglove-sdk is missing or the server cannot start.
    """
    if not getattr(options, 'foxglove', False):
        return None
    try:
        from exo_pneumatic.live.view import LiveView
    except ImportError as error:
        raise ValueError('the live view needs foxglove-sdk (pip install foxglove-sdk, or the '
                         'live extra): {}'.format(error)) from None
    try:
        view = LiveView(host=options.foxglove_host, port=options.foxglove_port,
                        context=stack.context)
    except RuntimeError as error:
        raise ValueError('live view on {}:{}: {}'.format(
            options.foxglove_host, options.foxglove_port, error)) from None
    stack.add_node(view)
    return view


def already_running(running: Iterable[str]) -> str:
    """Say that the stack of nodes ``running`` (full names) runs on this ROS domain."""
    return 'a stack already runs on ROS_DOMAIN_ID {}: {}'.format(
        os.environ.get('ROS_DOMAIN_ID', '0'), ', '.join(running))


def find_running_stack(context: Context | None, joints: Iterable[str], wait_s: float,
                       with_plant: bool = True) -> list[str]:
    """
    Look, for up to ``wait_s``, for nodes of a stack already running on the domain.

    :param with_plant: whether a running ``sim_plant`` counts (not for ``--no-plant``).
    :returns: their full names (empty: none seen).
    """
    probe = Node('exo_bringup_probe', context=context)
    try:
        return authority.wait_for_discovery(
            lambda: authority.running_stack(probe, joints, with_plant), wait_s)
    finally:
        probe.destroy_node()
