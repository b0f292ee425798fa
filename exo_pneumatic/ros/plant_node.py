"""
``sim_plant``: the simulated exoskeleton (valves, cylinders, arm) as one ROS 2 node.

It stands in for the hardware driver and speaks the same topics: it publishes
``/joint_states`` (effort = the pneumatic torque acting), every line pressure and the valve
state its drivers apply (``/exo/valve_states``), and takes the drives' valve commands.  The
physics is :class:`exo_pneumatic.plant.integrator.PneumaticPlant`, integrated with a fixed
internal step, so results do not depend on callback timing; the hardware it imitates (valve
timing, transducers, encoders, command transport) is the ``hardware.*`` parameters, by
default the ``lab`` profile (:data:`exo_pneumatic.plant.hardware.LAB`).  The per-cycle topics
are published and taken as serialised bytes (:mod:`exo_pneumatic.wire.cdr`).

Two clocks:

* ``realtime: true`` (default for ``ros2 run``): a wall timer steps the plant at ``rate_hz``.
* ``realtime: false``: lockstep, as fast as the drives answer.  After publishing a cycle the
  plant waits until every joint's drive has sent its valve command for it (or
  ``lockstep_timeout_s`` of wall time has passed), then steps ``1 / rate_hz`` of simulated
  time.  Deterministic, and faster than real time on a small machine.

Header stamps are simulated time (from 0); ``/clock`` is published too, for nodes run with
``use_sim_time``; the command transport's delay of the hardware model is simulated time under
both clocks.  Like a hardware driver, the plant closes a joint's valves when its command is
older than ``valve_timeout_s`` of simulated time, and a joint in a pulse (a valve that moves
its line: ``model/valve_codes.py`` ``moves_line``) when its command is older than
``open_valve_timeout_s`` (the drives renew such a command every cycle).
"""

from collections.abc import Sequence
import functools
import math
import time
from typing import Any

from exo_pneumatic.model.joints import JOINT_NAMES
from exo_pneumatic.model.joints import validate_joint_name
from exo_pneumatic.model.valve_codes import watchdog_closes
from exo_pneumatic.plant import hardware
from exo_pneumatic.plant import valves
from exo_pneumatic.plant.brakes import StartupBrakes
from exo_pneumatic.plant.integrator import PneumaticPlant
from exo_pneumatic.plant.physical_parameters import plant_params
from exo_pneumatic.plant.physical_parameters import ValveSupply
from exo_pneumatic.runtime import endpoints
from exo_pneumatic.runtime import raw_topics
from exo_pneumatic.runtime import spinning
from exo_pneumatic.runtime.node_parameters import declare
from exo_pneumatic.runtime.node_parameters import declare_geometry
from exo_pneumatic.runtime.node_parameters import declare_joint
from exo_pneumatic.runtime.rejections import RejectionLog
from exo_pneumatic.wire import cdr
from exo_pneumatic.wire import contract
from exo_pneumatic.wire import topics
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

MAX_HUMAN_TORQUE_NM = 100.0

# fault.<joint>.<name> -> (default, description, low, high); see docs/reliability.md.
FAULT_PARAMS = {
    'leak_a_m3_s_pa': (0.0, 'leak of line a to atmosphere, ISO 6358 sonic conductance, '
                       'm^3/(s Pa) (0 none)', 0.0, 1e-7),
    'leak_b_m3_s_pa': (0.0, 'leak of line b to atmosphere, m^3/(s Pa) (0 none)', 0.0, 1e-7),
    'stuck_valve_a': (-1, 'line a behaves as valve code 0-3 whatever is commanded (-1 none)',
                      -1, 3),
    'stuck_valve_b': (-1, 'line b behaves as valve code 0-3 (-1 none)', -1, 3),
    'sensor_a': ('', "pressure sensor fault of line a: '', 'freeze', 'dropout', "
                 "'offset:<Pa>', 'out_of_range:<Pa>'", None, None),
    'sensor_b': ('', 'pressure sensor fault of line b (as sensor_a)', None, None),
}

FAULT_LINES = {'leak_a_m3_s_pa': 'a', 'leak_b_m3_s_pa': 'b', 'stuck_valve_a': 'a',
               'stuck_valve_b': 'b', 'sensor_a': 'a', 'sensor_b': 'b'}


