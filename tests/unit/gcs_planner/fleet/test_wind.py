"""The ground station's wind: ArduPilot's WIND message -> per-vehicle filtered (east, north) estimate."""

from __future__ import annotations

import logging
import math
from types import SimpleNamespace

import numpy as np
import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.wind import WindFilter, wind_to_en
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec, mavlink

ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


@pytest.mark.parametrize("from_deg, speed, expect", [
    (0.0, 5.0, (0.0, -5.0)),     # from the north: blows south
    (90.0, 5.0, (-5.0, 0.0)),    # from the east: blows west
    (180.0, 4.0, (0.0, 4.0)),
    (270.0, 3.0, (3.0, 0.0)),
    (45.0, math.sqrt(2.0), (-1.0, -1.0)),
])
def test_wind_direction_is_where_it_comes_from(from_deg, speed, expect):
    assert wind_to_en(from_deg, speed) == pytest.approx(expect, abs=1e-9)


def test_filter_starts_at_the_first_report_and_smooths_in_sim_time():
    f = WindFilter(tau_s=10.0)
    assert not f.known and f.en == (0.0, 0.0)
    assert f.update(5.0, 0.0, 5.0)
    assert f.en == pytest.approx((0.0, -5.0)) and f.from_deg == pytest.approx(0.0)
    # a step to 5 m/s from the east: after one time constant 63 % of the way, in sim time
    for k in range(1, 21):
        f.update(5.0 + 0.5 * k, 90.0, 5.0)
    a = 1.0 - math.exp(-1.0)
    assert f.en == pytest.approx((-5.0 * a, -5.0 * (1.0 - a)), abs=1e-9)
    # a repeated timestamp changes nothing (dt = 0), a restarted sim clock starts over
    before = f.en
    f.update(15.0, 180.0, 20.0)
    assert f.en == pytest.approx(before)
    f.update(1.0, 180.0, 2.0)
    assert f.en == pytest.approx((0.0, 2.0), abs=1e-9) and f.accepted == 23


def test_filter_rejects_non_finite_and_absurd_reports_counted_and_logged(caplog):
    f = WindFilter(name="uav3")
    f.update(0.0, 270.0, 4.0)
    with caplog.at_level(logging.WARNING, logger="gcs_planner.fleet.wind"):
        assert not f.update(1.0, math.nan, 4.0)
        assert not f.update(1.0, 10.0, math.inf)
        assert not f.update(1.0, 10.0, 250.0)
        assert not f.update(1.0, 10.0, -1.0)
        assert not f.update(1.0, 5000.0, 3.0)
    assert f.en == pytest.approx((4.0, 0.0), abs=1e-9) and f.accepted == 1
    assert f.rejected == {"non-finite": 2, "speed out of range": 2, "direction out of range": 1}
    assert sum("uav3: WIND rejected" in r.message for r in caplog.records) == 5
    assert f.as_dict()["rejected"] == dict(f.rejected)


def _gpi(t_ms, e, n, up, ve=0.0, vn=30.0):
    lat, lon, alt = ORIGIN.enu_to_geodetic(e, n, up)
    return SimpleNamespace(time_boot_ms=t_ms, lat=int(round(float(lat) * 1e7)), lon=int(round(float(lon) * 1e7)),
                           alt=int(round(float(alt) * 1000)), vx=int(vn * 100), vy=int(ve * 100))


def _fleet_with(sysids):
    f = KnownFleet(ORIGIN)
    for s in sysids:
        tr = f.track(s)
        tr.airspeed_mps, tr.roll_limit_rad, tr.tan_fov = 30.0, math.radians(45), 1.0
        f.on_global_position(s, _gpi(10_000, 100.0 * s, 0.0, 200.0, vn=30.0), wall_s=1.0)
        f.on_attitude(s, SimpleNamespace(time_boot_ms=10_000, roll=0.0, yaw=0.0, yawspeed=0.0), wall_s=1.0)
    return f


