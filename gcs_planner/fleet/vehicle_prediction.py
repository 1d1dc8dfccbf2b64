"""Where a vehicle is: its report extrapolated or predicted with the vehicle model (pure).

- :func:`observe`: the report extrapolated straight (at the reported ground velocity) to an
  instant, for displays and the MQTT state;
- :func:`predict`: latency compensation for a decision: the Dubins model
  (:func:`uavworld.dynamics.dubins_step`) with the commanded roll through the vehicle's roll
  response, in the vehicle's filtered wind estimate (:mod:`gcs_planner.fleet.wind`);
- :func:`lost_path` / :func:`lost_positions`: a silent vehicle flying ArduPlane's GUIDED
  fallback (hold the last setpoint GUID_TIMEOUT, then loiter WP_LOITER_RAD where it is then),
  for the lost-vehicle obstacle model (:mod:`gcs_planner.fleet.obstacles`).

Every :class:`~gcs_planner.contract.UavObs` built here carries the vehicle's wind estimate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gcs_planner.contract import UavObs
from gcs_planner.fleet.vehicle_track import MAX_EXTRAPOLATION_S, VehicleTrack
from protocol.arduplane import LOITER_RADIUS_M
from uavworld.angles import wrap_pi
from uavworld.dynamics import dubins_step, roll_autopilot_step
from uavworld.guidance import loiter_roll

__all__ = ["last_heard_sim_s", "lost_path", "lost_positions", "observe", "predict", "sensor_fields"]


def observe(tr: VehicleTrack, t_s: float) -> UavObs | None:
    """The track's report extrapolated straight to ``t_s`` (None without parameters or state)."""
    if not tr.params_known or not tr.state_known:
        return None
    east, north = tr.position_at(t_s)
    dt_att = min(MAX_EXTRAPOLATION_S, max(0.0, t_s - (tr.att_t_s or t_s)))
    yaw = float(wrap_pi(tr.yaw_rad + tr.yaw_rate * dt_att))
    return UavObs(
        sysid=tr.sysid, east=east, north=north, alt_m=tr.alt_m, yaw_rad=yaw,
        roll_rad=tr.roll_rad, airspeed_mps=float(tr.airspeed_mps),  # type: ignore[arg-type]
        roll_limit_rad=float(tr.roll_limit_rad),  # type: ignore[arg-type]
        tan_fov=float(tr.tan_fov),  # type: ignore[arg-type]
        wind_east_mps=tr.wind.east_mps, wind_north_mps=tr.wind.north_mps, **sensor_fields(tr),
    )


def predict(tr: VehicleTrack, t_s: float, roll_at: Callable[[float], float | None] | None = None,
            step_s: float = 0.02, roll_tau_s: float | None = None) -> UavObs | None:
    """The track predicted to sim time ``t_s`` with the vehicle model (None: not known yet).

    Latency compensation for a decision made for a slightly later instant: from the last
    reported position (GLOBAL_POSITION_INT time) the Dubins model
    (:func:`uavworld.dynamics.dubins_step`, in the vehicle's filtered wind estimate) is integrated in
    ``step_s`` steps, the roll following ``roll_at(t)`` (the roll the ground
    station is commanding then) through the first-order roll response read from the
    vehicle (RLL2SRV_TCONST / RLL2SRV_RMAX) when known, else held at the reported roll;
    ``roll_tau_s`` replaces the time constant (the ground station's identified roll lag,
    :mod:`gcs_planner.fleet.roll_tracker`). At most :data:`MAX_EXTRAPOLATION_S` ahead.
    """
    if not tr.params_known or not tr.state_known:
        return None
    t0 = float(tr.pos_t_s)  # type: ignore[arg-type]
    yaw = tr.yaw_rad + tr.yaw_rate * (t0 - float(tr.att_t_s))  # type: ignore[arg-type]
    e, n, roll = tr.east, tr.north, tr.roll_rad
    horizon = min(MAX_EXTRAPOLATION_S, max(0.0, t_s - t0))
    k = int(math.ceil(horizon / step_s)) if horizon > 0 else 0
    dt = horizon / k if k else 0.0
    lim = float(tr.roll_limit_rad)  # type: ignore[arg-type]
    we, wn = tr.wind.en
    tau = roll_tau_s if roll_tau_s is not None and roll_tau_s > 0 else tr.roll_tau_s
    for i in range(k):
        t = t0 + i * dt
        cmd = roll_at(t) if roll_at is not None else None
        if cmd is not None and tau is not None and tr.roll_rate_rps is not None:
            roll = float(roll_autopilot_step(roll, cmd, dt, tau, tr.roll_rate_rps, lim))
        ee, nn, yy = dubins_step(e, n, yaw, roll, float(tr.airspeed_mps), dt,  # type: ignore[arg-type]
                                 we, wn)
        e, n, yaw = float(ee), float(nn), float(yy)
    yaw = float(wrap_pi(yaw))
    return UavObs(
        sysid=tr.sysid, east=e, north=n, alt_m=tr.alt_m, yaw_rad=yaw, roll_rad=roll,
        airspeed_mps=float(tr.airspeed_mps),  # type: ignore[arg-type]
        roll_limit_rad=lim, tan_fov=float(tr.tan_fov),  # type: ignore[arg-type]
        wind_east_mps=we, wind_north_mps=wn, **sensor_fields(tr),
    )


