"""MAVLink gimbal protocol v2: the messages a gimbal manager and device send, the commands they take (sans-IO).

Pure message building and parsing, shared by the simulator (``sim_vehicle.payload.gimbal_manager``)
and any ground station that points a gimbal; no sockets, no state. Conventions (MAVLink's):
angles in rad on messages and in deg in command parameters, pitch positive up (-90 deg
straight down), yaw positive to the right (clockwise seen from above), earth-frame yaw from
north. The attitude quaternion is ``[w, x, y, z]`` of the camera frame relative to NED,
``Rz(yaw) Ry(pitch)`` (no roll: the gimbal is stabilised in roll), built by
:func:`pointing_quaternion` and read back by :func:`quaternion_pointing` (the boresight's
heading and elevation, well defined straight down too, where Euler angles are not).

Parsing (``parse_*``) turns a command or message into a request, :class:`PointAngles`,
:class:`PointLocation` or :class:`Neutral`, or raises :class:`GimbalRequestError` carrying the
``MAV_RESULT`` to answer (``MAV_RESULT_DENIED``: a parameter invalid, e.g. NaN or infinite
where a value is needed, out of the gimbal's limits, a location off the globe or farther than
:data:`ROI_MAX_DISTANCE_M`, a frame a location cannot be in, or another gimbal device
addressed). :func:`check_limits` checks a request against a gimbal's :class:`GimbalLimits`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol.frames import euler_to_quaternion
from protocol.mavlink_codec import mavlink as ml

__all__ = [
    "GIMBAL_COMPID",
    "LOCATION_FRAMES",
    "ROI_MAX_DISTANCE_M",
    "GimbalLimits",
    "GimbalRequestError",
    "Neutral",
    "PointAngles",
    "PointLocation",
    "check_limits",
    "device_attitude_status",
    "device_heartbeat",
    "device_information",
    "limits_for",
    "manager_information",
    "manager_status",
    "parse_configure",
    "parse_mount_configure",
    "parse_mount_control",
    "parse_pitchyaw",
    "parse_roi_location",
    "parse_roi_none",
    "parse_set_attitude",
    "parse_set_pitchyaw",
    "pointing_quaternion",
    "quaternion_pointing",
]

#: The gimbal device's component id (MAV_COMP_ID_GIMBAL).
GIMBAL_COMPID = ml.MAV_COMP_ID_GIMBAL
#: A region of interest farther than this from the vehicle, m, is refused (DENIED).
ROI_MAX_DISTANCE_M = 20_000.0
#: Slack on the limits of commanded angles, rad (float32 parameters, deg -> rad).
ANGLE_TOL_RAD = math.radians(1e-3)
_DENIED = ml.MAV_RESULT_DENIED
_ALT_AMSL, _ALT_ABOVE_GROUND = "amsl", "above_ground"
#: COMMAND_INT frames a location may be in: altitude above mean sea level, or above home /
#: terrain (both the ground of the simulator's flat world).
_LOCATION_FRAMES = {
    ml.MAV_FRAME_GLOBAL: _ALT_AMSL, ml.MAV_FRAME_GLOBAL_INT: _ALT_AMSL,
    ml.MAV_FRAME_GLOBAL_RELATIVE_ALT: _ALT_ABOVE_GROUND, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: _ALT_ABOVE_GROUND,
    ml.MAV_FRAME_GLOBAL_TERRAIN_ALT: _ALT_ABOVE_GROUND, ml.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: _ALT_ABOVE_GROUND,
}
#: The global (latitude/longitude) COMMAND_INT frames a location may be given in.
LOCATION_FRAMES = frozenset(_LOCATION_FRAMES)


class GimbalRequestError(ValueError):
    """A gimbal command or message refused: ``result`` is the MAV_RESULT to answer, ``reason`` why."""

    def __init__(self, reason: str, result: int = _DENIED) -> None:
        super().__init__(reason)
        self.reason = reason
        self.result = result


@dataclass(frozen=True)
class PointAngles:
    """Point at angles and/or turn at rates (rad, rad/s); None: that axis not commanded.

    ``yaw_earth``: the yaw is from north (LOCK / earth frame), else from the vehicle's
    heading (FOLLOW / vehicle frame). Rates are earth-frame elevation and heading rates.
    """

    pitch: float | None
    yaw: float | None
    pitch_rate: float | None = None
    yaw_rate: float | None = None
    yaw_earth: bool = False


@dataclass(frozen=True)
class PointLocation:
    """Look at a location: degrees, and an altitude (m) above mean sea level or above the ground."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    alt_ref: str = _ALT_ABOVE_GROUND

    @property
    def amsl(self) -> bool:
        """True when ``alt_m`` is above mean sea level, False when above the ground (home, terrain)."""
        return self.alt_ref == _ALT_AMSL


