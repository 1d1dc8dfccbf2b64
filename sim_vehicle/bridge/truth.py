"""An external autopilot's simulator truth: MAVLink messages -> timed samples -> state at any time.

Pure (no clock, no I/O). Sources, best first (the best one heard in the last second of the
autopilot's clock is used):

- ``SIM_STATE`` (108, common): the SITL physics model's state. ``lat_int`` / ``lon_int``
  (degE7, int32; a MAVLink 2 extension) when non-zero; else ``lat`` / ``lon`` (float), which
  ArduPilot fills with **degE7** although the message definition says degrees (ArduPlane
  4.7.0-dev here sent ``lat=474039136.0`` beside ``lat_int=474039140``): a magnitude above
  90 (180 for the longitude) is read as degE7, else as degrees. ``alt`` is metres AMSL;
  ``roll``, ``pitch``, ``yaw`` radians.
- ``SIMSTATE`` (164, ardupilotmega): ``lat`` / ``lng`` degE7 int32, ``roll``, ``pitch``,
  ``yaw`` radians, **no altitude**: the height comes from the newest ``GLOBAL_POSITION_INT``
  (``alt``, mm AMSL; the autopilot's estimate, not the truth).
- ``GLOBAL_POSITION_INT`` (33) ``lat`` / ``lon`` degE7, ``alt`` mm AMSL, with the newest
  ``ATTITUDE`` (30; radians): the autopilot's estimate, for an autopilot without SITL truth.
  All zeros (no position fix yet) is not a position.

Neither truth message carries a time. ArduPilot sends the messages of one interval together
(``ATTITUDE``, ``GLOBAL_POSITION_INT``, ``SIMSTATE``, ``SIM_STATE`` in one burst when they
have the same rate), so a truth sample is stamped with the newest ``time_boot_ms`` of the
autopilot's messages, or one requested interval after the previous sample when that stamp is
not newer (the ground station may have slowed ``ATTITUDE`` on the shared link).

Positions go to the world's local ENU frame (metres; ``up`` = height above the map's ground,
the origin's altitude). :class:`TruthTrack` interpolates linearly between samples (angles
the short way round), extrapolates at most :data:`EXTRAPOLATE_S` past the newest sample and
holds it after that. :class:`BootClock` maps the world's clock to the autopilot's: a
message's ``time_boot_ms`` minus the world time at its arrival is at most the true offset
between the two clocks (a frame arrives after it was made), so the offset is the largest such
value, leaking by :data:`CLOCK_LEAK` seconds per second so that a clock running up to that much slower
than the world's is still followed. A clock that jumps back (the autopilot rebooted) resets
both.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

from protocol.frames import GeoOrigin

__all__ = ["CLOCK_LEAK", "EXTRAPOLATE_S", "SOURCES", "BootClock", "TruthMapper", "TruthSample", "TruthTrack",
           "sim_state_latlon"]

#: Truth sources, best first.
SOURCES = ("SIM_STATE", "SIMSTATE", "GLOBAL_POSITION_INT")
#: How far past its newest sample a track extrapolates, seconds of the autopilot's clock.
EXTRAPOLATE_S = 1.0
#: Seconds per second the clock offset estimate leaks (a 5 % slower autopilot is followed).
CLOCK_LEAK = 0.05
#: A source is current while its newest sample is at most this old (autopilot seconds).
_FRESH_S = 1.0
_REBOOT_JUMP_S = 2.0


@dataclass(frozen=True)
class TruthSample:
    """One truth sample: autopilot time (s since its boot), local ENU position (m), attitude (rad)."""

    boot_s: float
    east: float
    north: float
    up: float
    roll: float
    pitch: float
    yaw: float
    source: str


def _angle(deg_or_e7: float, limit: float) -> float:
    return deg_or_e7 * 1e-7 if abs(deg_or_e7) > limit else deg_or_e7


def sim_state_latlon(msg: Any) -> tuple[float, float]:
    """SIM_STATE's position in degrees (module docstring: ``lat_int`` first, float degE7 or degrees)."""
    lat_i, lon_i = int(getattr(msg, "lat_int", 0) or 0), int(getattr(msg, "lon_int", 0) or 0)
    if lat_i or lon_i:
        return lat_i * 1e-7, lon_i * 1e-7
    return _angle(float(msg.lat), 90.0), _angle(float(msg.lon), 180.0)


