"""
The robot description: the package's URDF published once, latched, on ``/robot_description``.

``urdf/exo_pneumatic.urdf`` draws the two arms (illustrative link lengths, masses and inertias;
joint names and limits those of ``config/exo_pneumatic.yaml``).  :class:`RobotDescriptionPublisher`
publishes its text on ``/robot_description`` (``std_msgs/String``) with
:data:`exo_pneumatic.runtime.qos.LATCHED_QOS` (reliable, transient local, depth 1), as
robot_state_publisher does in Jazzy, so that RViz's RobotModel display (description topic) and
Foxglove's URDF layer get the model however late they join; the joint transforms come from
robot_state_publisher reading ``/joint_states``.  Details: docs/drive.md, "Launch and robot
description".
"""

from typing import Any
import xml.etree.ElementTree as ET

from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.package_data import package_file
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
from rclpy.node import Node
from std_msgs.msg import String

URDF_FILE_NAME = 'exo_pneumatic.urdf'
ROBOT_DESCRIPTION = topics.ROBOT_DESCRIPTION


def default_urdf_file() -> str | None:
    """
    Return the package's URDF: the source tree's if run from one, else share/'s.

    :returns: a path, or None when neither exists.
    """
    return package_file('urdf', URDF_FILE_NAME)


def read_urdf(path: str | None) -> str:
    """
    Return the text of the URDF file ``path``, checked to be XML with a ``<robot>`` root.

    :param path: the file.
    :raises ValueError: naming the path, when the file is missing, unreadable, not XML or not
        a URDF.
    """
    if not path:
        raise ValueError('no URDF file: urdf_file is empty and the package has no {}'.format(
            URDF_FILE_NAME))
    try:
        with open(path, encoding='utf-8') as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError('cannot read the URDF file {}: {}'.format(path, error)) from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        raise ValueError('the URDF file {} is not XML: {}'.format(path, error)) from None
    if root.tag != 'robot' or not root.get('name'):
        raise ValueError('the URDF file {} is not a URDF: its root is <{}>, not <robot name=...>'
                         .format(path, root.tag))
    return text


class RobotDescriptionPublisher(Node):
    """
    Publish the URDF once, latched, on ``/robot_description``.

    Parameter ``urdf_file`` (read-only): the file to publish, by default the package's
    (:func:`default_urdf_file`).

    :param node_name: node name.
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: when the file is missing or is not a URDF (the message names it).
    """

    def __init__(self, node_name: str = 'robot_description_publisher', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.urdf_file = declare(self, 'urdf_file', default_urdf_file() or '',
                                 'the URDF file published on /robot_description',
                                 read_only=True)
        self.urdf = read_urdf(self.urdf_file)
        self.publisher = endpoints.publisher(self, contract.ROBOT_DESCRIPTION_TOPIC)
        self.publisher.publish(String(data=self.urdf))
        self.get_logger().info('published {} ({} bytes) on {}'.format(
            self.urdf_file, len(self.urdf), ROBOT_DESCRIPTION))
