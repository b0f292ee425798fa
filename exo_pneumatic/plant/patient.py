"""
The simulated patient of the plant: a constant torque and an impedance towards a target.

Per joint ``tau_h = tau_ext + K_h (theta_h - q) - D_h q'``: :class:`PatientModel` holds
``tau_ext``, ``K_h``, ``D_h`` and ``theta_h`` (validated) and the torque of the last step.
The plant's step (its hot loop, on these arrays) adds the spring part before its velocity
update, treats ``D_h`` implicitly with the joint's own damping and stores the total in
:attr:`PatientModel.total_nm`.  See docs/plant.md.
"""

from __future__ import annotations

import math

from exo_pneumatic.model.checks import finite
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

MAX_EXPLICIT = 1.0
"""Bound on ``K_h dt^2 / J`` (the explicit spring; 4 is unstable)."""


class PatientModel:
    """
    The patient's torque on ``n`` joints (arrays by joint index).

    :param n: number of joints.
    :param step_s: the plant's integration step, s.
    :param inertia_kgm2: each joint's inertia, kg m^2 (bounds the stiffness).
    :param names: the joint names, for the error messages.
    """

    def __init__(self, n: int, step_s: float, inertia_kgm2: FloatArray,
                 names: tuple[str, ...]) -> None:
        self._dt = step_s
        self._spring_bound = step_s * step_s / np.asarray(inertia_kgm2, dtype=float)
        self._names = names
        self.torque_nm = np.zeros(n)
        """The constant external torque ``tau_ext`` (+q direction), N m."""
        self.stiffness_nm_per_rad = np.zeros(n)
        """``K_h``, N m/rad."""
        self.damping_nms_per_rad = np.zeros(n)
        """``D_h``, N m s/rad (integrated implicitly by the plant)."""
        self.target_rad = np.zeros(n)
        """``theta_h``, rad."""
        self.total_nm = np.zeros(n)
        """``tau_h`` of the last step, N m."""
        self.impedance = False
        """True when some joint has ``K_h > 0`` or ``D_h > 0``."""
        self.any_torque = False
        """True when some joint has ``tau_ext != 0``."""
        self.stale = True
        """True when :attr:`total_nm` may differ from :attr:`torque_nm` (the step copies it)."""

    def set_torque(self, i: int, torque_nm: float) -> None:
        """
        Set the constant external torque of joint ``i``, N m (finite).

        :raises ValueError: for a non-finite torque.
        """
        self.torque_nm[i] = finite('torque_nm', torque_nm)
        self.any_torque = bool(np.any(self.torque_nm != 0.0))
        self.stale = True

    def set_target(self, i: int, position_rad: float | None, stiffness_nm_per_rad: float,
                   damping_nms_per_rad: float) -> None:
        """
        Set the impedance of joint ``i`` towards ``position_rad`` (None or NaN clears it).

        :raises ValueError: for invalid numbers or a stiffness too high for the step
            (``K_h dt^2 / J >= 1``); nothing changes then.
        """
        if position_rad is None or (isinstance(position_rad, (float, np.floating)) and
                                    math.isnan(position_rad)):
            self.stiffness_nm_per_rad[i] = 0.0
            self.damping_nms_per_rad[i] = 0.0
            self.target_rad[i] = 0.0
        else:
            q_h = finite('position_rad', position_rad)
            k_h = finite('stiffness_nm_per_rad', stiffness_nm_per_rad, minimum=0.0)
            d_h = finite('damping_nms_per_rad', damping_nms_per_rad, minimum=0.0)
            if k_h * self._spring_bound[i] >= MAX_EXPLICIT:
                raise ValueError('stiffness_nm_per_rad {!r} is too high for joint {} at step_s '
                                 '{}'.format(k_h, self._names[i], self._dt))
            self.target_rad[i] = q_h
            self.stiffness_nm_per_rad[i] = k_h
            self.damping_nms_per_rad[i] = d_h
        self.impedance = bool(np.any(self.stiffness_nm_per_rad > 0.0)
                              or np.any(self.damping_nms_per_rad > 0.0))


__all__ = ['MAX_EXPLICIT', 'PatientModel']
