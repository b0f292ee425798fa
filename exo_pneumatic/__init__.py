"""
Pneumatic joint drives for an upper-limb rehabilitation exoskeleton.

The subpackages are the layers (docs/development.md): ``model`` (the paper's drive model),
``plant`` (the simulated plant) and ``control`` (the drive logic) import no ROS, nor does
``sim`` (both in one loop); ``ros`` holds the nodes, thin rclpy wrappers around them;
``session``, ``paper`` and ``bag`` are the applications.
"""

__version__ = '0.1.0'
