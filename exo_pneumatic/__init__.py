"""
Pneumatic joint drives for an upper-limb rehabilitation exoskeleton.

The physics (``geometry``, ``chamber``, ``gravity``, ``profiles``, ``solver``, ``plant_model``,
``drive_control``) imports no ROS; the nodes (``*_node``, ``bringup``, ``session``) are thin
rclpy wrappers around it.
"""

__version__ = '0.1.0'
