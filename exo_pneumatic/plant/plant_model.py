"""
Physics of the simulated plant: valves, chamber air and the arm of every joint (no ROS).

Per joint (vectorised over joints with numpy), at a fixed step (default 1 kHz), with the
parameters of :mod:`exo_pneumatic.plant.params`:

- piston deviation ``x = (q - stroke_centre) r`` (eq. 13), chamber volumes
  ``V_a = A (X0 - x) + Vdead_a``, ``V_b = A (L - X0 + x) + Vdead_b``, ``A = s1 + s2``;
- line mass flow through the valve in effect (ISO 6358, :mod:`exo_pneumatic.plant.valves`) from
  the supply, to the vacuum or to/from the atmosphere, plus an injected leak to atmosphere;
- chamber gas: ``dp/dt = (n / V) (R T m_dot - p dV/dt)``.  The state integrated is the
  polytropic constant ``c = p V^n`` with ``dc/dt = n R T V^(n-1) m_dot``: a closed chamber keeps
  ``c`` exactly, so it follows eq. 6/9 (``p V^n = const``) to rounding at any step size;
- joint: ``J q'' = tau_h - Q_p - Q_g(q) - b q' - Fc tanh(q'/v_eps)`` (resistive-torque
  convention, eq. 1), ``Q_p = (p_a - p_b) (s1 + s2) r`` (eq. 2, 7, 10), semi-implicit Euler
  (velocity first, with the linear damping ``b + D_h`` implicit; position with the new
  velocity; gas with the new volume); inelastic hard stops at the joint range.

Faults are injected with ``set_leak``, ``set_stuck_valve``, ``set_sensor_fault``,
``set_supply_pressure_pa`` and ``set_vacuum_pressure_pa``.  See docs/plant.md.
"""

from __future__ import annotations

from collections.abc import Iterable
import math
from typing import Any
from typing import TypeAlias

from exo_pneumatic.model.checks import finite
from exo_pneumatic.model.valve_codes import CLOSED
from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.model.valve_codes import validate_code
from exo_pneumatic.plant.params import check_critical_ratio
from exo_pneumatic.plant.params import JointPlantParams
from exo_pneumatic.plant.params import ValveSupply
from exo_pneumatic.plant.valves import flow_coefficient
from exo_pneumatic.plant.valves import orifice_flow
from exo_pneumatic.plant.valves import orifice_flows
import numpy as np
import numpy.typing as npt

LINES = ('a', 'b')
_MAX_EXPLICIT = 1.0
"""Bound on the explicit terms ``Fc / v_eps dt / J`` and ``K_h dt^2 / J`` (2 and 4 unstable)."""
_C_FLOOR = 1e-200
"""Floor of ``p V^n``: keeps pressures >= 0 (and > 0, so pressure ratios stay defined)."""
SENSOR_FAULTS = ('freeze', 'dropout', 'offset', 'out_of_range')
_SCALAR_LINES = 12
"""Up to this many flowing lines, a step computes their flows one by one in plain floats."""

