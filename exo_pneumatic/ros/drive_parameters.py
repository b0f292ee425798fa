"""
The parameters of ``joint_drive``: the schema, the settings built from it, and its changes.

The schema is declarative, one table per group, declared on a
:class:`~exo_pneumatic.ros.drive_node.JointDrive` in this order:

* ``joint``, ``geometry.*`` and ``<joint>.<field>`` for :data:`SPEC_FIELDS`
  (:mod:`exo_pneumatic.runtime.node_parameters`, shared with the plant);
* :data:`CYCLE_PARAMETERS`: the rates and timeouts of the cycle, the mode at start;
* :data:`TUNING`: the :class:`~exo_pneumatic.control.drive_control.DriveSettings` fields that
  may change while the drive runs;
* :data:`ASSIST`: ``assist.<field>``, the
  :class:`~exo_pneumatic.control.assist.AssistSettings` of assist_as_needed (writable);
* ``fault_monitor.<field>`` for every :class:`~exo_pneumatic.control.fault_monitor.FaultConfig`
  field (read-only);
* :data:`SUPERVISION_PARAMETERS`: diagnostics, the valve link, the graph checks, autostart.

:class:`DriveParameters` declares them, sets the node attribute each entry of the two node
tables names (``drive.stale_timeout_s``, ``drive.aux_divider``, ...), builds the drive's
``DriveSettings`` and ``FaultConfig``, and holds the set-parameters callbacks: a change that
``DriveSettings`` refuses is rejected before anything changes; an accepted one rebuilds the
settings of the controller and the fault monitor, sets the stiffness target of a stiffness
parameter, and copies a writable node parameter to its attribute.  Nothing here runs in the
control cycle, which reads plain attributes of the node.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
from typing import TYPE_CHECKING

from exo_pneumatic.control.assist import AssistSettings
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.node_parameters import declare_geometry
from exo_pneumatic.runtime.node_parameters import declare_joint
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

if TYPE_CHECKING:  # the annotations only (drive_node imports this module)
    from exo_pneumatic.ros.drive_node import JointDrive

JOINT_DESCRIPTION = 'the joint this drive runs: left_j1 ... right_j6'

SPEC_FIELDS = ('lower_rad', 'upper_rad', 'stroke_centre_rad', 'set_position_rad', 'mass_kg',
               'com_m', 'horizontal_rad', 'inertia_kgm2', 'viscous_nms_per_rad', 'coulomb_nm')
"""The :class:`~exo_pneumatic.model.joints.JointSpec` fields a drive declares (read-only)."""

# parameter -> (JointDrive attribute, default, description, low, high, read only)
CYCLE_PARAMETERS = {
    'control_rate_hz': ('control_rate_hz', 200.0,
                        'control rate, Hz (one cycle per joint state sample at most this '
                        'often)', 1.0, 2000.0, True),
    'stale_timeout_s': ('stale_timeout_s', 0.025,
                        'inputs older than this put the drive in its safe state, s (default 5 '
                        'periods at 200 Hz)', 0.002, 10.0, False),
    'aux_publish_divider': ('aux_divider', 10,
                            'publish pressure targets, set position and tracking error every N '
                            'cycles', 1, 1000, True),
    'valve_keepalive_s': ('valve_keepalive_s', 0.04,
                          'valve commands are published when they change and at least this '
                          'often, s (0 = every cycle, as a lockstep plant needs; keep it below '
                          'the valve timeout of the plant or driver, 0.1 s)', 0.0, 1.0, False),
    'initial_mode': ('initial_mode', PATIENT_IN_CHARGE, 'mode until /exo/mode says otherwise',
                     None, None, True),
}

# parameter -> (DriveSettings field, default, description, low, high)
TUNING = {
    'vacuum_floor_pa': ('p_floor_pa', 5e3, 'lowest line pressure ever commanded, Pa abs',
                        0.0, 99e3),
    'supply_ceiling_pa': ('p_ceil_pa', 600e3, 'highest line pressure ever commanded, Pa abs',
                          101e3, 1.0e6),
    'tolerance_pa': ('tolerance_pa', 1.5e3, 'a closed line further than this is re-trimmed, Pa',
                     100.0, 50e3),
    'patient_stiffness_nm_per_rad': ('patient_stiffness_nm_per_rad', 0.0,
                                     'stiffness asked for in patient_in_charge (0 = least)',
                                     0.0, 100.0),
    'robot_stiffness_nm_per_rad': ('robot_stiffness_nm_per_rad', 15.0,
                                   'stiffness asked for in robot_in_charge, N m/rad',
                                   0.0, 100.0),
    'robot_damping_nms_per_rad': ('robot_damping_nms_per_rad', 0.0,
                                  'damping added in robot_in_charge, N m s/rad', 0.0, 20.0),
    'follow_threshold_rad': ('follow_threshold_rad', 0.1,
                             'patient_in_charge re-traps beyond this deviation, rad', 0.005, 1.0),
    'max_torque_step_nm': ('max_torque_step_nm', 0.5,
                           'bound on the reference torque change per cycle, N m', 0.01, 5.0),
    'ramp_rate_pa_s': ('ramp_rate_pa_s', 100e3, 'rate of a line reference change, Pa/s',
                       1e3, 5e6),
    'robot_max_velocity_rad_s': ('robot_max_velocity_rad_s', 0.6,
                                 'speed of the robot_in_charge set position, rad/s', 0.01, 5.0),
    'robot_max_lead_rad': ('robot_max_lead_rad', 0.25,
                           'the robot set position moves on only while it leads the joint by '
                           'less than this (a held-back joint is not wound up), rad (0 = no '
                           'bound)', 0.0, 2.0),
    'robot_max_acceleration_rad_s2': ('robot_max_acceleration_rad_s2', 2.0,
                                      'the robot set position decelerates into its goal at '
                                      'this rate, rad/s^2 (0 = no ramp)', 0.0, 100.0),
    'slow_zone_rad': ('slow_zone_rad', 0.15,
                      'robot_in_charge slows within this distance of the range ends, rad',
                      0.0, 1.0),
    'patient_viscous_gain': ('patient_viscous_gain', 0.5,
                             "fraction of the joint's viscous friction the patient_in_charge "
                             'torque servo cancels', 0.0, 1.0),
    'patient_coulomb_gain': ('patient_coulomb_gain', 0.5,
                             "fraction of the joint's Coulomb friction the patient_in_charge "
                             'torque servo cancels', 0.0, 1.0),
    'patient_inertia_gain': ('patient_inertia_gain', 0.5,
                             "fraction of the joint's inertia the patient_in_charge torque "
                             'servo cancels (filtered acceleration)', 0.0, 1.0),
    'coulomb_velocity_rad_s': ('coulomb_velocity_rad_s', 0.05,
                               "the Coulomb compensation is F_c tanh(q' / this), rad/s",
                               0.001, 1.0),
    'acceleration_filter_s': ('acceleration_filter_s', 0.02,
                              'time constant of the low-pass filter on the acceleration, s',
                              0.001, 1.0),
    'patient_tolerance_pa': ('patient_tolerance_pa', 1.5e3,
                             'tolerance of the patient_in_charge torque servo, Pa', 100.0,
                             50e3),
    'patient_hold_stiffness_nm_per_rad': ('patient_hold_stiffness_nm_per_rad', 3.0,
                                          'patient_in_charge spring towards an anchor the '
                                          'joint drags along beyond the hold band (holds a '
                                          'relaxed arm), N m/rad', 0.0, 20.0),
    'patient_hold_band_rad': ('patient_hold_band_rad', 0.02,
                              'the anchor of that spring follows the joint this far behind, '
                              'rad', 0.0, 0.5),
    'patient_servo_engage_velocity_rad_s': ('patient_servo_engage_velocity_rad_s', 0.08,
                                            'the patient_in_charge torque servo engages when '
                                            'the joint moves faster than this, rad/s', 0.001,
                                            2.0),
    'patient_servo_release_velocity_rad_s': ('patient_servo_release_velocity_rad_s', 0.04,
                                             '... stays engaged while it moves faster than '
                                             'this, rad/s', 0.0, 2.0),
    'patient_servo_creep_rad': ('patient_servo_creep_rad', 0.02,
                                '... or when it has crept this far from where its chambers '
                                'were trapped, rad', 0.001, 0.5),
    'patient_servo_still_rad': ('patient_servo_still_rad', 0.005,
                                '... or while it moves more than this within a linger (a '
                                'creep the velocity noise hides), rad', 0.0, 0.5),
    'patient_servo_linger_s': ('patient_servo_linger_s', 0.3,
                               '... lets go this long after (then the trapped air holds '
                               'the joint, valves closed), s', 0.0, 10.0),
    'velocity_filter_s': ('velocity_filter_s', 0.02,
                          'the measured velocity goes through a first-order low-pass filter of '
                          'this time constant before the drive uses it (a driver differentiates '
                          'noisy, quantised encoder positions), s (0: as measured)', 0.0, 1.0),
    'patient_servo_max_latency_s': ('patient_servo_max_latency_s', 0.03,
                                    'the torque servo acts only while the command path is '
                                    'known to act within this; on a slower one the trapped '
                                    'air holds the joint, s', 0.0, 1.0),
    'patient_servo_switch_latency_s': ('patient_servo_switch_latency_s', 0.01,
                                       'after a switch from another mode, on a command path '
                                       'slower than this, the servo waits for the end of the '
                                       "lines' ramp down, s", 0.0, 1.0),
}

_ASSIST_DEFAULTS = AssistSettings()

# parameter -> (AssistSettings field, default, description, low, high)
ASSIST = {
    'assist.gain_nm_per_rad2_s': ('gain_nm_per_rad2_s', _ASSIST_DEFAULTS.gain_nm_per_rad2_s,
                                  'assist_as_needed: stiffness rise per rad of tracking error '
                                  'beyond the deadband, N m/rad per (rad s)', 0.0, 1000.0),
    'assist.forgetting_time_s': ('forgetting_time_s', _ASSIST_DEFAULTS.forgetting_time_s,
                                 'assist_as_needed: time constant of the decay to the '
                                 'patient_in_charge stiffness, s', 0.05, 600.0),
    'assist.deadband_rad': ('deadband_rad', _ASSIST_DEFAULTS.deadband_rad,
                            'assist_as_needed: tracking errors up to this do not raise the '
                            'stiffness, rad', 0.0, 0.5),
    'assist.max_rate_nm_per_rad_s': ('max_rate_nm_per_rad_s',
                                     _ASSIST_DEFAULTS.max_rate_nm_per_rad_s,
                                     'assist_as_needed: bound on the stiffness change, '
                                     'N m/rad per s', 0.1, 1000.0),
    'assist.max_stiffness_nm_per_rad': ('max_stiffness_nm_per_rad',
                                        _ASSIST_DEFAULTS.max_stiffness_nm_per_rad,
                                        'assist_as_needed: ceiling of the adapted stiffness '
                                        '(its stiffness target), N m/rad', 0.0, 100.0),
}

STIFFNESS_MODES = {'patient_stiffness_nm_per_rad': PATIENT_IN_CHARGE,
                   'robot_stiffness_nm_per_rad': ROBOT_IN_CHARGE,
                   'assist.max_stiffness_nm_per_rad': ASSIST_AS_NEEDED}
"""The tuning parameters that, when set, also set that mode's stiffness target."""


