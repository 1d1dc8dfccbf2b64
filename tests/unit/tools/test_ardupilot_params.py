"""The ArduPlane parameter overlay a scenario gives (tools.ardupilot.params), no processes."""

from __future__ import annotations

import math

import pytest

from sim_vehicle.scenario import load_scenario
from tools.ardupilot.params import (
    PlaneSetup,
    format_parameters,
    setup_from_scenario,
    wind_from,
    write_parameter_file,
)


@pytest.mark.parametrize(("east", "north", "speed", "from_deg"), [
    (0.0, 5.0, 5.0, 180.0),    # air moving north: a south wind
    (5.0, 0.0, 5.0, 270.0),    # moving east: from the west
    (0.0, -5.0, 5.0, 0.0),     # moving south: from the north
    (-5.0, 0.0, 5.0, 90.0),    # moving west: from the east
    (3.0, 4.0, 5.0, math.degrees(math.atan2(-3.0, -4.0)) % 360),
    (0.0, 0.0, 0.0, 0.0),
])
def test_wind_direction_is_where_the_air_comes_from(east, north, speed, from_deg):
    s, d = wind_from(east, north)
    assert s == pytest.approx(speed)
    assert d == pytest.approx(from_deg)
    assert 0.0 <= d < 360.0


def test_urban1_overlay_is_the_scenarios_vehicle():
    p = setup_from_scenario(load_scenario("urban1")).parameters()
    assert p["AIRSPEED_CRUISE"] == 30.0 and p["AIRSPEED_MAX"] == 35.0
    assert p["ROLL_LIMIT_DEG"] == 45.0
    assert p["TKOFF_ALT"] == 200.0 and p["TKOFF_DIST"] == 200.0
    assert p["WP_LOITER_RAD"] == 150.0
    assert p["SIM_WIND_SPD"] == 0.0
    assert p["LOG_BITMASK"] == 0 and p["FS_GCS_ENABL"] == 0


def test_windy_scenario_becomes_sitl_wind():
    sc = load_scenario("windy")
    p = setup_from_scenario(sc).parameters()
    e, n = sc.wind.east_mps, sc.wind.north_mps
    assert p["SIM_WIND_SPD"] == pytest.approx(math.hypot(e, n), abs=1e-3)
    # the wind blows from SIM_WIND_DIR towards the air mass's velocity
    towards = math.radians(p["SIM_WIND_DIR"] + 180.0)
    assert math.sin(towards) * p["SIM_WIND_SPD"] == pytest.approx(e, abs=0.01)
    assert math.cos(towards) * p["SIM_WIND_SPD"] == pytest.approx(n, abs=0.01)


def test_takeoff_altitude_is_capped_and_the_scenario_altitude_kept():
    s = PlaneSetup(airspeed_mps=30, roll_limit_deg=45, altitude_m=300)
    assert s.takeoff_alt_m == 200.0 and s.parameters()["TKOFF_ALT"] == 200.0
    assert s.altitude_m == 300
    assert PlaneSetup(airspeed_mps=30, roll_limit_deg=45, altitude_m=120).takeoff_alt_m == 120


def test_loiter_radius_is_at_least_150_m_and_grows_with_speed():
    slow = PlaneSetup(airspeed_mps=20, roll_limit_deg=45, altitude_m=200)
    fast = PlaneSetup(airspeed_mps=45, roll_limit_deg=30, altitude_m=200)
    assert slow.loiter_radius_m == 150.0
    # 45 m/s at 30 deg: a full-bank circle of 357 m, flown wider by the SITL plane
    assert fast.loiter_radius_m > 45.0 ** 2 / (9.80665 * math.tan(math.radians(30)))
    assert fast.parameters()["WP_LOITER_RAD"] == fast.loiter_radius_m


def test_loiter_radius_is_a_circle_the_plane_holds_downwind():
    calm = PlaneSetup(airspeed_mps=30, roll_limit_deg=45, altitude_m=200)
    windy = PlaneSetup(airspeed_mps=30, roll_limit_deg=45, altitude_m=200, wind_east_mps=-3.44, wind_north_mps=-9.16)
    v = 30 + math.hypot(3.44, 9.16)  # ground speed downwind
    assert calm.loiter_radius_m == 150.0
    assert windy.loiter_radius_m >= v ** 2 / (9.80665 * math.tan(math.radians(45)))
    assert windy.loiter_radius_m > calm.loiter_radius_m


def test_gcs_failsafe_option():
    assert PlaneSetup(30, 45, 200, gcs_failsafe=True).parameters()["FS_GCS_ENABL"] == 1


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"airspeed_mps": 0}, "airspeed"),
    ({"roll_limit_deg": 90}, "roll_limit"),
    ({"altitude_m": -5}, "altitude"),
    ({"wind_east_mps": 31}, "wind"),
    ({"airspeed_mps": math.nan}, "finite"),
])
def test_bad_setups_are_refused(kwargs, match):
    base = {"airspeed_mps": 30.0, "roll_limit_deg": 45.0, "altitude_m": 200.0}
    with pytest.raises(ValueError, match=match):
        PlaneSetup(**{**base, **kwargs})


def test_parameter_file_is_name_value_lines(tmp_path):
    params = setup_from_scenario(load_scenario("windy")).parameters()
    path = write_parameter_file(params, tmp_path / "o.parm")
    read = {}
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            continue
        name, value = line.split()
        read[name] = float(value)
    assert read == pytest.approx(params)
    assert format_parameters({"A": 2.0, "B": 0.125, "C": 1e-7}) == "A 2\nB 0.125\nC 0\n"
