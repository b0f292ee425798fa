"""Topic names of the package's contract (see the README's topic table)."""

JOINT_STATES = '/joint_states'
MODE = '/exo/mode'
MODE_REQUEST = '/exo/mode_request'
JOINT_COMMAND = '/exo/joint_command'
JOINT_TRAJECTORY = '/exo/joint_trajectory'
HUMAN_TORQUE = '/exo/human_torque'
PATIENT_TARGET = '/exo/patient_target'
INTERACTION_TORQUE = '/exo/interaction_torque'
VALVE_STATES = '/exo/valve_states'
"""``sensor_msgs/JointState`` of the plant (or a hardware driver): per line ``<joint>/line_a``,
``<joint>/line_b`` the valve code its drivers apply (position, 0-3) and for how long, s
(velocity), stamped like that cycle's ``/joint_states``."""
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'
ROBOT_DESCRIPTION = '/robot_description'
STOPPED = '/exo/stopped'
"""Latched ``std_msgs/Bool``: True while ``/exo/stop`` holds every drive (until resume)."""
DEADMAN = '/exo/deadman'
STOP_SERVICE = '/exo/stop'
RESUME_SERVICE = '/exo/resume'


def set_mode_service(mode: str) -> str:
    """Return the ``std_srvs/Trigger`` service that switches to ``mode``."""
    return '/exo/set_mode/' + mode


def stiffness_targets(mode: str) -> str:
    """Return the topic of the per-joint stiffness targets of ``mode``."""
    return '/exo/stiffness_targets/' + mode


def valve_state_name(joint: str, line: str) -> str:
    """
    Return the name of a line in :data:`VALVE_STATES`: ``<joint>/line_a`` or ``<joint>/line_b``.

    :param joint: joint name, e.g. ``right_j5``.
    :param line: ``'a'`` or ``'b'``.
    """
    return '{}/line_{}'.format(joint, line)


def joint_topic(joint: str, leaf: str) -> str:
    """
    Return ``/exo/<joint>/<leaf>``.

    :param joint: joint name, e.g. ``right_j5``.
    :param leaf: one of pressure_a, pressure_b, valves, effort, stiffness, pressure_targets,
        set_position, tracking_error, drive_state.
    """
    return '/exo/{}/{}'.format(joint, leaf)
