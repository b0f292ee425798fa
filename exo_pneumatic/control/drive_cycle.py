"""
One control cycle of a drive on an accepted sample, the valve link included (no ROS).

The drive node (``ros/drive_node.py``) and the ROS-free loop over a lossy link
(``sim/loop.py``) run the same cycle: the controller under its fault monitor
(:func:`~exo_pneumatic.control.fault_monitor.supervised_step`), then the valve link's verdict
(:meth:`~exo_pneumatic.control.drive_inputs.DriveInputs.after_cycle`): a fault that looks like
commands not yet applied resets the monitor and holds for a retry, one taken as real holds, and
a fault hold holds.  :func:`drive_cycle` is that decision, in one place; the owner acts on the
:class:`CycleResult` (publishes the output, or enters its safe state with the reason:
:func:`hold_drive`, then it sends the closed valves).
"""

from __future__ import annotations

from typing import NamedTuple

from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveOutput
from exo_pneumatic.control.drive_inputs import DriveInputs
from exo_pneumatic.control.drive_inputs import RETRY_REASON
from exo_pneumatic.control.drive_inputs import Sample
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import supervised_step
from exo_pneumatic.model.valve_codes import CLOSED


class CycleResult(NamedTuple):
    """
    What one cycle gives its owner.

    :param output: the controller's output to send (None when holding).
    :param hold: the reason to hold, valves closed (None when running).
    :param fault_hold: the monitor's hold reason when a fault holds the drive (else None).
    """

    output: DriveOutput | None
    hold: str | None
    fault_hold: str | None


def drive_cycle(controller: DriveController, monitor: FaultMonitor, inputs: DriveInputs,
                sample: Sample, now_s: float) -> CycleResult:
    """
    Run one cycle on ``sample`` and decide, with the valve link, whether the drive runs.

    :param now_s: the drive's clock, s (the valve link's retry timer).
    """
    controller.link_loss_share = inputs.sample_loss_share
    out, fault = supervised_step(controller, monitor, sample.stamp_s, sample.position_rad,
                                 sample.velocity_rad_s, sample.pa_pa, sample.pb_pa,
                                 observe=sample.paired)
    link = inputs.after_cycle(out is not None, [f.kind for f in monitor.faults.values()],
                              sample.pa_pa, sample.pb_pa, now_s)
    if link == 'retry':
        # Until a command has shown in the pressures, a line that does not answer may be a
        # plant or driver that does not take the commands yet.
        monitor.reset()
        controller.set_lost_lines(())
        return CycleResult(None, RETRY_REASON, None)
    reason = monitor.hold_reason
    if link == 'latched' and reason is not None:
        return CycleResult(None, 'fault: ' + reason, reason)
    if out is None:
        return CycleResult(None, 'fault: {}'.format(fault), fault)
    return CycleResult(out, None, None)


def hold_drive(controller: DriveController, monitor: FaultMonitor | None) -> None:
    """
    Put a drive's controller and monitor in the safe state: valves closed from now on.

    The controller holds (a bumpless resync when it runs again); the valves may have been open
    until now, so the monitor's next sample starts a new comparison, and closed is the command
    it judges by.  The owner sends the closed valves.
    """
    controller.hold()
    if monitor is not None:
        monitor.interrupt()
        monitor.commanded(CLOSED, CLOSED)
