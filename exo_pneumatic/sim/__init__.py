"""
The closed loop of drives and plant without ROS, above both ``plant`` and ``control``.

``loop.ClosedLoop`` steps the same ``DriveController`` objects the drive nodes wrap against the
same ``PneumaticPlant`` the plant node wraps, in one thread; it is the only place below the ROS
layer that needs both.
"""

from exo_pneumatic.sim.loop import ClosedLoop

__all__ = ['ClosedLoop']
