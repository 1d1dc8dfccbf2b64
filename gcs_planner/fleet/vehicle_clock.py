"""A vehicle's sim clock as the ground station sees it (pure).

In the simulator SYSTEM_TIME.time_boot_ms and ATTITUDE.time_boot_ms are sim time. Each
vehicle gets a :class:`VehicleClock` that pairs its reported boot time with the local monotonic
clock and estimates the sim rate (the ``--speedup``) from their progression, so the ground
station can tell the vehicle's sim time *between* messages. A clock that goes back by more
than 1 s is a restarted simulator: the clock starts over (``restarts`` counts it).

Monotonic. For increasing wall time :meth:`VehicleClock.now` and :meth:`VehicleClock.own_now`
never go back, except at a restart. Between reports the clock extrapolates from the latest one
at the estimated rate, but stops :attr:`VehicleClock.ahead_s` (:data:`MAX_AHEAD_S` = 1 s of sim
time; 0.25 s of wall time at the rate if that is more) ahead of it. A report arriving behind the
extrapolation (the simulator stalled under load and then ran faster to catch up, or the rate
estimate was high) no longer steps the clock back to it: the clock holds
(:data:`SLEW_FRACTION`) until the extrapolation from the new report catches up, then runs with
it. A report ahead of the clock moves it forward at once (the vehicle's time is at least that).
A change of the offset below is slewed the same way. Measured: an ArduPlane SITL run at x4
under load stepped the old clock back 52-61 times per vehicle in 100 s (up to 0.41 s);
replaying its tlog through this clock, never, at the price of reading on average 20-25 ms of
sim time further ahead of the next report than the old clock did. In a simulated run (rate 4,
loopback jitter, ground-station and simulator stalls: ``_simulated`` in
tests/unit/gcs_planner/fleet/test_vehicle_clock.py, 10 seeds) the old clock stepped back 986
times (up to 0.41 s), this one never; mean error -5.7 ms (old -9.1 ms), mean absolute error
14.2 ms (old 12.9 ms), 95th percentile 53 ms (old 36 ms), the largest 0.49 s (both: a
simulator stall).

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
A clock whose extrapolation has stopped (:meth:`VehicleClock.stale`) hands the fleet time over
to the next vehicle's (:meth:`gcs_planner.fleet.known_fleet.KnownFleet.reference_clock`).

Lockstep (``gcs-planner --lockstep``): the ground station itself paces the simulator, so it
knows the sim time exactly (the horizon all live links acknowledged): :attr:`VehicleClock.pinned`
then overrides the extrapolation (a held clock never runs on, never looks silent).
"""

from __future__ import annotations

from collections import deque

__all__ = ["MAX_AHEAD_S", "MAX_AHEAD_WALL_S", "SAME_CLOCK_S", "SLEW_FRACTION", "VehicleClock"]

#: Offsets smaller than this (s of sim time) are one clock: arrival jitter, not a second clock.
SAME_CLOCK_S = 0.05
#: Weight of each new offset sample (a first-order filter over about 20 reports).
_OFFSET_GAIN = 0.05

#: While a report shows the clock ran ahead, it runs (1 - this) times the sim rate until the
#: extrapolation from the reports catches up, instead of stepping back: 1 holds it (the most
#: accurate in the simulated stall-and-jitter run: mean |error| 14 ms against 16 ms at 0.75 and
#: 20 ms at 0.5); an offset that grew is caught up at (1 + this) times the rate.
SLEW_FRACTION = 1.0
#: The extrapolation stops this far ahead of the latest report: sim seconds, or this many wall
#: seconds at the sim rate if that is more (high speed-ups).
MAX_AHEAD_S = 1.0
MAX_AHEAD_WALL_S = 0.25

#: Wall-time span of sim-time reports needed before the sim rate is measured (at speed-up 4
#: that is about 0.2 s of sim time; report jitter on loopback is ~1 ms, a few % of it).
_MIN_RATE_SPAN_S = 0.05


