"""The search loiter a fleet flies before the first fix: spread, separated, and over the map."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.contract import UavObs
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.methods import default_config, make_planner
from gcs_planner.planning.search.searcher import (
    MIN_RADIUS_FACTOR,
    Searcher,
    search_circles,
    search_rolls,
)
from uavworld.dynamics import GRAVITY_MPS2, dubins_step, roll_autopilot_step
from uavworld.map import load_map


def _fleet(n: int, city, heading_deg: float = 90.0) -> FleetState:
    v = city.vehicle
    cx, cy = city.area.center
    uavs = [UavObs(i + 1, cx - 600.0 + 30.0 * i, cy - 500.0 + 120.0 * i, v.altitude_m, math.radians(heading_deg),
                   0.0, v.airspeed_mps, math.radians(v.roll_limit_deg), city.sensor.tan_fov) for i in range(n)]
    return FleetState.from_obs(uavs)


@pytest.mark.parametrize("n", [1, 3, 6])
def test_circles_are_spread_separated_and_flyable(n):
    city = load_map("urban1")
    fleet = _fleet(n, city)
    cx, cy, r = search_circles(city, fleet)
    r_min = city.vehicle.airspeed_mps**2 / (GRAVITY_MPS2 * math.tan(math.radians(city.vehicle.roll_limit_deg)))
    assert np.all(r >= MIN_RADIUS_FACTOR * r_min - 1e-9)
    a = city.area
    assert np.all((a.x_min < cx) & (cx < a.x_max) & (a.y_min < cy) & (cy < a.y_max))
    if n > 1:
        d = np.hypot(cx[:, None] - cx[None, :], cy[:, None] - cy[None, :])[~np.eye(n, dtype=bool)]
        assert d.min() >= 2 * r.max() + city.vehicle.min_separation_m - 1e-6 or np.allclose(r, MIN_RADIUS_FACTOR * r_min)


def test_a_fleet_without_a_fix_stays_over_the_map_and_apart():
    """Wings level at the start, no fix for 150 s: the UAVs circle over the map, never leave it."""
    city = load_map("urban1")
    fleet = _fleet(3, city)
    e, n, yaw, roll = fleet.east.copy(), fleet.north.copy(), fleet.yaw.copy(), fleet.roll.copy()
    dt, a = 0.02, city.area
    min_sep = math.inf
    for k in range(int(150 / dt)):
        if k % 5 == 0:  # the vehicle's 10 Hz guidance
            f = FleetState(fleet.sysids, e, n, yaw, roll, fleet.airspeed, fleet.alt, fleet.roll_limit, fleet.tan_fov)
            cmd = search_rolls(city, f)
        roll = roll_autopilot_step(roll, cmd, dt, 0.25, math.radians(90), fleet.roll_limit)
        e, n, yaw = dubins_step(e, n, yaw, roll, fleet.airspeed, dt)
        if k * dt > 60:  # after the fly-in: on the circles
            assert np.all((a.x_min - 100 < e) & (e < a.x_max + 100) & (a.y_min - 100 < n) & (n < a.y_max + 100))
        d = np.hypot(e[:, None] - e[None, :], n[:, None] - n[None, :])[~np.eye(3, dtype=bool)]
        min_sep = min(min_sep, float(d.min()))
    assert min_sep > city.vehicle.min_separation_m


def test_planners_search_until_the_first_fix():
    city = load_map("urban1")
    fleet = _fleet(3, city)
    uavs = [UavObs(s, float(fleet.east[i]), float(fleet.north[i]), float(fleet.alt[i]), float(fleet.yaw[i]), 0.0,
                   float(fleet.airspeed[i]), float(fleet.roll_limit[i]), float(fleet.tan_fov[i]))
            for i, s in enumerate(fleet.sysids)]
    for method in ("cro", "lgvf"):
        cfg = default_config(method, city)
        planner = make_planner(method, city, np.random.default_rng(0), cfg)
        d = planner.decide(0.0, uavs, [])
        assert d.info.get("no_target_estimate") and d.nfev == 0
        fresh = Searcher(city, cfg.search, cfg.estimator.nominal_speed_mps, cfg.sample_time_s)
        np.testing.assert_allclose(d.roll_cmd, fresh.rolls(0.0, fleet, "prior")[0])
        assert np.any(np.abs(d.roll_cmd) > 0.05)  # wings-level UAVs are turned towards their goals
        ring = make_planner(method, city, np.random.default_rng(0),
                            dataclasses.replace(cfg, search=dataclasses.replace(cfg.search, mode="ring")))
        np.testing.assert_allclose(ring.decide(0.0, uavs, []).roll_cmd, search_rolls(city, fleet))
