"""MAVLink COMMAND_LONG / COMMAND_INT handlers of :class:`sim_vehicle.vehicle.Vehicle` (pure).

Each handler takes the vehicle, the command message and the sim time and returns
``(MAV_RESULT, extra messages)``; the vehicle sends exactly one COMMAND_ACK with that result,
followed by the extra messages (so a requested message always comes after its ack).
Commands not in :data:`COMMANDS` are acknowledged MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from protocol.mavlink_codec import mavlink as ml
from sim_vehicle import telemetry as tm

if TYPE_CHECKING:
    from sim_vehicle.vehicle import Vehicle

__all__ = ["COMMANDS", "cmd_latlon", "message_interval"]

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
SEV_WARNING, SEV_INFO = 4, 6
F_CUSTOM = 1
FORCE_DISARM_MAGIC = 21196
GUIDED = 15
RTL = 11
LOITER = 12
AUTO = 10


def _text(severity: int, text: str) -> Any:
    return ml.MAVLink_statustext_message(severity, text[:50].encode("ascii", "replace"))


def cmd_latlon(msg: Any) -> tuple[float, float]:
    """(lat, lon) degrees from a COMMAND_INT (x, y degE7) or COMMAND_LONG (param5/6)."""
    if msg.get_type() == "COMMAND_INT":
        return msg.x * 1e-7, msg.y * 1e-7
    return float(msg.param5), float(msg.param6)


def cmd_arm_disarm(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    if msg.param1 == 1:
        if v.armed:
            return ACCEPTED, []
        v.armed = True
        return ACCEPTED, [_text(SEV_INFO, "Throttle armed")]
    if msg.param1 == 0:
        if not v.armed:
            return ACCEPTED, []
        if int(msg.param2) != FORCE_DISARM_MAGIC:
            return FAILED, [_text(SEV_WARNING, "Disarm denied: flying (force 21196)")]
        v.armed = False
        return ACCEPTED, [_text(SEV_INFO, "Throttle disarmed")]
    return DENIED, []


def cmd_do_set_mode(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    if not int(msg.param1) & F_CUSTOM:
        return DENIED, []
    return (ACCEPTED if v.set_mode(int(msg.param2), t_s) else FAILED), []


def cmd_request_message(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    mid = int(msg.param1)
    if mid == 244:  # MESSAGE_INTERVAL of param2
        return ACCEPTED, [message_interval(v, int(msg.param2))]
    reply = v.build_message(mid, t_s)
    if reply is None:
        return UNSUPPORTED, []
    return ACCEPTED, [reply]


def cmd_set_message_interval(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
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
    if mid not in v.buildable:
        return UNSUPPORTED, []
    if interval_us == 0:
        v.schedule.reset(mid, t_s)
    else:
        v.schedule.set_interval(mid, interval_us * 1e-6 if interval_us > 0 else None, t_s)
    return ACCEPTED, []


def cmd_get_message_interval(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    return ACCEPTED, [message_interval(v, int(msg.param1))]


def message_interval(v: Vehicle, mid: int) -> Any:
    if mid == tm.MSG_CAMERA_TRACKING_GEO_STATUS:
        us = int(round(v.camera_interval_s * 1e6)) if v.camera_interval_s > 0 else -1
    elif mid in v.buildable:
        us = v.schedule.interval_us(mid)
    else:
        us = 0  # MESSAGE_INTERVAL: 0 = not available
    return ml.MAVLink_message_interval_message(mid, us)


def cmd_capabilities(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    return ACCEPTED, [v.build_message(148, t_s)]


def cmd_get_home(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    return ACCEPTED, [v.build_message(tm.MSG_HOME_POSITION, t_s)]


def cmd_do_set_home(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    if msg.param1 == 1:
        v.home = v.position()
    else:
        lat, lon = cmd_latlon(msg)
        if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
            return DENIED, []
        v.home = v.enu_of(lat, lon)
    v.apply_nav(t_s)
    return ACCEPTED, [v.build_message(tm.MSG_HOME_POSITION, t_s)]


def cmd_do_reposition(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    lat, lon = cmd_latlon(msg)
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        return DENIED, []
    v.set_mode(GUIDED, t_s)
    v.guided_center = v.enu_of(lat, lon)
    v.apply_nav(t_s)
    return ACCEPTED, []


def cmd_rtl(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    v.set_mode(RTL, t_s)
    return ACCEPTED, []


def cmd_loiter_unlim(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    v.set_mode(LOITER, t_s)
    return ACCEPTED, []


def cmd_mission_start(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    v.set_mode(AUTO, t_s)
    return ACCEPTED, []


def cmd_change_speed(v: Vehicle, msg: Any, t_s: float) -> tuple[int, list[Any]]:
    speed = float(msg.param2)
    if speed < 0:
        return ACCEPTED, []  # -1: no change
    res = v.params.set("AIRSPEED_CRUISE", speed)
    if not res.ok:
        return DENIED, []
    v.apply_param(res.name, res.value)
    return ACCEPTED, []


COMMANDS: dict[int, Callable[[Vehicle, Any, float], tuple[int, list[Any]]]] = {
    400: cmd_arm_disarm,  # COMPONENT_ARM_DISARM
    176: cmd_do_set_mode,  # DO_SET_MODE
    512: cmd_request_message,  # REQUEST_MESSAGE
    511: cmd_set_message_interval,  # SET_MESSAGE_INTERVAL
    510: cmd_get_message_interval,  # GET_MESSAGE_INTERVAL
    520: cmd_capabilities,  # REQUEST_AUTOPILOT_CAPABILITIES
    410: cmd_get_home,  # GET_HOME_POSITION
    179: cmd_do_set_home,  # DO_SET_HOME
    192: cmd_do_reposition,  # DO_REPOSITION
    20: cmd_rtl,  # NAV_RETURN_TO_LAUNCH
    17: cmd_loiter_unlim,  # NAV_LOITER_UNLIM
    300: cmd_mission_start,  # MISSION_START
    178: cmd_change_speed,  # DO_CHANGE_SPEED
}
