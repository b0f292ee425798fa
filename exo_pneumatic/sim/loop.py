"""
The closed loop without ROS: drives and plant stepped in lockstep, in one thread.

The same :class:`~exo_pneumatic.control.drive_control.DriveController` objects that the drive
nodes wrap, against the same :class:`~exo_pneumatic.plant.integrator.PneumaticPlant` the plant
node wraps, exchanging what the topics would carry (positions, velocities, pressures, valve
codes).  Deterministic and much faster than real time: for studies, tuning and the tests
that need many simulated seconds.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from collections.abc import Iterable
from collections.abc import Mapping
import dataclasses
from typing import Any

from exo_pneumatic.control.drive_control import DriveController
from exo_pneumatic.control.drive_control import DriveOutput
from exo_pneumatic.control.drive_control import DriveSettings
from exo_pneumatic.control.drive_control import PATIENT_IN_CHARGE
from exo_pneumatic.control.drive_cycle import drive_cycle
from exo_pneumatic.control.drive_cycle import hold_drive
from exo_pneumatic.control.drive_inputs import DriveInputs
from exo_pneumatic.control.drive_inputs import InputSettings
from exo_pneumatic.control.drive_inputs import Sample
from exo_pneumatic.control.fault_monitor import FaultConfig
from exo_pneumatic.control.fault_monitor import FaultMonitor
from exo_pneumatic.control.fault_monitor import supervised_step
from exo_pneumatic.control.valve_sender import DEFAULT_KEEPALIVE_S
from exo_pneumatic.control.valve_sender import renewal_due
from exo_pneumatic.control.valve_sender import ValveSender
from exo_pneumatic.model.checks import finite_fields
from exo_pneumatic.model.joints import default_spec
from exo_pneumatic.model.joints import JointSpec
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import watchdog_closes
from exo_pneumatic.plant.hardware import HardwareProfile
from exo_pneumatic.plant.hardware import IDEAL
from exo_pneumatic.plant.integrator import PneumaticPlant
from exo_pneumatic.plant.physical_parameters import plant_params
from exo_pneumatic.plant.physical_parameters import ValveSupply
import numpy as np
import numpy.typing as npt


MESSAGE_KINDS = ('joint_states', 'pressures', 'echo', 'valves')
"""The kinds of message a :class:`LossyLink` carries."""


@dataclasses.dataclass(frozen=True)
class LossyLink:
    """
    A link between the plant and the drives that loses datagrams (two PCs on a poor network).

    Each message is lost independently with probability ``loss``: the one ``/joint_states``
    and the one ``/exo/valve_states`` message of a cycle (all joints), and each drive's two
    pressures and its valve command.  The drives take their inputs as the drive node does
    (:class:`~exo_pneumatic.control.drive_inputs.DriveInputs`: pairing by stamp, staleness,
    the valve link) and send their valves as it does
    (:class:`~exo_pneumatic.control.valve_sender.ValveSender`); the plant closes the valves of
    a drive it has not heard from for ``valve_timeout_s``, and those of a drive in a pulse after
    ``open_valve_timeout_s``, as ``sim_plant`` does.

    :param loss: share of messages lost, in [0, 1).
    :param seed: seed of the losses (deterministic runs).
    :param outages: ``(start_s, end_s)`` spans of simulated time in which every message is lost
        (the link gone).
    :param keepalive_s: the drives' ``valve_keepalive_s``, s.
    :param valve_timeout_s: the plant's valve watchdog, s.
    :param open_valve_timeout_s: the plant's watchdog of a joint in a pulse, s.
    :param stale_timeout_s: the drives' ``stale_timeout_s``, s.
    :param kinds: the kinds of message that ``loss`` applies to (of :data:`MESSAGE_KINDS`;
        an outage loses every kind).
    """

    loss: float = 0.1
    seed: int = 0
    outages: tuple[tuple[float, float], ...] = ()
    keepalive_s: float = DEFAULT_KEEPALIVE_S
    valve_timeout_s: float = 0.1
    open_valve_timeout_s: float = 0.02
    stale_timeout_s: float = InputSettings.stale_timeout_s
    kinds: frozenset[str] = frozenset(MESSAGE_KINDS)

    def __post_init__(self) -> None:
        unknown = set(self.kinds) - set(MESSAGE_KINDS)
        if unknown:
            raise ValueError('unknown message kinds {}; kinds are {}'.format(
                sorted(unknown), ', '.join(MESSAGE_KINDS)))
        if not 0.0 <= self.loss < 1.0:
            raise ValueError('loss must be in [0, 1), got {!r}'.format(self.loss))
        finite_fields(self, ('keepalive_s',), minimum=0.0)
        finite_fields(self, ('valve_timeout_s', 'open_valve_timeout_s', 'stale_timeout_s'),
                      minimum=0.0, open_min=True)
        for span in self.outages:
            if len(span) != 2 or not span[0] <= span[1]:
                raise ValueError('an outage is (start_s, end_s) with start <= end, got '
                                 '{!r}'.format(span))

    def down(self, time_s: float) -> bool:
        """Return whether the link is gone at ``time_s`` (an outage)."""
        return any(start <= time_s < end for start, end in self.outages)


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
    :param hardware: the plant's :class:`~exo_pneumatic.plant.hardware.HardwareProfile`
        (None: :data:`~exo_pneumatic.plant.hardware.IDEAL`); the drives read the encoder
        model's velocity (:meth:`PneumaticPlant.measured_velocities_rad_s`).
    :param echo: with ``supervised``, give each monitor the plant's echo of the valves it
        applied every cycle, as ``sim_plant`` publishes it on ``/exo/valve_states``
        (False: a driver without the echo; the monitors measure the path from the response).
    :param link: with ``supervised``, a :class:`LossyLink` between the plant and the drives
        (None: every message arrives, in the cycle it is sent).

    Set :attr:`holding` to put every drive in its safe state (valves closed, the controller
    and monitor told so) as a drive node does while its input is stale or in conflict.
    """

    def __init__(self, joints: Iterable[str | JointSpec], settings: DriveSettings | None = None,
                 rate_hz: float = 200.0, mode: str = PATIENT_IN_CHARGE,
                 plant_overrides: Mapping[str, Any] | None = None,
                 plant_kwargs: Mapping[str, Any] | None = None, supply: ValveSupply | None = None,
                 startup_brake_s: float = 3.0, supervised: bool = False,
                 fault_config: FaultConfig | None = None, command_delay_cycles: int = 0,
                 hardware: HardwareProfile | None = None, echo: bool = True,
                 link: LossyLink | None = None) -> None:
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
        if hardware is not None and 'hardware' in kwargs:
            raise ValueError('give the hardware profile once: hardware or plant_kwargs, not both')
        kwargs.setdefault('hardware', IDEAL if hardware is None else hardware)
        self.plant = PneumaticPlant(params, supply=supply or ValveSupply(), **kwargs)
        self.outputs: list[DriveOutput | None] = [None] * len(self.specs)
        self.monitors: list[FaultMonitor] = []
        if supervised:
            self.monitors = [FaultMonitor(c.spec, c.settings, fault_config or FaultConfig())
                             for c in self.controllers]
            sensor = self.plant.hardware.pressure
            variance = sensor.noise_std_pa ** 2 + sensor.resolution_pa ** 2 / 12.0
            for controller, monitor in zip(self.controllers, self.monitors):
                controller.command_path = monitor.path
                for line in (0, 1):
                    monitor.set_sensor(line, variance)
        self.echo = echo
        # the reason each supervised drive holds for a fault (None: running)
        self.holds: list[str | None] = [None] * len(self.specs)
        self.holding = False
        self._pending: collections.deque[list[tuple[int, int]]] = collections.deque()
        self.command_delay_cycles = command_delay_cycles
        self.startup_brake_s = startup_brake_s
        for i in range(len(self.specs)):
            self.plant.set_brake(i, startup_brake_s > 0.0)
        if link is not None and not supervised:
            raise ValueError('a lossy link needs supervised drives (as the drive nodes are)')
        self.link = link
        self.inputs: list[DriveInputs] = []
        self.senders: list[ValveSender] = []
        # why each drive holds for its inputs (None: it runs), as its drive_state says
        self.input_holds: list[str | None] = [None] * len(self.specs)
        self.messages = 0
        """Messages sent over the link (lost or not)."""
        self.messages_lost = 0
        if link is not None:
            self._rng = np.random.default_rng(link.seed)
            input_settings = InputSettings(control_rate_hz=rate_hz,
                                           stale_timeout_s=link.stale_timeout_s,
                                           wall_watchdog=False)
            for _ in self.specs:
                inputs = DriveInputs(input_settings)
                inputs.active = True
                inputs.valve_subscribers(1)
                self.inputs.append(inputs)
                self.senders.append(ValveSender(link.keepalive_s))
            self._heard_s = [0.0] * len(self.specs)
            self._heard_codes = [(CLOSED, CLOSED)] * len(self.specs)
            self._p_atm_pa = settings.geometry.p_atm_pa
            # (drive, code a, code b) of the commands sent in each cycle, not yet applied
            self._pending_sent: collections.deque[list[tuple[int, int, int]]] = (
                collections.deque())

    def index(self, name: str) -> int:
        """Return the index of joint ``name``."""
        return [s.name for s in self.specs].index(name)

    def set_mode(self, mode: str) -> None:
        """Switch every drive to ``mode``."""
        for controller in self.controllers:
            controller.set_mode(mode)

    def cycle(self) -> None:
        """Run one control cycle: measure, control, command the valves, advance the plant."""
        if self.link is not None:
            self._lossy_cycle()
            return
        plant = self.plant
        pa, pb = plant.measured_pressures_pa()
        q = plant.measured_positions_rad()
        qd = plant.measured_velocities_rad_s()
        t = plant.time_s
        commands = []
        if self.echo and self.monitors:
            applied = plant.applied_valves.tolist()
            dwell = (t - plant.applied_since_s).tolist()
        for i, controller in enumerate(self.controllers):
            monitor = self.monitors[i] if self.monitors else None
            if self.holding:
                hold_drive(controller, monitor)
                out = self.holds[i] = None
            elif monitor is not None:
                if self.echo:
                    monitor.path.echo(t, (applied[i][0], applied[i][1]),
                                      (dwell[i][0], dwell[i][1]))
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
        self._advance()

    def _advance(self) -> None:
        """Advance the plant one cycle; release the brakes once the start-up time is over."""
        plant = self.plant
        plant.advance(1.0 / self.rate_hz)
        if plant.time_s >= self.startup_brake_s - 1e-9 and plant.braked.any():
            for i in range(len(self.specs)):
                plant.set_brake(i, False)

    def _lost(self, down: bool, kind: str) -> bool:
        """Return whether one message is lost (drawn for every message, for reproducibility)."""
        assert self.link is not None
        lost = (self._rng.random() < self.link.loss and kind in self.link.kinds) or down
        self.messages += 1
        self.messages_lost += lost
        return bool(lost)

    def _lossy_cycle(self) -> None:
        """One cycle over the :class:`LossyLink`: what each drive node would see and send."""
        plant, link = self.plant, self.link
        assert link is not None
        t = plant.time_s
        down = link.down(t)
        pa, pb = plant.measured_pressures_pa()
        q = plant.measured_positions_rad()
        qd = plant.measured_velocities_rad_s()
        joint_states_arrive = not self._lost(down, 'joint_states')
        echo_arrives = not self._lost(down, 'echo') and self.echo
        applied = plant.applied_valves.tolist()
        dwell = (t - plant.applied_since_s).tolist()
        commands: list[tuple[int, int, int]] = []
        for i, (inputs, monitor) in enumerate(zip(self.inputs, self.monitors)):
            for line, value in enumerate((float(pa[i]), float(pb[i]))):
                if not self._lost(down, 'pressures'):
                    inputs.pressure(line, value, t, t, t)
            if echo_arrives:
                monitor.path.echo(t, (applied[i][0], applied[i][1]), (dwell[i][0], dwell[i][1]))
            codes: tuple[int, int] | None = None
            if self.holding:
                codes = self._input_hold(i, 'held')
            elif joint_states_arrive:
                verdict = inputs.joint_state(t, float(q[i]), float(qd[i]), t, t)
                if verdict.restart is not None:
                    monitor.restart()
                if verdict.hold is not None:
                    codes = self._input_hold(i, verdict.hold)
                elif verdict.sample is not None:
                    codes = self._drive_cycle(i, verdict.sample, t)
            elif inputs.stale(t, t):
                codes = self._input_hold(i, 'joint_states stale')
            if codes is None:
                continue
            path = monitor.path
            renew = renewal_due(codes, (float(pa[i]), float(pb[i])), self._p_atm_pa)
            if (self.senders[i].decide(codes, t, contradicted=path.echo_contradicts(),
                                       resend_after_s=path.estimate.high_s, renew=renew)
                    and not self._lost(down, 'valves')):
                commands.append((i, codes[0], codes[1]))
        self._pending_sent.append(commands)
        if len(self._pending_sent) > self.command_delay_cycles:
            for i, code_a, code_b in self._pending_sent.popleft():
                plant.set_valves(i, code_a, code_b)
                self._heard_s[i] = t
                self._heard_codes[i] = (code_a, code_b)
        due = min(link.valve_timeout_s, link.open_valve_timeout_s)
        stale = [i for i, heard in enumerate(self._heard_s) if t - heard > due]
        if stale:
            line_a, line_b = plant.pressures_a_pa, plant.pressures_b_pa
            for i in stale:
                if watchdog_closes(t - self._heard_s[i], self._heard_codes[i],
                                   (float(line_a[i]), float(line_b[i])), self._p_atm_pa,
                                   link.valve_timeout_s, link.open_valve_timeout_s):
                    plant.set_valves(i, CLOSED, CLOSED)  # the plant's valve watchdogs
                    self._heard_codes[i] = (CLOSED, CLOSED)
        self._advance()

    def _input_hold(self, i: int, reason: str) -> tuple[int, int]:
        """Put drive ``i`` in its safe state for its inputs, as the drive node does."""
        hold_drive(self.controllers[i], self.monitors[i])
        self.input_holds[i] = reason
        self.outputs[i] = None
        return CLOSED, CLOSED

    def _drive_cycle(self, i: int, sample: Sample, t: float) -> tuple[int, int]:
        """Run drive ``i``'s cycle on ``sample`` as the drive node does (the valve link too)."""
        result = drive_cycle(self.controllers[i], self.monitors[i], self.inputs[i], sample, t)
        self.holds[i] = result.fault_hold
        if result.output is None:
            assert result.hold is not None
            return self._input_hold(i, result.hold)
        self.input_holds[i] = None
        self.outputs[i] = result.output
        return result.output.valve_a, result.output.valve_b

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
