"""A vehicle's sim clock as the ground station sees it (pure).

In the simulator SYSTEM_TIME.time_boot_ms and ATTITUDE.time_boot_ms are sim time. Each
vehicle gets a :class:`VehicleClock` that pairs its reported boot time with the local monotonic
clock and estimates the sim rate (the ``--speedup``) from their progression, so the ground
station can tell the vehicle's sim time *between* messages. A clock that goes back by more
than 1 s is a restarted simulator: the clock starts over (``restarts`` counts it).

Several autopilots, several clocks. Vehicles of one simulator process share one sim clock, but
every ArduPilot SITL instance (or real autopilot) has its own ``time_boot_ms``: instances started
0.1-0.2 s of wall time apart are 0.5-0.8 s of sim time apart at speed-up 4 (measured). The
ground station works on one *fleet* time base: each clock carries :attr:`VehicleClock.offset_s`
(fleet time minus its own time), estimated by :meth:`VehicleClock.align` against the reference
clock at each report (see :class:`gcs_planner.fleet.known_fleet.KnownFleet`), and :meth:`now`
and :meth:`to_fleet` read fleet time. Offsets under :data:`SAME_CLOCK_S` are taken as 0 (one
simulator's vehicles: one clock, the estimate is only arrival jitter), those over twice that as
estimated, with a continuous ramp between. After a restart the
offset is re-estimated at once (a jump of more than 1 s resets it), so the fleet time goes on.

Lockstep (``gcs-planner --lockstep``): the ground station itself paces the simulator, so it
knows the sim time exactly (the horizon all live links acknowledged): :attr:`VehicleClock.pinned`
then overrides the extrapolation (a held clock never runs on, never looks silent).
"""

from __future__ import annotations

from collections import deque

__all__ = ["SAME_CLOCK_S", "VehicleClock"]

#: Offsets smaller than this (s of sim time) are one clock: arrival jitter, not a second clock.
SAME_CLOCK_S = 0.05
#: Weight of each new offset sample (a first-order filter over about 20 reports).
_OFFSET_GAIN = 0.05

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
        #: fleet time minus this clock's own time (filtered), and whether it is known yet
        self.offset_raw_s = 0.0
        self.offset_known = False

    @property
    def offset_s(self) -> float:
        """Fleet time minus this clock's own time.

        0 below :data:`SAME_CLOCK_S`, the estimate above twice that, a ramp between (continuous:
        a time never jumps as the estimate drifts).
        """
        x = abs(self.offset_raw_s)
        if x <= SAME_CLOCK_S:
            return 0.0
        return self.offset_raw_s * min(1.0, (x - SAME_CLOCK_S) / SAME_CLOCK_S)

    def to_fleet(self, own_s: float) -> float:
        """A time of this clock (a report's ``time_boot_ms``) on the fleet's time base."""
        return own_s if self.pinned is not None else own_s + self.offset_s

    def align(self, fleet_now_s: float, wall_s: float) -> None:
        """One offset sample: the fleet time ``fleet_now_s`` at monotonic ``wall_s`` (a report just arrived)."""
        sample = fleet_now_s - self.own_now(wall_s)
        if not self.offset_known or abs(sample - self.offset_raw_s) > 1.0:
            self.offset_raw_s, self.offset_known = sample, True  # first, or a restarted clock
        else:
            self.offset_raw_s += _OFFSET_GAIN * (sample - self.offset_raw_s)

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
            self.offset_known = False
        if self._samples and boot_s < self._samples[-1][1]:
            return  # reordered datagram
        self._samples.append((wall_s, boot_s))
        while len(self._samples) > 2 and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        w0, b0 = self._samples[0]
        if wall_s - w0 > _MIN_RATE_SPAN_S and boot_s > b0:
            self.rate = min(1000.0, max(0.01, (boot_s - b0) / (wall_s - w0)))
            self.settled = True

    def own_now(self, wall_s: float) -> float:
        """This clock's own time now, extrapolated from the last report at the estimated rate (or pinned)."""
        if self.pinned is not None:
            return self.pinned
        if not self._samples:
            return 0.0
        w, b = self._samples[-1]
        return b + max(0.0, wall_s - w) * self.rate

    def now(self, wall_s: float) -> float:
        """Fleet sim time now: :meth:`own_now` plus the offset (pinned: the pinned time)."""
        return self.to_fleet(self.own_now(wall_s))

    def wall_for(self, sim_s: float, wall_s: float) -> float:
        """Wall seconds from ``wall_s`` until the clock reads ``sim_s`` (>= 0)."""
        return max(0.0, (sim_s - self.now(wall_s)) / self.rate)
