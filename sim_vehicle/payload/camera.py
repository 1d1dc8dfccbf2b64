"""A vehicle's camera as its own MAVLink component (sans-IO): identity, commands, reports.

One implementation for every vehicle the simulator gives a camera: its own simulated planes
(:class:`sim_vehicle.fleet.SimFleet`) and the external autopilots it bridges
(:mod:`sim_vehicle.bridge.autopilot`). The world (:class:`sim_vehicle.world.World`) decides what the
camera sees and draws the measurement noise; this component only speaks for it
(``docs/interop.md`` §5):

- identity: the vehicle's system id, component ``MAV_COMP_ID_CAMERA`` (100), ``HEARTBEAT``
  with ``MAV_TYPE_CAMERA`` / ``MAV_AUTOPILOT_INVALID`` every :data:`HEARTBEAT_PERIOD_S` of sim
  time;
- commands addressed to it (``target_component`` 100) or broadcast (0), as ``COMMAND_LONG``
  or ``COMMAND_INT``, each answered by one ``COMMAND_ACK`` then the message asked for:
  ``MAV_CMD_REQUEST_MESSAGE`` of ``CAMERA_INFORMATION``, ``HEARTBEAT`` or ``MESSAGE_INTERVAL``,
  the older ``MAV_CMD_REQUEST_CAMERA_INFORMATION``, and ``MAV_CMD_SET_MESSAGE_INTERVAL`` /
  ``MAV_CMD_GET_MESSAGE_INTERVAL`` of ``CAMERA_TRACKING_GEO_STATUS`` (the heartbeat's rate is
  fixed: DENIED). A command addressed to it that it does not know is answered UNSUPPORTED; a
  broadcast one is left to the other components;
- ``CAMERA_TRACKING_GEO_STATUS`` (276), built by :func:`tracking_geo_status`, only while the
  target is in view. The stream runs **from the start** at the scenario's ``[sensor]
  report_rate_hz`` (2 Hz), its first report ``phase`` of an interval after t = 0 (the phase
  the simulated autopilot's own report stream has, so both are due in the same ticks and one
  noise draw serves both); a ground station changes it with ``SET_MESSAGE_INTERVAL`` to
  component 100 (interval 0 = that default rate, -1 = off);
- ``CAMERA_INFORMATION`` carries the cone's half angle θ in the standard fields: a square
  sensor of side ``2 f tan θ`` behind a lens of focal length ``f`` = :data:`FOCAL_LENGTH_MM`,
  so ``θ = atan(sensor_size_h / (2 focal_length))`` (:func:`half_angle_rad`), horizontally and
  vertically; the cone is the circle inscribed in the square image. On a pointable gimbal its
  ``gimbal_device_id`` is the gimbal device's component id (154) and its model "sim pointable
  cone"; on the nadir camera 0 and "sim nadir cone", as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.detection import Detection

__all__ = [
    "CAMERA_COMPID",
    "FOCAL_LENGTH_MM",
    "HEARTBEAT_PERIOD_S",
    "RESOLUTION_PX",
    "CameraComponent",
    "CameraCounters",
    "half_angle_rad",
    "sensor_size_mm",
    "tracking_geo_status",
]

#: The camera's component id (MAV_COMP_ID_CAMERA).
CAMERA_COMPID = ml.MAV_COMP_ID_CAMERA
#: Sim seconds between the camera's heartbeats.
HEARTBEAT_PERIOD_S = 1.0
#: Focal length written into CAMERA_INFORMATION, mm; the sensor size follows from the half angle.
FOCAL_LENGTH_MM = 10.0
#: Image width and height written into CAMERA_INFORMATION, pixels (a square image).
RESOLUTION_PX = 1000
MSG_CAMERA_INFORMATION = ml.MAVLINK_MSG_ID_CAMERA_INFORMATION
MSG_TRACKING = ml.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS
MSG_HEARTBEAT = ml.MAVLINK_MSG_ID_HEARTBEAT
MSG_MESSAGE_INTERVAL = ml.MAVLINK_MSG_ID_MESSAGE_INTERVAL
_FLAGS = ml.CAMERA_CAP_FLAGS_HAS_TRACKING_GEO_STATUS


def sensor_size_mm(half_angle: float, focal_length_mm: float = FOCAL_LENGTH_MM) -> float:
    """Side of the square sensor, mm, whose image spans ``half_angle`` (rad) either side of the axis."""
    return 2.0 * focal_length_mm * math.tan(half_angle)


def half_angle_rad(focal_length_mm: float, sensor_mm: float) -> float:
    """The half angle of view, rad, of a sensor side ``sensor_mm`` behind focal length ``focal_length_mm``."""
    return math.atan(sensor_mm / (2.0 * focal_length_mm))


def tracking_geo_status(det: Detection, origin: GeoOrigin, camera_device_id: int) -> Any:
    """CAMERA_TRACKING_GEO_STATUS (276) for one detection (``docs/interop.md`` §5).

    Status ACTIVE, the noisy target position (degE7, altitude AMSL: the target is on the flat
    world's ground, the origin's altitude) and velocity, the claimed accuracies, the slant range
    and the course over ground (rad, 0 = north, clockwise; its accuracy unknown, NaN).

    Args:
        det: the world's detection (local ENU frame).
        origin: the geodetic origin of the local frame.
        camera_device_id: 0 from a MAVLink camera component, 1 from the autopilot (MAVLink's rule).
    """
    lat, lon, _ = origin.enu_to_geodetic(det.position[0], det.position[1], 0.0)
    ve, vn = float(det.velocity[0]), float(det.velocity[1])
    return ml.MAVLink_camera_tracking_geo_status_message(
        tracking_status=ml.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, lat=int(round(float(lat) * 1e7)),
        lon=int(round(float(lon) * 1e7)), alt=float(origin.alt_m), h_acc=det.h_acc_m, v_acc=det.h_acc_m,
        vel_n=vn, vel_e=ve, vel_d=0.0, vel_acc=det.vel_acc_mps, dist=det.distance_m,
        hdg=math.atan2(ve, vn) % (2 * math.pi), hdg_acc=math.nan, camera_device_id=camera_device_id,
    )


@dataclass
class CameraCounters:
    """What the camera component was asked and answered (the ``stats`` line's ``camera_*`` keys)."""

    commands: int = 0
    commands_unsupported: int = 0
    reports: int = 0

    def as_dict(self) -> dict[str, int]:
        """Every counter, prefixed ``camera_`` for the ``stats`` line."""
        return {f"camera_{f.name}": getattr(self, f.name) for f in fields(self)}


class CameraComponent:
    """The camera component of system ``sysid`` (see the module docstring).

    Args:
        sysid: the vehicle's system id (the camera shares it).
        tan_half_angle: returns tan of the cone's half angle now (the simulated vehicle's
            ``CAM_FOV_HALF_DEG`` may change it).
        default_rate_hz: the report rate a ``SET_MESSAGE_INTERVAL`` with interval 0 selects
            (the scenario's ``report_rate_hz``).
        phase: fraction (0..1) of the heartbeat period before the first heartbeat and of the
            report interval before the first report, so a fleet's cameras do not all speak in
            the same tick.
        gimbal_device_id: the component id of the pointable gimbal the camera sits on (0: none,
            the nadir camera).
    """

    def __init__(self, sysid: int, tan_half_angle: Callable[[], float], default_rate_hz: float,
                 *, phase: float = 0.0, gimbal_device_id: int = 0) -> None:
        if not default_rate_hz > 0:
            raise ValueError(f"default_rate_hz must be > 0, got {default_rate_hz!r}")
        self.sysid = sysid
        self.gimbal_device_id = int(gimbal_device_id)
        self._tan_half_angle = tan_half_angle
        self.default_interval_s = 1.0 / default_rate_hz
        #: Seconds between tracking reports; 0 = not streaming.
        self.report_interval_s = self.default_interval_s
        self._next_report_s = (phase % 1.0) * self.default_interval_s
        self._next_heartbeat_s = (phase % 1.0) * HEARTBEAT_PERIOD_S
        self.counters = CameraCounters()
        self._commands: dict[int, Callable[[Any, float], tuple[int, list[Any]] | None]] = {
            ml.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            ml.MAV_CMD_REQUEST_CAMERA_INFORMATION: lambda msg, t: (ml.MAV_RESULT_ACCEPTED, [self.information(t)]),
            ml.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_interval,
            ml.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
        }

    # ---------------------------------------------------------------- messages

    def heartbeat(self) -> Any:
        """The camera's HEARTBEAT (a camera, no autopilot, active)."""
        return ml.MAVLink_heartbeat_message(ml.MAV_TYPE_CAMERA, ml.MAV_AUTOPILOT_INVALID, 0, 0,
                                            ml.MAV_STATE_ACTIVE, 3)

    def information(self, t_s: float) -> Any:
        """CAMERA_INFORMATION with the cone's half angle in focal length and sensor size."""
        sensor = sensor_size_mm(math.atan(self._tan_half_angle()))
        model = b"sim pointable cone" if self.gimbal_device_id else b"sim nadir cone"
        return ml.MAVLink_camera_information_message(
            time_boot_ms=int(round(t_s * 1000.0)), vendor_name=list(b"cotrack".ljust(32, b"\x00")),
            model_name=list(model.ljust(32, b"\x00")), firmware_version=0,
            focal_length=FOCAL_LENGTH_MM, sensor_size_h=sensor, sensor_size_v=sensor,
            resolution_h=RESOLUTION_PX, resolution_v=RESOLUTION_PX, lens_id=0, flags=_FLAGS,
            cam_definition_version=0, cam_definition_uri=b"", gimbal_device_id=self.gimbal_device_id,
            camera_device_id=0)

    def report(self, det: Detection, origin: GeoOrigin) -> Any:
        """CAMERA_TRACKING_GEO_STATUS for one detection, as this component sends it."""
        self.counters.reports += 1
        return tracking_geo_status(det, origin, camera_device_id=0)

    def message_interval(self, msg_id: int) -> Any:
        """MESSAGE_INTERVAL for ``msg_id``: its interval in us, -1 not streamed, 0 not available."""
        if msg_id == MSG_TRACKING:
            us = int(round(self.report_interval_s * 1e6)) if self.report_interval_s > 0 else -1
        elif msg_id == MSG_HEARTBEAT:
            us = int(round(HEARTBEAT_PERIOD_S * 1e6))
        else:
            us = 0
        return ml.MAVLink_message_interval_message(msg_id, us)

    # ---------------------------------------------------------------- schedules

    def heartbeat_due(self, t_s: float) -> bool:
        """True when a heartbeat is due at sim time ``t_s`` (advances the schedule, no bursts)."""
        if t_s + 1e-9 < self._next_heartbeat_s:
            return False
        self._next_heartbeat_s += HEARTBEAT_PERIOD_S
        if self._next_heartbeat_s <= t_s:
            self._next_heartbeat_s = t_s + HEARTBEAT_PERIOD_S
        return True

    def report_due(self, t_s: float) -> bool:
        """True when a tracking report is due at ``t_s`` (sent only if the target is in view)."""
        if self.report_interval_s <= 0 or t_s + 1e-9 < self._next_report_s:
            return False
        self._next_report_s += self.report_interval_s
        if self._next_report_s <= t_s:
            self._next_report_s = t_s + self.report_interval_s
        return True

    # ---------------------------------------------------------------- commands

    def addressed(self, msg: Any) -> bool:
        """True when ``msg`` is for this component (its target is us, or a broadcast)."""
        return (getattr(msg, "target_system", 0) in (0, self.sysid)
                and getattr(msg, "target_component", 0) in (0, CAMERA_COMPID))

    def handle(self, msg: Any, t_s: float) -> list[Any]:
        """The replies to ``msg`` (a ``COMMAND_ACK`` and what was asked for); [] if not ours."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT") or not self.addressed(msg):
            return []
        broadcast = getattr(msg, "target_component", 0) == 0
        handler = self._commands.get(int(msg.command))
        answer = None if handler is None else handler(msg, t_s)
        if answer is None:  # not a command of ours
            if broadcast:
                return []
            self.counters.commands += 1
            self.counters.commands_unsupported += 1
            answer = (ml.MAV_RESULT_UNSUPPORTED, [])
        else:
            self.counters.commands += 1
        result, extra = answer
        ack = ml.MAVLink_command_ack_message(int(msg.command), result, 0, 0, msg.get_srcSystem(),
                                             msg.get_srcComponent())
        return [ack, *extra]

    def _request_message(self, msg: Any, t_s: float) -> tuple[int, list[Any]] | None:
        mid = int(msg.param1)
        if mid == MSG_CAMERA_INFORMATION:
            return ml.MAV_RESULT_ACCEPTED, [self.information(t_s)]
        if mid == MSG_HEARTBEAT:
            return ml.MAV_RESULT_ACCEPTED, [self.heartbeat()]
        if mid == MSG_MESSAGE_INTERVAL:  # of the message in param2
            return ml.MAV_RESULT_ACCEPTED, [self.message_interval(int(msg.param2))]
        return None

    def _set_interval(self, msg: Any, t_s: float) -> tuple[int, list[Any]] | None:
        mid, interval_us = int(msg.param1), float(msg.param2)
        if mid == MSG_HEARTBEAT:
            return ml.MAV_RESULT_DENIED, []  # the heartbeat is link health, not negotiable
        if mid != MSG_TRACKING:
            return None
        if not math.isfinite(interval_us):
            return ml.MAV_RESULT_DENIED, []
        if interval_us == 0:
            self.report_interval_s = self.default_interval_s
        elif interval_us < 0:
            self.report_interval_s = 0.0
        else:
            self.report_interval_s = interval_us * 1e-6
        self._next_report_s = t_s if self.report_interval_s > 0 else math.inf
        return ml.MAV_RESULT_ACCEPTED, []

    def _get_interval(self, msg: Any, t_s: float) -> tuple[int, list[Any]] | None:
        mid = int(msg.param1)
        if mid not in (MSG_TRACKING, MSG_HEARTBEAT) and getattr(msg, "target_component", 0) == 0:
            return None  # a broadcast question about a message the autopilot may have
        return ml.MAV_RESULT_ACCEPTED, [self.message_interval(mid)]
