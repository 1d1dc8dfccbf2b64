"""An operator's cue: parsing, the map's checks, the three ways in, and what the search does with it."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from gcs_planner.contract import TargetFix, UavObs
from gcs_planner.cue import (
    DEFAULT_CUE_RADIUS_M,
    CueDesk,
    CueError,
    CueIntake,
    parse_cue_arg,
    roi_position,
)
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.methods import default_config, make_planner
from protocol.frames import GeoOrigin, deg_e7
from protocol.mqtt_topics import CommandError, parse_command
from uavworld.map import load_map

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

CITY = load_map("urban1")
ORIGIN = GeoOrigin(CITY.origin.lat_deg, CITY.origin.lon_deg, CITY.origin.alt_m)
FREE = (100.0, 100.0)  # open ground on urban1 (no building there)
HOUSE = (600.0, 800.0)  # inside urban1's building 587-661 m east, 764-870 m north


def _desk() -> CueDesk:
    return CueDesk(CITY, ORIGIN)


def test_cli_form_parses_and_defaults_the_radius() -> None:
    assert parse_cue_arg("620,410") == (620.0, 410.0, DEFAULT_CUE_RADIUS_M)
    assert parse_cue_arg(" 620 , 410 , 80 ") == (620.0, 410.0, 80.0)
    for bad in ("620", "620,410,80,1", "a,b", "620,,3", ""):
        with pytest.raises(CueError, match="--cue"):
            parse_cue_arg(bad)


def test_the_map_refuses_what_a_ground_target_cannot_be() -> None:
    desk = _desk()
    c = desk.check(*FREE, None, "test")
    assert (c.x_m, c.y_m, c.radius_m, c.source) == (*FREE, DEFAULT_CUE_RADIUS_M, "test")
    with pytest.raises(CueError, match="inside a building"):
        desk.check(*HOUSE, 100.0, "test")
    with pytest.raises(CueError, match="outside the map"):
        desk.check(-10.0, 100.0, 100.0, "test")
    with pytest.raises(CueError, match="outside the map"):
        desk.check(100.0, 1500.5, 100.0, "test")
    for bad in (math.nan, math.inf, "12", True, None):
        with pytest.raises(CueError, match="x must be"):
            desk.check(bad, 100.0, 100.0, "test")
    for r in (0.0, -5.0, 1e6, math.nan):
        with pytest.raises(CueError, match="radius"):
            desk.check(*FREE, r, "test")


def test_latitude_longitude_lands_where_the_map_frame_says() -> None:
    lat, lon, _ = ORIGIN.enu_to_geodetic(FREE[0], FREE[1], 0.0)
    c = _desk().check_latlon(float(lat), float(lon), 90.0, "test")
    assert c.x_m == pytest.approx(FREE[0], abs=0.01) and c.y_m == pytest.approx(FREE[1], abs=0.01)
    hlat, hlon, _ = ORIGIN.enu_to_geodetic(*HOUSE, 0.0)
    with pytest.raises(CueError, match="inside a building"):
        _desk().check_latlon(float(hlat), float(hlon), 90.0, "test")
    with pytest.raises(CueError, match="out of range"):
        _desk().check_latlon(91.0, 8.0, 90.0, "test")


def test_roi_commands_long_and_int() -> None:
    lat, lon = 47.3981, 8.5461
    long_ = mav.MAVLink_command_long_message(2, 1, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, lat, lon, 0.0)
    assert roi_position(long_) == (lat, lon)
    int_ = mav.MAVLink_command_int_message(2, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_DO_SET_ROI_LOCATION,
                                           0, 0, 0, 0, 0, 0, deg_e7(lat), deg_e7(lon), 0.0)
    assert roi_position(int_) == pytest.approx((lat, lon), abs=1e-7)
    local = mav.MAVLink_command_int_message(2, 1, mav.MAV_FRAME_LOCAL_ENU, mav.MAV_CMD_DO_SET_ROI_LOCATION,
                                            0, 0, 0, 0, 0, 0, 100, 100, 0.0)
    with pytest.raises(CueError, match="global frames") as err:
        roi_position(local)
    assert err.value.mav_result == mav.MAV_RESULT_UNSUPPORTED  # type: ignore[attr-defined]
    nan = mav.MAVLink_command_long_message(2, 1, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, math.nan, lon, 0.0)
    with pytest.raises(CueError, match="not finite"):
        roi_position(nan)


def test_intake_records_delivers_and_answers() -> None:
    delivered, said = [], []
    intake = CueIntake(_desk(), now=lambda: 12.0, deliver=delivered.append, announce=lambda t, s: said.append((t, s)))
    ok = intake.offer("MQTT", x=FREE[0], y=FREE[1], radius_m=80.0)
    assert ok["cue"]["radius_m"] == 80.0 and len(delivered) == 1 and said[0][0] == 12.0
    bad = intake.offer("MQTT", x=HOUSE[0], y=HOUSE[1])
    assert bad["ok"] is False and "inside a building" in bad["error"]
    assert len(delivered) == 1 and intake.refused == 1
    assert intake.log[-1]["refused"].startswith("cue (600.0, 800.0)")
    lat, lon, _ = ORIGIN.enu_to_geodetic(*FREE, 0.0)
    roi = mav.MAVLink_command_long_message(2, 1, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, float(lat),
                                           float(lon), 0.0)
    assert intake.on_roi(roi) == mav.MAV_RESULT_ACCEPTED and len(delivered) == 2
    assert delivered[1].radius_m == DEFAULT_CUE_RADIUS_M and delivered[1].x_m == pytest.approx(FREE[0], abs=0.01)
    hlat, hlon, _ = ORIGIN.enu_to_geodetic(*HOUSE, 0.0)
    roi_bad = mav.MAVLink_command_long_message(2, 1, mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 0, float(hlat),
                                               float(hlon), 0.0)
    assert intake.on_roi(roi_bad) == mav.MAV_RESULT_DENIED and len(delivered) == 2 and intake.refused == 2


def test_mqtt_grammar_of_cue() -> None:
    assert parse_command('{"id": 5, "cmd": "cue", "x": 620, "y": 410}') == (5, {"cmd": "cue", "x": 620.0, "y": 410.0})
    assert parse_command('{"cmd": "cue", "lat": 47.39, "lon": 8.54, "radius_m": 90}')[1] == {
        "cmd": "cue", "lat": 47.39, "lon": 8.54, "radius_m": 90.0}
    for bad, why in [('{"cmd": "cue", "x": 620}', "needs x and y"),
                     ('{"cmd": "cue", "x": 1, "y": 2, "lat": 3}', "not both"),
                     ('{"cmd": "cue", "x": NaN, "y": 2}', "finite"),
                     ('{"cmd": "cue", "x": "1", "y": 2}', "finite"),
                     ('{"cmd": "cue", "x": 1, "y": 2, "radius_m": 0}', "> 0"),
                     ('{"cmd": "cue", "x": 1, "y": 2, "r": 5}', "unexpected")]:
        with pytest.raises(CommandError, match=why):
            parse_command(bad)


def _uavs(t_s: float = 0.0) -> list[UavObs]:
    v = CITY.vehicle
    return [UavObs(i + 1, 1200.0 + 80.0 * i, 1200.0, v.altitude_m, 0.0, 0.0, v.airspeed_mps,
                   math.radians(v.roll_limit_deg), CITY.sensor.tan_fov) for i in range(3)]


def _mass_near(planner, xy: tuple[float, float], r: float) -> float:
    b = planner.searcher.belief
    X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
    return float(b.p[np.hypot(X - xy[0], Y - xy[1]) <= r].sum())


def test_reset_cue_puts_the_mass_on_the_free_ground_within_the_radius() -> None:
    planner = make_planner("lgvf", CITY, np.random.default_rng(0), default_config("lgvf", CITY))
    b = planner.searcher.belief
    b.reset_cue(*FREE, 150.0)
    assert b.p.sum() == pytest.approx(1.0)
    assert _mass_near(planner, FREE, 150.0 + b.cell_m) > 1.0 - b.floor
    assert np.all(b.p[~b.support] == 0.0)
    b.reset_cue(*HOUSE, 1.0)  # no free cell that close: the disc grows to the nearest one
    assert b.p.sum() == pytest.approx(1.0) and _mass_near(planner, HOUSE, 200.0) > 1.0 - b.floor


def test_searcher_applies_a_cue_now_when_searching_and_keeps_it_when_tracking() -> None:
    planner = make_planner("lgvf", CITY, np.random.default_rng(0), default_config("lgvf", CITY))
    planner.decide(0.0, _uavs(), [])  # no fix: the search ("prior" about the fleet, far from FREE)
    before = _mass_near(planner, FREE, 200.0)
    assert planner.searcher.cue(*FREE, 150.0, 0.0) == "applied"
    assert _mass_near(planner, FREE, 200.0) > 0.75 > before
    d = planner.decide(1.0, _uavs(), [])
    assert d.info.get("search") is True
    # tracking: kept for the next search
    planner.decide(2.0, _uavs(), [TargetFix(1, 2.0, np.array([1250.0, 1250.0]), None, 5.0)])
    assert planner.searcher.mode is None
    assert planner.searcher.cue(*FREE, 150.0, 2.0) == "kept"
    t = 2.0 + planner.searcher.config.lost_after_s + 1.0
    lost = planner.decide(t, _uavs(), [])  # the fix went stale: the search starts from the cue
    assert lost.info.get("search_from_cue") is True and _mass_near(planner, FREE, 500.0) > 0.75
    # ... spread over the 11 s since it was given: less of it near the cue than of a cue given now
    aged = _mass_near(planner, FREE, 200.0)
    assert planner.searcher.cue(*FREE, 150.0, t) == "applied"
    planner.decide(t + 0.0, _uavs(), [])
    assert aged < _mass_near(planner, FREE, 200.0) - 0.2
    # a fix after the cue makes it stale
    planner.decide(t + 1, _uavs(), [TargetFix(1, t + 1, np.array([1250.0, 1250.0]), None, 5.0)])
    planner.searcher.cue(*FREE, 150.0, t + 1)
    planner.decide(t + 2, _uavs(), [TargetFix(1, t + 2, np.array([1251.0, 1250.0]), None, 5.0)])
    again = planner.decide(t + 3 + planner.searcher.config.lost_after_s, _uavs(), [])
    assert again.info.get("search") is True and not again.info.get("search_from_cue")


def test_a_fleet_without_cue_flies_as_before() -> None:
    a = make_planner("cro", CITY, np.random.default_rng(3), default_config("cro", CITY))
    b = make_planner("cro", CITY, np.random.default_rng(3), default_config("cro", CITY))
    b.searcher.prepare()  # the warm-up's table, computed early, changes nothing
    for k in range(3):
        da, db = a.decide(float(k), _uavs(), []), b.decide(float(k), _uavs(), [])
        np.testing.assert_array_equal(da.roll_cmd, db.roll_cmd)
    assert FleetState.from_obs(_uavs()).n == 3
