"""
The faults injected into the simulated plant: leaks, stuck valves, sensor faults, lost sources.

:class:`InjectedFaults` holds them, validated, per line (index ``(joint, line)``); the plant
composes it: the orifice bank (:mod:`exo_pneumatic.plant.orifice_bank`) reads the leaks and
the source pressures, the plant the stuck valves (which override the applied code at the
valve), and the sensors' readings get the sensor faults on top
(:meth:`InjectedFaults.apply_sensor_faults`).  See docs/plant.md.
"""

from __future__ import annotations

from typing import Any

from exo_pneumatic.model.checks import finite
from exo_pneumatic.model.valve_codes import validate_code
from exo_pneumatic.plant.physical_parameters import check_critical_ratio
import numpy as np
import numpy.typing as npt

SENSOR_FAULTS = ('freeze', 'dropout', 'offset', 'out_of_range')
"""The kinds of pressure sensor fault."""

NO_STUCK = -1
"""The stuck code of a line whose valves obey: no fault."""


class InjectedFaults:
    """
    The faults of ``n`` joints' lines (arrays ``(n, 2)``, columns a, b), changed at run time.

    :param n: number of joints.
    :param supply_pa: the supply pressure without a fault, Pa.
    :param vacuum_pa: the vacuum pressure without a fault, Pa.
    """

    def __init__(self, n: int, supply_pa: float, vacuum_pa: float) -> None:
        self.leak_conductance_m3_s_pa = np.zeros((n, 2))
        """Sonic conductance of each line's leak to the atmosphere, m^3/(s Pa) (0: none)."""
        self.leak_critical_ratio = np.full((n, 2), 0.3)
        """Critical ratio b of each line's leak."""
        self.stuck = np.full((n, 2), NO_STUCK, dtype=np.int64)
        """The code each line's valves are stuck in (:data:`NO_STUCK`: none)."""
        self.stuck_codes: list[int] = self.stuck.ravel().tolist()
        """:attr:`stuck` flat, by line ``2 joint + line``, as ints."""
        self.supply_pa = float(supply_pa)
        """The supply pressure now, Pa."""
        self.vacuum_pa = float(vacuum_pa)
        """The vacuum pressure now, Pa."""
        self.sensor: dict[tuple[int, int], tuple[str, float]] = {}
        """``{(joint, line): (kind, value)}`` of the sensor faults."""

    def set_leak(self, i: int, k: int, sonic_conductance_m3_s_pa: float,
                 critical_ratio: float = 0.3) -> None:
        """
        Set (or clear with 0) the leak of line ``k`` of joint ``i``.

        :param i: joint index.
        :param k: line index (0 a, 1 b).
        :param sonic_conductance_m3_s_pa: sonic conductance of the leak, m^3/(s Pa), >= 0.
        :param critical_ratio: critical ratio of the leak, in [0, 0.999).
        :raises ValueError: naming an invalid input; nothing changes then.
        """
        c = finite('sonic_conductance_m3_s_pa', sonic_conductance_m3_s_pa, minimum=0.0)
        b = check_critical_ratio('critical_ratio', critical_ratio)
        self.leak_conductance_m3_s_pa[i, k] = c
        self.leak_critical_ratio[i, k] = b

    def set_stuck(self, i: int, k: int, code: int | np.integer[Any] | None) -> None:
        """
        Make line ``k`` of joint ``i`` behave as valve ``code`` whatever is applied (None: obey).

        :raises ValueError: for a code other than 0-3 or None.
        """
        value = NO_STUCK if code is None else validate_code(code, 'code')
        self.stuck[i, k] = value
        self.stuck_codes[2 * i + k] = value

    def set_sensor(self, i: int, k: int, kind: str | None, value: float | None,
                   true_pa: float) -> None:
        """
        Set (or clear with ``kind=None``) the sensor fault of line ``k`` of joint ``i``.

        :param kind: one of :data:`SENSOR_FAULTS`, or None.
        :param value: Pa: the frozen reading ('freeze', default ``true_pa``), the offset
            ('offset', required), the reading ('out_of_range', required); None for 'dropout'.
        :param true_pa: the true pressure now (what 'freeze' holds by default).
        :raises ValueError: naming an invalid input.
        """
        if kind is None:
            self.sensor.pop((i, k), None)
            return
        if kind not in SENSOR_FAULTS:
            raise ValueError('kind must be one of {} or None, got {!r}'.format(
                ', '.join(SENSOR_FAULTS), kind))
        if kind == 'dropout':
            if value is not None:
                raise ValueError("value must be None for kind 'dropout', got {!r}".format(value))
            stored = float('nan')
        elif kind == 'freeze':
            stored = float(true_pa) if value is None else finite('value', value)
        else:
            if value is None:
                raise ValueError('value (Pa) is required for kind {!r}'.format(kind))
            stored = finite('value', value)
        self.sensor[(i, k)] = (kind, stored)

    def set_supply_pa(self, pressure_pa: float) -> None:
        """Set the supply pressure, Pa absolute (>= 0; the atmosphere: supply lost)."""
        self.supply_pa = finite('pressure_pa', pressure_pa, minimum=0.0)

    def set_vacuum_pa(self, pressure_pa: float) -> None:
        """Set the vacuum pressure, Pa absolute (>= 0; the atmosphere: vacuum lost)."""
        self.vacuum_pa = finite('pressure_pa', pressure_pa, minimum=0.0)

    def apply_sensor_faults(self, readings: npt.NDArray[np.float64]) -> None:
        """
        Put the sensor faults into ``readings`` ``(n, 2)``, in place.

        'freeze' and 'out_of_range' replace the reading, 'dropout' makes it NaN, 'offset' adds.
        """
        for (i, k), (kind, value) in self.sensor.items():
            if kind == 'freeze' or kind == 'out_of_range':
                readings[i, k] = value
            elif kind == 'dropout':
                readings[i, k] = np.nan
            else:
                readings[i, k] += value


__all__ = ['InjectedFaults', 'NO_STUCK', 'SENSOR_FAULTS']