class TruthMapper:
    """Turns one autopilot's messages into :class:`TruthSample` s (module docstring).

    Args:
        origin: the world's geodetic origin.
        interval_s: the interval the truth streams were asked for (stamps of unstamped samples).
    """

    def __init__(self, origin: GeoOrigin, interval_s: float) -> None:
        self.origin = origin
        self.interval_s = interval_s
        self.boot_s: float | None = None  # newest time_boot_ms seen, s
        self._att: tuple[float, float, float] | None = None
        self._alt_m: float | None = None
        self._last: dict[str, float] = {}
        #: ``NAV_CONTROLLER_OUTPUT.nav_roll``: the roll the autopilot demands, rad (NaN: unknown).
        self.roll_demand = math.nan
        self.rejected = 0

    def _stamp(self, source: str) -> float:
        prev = self._last.get(source)
        now = self.boot_s if self.boot_s is not None else 0.0
        if prev is not None and now <= prev:
            now = prev + self.interval_s
        return now

    def _sample(self, source: str, boot_s: float, lat: float, lon: float, alt: float,
                att: tuple[float, float, float]) -> TruthSample | None:
        vals = (lat, lon, alt, *att)
        if not all(math.isfinite(v) for v in vals) or abs(lat) > 90 or abs(lon) > 180:
            self.rejected += 1
            return None
        e, n, u = self.origin.geodetic_to_enu(lat, lon, alt)
        self._last[source] = boot_s
        return TruthSample(boot_s, float(e), float(n), float(u), att[0], att[1], att[2], source)

    def feed(self, msg: Any) -> TruthSample | None:
        """One message from the autopilot (component 1); a sample when it completes one."""
        kind = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            self.boot_s = int(tb) * 1e-3
        if kind == "ATTITUDE":
            self._att = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        elif kind == "NAV_CONTROLLER_OUTPUT":
            self.roll_demand = math.radians(float(msg.nav_roll))
        elif kind == "GLOBAL_POSITION_INT":
            self._alt_m = int(msg.alt) * 1e-3
            if (msg.lat or msg.lon) and self._att is not None:
                return self._sample(kind, int(msg.time_boot_ms) * 1e-3, msg.lat * 1e-7, msg.lon * 1e-7,
                                    self._alt_m, self._att)
        elif kind == "SIMSTATE":
            if self._alt_m is not None and (msg.lat or msg.lng):
                return self._sample(kind, self._stamp(kind), msg.lat * 1e-7, msg.lng * 1e-7, self._alt_m,
                                    (float(msg.roll), float(msg.pitch), float(msg.yaw)))
        elif kind == "SIM_STATE":
            lat, lon = sim_state_latlon(msg)
            if lat or lon:
                return self._sample(kind, self._stamp(kind), lat, lon, float(msg.alt),
                                    (float(msg.roll), float(msg.pitch), float(msg.yaw)))
        return None


def _lerp_angle(a: float, b: float, s: float) -> float:
    d = (b - a + math.pi) % (2 * math.pi) - math.pi
    return (a + s * d + math.pi) % (2 * math.pi) - math.pi


