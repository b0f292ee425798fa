"""
The plant's sensors: each line's pressure transducer and each joint's encoder and its driver.

- :class:`PressureSensors`: the reading of every line is the true pressure through a
  first-order lag (integrated at every plant step, exactly for a pressure held over the step),
  plus white noise drawn for each reading, through the ADC (``round(x / step) * step``).
- :class:`Encoders`: at every plant step each encoder samples the joint angle, plus white
  noise, quantised (``round(x / step) * step``); the velocity its driver publishes is the
  difference of consecutive samples over the step, through a first-order low-pass filter.

Both are integrated at every step, but in batches: the plant records its state after each
step in a :class:`StepHistory` (one copy), and the models catch up on the recorded steps when
they are read or when the history is full, with a few array operations over all the steps
(the lag and the filter are linear: a weighted sum of the steps).  The figures are
:class:`~exo_pneumatic.plant.hardware.PressureSensor` and
:class:`~exo_pneumatic.plant.hardware.Encoder`; a model whose figures are zero costs nothing.
Sensor faults are put on top by the plant (:mod:`exo_pneumatic.plant.faults`).
"""

from __future__ import annotations

import math

from exo_pneumatic.plant.hardware import Encoder
from exo_pneumatic.plant.hardware import PressureSensor
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

HISTORY_STEPS = 64
"""Steps a :class:`StepHistory` holds before the sensors must catch up."""


def lag_gain(step_s: float, time_constant_s: float) -> float:
    """
    Return ``1 - exp(-step / tau)``: a first-order lag's step, exact for a held input.

    :param step_s: the step, s.
    :param time_constant_s: the time constant, s (0: no lag, gain 1).
    """
    return 1.0 if time_constant_s == 0.0 else -math.expm1(-step_s / time_constant_s)


class StepHistory:
    """
    The plant's state after each step since the sensors last caught up.

    The plant writes row ``count`` after each step (a copy of its flat state) and makes the
    sensors catch up when it is full or read.

    :param state: the plant's state, a flat array (its size is a row's).
    :param capacity: how many steps it holds.
    """

    def __init__(self, state: FloatArray, capacity: int = HISTORY_STEPS) -> None:
        self.rows = np.empty((capacity, state.size))
        """Row ``k``: the state after the ``k + 1``-th step recorded."""
        self.count = 0
        """How many rows hold recorded steps (the plant writes them, then catches up)."""


class _FirstOrder:
    """``y_k = keep y_(k-1) + gain x_k`` over a batch of steps, as one weighted sum."""

    def __init__(self, gain: float, capacity: int) -> None:
        keep = 1.0 - gain
        # a batch of K steps weighs step k (1..K) gain keep ** (K - k), and y_0 keep ** K
        self._powers = keep ** np.arange(capacity + 1, dtype=float)
        self._weights = gain * self._powers

    def apply(self, state: FloatArray, inputs: FloatArray) -> None:
        """Move ``state`` (flat) over the steps of ``inputs`` (``(K, state.size)``), in place."""
        count = len(inputs)
        state *= self._powers[count]
        state += self._weights[count - 1::-1] @ inputs


class PressureSensors:
    """
    The transducers of every line (arrays ``(n, 2)``).

    :param spec: the transducer's figures.
    :param pressures: the true pressures, the plant's array (read in place).
    :param step_s: the integration step, s.
    :param rng: the seeded generator of the noise.
    """

    def __init__(self, spec: PressureSensor, pressures: FloatArray, step_s: float,
                 rng: np.random.Generator) -> None:
        self.spec = spec
        self._p = pressures
        self._rng = rng
        self.lagged = spec.lag_s > 0.0
        """True when the readings lag (the plant then records its steps)."""
        self._lag = _FirstOrder(lag_gain(step_s, spec.lag_s), HISTORY_STEPS)
        self._state = pressures.copy()

    def catch_up(self, pressures: FloatArray) -> None:
        """Move the lag over recorded steps: ``pressures`` ``(K, 2 n)`` (flat) after each."""
        self._lag.apply(self._state.reshape(-1), pressures)

    def reset(self, mask: npt.NDArray[np.bool_]) -> None:
        """Settle the lag of the lines of ``mask`` on their true pressure (a state reset)."""
        self._state[mask] = self._p[mask]

    def read(self) -> FloatArray:
        """Return a reading of every line ``(n, 2)``, Pa (a new array; caught up first)."""
        spec = self.spec
        meas = self._state.copy() if self.lagged else self._p.copy()
        if spec.noise_std_pa > 0.0:
            meas += self._rng.normal(0.0, spec.noise_std_pa, meas.shape)
        if spec.resolution_pa > 0.0:
            meas /= spec.resolution_pa
            np.rint(meas, out=meas)
            meas *= spec.resolution_pa
        if spec.noise_std_pa > 0.0:
            # An absolute transducer reads no less than its zero (a count of 0 Pa), whatever
            # the noise near a vacuum.
            np.maximum(meas, 0.0, out=meas)
        return meas


