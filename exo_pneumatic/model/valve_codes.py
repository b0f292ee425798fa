"""
The valve codes of a chamber line: part of the topic contract, shared by plant and control.

Each chamber line has three parallel valves (paper section 2, Figure 2): to the supply, to the
vacuum and to the atmosphere.  A line's command is one code: 0 closed, 1 supply, 2 vacuum,
3 atmosphere (the topic ``/exo/<joint>/valves``, ``std_msgs/UInt8MultiArray [line_a, line_b]``).
The drive (:mod:`exo_pneumatic.control`) sends them, the plant (:mod:`exo_pneumatic.plant`)
obeys them; the orifice flow of an open valve is the plant's (:mod:`exo_pneumatic.plant.valves`,
which re-exports these names).
"""

from __future__ import annotations

import numpy as np

CLOSED, SUPPLY, VACUUM, ATMOSPHERE = 0, 1, 2, 3
VALVE_NAMES = {0: 'closed', 1: 'supply', 2: 'vacuum', 3: 'atmosphere'}

AT_ATMOSPHERE_PA = 10e3
"""A line within this of atmospheric pressure, Pa, does not move with its atmosphere valve
open: a line held open to atmosphere (the least stiffness) is at rest, not in a pulse."""


def moves_line(code: int, pressure_pa: float, p_atm_pa: float,
               at_atmosphere_pa: float = AT_ATMOSPHERE_PA) -> bool:
    """
    Return whether a line's valve code moves its pressure: a pulse, not a closed or vented line.

    Supply and vacuum always do; atmosphere while the line is more than ``at_atmosphere_pa``
    from ``p_atm_pa``.  The open-valve watchdog of a plant or driver closes a joint whose
    code moves a line once its command is older than ``open_valve_timeout_s``; the drives renew
    such a command every cycle (with half the margin, so that they renew whatever a driver
    may close).

    :param code: the line's valve code 0-3.
    :param pressure_pa: the line's pressure, Pa absolute.
    :param p_atm_pa: atmospheric pressure, Pa absolute.
    :param at_atmosphere_pa: the band about ``p_atm_pa`` in which atmosphere is at rest, Pa.
    """
    if code == SUPPLY or code == VACUUM:
        return True
    return code == ATMOSPHERE and abs(pressure_pa - p_atm_pa) > at_atmosphere_pa


def watchdog_closes(age_s: float, codes: tuple[int, int], pressures_pa: tuple[float, float],
                    p_atm_pa: float, valve_timeout_s: float,
                    open_valve_timeout_s: float) -> bool:
    """
    Return whether a plant's or driver's watchdogs close a joint now.

    The valve watchdog closes a joint whose last command is older than ``valve_timeout_s``,
    the open-valve watchdog one in a pulse (:func:`moves_line`) whose last command is older
    than ``open_valve_timeout_s``.  Nothing is due before the shorter of the two: a caller
    may read the pressures only for a joint past it.

    :param age_s: how old the joint's last command is, s.
    :param codes: the codes it applies, line a then line b.
    :param pressures_pa: the lines' pressures, Pa absolute.
    :param p_atm_pa: atmospheric pressure, Pa absolute.
    :param valve_timeout_s: the valve watchdog's timeout, s.
    :param open_valve_timeout_s: the open-valve watchdog's timeout, s.
    """
    if age_s > valve_timeout_s:
        return True
    return age_s > open_valve_timeout_s and any(
        moves_line(code, pressure, p_atm_pa) for code, pressure in zip(codes, pressures_pa))


def validate_code(code: object, name: str = 'valve') -> int:
    """
    Return a valve code as an ``int`` after checking it is one of 0-3.

    :param code: the code (``int`` or numpy integer; ``bool`` and floats are rejected).
    :param name: name of the input, used in the error message.
    :returns: the code as ``int``.
    :raises ValueError: when ``code`` is not an integer in 0-3.
    """
    if isinstance(code, (bool, np.bool_)) or not isinstance(code, (int, np.integer)):
        raise ValueError('{} must be an integer valve code 0-3 ({}), got {!r}'.format(
            name, _codes_text(), code))
    if int(code) not in VALVE_NAMES:
        raise ValueError('{} must be a valve code 0-3 ({}), got {!r}'.format(
            name, _codes_text(), code))
    return int(code)


def _codes_text() -> str:
    return ', '.join('{} {}'.format(k, v) for k, v in VALVE_NAMES.items())
