"""
The check of a finite number, shared by every settings dataclass and the plant's inputs.

A number is an ``int``, a ``float`` or a numpy integer or floating scalar, never a ``bool``;
it must be finite and may be bounded (open or closed at either end).  The error names the
input::

    sonic_conductance_m3_s_pa must be a finite number, got nan
    inertia_kgm2 must be > 0.0, got 0.0
"""

from __future__ import annotations

from collections.abc import Iterable
import math

import numpy as np

NUMBER_TYPES = (int, float, np.integer, np.floating)
"""The types a number may have (``bool`` excluded)."""


def finite(name: str, value: object, minimum: float | None = None,
           maximum: float | None = None, open_min: bool = False,
           open_max: bool = False) -> float:
    """
    Return ``value`` as a float after checking it is a finite number within the bounds.

    :param name: name of the input, used in the error message.
    :param value: the number to check.
    :param minimum: lower bound (None: unbounded).
    :param maximum: upper bound (None: unbounded).
    :param open_min: the lower bound is excluded (``> minimum``), else ``>= minimum``.
    :param open_max: the upper bound is excluded (``< maximum``), else ``<= maximum``.
    :returns: ``float(value)``.
    :raises ValueError: naming the input when it is not a finite number within the bounds.
    """
    if isinstance(value, bool) or not isinstance(value, NUMBER_TYPES):
        raise ValueError('{} must be a finite number, got {!r}'.format(name, value))
    number = float(value)
    if not math.isfinite(number):
        raise ValueError('{} must be a finite number, got {!r}'.format(name, value))
    if minimum is not None and (number <= minimum if open_min else number < minimum):
        raise ValueError('{} must be {} {}, got {!r}'.format(
            name, '>' if open_min else '>=', minimum, value))
    if maximum is not None and (number >= maximum if open_max else number > maximum):
        raise ValueError('{} must be {} {}, got {!r}'.format(
            name, '<' if open_max else '<=', maximum, value))
    return number


def finite_fields(instance: object, names: Iterable[str], prefix: str = '',
                  minimum: float | None = None, open_min: bool = False) -> None:
    """
    Check that the attributes ``names`` of ``instance`` are finite numbers (see :func:`finite`).

    :param instance: a settings dataclass instance.
    :param names: the attributes to check.
    :param prefix: put before each name in the error message (e.g. ``'right_j5.'``).
    :param minimum: lower bound of every attribute (None: unbounded).
    :param open_min: the lower bound is excluded.
    :raises ValueError: naming the first attribute that fails.
    """
    for name in names:
        finite(prefix + name, getattr(instance, name), minimum=minimum, open_min=open_min)
