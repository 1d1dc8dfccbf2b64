"""MAVLink COMMAND_LONG / COMMAND_INT handlers (pure).

Each handler takes the vehicle's state (:class:`~sim_vehicle.vehicle.state.VehicleState`),
the command message and the sim time and returns ``(MAV_RESULT, extra messages)``; the
vehicle (``sim_vehicle.vehicle.plane``) sends exactly one COMMAND_ACK with that result, followed by
the extra messages (so a requested message always comes after its ack). Commands not in
:data:`COMMANDS` are acknowledged MAV_RESULT_UNSUPPORTED. Command, result and mode numbers
come from pymavlink's ardupilotmega dialect.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.vehicle import telemetry as tm
from sim_vehicle.vehicle.messages import BUILDABLE, MSG_AUTOPILOT_VERSION, build_vehicle_message
from sim_vehicle.vehicle.modes import Mode
from sim_vehicle.vehicle.state import VehicleState, statustext

__all__ = ["COMMANDS", "cmd_latlon", "message_interval"]

ACCEPTED = ml.MAV_RESULT_ACCEPTED
DENIED = ml.MAV_RESULT_DENIED
UNSUPPORTED = ml.MAV_RESULT_UNSUPPORTED
FAILED = ml.MAV_RESULT_FAILED
#: ArduPilot's param2 of COMPONENT_ARM_DISARM that forces a disarm in flight.
FORCE_DISARM_MAGIC = 21196


def cmd_latlon(msg: Any) -> tuple[float, float]:
    """(lat, lon) degrees from a COMMAND_INT (x, y degE7) or COMMAND_LONG (param5/6)."""
    if msg.get_type() == "COMMAND_INT":
        return msg.x * 1e-7, msg.y * 1e-7
    return float(msg.param5), float(msg.param6)


def cmd_arm_disarm(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    if msg.param1 == 1:
        if v.armed:
            return ACCEPTED, []
        v.armed = True
        return ACCEPTED, [statustext(ml.MAV_SEVERITY_INFO, "Throttle armed")]
    if msg.param1 == 0:
        if not v.armed:
            return ACCEPTED, []
        if int(msg.param2) != FORCE_DISARM_MAGIC:
            return FAILED, [statustext(ml.MAV_SEVERITY_WARNING, "Disarm denied: flying (force 21196)")]
        v.armed = False
        return ACCEPTED, [statustext(ml.MAV_SEVERITY_INFO, "Throttle disarmed")]
    return DENIED, []


def cmd_do_set_mode(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    if not int(msg.param1) & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return DENIED, []
    return (ACCEPTED if v.set_mode(int(msg.param2), t_s) else FAILED), []


def cmd_request_message(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    mid = int(msg.param1)
    if mid == ml.MAVLINK_MSG_ID_MESSAGE_INTERVAL:  # of the message param2
        return ACCEPTED, [message_interval(v, int(msg.param2))]
    reply = build_vehicle_message(v, mid, t_s)
    if reply is None:
        return UNSUPPORTED, []
    return ACCEPTED, [reply]


def cmd_set_message_interval(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    mid = int(msg.param1)
    interval_us = float(msg.param2)
    if mid == tm.MSG_HEARTBEAT:
        return DENIED, []  # the 1 Hz heartbeat is not negotiable (link health)
    if mid == tm.MSG_CAMERA_TRACKING_GEO_STATUS:
        if interval_us == 0:
            v.camera_interval_s = 1.0 / v.world.scenario.sensor.report_rate_hz
        elif interval_us < 0:
            v.camera_interval_s = 0.0
        else:
            v.camera_interval_s = interval_us * 1e-6
        v.camera_next_s = t_s
        return ACCEPTED, []
    if mid not in BUILDABLE:
        return UNSUPPORTED, []
    if interval_us == 0:
        v.schedule.reset(mid, t_s)
    else:
        v.schedule.set_interval(mid, interval_us * 1e-6 if interval_us > 0 else None, t_s)
    return ACCEPTED, []


def cmd_get_message_interval(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    return ACCEPTED, [message_interval(v, int(msg.param1))]


def message_interval(v: VehicleState, mid: int) -> Any:
    """The MESSAGE_INTERVAL reply for message id ``mid``: its interval in us, -1 off, 0 not available."""
    if mid == tm.MSG_CAMERA_TRACKING_GEO_STATUS:
        us = int(round(v.camera_interval_s * 1e6)) if v.camera_interval_s > 0 else -1
    elif mid in BUILDABLE:
        us = v.schedule.interval_us(mid)
    else:
        us = 0  # MESSAGE_INTERVAL: 0 = not available
    return ml.MAVLink_message_interval_message(mid, us)


def cmd_capabilities(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    return ACCEPTED, [build_vehicle_message(v, MSG_AUTOPILOT_VERSION, t_s)]


def cmd_get_home(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    return ACCEPTED, [build_vehicle_message(v, tm.MSG_HOME_POSITION, t_s)]


def cmd_do_set_home(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    if msg.param1 == 1:
        v.home = v.position()
    else:
        lat, lon = cmd_latlon(msg)
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            return DENIED, []
        v.home = v.enu_of(lat, lon)
    v.apply_nav(t_s)
    return ACCEPTED, [build_vehicle_message(v, tm.MSG_HOME_POSITION, t_s)]


def cmd_do_reposition(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    lat, lon = cmd_latlon(msg)
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        return DENIED, []
    v.set_mode(Mode.GUIDED, t_s)
    v.guided_center = v.enu_of(lat, lon)
    v.apply_nav(t_s)
    return ACCEPTED, []


def cmd_rtl(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    v.set_mode(Mode.RTL, t_s)
    return ACCEPTED, []


def cmd_loiter_unlim(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    v.set_mode(Mode.LOITER, t_s)
    return ACCEPTED, []


def cmd_mission_start(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    v.set_mode(Mode.AUTO, t_s)
    return ACCEPTED, []


def cmd_change_speed(v: VehicleState, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    speed = float(msg.param2)
    if speed < 0:
        return ACCEPTED, []  # -1: no change
    res = v.params.set("AIRSPEED_CRUISE", speed)
    if not res.ok:
        return DENIED, []
    v.apply_param(res.name, res.value)
    return ACCEPTED, []


COMMANDS: dict[int, Callable[[VehicleState, Any, float], tuple[int, list[Any]]]] = {
    ml.MAV_CMD_COMPONENT_ARM_DISARM: cmd_arm_disarm,
    ml.MAV_CMD_DO_SET_MODE: cmd_do_set_mode,
    ml.MAV_CMD_REQUEST_MESSAGE: cmd_request_message,
    ml.MAV_CMD_SET_MESSAGE_INTERVAL: cmd_set_message_interval,
    ml.MAV_CMD_GET_MESSAGE_INTERVAL: cmd_get_message_interval,
    ml.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: cmd_capabilities,
    ml.MAV_CMD_GET_HOME_POSITION: cmd_get_home,
    ml.MAV_CMD_DO_SET_HOME: cmd_do_set_home,
    ml.MAV_CMD_DO_REPOSITION: cmd_do_reposition,
    ml.MAV_CMD_NAV_RETURN_TO_LAUNCH: cmd_rtl,
    ml.MAV_CMD_NAV_LOITER_UNLIM: cmd_loiter_unlim,
    ml.MAV_CMD_MISSION_START: cmd_mission_start,
    ml.MAV_CMD_DO_CHANGE_SPEED: cmd_change_speed,
}
