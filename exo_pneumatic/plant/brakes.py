"""
The start-up brakes: each joint held until its drive has had time to build its pressures.

A joint is braked from the start and until ``brake_s`` after the first valve its drive opens:
a plant (or a simulated board) started before its drives, or with drives that hold, keeps
the arm held, as an arm resting supported would be.  One place for this rule: ``sim_plant``
(``ros/plant_node.py``) and the driver template's simulated board (``ros/simulated_board.py``).
"""

from __future__ import annotations

from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.plant.integrator import PneumaticPlant


class StartupBrakes:
    """
    The start-up brakes of a plant's joints.

    :param plant: the plant; every joint is braked now when ``brake_s`` > 0.
    :param brake_s: how long a joint stays braked after its first open valve, s (simulated).
    """

    def __init__(self, plant: PneumaticPlant, brake_s: float) -> None:
        self.plant = plant
        self.brake_s = brake_s
        self.first_open_s: list[float | None] = [None] * len(plant.braked)
        """When each joint's drive first opened a valve (plant time, s), None before."""
        if brake_s > 0.0:
            for i in range(len(plant.braked)):
                plant.set_brake(i, True)

    @property
    def active(self) -> bool:
        """Return whether a joint is still braked."""
        return bool(self.plant.braked.any())

    def commanded(self, joint: int, code_a: int, code_b: int) -> None:
        """Note a joint's valve command given now: the first open one starts its brake time."""
        if self.first_open_s[joint] is None and (code_a != CLOSED or code_b != CLOSED):
            self.first_open_s[joint] = self.plant.time_s

    def release_due(self) -> list[int]:
        """Release the joints whose brake time is over; return them."""
        plant = self.plant
        now = plant.time_s + 1e-9
        due = [i for i, first in enumerate(self.first_open_s)
               if first is not None and plant.braked[i]
               and now >= max(first, 0.0) + self.brake_s]
        for i in due:
            plant.set_brake(i, False)
        return due

    def release_all(self) -> bool:
        """Release every joint's brake now; return whether one was braked."""
        braked = self.active
        for i in range(len(self.plant.braked)):
            self.plant.set_brake(i, False)
        return braked
