"""The search belief: free-ground support, mass-conserving motion, negative information, goals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.contract import TargetFix, UavObs
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.methods import default_config, make_planner
from gcs_planner.planning.search.belief import TargetBelief
from gcs_planner.planning.search.searcher import SearchConfig, Searcher, search_rolls
from uavworld.dynamics import dubins_step, roll_autopilot_step
from uavworld.map import load_map


def _belief(city, **kw) -> TargetBelief:
    args = {"cell_m": 20.0, "street_margin_m": 5.0, "speed_mps": 15.0, "p_miss": 0.2} | kw
    return TargetBelief(city, **args)


def _obs(city, pts, heading_deg=90.0) -> list[UavObs]:
    v = city.vehicle
    return [UavObs(i + 1, float(x), float(y), v.altitude_m, math.radians(heading_deg), 0.0, v.airspeed_mps,
                   math.radians(v.roll_limit_deg), city.sensor.tan_fov) for i, (x, y) in enumerate(pts)]


def test_support_is_free_ground_and_the_prior_uniform():
    city = load_map("downtown")
    b = _belief(city)
    assert b.support.sum() > 100
    assert math.isclose(b.p.sum(), 1.0)
    assert np.allclose(b.p[b.support], 1.0 / b.support.sum()) and np.all(b.p[~b.support] == 0)
    X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
    for x0, y0, x1, y1, _h in city.buildings:  # no support cell inside a building
        assert not np.any(b.support & (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1))


def test_motion_conserves_mass_stays_on_the_streets_and_spreads_at_the_nominal_speed():
    city = load_map("downtown")
    b = _belief(city)
    c = np.argwhere(b.support)[len(np.argwhere(b.support)) // 2]
    b.p[:] = 0.0
    b.p[tuple(c)] = 1.0
    for _ in range(5):
        b.predict(1.0)
    assert math.isclose(b.p.sum(), 1.0, rel_tol=1e-9)
    assert np.all(b.p[~b.support] <= 1e-12)
    X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
    d = np.hypot(X - b.xs[c[0]], Y - b.ys[c[1]])
    reach = 5 * (2.0 * 15.0 + 20.0)  # five steps of spread x speed x dt, rounded up to whole cells
    assert b.p[d > reach].sum() < 1e-9
    assert b.p[d > 40.0].sum() > 0.3  # it did spread


def test_a_camera_clears_what_it_sees_but_not_behind_a_tower():
    city = load_map("downtown")
    b = _belief(city)
    cx, cy = city.area.center
    fleet = FleetState.from_obs(_obs(city, [(cx, cy)]))
    view = b.in_view(fleet)
    reach = city.footprint_radius_m
    X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
    in_cone = b.support & (np.hypot(X - cx, Y - cy) <= reach)
    assert view.sum() > 0 and np.all(~view | in_cone)
    assert (in_cone & ~view).sum() > 0  # towers hide some street cells inside the cone
    before = b.p.copy()
    mass = b.observe(fleet)
    assert math.isclose(mass, before[view].sum())
    ratio = b.p[view] / before[view]
    other = b.p[b.support & ~view] / before[b.support & ~view]
    assert np.allclose(ratio / other.mean(), 0.2)  # p_miss, relative to the unseen cells


def test_a_broken_gaussian_falls_back_to_the_uniform_prior():
    city = load_map("urban1")
    b = _belief(city)
    b.reset_gaussian(np.array([np.nan, 0.0]), np.eye(2))
    assert np.allclose(b.p[b.support], 1.0 / b.support.sum())
    b.reset_gaussian(np.array(city.area.center), np.eye(2) * 30.0**2)
    assert b.p.max() > 10.0 / b.support.sum()


def test_goals_spread_the_fleet_and_follow_the_mass():
    city = load_map("urban1")
    cx, cy = city.area.center
    s = Searcher(city, SearchConfig(), 15.0, 1.0)
    fleet = FleetState.from_obs(_obs(city, [(cx - 100, cy), (cx, cy), (cx + 100, cy)]))
    _roll, info = s.rolls(0.0, fleet, "prior")
    g = info["search_goals"]
    excl = 2 * 1.2 * 30.0**2 / (9.80665 * math.tan(math.radians(45.0))) + city.vehicle.min_separation_m
    d = np.hypot(g[:, None, 0] - g[None, :, 0], g[:, None, 1] - g[None, :, 1])[~np.eye(3, dtype=bool)]
    assert d.min() >= excl - 30.0  # cell rounding
    # a lost search from an estimate in a corner sends the nearest UAV there
    s2 = Searcher(city, SearchConfig(), 15.0, 1.0)
    corner = np.array([city.area.x_min + 250.0, city.area.y_min + 250.0])
    _roll, info = s2.rolls(0.0, fleet, "lost", corner, np.eye(2) * 40.0**2)
    assert np.min(np.hypot(*(info["search_goals"] - corner).T)) < 100.0


def test_the_guard_turns_a_uav_away_from_a_head_on_neighbour():
    city = load_map("urban1")
    cx, cy = city.area.center
    uavs = _obs(city, [(cx - 60, cy), (cx + 60, cy)])
    uavs[1] = dataclasses.replace(uavs[1], yaw_rad=math.radians(270.0))  # head-on, 120 m apart
    fleet = FleetState.from_obs(uavs)
    s = Searcher(city, SearchConfig(), 15.0, 1.0)
    roll = s._guard(fleet, np.zeros(2), [0, 1])
    p0, p1 = s._path(fleet, 0, roll[0]), s._path(fleet, 1, roll[1])
    assert np.min(np.hypot(*(p0 - p1).T)) > np.min(np.hypot(*(s._path(fleet, 0, 0.0) - s._path(fleet, 1, 0.0)).T))
    assert roll[1] != 0.0


def _fly(city, searcher_rolls, seconds=150, n=3):
    """Wings-level start, no fix: fly the search; returns the cells ever in view and the min separation."""
    v = city.vehicle
    cx, cy = city.area.center
    uavs = _obs(city, [(cx - 600.0 + 30.0 * i, cy - 500.0 + 120.0 * i) for i in range(n)])
    f0 = FleetState.from_obs(uavs)
    e, nn, yaw, roll = f0.east.copy(), f0.north.copy(), f0.yaw.copy(), f0.roll.copy()
    probe = _belief(city)
    seen = np.zeros_like(probe.support)
    dt, min_sep, cmd = 0.02, math.inf, np.zeros(n)
    for k in range(int(seconds / dt)):
        if k % 50 == 0:  # one decision per sample time
            f = FleetState(f0.sysids, e, nn, yaw, roll, f0.airspeed, f0.alt, f0.roll_limit, f0.tan_fov)
            cmd = searcher_rolls(k * dt, f)
            seen |= probe.in_view(f)
        roll = roll_autopilot_step(roll, cmd, dt, v.roll_time_constant_s, math.radians(90), f0.roll_limit)
        e, nn, yaw = dubins_step(e, nn, yaw, roll, f0.airspeed, dt)
        d = np.hypot(e[:, None] - e[None, :], nn[:, None] - nn[None, :])[~np.eye(n, dtype=bool)]
        min_sep = min(min_sep, float(d.min()))
    return seen.sum() / probe.support.sum(), min_sep


@pytest.mark.parametrize("name", ["urban1", "dense"])
def test_the_belief_search_covers_more_ground_than_the_ring_and_keeps_apart(name):
    city = load_map(name)
    s = Searcher(city, SearchConfig(), 15.0, 1.0)
    belief_cover, belief_sep = _fly(city, lambda t, f: s.rolls(t, f, "prior")[0])
    ring_cover, _ = _fly(city, lambda t, f: search_rolls(city, f))
    assert belief_sep > city.vehicle.min_separation_m
    assert belief_cover > ring_cover + 0.1 and belief_cover > 0.6


def test_planner_switches_between_prior_search_tracking_and_lost_search():
    city = load_map("urban1")
    cx, cy = city.area.center
    uavs = _obs(city, [(cx - 300, cy), (cx, cy - 300), (cx + 300, cy)])
    for method in ("cro", "lgvf"):
        cfg = dataclasses.replace(default_config(method, city), max_evals=300)
        p = make_planner(method, city, np.random.default_rng(0), cfg)
        d = p.decide(0.0, uavs, [])
        assert d.info["search_mode"] == "prior" and d.info["no_target_estimate"] and d.nfev == 0
        fix = TargetFix(1, 1.0, np.array([cx, cy]), np.array([5.0, 0.0]), 5.0)
        d = p.decide(1.0, uavs, [fix])
        assert "search" not in d.info
        d = p.decide(1.0 + cfg.search.lost_after_s - 1.0, uavs, [])
        assert "search" not in d.info  # a short gap: still tracking the prediction
        d = p.decide(1.0 + cfg.search.lost_after_s, uavs, [])
        assert d.info["search_mode"] == "lost" and "no_target_estimate" not in d.info
        assert np.all(np.isfinite(d.target_est[:2]))
        d = p.decide(2.0 + cfg.search.lost_after_s, uavs, [dataclasses.replace(fix, t_s=2.0 + cfg.search.lost_after_s)])
        assert "search" not in d.info


def test_search_config_rejects_nonsense():
    with pytest.raises(ValueError):
        SearchConfig(mode="spiral")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        SearchConfig(lost_after_s=0.0)
