"""The ground station's side of the gimbal protocol: regions of interest sent, pointing and limits read."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.vehicle_prediction import sensor_fields
from gcs_planner.fleet.vehicle_track import VehicleTrack
from gcs_planner.link.gimbal import GimbalAim, GimbalConfig, roi_location, roi_none
from protocol.frames import GeoOrigin
from protocol.gimbal import (
    Neutral,
    device_attitude_status,
    limits_for,
    manager_information,
    parse_roi_location,
    parse_roi_none,
)
from protocol.mavlink_codec import mavlink
from uavworld.map import load_map

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def test_the_region_of_interest_is_a_global_relative_location_the_manager_parses_back():
    msg = roi_location(3, ORIGIN, (420.0, -135.0, 0.5))
    assert msg.get_type() == "COMMAND_INT" and msg.command == mavlink.MAV_CMD_DO_SET_ROI_LOCATION
    assert (msg.target_system, msg.target_component) == (3, 1)
    assert msg.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    loc = parse_roi_location(msg)
    e, n, _ = ORIGIN.geodetic_to_enu(loc.lat_deg, loc.lon_deg, ORIGIN.alt_m)
    assert math.hypot(float(e) - 420.0, float(n) + 135.0) < 0.05  # degE7: about a centimetre
    assert loc.alt_m == pytest.approx(0.5)
    assert isinstance(parse_roi_none(roi_none(3)), Neutral)


def test_aims_are_sent_when_they_move_or_age_and_neutral_once():
    sent: list = []
    aim = GimbalAim(sent.append, ORIGIN, GimbalConfig(move_m=10.0, resend_s=1.0, min_interval_s=0.2))
    assert not aim.point(1, None, 0.0)  # never aimed: nothing to undo
    assert aim.point(1, [0.0, 0.0, 0.5], 0.0)
    kinds = [m.command for m in sent]
    assert kinds == [mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_REQUEST_MESSAGE]  # and the limits asked
    assert not aim.point(1, [5.0, 0.0, 0.5], 0.5)  # moved 5 m, 0.5 s later: kept
    assert not aim.point(1, [50.0, 0.0, 0.5], 0.1)  # moved far but too soon
    assert aim.point(1, [50.0, 0.0, 0.5], 0.6)  # moved far
    assert not aim.point(1, [52.0, 0.0, 0.5], 1.2)
    assert aim.point(1, [52.0, 0.0, 0.5], 1.7)  # aged: sent again (a lost command is repaired)
    assert aim.point(1, [math.nan] * 3, 1.8)  # no aim: neutral, once
    assert not aim.point(1, [math.nan] * 3, 3.0)
    assert sent[-1].command == mavlink.MAV_CMD_DO_SET_ROI_NONE
    assert (aim.roi_sent, aim.none_sent) == (3, 1)
    with pytest.raises(ValueError):
        aim.point(1, [1.0, math.nan, 0.5], 4.0)


def test_the_reported_pointing_and_limits_go_to_the_track():
    aim = GimbalAim(lambda m: None, ORIGIN)
    tr = VehicleTrack(2)
    tr.yaw_rad = 1.0
    earth = device_attitude_status(3.0, 0.4, -0.9, flags=mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
    aim.on_message(tr, earth, 10.0)
    assert tr.cam_yaw_rad == pytest.approx(0.4) and tr.cam_pitch_rad == pytest.approx(-0.9)
    body = device_attitude_status(3.0, 0.4, -0.9, flags=mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
    aim.on_message(tr, body, 10.5)
    assert tr.cam_yaw_rad == pytest.approx(1.4)  # turned to the earth frame with the vehicle's heading
    bad = device_attitude_status(3.0, 0.4, -0.9, flags=0)
    bad.q = [2.0, 0.0, 0.0, 0.0]
    aim.on_message(tr, bad, 11.0)
    assert aim.bad_reports == 1 and aim.attitude_reports == 2
    aim.on_message(tr, manager_information(3.0, limits_for(True, math.radians(60.0))), 11.0)
    assert tr.pointable and tr.max_tilt_rad == pytest.approx(math.radians(60.0))
    aim.on_message(tr, manager_information(3.0, limits_for(False, 0.0)), 11.0)
    assert not tr.pointable and aim.info_received  # a fixed gimbal: the nadir camera


def test_a_pointable_map_makes_pointable_tracks_and_observations():
    city = load_map("downtown-pointable")
    fleet = KnownFleet(ORIGIN)
    fleet.sensor = city.sensor
    tr = fleet.track(4)
    assert tr.pointable and tr.max_tilt_rad == pytest.approx(city.sensor.max_tilt_rad)
    assert sensor_fields(tr) == {"pointable": True, "max_tilt_rad": tr.max_tilt_rad, "max_range_m": 600.0}
    nadir = KnownFleet(ORIGIN)
    nadir.sensor = load_map("downtown").sensor
    assert sensor_fields(nadir.track(1)) == {}  # the nadir camera's defaults: UavObs as before
    tr.has_camera = False
    assert sensor_fields(tr)["has_camera"] is False
    assert np.isfinite(tr.max_range_m)
