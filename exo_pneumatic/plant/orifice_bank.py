"""
The orifices of every line of the plant, their flows at each step and the air they move.

Each line ``j = 2 joint + line`` has one valve in effect (the code its valves obey: closed,
supply, vacuum or atmosphere) and a leak to the atmosphere; :class:`OrificeBank` keeps their
ISO 6358 parameters (:mod:`exo_pneumatic.plant.valves`) as arrays ``(2, n, 2)`` (valves [0],
leaks [1]) and as floats by line, rebuilt on a fault or source change and updated line by line
on a valve change, never per step.  :meth:`OrificeBank.flows` returns a step's flows: line by
line in plain floats while few lines flow (:data:`SCALAR_LINES`), as arrays beyond that (the
same result to the bit).
Lines whose valves are between two states (:mod:`exo_pneumatic.plant.actuation`) are given
to it with the opening of each valve: their flow is the sum of each valve's opening times its
orifice flow.  The mass drawn from the supply and pumped to the vacuum is summed per line.
"""

from __future__ import annotations

from typing import TypeAlias

from exo_pneumatic.model.valve_codes import SUPPLY
from exo_pneumatic.model.valve_codes import VACUUM
from exo_pneumatic.plant.faults import InjectedFaults
from exo_pneumatic.plant.physical_parameters import ValveSupply
from exo_pneumatic.plant.valves import flow_coefficient
from exo_pneumatic.plant.valves import orifice_flow
from exo_pneumatic.plant.valves import orifice_flows
import numpy as np
import numpy.typing as npt

FloatArray: TypeAlias = npt.NDArray[np.float64]
OrificeParams: TypeAlias = tuple[float, float, float, float]
"""One orifice in floats: reservoir pressure, coefficient, b, ``1 / (1 - b)``."""
Openings: TypeAlias = tuple[float, float, float]
"""The opening fractions of a line's supply, vacuum and atmosphere valves, in [0, 1]."""

SCALAR_LINES = 12
"""Up to this many flowing lines, a step computes their flows one by one in plain floats."""