@dataclass(frozen=True)
class Neutral:
    """Back to the neutral pointing (straight down), any region of interest cancelled."""


Request = PointAngles | PointLocation | Neutral


@dataclass(frozen=True)
class GimbalLimits:
    """A gimbal's pitch and yaw limits, rad (earth frame; a fixed gimbal's are a single point)."""

    pitch_min: float
    pitch_max: float
    yaw_min: float
    yaw_max: float

    @property
    def fixed(self) -> bool:
        """True for a gimbal that cannot move (a nadir camera)."""
        return self.pitch_max - self.pitch_min < ANGLE_TOL_RAD and self.yaw_max - self.yaw_min < ANGLE_TOL_RAD


def limits_for(pointable: bool, max_tilt_rad: float) -> GimbalLimits:
    """A pointable gimbal: pitch -90 deg .. -90 + max tilt, any yaw; a nadir one fixed straight down, yaw 0."""
    down = -0.5 * math.pi
    if not pointable:
        return GimbalLimits(down, down, 0.0, 0.0)
    return GimbalLimits(down, down + max_tilt_rad, -math.pi, math.pi)


# ---------------------------------------------------------------- attitude

def pointing_quaternion(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """[w, x, y, z] of an earth-frame pointing (heading ``yaw``, elevation ``pitch``, rad), no roll."""
    return euler_to_quaternion(0.0, pitch, yaw)


def quaternion_pointing(q: Any) -> tuple[float, float]:
    """(yaw, pitch), rad, of the boresight (the camera's x axis) of an earth-frame quaternion.

    Straight down (or up), where the boresight has no heading, the yaw is read from the
    camera's z axis (the image's "up"), so ``pointing_quaternion`` round-trips there too.
    Raises :class:`GimbalRequestError` for a non-finite or far from unit quaternion.
    """
    w, x, y, z = (float(c) for c in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise GimbalRequestError(f"attitude quaternion {list(q)} is not a unit quaternion")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    # first column of the rotation matrix: the body x axis in NED
    n = 1.0 - 2.0 * (y * y + z * z)
    e = 2.0 * (x * y + w * z)
    d = 2.0 * (x * z - w * y)
    horiz = math.hypot(n, e)
    pitch = math.atan2(-d, horiz)
    if horiz > 1e-6:
        return math.atan2(e, n), pitch
    zn, ze = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x)  # third column: the camera's z axis
    sign = -1.0 if pitch < 0 else 1.0
    return math.atan2(sign * ze, sign * zn), pitch


# ---------------------------------------------------------------- messages

def _cap_flags(limits: GimbalLimits) -> int:
    if limits.fixed:
        return int(ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL)
    return int(ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL | ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
            | ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK | ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
            | ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW | ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
            | ml.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_INFINITE_YAW
            | ml.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME
            | ml.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL)


def _ms(t_s: float) -> int:
    return int(round(t_s * 1000.0)) & 0xFFFFFFFF


def manager_information(t_s: float, limits: GimbalLimits, device_id: int = GIMBAL_COMPID) -> Any:
    """GIMBAL_MANAGER_INFORMATION (280): capabilities and limits of the gimbal ``device_id``."""
    return ml.MAVLink_gimbal_manager_information_message(
        _ms(t_s), _cap_flags(limits), device_id, 0.0, 0.0, limits.pitch_min, limits.pitch_max,
        limits.yaw_min, limits.yaw_max)


def manager_status(t_s: float, flags: int, primary: tuple[int, int], secondary: tuple[int, int],
                   device_id: int = GIMBAL_COMPID) -> Any:
    """GIMBAL_MANAGER_STATUS (281): the manager flags in use and who is in control."""
    return ml.MAVLink_gimbal_manager_status_message(_ms(t_s), flags, device_id, primary[0], primary[1],
                                                    secondary[0], secondary[1])


def device_information(t_s: float, limits: GimbalLimits, uid: int) -> Any:
    """GIMBAL_DEVICE_INFORMATION (283), as the gimbal device component sends it (device id 0)."""
    caps = _cap_flags(limits)
    return ml.MAVLink_gimbal_device_information_message(
        _ms(t_s), b"cotrack", b"sim fixed nadir" if limits.fixed else b"sim pointable", b"", 0, 0, uid,
        caps & 0xFFFF, 0, 0.0, 0.0, limits.pitch_min, limits.pitch_max, limits.yaw_min, limits.yaw_max, 0, caps)


def device_attitude_status(t_s: float, yaw: float, pitch: float, *, flags: int, pitch_rate: float = math.nan,
                           yaw_rate: float = math.nan, vehicle_yaw: float = math.nan,
                           vehicle_yaw_rate: float = math.nan) -> Any:
    """GIMBAL_DEVICE_ATTITUDE_STATUS (285): the earth-frame attitude, broadcast, device id 0.

    ``flags`` should hold ``GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME`` (the quaternion is
    earth-frame); the angular velocity is (NaN roll, pitch rate, yaw rate) rad/s; ``delta_yaw``
    is the vehicle's heading (earth = vehicle yaw + body-frame yaw).
    """
    return ml.MAVLink_gimbal_device_attitude_status_message(
        0, 0, _ms(t_s), flags, list(pointing_quaternion(yaw, pitch)), math.nan, pitch_rate, yaw_rate, 0,
        vehicle_yaw, vehicle_yaw_rate, 0)


def device_heartbeat() -> Any:
    """The gimbal device's HEARTBEAT (MAV_TYPE_GIMBAL, no autopilot, active)."""
    return ml.MAVLink_heartbeat_message(ml.MAV_TYPE_GIMBAL, ml.MAV_AUTOPILOT_INVALID, 0, 0, ml.MAV_STATE_ACTIVE, 3)


# ---------------------------------------------------------------- requests

def _finite_or_none(value: float, what: str) -> float | None:
    """NaN -> None (not commanded); +-inf refused."""
    v = float(value)
    if math.isnan(v):
        return None
    if not math.isfinite(v):
        raise GimbalRequestError(f"{what} {v} is not finite")
    return v


def _check_device(device_id: float) -> None:
    if not math.isfinite(float(device_id)) or int(device_id) not in (0, GIMBAL_COMPID):
        raise GimbalRequestError(f"gimbal device {device_id!r}: this manager has device {GIMBAL_COMPID} only")


def _yaw_earth(flags: int) -> bool:
    """Earth-frame yaw per the manager flags (the newer frame flags first, else YAW_LOCK)."""
    if flags & ml.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME:
        return True
    if flags & ml.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK)


