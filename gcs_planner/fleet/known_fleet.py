"""KnownFleet state of the ground station: what each vehicle last reported, in the planner's frame.

Pure bookkeeping (no sockets, no asyncio): the links feed decoded MAVLink messages in, the
planning task reads :class:`~gcs_planner.contract.UavObs` snapshots and the queued
:class:`~gcs_planner.contract.TargetFix` detections out.

Conversions:

- GLOBAL_POSITION_INT (lat/lon degE7, alt mm AMSL, vx/vy cm/s NED, time_boot_ms) gives the
  position in the scenario's local ENU frame via :class:`protocol.frames.GeoOrigin`; the
  height above ground is the ENU up coordinate (the ground is z = 0 at the origin's
  altitude). LOCAL_POSITION_NED is not used: its origin is the vehicle's EKF origin,
  which the ground station cannot tie to the scenario frame without assuming it.
- ATTITUDE gives roll and yaw (rad, yaw from north clockwise = the planner's heading).
- CAMERA_TRACKING_GEO_STATUS with the ACTIVE flag gives a :class:`TargetFix`; the message
  has no timestamp, so the fix is stamped with the sim time of the vehicle's latest
  timestamped telemetry received *before* it on its link (``VehicleTrack.rx_sim_s``), not
  with its arrival: a fix delayed by the link is fused at (about) its own time. The
  approximation: frames of one link arrive in order (UDP on one path; the simulator sends a
  tick's telemetry and fixes together), so the stamp is at most one telemetry period (0.1 s
  at 10 Hz) early, a few more when the reports just before it were lost; under reordering or jitter a fix can take the stamp of a later report (the
  largest time seen so far is used, never one that went back). :meth:`KnownFleet.drain_fixes`
  hands the fixes over sorted by that time (the estimator fuses them in order).
- WIND (the vehicle's own wind estimate, FROM direction + speed; no timestamp: stamped the
  same way) feeds that vehicle's :class:`~gcs_planner.fleet.wind.WindFilter`; every UavObs
  and prediction of the vehicle uses the filtered estimate (still air until one arrives).

Sim time. Each vehicle has a :class:`~gcs_planner.fleet.vehicle_clock.VehicleClock` fed with the sim
timestamps it reports (SYSTEM_TIME, ATTITUDE, GLOBAL_POSITION_INT). Vehicles of one simulator
process share one sim clock; separate autopilots (ArduPilot SITL instances) each have their own,
so every clock is aligned onto one fleet time base (its offset, :meth:`KnownFleet._align`) and
every time stored here (report times, fix and wind stamps, the separation tracks) is fleet
time. The fleet clock (what decisions are scheduled on) is the aligned clock of the lowest
(alive) system id whose extrapolation has not stopped for want of reports (a vehicle silent
for :data:`~gcs_planner.fleet.vehicle_clock.MAX_AHEAD_S` but not yet lost hands over to the
next one).

Silence at a known sim time (:meth:`KnownFleet.pin_time`: in lockstep the ground station paces
the simulator, :mod:`gcs_planner.link.lockstep`, and knows the sim time exactly, the
acknowledged horizon): a vehicle is silent when the latest sim time it reported is more than
``silence_s`` behind it; a held clock never looks like silence.

Silence (free-running clock, ``--speedup`` aware): a vehicle is silent when nothing has arrived from it for
``silence_s`` (default 2.5 s, so that it is out of the plan *within* 3 s) of *sim time*,
measured as elapsed monotonic wall time times its clock's estimated sim rate. At speed-up 4
that is 0.625 s of wall time; at speed-up 1 it is 2.5 s. A floor of 0.2 s wall guards
against a loss declared on scheduling jitter at very high speed-ups. (Sim time cannot be
read from a silent vehicle, hence its last observed rate.)

Where a vehicle is between reports is :mod:`gcs_planner.fleet.vehicle_prediction` (the methods below
delegate to it). A lost vehicle keeps flying: :meth:`KnownFleet.lost_path` predicts it from its last report, the
roll setpoints sent to it (kept per track) and its GUID_TIMEOUT / WP_LOITER_RAD parameters
(read at bring-up by :mod:`gcs_planner.link.bringup`, else ArduPlane's defaults
:data:`~protocol.arduplane.GUIDED_TIMEOUT_S` / ``LOITER_RADIUS_M``) with ArduPlane's GUIDED
fallback, so the ground station can keep the others clear of it (see
:mod:`gcs_planner.fleet.obstacles`).

Each vehicle's roll response is identified online (:attr:`KnownFleet.roll_id`, a
:class:`~gcs_planner.fleet.roll_tracker.RollTracker`): every ATTITUDE feeds it, and
:meth:`KnownFleet.identify` hands it the setpoints sent since the last decision and fills the
decision's ``UavObs`` with the fitted roll lag, turn gain and separation margin.
"""


