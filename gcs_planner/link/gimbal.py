"""A vehicle's gimbal as the ground station points it and sees it: MAVLink gimbal protocol v2 (pure).

[ours] The planner plans for a pointable gimbal as if it looked at the predicted target, and
each decision carries the region of interest that makes it so (``Decision.gimbal_roi``,
:mod:`gcs_planner.planning.gimbal`). :class:`GimbalAim` sends it to the vehicle's gimbal
manager (the autopilot, component 1, which drives the gimbal device, component 154):

- ``MAV_CMD_DO_SET_ROI_LOCATION`` as ``COMMAND_INT`` in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``
  (lat/lon degE7 from the map's origin, z the height above the ground), gimbal device 0 (all),
  when the aim moved more than ``move_m`` since the last one sent, and at least every
  ``resend_s`` (a command lost on the radio is repaired within a second), never faster than
  ``min_interval_s``;
- ``MAV_CMD_DO_SET_ROI_NONE`` (``COMMAND_LONG``) once when the decision has no aim for it
  (the gimbal's neutral, straight down).

Nothing is sent for a decision without regions of interest (a nadir fleet): every nadir run
is unchanged on the wire. What the vehicle answers is read back (:meth:`GimbalAim.on_message`):

- ``GIMBAL_DEVICE_ATTITUDE_STATUS``: the camera's actual earth-frame pointing
  (:func:`protocol.gimbal.quaternion_pointing`; a yaw in the vehicle frame, flag
  ``GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME``, is turned to the earth frame with the
  vehicle's reported heading) on the vehicle's track (``cam_yaw_rad``, ``cam_pitch_rad``),
  for the viewers (Rerun frusta) and the summary;
- ``GIMBAL_MANAGER_INFORMATION`` (asked once with ``MAV_CMD_REQUEST_MESSAGE`` when the first
  aim is sent): its pitch limits. A gimbal whose pitch can leave straight down is pointable,
  with a largest tilt of ``pitch_max + 90 deg``; a fixed gimbal (both limits -90 deg) is a
  nadir camera, and the planner plans it so from then on;
- the ``COMMAND_ACK`` of each region of interest: accepted or refused (counted).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.fleet.vehicle_track import VehicleTrack
from protocol.frames import GeoOrigin, deg_e7
from protocol.gimbal import GimbalRequestError, quaternion_pointing
from protocol.mavlink_codec import mavlink

__all__ = ["GIMBAL_MESSAGES", "ROI_COMMANDS", "GimbalAim", "GimbalConfig", "roi_location", "roi_none"]

#: The gimbal messages :meth:`GimbalAim.on_message` reads.
GIMBAL_MESSAGES = ("GIMBAL_DEVICE_ATTITUDE_STATUS", "GIMBAL_MANAGER_INFORMATION")
#: The commands whose COMMAND_ACK it counts.
ROI_COMMANDS = (mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_DO_SET_ROI_NONE)
#: The gimbal manager: the autopilot component.
MANAGER_COMPID = 1
_NADIR_DEG = -90.0
_FIXED_TOL_RAD = math.radians(0.5)


@dataclass(frozen=True)
class GimbalConfig:
    """When a region of interest is sent again (see the module docstring).

    Attributes:
        move_m: send when the aim moved more than this since the last one sent, m.
        resend_s: send the same aim again after this long, s.
        min_interval_s: never two regions of interest closer in time than this, s.
        info_retry_s: ask GIMBAL_MANAGER_INFORMATION again after this long without it, s.
        info_requests: how many times it is asked at most.
    """

    move_m: float = 10.0
    resend_s: float = 1.0
    min_interval_s: float = 0.2
    info_retry_s: float = 5.0
    info_requests: int = 3


def roi_location(sysid: int, origin: GeoOrigin, xyz: Any) -> Any:
    """MAV_CMD_DO_SET_ROI_LOCATION (COMMAND_INT, GLOBAL_RELATIVE_ALT_INT) at ENU ``xyz`` (z above the ground)."""
    e, n, up = (float(v) for v in xyz)
    lat, lon, _ = origin.enu_to_geodetic(e, n, 0.0)
    return mavlink.MAVLink_command_int_message(
        sysid, MANAGER_COMPID, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_SET_ROI_LOCATION,
        0, 0, 0.0, 0.0, 0.0, 0.0, deg_e7(float(lat)), deg_e7(float(lon)), up)


def roi_none(sysid: int) -> Any:
    """MAV_CMD_DO_SET_ROI_NONE (COMMAND_LONG), every gimbal device of the vehicle."""
    return mavlink.MAVLink_command_long_message(sysid, MANAGER_COMPID, mavlink.MAV_CMD_DO_SET_ROI_NONE, 0,
                                                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _request_information(sysid: int) -> Any:
    return mavlink.MAVLink_command_long_message(
        sysid, MANAGER_COMPID, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        float(mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION), 0, 0, 0, 0, 0, 0)


class GimbalAim:
    """One vehicle's gimbal: the regions of interest sent, the pointing and limits reported.

    Args:
        send: sends one MAVLink message to the vehicle.
        origin: the map's geodetic origin (ENU -> lat/lon).
        config: when to send.
    """

    def __init__(self, send: Callable[[Any], None], origin: GeoOrigin, config: GimbalConfig | None = None) -> None:
        self._send = send
        self.origin = origin
        self.cfg = config or GimbalConfig()
        self._last_xyz: np.ndarray | None = None
        self._last_t: float = -math.inf
        self._neutral_sent = False
        self._info_asked: list[float] = []
        self.info_received = False
        self.roi_sent = 0
        self.none_sent = 0
        self.acks_accepted = 0
        self.acks_refused = 0
        self.attitude_reports = 0
        self.bad_reports = 0

    def point(self, sysid: int, roi: Any, now_s: float) -> bool:
        """Aim at ``roi`` ((3,) ENU m, or None / NaN: neutral) at sim time ``now_s``; True if sent.

        Raises:
            ValueError: a region of interest partly NaN or of the wrong shape.
        """
        xyz = None if roi is None else np.asarray(roi, dtype=np.float64).reshape(-1)
        if xyz is not None and (xyz.shape != (3,) or (np.isnan(xyz).any() and not np.isnan(xyz).all())):
            raise ValueError(f"gimbal region of interest must be 3 numbers or all NaN, got {roi!r}")
        if xyz is None or not np.all(np.isfinite(xyz)):
            if self._neutral_sent or self._last_xyz is None:
                return False  # never aimed, or already told: nothing to undo
            self._send(roi_none(sysid))
            self.none_sent += 1
            self._neutral_sent, self._last_xyz, self._last_t = True, None, now_s
            return True
        if now_s - self._last_t < self.cfg.min_interval_s:
            return False
        moved = self._last_xyz is None or float(np.hypot(*(xyz[:2] - self._last_xyz[:2]))) > self.cfg.move_m
        if not moved and now_s - self._last_t < self.cfg.resend_s:
            return False
        self._send(roi_location(sysid, self.origin, xyz))
        self.roi_sent += 1
        self._last_xyz, self._last_t, self._neutral_sent = xyz.copy(), now_s, False
        self._ask_information(sysid, now_s)
        return True

    def _ask_information(self, sysid: int, now_s: float) -> None:
        if len(self._info_asked) >= self.cfg.info_requests or self.info_received:
            return
        if self._info_asked and now_s - self._info_asked[-1] < self.cfg.info_retry_s:
            return
        self._info_asked.append(now_s)
        self._send(_request_information(sysid))

    def on_message(self, tr: VehicleTrack, msg: Any, now_s: float) -> None:
        """Read a gimbal message or an ROI command's COMMAND_ACK into ``tr`` (a bad one is counted)."""
        mtype = msg.get_type()
        if mtype == "COMMAND_ACK":
            if int(msg.result) == mavlink.MAV_RESULT_ACCEPTED:
                self.acks_accepted += 1
            else:
                self.acks_refused += 1
        elif mtype == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            try:
                yaw, pitch = quaternion_pointing(msg.q)
            except GimbalRequestError:
                self.bad_reports += 1
                return
            if int(msg.flags) & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
                yaw += tr.yaw_rad
            tr.cam_yaw_rad, tr.cam_pitch_rad = math.remainder(yaw, 2.0 * math.pi), pitch
            tr.cam_t_s = now_s
            self.attitude_reports += 1
        elif mtype == "GIMBAL_MANAGER_INFORMATION":
            lo, hi = float(msg.pitch_min), float(msg.pitch_max)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                self.bad_reports += 1
                return
            self.info_received = True
            tilt = hi - math.radians(_NADIR_DEG)
            if tilt <= _FIXED_TOL_RAD:
                tr.pointable, tr.max_tilt_rad = False, 0.0  # a fixed gimbal: the nadir camera
            else:
                tr.pointable, tr.max_tilt_rad = True, min(tilt, math.radians(89.0))
