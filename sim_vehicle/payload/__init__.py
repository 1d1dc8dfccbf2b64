"""A vehicle's payload as MAVLink components of its own: the camera (a gimbal joins it later)."""

from sim_vehicle.payload.camera import (
    CAMERA_COMPID,
    CameraComponent,
    CameraCounters,
    half_angle_rad,
    sensor_size_mm,
    tracking_geo_status,
)

__all__ = ["CAMERA_COMPID", "CameraComponent", "CameraCounters", "half_angle_rad", "sensor_size_mm",
           "tracking_geo_status"]
