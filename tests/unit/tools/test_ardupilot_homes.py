"""Homes and hand-over loiter points of an ArduPlane fleet (tools.ardupilot.homes), no processes."""

from __future__ import annotations

import dataclasses
import math

import pytest

from protocol.frames import GeoOrigin
from sim_vehicle.scenario import Area, load_scenario
from sim_vehicle.world import World
from tools.ardupilot.homes import EDGE_MARGIN_M, plan_vehicles
from tools.ardupilot.params import setup_from_scenario


def _origin(sc):
    return GeoOrigin(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)


def test_loiter_point_is_the_start_and_home_is_takeoff_dist_behind():
    sc = load_scenario("urban1")
    setup = setup_from_scenario(sc)
    plans = plan_vehicles(sc, sc.n_uavs, setup)
    assert [p.sysid for p in plans] == [1, 2, 3]
    for p, start in zip(plans, sc.uavs, strict=True):
        assert (p.loiter_x_m, p.loiter_y_m) == (start.x, start.y)
        assert p.heading_deg == pytest.approx(start.heading_deg % 360)
        h = math.radians(start.heading_deg)
        # TAKEOFF mode loiters TKOFF_DIST ahead of home on the home heading: that is the start point
        assert p.home_x_m + setup.takeoff_dist_m * math.sin(h) == pytest.approx(start.x)
        assert p.home_y_m + setup.takeoff_dist_m * math.cos(h) == pytest.approx(start.y)
        assert p.home.heading_deg == pytest.approx(p.heading_deg)
        assert p.home.alt_m == sc.origin.alt_m


def test_geodetic_positions_are_the_local_ones():
    sc = load_scenario("windy")
    plans = plan_vehicles(sc, 3, setup_from_scenario(sc))
    o = _origin(sc)
    for p in plans:
        e, n, _ = o.geodetic_to_enu(p.home.lat_deg, p.home.lon_deg, sc.origin.alt_m)
        assert (float(e), float(n)) == pytest.approx((p.home_x_m, p.home_y_m), abs=0.01)
        e, n, _ = o.geodetic_to_enu(p.loiter_lat_deg, p.loiter_lon_deg, sc.origin.alt_m)
        assert (float(e), float(n)) == pytest.approx((p.loiter_x_m, p.loiter_y_m), abs=0.01)
        lat, lon, alt, hdg = (float(x) for x in p.home.arg().split(","))
        assert (lat, lon, alt) == pytest.approx((p.home.lat_deg, p.home.lon_deg, p.home.alt_m), abs=1e-7)
        assert hdg == pytest.approx(p.heading_deg, abs=0.01)


def test_a_start_near_the_edge_is_pulled_inside_with_its_climb():
    sc = load_scenario("urban1")
    area = sc.area
    edge = dataclasses.replace(sc.uavs[0], x=area.x_min + 20.0, y=area.y_max - 10.0, heading_deg=315.0)
    sc = dataclasses.replace(sc, uavs=(edge,) + sc.uavs[1:])
    setup = setup_from_scenario(sc)
    p = plan_vehicles(sc, 1, setup)[0]
    keep = setup.loiter_radius_m + EDGE_MARGIN_M
    assert (p.loiter_x_m, p.loiter_y_m) == pytest.approx((area.x_min + keep, area.y_max - keep))
    for x, y in ((p.home_x_m, p.home_y_m), (p.loiter_x_m, p.loiter_y_m)):
        assert area.x_min <= x <= area.x_max and area.y_min <= y <= area.y_max


@pytest.mark.parametrize("name", ["urban1", "urban2", "windy", "dense", "sparse"])
def test_every_home_and_climb_circle_is_inside_the_map(name):
    sc = load_scenario(name)
    setup = setup_from_scenario(sc)
    keep = setup.loiter_radius_m + EDGE_MARGIN_M
    a = sc.area
    for p in plan_vehicles(sc, 6, setup):
        assert a.x_min + keep <= p.loiter_x_m <= a.x_max - keep
        assert a.y_min + keep <= p.loiter_y_m <= a.y_max - keep
        assert a.x_min <= p.home_x_m <= a.x_max and a.y_min <= p.home_y_m <= a.y_max


def test_a_larger_fleet_gets_the_simulators_extra_starts():
    sc = load_scenario("urban1")
    plans = plan_vehicles(sc, 5, setup_from_scenario(sc))
    w = World(sc, n_uavs=5)
    assert [p.sysid for p in plans] == [1, 2, 3, 4, 5]
    assert [(p.start_x_m, p.start_y_m) for p in plans] == pytest.approx(list(zip(w.east, w.north)))


def test_an_area_too_small_for_the_loiter_is_refused():
    sc = load_scenario("urban1")
    small = dataclasses.replace(sc, map=dataclasses.replace(sc.map, area=Area(0.0, 0.0, 300.0, 1500.0)))
    with pytest.raises(ValueError, match="too small"):
        plan_vehicles(small, 1, setup_from_scenario(small))
    with pytest.raises(ValueError, match="at least one"):
        plan_vehicles(sc, 0, setup_from_scenario(sc))