class Encoders:
    """
    The encoders of every joint and the velocity their driver computes (arrays ``(n,)``).

    Samples are kept in units of the resolution (counts) when quantised:
    ``counts = rint(q / resolution + noise / resolution)``.  The driver's filter
    ``y_k = keep y_(k-1) + gain (s_k - s_(k-1))`` over a batch of ``K`` steps is one weighted
    sum of the samples ``s_0 .. s_K`` (:meth:`catch_up`).

    :param spec: the encoder's and its driver's figures.
    :param positions: the true joint angles, the plant's array (read in place).
    :param velocities: the true joint velocities, the plant's array (read in place).
    :param step_s: the integration step: the sampling period, s.
    :param rng: the seeded generator of the noise.
    """

    def __init__(self, spec: Encoder, positions: FloatArray, velocities: FloatArray,
                 step_s: float, rng: np.random.Generator) -> None:
        self.spec = spec
        self.active = not spec.ideal
        """False for an ideal encoder: the readings are the true values (nothing recorded)."""
        self._q = positions
        self._v = velocities
        self._rng = rng
        # a sample in counts (units of the resolution) when quantised, in rad otherwise
        self._unit = spec.resolution_rad if spec.resolution_rad > 0.0 else 1.0
        self._noise = spec.noise_std_rad / self._unit
        gain = lag_gain(step_s, spec.velocity_filter_s)
        keep = 1.0 - gain
        self._powers = keep ** np.arange(HISTORY_STEPS + 1, dtype=float)
        # weights of s_0 .. s_K in the filter's change over K steps, by K
        self._weights: dict[int, FloatArray] = {}
        self._gain = gain
        # the filter runs on the differences in counts; the velocity is its output * scale
        self._scale = self._unit / step_s
        # row 0: the last sample s_0; rows 1..K: a batch's samples
        self._samples = np.empty((HISTORY_STEPS + 1, len(positions)))
        self._take(positions[None, :], self._samples[:1])
        self._filtered = velocities / self._scale

    def _take(self, positions: FloatArray, out: FloatArray) -> None:
        if self._noise > 0.0:
            self._rng.standard_normal(out=out)
            out *= self._noise
            out += positions if self._unit == 1.0 else positions / self._unit
        elif self._unit == 1.0:
            out[...] = positions
        else:
            np.divide(positions, self._unit, out=out)
        if self.spec.resolution_rad > 0.0:
            np.rint(out, out=out)

    def _filter_weights(self, count: int) -> FloatArray:
        weights = self._weights.get(count)
        if weights is None:
            # d_k = s_k - s_(k-1) weighs gain keep ** (K - k): s_k gets w_k - w_(k+1)
            w = np.zeros(count + 2)
            w[1:count + 1] = self._gain * self._powers[count - 1::-1]
            weights = self._weights[count] = w[:-1] - w[1:]
        return weights

    def catch_up(self, positions: FloatArray) -> None:
        """Sample over recorded steps and filter: ``positions`` ``(K, n)`` after each step."""
        count = len(positions)
        samples = self._samples
        self._take(positions, samples[1:count + 1])
        filtered = self._filtered
        filtered *= self._powers[count]
        filtered += self._filter_weights(count) @ samples[:count + 1]
        samples[0] = samples[count]

    def reset(self, joint: int) -> None:
        """Restart joint ``joint``'s sampling from its state now (a state reset, no spike)."""
        if not self.active:
            return
        one = np.empty((1, 1))
        self._take(self._q[None, joint:joint + 1], one)
        self._samples[0, joint] = one[0, 0]
        self._filtered[joint] = self._v[joint] / self._scale

    def positions(self) -> FloatArray:
        """Return the last sample of every encoder, rad (a new array; caught up first)."""
        if not self.active:
            return self._q.copy()
        return self._samples[0] * self._unit

    def velocities(self) -> FloatArray:
        """Return the velocity the drivers publish, rad/s (a new array; caught up first)."""
        return self._filtered * self._scale if self.active else self._v.copy()


__all__ = ['Encoders', 'HISTORY_STEPS', 'lag_gain', 'PressureSensors', 'StepHistory']
