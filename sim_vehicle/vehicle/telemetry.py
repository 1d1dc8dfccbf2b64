"""Telemetry for the simulated planes (pure): fleet snapshots, message builders, stream rates.

A :class:`FleetSnapshot` converts the whole fleet's state to MAVLink units once per physics
tick (one vectorised ENU -> geodetic conversion for every UAV); the builders then read one
UAV's row. :class:`StreamSchedule` holds each message's interval in sim seconds and says
which ones are due; intervals change with SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM.

Default rates (sim time, Hz): HEARTBEAT 1 (fixed), SYS_STATUS 1, GPS_RAW_INT 2,
GLOBAL_POSITION_INT 5, LOCAL_POSITION_NED 5, ATTITUDE 10, VFR_HUD 2, HOME_POSITION 0.5,
SYSTEM_TIME 1, EXTENDED_SYS_STATE 1, MISSION_CURRENT 1, WIND 2 (``WIND_RATE_HZ``; ArduPilot's
ardupilotmega message 168, in the EXTRA3 stream group as ArduPlane has it),
CAMERA_TRACKING_GEO_STATUS at the scenario's ``[sensor] report_rate_hz`` (only sent while the
target is visible). The highest achievable rate is the physics rate (one message of a kind
per tick).

Heights follow the MAVLink definitions on the simulator's flat world, whose ground (z = 0)
lies at the scenario origin's altitude: every AMSL field (GLOBAL_POSITION_INT.alt,
GPS_RAW_INT.alt, VFR_HUD.alt, HOME_POSITION.altitude, GPS_GLOBAL_ORIGIN.altitude, the camera
report's target altitude) is origin altitude + z, and GLOBAL_POSITION_INT.relative_alt is
the height above home, z (home is on the ground): 200 m for a plane at SIM_ALT_M 200.
(MAVProxy announces that as "height 205": its readout rounds with
altreadout * ((altreadout / 2 + int(h)) / altreadout), which is h + 5 in Python 3 for the
default altreadout 10.) GPS_RAW_INT.alt_ellipsoid repeats the AMSL value (no geoid model).
Latitude and longitude come from the ENU -> geodetic conversion of the scenario origin.

WIND carries the vehicle's onboard estimate (:class:`sim_vehicle.wind_estimate.WindEstimate`,
advanced in sim time by the world), never the scenario's true wind: ``direction`` is where
the wind comes FROM (degrees, 0 = north, clockwise), ``speed`` its horizontal speed (m/s),
``speed_z`` 0 (the model has no vertical wind).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.wind_estimate import WIND_RATE_HZ, WindEstimate
from sim_vehicle.world import World

__all__ = [
    "DEFAULT_RATES_HZ",
    "FleetSnapshot",
    "STREAM_GROUPS",
    "StreamSchedule",
    "fleet_snapshot",
]

# message ids (ardupilotmega dialect)
MSG_HEARTBEAT = ml.MAVLINK_MSG_ID_HEARTBEAT
MSG_SYS_STATUS = ml.MAVLINK_MSG_ID_SYS_STATUS
MSG_SYSTEM_TIME = ml.MAVLINK_MSG_ID_SYSTEM_TIME
MSG_GPS_RAW_INT = ml.MAVLINK_MSG_ID_GPS_RAW_INT
MSG_ATTITUDE = ml.MAVLINK_MSG_ID_ATTITUDE
MSG_LOCAL_POSITION_NED = ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_GLOBAL_POSITION_INT = ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_MISSION_CURRENT = ml.MAVLINK_MSG_ID_MISSION_CURRENT
MSG_VFR_HUD = ml.MAVLINK_MSG_ID_VFR_HUD
MSG_WIND = ml.MAVLINK_MSG_ID_WIND
MSG_HOME_POSITION = ml.MAVLINK_MSG_ID_HOME_POSITION
MSG_EXTENDED_SYS_STATE = ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_CAMERA_TRACKING_GEO_STATUS = ml.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS

DEFAULT_RATES_HZ: dict[int, float] = {
    MSG_HEARTBEAT: 1.0,
    MSG_SYS_STATUS: 1.0,
    MSG_GPS_RAW_INT: 2.0,
    MSG_GLOBAL_POSITION_INT: 5.0,
    MSG_LOCAL_POSITION_NED: 5.0,
    MSG_ATTITUDE: 10.0,
    MSG_VFR_HUD: 2.0,
    MSG_HOME_POSITION: 0.5,
    MSG_SYSTEM_TIME: 1.0,
    MSG_EXTENDED_SYS_STATE: 1.0,
    MSG_MISSION_CURRENT: 1.0,
    MSG_WIND: WIND_RATE_HZ,
}

#: REQUEST_DATA_STREAM stream id -> message ids (ArduPilot's grouping, for what we send).
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    ml.MAV_DATA_STREAM_EXTENDED_STATUS: (MSG_SYS_STATUS, MSG_GPS_RAW_INT, MSG_MISSION_CURRENT),
    ml.MAV_DATA_STREAM_POSITION: (MSG_GLOBAL_POSITION_INT, MSG_LOCAL_POSITION_NED),
    ml.MAV_DATA_STREAM_EXTRA1: (MSG_ATTITUDE,),
    ml.MAV_DATA_STREAM_EXTRA2: (MSG_VFR_HUD,),
    ml.MAV_DATA_STREAM_EXTRA3: (MSG_SYSTEM_TIME, MSG_EXTENDED_SYS_STATE, MSG_WIND),
}
STREAM_GROUPS[ml.MAV_DATA_STREAM_ALL] = tuple(m for ids in STREAM_GROUPS.values() for m in ids)


@dataclass
class FleetSnapshot:
    """The fleet's state at ``t_s`` in MAVLink units; every field a list indexed by UAV."""

    t_s: float
    time_boot_ms: int
    lat_e7: list[int]
    lon_e7: list[int]
    alt_mm: list[int]  # AMSL
    rel_alt_mm: list[int]
    east: list[float]
    north: list[float]
    alt_m: list[float]
    vn: list[float]
    ve: list[float]
    yaw: list[float]
    roll: list[float]
    rollspeed: list[float]
    yaw_rate: list[float]
    airspeed: list[float]
    groundspeed: list[float]


