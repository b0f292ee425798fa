"""
The drive logic and its fault detection (no ROS; imports ``model`` only, not ``plant``).

``drive_control`` is the per-joint controller (``DriveController``, ``DriveSettings``, the
modes), ``assist`` the assist-as-needed stiffness adaptation it uses, ``fault_monitor`` the
checks of each sample and the actions they take.  See
docs/drive.md and docs/reliability.md.
"""

from exo_pneumatic.control.assist import adapt_stiffness
from exo_pneumatic.control.assist import AssistSettings
from exo_pneumatic.control.drive_control import ASSIST_AS_NEEDED
from exo_pneumatic.control.drive_control import COMMANDED_MODES
from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveOutput
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import LineReference
from exo_pneumatic.control.drive_control import MODES
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.drive_control import validate_mode
from exo_pneumatic.control.fault_monitor import Fault
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import supervised_step

__all__ = [
    'adapt_stiffness', 'ASSIST_AS_NEEDED', 'AssistSettings', 'COMMANDED_MODES',
    'DriveController', 'DriveOutput', 'DriveSettings', 'Fault', 'FaultConfig', 'FaultMonitor',
    'LineReference', 'MODES', 'PATIENT_IN_CHARGE', 'ROBOT_IN_CHARGE', 'supervised_step',
    'validate_mode',
]
