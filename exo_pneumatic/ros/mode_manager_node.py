"""
``mode_manager``: patient in charge or robot in charge, for every drive at once.

Users request a mode on ``/exo/mode_request`` (``std_msgs/String``: ``patient_in_charge`` or
``robot_in_charge``); anything else is rejected with a log line naming the allowed values and
the active mode does not change.  The active mode is latched on ``/exo/mode`` (reliable,
transient local, depth 1), so a late joiner or a restarted drive learns it at once.

The targets of each mode are split between the manager and the drives:

* the manager publishes, latched, the stiffness each joint must have in each mode on
  ``/exo/stiffness_targets/<mode>`` (``sensor_msgs/JointState``: ``name`` = joints,
  ``effort`` = stiffness in N m/rad; 0 = the least the drive can make);
* each drive computes its torque target from its own gravity model (compensation at its set
  position) and, in robot_in_charge, from the commanded position.

Switching is bumpless in the drives: their chamber references ramp from the measured state
at a bounded torque change per cycle, and a request during a transition retargets the ramp
from wherever it is (the last request wins, deterministically).
"""


from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.drive_control import validate_mode
from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.ros import spinning
from exo_pneumatic.ros import topics
from exo_pneumatic.ros.params import declare
from exo_pneumatic.ros.qos import COMMAND_QOS
from exo_pneumatic.ros.qos import LATCHED_QOS
from exo_pneumatic.ros.rejections import RejectionLog
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

DEFAULT_STIFFNESS_NM_PER_RAD = {PATIENT_IN_CHARGE: 0.0, ROBOT_IN_CHARGE: 15.0}


class ModeManager(Node):
    """
    The mode manager.

    :param node_name: node name (default ``mode_manager``).
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: for an invalid initial mode or joint list.
    """

    def __init__(self, node_name='mode_manager', **kwargs):
        super().__init__(node_name, **kwargs)
        initial = declare(self, 'initial_mode', PATIENT_IN_CHARGE,
                          'mode at start-up: patient_in_charge or robot_in_charge',
                          read_only=True)
        validate_mode(initial)
        names = declare(self, 'joint_names', list(JOINT_NAMES),
                        'joints the stiffness targets are published for', read_only=True)
        for name in names:
            validate_joint_name(name)
        self.joint_names = list(names)
        self.stiffness = {}
        for mode in MODES:
            self.stiffness[mode] = declare(
                self, '{}.stiffness_nm_per_rad'.format(mode), DEFAULT_STIFFNESS_NM_PER_RAD[mode],
                'stiffness every joint is asked for in {} (0 = least), N m/rad'.format(mode),
                0.0, 100.0)
        self.rejections = RejectionLog(self.get_logger().warning)
        self._pub_mode = self.create_publisher(String, topics.MODE, LATCHED_QOS)
        self._pub_targets = {mode: self.create_publisher(
            JointState, topics.stiffness_targets(mode), LATCHED_QOS) for mode in MODES}
        self.create_subscription(String, topics.MODE_REQUEST, self._on_request, COMMAND_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.mode = initial
        self.switches = 0
        for mode in MODES:
            self._publish_targets(mode)
        self._pub_mode.publish(String(data=self.mode))
        self.get_logger().info('active mode: {}'.format(self.mode))

    def _publish_targets(self, mode):
        self._pub_targets[mode].publish(JointState(
            name=self.joint_names, effort=[float(self.stiffness[mode])] * len(self.joint_names)))

    def _on_set_parameters(self, params):
        for param in params:
            for mode in MODES:
                if param.name == '{}.stiffness_nm_per_rad'.format(mode):
                    self.stiffness[mode] = float(param.value)
                    self._publish_targets(mode)
        return SetParametersResult(successful=True)

    def _on_request(self, msg):
        try:
            mode = validate_mode(msg.data)
        except ValueError:
            self.rejections.reject('mode_request: unknown mode',
                                   '{!r}; allowed values: {}'.format(msg.data, ', '.join(MODES)))
            return
        if mode == self.mode:
            # A repeated request re-asserts the active mode (no switch): the manager is the
            # authority, so drives that another publisher of /exo/mode misled converge again.
            self._pub_mode.publish(String(data=mode))
            return
        self.request(mode)

    def request(self, mode):
        """
        Switch to ``mode`` and publish it.

        :raises ValueError: for an unknown mode.
        """
        validate_mode(mode)
        self.mode = mode
        self.switches += 1
        self._pub_mode.publish(String(data=mode))
        self.get_logger().info('active mode: {}'.format(mode))


def main(args=None):
    """Run the mode manager (``ros2 run exo_pneumatic mode_manager``)."""
    return spinning.run_node('mode_manager', ModeManager, args=args)