def fleet_snapshot(world: World, origin: GeoOrigin, prev_roll: np.ndarray | None) -> FleetSnapshot:
    """Convert the world's fleet state at its current time (vectorised)."""
    alt = world.altitude
    lat, lon, _ = origin.enu_to_geodetic(world.east, world.north, alt)
    gv = world.ground_velocity
    roll = world.roll
    rollspeed = (roll - prev_roll) / world.dt_phys if prev_roll is not None else np.zeros_like(roll)
    return FleetSnapshot(
        t_s=world.t_s,
        time_boot_ms=int(round(world.t_s * 1000.0)),
        lat_e7=np.rint(np.atleast_1d(lat) * 1e7).astype(np.int64).tolist(),
        lon_e7=np.rint(np.atleast_1d(lon) * 1e7).astype(np.int64).tolist(),
        alt_mm=np.rint((origin.alt_m + alt) * 1000.0).astype(np.int64).tolist(),
        rel_alt_mm=np.rint(alt * 1000.0).astype(np.int64).tolist(),
        east=world.east.tolist(),
        north=world.north.tolist(),
        alt_m=alt.tolist(),
        vn=gv[:, 1].tolist(),
        ve=gv[:, 0].tolist(),
        yaw=world.yaw.tolist(),
        roll=roll.tolist(),
        rollspeed=rollspeed.tolist(),
        yaw_rate=world.yaw_rate.tolist(),
        airspeed=world.airspeed.tolist(),
        groundspeed=np.hypot(gv[:, 0], gv[:, 1]).tolist(),
    )


class StreamSchedule:
    """Per-message send intervals (sim s) and next due times for one vehicle.

    Args:
        rates_hz: initial rate per message id (0 or absent: not streamed).
        phase: fraction of each interval (0..1) to offset the first send, so a fleet's
            messages spread over the interval instead of leaving in one burst.
    """

    def __init__(self, rates_hz: dict[int, float], phase: float = 0.0) -> None:
        self.defaults = dict(rates_hz)
        self.phase = phase % 1.0
        self.interval: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self.min_due = math.inf
        for mid, hz in rates_hz.items():
            self.set_rate(mid, hz, 0.0)

    def set_interval(self, msg_id: int, interval_s: float | None, t_s: float) -> None:
        """Stream ``msg_id`` every ``interval_s`` sim seconds (None or <= 0: stop)."""
        if interval_s is None or interval_s <= 0 or not math.isfinite(interval_s):
            self.interval.pop(msg_id, None)
            self.next_due.pop(msg_id, None)
        else:
            self.interval[msg_id] = interval_s
            self.next_due[msg_id] = t_s + self.phase * interval_s
        self.min_due = min(self.next_due.values(), default=math.inf)

    def set_rate(self, msg_id: int, hz: float, t_s: float) -> None:
        """Stream ``msg_id`` at ``hz`` from sim time ``t_s`` (``hz`` <= 0: stop streaming it)."""
        self.set_interval(msg_id, 1.0 / hz if hz > 0 else None, t_s)

    def reset(self, msg_id: int, t_s: float) -> None:
        """Back to the default rate of ``msg_id`` (not streamed if it has none)."""
        self.set_rate(msg_id, self.defaults.get(msg_id, 0.0), t_s)

    def interval_us(self, msg_id: int) -> int:
        """Current interval in microseconds, -1 if not streamed (MESSAGE_INTERVAL units)."""
        iv = self.interval.get(msg_id)
        return -1 if iv is None else int(round(iv * 1e6))

    def due(self, t_s: float) -> list[int]:
        """Message ids due at ``t_s``; advances their next due time (no catch-up bursts)."""
        if t_s + 1e-9 < self.min_due:
            return []
        out = []
        nd = self.next_due
        for mid, due in nd.items():
            if t_s + 1e-9 >= due:
                iv = self.interval[mid]
                due += iv
                if due <= t_s:  # fell behind (or interval below one tick): do not burst
                    due = t_s + iv
                nd[mid] = due
                out.append(mid)
        self.min_due = min(nd.values(), default=math.inf)
        return out


