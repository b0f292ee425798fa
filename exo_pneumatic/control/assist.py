"""
Assist as needed: the joint stiffness adapted from the tracking error, with forgetting.

In ``assist_as_needed`` a drive follows the commanded position as in ``robot_in_charge``, but
with a stiffness ``K`` that it adapts every control cycle from the tracking error ``e``
(command minus position) of the exercise being played: the assistance rises while the patient
lags and decays while he does the work.  This is the error-based adaptation with a forgetting
factor of Emken et al. (2007), ``u[i+1] = f u[i] + g e[i]``, and of Wolbrecht et al. (2008) on
the pneumatic Pneu-WREX, written in continuous time so that it does not depend on the control
rate::

    dK/dt = gain * max(|e| - deadband, 0) - (K - K_min) / forgetting_time

integrated exactly over one cycle ``dt`` with ``e`` held (``f = exp(-dt / forgetting_time)``
is Emken's forgetting factor, ``g = gain * forgetting_time * (1 - f)`` his gain), the change
limited to ``max_rate * dt`` and the result clipped to ``[K_min, K_max]``.  With a constant
error the stiffness settles at ``K_min + gain * (|e| - deadband) * forgetting_time`` (clipped);
with no error it returns to ``K_min`` with the time constant ``forgetting_time``.

Pure functions of floats; the drive (:mod:`exo_pneumatic.control.drive_control`) holds the
state and turns the stiffness into chamber references through its bumpless ramp.
"""

from __future__ import annotations

import dataclasses
import math

from exo_pneumatic.model.checks import finite


@dataclasses.dataclass(frozen=True)
class AssistSettings:
    """
    Parameters of the assist-as-needed adaptation; SI units.

    :param gain_nm_per_rad2_s: stiffness rate per rad of error beyond the deadband,
        N m/rad per (rad s).
    :param forgetting_time_s: time constant of the decay to the least stiffness, s (> 0).
    :param deadband_rad: tracking errors up to this size do not raise the stiffness, rad.
    :param max_rate_nm_per_rad_s: bound on the stiffness change, N m/rad per s (> 0).
    :param max_stiffness_nm_per_rad: the ceiling of the adapted stiffness, N m/rad (the
        drive's default stiffness target of ``assist_as_needed``).
    :raises ValueError: for a non-finite, negative or (where noted) zero value.
    """

    gain_nm_per_rad2_s: float = 60.0
    forgetting_time_s: float = 2.5
    deadband_rad: float = 0.03
    max_rate_nm_per_rad_s: float = 10.0
    max_stiffness_nm_per_rad: float = 15.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            positive = field.name in ('forgetting_time_s', 'max_rate_nm_per_rad_s')
            finite(field.name, getattr(self, field.name), minimum=0.0, open_min=positive)


def forgetting_factor(dt_s: float, forgetting_time_s: float) -> float:
    """
    Return Emken's forgetting factor ``f = exp(-dt / forgetting_time)`` of one cycle.

    :raises ValueError: for a non-positive or non-finite time.
    """
    finite('dt_s', dt_s, minimum=0.0, open_min=True)
    finite('forgetting_time_s', forgetting_time_s, minimum=0.0, open_min=True)
    return math.exp(-dt_s / forgetting_time_s)


def steady_stiffness_nm_per_rad(error_rad: float, settings: AssistSettings,
                                min_stiffness_nm_per_rad: float,
                                max_stiffness_nm_per_rad: float) -> float:
    """
    Return the stiffness the adaptation settles at under a constant tracking error, N m/rad.

    :raises ValueError: for a non-finite error or bad bounds.
    """
    excess = _excess(error_rad, settings)
    low, high = _bounds(min_stiffness_nm_per_rad, max_stiffness_nm_per_rad)
    return min(max(low + settings.gain_nm_per_rad2_s * excess * settings.forgetting_time_s,
                   low), high)


def _excess(error_rad: float, settings: AssistSettings) -> float:
    """Return how far the tracking error is beyond the deadband, rad (>= 0)."""
    return max(abs(finite('error_rad', error_rad)) - settings.deadband_rad, 0.0)


def _bounds(low: float, high: float) -> tuple[float, float]:
    low = finite('min_stiffness_nm_per_rad', low, minimum=0.0)
    high = finite('max_stiffness_nm_per_rad', high, minimum=low)
    return low, high


def adapt_stiffness(stiffness_nm_per_rad: float, error_rad: float, dt_s: float,
                    settings: AssistSettings, min_stiffness_nm_per_rad: float,
                    max_stiffness_nm_per_rad: float) -> float:
    """
    Return the stiffness after one control cycle of the adaptation, N m/rad.

    :param stiffness_nm_per_rad: the stiffness now (clipped to the bounds first).
    :param error_rad: tracking error of this cycle, command minus position, rad.
    :param dt_s: the cycle's length, s (> 0).
    :param settings: the :class:`AssistSettings`.
    :param min_stiffness_nm_per_rad: ``K_min``, the least (the patient's) stiffness.
    :param max_stiffness_nm_per_rad: ``K_max`` (>= ``K_min``).
    :raises ValueError: for a non-finite input, ``dt_s <= 0`` or ``K_max < K_min``.
    """
    low, high = _bounds(min_stiffness_nm_per_rad, max_stiffness_nm_per_rad)
    stiffness = min(max(finite('stiffness_nm_per_rad', stiffness_nm_per_rad), low), high)
    f = forgetting_factor(dt_s, settings.forgetting_time_s)
    excess = _excess(error_rad, settings)
    # The exact solution over the cycle with the error held: Emken's f u + g e.
    target = (low + (stiffness - low) * f
              + settings.gain_nm_per_rad2_s * excess * settings.forgetting_time_s * (1.0 - f))
    limit = settings.max_rate_nm_per_rad_s * dt_s
    change = min(max(target - stiffness, -limit), limit)
    return min(max(stiffness + change, low), high)