def _with(values: Mapping[str, float],
          table: Mapping[str, tuple[str, float, str, float, float]],
          params: list[Parameter]) -> dict[str, float]:
    """Return ``values`` (``{field: value}``) updated by the ``params`` that ``table`` names."""
    updated = dict(values)
    for param in params:
        if param.name in table:
            updated[table[param.name][0]] = param.value
    return updated


FAULT_MONITOR_DESCRIPTION = 'fault detection threshold (docs/reliability.md)'

# parameter -> (JointDrive attribute, default, description, low, high, read only)
SUPERVISION_PARAMETERS = {
    'diagnostics_period_s': ('diagnostics_period_s', 1.0,
                             'period of the /diagnostics status, s (node clock)', 0.05, 60.0,
                             True),
    'valve_link_settle_s': ('valve_link_settle_s', 0.1,
                            'after the plant or driver subscribed to the valve commands, wait '
                            'this long before acting (its side of the match may lag), s '
                            '(drive clock)', 0.0, 10.0, False),
    'graph_check_period_s': ('graph_check_period_s', 0.25,
                             'how often the graph is checked for a second publisher of this '
                             "drive's topics, s", 0.01, 10.0, True),
    'autostart': ('autostart', True,
                  'configure and activate at start (false: wait for a lifecycle manager)',
                  None, None, True),
}

