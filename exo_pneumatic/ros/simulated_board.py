"""
The simulated boards: the package's plant behind the driver template's I/O interface.

:class:`SimulatedBoard` is a :class:`~exo_pneumatic.ros.driver_template.DriverIO` over a
:class:`~exo_pneumatic.plant.integrator.PneumaticPlant` of the joints' default specs (the
paper's geometry, :func:`exo_pneumatic.model.joints.default_spec`): the plant is integrated
up to the monotonic time of each read, so the template runs against it in real time as it
would against a lab's boards.  It is the template's default I/O, the tests' fake and an
example of what a lab writes.  Like ``sim_plant`` it holds each joint on a brake from its
start until ``brake_s`` after the first valve a drive opens (an arm resting supported while
the drive builds its pressures).
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
import time

from exo_pneumatic.model.geometry import PAPER_GEOMETRY
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.plant.brakes import StartupBrakes
from exo_pneumatic.plant.hardware import HardwareProfile
from exo_pneumatic.plant.hardware import IDEAL
from exo_pneumatic.plant.integrator import PneumaticPlant
from exo_pneumatic.plant.physical_parameters import plant_params
from exo_pneumatic.ros.driver_template import DriverIO

MAX_CATCH_UP_S = 0.1
"""At most this much simulated time per read: after a longer pause the plant falls behind."""
CALLS_KEPT = 10000
"""How many :meth:`SimulatedBoard.set_valves` calls the board remembers."""


class SimulatedBoard(DriverIO):
    """
    The plant as boards: encoders, transducers and valves of the given joints.

    :param joints: the joints.
    :param hardware: the plant's hardware model (default :data:`exo_pneumatic.plant.hardware.
        IDEAL`).
    :param brake_s: how long a joint stays braked after its first open valve, s.
    :param step_s: the plant's integration step, s.
    """

    def __init__(self, joints: Sequence[str], hardware: HardwareProfile = IDEAL,
                 brake_s: float = 3.0, step_s: float = 0.001) -> None:
        super().__init__(joints)
        specs = [default_spec(joint) for joint in self.joints]
        self.plant = PneumaticPlant(
            [plant_params(spec, PAPER_GEOMETRY) for spec in specs], step_s=step_s,
            initial_positions_rad=[spec.set_position_rad for spec in specs],
            hardware=hardware)
        self.brakes = StartupBrakes(self.plant, brake_s)
        self.calls: collections.deque[tuple[float, int, int, int]] = collections.deque(
            maxlen=CALLS_KEPT)
        """The last :meth:`set_valves` calls: ``(plant time s, joint, code_a, code_b)``."""
        self.closed = False
        self._origin_s = time.monotonic()

    def catch_up(self) -> None:
        """Integrate the plant up to now (at most :data:`MAX_CATCH_UP_S` at once)."""
        plant = self.plant
        behind = time.monotonic() - self._origin_s - plant.time_s
        if behind > MAX_CATCH_UP_S:
            self._origin_s += behind - MAX_CATCH_UP_S
            behind = MAX_CATCH_UP_S
        steps = int(behind / plant.step_s)
        if steps > 0:
            plant.advance(steps * plant.step_s)
        if self.brakes.active:
            self.brakes.release_due()

    def read_encoders(self) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        """Return the encoders' positions, the velocities and the pneumatic torques."""
        self.catch_up()
        plant = self.plant
        return (plant.measured_positions_rad().tolist(),
                plant.measured_velocities_rad_s().tolist(), plant.pneumatic_torque_nm.tolist())

    def read_pressures(self) -> tuple[Sequence[float], Sequence[float]]:
        """Return the transducers' readings of line a and line b, Pa absolute."""
        self.catch_up()
        line_a, line_b = self.plant.measured_pressures_pa()
        return line_a.tolist(), line_b.tolist()

    def set_valves(self, joint: int, code_a: int, code_b: int) -> None:
        """Command one joint's valves at the plant's present time."""
        self.catch_up()
        self.plant.set_valves(joint, code_a, code_b)
        self.calls.append((self.plant.time_s, joint, code_a, code_b))
        self.brakes.commanded(joint, code_a, code_b)

    def pressure_variance_pa2(self) -> float:
        """Return the transducers' noise and rounding variance, Pa^2."""
        sensor = self.plant.hardware.pressure
        return sensor.noise_std_pa ** 2 + sensor.resolution_pa ** 2 / 12.0

    def close(self) -> None:
        """Note that the driver released the boards."""
        self.closed = True
