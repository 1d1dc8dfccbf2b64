"""A vehicle's camera as the ground station learns it: its own MAVLink component (pure).

The camera is component ``MAV_COMP_ID_CAMERA`` (100) of the vehicle's system. Its field of view
comes from its ``CAMERA_INFORMATION`` (asked with ``MAV_CMD_REQUEST_MESSAGE`` addressed to it),
not from an autopilot parameter: the half angle of the cone is
``atan(sensor_size_h / (2 focal_length))`` (both mm), as cotrack's simulator encodes it
(``docs/interop.md``). :class:`CameraInfo` is what the summary shows of it.

``CAMERA_TRACKING_GEO_STATUS`` is accepted from the camera component only: cotrack's simulator
can still send a copy of each fix from the autopilot (``sim-vehicle --legacy-camera-report on``),
and fusing both would count every measurement twice.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from protocol.mavlink_codec import mavlink

__all__ = ["FIX_COMPONENTS", "CameraInfo", "half_angle_rad", "request_information"]

#: Components whose CAMERA_TRACKING_GEO_STATUS is a fix: the camera only.
FIX_COMPONENTS = (mavlink.MAV_COMP_ID_CAMERA,)


def half_angle_rad(msg: Any) -> float | None:
    """The cone's half angle (rad) from a CAMERA_INFORMATION; None when its optics are unusable.

    ``atan(sensor_size_h / (2 focal_length))``; a focal length or sensor size that is missing
    (0, NaN), negative or gives 90 degrees or more is not a field of view.
    """
    f = float(getattr(msg, "focal_length", math.nan))
    w = float(getattr(msg, "sensor_size_h", math.nan))
    if not (math.isfinite(f) and math.isfinite(w) and f > 0 and w > 0):
        return None
    theta = math.atan(w / (2.0 * f))
    return theta if 0.0 < theta < math.radians(89.9) else None


def request_information(sysid: int, compid: int) -> Any:
    """MAV_CMD_REQUEST_MESSAGE(CAMERA_INFORMATION) as COMMAND_LONG to ``(sysid, compid)``."""
    return mavlink.MAVLink_command_long_message(
        sysid, compid, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        float(mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION), 0, 0, 0, 0, 0, 0)


@dataclass(frozen=True)
class CameraInfo:
    """What the bring-up learnt of a vehicle's camera (the summary's ``camera`` entry).

    Attributes:
        component: the camera component that answered (None: none did).
        half_angle_deg: the half angle planned with, degrees.
        source: ``CAMERA_INFORMATION``, or ``none`` (no camera component: planned with the map's
            nominal camera, no fix expected from the camera component).
        focal_length_mm, sensor_size_h_mm: the optics reported (None without an answer).
        detail: why there is no camera (unanswered, unusable optics), empty otherwise.
    """

    component: int | None
    half_angle_deg: float
    source: str
    focal_length_mm: float | None = None
    sensor_size_h_mm: float | None = None
    detail: str = ""

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of the fields."""
        return asdict(self)
