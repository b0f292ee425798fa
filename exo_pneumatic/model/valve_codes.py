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