def parse_sensor_fault(text: str) -> tuple[str | None, float | None]:
    """
    Parse a sensor fault parameter: ``''`` (none), ``freeze``, ``dropout``, ``offset:<Pa>``.

    :returns: ``(kind, value)``, ``(None, None)`` for none.
    :raises ValueError: naming the parameter text otherwise.
    """
    text = text.strip()
    if not text:
        return None, None
    kind, _, number = text.partition(':')
    if kind in ('freeze', 'dropout') and not number:
        return kind, None
    if kind in ('offset', 'out_of_range') and number:
        try:
            value = float(number)
        except ValueError:
            value = math.nan
        if math.isfinite(value):
            return kind, value
    raise ValueError("sensor fault must be '', 'freeze', 'dropout', 'offset:<Pa>' or "
                     "'out_of_range:<Pa>', got {!r}".format(text))


def check_step(rate_hz: float, step_s: float) -> None:
    """
    Check that a period ``1 / rate_hz`` is a whole number of integration steps.

    Otherwise every cycle would advance the rounded number of steps, and simulated time would
    run away from the stamps' nominal rate (300 Hz with 1 ms steps: 3 ms per 3.33 ms cycle).

    :raises ValueError: naming a step that fits.
    """
    steps = 1.0 / (rate_hz * step_s)
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6 * steps:
        fit = 1.0 / (rate_hz * math.ceil(steps - 1e-9))
        raise ValueError('rate_hz {:g} and step_s {:g}: a period of {:.4g} steps; '
                         '1 / rate_hz must be a whole number of steps (e.g. step_s {:.6g})'
                         .format(rate_hz, step_s, steps, fit))


