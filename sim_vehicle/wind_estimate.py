"""The vehicles' onboard wind estimate, as ArduPilot's ``WIND`` message reports it (pure).

A real autopilot does not know the wind: it estimates it from the difference of ground and
air velocity. This model gives each vehicle an estimate that starts at zero, converges on
the true steady wind with time constant ``settle_s`` and carries a first-order Gauss-Markov
error of standard deviation ``noise_std_mps`` (correlation time ``CORRELATION_S``). It is
advanced in fixed ticks of ``TICK_S`` of sim time, so the estimate at a given sim time is
the same however often it is read: the live simulator (``WIND`` at ``WIND_RATE_HZ``) and the
in-process experiments (once per sample time) see identical values for one seed.
"""

from __future__ import annotations

import math

import numpy as np

from uavworld.arrays import F64

__all__ = ["CORRELATION_S", "TICK_S", "WIND_RATE_HZ", "WindEstimate"]

#: Update step of the estimate, seconds of sim time.
TICK_S = 0.5
#: Correlation time of the estimate's error, seconds.
CORRELATION_S = 10.0
#: Rate at which the simulator streams ``WIND`` (ArduPlane streams it at SR_EXTRA3, ~2 Hz).
WIND_RATE_HZ = 2.0


class WindEstimate:
    """Per-vehicle estimates of a steady wind (east, north), m/s.

    Args:
        truth_en: the true wind (east, north), m/s.
        n: number of vehicles.
        noise_std_mps: steady-state 1-sigma error per axis.
        settle_s: time constant of the convergence from zero (0: known at once).
        rng: the generator of the error (the world's ``wind`` stream).
    """

    def __init__(self, truth_en: tuple[float, float], n: int, noise_std_mps: float,
                 settle_s: float, rng: np.random.Generator) -> None:
        self.truth = np.asarray(truth_en, dtype=np.float64).reshape(2)
        self.noise_std = float(noise_std_mps)
        self.settle_s = float(settle_s)
        self._rng = rng
        self._ticks = 0
        self._mean = np.zeros((n, 2)) if settle_s > 0 else np.tile(self.truth, (n, 1))
        self._err = rng.normal(0.0, self.noise_std, size=(n, 2)) if self.noise_std > 0 else np.zeros((n, 2))

    @property
    def t_s(self) -> float:
        """Sim time the estimate has been advanced to, s."""
        return self._ticks * TICK_S

    def advance(self, t_s: float) -> None:
        """Advance the estimate to sim time ``t_s`` (whole ticks; never backwards)."""
        a_mean = math.exp(-TICK_S / self.settle_s) if self.settle_s > 0 else 0.0
        a_err = math.exp(-TICK_S / CORRELATION_S)
        drive = self.noise_std * math.sqrt(1.0 - a_err * a_err)
        while (self._ticks + 1) * TICK_S <= t_s + 1e-9:
            self._mean = self.truth + (self._mean - self.truth) * a_mean
            if self.noise_std > 0:
                self._err = a_err * self._err + self._rng.normal(0.0, drive, size=self._err.shape)
            self._ticks += 1

    def estimates(self) -> F64:
        """(N, 2) current estimates (east, north), m/s."""
        return self._mean + self._err

    def speed_direction(self, index: int) -> tuple[float, float]:
        """(speed m/s, direction the wind comes FROM in degrees, 0 = north, clockwise): WIND's fields."""
        e, n = self.estimates()[index]
        speed = math.hypot(e, n)
        direction = (math.degrees(math.atan2(-e, -n)) + 360.0) % 360.0 if speed > 0 else 0.0
        return speed, direction