# ------------------------------------------------------------------------ builders


def cdeg_heading(yaw_rad: float) -> int:
    """Yaw (rad, from north clockwise) -> heading in centidegrees 0..35999."""
    return int(round(math.degrees(yaw_rad) * 100.0)) % 36000


def build_gps_raw_int(s: FleetSnapshot, i: int) -> ml.MAVLink_gps_raw_int_message:
    return ml.MAVLink_gps_raw_int_message(
        time_usec=int(s.t_s * 1e6), fix_type=ml.GPS_FIX_TYPE_3D_FIX, lat=s.lat_e7[i], lon=s.lon_e7[i], alt=s.alt_mm[i],
        eph=80, epv=120, vel=int(round(s.groundspeed[i] * 100.0)), cog=cdeg_heading(s.yaw[i]),
        satellites_visible=12, alt_ellipsoid=s.alt_mm[i], h_acc=500, v_acc=800, vel_acc=200,
        hdg_acc=0, yaw=0,
    )


def build_global_position_int(s: FleetSnapshot, i: int) -> ml.MAVLink_global_position_int_message:
    return ml.MAVLink_global_position_int_message(
        time_boot_ms=s.time_boot_ms, lat=s.lat_e7[i], lon=s.lon_e7[i], alt=s.alt_mm[i],
        relative_alt=s.rel_alt_mm[i], vx=int(round(s.vn[i] * 100.0)), vy=int(round(s.ve[i] * 100.0)),
        vz=0, hdg=cdeg_heading(s.yaw[i]),
    )


def build_local_position_ned(s: FleetSnapshot, i: int) -> ml.MAVLink_local_position_ned_message:
    return ml.MAVLink_local_position_ned_message(
        time_boot_ms=s.time_boot_ms, x=s.north[i], y=s.east[i], z=-s.alt_m[i],
        vx=s.vn[i], vy=s.ve[i], vz=0.0,
    )


def build_attitude(s: FleetSnapshot, i: int) -> ml.MAVLink_attitude_message:
    phi = s.roll[i]
    r = s.yaw_rate[i]
    return ml.MAVLink_attitude_message(
        time_boot_ms=s.time_boot_ms, roll=phi, pitch=0.0, yaw=s.yaw[i],
        rollspeed=s.rollspeed[i], pitchspeed=r * math.sin(phi), yawspeed=r * math.cos(phi),
    )


def build_vfr_hud(s: FleetSnapshot, i: int) -> ml.MAVLink_vfr_hud_message:
    return ml.MAVLink_vfr_hud_message(
        airspeed=s.airspeed[i], groundspeed=s.groundspeed[i],
        heading=cdeg_heading(s.yaw[i]) // 100, throttle=50, alt=s.alt_mm[i] / 1000.0, climb=0.0,
    )


def build_system_time(s: FleetSnapshot, boot_unix_s: float) -> ml.MAVLink_system_time_message:
    return ml.MAVLink_system_time_message(
        time_unix_usec=int((boot_unix_s + s.t_s) * 1e6), time_boot_ms=s.time_boot_ms,
    )


def build_wind(estimate: WindEstimate, i: int) -> ml.MAVLink_wind_message:
    """WIND (168) from vehicle ``i``'s onboard estimate (direction it comes FROM, deg; m/s)."""
    speed, direction = estimate.speed_direction(i)
    return ml.MAVLink_wind_message(direction=direction, speed=speed, speed_z=0.0)