class OrificeBank:
    """
    The valve and leak orifices of ``n`` joints' lines, with the air they draw and pump.

    Flows are ``R T m_dot dt`` (what the chamber's ``c = p V`` gains in a step when
    isothermal).

    :param supply: the shared :class:`ValveSupply`.
    :param faults: the plant's :class:`InjectedFaults` (leaks, source pressures), read on
        :meth:`rebuild`.
    :param pressures: the plant's line pressures ``(n, 2)``, read by :meth:`flows` (the same
        array, updated in place by the plant).
    :param step_s: the integration step, s.
    :param codes: the valve code each line starts with, flat by line.
    """

    def __init__(self, supply: ValveSupply, faults: InjectedFaults, pressures: FloatArray,
                 step_s: float, codes: list[int]) -> None:
        n = pressures.shape[0]
        self._supply = supply
        self._faults = faults
        self._dt = step_s
        self._rt = supply.gas_constant_j_kg_k * supply.temperature_k
        self._p = pressures
        self._p_flat = pressures.reshape(-1)
        # mass drawn from the supply / pumped to the vacuum, flushed at every valve change;
        # in between, the valve flow is summed per line in _pending
        self._air_lines = np.zeros((n, 2))
        self._vac_lines = np.zeros((n, 2))
        self._air_flat = self._air_lines.reshape(-1)
        self._vac_flat = self._vac_lines.reshape(-1)
        self._pending = np.zeros((n, 2))
        self._pending_flat = self._pending.reshape(-1)
        self._pending_dirty = False
        # (reservoir pressure, coefficient, b, 1/(1-b)), each (2, n, 2): the valves [0] and
        # the leaks [1].  Without leaks only the [0] views are evaluated.
        self._bank = tuple(np.zeros((2, n, 2)) for _ in range(4))
        self._valve_bank = tuple(arr[0] for arr in self._bank)
        self._supply_mask = np.zeros((n, 2))
        self._vacuum_mask = np.zeros((n, 2))
        self._code_list = list(codes)
        self.code_params: list[OrificeParams] = []
        """The orifice of each valve code (index 0-3), in floats."""
        self._valve_lines: dict[int, OrificeParams] = {}
        self._usage_lines: dict[int, bool] = {}
        self._leak_lines: dict[int, OrificeParams] = {}
        self.any_valve = False
        """True when some line's valve in effect is open (a code with a flow)."""
        self.any_leak = False
        """True when some line leaks."""
        self.flowing = False
        """True when some line leaks or has an open valve (:meth:`flows` has work)."""
        self.scalar = True
        """True while few lines flow (:data:`SCALAR_LINES`): flows line by line in floats."""
        self._any_usage = False
        self.rebuild(codes)

    # ------------------------------------------------------------------------- set-up

    def rebuild(self, codes: list[int]) -> None:
        """
        Rebuild every orifice: the valve of ``codes`` (flat by line), the leaks, the sources.

        :param codes: the valve code in effect of each line (0-3), flat by line.
        """
        s = self._supply
        faults = self._faults
        p_by = np.array([s.atmosphere_pa, faults.supply_pa, faults.vacuum_pa, s.atmosphere_pa])
        c_by = np.array([0.0, s.supply_conductance_m3_s_pa, s.vacuum_conductance_m3_s_pa,
                         s.atmosphere_conductance_m3_s_pa])
        b_by = np.array([0.3, s.supply_critical_ratio, s.vacuum_critical_ratio,
                         s.atmosphere_critical_ratio])
        # coefficient per step: c = p V (isothermal) grows by R T dt m_dot
        coef = float(flow_coefficient(1.0, s.temperature_k)) * self._rt * self._dt
        k_by = c_by * coef
        inv_by = 1.0 / (1.0 - b_by)
        self.flush_usage()
        eff = np.array(codes, dtype=np.int64).reshape(self._pending.shape)
        p_res, k, b, inv_span = self._bank
        p_res[0] = p_by[eff]
        k[0] = k_by[eff]
        b[0] = b_by[eff]
        inv_span[0] = inv_by[eff]
        p_res[1] = s.atmosphere_pa
        k[1] = faults.leak_conductance_m3_s_pa * coef
        b[1] = faults.leak_critical_ratio
        inv_span[1] = 1.0 / (1.0 - b[1])
        self._supply_mask[...] = eff == SUPPLY
        self._vacuum_mask[...] = eff == VACUUM
        self.any_leak = bool(np.any(k[1] > 0.0))
        self.flowing = self.any_leak
        self.code_params = list(zip(p_by.tolist(), k_by.tolist(), b_by.tolist(),
                                    inv_by.tolist()))
        self._code_list = eff.ravel().tolist()
        self._valve_lines = {}
        self._usage_lines = {}
        for j, code in enumerate(self._code_list):
            self._line_code_changed(j, code)
        self._leak_lines = {
            j: params for j, params in enumerate(zip(
                p_res[1].ravel().tolist(), k[1].ravel().tolist(), b[1].ravel().tolist(),
                inv_span[1].ravel().tolist())) if params[1] > 0.0}
        self.scalar = len(self._valve_lines) + len(self._leak_lines) <= SCALAR_LINES

    def set_code(self, j: int, code: int) -> None:
        """
        Give line ``j`` the valve ``code`` (as :meth:`rebuild` would, for one line).

        :param j: the line, ``2 joint + line``.
        :param code: its valve code in effect, 0-3.
        """
        codes = self._code_list
        if code != codes[j]:
            i = j // 2
            if j % 2:
                self.set_joint(i, codes[j - 1], code)
            else:
                self.set_joint(i, code, codes[j + 1])

    def set_joint(self, i: int, code_a: int, code_b: int) -> None:
        """
        Give joint ``i``'s lines the valve codes ``code_a``, ``code_b`` (a new command).

        The supply and vacuum sums are flushed first, even when neither code changes.
        """
        if self._pending_dirty:
            self.flush_usage()
        codes = self._code_list
        p_res, k, b, inv_span = self._valve_bank
        for line, code in ((0, code_a), (1, code_b)):
            j = 2 * i + line
            if code == codes[j]:
                continue
            codes[j] = code
            p_res[i, line], k[i, line], b[i, line], inv_span[i, line] = self.code_params[code]
            self._supply_mask[i, line] = code == SUPPLY
            self._vacuum_mask[i, line] = code == VACUUM
            self._line_code_changed(j, code)

    def _line_code_changed(self, j: int, code: int) -> None:
        params = self.code_params[code]
        if params[1] > 0.0:
            self._valve_lines[j] = params
        else:
            self._valve_lines.pop(j, None)
        if code == SUPPLY or code == VACUUM:
            self._usage_lines[j] = code == SUPPLY
        else:
            self._usage_lines.pop(j, None)
        self.any_valve = bool(self._valve_lines)
        self.flowing = self.any_valve or self.any_leak
        self.scalar = len(self._valve_lines) + len(self._leak_lines) <= SCALAR_LINES
        self._any_usage = bool(self._usage_lines)

    def flush_usage(self) -> None:
        """Add the valve flows summed since the last change to the air and vacuum used."""
        # Lines that are neither supply nor vacuum would add zeros, and so would a pending
        # that is all zeros: only the others are summed (one by one when they are few).
        if not self._pending_dirty:
            return
        if len(self._usage_lines) > SCALAR_LINES:
            self._air_lines += self._pending * self._supply_mask / self._rt
            self._vac_lines += self._pending * self._vacuum_mask / self._rt
        else:
            pending = self._pending_flat
            for j, supply in self._usage_lines.items():
                used = self._air_flat if supply else self._vac_flat
                used[j] = used.item(j) + pending.item(j) / self._rt
        self._pending[...] = 0.0
        self._pending_dirty = False

    # ------------------------------------------------------------------------- per step

    def flows(self, mixing: dict[int, Openings] | None = None
              ) -> tuple[FloatArray | None, dict[int, float] | None]:
        """
        Return this step's flow into every line at the current pressures (explicit).

        :param mixing: ``{line: openings}`` of the lines between two valve states, whose bank
            code is closed (None: none).
        :returns: ``(flow, None)`` with an ``(n, 2)`` array, ``(None, {line: flow})`` of the
            few lines that flow (the others have none), or ``(None, None)`` when none flows.
        """
        if mixing:
            return self._flows_mixing(mixing)
        if self.scalar:
            # orifice_flow line by line in floats: what orifice_flows gives for the bank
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
            return None, flows
        return self._flows_array(), None

    def _flows_mixing(self, mixing: dict[int, Openings]
                      ) -> tuple[FloatArray | None, dict[int, float] | None]:
        """Return :meth:`flows` with the lines of ``mixing`` between two valve states."""
        if len(self._valve_lines) + len(self._leak_lines) + len(mixing) <= SCALAR_LINES:
            flows = self.flows()[1] if self.flowing else {}
            assert flows is not None
            self._mixing_flows(mixing, flows)
            return None, flows
        flow = self._flows_array()
        flat = flow.reshape(-1)
        extra: dict[int, float] = {}
        self._mixing_flows(mixing, extra)
        for j, f in extra.items():
            flat[j] = flat.item(j) + f
        return flow, None

    def _flows_array(self) -> FloatArray:
        """Return the flow of every line as an array ``(n, 2)`` (many lines flow)."""
        if self.any_leak:
            p_res, k, b, inv_span = self._bank
            both = orifice_flows(p_res, self._p, k, b, inv_span)
            if self._any_usage:
                self._pending += both[0]
                self._pending_dirty = True
            return np.add(both[0], both[1])
        p_res, k, b, inv_span = self._valve_bank
        flow = orifice_flows(p_res, self._p, k, b, inv_span)
        if self._any_usage:
            self._pending += flow
            self._pending_dirty = True
        return flow

    def _mixing_flows(self, mixing: dict[int, Openings], flows: dict[int, float]) -> None:
        """Add the flows of the lines between two valve states to ``flows``, and their air."""
        p = self._p_flat
        params = self.code_params
        rt = self._rt
        for j, openings in mixing.items():
            total = 0.0
            p_line = p.item(j)
            for code, opening in enumerate(openings, start=1):
                if opening <= 0.0:
                    continue
                p_res, k, b, inv_span = params[code]
                if k <= 0.0:
                    continue
                f = opening * orifice_flow(p_res, p_line, k, b, inv_span)
                total += f
                if code == SUPPLY:
                    self._air_flat[j] = self._air_flat.item(j) + f / rt
                elif code == VACUUM:
                    self._vac_flat[j] = self._vac_flat.item(j) + f / rt
            if total != 0.0:
                flows[j] = flows[j] + total if j in flows else total

    # ------------------------------------------------------------------------- air used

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


__all__ = ['OrificeBank', 'OrificeParams', 'Openings', 'SCALAR_LINES']
