"""
One drive cycle with the valve link's verdict (control/drive_cycle.py), without ROS.

A plant that never applies the commands (the pressures do not move whatever the valves):
the monitor's fault is taken for a valve link not up yet, the monitor reset and the drive held
for a retry, until the last attempt takes it as real and holds for the fault.
"""

from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import ROBOT_IN_CHARGE
from exo_pneumatic.control.drive_cycle import drive_cycle
from exo_pneumatic.control.drive_cycle import RETRY_REASON
from exo_pneumatic.control.drive_inputs import DriveInputs
from exo_pneumatic.control.drive_inputs import InputSettings
from exo_pneumatic.control.drive_inputs import LINK_ATTEMPTS
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.model.joints import default_spec

PERIOD_S = 0.005


def _drive():
    spec = default_spec('right_j5')
    settings = DriveSettings()
    controller = DriveController(spec, settings, mode=ROBOT_IN_CHARGE)
    monitor = FaultMonitor(spec, settings, FaultConfig())
    controller.command_path = monitor.path
    inputs = DriveInputs(InputSettings(wall_watchdog=False))
    inputs.active = True
    inputs.valve_subscribers(1)
    return controller, monitor, inputs


def test_a_plant_that_never_applies_the_commands_is_retried_then_latched():
    controller, monitor, inputs = _drive()
    holds = []
    t = 0.0
    # The lines stay where they are (a plant that takes no command): robot_in_charge wants
    # them far higher, so its valves open and nothing moves.
    while t < 10.0 and (not holds or not holds[-1].startswith('fault')):
        t += PERIOD_S
        for line, value in enumerate((20e3, 20e3)):
            inputs.pressure(line, value, t, t, t)
        verdict = inputs.joint_state(t, 0.0, 0.0, t, t)
        if verdict.sample is None:
            continue
        result = drive_cycle(controller, monitor, inputs, verdict.sample, t)
        if result.hold is not None:
            holds.append(result.hold)
            if result.hold == RETRY_REASON:
                assert monitor.faults == {} and controller.lost_lines == frozenset()
        else:
            assert result.output is not None
    assert holds.count(RETRY_REASON) == LINK_ATTEMPTS - 1, holds
    assert holds[-1].startswith('fault: ') and monitor.faults, holds