class TruthTrack:
    """The recent samples of each source; the state at any autopilot time (module docstring)."""

    def __init__(self, keep: int = 400) -> None:
        self._tracks: dict[str, deque[TruthSample]] = {s: deque(maxlen=keep) for s in SOURCES}
        self._interval: dict[str, float] = {}
        self.samples = 0

    def add(self, sample: TruthSample) -> None:
        """Append a sample (out-of-order ones, older than the newest of their source, are dropped)."""
        track = self._tracks[sample.source]
        if track and sample.boot_s <= track[-1].boot_s:
            return
        if track:  # the source's sample interval, smoothed (how far behind the world must look)
            dt = sample.boot_s - track[-1].boot_s
            old = self._interval.get(sample.source)
            self._interval[sample.source] = dt if old is None else 0.8 * old + 0.2 * min(dt, 5.0)
        track.append(sample)
        self.samples += 1

    @property
    def interval_s(self) -> float:
        """The current source's smoothed sample interval, s of the autopilot's clock (0: unknown)."""
        src = self.source
        return self._interval.get(src, 0.0) if src is not None else 0.0

    def clear(self) -> None:
        """Forget every sample (the autopilot rebooted)."""
        for t in self._tracks.values():
            t.clear()

    @property
    def newest_s(self) -> float | None:
        """The newest sample's time over every source."""
        times = [t[-1].boot_s for t in self._tracks.values() if t]
        return max(times) if times else None

    @property
    def source(self) -> str | None:
        """The source in use: the best one with a sample in the last second."""
        newest = self.newest_s
        if newest is None:
            return None
        for s in SOURCES:
            t = self._tracks[s]
            if t and t[-1].boot_s >= newest - _FRESH_S:
                return s
        return None

    def state_at(self, boot_s: float) -> tuple[TruthSample, str] | None:
        """The state at ``boot_s`` and how it was had: ``interpolated``, ``extrapolated``, ``held``."""
        src = self.source
        if src is None:
            return None
        track = self._tracks[src]
        last = track[-1]
        if boot_s >= last.boot_s:
            if len(track) < 2:
                return last, "held"
            prev = track[-2]
            dt = last.boot_s - prev.boot_s
            ahead = boot_s - last.boot_s
            if ahead > EXTRAPOLATE_S or dt <= 0:
                return last, "held"
            k = ahead / dt
            return TruthSample(boot_s, last.east + k * (last.east - prev.east), last.north + k * (last.north - prev.north),
                               last.up + k * (last.up - prev.up), last.roll, last.pitch, last.yaw, src), (
                "extrapolated" if ahead > 0 else "interpolated")
        if boot_s <= track[0].boot_s:
            return track[0], "held"
        lo, hi = 0, len(track) - 1  # bisect: track[lo].boot_s < boot_s <= track[hi].boot_s
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if track[mid].boot_s < boot_s:
                lo = mid
            else:
                hi = mid
        a, b = track[lo], track[hi]
        s = (boot_s - a.boot_s) / (b.boot_s - a.boot_s)
        return TruthSample(boot_s, a.east + s * (b.east - a.east), a.north + s * (b.north - a.north),
                           a.up + s * (b.up - a.up), _lerp_angle(a.roll, b.roll, s), _lerp_angle(a.pitch, b.pitch, s),
                           _lerp_angle(a.yaw, b.yaw, s), src), "interpolated"


class BootClock:
    """World time -> the autopilot's time since boot (module docstring).

    Args:
        delay_s: the world looks (at least) this far into the autopilot's past, so the samples
            around the time it asks for have arrived (interpolation instead of extrapolation).
    """

    def __init__(self, delay_s: float) -> None:
        self.delay_s = delay_s
        self._offset: float | None = None
        self._at_world_s = 0.0
        self._newest_boot_s = -math.inf

    def offset(self, world_s: float) -> float | None:
        """The estimated autopilot time minus world time at ``world_s`` (None before any sample)."""
        if self._offset is None:
            return None
        return self._offset - CLOCK_LEAK * max(0.0, world_s - self._at_world_s)

    def observe(self, boot_s: float, world_s: float) -> bool:
        """A message stamped ``boot_s`` arrived at world time ``world_s``; True if the clock jumped back."""
        jumped = boot_s < self._newest_boot_s - _REBOOT_JUMP_S
        if jumped:
            self._offset = None
        self._newest_boot_s = boot_s if jumped else max(self._newest_boot_s, boot_s)
        cand = boot_s - world_s
        current = self.offset(world_s)
        if current is None or cand > current:
            self._offset, self._at_world_s = cand, world_s
        return jumped

    def boot_at(self, world_s: float, delay_s: float | None = None) -> float | None:
        """The autopilot time whose state the world shows at ``world_s`` (``delay_s`` behind; default the clock's)."""
        off = self.offset(world_s)
        return None if off is None else world_s + off - (self.delay_s if delay_s is None else delay_s)
