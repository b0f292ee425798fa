"""
The simulated plant's integrator: valves, chamber air and the arm of every joint (no ROS).

Per joint (vectorised over joints with numpy), at a fixed step (default 1 kHz), with the
parameters of :mod:`exo_pneumatic.plant.physical_parameters`:

- piston deviation ``x = (q - stroke_centre) r`` (eq. 13), chamber volumes
  ``V_a = A (X0 - x) + Vdead_a``, ``V_b = A (L - X0 + x) + Vdead_b``, ``A = s1 + s2``;
- line mass flow through the valves in effect (ISO 6358, :mod:`exo_pneumatic.plant.valves`,
  the bank of :mod:`exo_pneumatic.plant.orifice_bank`) from the supply, to the vacuum or
  to/from the atmosphere, plus an injected leak to atmosphere;
- chamber gas: ``dp/dt = (n / V) (R T m_dot - p dV/dt)``.  The state integrated is the
  polytropic constant ``c = p V^n`` with ``dc/dt = n R T V^(n-1) m_dot``: a closed chamber keeps
  ``c`` exactly, so it follows eq. 6/9 (``p V^n = const``) to rounding at any step size;
- joint: ``J q'' = tau_h - Q_p - Q_g(q) - b q' - Fc tanh(q'/v_eps)`` (resistive-torque
  convention, eq. 1), ``Q_p = (p_a - p_b) (s1 + s2) r`` (eq. 2, 7, 10), semi-implicit Euler
  (velocity first, with the linear damping ``b + D_h`` implicit; position with the new
  velocity; gas with the new volume); inelastic hard stops at the joint range.

:class:`PneumaticPlant` composes the parts that are not the integration itself: the patient
(:mod:`exo_pneumatic.plant.patient`), the injected faults (:mod:`exo_pneumatic.plant.faults`),
the orifice bank, and the hardware model (:mod:`exo_pneumatic.plant.hardware`: the command
transport and the valves' dead and switch times of :mod:`exo_pneumatic.plant.actuation`, the
transducers and encoders of :mod:`exo_pneumatic.plant.sensors`).  See docs/plant.md.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any
from typing import TypeAlias

from exo_pneumatic.model.checks import finite
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import validate_code
from exo_pneumatic.plant.actuation import CommandQueue
from exo_pneumatic.plant.actuation import TIME_TOLERANCE_S
from exo_pneumatic.plant.actuation import ValveActuators
from exo_pneumatic.plant.faults import InjectedFaults
from exo_pneumatic.plant.faults import SENSOR_FAULTS
from exo_pneumatic.plant.hardware import HardwareProfile
from exo_pneumatic.plant.hardware import IDEAL
from exo_pneumatic.plant.orifice_bank import OrificeBank
from exo_pneumatic.plant.patient import PatientModel
from exo_pneumatic.plant.physical_parameters import JointPlantParams
from exo_pneumatic.plant.physical_parameters import ValveSupply
from exo_pneumatic.plant.sensors import Encoders
from exo_pneumatic.plant.sensors import HISTORY_STEPS
from exo_pneumatic.plant.sensors import PressureSensors
from exo_pneumatic.plant.sensors import StepHistory
import numpy as np
import numpy.typing as npt

LINES = ('a', 'b')
_MAX_EXPLICIT = 1.0
"""Bound on the explicit terms ``Fc / v_eps dt / J`` and ``K_h dt^2 / J`` (2 and 4 unstable)."""
_C_FLOOR = 1e-200
"""Floor of ``p V^n``: keeps pressures >= 0 (and > 0, so pressure ratios stay defined)."""

FloatArray: TypeAlias = npt.NDArray[np.float64]
"""An array of floats (float64)."""
JointRef: TypeAlias = str | int | np.integer[Any]
"""A joint of the plant, by name or by index."""


class PneumaticPlant:
    """
    The simulated valves, chambers and arm of several joints, integrated at a fixed step.

    Arrays are indexed by joint (``names``); two-line arrays have columns (a, b).  Every
    getter returns a copy.

    :param joints: sequence of :class:`JointPlantParams` (unique names).
    :param supply: the shared :class:`ValveSupply`.
    :param step_s: fixed integration step, s (default 1 ms).
    :param initial_positions_rad: joint angles at t = 0 (scalar or one per joint; default the
        stroke centre clipped into the range).
    :param initial_pressure_pa: chamber pressures at t = 0 (scalar, one per joint, or
        ``(n, 2)``; default the atmosphere).
    :param noise_std_pa: standard deviation of the pressure sensor noise, Pa: sets the
        profile's ``pressure.noise_std_pa`` (which must then be 0).
    :param position_noise_std_rad: standard deviation of a white noise added to each position
        reading, rad (not to the encoder's samples, so not to the velocity; with an encoder
        noise of 0).
    :param seed: seed of the noise and jitter generators.
    :param hardware: the :class:`~exo_pneumatic.plant.hardware.HardwareProfile` (default
        :data:`~exo_pneumatic.plant.hardware.IDEAL`: the ideal plant).
    """

    def __init__(self, joints: Iterable[JointPlantParams], supply: ValveSupply = ValveSupply(),
                 step_s: float = 1e-3, initial_positions_rad: npt.ArrayLike | None = None,
                 initial_pressure_pa: npt.ArrayLike | None = None, noise_std_pa: float = 0.0,
                 position_noise_std_rad: float = 0.0, seed: int = 0,
                 hardware: HardwareProfile = IDEAL) -> None:
        joints = tuple(joints)
        if not joints:
            raise ValueError('joints must not be empty')
        for joint in joints:
            if not isinstance(joint, JointPlantParams):
                raise ValueError('joints must be JointPlantParams, got {!r}'.format(joint))
        names = tuple(j.name for j in joints)
        if len(set(names)) != len(names):
            raise ValueError('joints must have unique names, got {!r}'.format(names))
        if not isinstance(supply, ValveSupply):
            raise ValueError('supply must be a ValveSupply, got {!r}'.format(supply))
        self._dt = finite('step_s', step_s, minimum=0.0, open_min=True)
        if self._dt > 0.01:
            raise ValueError('step_s must be <= 0.01 s for a stable integration, got {!r}'.format(
                step_s))
        hardware = self._hardware_with_noise(hardware, noise_std_pa, position_noise_std_rad)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError('seed must be a non-negative integer, got {!r}'.format(seed))
        self._joints = joints
        self._names = names
        self._index = {name: i for i, name in enumerate(names)}
        self._n = len(joints)
        self._supply = supply
        self._steps = 0
        # the state the sensors sample, one flat array: pressures (n, 2) then angles (n)
        self._state = np.zeros(3 * self._n)
        self._setup_mechanics(initial_positions_rad)
        self._setup_gas(initial_pressure_pa)
        self._patient = PatientModel(self._n, self._dt,
                                     np.array([j.inertia_kgm2 for j in joints]), names)
        self._inv_den = np.zeros(self._n)
        self._spring = np.zeros(self._n)
        self._patient_changed()
        self._faults = InjectedFaults(self._n, supply.supply_pa, supply.vacuum_pa)
        self._stuck_codes = self._faults.stuck_codes  # the same list, changed in place
        self._setup_valves()
        self._setup_hardware(hardware, int(seed))

    # ----------------------------------------------------------------- set-up

    def _hardware_with_noise(self, hardware: HardwareProfile, noise_std_pa: float,
                             position_noise_std_rad: float) -> HardwareProfile:
        if not isinstance(hardware, HardwareProfile):
            raise ValueError('hardware must be a HardwareProfile, got {!r}'.format(hardware))
        noise_pa = finite('noise_std_pa', noise_std_pa, minimum=0.0)
        self._reading_noise_rad = finite('position_noise_std_rad', position_noise_std_rad,
                                         minimum=0.0)
        if noise_pa > 0.0:
            if hardware.pressure.noise_std_pa > 0.0:
                raise ValueError('noise_std_pa and hardware.pressure.noise_std_pa are both set '
                                 '({!r}, {!r}): give the pressure noise once'.format(
                                     noise_pa, hardware.pressure.noise_std_pa))
            hardware = hardware.replace(pressure_noise_std_pa=noise_pa)
        if self._reading_noise_rad > 0.0 and hardware.encoder.noise_std_rad > 0.0:
            raise ValueError('position_noise_std_rad (per reading) and '
                             'hardware.encoder.noise_std_rad (per encoder sample) are both set '
                             '({!r}, {!r}): give one'.format(self._reading_noise_rad,
                                                             hardware.encoder.noise_std_rad))
        return hardware

    def _setup_mechanics(self, initial_positions_rad: npt.ArrayLike | None) -> None:
        joints = self._joints
        n = self._n
        geo = [j.geometry for j in joints]
        self._area = np.array([g.area_m2 for g in geo])
        self._r = np.array([g.reel_radius_m for g in geo])
        self._torque_per_pa = self._area * self._r
        self._centre = np.array([j.stroke_centre_rad for j in joints])
        self._lower = np.array([j.lower_rad for j in joints])
        self._upper = np.array([j.upper_rad for j in joints])
        self._inv_j_dt = self._dt / np.array([j.inertia_kgm2 for j in joints])
        self._visc = np.array([j.viscous_nms_per_rad for j in joints])
        self._fc = np.array([j.coulomb_nm for j in joints])
        self._inv_veps = 1.0 / np.array([j.coulomb_velocity_rad_s for j in joints])
        self._coulomb = bool(np.any(self._fc > 0.0))
        # the regularised Coulomb friction is explicit: Fc / v_eps dt / J must stay below 2
        coulomb_dt = self._fc * self._inv_veps * self._inv_j_dt
        bad = coulomb_dt >= _MAX_EXPLICIT
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(
                'step_s {!r} is too long for joint {}: coulomb_nm / coulomb_velocity_rad_s * '
                'step_s / inertia_kgm2 = {:.3g} must be < {}'.format(
                    self._dt, self._names[i], coulomb_dt[i], _MAX_EXPLICIT))
        self._setup_gravity()
        # q and v are only ever updated in place: _q_col is a view of q as a column
        self._q = self._state[2 * n:]
        self._q[...] = self._initial_positions(initial_positions_rad)
        self._v = np.zeros(n)
        self._q_col = self._q[:, None]
        self._q_free = np.zeros(n)
        self._at_stop = np.zeros(n, dtype=bool)
        self._torque = np.zeros(n)
        self._work = np.zeros(n)
        self._braked = np.zeros(n, dtype=bool)
        self._any_braked = False
        self._brake_q = np.zeros(n)

    def _setup_gas(self, initial_pressure_pa: npt.ArrayLike | None) -> None:
        joints = self._joints
        n = self._n
        self._poly_n = np.array([j.geometry.polytropic_n for j in joints])[:, None]
        self._isothermal = bool(np.all(self._poly_n == 1.0))
        # V = slope q + base (both (n, 2)): the chamber volumes as a linear function of q
        coefficients = np.array([j.geometry.volume_coefficients(j.stroke_centre_rad)
                                 for j in joints])
        self._v_slope = coefficients[:, 0::2].copy()
        self._v_base = coefficients[:, 1::2].copy()
        self._volume = np.zeros((n, 2))
        p0 = self._initial_pressures(initial_pressure_pa)
        self._p = self._state[:2 * n].reshape(n, 2)
        self._c = np.empty((n, 2))
        # flat view, index 2 i + line, for the per-line flows
        self._c_flat = self._c.reshape(-1)
        self._p_a = self._p[:, 0]
        self._p_b = self._p[:, 1]
        self._set_pressures(p0, np.ones((n, 2), dtype=bool))

    def _setup_valves(self) -> None:
        n = self._n
        # by line 2 i + k: the command given (input), the code the drivers applied and since
        # when, the code the valves obey (applied, or stuck)
        self._cmd_codes = [CLOSED] * (2 * n)
        self._applied_codes = [CLOSED] * (2 * n)
        self._applied_since = [0.0] * (2 * n)
        self._eff_codes = [CLOSED] * (2 * n)
        self._bank = OrificeBank(self._supply, self._faults, self._p, self._dt,
                                 list(self._eff_codes))

    def _setup_hardware(self, hardware: HardwareProfile, seed: int) -> None:
        self._hardware = hardware
        streams = np.random.SeedSequence(seed).spawn(4)
        self._rng_p, self._rng_q, rng_encoder, rng_jitter = (
            np.random.default_rng(s) for s in streams)
        self._queue = (None if hardware.command.ideal else
                       CommandQueue(hardware.command, self._n, rng_jitter))
        self._actuators = None if hardware.valves.ideal else ValveActuators(hardware.valves)
        self._timed = self._queue is not None or self._actuators is not None
        self._sensors = PressureSensors(hardware.pressure, self._p, self._dt, self._rng_p)
        self._encoders = Encoders(hardware.encoder, self._q, self._v, self._dt, rng_encoder)
        self._history = (StepHistory(self._state) if self._sensors.lagged
                         or self._encoders.active else None)

    def _catch_up(self) -> None:
        """Bring the sensor models up to now over the steps recorded since they last were."""
        history = self._history
        if history is None or not history.count:
            return
        n = self._n
        rows = history.rows[:history.count]
        if self._sensors.lagged:
            self._sensors.catch_up(rows[:, :2 * n])
        if self._encoders.active:
            self._encoders.catch_up(rows[:, 2 * n:])
        history.count = 0

    def _setup_gravity(self) -> None:
        # both None once a model lacks one of the attributes (the models are then looped over)
        peak: Any = []
        horiz: Any = []
        for joint in self._joints:
            g: Any = joint.gravity  # probed for what a GravityModel has beyond GravityTorque
            try:
                p_nm = float(g.peak_torque_nm)
                h_rad = float(g.horizontal_rad)
            except (AttributeError, TypeError, ValueError):
                peak, horiz = None, None
                break
            peak.append(p_nm)
            horiz.append(h_rad)
        self._grav_loop = peak is None
        if not self._grav_loop:
            self._grav_peak = np.array(peak)
            self._grav_h = np.array(horiz)
            self._grav_h_zero = not np.any(self._grav_h)
            probe = np.array([-1.0, 0.3, 2.0])
            for i, joint in enumerate(self._joints):
                ref = np.array([float(joint.gravity.torque_nm(float(t))) for t in probe])
                if not np.allclose(ref, -peak[i] * np.cos(probe - horiz[i]), rtol=1e-9,
                                   atol=1e-12):
                    self._grav_loop = True
                    break

    def _initial_positions(self, value: npt.ArrayLike | None) -> FloatArray:
        if value is None:
            return np.clip(self._centre, self._lower, self._upper).astype(float)
        q = self._per_joint('initial_positions_rad', value)
        bad = (q < self._lower) | (q > self._upper)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError('initial_positions_rad[{}] = {!r} of {} is outside [{}, {}]'.format(
                i, q[i], self._names[i], self._lower[i], self._upper[i]))
        return q

    def _initial_pressures(self, value: npt.ArrayLike | None) -> FloatArray:
        if value is None:
            return np.full((self._n, 2), self._supply.atmosphere_pa)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError('initial_pressure_pa must be numbers, got {!r}'.format(
                value)) from None
        if arr.ndim == 1 and arr.shape[0] == self._n:
            arr = arr[:, None]
        try:
            arr = np.broadcast_to(arr, (self._n, 2)).astype(float)
        except ValueError:
            raise ValueError('initial_pressure_pa must be a scalar, {} values or ({}, 2), got '
                             'shape {}'.format(self._n, self._n, arr.shape)) from None
        if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
            raise ValueError('initial_pressure_pa must be finite and >= 0, got {!r}'.format(
                value))
        return arr

    def _per_joint(self, name: str, value: npt.ArrayLike) -> FloatArray:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError('{} must be numbers, got {!r}'.format(name, value)) from None
        if arr.ndim == 0:
            arr = np.full(self._n, float(arr))
        if arr.shape != (self._n,):
            raise ValueError('{} must be a scalar or {} values, got shape {}'.format(
                name, self._n, arr.shape))
        if not np.all(np.isfinite(arr)):
            raise ValueError('{} must be finite, got {!r}'.format(name, value))
        return arr.copy()

    def _volumes(self, q: npt.ArrayLike) -> FloatArray:
        return self._v_slope * np.asarray(q, dtype=float)[:, None] + self._v_base

    def _set_pressures(self, p: FloatArray, mask: npt.NDArray[np.bool_]) -> None:
        volume = self._volumes(self._q)
        self._volume[...] = volume
        c = p * volume if self._isothermal else p * volume ** self._poly_n
        c = np.maximum(c, _C_FLOOR)
        self._c[mask] = c[mask]
        self._p[mask] = (c / volume if self._isothermal else c / volume ** self._poly_n)[mask]

    # ----------------------------------------------------------------- valves in effect

    def _apply_valves(self, i: int, code_a: int, code_b: int) -> None:
        """Make the valve drivers of joint ``i`` apply ``code_a``, ``code_b`` now."""
        j = 2 * i
        applied = self._applied_codes
        old_a = applied[j]
        old_b = applied[j + 1]
        if old_a == code_a and old_b == code_b:
            return
        if old_a != code_a:
            applied[j] = code_a
            self._applied_since[j] = self._steps * self._dt
        if old_b != code_b:
            applied[j + 1] = code_b
            self._applied_since[j + 1] = self._steps * self._dt
        # a stuck valve overrides the applied code at the valve
        stuck = self._stuck_codes
        if stuck[j] >= 0:
            code_a = stuck[j]
        if stuck[j + 1] >= 0:
            code_b = stuck[j + 1]
        eff = self._eff_codes
        actuators = self._actuators
        if actuators is None:
            eff[j] = code_a
            eff[j + 1] = code_b
            self._bank.set_joint(i, code_a, code_b)
            return
        # the supply and vacuum sums are flushed at every change of a joint's codes; the
        # bank keeps the code the valves rest in until they start to move
        self._bank.flush_usage()
        now = self._steps * self._dt
        if code_a != eff[j]:
            actuators.switch(j, eff[j], code_a, now)
            eff[j] = code_a
        if code_b != eff[j + 1]:
            actuators.switch(j + 1, eff[j + 1], code_b, now)
            eff[j + 1] = code_b

    def _rebuild_bank(self) -> None:
        actuators = self._actuators
        if actuators is None:
            self._bank.rebuild(self._eff_codes)
        else:
            self._bank.rebuild([actuators.bank_code(j, code)
                                for j, code in enumerate(self._eff_codes)])

    def _record_step(self) -> None:
        """Record the state after a step for the sensors; they catch up when it is full."""
        history = self._history
        assert history is not None
        history.rows[history.count] = self._state
        history.count += 1
        if history.count == HISTORY_STEPS:
            self._catch_up()

    def _apply_due(self, now: float) -> None:
        """At a step boundary: the valve drivers apply the commands due."""
        assert self._queue is not None
        for i, code_a, code_b in self._queue.pop_due(now):
            self._apply_valves(i, code_a, code_b)

    def _move_valves(self, middle: float) -> dict[int, tuple[float, float, float]] | None:
        """Move the valves in a transition to a step's ``middle``; return the mixing lines."""
        assert self._actuators is not None
        mixing, changes = self._actuators.advance(middle)
        for j, code in changes:
            self._bank.set_code(j, code)
        return mixing or None

    def _codes_array(self, codes: list[int]) -> npt.NDArray[np.int64]:
        return np.array(codes, dtype=np.int64).reshape(self._n, 2)

    # ----------------------------------------------------------------- identification

    @property
    def names(self) -> tuple[str, ...]:
        """Joint names, in index order (tuple)."""
        return self._names

    def index(self, joint: JointRef) -> int:
        """
        Return the index of a joint given by name or index.

        :param joint: joint name (str) or index (int).
        :returns: int index.
        :raises ValueError: for an unknown name or an index out of range.
        """
        if type(joint) is int and 0 <= joint < self._n:
            return joint
        if isinstance(joint, str):
            try:
                return self._index[joint]
            except KeyError:
                raise ValueError('unknown joint {!r}; known joints: {}'.format(
                    joint, ', '.join(self._names))) from None
        if isinstance(joint, (bool, np.bool_)) or not isinstance(joint, (int, np.integer)):
            raise ValueError('joint must be a name or an index, got {!r}'.format(joint))
        if not 0 <= int(joint) < self._n:
            raise ValueError('joint index {!r} out of range 0..{}'.format(joint, self._n - 1))
        return int(joint)

    @staticmethod
    def _line(line: str) -> int:
        if line not in LINES:
            raise ValueError("line must be 'a' or 'b', got {!r}".format(line))
        return LINES.index(line)

    # ----------------------------------------------------------------- state

    @property
    def step_s(self) -> float:
        """Return the fixed integration step, s."""
        return self._dt

    @property
    def time_s(self) -> float:
        """Return the simulated time since construction, s."""
        return self._steps * self._dt

    @property
    def hardware(self) -> HardwareProfile:
        """Return the :class:`~exo_pneumatic.plant.hardware.HardwareProfile` simulated."""
        return self._hardware

    @property
    def positions_rad(self) -> FloatArray:
        """Return the true joint angles, rad."""
        return self._q.copy()

    @property
    def velocities_rad_s(self) -> FloatArray:
        """Return the true joint velocities, rad/s."""
        return self._v.copy()

    @property
    def pressures_a_pa(self) -> FloatArray:
        """Return the true pressures of lines a, Pa absolute."""
        return self._p[:, 0].copy()

    @property
    def pressures_b_pa(self) -> FloatArray:
        """Return the true pressures of lines b, Pa absolute."""
        return self._p[:, 1].copy()

    @property
    def chamber_volumes_m3(self) -> FloatArray:
        """Chamber volumes ``(n, 2)`` (a, b) including dead volumes, m^3."""
        return self._volumes(self._q)

    @property
    def pneumatic_torque_nm(self) -> FloatArray:
        """Pneumatic torque ``Q_p = (p_a - p_b) (s1 + s2) r`` acting now (eq. 2), N m."""
        return (self._p[:, 0] - self._p[:, 1]) * self._torque_per_pa

    @property
    def gravity_torque_nm(self) -> FloatArray:
        """Resistive gravity torque ``Q_g(q)`` at the current angles, N m."""
        return self._gravity(self._q)

    @property
    def human_torque_nm(self) -> FloatArray:
        """Total patient torque (external plus impedance model) applied in the last step."""
        return self._patient.total_nm.copy()

    @property
    def air_used_kg(self) -> FloatArray:
        """Net mass drawn from the supply per joint since construction, kg."""
        return self._bank.air_used_kg

    @property
    def vacuum_used_kg(self) -> FloatArray:
        """Net mass pumped into the vacuum per joint since construction, kg."""
        return self._bank.vacuum_used_kg

    @property
    def valves(self) -> npt.NDArray[np.int64]:
        """Commanded valve codes ``(n, 2)`` int array (a, b): the last given to the input."""
        return self._codes_array(self._cmd_codes)

    @property
    def applied_valves(self) -> npt.NDArray[np.int64]:
        """
        Valve codes the valve drivers apply now ``(n, 2)``: the commands after the transport.

        Before the valves' own dead and switch times, and before a stuck valve overrides them
        (:attr:`effective_valves`).
        """
        return self._codes_array(self._applied_codes)

    @property
    def applied_since_s(self) -> FloatArray:
        """
        Return the plant time at which each line's applied code was applied ``(n, 2)``, s.

        0.0 for a line whose code has not changed since the start (closed from t = 0).
        """
        return np.array(self._applied_since).reshape(self._n, 2)

    @property
    def effective_valves(self) -> npt.NDArray[np.int64]:
        """
        Valve codes in effect ``(n, 2)``: the applied ones unless a valve is stuck.

        The code the valves move to; with valve timing a line reaches it after the dead and
        switch times (:attr:`valve_openings`).
        """
        return self._codes_array(self._eff_codes)

    @property
    def valve_openings(self) -> FloatArray:
        """
        Return the opening of each line's supply, vacuum and atmosphere valve ``(n, 2, 3)``.

        In [0, 1]; a line at rest has its effective code's valve fully open (or none).
        """
        openings = np.zeros((self._n, 2, 3))
        for j, code in enumerate(self._eff_codes):
            if code:
                openings[j // 2, j % 2, code - 1] = 1.0
        if self._actuators is not None:
            now = self.time_s
            for j in self._actuators.lines:
                openings[j // 2, j % 2] = self._actuators.openings(j, now)
        return openings

    @property
    def supply_pa(self) -> float:
        """Return the current supply pressure, Pa."""
        return self._faults.supply_pa

    @property
    def vacuum_pa(self) -> float:
        """Return the current vacuum pressure, Pa."""
        return self._faults.vacuum_pa

    def trapped_stiffness_nm_per_rad(self) -> FloatArray:
        """
        Return the eq.-14 stiffness of the trapped air now, N m/rad (per joint).

        ``K = sum over closed, leak-free lines of n p A r^2 / (V / A)``; a line open to a
        reservoir counts as 0 (eq. 17, 18).
        """
        volume = self._volumes(self._q)
        k_line = self._poly_n * self._p * (self._area ** 2 * self._r ** 2)[:, None] / volume
        trapped = ((self._codes_array(self._eff_codes) == CLOSED)
                   & (self._faults.leak_conductance_m3_s_pa == 0.0))
        return np.sum(k_line * trapped, axis=1)

    def _gravity(self, q: FloatArray) -> FloatArray:
        if self._grav_loop:
            return np.array([float(j.gravity.torque_nm(float(t)))
                             for j, t in zip(self._joints, q)])
        return -self._grav_peak * np.cos(q - self._grav_h)

    # ----------------------------------------------------------------- measurement

    def measured_pressures_pa(self) -> tuple[FloatArray, FloatArray]:
        """
        Return the sensor readings ``(p_a, p_b)``, Pa: the transducer model, with faults.

        The reading is the lagged pressure plus seeded noise through the ADC
        (:class:`~exo_pneumatic.plant.sensors.PressureSensors`); noise is drawn for every line
        even when faulted, so the random stream does not depend on the faults.  A 'dropout'
        line reads NaN.
        """
        self._catch_up()
        meas = self._sensors.read()
        if self._faults.sensor:
            self._faults.apply_sensor_faults(meas)
        return meas[:, 0].copy(), meas[:, 1].copy()

    def measured_positions_rad(self) -> FloatArray:
        """Return the position readings, rad: the encoders' last samples (plus reading noise)."""
        self._catch_up()
        q = self._encoders.positions()
        if self._reading_noise_rad > 0.0:
            q += self._rng_q.normal(0.0, self._reading_noise_rad, q.shape)
        return q

    def measured_velocities_rad_s(self) -> FloatArray:
        """
        Return the velocities the encoders' driver publishes, rad/s.

        The difference of consecutive encoder samples over the step, low-pass filtered
        (:class:`~exo_pneumatic.plant.sensors.Encoders`); with an ideal encoder the true
        velocity.
        """
        self._catch_up()
        return self._encoders.velocities()

    # ----------------------------------------------------------------- inputs

    def set_valves(self, joint: JointRef, code_a: int | np.integer[Any],
                   code_b: int | np.integer[Any]) -> None:
        """
        Command the valves of one joint: the command as it arrives at the plant's input now.

        The command transport carries it to the valve drivers (:attr:`applied_valves`), the
        valves then open and close after their dead and switch times.

        :param joint: joint name or index.
        :param code_a: valve code of line a (0 closed, 1 supply, 2 vacuum, 3 atmosphere).
        :param code_b: valve code of line b.
        :raises ValueError: on an unknown joint or an invalid code.
        """
        i = self.index(joint)
        a = code_a if type(code_a) is int and 0 <= code_a <= 3 else validate_code(
            code_a, 'code_a')
        b = code_b if type(code_b) is int and 0 <= code_b <= 3 else validate_code(
            code_b, 'code_b')
        codes = self._cmd_codes
        if codes[2 * i] != a or codes[2 * i + 1] != b:
            codes[2 * i] = a
            codes[2 * i + 1] = b
            queue = self._queue
            if queue is None or queue.push(i, a, b, self._steps * self._dt):
                self._apply_valves(i, a, b)

    def set_human_torque(self, joint: JointRef, torque_nm: float) -> None:
        """
        Set the constant external torque the patient applies (+q direction), N m.

        :param joint: joint name or index.
        :param torque_nm: torque, N m (finite).
        :raises ValueError: on an unknown joint or a non-finite torque.
        """
        self._patient.set_torque(self.index(joint), torque_nm)

    def set_patient_target(self, joint: JointRef, position_rad: float | None,
                           stiffness_nm_per_rad: float = 30.0,
                           damping_nms_per_rad: float = 2.0) -> None:
        """
        Model a patient who wants the joint at ``position_rad`` (impedance, added each step).

        ``tau_h = K_h (theta_h - q) - D_h q'`` is added to the external torque; the interaction
        torque needed to move the arm is :attr:`human_torque_nm`.

        :param joint: joint name or index.
        :param position_rad: the patient's target angle, rad; None or NaN clears the model.
        :param stiffness_nm_per_rad: K_h, N m/rad, >= 0.
        :param damping_nms_per_rad: D_h, N m s/rad, >= 0.
        :raises ValueError: on an unknown joint or invalid numbers.
        """
        self._patient.set_target(self.index(joint), position_rad, stiffness_nm_per_rad,
                                 damping_nms_per_rad)
        self._patient_changed()

    def _patient_changed(self) -> None:
        self._inv_den[...] = 1.0 / (1.0 + self._inv_j_dt * (
            self._visc + self._patient.damping_nms_per_rad))

    def set_brake(self, joint: JointRef, engaged: bool) -> None:
        """
        Engage or release a joint's brake: while engaged the joint holds its angle.

        The simulated arm starts braked (as an arm rests supported while the drives build
        their pressures); the pneumatic torque still acts on the brake, not on the arm.

        :param joint: index or name.
        :param engaged: True to hold the joint where it is now.
        """
        i = self.index(joint)
        self._braked[i] = bool(engaged)
        self._any_braked = bool(self._braked.any())
        self._brake_q[i] = self._q[i]
        if engaged:
            self._v[i] = 0.0

    @property
    def braked(self) -> npt.NDArray[np.bool_]:
        """Return a bool array: True where a joint is held by its brake."""
        return self._braked.copy()

    def set_state(self, joint: JointRef, position_rad: float | None = None,
                  velocity_rad_s: float | None = None, pressure_a_pa: float | None = None,
                  pressure_b_pa: float | None = None) -> None:
        """
        Overwrite part of one joint's state (tests, resets); None keeps a value.

        After a jump in position the pressures (the ones given, or the current ones) hold at
        the new position: the trapped masses are reset to match.  The sensors of what changed
        restart from the new state (no lag, no velocity spike).

        :param joint: joint name or index.
        :param position_rad: angle, rad, inside the range.
        :param velocity_rad_s: velocity, rad/s.
        :param pressure_a_pa: pressure of line a, Pa, >= 0.
        :param pressure_b_pa: pressure of line b, Pa, >= 0.
        :raises ValueError: on an unknown joint or invalid numbers.
        """
        i = self.index(joint)
        if position_rad is not None:
            q = finite('position_rad', position_rad)
            if not self._lower[i] <= q <= self._upper[i]:
                raise ValueError('position_rad {!r} of {} is outside [{}, {}]'.format(
                    q, self._names[i], self._lower[i], self._upper[i]))
        if velocity_rad_s is not None:
            self._v[i] = finite('velocity_rad_s', velocity_rad_s)
        p = self._p.copy()
        mask = np.zeros((self._n, 2), dtype=bool)
        for k, (name, value) in enumerate((('pressure_a_pa', pressure_a_pa),
                                           ('pressure_b_pa', pressure_b_pa))):
            if value is not None:
                p[i, k] = finite(name, value, minimum=0.0)
        if position_rad is not None:
            self._q[i] = q
            mask[i, :] = True
        else:
            mask[i, 0] = pressure_a_pa is not None
            mask[i, 1] = pressure_b_pa is not None
        self._catch_up()
        self._set_pressures(p, mask)
        self._sensors.reset(mask)
        if position_rad is not None or velocity_rad_s is not None:
            self._encoders.reset(i)

    # ----------------------------------------------------------------- faults

    def set_leak(self, joint: JointRef, line: str, sonic_conductance_m3_s_pa: float,
                 critical_ratio: float = 0.3) -> None:
        """
        Inject (or clear with 0) a leak: an ISO 6358 orifice from a line to the atmosphere.

        :param joint: joint name or index.
        :param line: 'a' or 'b'.
        :param sonic_conductance_m3_s_pa: sonic conductance of the leak, m^3/(s Pa), >= 0.
        :param critical_ratio: critical ratio of the leak, in [0, 0.999).
        :raises ValueError: on invalid inputs.
        """
        i = self.index(joint)
        self._faults.set_leak(i, self._line(line), sonic_conductance_m3_s_pa, critical_ratio)
        self._rebuild_bank()

    def set_stuck_valve(self, joint: JointRef, line: str,
                        code: int | np.integer[Any] | None) -> None:
        """
        Make a line behave as valve ``code`` whatever is commanded; None clears the fault.

        The stuck code overrides the applied code at the valve at once (no dead or switch
        time), and so does clearing it.

        :param joint: joint name or index.
        :param line: 'a' or 'b'.
        :param code: valve code 0-3 (stuck closed, or stuck open to a reservoir), or None.
        :raises ValueError: on invalid inputs.
        """
        i = self.index(joint)
        k = self._line(line)
        self._faults.set_stuck(i, k, code)
        j = 2 * i + k
        stuck = self._stuck_codes[j]
        effective = stuck if stuck >= 0 else self._applied_codes[j]
        self._eff_codes[j] = effective
        if self._actuators is not None:
            self._actuators.settle(j)
        self._rebuild_bank()

    def set_sensor_fault(self, joint: JointRef, line: str, kind: str | None,
                         value: float | None = None) -> None:
        """
        Inject (or clear with ``kind=None``) a pressure sensor fault on one line.

        - 'freeze': the reading stays at ``value`` (default: the true pressure now).
        - 'dropout': the reading is NaN.
        - 'offset': the reading jumps by ``value`` Pa (required).
        - 'out_of_range': the reading is ``value`` Pa (required, e.g. -5e4 or 2e6).

        :param joint: joint name or index.
        :param line: 'a' or 'b'.
        :param kind: one of 'freeze', 'dropout', 'offset', 'out_of_range', or None.
        :param value: Pa, see above.
        :raises ValueError: on invalid inputs.
        """
        i = self.index(joint)
        k = self._line(line)
        self._faults.set_sensor(i, k, kind, value, float(self._p[i, k]))

    @property
    def leak_conductances_m3_s_pa(self) -> FloatArray:
        """Sonic conductance of each line's injected leak ``(n, 2)``, m^3/(s Pa) (0: none)."""
        return self._faults.leak_conductance_m3_s_pa.copy()

    @property
    def sensor_faults(self) -> dict[tuple[str, str], tuple[str, float]]:
        """Active sensor faults: ``{(joint name, line): (kind, value)}``."""
        return {(self._names[i], LINES[k]): v for (i, k), v in self._faults.sensor.items()}

    def set_supply_pressure_pa(self, pressure_pa: float) -> None:
        """
        Set the supply pressure, Pa absolute (loss of supply: the atmosphere).

        :param pressure_pa: >= 0, finite.
        :raises ValueError: on an invalid pressure.
        """
        self._faults.set_supply_pa(pressure_pa)
        self._rebuild_bank()

    def set_vacuum_pressure_pa(self, pressure_pa: float) -> None:
        """
        Set the vacuum pressure, Pa absolute (loss of vacuum: the atmosphere).

        :param pressure_pa: >= 0, finite.
        :raises ValueError: on an invalid pressure.
        """
        self._faults.set_vacuum_pa(pressure_pa)
        self._rebuild_bank()

    # ----------------------------------------------------------------- integration

    def step(self) -> None:
        """Advance every joint by one fixed step ``step_s`` (semi-implicit Euler)."""
        # Work that would only add zeros is skipped (no external torque, closed valves, the
        # copy of tau_h when it already holds tau_ext, ideal hardware); the rest runs on
        # preallocated buffers.
        dt = self._dt
        q = self._q
        v = self._v
        p = self._p
        c = self._c
        work = self._work
        mixing = None
        if self._timed:
            queue = self._queue
            if queue is not None and queue.next_due_s <= self._steps * dt + TIME_TOLERANCE_S:
                self._apply_due(self._steps * dt)
            actuators = self._actuators
            if actuators is not None and (actuators.mixing or (self._steps + 0.5) * dt
                                          >= actuators.next_event_s):
                mixing = self._move_valves((self._steps + 0.5) * dt)
        patient = self._patient
        torque = np.subtract(self._p_b, self._p_a, out=self._torque)
        torque *= self._torque_per_pa
        spring = None
        if patient.impedance:
            # tau_ext + K_h (theta_h - q); D_h is implicit, with the joint's damping, below
            spring = np.subtract(patient.target_rad, q, out=self._spring)
            spring *= patient.stiffness_nm_per_rad
            spring += patient.torque_nm
            torque += spring
        elif patient.any_torque:
            torque += patient.torque_nm
        if self._grav_loop:
            torque -= self._gravity(q)
        else:
            if self._grav_h_zero:
                np.cos(q, out=work)
            else:
                np.cos(np.subtract(q, self._grav_h, out=work), out=work)
            work *= self._grav_peak
            torque += work
        if self._coulomb:
            np.tanh(np.multiply(v, self._inv_veps, out=work), out=work)
            work *= self._fc
            torque -= work
        # gas flows at the old pressures (explicit), into the chambers, as R T m_dot dt
        growth = None
        if not self._isothermal:
            growth = self._poly_n * self._volume ** (self._poly_n - 1.0)
        flow = line_flows = None
        if self._bank.flowing or mixing:
            flow, line_flows = self._bank.flows(mixing)
        # mechanics: velocity first, position with the new velocity, inelastic stops
        # linear damping (b + D_h) implicit: v' = (v + dt F / J) / (1 + dt (b + D_h) / J)
        torque *= self._inv_j_dt
        v += torque
        v *= self._inv_den
        if spring is not None:
            np.subtract(spring, patient.damping_nms_per_rad * v, out=patient.total_nm)
            patient.stale = True
        elif patient.stale:
            patient.total_nm[...] = patient.torque_nm
            patient.stale = False
        q_free = np.multiply(v, dt, out=self._q_free)
        q_free += q
        np.maximum(q_free, self._lower, out=q)
        np.minimum(q, self._upper, out=q)
        v *= np.equal(q_free, q, out=self._at_stop)
        if self._any_braked:
            q[self._braked] = self._brake_q[self._braked]
            v[self._braked] = 0.0
        # gas: c = p V^n stays constant in a closed chamber (eq. 6/9 exactly)
        volume = np.multiply(self._v_slope, self._q_col, out=self._volume)
        volume += self._v_base
        if flow is not None:
            if growth is not None:
                flow *= growth
            c += flow
            np.maximum(c, _C_FLOOR, out=c)
        elif line_flows:
            c_flat = self._c_flat
            growth_flat = None if growth is None else growth.reshape(-1)
            for j, f in line_flows.items():
                if growth_flat is not None:
                    f = f * growth_flat.item(j)
                f += c_flat.item(j)
                c_flat[j] = _C_FLOOR if f < _C_FLOOR else f
        if growth is None:
            np.divide(c, volume, out=p)
        else:
            np.divide(c, volume ** self._poly_n, out=p)
        self._steps += 1
        if self._history is not None:
            self._record_step()

    def advance(self, duration_s: float) -> int:
        """
        Advance by ``round(duration_s / step_s)`` fixed steps.

        :param duration_s: duration, s (>= 0, finite).
        :returns: the number of steps taken.
        :raises ValueError: on a negative or non-finite duration.
        """
        steps = int(round(finite('duration_s', duration_s, minimum=0.0) / self._dt))
        for _ in range(steps):
            self.step()
        return steps


__all__ = ['HardwareProfile', 'JointPlantParams', 'LINES', 'PneumaticPlant', 'SENSOR_FAULTS',
           'ValveSupply']