class _Slew:
    """A clock reading re-anchored at a report, slewing to the target instead of stepping.

    From ``(wall, value)`` the reading runs at ``rate`` times (1 - :data:`SLEW_FRACTION`)
    when it was ahead of the target (the fresh extrapolation), at (1 + the fraction) when it
    was behind, until it meets the target, then with it; never past the cap (unless the
    value already was), never less than ``value``.
    """

    __slots__ = ("behind", "rate", "value", "wall")

    def __init__(self, wall: float, value: float, rate: float, target: float) -> None:
        self.wall, self.value, self.rate = wall, value, rate
        self.behind = value < target

    def at(self, wall_s: float, target: float, cap: float) -> float:
        """The reading at ``wall_s`` given the target and the cap there."""
        dt = max(0.0, wall_s - self.wall) * self.rate
        if self.behind:
            return max(self.value, min(target, self.value + dt * (1.0 + SLEW_FRACTION), cap))
        return max(self.value, min(max(target, self.value + dt * (1.0 - SLEW_FRACTION)), cap))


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
        # the own and the fleet reading when last re-anchored (None: read the target as it is)
        self._own: _Slew | None = None
        self._fleet: _Slew | None = None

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
        """One offset sample: the fleet time ``fleet_now_s`` at monotonic ``wall_s`` (a report just arrived).

        A changed offset does not step :meth:`now` back: the reading slews (re-anchored here);
        a first estimate or one more than 1 s off (a restarted clock) is taken at once.
        """
        sample = fleet_now_s - self.own_now(wall_s)
        if not self.offset_known or abs(sample - self.offset_raw_s) > 1.0:
            self.offset_raw_s, self.offset_known = sample, True  # first, or a restarted clock
            self._fleet = None
        else:
            before = self.now(wall_s)
            self.offset_raw_s += _OFFSET_GAIN * (sample - self.offset_raw_s)
            if self._samples:
                self._fleet = _Slew(wall_s, before, self.rate, self.own_now(wall_s) + self.offset_s)

    @property
    def running(self) -> bool:
        """True once the clock can tell the sim time (a report arrived, or the time is pinned)."""
        return self.pinned is not None or bool(self._samples)

    @property
    def ahead_s(self) -> float:
        """How far (s of sim time) the extrapolation may run ahead of the latest report."""
        return max(MAX_AHEAD_S, MAX_AHEAD_WALL_S * self.rate)

    def stale(self, wall_s: float) -> bool:
        """True when the extrapolation has stopped at :attr:`ahead_s` (no report for that long)."""
        if self.pinned is not None or not self._samples:
            return False
        return (wall_s - self._samples[-1][0]) * self.rate >= self.ahead_s

    def update(self, boot_s: float, wall_s: float) -> None:
        """Record a reported sim time ``boot_s`` received at monotonic ``wall_s``.

        The readings are re-anchored at what they read at ``wall_s`` before the report, so a
        report behind the extrapolation slows the clock down instead of stepping it back.
        """
        if self._samples and boot_s + 1.0 < self._samples[-1][1]:
            # The vehicle's clock went back: a restarted simulator. Start over.
            self._samples.clear()
            self.restarts += 1
            self.settled = False
            self.offset_known = False
            self._own = self._fleet = None
        if self._samples and boot_s < self._samples[-1][1]:
            return  # reordered datagram
        own = self.own_now(wall_s) if self._samples else None
        fleet = self.now(wall_s) if self._samples else None
        self._samples.append((wall_s, boot_s))
        while len(self._samples) > 2 and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        w0, b0 = self._samples[0]
        if wall_s - w0 > _MIN_RATE_SPAN_S and boot_s > b0:
            self.rate = min(1000.0, max(0.01, (boot_s - b0) / (wall_s - w0)))
            self.settled = True
        if own is not None and fleet is not None:
            # a report ahead of the reading proves the clock behind: at least its time at once
            self._own = _Slew(wall_s, max(own, boot_s), self.rate, self._target(wall_s)[0])
            off = self.offset_s
            self._fleet = _Slew(wall_s, max(fleet, boot_s + off), self.rate, self.own_now(wall_s) + off)

    def _target(self, wall_s: float) -> tuple[float, float]:
        """The extrapolation from the latest report and its cap, own time (a report arrived)."""
        w, b = self._samples[-1]
        cap = b + self.ahead_s
        return min(cap, b + max(0.0, wall_s - w) * self.rate), cap

    def own_now(self, wall_s: float) -> float:
        """This clock's own time now (or pinned): never less than it read before, except after a restart.

        The extrapolation from the latest report at the estimated rate, stopped at
        :attr:`ahead_s` ahead of it; while a report shows the clock ran ahead, the clock holds
        (runs at 1 - :data:`SLEW_FRACTION` of the rate) until the extrapolation catches up.
        """
        if self.pinned is not None:
            return self.pinned
        if not self._samples:
            return 0.0
        target, cap = self._target(wall_s)
        return target if self._own is None else self._own.at(wall_s, target, cap)

    def now(self, wall_s: float) -> float:
        """Fleet sim time now: :meth:`own_now` plus the offset, slewed likewise (pinned: the pinned time)."""
        if self.pinned is not None:
            return self.pinned
        if not self._samples:
            return self.offset_s
        off = self.offset_s
        target = self.own_now(wall_s) + off
        if self._fleet is None:
            return target
        return self._fleet.at(wall_s, target, self._target(wall_s)[1] + off)

    def wall_for(self, sim_s: float, wall_s: float) -> float:
        """Wall seconds from ``wall_s`` until the clock reads ``sim_s`` (>= 0)."""
        return max(0.0, (sim_s - self.now(wall_s)) / self.rate)