def _int_param(value: float, what: str) -> int:
    v = float(value)
    if not math.isfinite(v) or v != int(v) or v < 0:
        raise GimbalRequestError(f"{what} {value!r} is not a non-negative integer")
    return int(v)


def parse_pitchyaw(msg: Any) -> PointAngles | Neutral | None:
    """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (1000), COMMAND_LONG (flags param5, device param7) or COMMAND_INT (x, z).

    With ``GIMBAL_MANAGER_FLAGS_NEUTRAL`` (or RETRACT) set: :class:`Neutral`. Every angle and
    rate NaN (nothing to do): None.
    """
    if msg.get_type() == "COMMAND_INT":
        flags, device = int(msg.x), float(msg.z)
    else:
        flags, device = _int_param(msg.param5, "gimbal manager flags"), float(msg.param7)
    _check_device(device)
    if flags & (ml.GIMBAL_MANAGER_FLAGS_NEUTRAL | ml.GIMBAL_MANAGER_FLAGS_RETRACT):
        return Neutral()
    pitch = _finite_or_none(msg.param1, "pitch")
    yaw = _finite_or_none(msg.param2, "yaw")
    rates = _rad_or_none(msg.param3, "pitch rate"), _rad_or_none(msg.param4, "yaw rate")
    if pitch is None and yaw is None and rates == (None, None):
        return None
    return PointAngles(None if pitch is None else math.radians(pitch), None if yaw is None else math.radians(yaw),
                       rates[0], rates[1], _yaw_earth(flags))


def _rad_or_none(value: float, what: str) -> float | None:
    v = _finite_or_none(value, what)
    return None if v is None else math.radians(v)


def _check_latlon(lat: float, lon: float) -> None:
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
        raise GimbalRequestError(f"location ({lat}, {lon}) is not a latitude and longitude")


