"""
The closed loop without ROS: drives and plant stepped in lockstep, in one thread.

The same :class:`~exo_pneumatic.control.drive_control.DriveController` objects that the drive
nodes wrap, against the same :class:`~exo_pneumatic.plant.plant_model.PneumaticPlant` the plant
node wraps, exchanging what the topics would carry (positions, velocities, pressures, valve
codes).  Deterministic and much faster than real time: for studies, tuning and the tests
that need many simulated seconds.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from collections.abc import Iterable
from collections.abc import Mapping
from typing import Any

from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveOutput
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import supervised_step
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.plant.params import plant_params
from exo_pneumatic.plant.params import ValveSupply
from exo_pneumatic.plant.plant_model import PneumaticPlant
import numpy as np
import numpy.typing as npt


class ClosedLoop:
    """
    Drives and plant in lockstep at ``rate_hz``.

    :param joints: joint names, or :class:`JointSpec` objects.
    :param settings: the drives' :class:`DriveSettings`.
    :param rate_hz: control rate, Hz.
    :param mode: initial mode.
    :param plant_overrides: JointPlantParams fields applied to every joint.
    :param plant_kwargs: keyword arguments of :class:`PneumaticPlant` (noise, seed, step).
    :param supply: the plant's :class:`ValveSupply`.
    :param startup_brake_s: joints are braked for this much simulated time at start, s.
    :param supervised: run each drive under its :class:`FaultMonitor` through
        :func:`supervised_step`, as the drive node does (:attr:`monitors`, :attr:`holds`).
    :param fault_config: the monitors' thresholds (with ``supervised``).
    :param command_delay_cycles: the plant applies each valve command this many cycles late
        (a slow command path: DDS, a driver, a network); 0: in the cycle it is sent.

    Set :attr:`holding` to put every drive in its safe state (valves closed, the controller
    and monitor told so) as a drive node does while its input is stale or in conflict.
    """

    def __init__(self, joints: Iterable[str | JointSpec], settings: DriveSettings | None = None,
                 rate_hz: float = 200.0, mode: str = PATIENT_IN_CHARGE,
                 plant_overrides: Mapping[str, Any] | None = None,
                 plant_kwargs: Mapping[str, Any] | None = None, supply: ValveSupply | None = None,
                 startup_brake_s: float = 3.0, supervised: bool = False,
                 fault_config: FaultConfig | None = None, command_delay_cycles: int = 0) -> None:
        if isinstance(command_delay_cycles, bool) or not isinstance(command_delay_cycles, int) \
                or command_delay_cycles < 0:
            raise ValueError('command_delay_cycles must be an int >= 0, got {!r}'.format(
                command_delay_cycles))
        self.specs = [default_spec(j) if isinstance(j, str) else j for j in joints]
        if settings is None:
            settings = DriveSettings(control_period_s=1.0 / rate_hz)
        self.settings = settings
        self.rate_hz = rate_hz
        self.controllers = [DriveController(spec, settings, mode=mode) for spec in self.specs]
        params = [plant_params(spec, settings.geometry, **(plant_overrides or {}))
                  for spec in self.specs]
        kwargs = dict(plant_kwargs or {})
        kwargs.setdefault('initial_positions_rad', [s.set_position_rad for s in self.specs])
        self.plant = PneumaticPlant(params, supply=supply or ValveSupply(), **kwargs)
        self.outputs: list[DriveOutput | None] = [None] * len(self.specs)
        self.monitors: list[FaultMonitor] = []
        if supervised:
            self.monitors = [FaultMonitor(c.spec, c.settings, fault_config or FaultConfig())
                             for c in self.controllers]
        # the reason each supervised drive holds for a fault (None: running)
        self.holds: list[str | None] = [None] * len(self.specs)
        self.holding = False
        self._pending: collections.deque[list[tuple[int, int]]] = collections.deque()
        self.command_delay_cycles = command_delay_cycles
        self.startup_brake_s = startup_brake_s
        for i in range(len(self.specs)):
            self.plant.set_brake(i, startup_brake_s > 0.0)

    def index(self, name: str) -> int:
        """Return the index of joint ``name``."""
        return [s.name for s in self.specs].index(name)

    def set_mode(self, mode: str) -> None:
        """Switch every drive to ``mode``."""
        for controller in self.controllers:
            controller.set_mode(mode)

    def cycle(self) -> None:
        """Run one control cycle: measure, control, command the valves, advance the plant."""
        plant = self.plant
        pa, pb = plant.measured_pressures_pa()
        q = plant.measured_positions_rad()
        qd = plant.velocities_rad_s
        t = plant.time_s
        commands = []
        for i, controller in enumerate(self.controllers):
            monitor = self.monitors[i] if self.monitors else None
            if self.holding:
                controller.hold()
                if monitor is not None:
                    monitor.interrupt()
                    monitor.commanded(CLOSED, CLOSED)
                out = self.holds[i] = None
            elif monitor is not None:
                out, self.holds[i] = supervised_step(controller, monitor, t, float(q[i]),
                                                     float(qd[i]), float(pa[i]), float(pb[i]))
            else:
                out = controller.step(t, float(q[i]), float(qd[i]), float(pa[i]), float(pb[i]))
            self.outputs[i] = out
            commands.append((CLOSED, CLOSED) if out is None else (out.valve_a, out.valve_b))
        self._pending.append(commands)
        if len(self._pending) > self.command_delay_cycles:
            for i, (code_a, code_b) in enumerate(self._pending.popleft()):
                plant.set_valves(i, code_a, code_b)
        plant.advance(1.0 / self.rate_hz)
        if plant.time_s >= self.startup_brake_s - 1e-9 and plant.braked.any():
            for i in range(len(self.specs)):
                plant.set_brake(i, False)

    def run(self, seconds: float, record: Callable[[ClosedLoop], object] | None = None) -> None:
        """
        Run for ``seconds`` of simulated time.

        :param record: optional callable ``record(loop)`` called after every cycle.
        """
        for _ in range(int(round(seconds * self.rate_hz))):
            self.cycle()
            if record is not None:
                record(self)

    def trace(self, seconds: float,
              fields: Iterable[str] = ('positions_rad', 'pneumatic_torque_nm')
              ) -> dict[str, npt.NDArray[np.float64]]:
        """
        Run for ``seconds`` and return a dict of arrays (cycles x joints) of plant fields.

        Fields are attributes of :class:`PneumaticPlant`; ``'time_s'`` is always included.
        """
        rows: dict[str, list[Any]] = {name: [] for name in fields}
        rows['time_s'] = []

        def record(loop: ClosedLoop) -> None:
            rows['time_s'].append(loop.plant.time_s)
            for name in fields:
                rows[name].append(np.array(getattr(loop.plant, name), dtype=float))

        self.run(seconds, record)
        return {name: np.array(values) for name, values in rows.items()}