class SimPlant(Node):
    """
    The simulated plant of all configured joints.

    :param node_name: node name (default ``sim_plant``).
    :param kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).
    :raises ValueError: for unknown joints or invalid parameters.
    """

    def __init__(self, node_name: str = 'sim_plant', **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        names = declare(self, 'joint_names', list(JOINT_NAMES), 'joints to simulate',
                        read_only=True)
        for name in names:
            validate_joint_name(name)
        if len(set(names)) != len(names) or not names:
            raise ValueError('joint_names must be non-empty and unique, got {}'.format(names))
        self.joint_names = tuple(names)
        geometry = declare_geometry(self)
        self.specs = [declare_joint(self, name) for name in self.joint_names]
        self.rate_hz = declare(self, 'rate_hz', 200.0, 'publication rate, Hz', 1.0, 2000.0,
                               read_only=True)
        step_s = declare(self, 'step_s', 0.001, 'internal integration step, s', 1e-5, 0.01,
                         read_only=True)
        check_step(self.rate_hz, step_s)
        self.realtime = declare(self, 'realtime', True,
                                'true: wall-clock rate; false: lockstep with the drives',
                                read_only=True)
        self.lockstep_timeout_s = declare(self, 'lockstep_timeout_s', 0.5,
                                          'lockstep: wall time to wait for the drives, s',
                                          0.001, 60.0)
        self.valve_timeout_s = declare(self, 'valve_timeout_s', contract.VALVE_TIMEOUT_S,
                                       'close a joint whose valve command is older, sim s',
                                       0.001, 60.0)
        self.open_valve_timeout_s = declare(
            self, 'open_valve_timeout_s', contract.OPEN_VALVE_TIMEOUT_S,
            'close a joint in a pulse whose valve command is older, sim s', 0.001, 60.0)
        supply = ValveSupply(
            supply_pa=declare(self, 'supply_pa', 600e3, 'supply pressure, Pa abs', 1e5, 1.2e6),
            vacuum_pa=declare(self, 'vacuum_pa', 0.0, 'vacuum source pressure, Pa abs', 0.0,
                              1e5),
            atmosphere_pa=geometry.p_atm_pa)
        profile = self._declare_hardware()
        seed = declare(self, 'seed', 0, 'seed of the sensor noise and the command jitter', 0,
                       2 ** 31 - 1, read_only=True)
        initial_pressure = declare(self, 'initial_pressure_pa', geometry.p_atm_pa,
                                   'initial pressure of every line, Pa abs', 0.0, 1.2e6,
                                   read_only=True)
        self.patient_stiffness = declare(self, 'human_stiffness_nm_per_rad', 30.0,
                                         'simulated patient: stiffness towards his target',
                                         0.0, 1000.0)
        self.patient_damping = declare(self, 'human_damping_nms_per_rad', 2.0,
                                       'simulated patient: damping', 0.0, 100.0)
        self.startup_brake_s = declare(self, 'startup_brake_s', 3.0,
                                       'a joint is braked (held) for this much simulated time '
                                       'from the start and from the first valve its drive '
                                       'opens, whichever is later, while the drive builds its '
                                       'pressures, s', 0.0, 60.0, read_only=True)
        self.publish_clock = declare(self, 'publish_clock', True, 'publish /clock',
                                     read_only=True)
        self.publish_valve_state = declare(
            self, 'publish_valve_state', True,
            'publish {} (the valve code each line applies and since when)'.format(
                topics.VALVE_STATES), read_only=True)
        joints = [plant_params(spec, geometry) for spec in self.specs]
        self.plant = PneumaticPlant(
            joints, supply=supply, step_s=step_s,
            initial_positions_rad=[spec.set_position_rad for spec in self.specs],
            initial_pressure_pa=initial_pressure, seed=seed, hardware=profile)
        self.brakes = StartupBrakes(self.plant, self.startup_brake_s)
        self.rejections = RejectionLog(self.get_logger().warning)
        self._index = {name: i for i, name in enumerate(self.joint_names)}
        for name in self.joint_names:
            for leaf, (default, text, low, high) in FAULT_PARAMS.items():
                value = declare(self, 'fault.{}.{}'.format(name, leaf), default, text, low, high)
                if value != default:
                    self._apply_fault('fault.{}.{}'.format(name, leaf), value)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # /joint_states, the pressures and the cycle timer are public: a probe (a benchmark, a
        # test) may wrap a publisher to count or time what the plant sends, or pause the cycle.
        self.joint_states_publisher = endpoints.publisher(self, contract.JOINT_STATES)
        self._pub_interaction = endpoints.publisher(self, contract.INTERACTION_TORQUE)
        self.pressure_publishers = []
        for name in self.joint_names:
            self.pressure_publishers.append((
                endpoints.publisher(self, contract.PRESSURE_A, joint=name),
                endpoints.publisher(self, contract.PRESSURE_B, joint=name)))
            endpoints.subscription(self, contract.VALVES,
                                   functools.partial(self._on_valves_data, name), joint=name,
                                   raw=True)
        self._pub_clock = (endpoints.publisher(self, contract.CLOCK)
                           if self.publish_clock else None)
        self._pub_valve_states = (
            endpoints.publisher(self, contract.VALVE_STATES)
            if self.publish_valve_state else None)
        endpoints.subscription(self, contract.HUMAN_TORQUE, self._on_human_torque)
        endpoints.subscription(self, contract.PATIENT_TARGET, self._on_patient_target)

        n = len(self.joint_names)
        self._valve_time = [-math.inf] * n
        self._valve_codes = [(valves.CLOSED, valves.CLOSED)] * n
        self._p_atm_pa = geometry.p_atm_pa
        self._awaiting: set[int] = set()
        self._published_at = -math.inf  # monotonic s; set by publish_cycle before it is read
        self.cycles = 0
        self.started = False
        self._js = cdr.JointStateEncoder(self.joint_names)
        self._interaction = cdr.JointStateEncoder(self.joint_names, fields=('effort',))
        self._valve_states = cdr.JointStateEncoder(
            [topics.valve_state_name(name, line) for name in self.joint_names
             for line in ('a', 'b')], fields=('position', 'velocity'))
        # the reading's variance: its noise and the ADC's rounding (uniform over a step)
        sensor = profile.pressure
        self._fp = cdr.FluidPressureEncoder(
            variance_pa2=sensor.noise_std_pa ** 2 + sensor.resolution_pa ** 2 / 12.0)
        if self.realtime:
            self.cycle_timer = self.create_timer(1.0 / self.rate_hz, self._on_realtime_tick)
        else:
            self.cycle_timer = self.create_timer(min(self.lockstep_timeout_s, 0.05),
                                                 self._on_lockstep_tick)

    def _declare_hardware(self) -> hardware.HardwareProfile:
        """Declare the ``hardware.*`` figures (default: the lab profile); return the profile."""
        values = {}
        for name, (_, _, text, low, high) in hardware.PARAMETERS.items():
            values[name] = declare(self, '{}.{}'.format(hardware.PREFIX, name),
                                   hardware.LAB.parameters()[name], text, low, high,
                                   read_only=True)
        return hardware.profile_from_parameters(values)

    # -- faults and run-time parameters ---------------------------------------------------------

    def _apply_fault(self, name: str, value: Any) -> None:
        """Apply one ``fault.*``, ``supply_pa`` or ``vacuum_pa`` parameter (ValueError if bad)."""
        plant = self.plant
        if name == 'supply_pa':
            plant.set_supply_pressure_pa(value)
        elif name == 'vacuum_pa':
            plant.set_vacuum_pressure_pa(value)
        else:
            _, joint, leaf = name.split('.')
            line = FAULT_LINES[leaf]
            if leaf.startswith('leak'):
                plant.set_leak(joint, line, value)
            elif leaf.startswith('stuck'):
                plant.set_stuck_valve(joint, line, None if value < 0 else value)
            else:
                kind, number = parse_sensor_fault(value)
                plant.set_sensor_fault(joint, line, kind, number)
        self.get_logger().warning('fault injection: {} = {!r}'.format(name, value))

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        # Validation only; the changes are applied once accepted (_apply_parameters).
        for param in params:
            if param.name.startswith('fault.') and param.name.endswith(('sensor_a', 'sensor_b')):
                try:
                    parse_sensor_fault(param.value)
                except ValueError as error:
                    return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        """Apply accepted run-time parameters: faults, sources, timeouts, the patient."""
        for param in params:
            name = param.name
            if name.startswith('fault.') or name in ('supply_pa', 'vacuum_pa'):
                self._apply_fault(name, param.value)
            elif name == 'lockstep_timeout_s':
                self.lockstep_timeout_s = param.value
            elif name == 'valve_timeout_s':
                self.valve_timeout_s = param.value
            elif name == 'open_valve_timeout_s':
                self.open_valve_timeout_s = param.value
            elif name == 'human_stiffness_nm_per_rad':
                self.patient_stiffness = param.value
            elif name == 'human_damping_nms_per_rad':
                self.patient_damping = param.value

    # -- inputs -------------------------------------------------------------------------------

    def _on_valves_data(self, name: str, data: bytes) -> None:
        codes = raw_topics.decode(raw_topics.decode_uint8_array, data, self.rejections,
                                  '{} valves'.format(name))
        self.on_valves(name, b'' if codes is None else codes)

    def on_valves(self, name: str, data: Sequence[int]) -> None:
        """
        Take one joint's valve command (what its ``valves`` message carries).

        :param name: the joint.
        :param data: the codes ``[line_a, line_b]`` (bytes); anything else closes the joint.
        """
        i = self._index[name]
        if len(data) != 2 or data[0] > 3 or data[1] > 3:
            self.rejections.reject('{} valves: need [line_a, line_b] codes 0-3'.format(name),
                                   list(data))
            self.plant.set_valves(i, valves.CLOSED, valves.CLOSED)
            self._valve_codes[i] = (valves.CLOSED, valves.CLOSED)
        else:
            self.plant.set_valves(i, data[0], data[1])
            self.brakes.commanded(i, data[0], data[1])
            self._valve_codes[i] = (data[0], data[1])
        self._valve_time[i] = self.plant.time_s
        self._awaiting.discard(i)
        if not self.realtime and self.started and not self._awaiting:
            self.step_cycle()

    def _named_values(self, msg: JointState, field: str, what: str) -> list[tuple[int, float]]:
        values = getattr(msg, field)
        if len(values) != len(msg.name):
            self.rejections.reject('{}: {} length does not match names'.format(what, field),
                                   '{} names, {} values'.format(len(msg.name), len(values)))
            return []
        if len(set(msg.name)) != len(msg.name):
            self.rejections.reject('{}: duplicate joint names'.format(what))
            return []
        out = []
        for name, value in zip(msg.name, values):
            if name not in self._index:
                self.rejections.reject('{}: unknown joint'.format(what), name)
                continue
            out.append((self._index[name], value))
        return out

    def _on_human_torque(self, msg: JointState) -> None:
        for i, value in self._named_values(msg, 'effort', 'human_torque'):
            if not math.isfinite(value) or abs(value) > MAX_HUMAN_TORQUE_NM:
                self.rejections.reject('human_torque: not finite or beyond {} N m'.format(
                    MAX_HUMAN_TORQUE_NM), repr(value))
                continue
            self.plant.set_human_torque(i, value)

    def _on_patient_target(self, msg: JointState) -> None:
        for i, value in self._named_values(msg, 'position', 'patient_target'):
            if math.isnan(value):
                self.plant.set_patient_target(i, None)
            elif not math.isfinite(value):
                self.rejections.reject('patient_target: infinite position', repr(value))
            else:
                self.plant.set_patient_target(i, self.specs[i].clamp(value),
                                              self.patient_stiffness, self.patient_damping)

    # -- stepping -----------------------------------------------------------------------------

    def _on_realtime_tick(self) -> None:
        self.step_cycle()

    def _on_lockstep_tick(self) -> None:
        if not self.started:
            self.started = True
            self.publish_cycle()
        elif time.monotonic() - self._published_at > self.lockstep_timeout_s:
            self.step_cycle()

    def step_cycle(self) -> None:
        """Advance one period of simulated time and publish the new state."""
        if self.started or self.realtime:
            now = self.plant.time_s
            self._watch_valves(now)
            self.plant.advance(1.0 / self.rate_hz)
            if self.brakes.active:
                self._release_due_brakes()
        self.started = True
        self.publish_cycle()

    def _watch_valves(self, now_s: float) -> None:
        """Close the joints the valve watchdogs close (``watchdog_closes``), as a driver does."""
        due = min(self.valve_timeout_s, self.open_valve_timeout_s)
        stale = [i for i, sent in enumerate(self._valve_time) if now_s - sent > due]
        if not stale:
            return
        line_a, line_b = self.plant.pressures_a_pa, self.plant.pressures_b_pa
        for i in stale:
            if watchdog_closes(now_s - self._valve_time[i], self._valve_codes[i],
                               (float(line_a[i]), float(line_b[i])), self._p_atm_pa,
                               self.valve_timeout_s, self.open_valve_timeout_s):
                self.plant.set_valves(i, valves.CLOSED, valves.CLOSED)
                self._valve_codes[i] = (valves.CLOSED, valves.CLOSED)

    def _release_due_brakes(self) -> None:
        due = self.brakes.release_due()
        if due:
            self.get_logger().info('startup brake released at t = {:.2f} s: {}'.format(
                self.plant.time_s, ', '.join(self.joint_names[i] for i in due)))

    def release_brakes(self) -> None:
        """Release every joint's startup brake now."""
        if self.brakes.release_all():
            self.get_logger().info('startup brakes released at t = {:.2f} s'.format(
                self.plant.time_s))

    def publish_cycle(self) -> None:
        """Publish pressures, valve states, ``/joint_states``, interaction torque and clock."""
        plant = self.plant
        now = plant.time_s
        sec, nanosec = cdr.split_time(now)
        pa, pb = plant.measured_pressures_pa()
        pack = self._fp.pack
        for (pub_a, pub_b), value_a, value_b in zip(self.pressure_publishers, pa.tolist(),
                                                    pb.tolist()):
            pub_a.publish(pack(sec, nanosec, value_a))
            pub_b.publish(pack(sec, nanosec, value_b))
        if self._pub_valve_states is not None:
            dwell = now - plant.applied_since_s.ravel()
            self._pub_valve_states.publish(self._valve_states.pack(
                sec, nanosec, plant.applied_valves.ravel().astype(float).tolist(),
                np.maximum(dwell, 0.0).tolist()))
        self._awaiting = set(range(len(self.joint_names)))
        self._published_at = time.monotonic()
        self.joint_states_publisher.publish(self._js.pack(
            sec, nanosec, plant.measured_positions_rad().tolist(),
            plant.measured_velocities_rad_s().tolist(), plant.pneumatic_torque_nm.tolist()))
        self._pub_interaction.publish(self._interaction.pack(
            sec, nanosec, plant.human_torque_nm.tolist()))
        if self._pub_clock is not None:
            self._pub_clock.publish(cdr.pack_clock(sec, nanosec))
        self.cycles += 1


def main(args: list[str] | None = None) -> int:
    """Run the simulated plant (``ros2 run exo_pneumatic sim_plant``)."""
    return spinning.run_node(
        'sim_plant', SimPlant, args=args,
        description='The simulated exoskeleton (valves, cylinders, arm) standing in for the '
                    'hardware driver: publishes /joint_states, every line pressure and the '
                    "valve states it applies, takes the drives' valve commands; the hardware "
                    'it imitates is the hardware.* parameters (default: the lab profile, '
                    'config/hardware/*.yaml).',
        example='ros2 run exo_pneumatic sim_plant --ros-args --params-file '
                'install/exo_pneumatic/share/exo_pneumatic/config/exo_pneumatic.yaml')