def test_uav_obs_carry_each_vehicles_own_wind_and_prediction_drifts_with_it():
    f = _fleet_with([1, 2])
    assert f.on_wind(1, SimpleNamespace(direction=270.0, speed=6.0, speed_z=0.0), wall_s=1.0)  # from the west
    o1, o2 = f.predict(11.0, [1, 2])
    assert (o1.wind_east_mps, o1.wind_north_mps) == pytest.approx((6.0, 0.0), abs=1e-9)
    assert (o2.wind_east_mps, o2.wind_north_mps) == (0.0, 0.0)  # no WIND from 2 yet: still air
    assert o1.east - 100.0 == pytest.approx(6.0, abs=0.05)  # 1 s downwind of its still-air path
    assert o2.east - 200.0 == pytest.approx(0.0, abs=0.05)
    (ob,) = f.observations(10.5, [1])
    assert ob.wind_east_mps == pytest.approx(6.0)
    from protocol.mqtt_topics import state_payload

    assert state_payload(10.5, ob)["wind_east_mps"] == 6.0  # MQTT vehicle state shows it
    assert not f.on_wind(2, SimpleNamespace(direction=0.0, speed=math.nan, speed_z=0.0), wall_s=1.0)
    assert f.tracks[2].wind.rejected["non-finite"] == 1


def test_lost_vehicle_prediction_drifts_with_its_wind_estimate():
    f = _fleet_with([2])
    tr = f.tracks[2]
    tr.guided_timeout_s = 100.0  # holds the last setpoint (wings level) all along: straight north
    tr.setpoints.append((9.9, 0.0))
    still = f.lost_positions(2, np.array([20.0]), 20.0)
    f.on_wind(2, SimpleNamespace(direction=0.0, speed=5.0, speed_z=0.0), wall_s=1.0)  # from the north
    windy = f.lost_positions(2, np.array([20.0]), 20.0)  # not the still-air cache
    assert still is not None and windy is not None
    assert windy[0, 1] - still[0, 1] == pytest.approx(-50.0, abs=0.5)  # 10 s at 5 m/s southwards


def test_link_feeds_wind_messages_to_the_fleet():
    from gcs_planner.link.state import LinkState
    from gcs_planner.link.vehicle_link import VehicleLink

    f = _fleet_with([1])
    lk = VehicleLink("udp:127.0.0.1:9", f)
    lk.sysid, lk.state = 1, LinkState.ACTIVE
    vehicle = MavlinkCodec(1, 1)
    raw = vehicle.encode(mavlink.MAVLink_wind_message(90.0, 5.0, 0.0), now_unix_s=0.0)
    lk._on_datagram(raw)
    assert lk.wind_reports == 1
    assert f.wind_of(1) == pytest.approx((-5.0, 0.0), abs=1e-5)


def test_summary_shows_the_wind_estimate_per_vehicle():
    from gcs_planner.summary import build_summary, format_summary

    f = _fleet_with([1])
    f.on_wind(1, SimpleNamespace(direction=90.0, speed=5.0, speed_z=0.0), wall_s=1.0)
    vehicles = [{"sysid": 1, "wind": f.tracks[1].wind.as_dict()}, {"sysid": 2, "wind": WindFilter().as_dict()}]
    s = build_summary(method="cro", scenario="x", seed=0, duration_s=10.0, sim_time_s=10.0, wall_time_s=1.0,
                      decision_s=[], target_detected_s=0.0, detections=0, min_separation_m=math.inf,
                      min_separation_at=None, vehicles=vehicles, events=[], setpoints_sent=0,
                      rejected_frames=0, frames_rx=0, frames_tx=0, skipped_decisions=0)
    text = format_summary(s)
    assert "wind estimate of uav1: 5.0 m/s from 90 deg (east -5.0, north +0.0), 1 WIND report(s)" in text
    assert "wind estimate of uav2: none" in text
