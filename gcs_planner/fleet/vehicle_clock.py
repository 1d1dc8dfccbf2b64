"""A vehicle's sim clock as the ground station sees it (pure).

In the simulator SYSTEM_TIME.time_boot_ms and ATTITUDE.time_boot_ms are sim time. Each
vehicle gets a :class:`VehicleClock` that pairs its reported boot time with the local monotonic
clock and estimates the sim rate (the ``--speedup``) from their progression, so the ground
station can tell the vehicle's sim time *between* messages. A clock that goes back by more
than 1 s is a restarted simulator: the clock starts over (``restarts`` counts it).

Lockstep (``gcs-planner --lockstep``): the ground station itself paces the simulator, so it
knows the sim time exactly (the horizon all live links acknowledged): :attr:`VehicleClock.pinned`
then overrides the extrapolation (a held clock never runs on, never looks silent).
"""

from __future__ import annotations

from collections import deque

__all__ = ["VehicleClock"]

#: Wall-time span of sim-time reports needed before the sim rate is measured (at speed-up 4
#: that is about 0.2 s of sim time; report jitter on loopback is ~1 ms, a few % of it).
_MIN_RATE_SPAN_S = 0.05


class VehicleClock:
    """A vehicle's sim clock as seen from the ground station.

    Args:
        window_s: wall-time window over which the sim rate is estimated.
    """

    def __init__(self, window_s: float = 3.0) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque()
        self.rate = 1.0
        self.restarts = 0
        self.settled = False  # the rate has been measured (not the initial guess of 1)
        #: lockstep: the acknowledged sim time, returned by :meth:`now` instead of extrapolating
        self.pinned: float | None = None

    @property
    def running(self) -> bool:
        """True once the clock can tell the sim time (a report arrived, or the time is pinned)."""
        return self.pinned is not None or bool(self._samples)

    def update(self, boot_s: float, wall_s: float) -> None:
        """Record a reported sim time ``boot_s`` received at monotonic ``wall_s``."""
        if self._samples and boot_s + 1.0 < self._samples[-1][1]:
            # The vehicle's clock went back: a restarted simulator. Start over.
            self._samples.clear()
            self.restarts += 1
            self.settled = False
        if self._samples and boot_s < self._samples[-1][1]:
            return  # reordered datagram
        self._samples.append((wall_s, boot_s))
        while len(self._samples) > 2 and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        w0, b0 = self._samples[0]
        if wall_s - w0 > _MIN_RATE_SPAN_S and boot_s > b0:
            self.rate = min(1000.0, max(0.01, (boot_s - b0) / (wall_s - w0)))
            self.settled = True

    def now(self, wall_s: float) -> float:
        """Sim time now, extrapolated from the last report at the estimated rate (or pinned)."""
        if self.pinned is not None:
            return self.pinned
        if not self._samples:
            return 0.0
        w, b = self._samples[-1]
        return b + max(0.0, wall_s - w) * self.rate

    def wall_for(self, sim_s: float, wall_s: float) -> float:
        """Wall seconds from ``wall_s`` until the clock reads ``sim_s`` (>= 0)."""
        return max(0.0, (sim_s - self.now(wall_s)) / self.rate)