def parse_roi_location(msg: Any) -> PointLocation:
    """MAV_CMD_DO_SET_ROI_LOCATION (195): device param1; COMMAND_INT x/y degE7, z m in its frame.

    As COMMAND_LONG (param5/6 degrees, param7 m) the altitude is above home, as ArduPilot
    reads a COMMAND_LONG location (``MAV_FRAME_GLOBAL_RELATIVE_ALT``).
    """
    _check_device(float(msg.param1))
    if msg.get_type() == "COMMAND_INT":
        ref = _LOCATION_FRAMES.get(int(msg.frame))
        if ref is None:
            raise GimbalRequestError(f"frame {int(msg.frame)} is not a global frame")
        lat, lon, alt = int(msg.x) * 1e-7, int(msg.y) * 1e-7, float(msg.z)
    else:
        ref = _ALT_ABOVE_GROUND
        lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
    _check_latlon(lat, lon)
    if not math.isfinite(alt):
        raise GimbalRequestError(f"altitude {alt} is not finite")
    return PointLocation(lat, lon, alt, ref)


def parse_roi_none(msg: Any) -> Neutral:
    """MAV_CMD_DO_SET_ROI_NONE (197): device param1."""
    _check_device(float(msg.param1))
    return Neutral()


def parse_mount_control(msg: Any) -> PointAngles | PointLocation | Neutral:
    """MAV_CMD_DO_MOUNT_CONTROL (205), what MAVProxy's ``gimbal angle`` / ``gimbal roi`` send.

    Mode param7: MAVLINK_TARGETING -> angles (pitch param1, yaw param3 deg, from the vehicle's
    heading, as ArduPilot's mount reads them; roll param2 must be 0), GPS_POINT -> location
    (param5/6 degE7, param4 m above home), NEUTRAL / RETRACT -> neutral; other modes (RC
    targeting, system tracking, home, waypoints) raise DENIED.
    """
    mode = _int_param(msg.param7, "mount mode")
    if mode in (ml.MAV_MOUNT_MODE_NEUTRAL, ml.MAV_MOUNT_MODE_RETRACT):
        return Neutral()
    if mode == ml.MAV_MOUNT_MODE_MAVLINK_TARGETING:
        roll = _finite_or_none(msg.param2, "roll")
        if roll not in (None, 0.0):
            raise GimbalRequestError("the gimbal is stabilised in roll: roll must be 0")
        pitch, yaw = _finite_or_none(msg.param1, "pitch"), _finite_or_none(msg.param3, "yaw")
        return PointAngles(None if pitch is None else math.radians(pitch), None if yaw is None else math.radians(yaw))
    if mode == ml.MAV_MOUNT_MODE_GPS_POINT:
        lat, lon, alt = float(msg.param5) * 1e-7, float(msg.param6) * 1e-7, float(msg.param4)
        _check_latlon(lat, lon)
        if not math.isfinite(alt):
            raise GimbalRequestError(f"altitude {alt} is not finite")
        return PointLocation(lat, lon, alt, _ALT_ABOVE_GROUND)
    raise GimbalRequestError(f"mount mode {mode} is not supported by this gimbal")


def parse_mount_configure(msg: Any) -> Neutral | None:
    """MAV_CMD_DO_MOUNT_CONFIGURE (204), MAVProxy's ``gimbal mode``: NEUTRAL / RETRACT -> neutral.

    MAVLINK_TARGETING and GPS_POINT select how later commands are read, which needs no state
    here (each command carries its own target): None, accepted with no change. Other modes
    (RC targeting, system tracking, home, waypoints) raise DENIED.
    """
    mode = _int_param(msg.param1, "mount mode")
    if mode in (ml.MAV_MOUNT_MODE_NEUTRAL, ml.MAV_MOUNT_MODE_RETRACT):
        return Neutral()
    if mode in (ml.MAV_MOUNT_MODE_MAVLINK_TARGETING, ml.MAV_MOUNT_MODE_GPS_POINT):
        return None
    raise GimbalRequestError(f"mount mode {mode} is not supported by this gimbal")


