"""
Launch the exoskeleton stack: ``ros2 launch exo_pneumatic exo.launch.py [name:=value ...]``.

By default it starts what ``ros2 run exo_pneumatic bringup`` starts: the simulated plant, the
twelve drives and the mode manager in one process, in real time, with the package's parameter
file.  ``ros2 launch exo_pneumatic exo.launch.py --show-args`` lists the arguments; they and
what each starts are in docs/drive.md ("Launch and robot description").

* ``separate_processes:=false`` (default): one ``bringup`` process (``--arms``, ``--fast``
  when ``realtime:=false``, ``--no-plant`` when ``plant:=none``).
* ``separate_processes:=true``: one process per node, as ``bringup`` composes them:
  ``sim_plant``, one ``joint_drive`` per joint (node ``<joint>_drive``, ``-p joint:=<joint>``)
  and ``mode_manager``.  What ``bringup`` sets in code is set here as each node's own
  parameters, which a parameter file cannot override: the plant's and the mode manager's
  ``joint_names`` (the arms), the plant's ``realtime`` and, in lockstep, the drives'
  ``use_sim_time:=true`` and ``valve_keepalive_s:=0.0``.
* ``record:=true`` adds the ``record`` executable (``-p output:=<bag_dir>``).

This file imports nothing of the package (only ``launch`` and ``launch_ros``), so that it loads
wherever the package's modules live.
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.actions import OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch.substitutions import PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'exo_pneumatic'
ARMS = {'both': ('left', 'right'), 'left': ('left',), 'right': ('right',)}
JOINTS_PER_ARM = 6
BOOLEANS = ('true', 'false')
LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')


def arguments():
    """Return the launch arguments, with their defaults, choices and descriptions."""
    return [
        DeclareLaunchArgument(
            'plant', default_value='sim', choices=('sim', 'none'),
            description='sim: the simulated plant; none: no plant, for the hardware driver'),
        DeclareLaunchArgument(
            'arms', default_value='both', choices=tuple(ARMS),
            description='the arms whose drives run (and which the plant simulates)'),
        DeclareLaunchArgument(
            'realtime', default_value='true', choices=BOOLEANS,
            description='true: real time; false: lockstep, as fast as the drives answer '
                        '(bringup --fast)'),
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution(
                [FindPackageShare(PACKAGE), 'config', 'exo_pneumatic.yaml']),
            description='the ROS parameter file of the plant, the drives and the mode manager'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description='namespace of the nodes (their names, parameters and logs); the '
                        "package's topics are absolute and stay where they are"),
        DeclareLaunchArgument(
            'separate_processes', default_value='false', choices=BOOLEANS,
            description='false: one bringup process; true: one process per node'),
        DeclareLaunchArgument(
            'record', default_value='false', choices=BOOLEANS,
            description='also run the recorder (record) into bag_dir'),
        DeclareLaunchArgument(
            'bag_dir', default_value='',
            description="the recorder's bag directory, created (empty: rosbag2_<date>-<time> "
                        'in the working directory)'),
        DeclareLaunchArgument(
            'autostart', default_value='true', choices=BOOLEANS,
            description='ROS parameter autostart of the drives: lifecycle drives configure '
                        'and activate themselves when true'),
        DeclareLaunchArgument(
            'log_level', default_value='info', choices=LOG_LEVELS,
            description='log level of every node (--log-level)'),
    ]


def joint_names(arms):
    """
    Return the joint names of ``arms`` (``both``, ``left`` or ``right``) in table order.

    :param arms: the value of the ``arms`` argument.
    """
    return ['{}_j{}'.format(arm, k) for arm in ARMS[arms]
            for k in range(1, JOINTS_PER_ARM + 1)]


def _node(executable, options, name=None, parameters=(), arguments=(), ros_arguments=()):
    """Return a launch_ros Node of the package with the options every node shares."""
    return Node(
        package=PACKAGE, executable=executable, name=name,
        namespace=options['namespace'] or None,
        arguments=list(arguments),
        parameters=list(parameters),
        ros_arguments=list(ros_arguments) + ['--log-level', options['log_level']],
        output='screen')


def stack_nodes(options):
    """
    Return the Node actions the launch arguments ask for.

    :param options: the launch arguments' values, as strings, by name.
    :raises ValueError: when ``params_file`` is not a file.
    """
    params_file = os.path.abspath(os.path.expanduser(options['params_file']))
    if not os.path.isfile(params_file):
        raise ValueError('exo.launch.py: params_file {} is not a file'.format(params_file))
    joints = joint_names(options['arms'])
    realtime = options['realtime'] == 'true'
    with_plant = options['plant'] == 'sim'
    autostart = options['autostart'] == 'true'
    nodes = []
    if options['separate_processes'] == 'true':
        if with_plant:
            nodes.append(_node('sim_plant', options, name='sim_plant', parameters=[
                params_file, {'joint_names': joints, 'realtime': realtime}]))
        drive = {'autostart': autostart}
        if not realtime:
            # A drive on its own against a lockstep plant (docs/plant.md).
            drive.update({'use_sim_time': True, 'valve_keepalive_s': 0.0})
        for joint in joints:
            nodes.append(_node('joint_drive', options, name='{}_drive'.format(joint),
                               parameters=[params_file, drive],
                               ros_arguments=['-p', 'joint:={}'.format(joint)]))
        nodes.append(_node('mode_manager', options, name='mode_manager',
                           parameters=[params_file, {'joint_names': joints}]))
    else:
        arguments = ['--arms'] + list(ARMS[options['arms']])
        if not realtime:
            arguments.append('--fast')
        if not with_plant:
            arguments.append('--no-plant')
        # The file is given, so bringup does not load its default one.
        nodes.append(_node('bringup', options, arguments=arguments,
                           parameters=[params_file, {'autostart': autostart}]))
    if options['record'] == 'true':
        bag_dir = options['bag_dir']
        nodes.append(_node('record', options, parameters=[
            {'output': os.path.expanduser(bag_dir)}] if bag_dir else []))
    return nodes


def _launch_stack(context):
    names = [argument.name for argument in arguments()]
    return stack_nodes({name: LaunchConfiguration(name).perform(context) for name in names})


def generate_launch_description():
    """Return the launch description: the arguments, then the nodes they select."""
    return LaunchDescription(arguments() + [OpaqueFunction(function=_launch_stack)])
