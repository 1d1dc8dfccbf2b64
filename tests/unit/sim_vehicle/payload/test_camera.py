"""sim_vehicle.payload.camera: the camera component's identity, answers, schedules and reports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.payload.camera import (
    CAMERA_COMPID,
    FOCAL_LENGTH_MM,
    CameraComponent,
    half_angle_rad,
    sensor_size_mm,
    tracking_geo_status,
)
from sim_vehicle.world import Detection

GCS = MavlinkCodec(255, 190)
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def command(cmd: int, *params: float, component: int = CAMERA_COMPID, system: int = 2,
            as_int: bool = False):
    """A COMMAND_LONG (or COMMAND_INT) from the ground station, decoded as the component gets it."""
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    if as_int:
        msg = mavlink.MAVLink_command_int_message(system, component, 0, cmd, 0, 0, *p[:4], 0, 0, 0.0)
    else:
        msg = mavlink.MAVLink_command_long_message(system, component, cmd, 0, *p)
    (decoded,) = GCS.parse(GCS.encode(msg))
    return decoded


def camera(half_angle_deg: float = 45.0) -> CameraComponent:
    return CameraComponent(2, lambda: math.tan(math.radians(half_angle_deg)), 2.0)


@pytest.mark.parametrize("deg", [10.0, 30.0, 45.0, 60.0, 80.0])
def test_fov_mapping_round_trips_through_the_float32_fields(deg) -> None:
    cam = camera(deg)
    (ack, info) = cam.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION), 3.0)
    assert ack.get_type() == "COMMAND_ACK" and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    (info,) = GCS.parse(MavlinkCodec(2, 100).encode(info))  # through the wire: float32 fields
    assert info.focal_length == FOCAL_LENGTH_MM and info.sensor_size_h == info.sensor_size_v
    assert info.resolution_h == info.resolution_v > 0 and info.time_boot_ms == 3000
    assert info.flags & mavlink.CAMERA_CAP_FLAGS_HAS_TRACKING_GEO_STATUS
    assert math.degrees(half_angle_rad(info.focal_length, info.sensor_size_h)) == pytest.approx(deg, abs=1e-5)
    assert sensor_size_mm(math.radians(45.0)) == pytest.approx(2 * FOCAL_LENGTH_MM)


def test_heartbeat_is_a_camera_at_one_hertz_of_sim_time() -> None:
    cam = CameraComponent(2, lambda: 1.0, 2.0, phase=0.25)
    hb = cam.heartbeat()
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID)
    due = [t for t in np.arange(0.0, 10.0, 0.02) if cam.heartbeat_due(float(t))]
    assert len(due) == 10 and due[0] == pytest.approx(0.26, abs=0.011)
    assert np.diff(due) == pytest.approx(1.0, abs=0.021)


def test_tracking_stream_runs_at_the_default_rate_and_follows_set_and_get_message_interval() -> None:
    cam = CameraComponent(2, lambda: 1.0, 2.0, phase=0.4)
    mid = mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS
    due = [t * 0.02 for t in range(500) if cam.report_due(t * 0.02)]
    assert len(due) == 20 and due[0] == pytest.approx(0.2)  # 2 Hz from the start, in phase
    ack, iv = cam.handle(command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid), 10.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and (iv.message_id, iv.interval_us) == (mid, 500000)
    (ack,) = cam.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 200000, as_int=True), 10.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    due = [t for t in range(500, 1000) if cam.report_due(t * 0.02)]
    assert len(due) == 50  # 5 Hz over 10 s
    (ack,) = cam.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, -1), 20.0)
    assert not any(cam.report_due(20.0 + t * 0.02) for t in range(100))
    assert cam.handle(command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid), 22.0)[1].interval_us == -1
    (ack,) = cam.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0), 22.0)  # the default: 2 Hz
    assert cam.handle(command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid), 22.0)[1].interval_us == 500000
    (ack,) = cam.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100000), 20.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED  # the heartbeat rate is not negotiable
    (ack,) = cam.handle(command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, math.nan), 20.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_unknown_commands_addressed_to_it_are_unsupported_broadcast_ones_left_alone() -> None:
    cam = camera()
    (ack,) = cam.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 1.0)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert cam.handle(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, component=0), 1.0) == []
    assert cam.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148, component=0), 1.0) == []
    # broadcast questions it can answer are answered; other components and systems are not ours
    assert len(cam.handle(command(mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1, component=0), 1.0)) == 2
    assert cam.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 259, component=1), 1.0) == []
    assert cam.handle(command(mavlink.MAV_CMD_REQUEST_MESSAGE, 259, system=3), 1.0) == []
    assert cam.counters.as_dict() == {"camera_commands": 2, "camera_commands_unsupported": 1, "camera_reports": 0}


def test_tracking_report_geolocates_the_detection() -> None:
    e, n = 300.0, -200.0
    det = Detection(0, 5.0, np.array([e, n]), np.array([3.0, 4.0]), 5.0, 1.0, 250.0)
    msg = camera().report(det, ORIGIN)
    lat, lon, _ = ORIGIN.enu_to_geodetic(e, n, 0.0)
    assert (msg.lat, msg.lon) == (round(float(lat) * 1e7), round(float(lon) * 1e7))
    assert msg.alt == ORIGIN.alt_m and msg.tracking_status == mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE
    assert (msg.vel_n, msg.vel_e, msg.dist, msg.h_acc) == (4.0, 3.0, 250.0, 5.0)
    assert msg.hdg == pytest.approx(math.atan2(3.0, 4.0)) and msg.camera_device_id == 0
    legacy = tracking_geo_status(det, ORIGIN, camera_device_id=1)
    assert legacy.camera_device_id == 1 and (legacy.lat, legacy.lon, legacy.dist) == (msg.lat, msg.lon, msg.dist)
