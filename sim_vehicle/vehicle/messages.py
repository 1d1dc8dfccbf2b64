"""Message builders that need a vehicle's state (pure).

HEARTBEAT (ArduPlane identity, mode, armed, failsafe -> MAV_STATE_CRITICAL), SYS_STATUS
(sensor bits present/enabled/healthy, no geofence; ``errors_comm`` = every rejected frame,
``errors_count1`` bad CRC, ``errors_count2`` garbage + truncated, ``errors_count3`` unsigned +
bad signature, ``errors_count4`` rejected attitude setpoints), SYSTEM_TIME,
EXTENDED_SYS_STATE (IN_AIR), MISSION_CURRENT, HOME_POSITION, GPS_GLOBAL_ORIGIN (the scenario
origin), AUTOPILOT_VERSION, WIND (the onboard estimate), plus the snapshot-based ones of
``sim_vehicle.vehicle.telemetry``. Constants come from pymavlink's ardupilotmega dialect.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.vehicle import telemetry as tm
from sim_vehicle.vehicle.state import VehicleState

__all__ = ["BUILDABLE", "SNAPSHOT_BUILDERS", "build_vehicle_message"]

MSG_GPS_GLOBAL_ORIGIN = ml.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
MSG_AUTOPILOT_VERSION = ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION
# not advertised: FTP (the file system is empty, see sim_vehicle.vehicle.ftp), fence and rally (none)
CAPABILITIES = (ml.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | ml.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | ml.MAV_PROTOCOL_CAPABILITY_MISSION_INT | ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | ml.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | ml.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255  # reported as ArduPlane 4.5.0 official
#: Sensors present, enabled and healthy (SYS_STATUS): IMU, baro, GPS, the control loops,
#: motors, AHRS, pre-arm checks passed. No geofence is simulated, so MAV_SYS_STATUS_GEOFENCE
#: is neither present nor enabled (MAVProxy would announce "fence present/enabled"); its
#: health bit stays set, as ArduPilot sets it whenever the fence has not failed (MAVProxy
#: reads a cleared one as "fence breach").
SENSORS_PRESENT = (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | ml.MAV_SYS_STATUS_SENSOR_3D_MAG | ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | ml.MAV_SYS_STATUS_SENSOR_GPS | ml.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                   | ml.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | ml.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                   | ml.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | ml.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                   | ml.MAV_SYS_STATUS_AHRS | ml.MAV_SYS_STATUS_PREARM_CHECK)
SENSORS_ENABLED = SENSORS_PRESENT
SENSORS_HEALTHY = SENSORS_PRESENT | ml.MAV_SYS_STATUS_GEOFENCE


def _sat(x: int) -> int:
    return min(int(x), 65535)


def build_vehicle_message(v: VehicleState, mid: int, t_s: float) -> Any | None:
    """Message ``mid`` of vehicle ``v`` at sim time ``t_s``; None if not produced."""
    if mid == tm.MSG_HEARTBEAT:
        if v.failsafe:
            status = ml.MAV_STATE_CRITICAL
        else:
            status = ml.MAV_STATE_ACTIVE if v.armed else ml.MAV_STATE_STANDBY
        return ml.MAVLink_heartbeat_message(ml.MAV_TYPE_FIXED_WING, ml.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                            v.base_mode(), int(v.mode), status, 3)
    if mid == tm.MSG_SYS_STATUS:
        rc = v.rx_counters
        errs = rc.rejected if rc is not None else 0
        return ml.MAVLink_sys_status_message(
            SENSORS_PRESENT, SENSORS_ENABLED, SENSORS_HEALTHY, 200, 12600, -1, 100, 0, _sat(errs),
            _sat(rc.bad_crc if rc else 0), _sat((rc.garbage + rc.truncated) if rc else 0),
            _sat((rc.unsigned + rc.bad_signature) if rc else 0), _sat(v.counters.setpoints_rejected))
    if mid == tm.MSG_SYSTEM_TIME:
        return tm.build_system_time(v.snapshot(), v.boot_unix_s)
    if mid == tm.MSG_EXTENDED_SYS_STATE:
        return ml.MAVLink_extended_sys_state_message(ml.MAV_VTOL_STATE_UNDEFINED, ml.MAV_LANDED_STATE_IN_AIR)
    if mid == tm.MSG_MISSION_CURRENT:
        return v.mission.current_msg()
    if mid == tm.MSG_HOME_POSITION:
        lat, lon, _ = v.origin.enu_to_geodetic(v.home[0], v.home[1], 0.0)
        # home is on the flat world's ground: the origin's altitude (see sim_vehicle.vehicle.telemetry)
        return ml.MAVLink_home_position_message(
            int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round(v.origin.alt_m * 1000)),
            v.home[1], v.home[0], 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int(t_s * 1e6))
    if mid == MSG_GPS_GLOBAL_ORIGIN:
        o = v.origin
        return ml.MAVLink_gps_global_origin_message(int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)),
                                                    int(round(o.alt_m * 1000)), int(t_s * 1e6))
    if mid == MSG_AUTOPILOT_VERSION:
        custom = list(b"cotrack\x00")
        return ml.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, custom, [0] * 8, [0] * 8, 0, 0, v.sysid)
    if mid == tm.MSG_WIND:
        return tm.build_wind(v.world.wind_estimate, v.index)
    builder = SNAPSHOT_BUILDERS.get(mid)
    if builder is None:
        return None
    return builder(v.snapshot(), v.index)


SNAPSHOT_BUILDERS: dict[int, Callable[[tm.FleetSnapshot, int], Any]] = {
    tm.MSG_GPS_RAW_INT: tm.build_gps_raw_int,
    tm.MSG_GLOBAL_POSITION_INT: tm.build_global_position_int,
    tm.MSG_LOCAL_POSITION_NED: tm.build_local_position_ned,
    tm.MSG_ATTITUDE: tm.build_attitude,
    tm.MSG_VFR_HUD: tm.build_vfr_hud,
}
#: Message ids a vehicle can build (stream, or send on request).
BUILDABLE = frozenset({
    tm.MSG_HEARTBEAT, tm.MSG_SYS_STATUS, tm.MSG_SYSTEM_TIME, tm.MSG_EXTENDED_SYS_STATE,
    tm.MSG_MISSION_CURRENT, tm.MSG_HOME_POSITION, tm.MSG_WIND, MSG_GPS_GLOBAL_ORIGIN,
    MSG_AUTOPILOT_VERSION, *SNAPSHOT_BUILDERS,
})