FloatArray: TypeAlias = npt.NDArray[np.float64]
"""An array of floats (float64)."""
JointRef: TypeAlias = str | int | np.integer[Any]
"""A joint of the plant, by name or by index."""
_OrificeParams: TypeAlias = tuple[float, float, float, float]
"""One line's orifice in floats: reservoir pressure, coefficient, b, ``1 / (1 - b)``."""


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
    :param noise_std_pa: standard deviation of the pressure sensor noise, Pa.
    :param position_noise_std_rad: standard deviation of the position sensor noise, rad.
    :param seed: seed of the sensor-noise generators.
    """

    def __init__(self, joints: Iterable[JointPlantParams], supply: ValveSupply = ValveSupply(),
                 step_s: float = 1e-3, initial_positions_rad: npt.ArrayLike | None = None,
                 initial_pressure_pa: npt.ArrayLike | None = None, noise_std_pa: float = 0.0,
                 position_noise_std_rad: float = 0.0, seed: int = 0) -> None:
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
        self._noise_pa = finite('noise_std_pa', noise_std_pa, minimum=0.0)
        self._noise_rad = finite('position_noise_std_rad', position_noise_std_rad, minimum=0.0)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError('seed must be a non-negative integer, got {!r}'.format(seed))
        rng_p, rng_q = np.random.SeedSequence(int(seed)).spawn(2)
        self._rng_p = np.random.default_rng(rng_p)
        self._rng_q = np.random.default_rng(rng_q)

        self._joints = joints
        self._names = names
        self._index = {name: i for i, name in enumerate(names)}
        n = len(joints)
        self._n = n
        geo = [j.geometry for j in joints]
        self._area = np.array([g.area_m2 for g in geo])
        self._r = np.array([g.reel_radius_m for g in geo])
        self._torque_per_pa = self._area * self._r
        self._poly_n = np.array([g.polytropic_n for g in geo])[:, None]
        self._isothermal = bool(np.all(self._poly_n == 1.0))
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
                    step_s, names[i], coulomb_dt[i], _MAX_EXPLICIT))
        self._setup_gravity()

        # q and v are only ever updated in place: _q_col is a view of q as a column
        self._q = self._initial_positions(initial_positions_rad)
        self._v = np.zeros(n)
        self._q_col = self._q[:, None]
        # V = slope q + base (both (n, 2)): the chamber volumes as a linear function of q
        coefficients = np.array([j.geometry.volume_coefficients(j.stroke_centre_rad)
                                 for j in joints])
        self._v_slope = coefficients[:, 0::2].copy()
        self._v_base = coefficients[:, 1::2].copy()
        self._volume = np.zeros((n, 2))
        self._q_free = np.zeros(n)
        self._at_stop = np.zeros(n, dtype=bool)
        self._torque = np.zeros(n)
        self._work = np.zeros(n)
        self._braked = np.zeros(n, dtype=bool)
        self._any_braked = False
        self._brake_q = np.zeros(n)
        self._supply = supply
        self._rt = supply.gas_constant_j_kg_k * supply.temperature_k
        p0 = self._initial_pressures(initial_pressure_pa)
        self._p = np.empty((n, 2))
        self._c = np.empty((n, 2))
        # flat views, index 2 i + line, for the per-line flows
        self._p_flat = self._p.reshape(-1)
        self._c_flat = self._c.reshape(-1)
        self._set_pressures(p0, np.ones((n, 2), dtype=bool))

        self._tau_ext = np.zeros(n)
        self._any_tau_ext = False
        self._tau_h_is_ext = False
        self._k_h = np.zeros(n)
        self._d_h = np.zeros(n)
        self._q_h = np.zeros(n)
        self._tau_h = np.zeros(n)
        self._spring = np.zeros(n)
        self._inv_den = np.zeros(n)
        self._patient_changed()
        # mass drawn from the supply / pumped to the vacuum, flushed at every valve change;
        # in between, the valve flow (as R T m dt) is summed per line in _pending
        self._air_lines = np.zeros((n, 2))
        self._vac_lines = np.zeros((n, 2))
        self._air_flat = self._air_lines.reshape(-1)
        self._vac_flat = self._vac_lines.reshape(-1)
        self._pending = np.zeros((n, 2))
        self._pending_flat = self._pending.reshape(-1)
        self._pending_dirty = False
        self._steps = 0

        self._cmd = np.zeros((n, 2), dtype=np.int64)
        self._stuck = np.full((n, 2), -1, dtype=np.int64)
        self._leak_c = np.zeros((n, 2))
        self._leak_b = np.full((n, 2), 0.3)
        self._sensor: dict[tuple[int, int], tuple[str, float]] = {}
        self._supply_pa = supply.supply_pa
        self._vacuum_pa = supply.vacuum_pa
        # Orifice bank (reservoir pressure, coefficient, b, 1/(1-b)), each (2, n, 2): the valves
        # in effect [0] and the leaks [1]; rebuilt on every command or fault change, not per
        # step.  Without leaks only the [0] views are evaluated.
        self._bank = tuple(np.zeros((2, n, 2)) for _ in range(4))
        self._valve_bank = tuple(arr[0] for arr in self._bank)
        self._supply_mask = np.zeros((n, 2))
        self._vacuum_mask = np.zeros((n, 2))
        self._p_a = self._p[:, 0]
        self._p_b = self._p[:, 1]
        self._any_leak = False
        self._rebuild_bank()

    # ----------------------------------------------------------------- set-up helpers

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

    def _rebuild_bank(self) -> None:
        s = self._supply
        eff = np.where(self._stuck >= 0, self._stuck, self._cmd)
        p_by = np.array([s.atmosphere_pa, self._supply_pa, self._vacuum_pa, s.atmosphere_pa])
        c_by = np.array([0.0, s.supply_conductance_m3_s_pa, s.vacuum_conductance_m3_s_pa,
                         s.atmosphere_conductance_m3_s_pa])
        b_by = np.array([0.3, s.supply_critical_ratio, s.vacuum_critical_ratio,
                         s.atmosphere_critical_ratio])
        # coefficient per step: c = p V (isothermal) grows by R T dt m_dot
        coef = float(flow_coefficient(1.0, s.temperature_k)) * self._rt * self._dt
        k_by = c_by * coef
        inv_by = 1.0 / (1.0 - b_by)
        self._flush_usage()
        p_res, k, b, inv_span = self._bank
        p_res[0] = p_by[eff]
        k[0] = k_by[eff]
        b[0] = b_by[eff]
        inv_span[0] = inv_by[eff]
        p_res[1] = s.atmosphere_pa
        k[1] = self._leak_c * coef
        b[1] = self._leak_b
        inv_span[1] = 1.0 / (1.0 - b[1])
        self._supply_mask[...] = eff == SUPPLY
        self._vacuum_mask[...] = eff == VACUUM
        self._any_leak = bool(np.any(k[1] > 0.0))
        self._eff = eff
        # The same in floats, by line (index 2 i + line), for set_valves and the per-line flows:
        # the parameters of each valve code, and {line: parameters} of the lines that flow.
        self._code_params = list(zip(p_by.tolist(), k_by.tolist(), b_by.tolist(),
                                     inv_by.tolist()))
        self._cmd_codes = self._cmd.ravel().tolist()
        self._stuck_codes = self._stuck.ravel().tolist()
        self._eff_codes = eff.ravel().tolist()
        self._valve_lines: dict[int, _OrificeParams] = {}
        self._usage_lines: dict[int, bool] = {}
        for j, code in enumerate(self._eff_codes):
            self._line_code_changed(j, code)
        self._leak_lines = {
            j: params for j, params in enumerate(zip(
                p_res[1].ravel().tolist(), k[1].ravel().tolist(), b[1].ravel().tolist(),
                inv_span[1].ravel().tolist())) if params[1] > 0.0}

    def _update_joint_valves(self, i: int) -> None:
        """Bring joint ``i``'s lines of the bank up to a new command (as _rebuild_bank would)."""
        self._flush_usage()
        p_res, k, b, inv_span = self._valve_bank
        for line in (0, 1):
            j = 2 * i + line
            code = self._stuck_codes[j]
            if code < 0:
                code = self._cmd_codes[j]
            if code == self._eff_codes[j]:
                continue
            self._eff_codes[j] = code
            self._eff[i, line] = code
            p_res[i, line], k[i, line], b[i, line], inv_span[i, line] = self._code_params[code]
            self._supply_mask[i, line] = code == SUPPLY
            self._vacuum_mask[i, line] = code == VACUUM
            self._line_code_changed(j, code)

    def _line_code_changed(self, j: int, code: int) -> None:
        params = self._code_params[code]
        if params[1] > 0.0:
            self._valve_lines[j] = params
        else:
            self._valve_lines.pop(j, None)
        if code == SUPPLY or code == VACUUM:
            self._usage_lines[j] = code == SUPPLY
        else:
            self._usage_lines.pop(j, None)
        self._any_valve = bool(self._valve_lines)
        self._any_usage = bool(self._usage_lines)

    def _flush_usage(self) -> None:
        # Lines that are neither supply nor vacuum would add zeros, and so would a pending
        # that is all zeros: only the others are summed (one by one when they are few).
        if not self._pending_dirty:
            return
        if len(self._usage_lines) > _SCALAR_LINES:
            self._air_lines += self._pending * self._supply_mask / self._rt
            self._vac_lines += self._pending * self._vacuum_mask / self._rt
        else:
            pending = self._pending_flat
            for j, supply in self._usage_lines.items():
                used = self._air_flat if supply else self._vac_flat
                used[j] = used.item(j) + pending.item(j) / self._rt
        self._pending[...] = 0.0
        self._pending_dirty = False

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
        return self._tau_h.copy()

    @property
    def air_used_kg(self) -> FloatArray:
        """Net mass drawn from the supply per joint since construction, kg."""
        air = self._air_lines + self._pending * self._supply_mask / self._rt
        return air.sum(axis=1)

    @property
    def vacuum_used_kg(self) -> FloatArray:
        """Net mass pumped into the vacuum per joint since construction, kg."""
        vac = self._vac_lines + self._pending * self._vacuum_mask / self._rt
        return -vac.sum(axis=1)

    @property
    def valves(self) -> npt.NDArray[np.int64]:
        """Commanded valve codes ``(n, 2)`` int array (a, b)."""
        return self._cmd.copy()

    @property
    def effective_valves(self) -> npt.NDArray[np.int64]:
        """Valve codes in effect ``(n, 2)``: the commanded ones unless a valve is stuck."""
        return self._eff.copy()

    @property
    def supply_pa(self) -> float:
        """Return the current supply pressure, Pa."""
        return self._supply_pa

    @property
    def vacuum_pa(self) -> float:
        """Return the current vacuum pressure, Pa."""
        return self._vacuum_pa

    def trapped_stiffness_nm_per_rad(self) -> FloatArray:
        """
        Return the eq.-14 stiffness of the trapped air now, N m/rad (per joint).

        ``K = sum over closed, leak-free lines of n p A r^2 / (V / A)``; a line open to a
        reservoir counts as 0 (eq. 17, 18).
        """
        volume = self._volumes(self._q)
        k_line = self._poly_n * self._p * (self._area ** 2 * self._r ** 2)[:, None] / volume
        trapped = (self._eff == CLOSED) & (self._leak_c == 0.0)
        return np.sum(k_line * trapped, axis=1)

    def _gravity(self, q: FloatArray) -> FloatArray:
        if self._grav_loop:
            return np.array([float(j.gravity.torque_nm(float(t)))
                             for j, t in zip(self._joints, q)])
        return -self._grav_peak * np.cos(q - self._grav_h)

    # ----------------------------------------------------------------- measurement

    def measured_pressures_pa(self) -> tuple[FloatArray, FloatArray]:
        """
        Return the sensor readings ``(p_a, p_b)``, Pa: truth plus seeded noise, with faults.

        Noise is drawn for every line even when faulted, so the random stream does not depend
        on the faults.  A 'dropout' line reads NaN.
        """
        meas = self._p.copy()
        if self._noise_pa > 0.0:
            meas += self._rng_p.normal(0.0, self._noise_pa, meas.shape)
        for (i, k), (kind, value) in self._sensor.items():
            if kind == 'freeze' or kind == 'out_of_range':
                meas[i, k] = value
            elif kind == 'dropout':
                meas[i, k] = math.nan
            else:
                meas[i, k] += value
        return meas[:, 0].copy(), meas[:, 1].copy()

    def measured_positions_rad(self) -> FloatArray:
        """Return the position sensor readings, rad: truth plus seeded noise."""
        q = self._q.copy()
        if self._noise_rad > 0.0:
            q += self._rng_q.normal(0.0, self._noise_rad, q.shape)
        return q

    # ----------------------------------------------------------------- inputs

    def set_valves(self, joint: JointRef, code_a: int | np.integer[Any],
                   code_b: int | np.integer[Any]) -> None:
        """
        Command the valves of one joint.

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
            self._cmd[i, 0] = a
            self._cmd[i, 1] = b
            self._update_joint_valves(i)

    def set_human_torque(self, joint: JointRef, torque_nm: float) -> None:
        """
        Set the constant external torque the patient applies (+q direction), N m.

        :param joint: joint name or index.
        :param torque_nm: torque, N m (finite).
        :raises ValueError: on an unknown joint or a non-finite torque.
        """
        i = self.index(joint)
        self._tau_ext[i] = finite('torque_nm', torque_nm)
        self._any_tau_ext = bool(np.any(self._tau_ext != 0.0))
        self._tau_h_is_ext = False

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
        i = self.index(joint)
        if position_rad is None or (isinstance(position_rad, (float, np.floating)) and
                                    math.isnan(position_rad)):
            self._k_h[i] = 0.0
            self._d_h[i] = 0.0
            self._q_h[i] = 0.0
            self._patient_changed()
            return
        q_h = finite('position_rad', position_rad)
        k_h = finite('stiffness_nm_per_rad', stiffness_nm_per_rad, minimum=0.0)
        d_h = finite('damping_nms_per_rad', damping_nms_per_rad, minimum=0.0)
        if k_h * self._inv_j_dt[i] * self._dt >= _MAX_EXPLICIT:
            raise ValueError('stiffness_nm_per_rad {!r} is too high for joint {} at step_s {}'
                             .format(k_h, self._names[i], self._dt))
        self._q_h[i] = q_h
        self._k_h[i] = k_h
        self._d_h[i] = d_h
        self._patient_changed()

    def _patient_changed(self) -> None:
        self._patient = bool(np.any(self._k_h > 0.0) or np.any(self._d_h > 0.0))
        self._inv_den[...] = 1.0 / (1.0 + self._inv_j_dt * (self._visc + self._d_h))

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
        the new position: the trapped masses are reset to match.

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
        self._set_pressures(p, mask)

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
        k = self._line(line)
        c = finite('sonic_conductance_m3_s_pa', sonic_conductance_m3_s_pa, minimum=0.0)
        self._leak_c[i, k] = c
        self._leak_b[i, k] = check_critical_ratio('critical_ratio', critical_ratio)
        self._rebuild_bank()

    def set_stuck_valve(self, joint: JointRef, line: str,
                        code: int | np.integer[Any] | None) -> None:
        """
        Make a line behave as valve ``code`` whatever is commanded; None clears the fault.

        :param joint: joint name or index.
        :param line: 'a' or 'b'.
        :param code: valve code 0-3 (stuck closed, or stuck open to a reservoir), or None.
        :raises ValueError: on invalid inputs.
        """
        i = self.index(joint)
        k = self._line(line)
        self._stuck[i, k] = -1 if code is None else validate_code(code, 'code')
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
        if kind is None:
            self._sensor.pop((i, k), None)
            return
        if kind not in SENSOR_FAULTS:
            raise ValueError('kind must be one of {} or None, got {!r}'.format(
                ', '.join(SENSOR_FAULTS), kind))
        if kind == 'dropout':
            if value is not None:
                raise ValueError("value must be None for kind 'dropout', got {!r}".format(value))
            stored = math.nan
        elif kind == 'freeze':
            stored = float(self._p[i, k]) if value is None else finite('value', value)
        else:
            if value is None:
                raise ValueError('value (Pa) is required for kind {!r}'.format(kind))
            stored = finite('value', value)
        self._sensor[(i, k)] = (kind, stored)

    @property
    def sensor_faults(self) -> dict[tuple[str, str], tuple[str, float]]:
        """Active sensor faults: ``{(joint name, line): (kind, value)}``."""
        return {(self._names[i], LINES[k]): v for (i, k), v in self._sensor.items()}

    def set_supply_pressure_pa(self, pressure_pa: float) -> None:
        """
        Set the supply pressure, Pa absolute (loss of supply: the atmosphere).

        :param pressure_pa: >= 0, finite.
        :raises ValueError: on an invalid pressure.
        """
        self._supply_pa = finite('pressure_pa', pressure_pa, minimum=0.0)
        self._rebuild_bank()

    def set_vacuum_pressure_pa(self, pressure_pa: float) -> None:
        """
        Set the vacuum pressure, Pa absolute (loss of vacuum: the atmosphere).

        :param pressure_pa: >= 0, finite.
        :raises ValueError: on an invalid pressure.
        """
        self._vacuum_pa = finite('pressure_pa', pressure_pa, minimum=0.0)
        self._rebuild_bank()

    # ----------------------------------------------------------------- integration

    def step(self) -> None:
        """Advance every joint by one fixed step ``step_s`` (semi-implicit Euler)."""
        # Work that would only add zeros is skipped (no external torque, closed valves, the
        # copy of tau_h when it already holds tau_ext); the rest runs on preallocated buffers.
        dt = self._dt
        q = self._q
        v = self._v
        p = self._p
        c = self._c
        work = self._work
        torque = np.subtract(self._p_b, self._p_a, out=self._torque)
        torque *= self._torque_per_pa
        if self._patient:
            spring = np.subtract(self._q_h, q, out=self._spring)
            spring *= self._k_h
            spring += self._tau_ext
            torque += spring
        elif self._any_tau_ext:
            torque += self._tau_ext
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
        flow = None
        line_flows = None
        if self._any_leak or self._any_valve:
            if len(self._valve_lines) + len(self._leak_lines) <= _SCALAR_LINES:
                line_flows = self._line_flows()
            elif self._any_leak:
                p_res, k, b, inv_span = self._bank
                both = orifice_flows(p_res, p, k, b, inv_span)
                if self._any_usage:
                    self._pending += both[0]
                    self._pending_dirty = True
                flow = np.add(both[0], both[1])
            else:
                p_res, k, b, inv_span = self._valve_bank
                flow = orifice_flows(p_res, p, k, b, inv_span)
                if self._any_usage:
                    self._pending += flow
                    self._pending_dirty = True
        # mechanics: velocity first, position with the new velocity, inelastic stops
        # linear damping (b + D_h) implicit: v' = (v + dt F / J) / (1 + dt (b + D_h) / J)
        torque *= self._inv_j_dt
        v += torque
        v *= self._inv_den
        if self._patient:
            np.subtract(spring, self._d_h * v, out=self._tau_h)
            self._tau_h_is_ext = False
        elif not self._tau_h_is_ext:
            self._tau_h[...] = self._tau_ext
            self._tau_h_is_ext = True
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

    def _line_flows(self) -> dict[int, float]:
        """
        Return ``{line: flow}`` of the lines with an open valve or a leak, as ``R T m_dot dt``.

        :func:`~exo_pneumatic.plant.valves.orifice_flow` line by line in floats, which gives
        what :func:`~exo_pneumatic.plant.valves.orifice_flows` gives for the whole bank (the
        step uses it when few lines flow); the valve flows are added to the supply and vacuum
        accounting.  Lines absent from the result have no flow.
        """
        p = self._p_flat
        flows = {}
        usage = self._any_usage
        pending = self._pending_flat
        for j, (p_res, k, b, inv_span) in self._valve_lines.items():
            f = orifice_flow(p_res, p.item(j), k, b, inv_span)
            if usage:
                pending[j] = pending.item(j) + f
            flows[j] = f
        if usage and flows:
            self._pending_dirty = True
        for j, (p_res, k, b, inv_span) in self._leak_lines.items():
            f = orifice_flow(p_res, p.item(j), k, b, inv_span)
            flows[j] = flows[j] + f if j in flows else f
        return flows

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


__all__ = ['JointPlantParams', 'LINES', 'PneumaticPlant', 'SENSOR_FAULTS', 'ValveSupply']