def sensor_fields(tr: VehicleTrack) -> dict[str, Any]:
    """The track's camera as ``UavObs`` fields: none (the nadir camera's defaults, as before) unless it differs."""
    out: dict[str, Any] = {}
    if tr.pointable:
        out.update(pointable=True, max_tilt_rad=tr.max_tilt_rad, max_range_m=tr.max_range_m)
    if not tr.has_camera:
        out["has_camera"] = False
    return out


def last_heard_sim_s(tr: VehicleTrack) -> float | None:
    """The latest sim time this vehicle reported (position or attitude), None if never."""
    if not tr.state_known:
        return None
    return max(float(tr.pos_t_s), float(tr.att_t_s))  # type: ignore[arg-type]


def lost_path(tr: VehicleTrack, span_s: float, step_s: float = 0.1) -> tuple[np.ndarray, np.ndarray] | None:
    """Predicted path of a silent GUIDED vehicle: ArduPlane's GUIDED fallback (pure model).

    What the ground station knows: the last report (position, yaw, roll at its time
    ``t0``), the roll setpoints it sent, and the vehicle's GUID_TIMEOUT and WP_LOITER_RAD
    (read at bring-up, else ArduPlane's defaults 3 s / 150 m). The vehicle is taken to have
    received the last setpoint sent at or before ``t0`` (nothing after: a silent link is
    taken to be silent both ways), so it **holds** that roll until ``t0 + GUID_TIMEOUT``
    and then **loiters** around the point where it was then, radius ``|WP_LOITER_RAD|``,
    clockwise for a positive radius, with the simulator's own loiter law
    (:func:`uavworld.guidance.loiter_roll`), its roll response (RLL2SRV_TCONST /
    RLL2SRV_RMAX when read, else the roll jumps to the command) and
    :func:`uavworld.dynamics.dubins_step` in the vehicle's filtered wind estimate (the
    one known when it was last heard; it does not change while the vehicle is silent).

    Args:
        tr: the vehicle.
        span_s: predict from ``t0`` to ``t0 + span_s`` (sim s).
        step_s: integration step (sim s).

    Returns:
        (times (K,), states (K, 4) east, north, yaw, roll), or None when the vehicle's state or
        parameters are unknown. Cached per last report.
    """
    t0 = last_heard_sim_s(tr)
    if t0 is None or not tr.params_known:
        return None
    we, wn = tr.wind.en
    key = (float(tr.pos_t_s), float(tr.att_t_s), float(span_s), float(step_s), we, wn)  # type: ignore[arg-type]
    if tr.lost_cache is not None and tr.lost_cache[0] == key:
        return tr.lost_cache[1], tr.lost_cache[2]
    before = [sp for sp in tr.setpoints if sp[0] <= t0 + 1e-6]
    hold_roll = before[-1][1] if before else None
    t_hold_end = (before[-1][0] if before else -math.inf) + tr.guided_timeout_s
    tp = float(tr.pos_t_s)  # type: ignore[arg-type]
    e, n = tr.east, tr.north
    yaw = tr.yaw_rad + tr.yaw_rate * (tp - float(tr.att_t_s))  # type: ignore[arg-type]
    roll = tr.roll_rad
    v = float(tr.airspeed_mps)  # type: ignore[arg-type]
    lim = float(tr.roll_limit_rad)  # type: ignore[arg-type]
    radius = tr.loiter_radius_m if tr.loiter_radius_m != 0 else LOITER_RADIUS_M
    k = max(1, int(math.ceil((t0 + span_s - tp) / step_s)))
    times = tp + step_s * np.arange(k + 1)
    states = np.empty((k + 1, 4))
    states[0] = (e, n, yaw, roll)
    centre: tuple[float, float] | None = None
    a1 = np.zeros(1)
    for i in range(k):
        t = float(times[i])
        if hold_roll is not None and t <= t_hold_end:
            cmd = hold_roll
        else:
            if centre is None:
                centre = (e, n)
            cmd = float(loiter_roll(a1 + e, a1 + n, a1 + yaw, a1 + v, a1 + centre[0], a1 + centre[1],
                                    a1 + radius, a1 + lim)[0])
        cmd = min(lim, max(-lim, cmd))
        if tr.roll_tau_s is not None and tr.roll_rate_rps is not None:
            roll = float(roll_autopilot_step(roll, cmd, step_s, tr.roll_tau_s, tr.roll_rate_rps, lim))
        else:
            roll = cmd
        ee, nn, yy = dubins_step(e, n, yaw, roll, v, step_s, we, wn)
        e, n, yaw = float(ee), float(nn), float(yy)
        states[i + 1] = (e, n, yaw, roll)
    tr.lost_cache = (key, times, states)
    return times, states


def lost_positions(tr: VehicleTrack, times_s: np.ndarray, span_s: float) -> np.ndarray | None:
    """(K, 4) east, north, yaw (unwrapped), roll of :meth:`lost_path` at ``times_s`` (clamped)."""
    path = lost_path(tr, span_s)
    if path is None:
        return None
    t, st = path
    ts = np.asarray(times_s, dtype=float)
    out = np.empty((len(ts), 4))
    out[:, 0] = np.interp(ts, t, st[:, 0])
    out[:, 1] = np.interp(ts, t, st[:, 1])
    out[:, 2] = np.interp(ts, t, np.unwrap(st[:, 2]))
    out[:, 3] = np.interp(ts, t, st[:, 3])
    return out
