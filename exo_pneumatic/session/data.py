"""The session's recorded data: per-cycle arrays, one row per plant cycle (numpy, no ROS)."""

from collections.abc import Iterable
import math

import numpy as np
import numpy.typing as npt

RATE_HZ = 200.0
"""The plant's cycle rate the rows are laid out at, Hz."""


class SessionData:
    """
    Per-cycle arrays of the session, one row per plant cycle (row = round(stamp x rate)).

    Stamped messages (``/joint_states``, interaction torque, pressures) go to the row of their
    stamp; the drives' unstamped outputs (stiffness, set position) to the row of the last
    ``/joint_states`` received, which the plant publishes before the drives answer.
    """

    FIELDS = ('position_rad', 'velocity_rad_s', 'effort_nm', 'interaction_nm', 'pressure_a_pa',
              'pressure_b_pa', 'stiffness_nm_per_rad', 'set_position_rad', 'command_rad')
    # The FIELDS arrays (rows x joints, NaN until recorded), set by the constructor.
    position_rad: npt.NDArray[np.float64]
    velocity_rad_s: npt.NDArray[np.float64]
    effort_nm: npt.NDArray[np.float64]
    interaction_nm: npt.NDArray[np.float64]
    pressure_a_pa: npt.NDArray[np.float64]
    pressure_b_pa: npt.NDArray[np.float64]
    stiffness_nm_per_rad: npt.NDArray[np.float64]
    set_position_rad: npt.NDArray[np.float64]
    command_rad: npt.NDArray[np.float64]

    def __init__(self, joints: Iterable[str], duration_s: float,
                 rate_hz: float = RATE_HZ) -> None:
        self.joints = tuple(joints)
        self.rate_hz = rate_hz
        self.rows = int(math.ceil(duration_s * rate_hz)) + 2
        n = len(self.joints)
        for field in self.FIELDS:
            setattr(self, field, np.full((self.rows, n), np.nan))
        self.time_s: npt.NDArray[np.float64] = np.arange(self.rows) / rate_hz
        self.seen: npt.NDArray[np.bool_] = np.zeros(self.rows, dtype=bool)
        self.mode: npt.NDArray[np.int8] = np.full(self.rows, -1, dtype=np.int8)
        self.patient_active: npt.NDArray[np.bool_] = np.zeros(self.rows, dtype=bool)
        self.set_position_sampled: npt.NDArray[np.bool_] = np.zeros((self.rows, n), dtype=bool)

    def row(self, time_s: float) -> int | None:
        """Return the row of simulated ``time_s`` (None beyond the end)."""
        k = int(round(time_s * self.rate_hz))
        return k if 0 <= k < self.rows else None

    def trim(self) -> None:
        """Cut every array to the rows up to the last ``/joint_states`` seen."""
        last = int(np.flatnonzero(self.seen)[-1]) + 1 if self.seen.any() else 0
        for field in self.FIELDS + ('time_s', 'seen', 'mode', 'patient_active',
                                    'set_position_sampled'):
            setattr(self, field, getattr(self, field)[:last])
        self.rows = last