def parse_configure(msg: Any, requester: tuple[int, int],
                    current: tuple[tuple[int, int], tuple[int, int]]) -> tuple[tuple[int, int], tuple[int, int]]:
    """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE (1001): the new (primary, secondary) (sysid, compid) in control.

    Per the spec: >= 0 that id (0 no one), -1 unchanged, -2 the requester itself, -3 no one if
    the requester is in control (else unchanged).
    """
    _check_device(float(msg.param7))
    out: list[tuple[int, int]] = []
    for (ps, pc), (cur_s, cur_c) in zip(((msg.param1, msg.param2), (msg.param3, msg.param4)), current, strict=True):
        ids = []
        for v in (ps, pc):
            f = float(v)
            if not math.isfinite(f) or f != int(f) or not -3 <= f <= 255:
                raise GimbalRequestError(f"control id {v!r} is not -3..255")
            ids.append(int(f))
        s, c = ids
        if s == -3 or c == -3:
            out.append((0, 0) if (cur_s, cur_c) == requester else (cur_s, cur_c))
            continue
        s = cur_s if s == -1 else requester[0] if s == -2 else s
        c = cur_c if c == -1 else requester[1] if c == -2 else c
        out.append((s, c))
    return out[0], out[1]


def parse_set_attitude(msg: Any) -> PointAngles | Neutral | None:
    """GIMBAL_MANAGER_SET_ATTITUDE (282): a quaternion (NaN: none) and/or angular rates (NaN: none).

    MAVSDK's streamed ``set_angles`` sends a quaternion (yaw from the vehicle unless YAW_LOCK /
    YAW_IN_EARTH_FRAME), MAVProxy's ``gimbal rate`` NaN and rates (rad/s; roll ignored). With
    neither: None (nothing to do).
    """
    _check_device(float(msg.gimbal_device_id))
    flags = int(msg.flags)
    if flags & (ml.GIMBAL_MANAGER_FLAGS_NEUTRAL | ml.GIMBAL_MANAGER_FLAGS_RETRACT):
        return Neutral()
    q = [float(c) for c in msg.q]
    pitch = yaw = None
    if not all(math.isnan(c) for c in q):
        yaw, pitch = quaternion_pointing(q)
    rates = [_finite_or_none(v, "angular velocity") for v in (msg.angular_velocity_y, msg.angular_velocity_z)]
    if pitch is None and rates == [None, None]:
        return None
    return PointAngles(pitch, yaw, rates[0], rates[1], _yaw_earth(flags))


def parse_set_pitchyaw(msg: Any) -> PointAngles | Neutral | None:
    """GIMBAL_MANAGER_SET_PITCHYAW (287): angles and/or rates in rad (NaN: none), frame per the flags."""
    _check_device(float(msg.gimbal_device_id))
    flags = int(msg.flags)
    if flags & (ml.GIMBAL_MANAGER_FLAGS_NEUTRAL | ml.GIMBAL_MANAGER_FLAGS_RETRACT):
        return Neutral()
    vals = [_finite_or_none(v, what) for v, what in ((msg.pitch, "pitch"), (msg.yaw, "yaw"),
                                                     (msg.pitch_rate, "pitch rate"), (msg.yaw_rate, "yaw rate"))]
    if vals == [None] * 4:
        return None
    return PointAngles(vals[0], vals[1], vals[2], vals[3], _yaw_earth(flags))


def check_limits(req: PointAngles, limits: GimbalLimits) -> None:
    """Refuse (DENIED) a pitch outside the limits, or a yaw outside them on a gimbal without a yaw axis."""
    if req.pitch is not None and not (limits.pitch_min - ANGLE_TOL_RAD <= req.pitch <= limits.pitch_max + ANGLE_TOL_RAD):
        raise GimbalRequestError(f"pitch {math.degrees(req.pitch):.2f} deg is outside "
                                 f"{math.degrees(limits.pitch_min):.1f}..{math.degrees(limits.pitch_max):.1f} deg")
    if req.yaw is not None and limits.yaw_max - limits.yaw_min < 2 * math.pi - ANGLE_TOL_RAD:
        y = float(np.remainder(req.yaw + math.pi, 2 * math.pi) - math.pi)
        if not limits.yaw_min - ANGLE_TOL_RAD <= y <= limits.yaw_max + ANGLE_TOL_RAD:
            raise GimbalRequestError(f"yaw {math.degrees(req.yaw):.2f} deg is outside "
                                     f"{math.degrees(limits.yaw_min):.1f}..{math.degrees(limits.yaw_max):.1f} deg")
    if limits.fixed and any(r not in (None, 0.0) for r in (req.pitch_rate, req.yaw_rate)):
        raise GimbalRequestError("a fixed gimbal does not turn")