from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from gcs_planner.contract import TargetFix, UavObs
from gcs_planner.fleet import vehicle_prediction as prediction
from gcs_planner.fleet.roll_tracker import RollTracker
from gcs_planner.fleet.separation import Separation
from gcs_planner.fleet.vehicle_clock import VehicleClock
from gcs_planner.fleet.vehicle_track import MAX_EXTRAPOLATION_S, VehicleTrack
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink
from uavworld.map import SensorConfig

__all__ = ["KnownFleet", "TRACKING_ACTIVE"]

#: CAMERA_TRACKING_STATUS_FLAGS_ACTIVE (from pymavlink's dialect).
TRACKING_ACTIVE = mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE


class KnownFleet:
    """Latest reported state of every vehicle plus the queue of target fixes.

    Args:
        origin: geodetic origin of the scenario's local ENU frame.
        sample_time_s: planning sample time (bins "time with the target detected").
        silence_s: sim seconds of silence after which a vehicle counts as lost.
    """

    def __init__(self, origin: GeoOrigin, sample_time_s: float = 1.0, silence_s: float = 2.5) -> None:
        self.origin = origin
        self.sample_time_s = sample_time_s
        self.silence_s = silence_s
        self.tracks: dict[int, VehicleTrack] = {}
        #: The last fallback point sent to each vehicle (east, north, up; gcs_planner.link.fallback).
        self.fallback_points: dict[int, tuple[float, float, float]] = {}
        self._fixes: list[TargetFix] = []
        self.detected_bins: set[int] = set()
        self.fix_times: list[float] = []  # sim time of every fix (time in view, from the first decision)
        self.detections = 0
        #: the true closest approach between the reported tracks (:mod:`gcs_planner.fleet.separation`)
        self.separation = Separation(max_gap_s=MAX_EXTRAPOLATION_S)
        #: the sim time every clock reads when it is known exactly (lockstep's acknowledged
        #: horizon); None: the vehicles' clocks run freely and are extrapolated
        self.pinned_time_s: float | None = None
        #: the vehicles' identified roll models and separation margins
        self.roll_id = RollTracker(sample_time_s=sample_time_s)
        self._cmd_fed_t: dict[int, float] = {}
        #: the map's camera (``[sensor]``): a new track's gimbal until the vehicle tells its own
        #: (None: the nadir camera)
        self.sensor: SensorConfig | None = None

    # ------------------------------------------------------------------ tracks and clocks

    def track(self, sysid: int) -> VehicleTrack:
        """The record of vehicle ``sysid``, created (its clock pinned if the time is known) when first heard."""
        if sysid not in self.tracks:
            self.tracks[sysid] = tr = VehicleTrack(sysid)
            tr.clock.pinned = self.pinned_time_s
            if self.sensor is not None and self.sensor.pointable:
                tr.pointable, tr.max_tilt_rad = True, self.sensor.max_tilt_rad
                tr.max_range_m = self.sensor.max_range_m
        return self.tracks[sysid]

    def pin_time(self, t_s: float) -> None:
        """Every clock reads ``t_s`` (lockstep: the horizon all live links acknowledged)."""
        self.pinned_time_s = t_s
        for tr in self.tracks.values():
            tr.clock.pinned = t_s

    def heard(self, sysid: int, wall_s: float) -> None:
        """Something arrived from ``sysid`` at monotonic ``wall_s`` (the silence watch's input)."""
        tr = self.track(sysid)
        tr.last_rx_wall = wall_s
        if self.pinned_time_s is not None and tr.rx_sim_s is None:
            tr.rx_sim_s = self.pinned_time_s  # heard before any timestamped report

    def is_silent(self, sysid: int, wall_s: float) -> bool:
        """True when ``sysid`` has been silent for more than ``silence_s`` of sim time (see the module doc)."""
        tr = self.tracks.get(sysid)
        if tr is None:
            return True
        if self.pinned_time_s is not None:
            return tr.rx_sim_s is not None and self.pinned_time_s - tr.rx_sim_s > self.silence_s
        idle_wall = wall_s - tr.last_rx_wall
        return idle_wall > 0.2 and tr.silent_for_sim_s(wall_s) > self.silence_s

    def reference_clock(self, alive: set[int] | None = None, wall_s: float | None = None) -> VehicleClock | None:
        """The fleet clock: the running clock (aligned to the fleet time base) of the lowest (alive) system id.

        With ``wall_s``, a clock whose extrapolation has stopped (nothing reported for
        :attr:`~gcs_planner.fleet.vehicle_clock.VehicleClock.ahead_s`, see its
        :meth:`~gcs_planner.fleet.vehicle_clock.VehicleClock.stale`) gives way to the next one
        that is not stale, so the fleet time goes on while a silent vehicle is not yet lost.
        """
        running = [self.tracks[s].clock for s in sorted(self.tracks)
                   if (alive is None or s in alive) and self.tracks[s].clock.running]
        if wall_s is not None:
            fresh = next((c for c in running if not c.stale(wall_s)), None)
            if fresh is not None:
                return fresh
        return running[0] if running else None

    def _align(self, tr: VehicleTrack, wall_s: float) -> None:
        """Put ``tr``'s clock on the fleet time base (see :mod:`gcs_planner.fleet.vehicle_clock`).

        The base is the clock of the lowest system id heard within the last second whose offset
        is known and whose extrapolation has not stopped (a silent clock no longer moves); the first clock to run defines it (offset 0), a clock with no other to compare
        with keeps its offset, and a restarted one (offset unknown) is aligned to the others, so
        the fleet time goes on across a restart of any one vehicle.
        """
        ref = next((o for s, o in sorted(self.tracks.items()) if o is not tr and o.clock.running
                    and o.clock.offset_known and wall_s - o.last_rx_wall < 1.0
                    and not o.clock.stale(wall_s)), None)
        if ref is None or (tr.clock.offset_known and tr.sysid < ref.sysid):
            tr.clock.offset_known = True  # the base (or alone): its offset stays
            return
        tr.clock.align(ref.clock.now(wall_s), wall_s)

    def now(self, wall_s: float, alive: set[int] | None = None) -> float | None:
        """The fleet clock's sim time at monotonic ``wall_s`` (None: no clock running yet)."""
        clk = self.reference_clock(alive, wall_s)
        return None if clk is None else clk.now(wall_s)

    # ------------------------------------------------------------------ message handlers

    def on_time(self, sysid: int, time_boot_ms: int, wall_s: float) -> None:
        """A sim timestamp (SYSTEM_TIME / ATTITUDE / GLOBAL_POSITION_INT time_boot_ms)."""
        tr = self.track(sysid)
        restarts = tr.clock.restarts
        tr.clock.update(time_boot_ms / 1000.0, wall_s)
        if tr.clock.restarts != restarts:
            tr.rx_sim_s = None  # a restarted simulator: its clock starts over (re-aligned below)
        self._align(tr, wall_s)
        t = tr.clock.to_fleet(time_boot_ms / 1000.0)
        if tr.rx_sim_s is None or t > tr.rx_sim_s:
            tr.rx_sim_s = t

    def report_time(self, sysid: int, wall_s: float) -> float:
        """Sim time of an untimestamped report (fix, WIND): the latest reported before it."""
        tr = self.track(sysid)
        if tr.rx_sim_s is not None:
            return tr.rx_sim_s
        return tr.clock.now(wall_s) if tr.clock.running else 0.0

    def on_global_position(self, sysid: int, msg: object, wall_s: float) -> None:
        """GLOBAL_POSITION_INT: position in the scenario's ENU frame, velocity, and a sim timestamp."""
        tr = self.track(sysid)
        self.on_time(sysid, msg.time_boot_ms, wall_s)  # type: ignore[attr-defined]
        t = tr.clock.to_fleet(msg.time_boot_ms / 1000.0)  # type: ignore[attr-defined]
        lat = msg.lat * 1e-7  # type: ignore[attr-defined]
        lon = msg.lon * 1e-7  # type: ignore[attr-defined]
        alt = msg.alt / 1000.0  # type: ignore[attr-defined]
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            return
        e, n, u = self.origin.geodetic_to_enu(lat, lon, alt)
        tr.east, tr.north, tr.alt_m = float(e), float(n), float(u)
        tr.vel_n = msg.vx / 100.0  # type: ignore[attr-defined]
        tr.vel_e = msg.vy / 100.0  # type: ignore[attr-defined]
        tr.pos_t_s = t
        self.separation.add(sysid, t, tr.east, tr.north, tr.alt_m)

    def on_attitude(self, sysid: int, msg: object, wall_s: float) -> None:
        """ATTITUDE: roll, yaw and yaw rate (rad, rad/s) and a sim timestamp."""
        tr = self.track(sysid)
        roll, yaw = float(msg.roll), float(msg.yaw)  # type: ignore[attr-defined]
        if not (math.isfinite(roll) and math.isfinite(yaw)):
            return
        self.on_time(sysid, msg.time_boot_ms, wall_s)  # type: ignore[attr-defined]
        tr.roll_rad, tr.yaw_rad = roll, yaw
        tr.yaw_rate = float(msg.yawspeed)  # type: ignore[attr-defined]
        tr.att_t_s = tr.clock.to_fleet(msg.time_boot_ms / 1000.0)  # type: ignore[attr-defined]
        if tr.airspeed_mps is not None:
            self.roll_id.vehicle(sysid, tr.roll_tau_s).estimator.add_attitude(tr.att_t_s, roll, yaw, tr.airspeed_mps)

    def on_heartbeat(self, sysid: int, msg: object) -> None:
        """An autopilot HEARTBEAT: the vehicle's flight mode and base mode."""
        tr = self.track(sysid)
        tr.custom_mode = int(msg.custom_mode)  # type: ignore[attr-defined]
        tr.base_mode = int(msg.base_mode)  # type: ignore[attr-defined]

    def on_wind(self, sysid: int, msg: object, wall_s: float) -> bool:
        """WIND (no timestamp: stamped with the vehicle's sim clock) -> its filtered estimate.

        False when the report was rejected (counted in the track's :class:`WindFilter`).
        """
        tr = self.track(sysid)
        t = self.report_time(sysid, wall_s)
        return tr.wind.update(t, getattr(msg, "direction", math.nan), getattr(msg, "speed", math.nan))

    def wind_of(self, sysid: int) -> tuple[float, float]:
        """The filtered (east, north) wind of a vehicle, m/s ((0, 0) before any WIND)."""
        tr = self.tracks.get(sysid)
        return (0.0, 0.0) if tr is None else tr.wind.en

    def on_tracking(self, sysid: int, msg: object, wall_s: float) -> TargetFix | None:
        """CAMERA_TRACKING_GEO_STATUS -> TargetFix (queued); None if not an active fix."""
        if not (int(msg.tracking_status) & TRACKING_ACTIVE):  # type: ignore[attr-defined]
            return None
        lat = msg.lat * 1e-7  # type: ignore[attr-defined]
        lon = msg.lon * 1e-7  # type: ignore[attr-defined]
        alt = float(msg.alt)  # type: ignore[attr-defined]
        h_acc = float(msg.h_acc)  # type: ignore[attr-defined]
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            return None
        e, n, _ = self.origin.geodetic_to_enu(lat, lon, alt)
        vn, ve = float(msg.vel_n), float(msg.vel_e)  # type: ignore[attr-defined]
        vel = np.array([ve, vn]) if math.isfinite(vn) and math.isfinite(ve) else None
        vacc = float(msg.vel_acc)  # type: ignore[attr-defined]
        t = self.report_time(sysid, wall_s)
        fix = TargetFix(
            sysid=sysid,
            t_s=t,
            position=np.array([float(e), float(n)]),
            velocity=vel,
            h_acc_m=h_acc if math.isfinite(h_acc) and h_acc > 0 else 5.0,
            vel_acc_mps=vacc if math.isfinite(vacc) and vacc > 0 else None,
        )
        self._fixes.append(fix)
        self.detections += 1
        self.detected_bins.add(int(math.floor(t / self.sample_time_s)))
        self.fix_times.append(t)
        return fix

    # ------------------------------------------------------------------ planner inputs

    @property
    def has_fixes(self) -> bool:
        """True when target fixes are waiting for the next decision."""
        return bool(self._fixes)

    def drain_fixes(self) -> list[TargetFix]:
        """The queued fixes, sorted by their sim time (a late one in its place), and clear the queue."""
        out, self._fixes = self._fixes, []
        out.sort(key=lambda f: f.t_s)
        return out

    def observations(self, t_s: float, sysids: list[int]) -> list[UavObs]:
        """UavObs of ``sysids`` (those with parameters and state) extrapolated to ``t_s``."""
        out = [prediction.observe(self.tracks[s], t_s) for s in sysids if s in self.tracks]
        return [o for o in out if o is not None]

    def predict(self, t_s: float, sysids: list[int],
                roll_at: Callable[[int, float], float | None] | None = None,
                step_s: float = 0.02, identified: bool = False) -> list[UavObs]:
        """UavObs of ``sysids`` predicted to sim time ``t_s`` (:func:`gcs_planner.fleet.vehicle_prediction.predict`).

        ``roll_at(sysid, t)`` is the roll the ground station commands that vehicle at ``t``;
        ``step_s`` the integration step, s; ``identified``: roll through the vehicle's identified
        lag (:attr:`roll_id`) once it has a trusted fit, instead of its advertised one.
        """
        out = []
        for sysid in sysids:
            tr = self.tracks.get(sysid)
            if tr is None:
                continue
            ra = None if roll_at is None else (lambda t, s=sysid: roll_at(s, t))
            fit = self.roll_id.vehicles[sysid].model if identified and sysid in self.roll_id.vehicles else None
            obs = prediction.predict(tr, t_s, ra, step_s, roll_tau_s=fit.lag_s if fit is not None else None)
            if obs is not None:
                out.append(obs)
        return out

    def identify(self, t_s: float, uavs: list[UavObs]) -> list[UavObs]:
        """``uavs`` with each vehicle's identified roll lag, turn gain and separation margin.

        The setpoints sent since the last call (the tracks' ``setpoints``) go to the
        estimators first; see :class:`~gcs_planner.fleet.roll_tracker.RollTracker`.
        """
        for u in uavs:
            tr = self.tracks.get(u.sysid)
            if tr is None or not tr.setpoints:
                continue
            est = self.roll_id.vehicle(u.sysid, tr.roll_tau_s).estimator
            fed = self._cmd_fed_t.get(u.sysid, -math.inf)
            if tr.setpoints[-1][0] < fed - 2.0:
                fed = -math.inf  # a restarted clock
            for t, roll in tr.setpoints:
                if t > fed:
                    est.add_command(t, roll)
            self._cmd_fed_t[u.sysid] = tr.setpoints[-1][0]
        return self.roll_id.apply(t_s, uavs)

    def last_heard_sim_s(self, sysid: int) -> float | None:
        """The latest sim time this vehicle reported (position or attitude), None if never."""
        tr = self.tracks.get(sysid)
        return None if tr is None else prediction.last_heard_sim_s(tr)

    def lost_path(self, sysid: int, span_s: float, step_s: float = 0.1) -> tuple[np.ndarray, np.ndarray] | None:
        """:func:`gcs_planner.fleet.vehicle_prediction.lost_path` of a vehicle (None: unknown vehicle)."""
        tr = self.tracks.get(sysid)
        return None if tr is None else prediction.lost_path(tr, span_s, step_s)

    def lost_positions(self, sysid: int, times_s: np.ndarray, span_s: float) -> np.ndarray | None:
        """:func:`gcs_planner.fleet.vehicle_prediction.lost_positions` of a vehicle (None: unknown vehicle)."""
        tr = self.tracks.get(sysid)
        return None if tr is None else prediction.lost_positions(tr, times_s, span_s)

    def detected_time_s(self, t_max: float | None = None, t_min: float | None = None) -> float:
        """Sim time (s) with the target detected: sample intervals with at least one fix.

        With ``t_min`` (the first decision) the intervals are [t_min + k Ts, t_min + (k+1) Ts)
        and only fixes in [t_min, t_max) count: the run, not the time since the vehicles booted.
        Without it, the intervals of the sim clock [k Ts, (k+1) Ts) below ``t_max``.
        """
        ts = self.sample_time_s
        if t_min is None:
            bins = self.detected_bins
            if t_max is not None:
                bins = {b for b in bins if b * ts < t_max}
            return len(bins) * ts
        hi = math.inf if t_max is None else t_max
        return len({int(math.floor((t - t_min) / ts)) for t in self.fix_times if t_min <= t < hi}) * ts

    @property
    def min_separation_m(self) -> float:
        """The smallest true closest approach of two vehicles so far (m; inf before a pair)."""
        return self.separation.min_m

    @property
    def min_separation_at(self) -> tuple[float, int, int] | None:
        """(sim time, lower sysid, higher sysid) of :attr:`min_separation_m`."""
        return self.separation.min_at