LIVE_ATTRIBUTES = {name: entry[0]
                   for table in (CYCLE_PARAMETERS, SUPERVISION_PARAMETERS)
                   for name, entry in table.items() if not entry[5]}
"""The writable node parameters: a set copies the value to this attribute of the node."""


class DriveParameters:
    """
    The declared parameters of one drive, its settings, and its set-parameters callbacks.

    Construction declares the whole schema (see the module), sets the node attributes of
    :data:`CYCLE_PARAMETERS` and :data:`SUPERVISION_PARAMETERS`, and builds :attr:`settings`
    and :attr:`fault_config`; the node builds its controller and fault monitor from them and
    registers :meth:`validate` and :meth:`apply`.

    :param node: the drive (its ``settings``, ``controller`` and ``monitor`` are updated by
        :meth:`apply`).
    :param joint: the default of the ``joint`` parameter.
    :raises ValueError: when the joint or the parameters are invalid.
    """

    def __init__(self, node: JointDrive, joint: str) -> None:
        self.node = node
        self.joint = declare(node, 'joint', joint, JOINT_DESCRIPTION, read_only=True)
        validate_joint_name(self.joint)
        self.geometry = declare_geometry(node)
        self.spec = declare_joint(node, self.joint, fields=SPEC_FIELDS)
        self._declare_attributes(CYCLE_PARAMETERS)
        self.control_period_s = 1.0 / node.control_rate_hz
        self.tuning: dict[str, float] = {}
        for name, (field, default, text, low, high) in TUNING.items():
            self.tuning[field] = declare(node, name, default, text, low, high)
        self.assist: dict[str, float] = {}
        for name, (field, default, text, low, high) in ASSIST.items():
            self.assist[field] = declare(node, name, default, text, low, high)
        self.settings = self._settings(self.tuning)
        defaults = FaultConfig()
        self.fault_config = FaultConfig(**{
            field.name: declare(node, 'fault_monitor.' + field.name,
                                getattr(defaults, field.name), FAULT_MONITOR_DESCRIPTION,
                                read_only=True)
            for field in dataclasses.fields(FaultConfig)})
        self._declare_attributes(SUPERVISION_PARAMETERS)

    def _declare_attributes(
            self, table: Mapping[str, tuple[str, object, str, float | None, float | None,
                                            bool]]) -> None:
        for name, (attribute, default, text, low, high, read_only) in table.items():
            setattr(self.node, attribute,
                    declare(self.node, name, default, text, low, high, read_only=read_only))

    def _settings(self, tuning: Mapping[str, float],
                  assist: Mapping[str, float] | None = None) -> DriveSettings:
        return DriveSettings(geometry=self.geometry, control_period_s=self.control_period_s,
                             assist=AssistSettings(**(self.assist if assist is None else assist)),
                             **tuning)

    def validate(self, params: list[Parameter]) -> SetParametersResult:
        """
        Accept or reject a set (the on-set-parameters callback), changing nothing.

        rclpy has checked the ranges; a combination :class:`DriveSettings` or
        :class:`AssistSettings` refuses is rejected here, before anything changes.

        :param params: the :class:`rclpy.parameter.Parameter` list being set.
        :returns: a ``SetParametersResult``.
        """
        try:
            self._settings(_with(self.tuning, TUNING, params),
                           _with(self.assist, ASSIST, params))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def apply(self, params: list[Parameter]) -> None:
        """
        Apply an accepted set (the post-set-parameters callback).

        The settings of the node, its controller and its monitor are rebuilt; only a
        stiffness parameter changes its mode's stiffness target (what the mode manager sent
        stays otherwise), and a writable node parameter is copied to its attribute.

        :param params: the :class:`rclpy.parameter.Parameter` list that was set.
        """
        node = self.node
        self.tuning = _with(self.tuning, TUNING, params)
        self.assist = _with(self.assist, ASSIST, params)
        self.settings = self._settings(self.tuning)
        node.settings = self.settings
        node.controller.settings = self.settings
        node.monitor.settings = self.settings
        for param in params:
            if param.name in STIFFNESS_MODES:
                node.controller.stiffness_targets[STIFFNESS_MODES[param.name]] = param.value
            elif param.name in LIVE_ATTRIBUTES:
                setattr(node, LIVE_ATTRIBUTES[param.name], param.value)
        node.parameters_changed()
