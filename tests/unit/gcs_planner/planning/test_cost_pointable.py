"""The cost with a pointable gimbal (issue 17): kernel vs reference, the reach, no camera, nadir bits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.contract import UavObs
from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_reference import (
    cost_reference,
    terms_reference,
    visibility_reference,
)
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.sensor_reach import los_slope, near_buildings
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import assert_identical
from tests.helpers.planner import cfunc_cost, fleet
from uavworld.camera import pointable_reach_m
from uavworld.visibility import TARGET_HEIGHT_M, line_of_sight_clear

HALF = math.radians(20.0)
TILT = math.radians(60.0)


def _pointable(fl, tilt=TILT, rng_m=600.0, which=None, camera=None):
    n = fl.n
    p = np.ones(n) if which is None else np.asarray(which, dtype=float)
    extra = {"pointable": p, "max_tilt": np.full(n, tilt), "max_range": np.full(n, rng_m),
             "tan_fov": np.full(n, math.tan(HALF))}
    if camera is not None:
        extra["camera"] = np.asarray(camera, dtype=float)
    return dataclasses.replace(fl, **extra)


def _downtown(cfg, rng, n=3, spread=500.0, **kw):
    sc = load_scenario("downtown")
    b = sc.buildings
    k = int(np.argmax(b[:, 4]))  # beside the tallest tower: long shadows
    t0 = np.array([b[k, 2] + 12.0, 0.5 * (b[k, 1] + b[k, 3])])
    target = t0 + np.arange(1, 6 + cfg.terminal_hold_steps)[:, None] * np.array([0.0, 12.0])
    fl = fleet(t0[0] + rng.uniform(-spread, spread, n), t0[1] + rng.uniform(-spread, spread, n),
               rng.uniform(-3, 3, n), roll=rng.uniform(-0.6, 0.6, n), alt=rng.uniform(150.0, 250.0, n))
    return HorizonProblem(_pointable(fl, **kw), target, b, 1.0, cfg, wind_mps=(2.0, -1.0)), sc


def test_the_planning_reach_is_the_pointed_gimbals():
    fl = _pointable(fleet([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], alt=[200.0, 700.0]))
    r = fl.reach_m
    assert r[0] == pytest.approx(math.sqrt(600.0**2 - (200.0 - TARGET_HEIGHT_M) ** 2))  # the range binds
    assert r[1] == 0.0  # higher than the range: sees nothing
    low = _pointable(fleet([0.0], [0.0], [0.0], alt=[50.0]))
    assert low.reach_m[0] == pytest.approx((50.0 - TARGET_HEIGHT_M) * math.tan(TILT + HALF))  # the tilt binds
    nadir = fleet([0.0], [0.0], [0.0], alt=[200.0], tan_fov=math.tan(HALF))
    assert nadir.reach_m[0] == 200.0 * math.tan(HALF)


@pytest.mark.parametrize("cfg", [CostConfig(), CostConfig(terminal_hold_steps=0, w_pull=0.0)], ids=["default", "paper"])
def test_kernel_equals_reference_with_pointable_gimbals_among_towers(cfg):
    rng = np.random.default_rng(11)
    p, _ = _downtown(cfg, rng, n=4, which=[1, 1, 0, 1])  # one nadir row among the pointable ones
    hyps = np.stack([p.target_pred, p.target_pred + [[30.0, -20.0]]])
    p = HorizonProblem(p.fleet, hyps, p.buildings, 1.0, cfg, wind_mps=(2.0, -1.0), target_weights=[0.6, 0.4])
    X = rng.uniform(p.lower, p.upper, (300, p.dim))
    fast = p.cost(X)
    np.testing.assert_allclose(fast, cost_reference(p, X), rtol=1e-9, atol=1e-9)
    vis = visibility_reference(p, X)
    assert 0.1 < vis[:, [0, 1, 3]].mean() < 0.95  # pointable rows see and are blocked
    assert vis[:, 2].mean() < vis[:, [0, 1, 3]].mean()  # the nadir row sees less
    assert np.ptp(fast) > 10.0


def test_the_pointable_reference_sees_within_the_reach_only_and_past_no_building():
    rng = np.random.default_rng(12)
    p, sc = _downtown(CostConfig(terminal_hold_steps=0), rng, n=6, spread=650.0)
    X = rng.uniform(p.lower, p.upper, (200, p.dim))
    P = p.rollout(X)
    vis = visibility_reference(p, X)
    d = np.hypot(*(P[..., :2] - p.target_pred[None, None]).transpose(3, 0, 1, 2))
    reach = p.fleet.reach_m[None, :, None]
    assert not np.any(vis & (d > reach + 1e-6))
    inside = d <= reach - 1e-6
    cam = np.concatenate([P[..., :2], np.broadcast_to(p.fleet.alt[None, :, None, None], d.shape + (1,))], axis=-1)
    tgt = np.concatenate([p.target_pred, np.full((p.n_steps, 1), TARGET_HEIGHT_M)], axis=-1)
    clear = line_of_sight_clear(cam, np.broadcast_to(tgt[None, None], cam.shape), sc.buildings)
    assert_identical(vis[inside], clear[inside], what="pointed visibility inside the reach")
    assert inside.any() and (~inside).any()


def test_raster_visibility_with_a_pointable_reach_agrees_with_the_exact_cost():
    rng = np.random.default_rng(13)
    cfg = CostConfig(visibility="raster")
    p, sc = _downtown(cfg, rng, n=3, spread=450.0)
    assert p._rasters.shape[2] <= cfg.raster_max_cells
    exact = HorizonProblem(p.fleet, p.target_hyps, sc.buildings, 1.0, CostConfig(), wind_mps=(2.0, -1.0))
    X = rng.uniform(p.lower, p.upper, (400, p.dim))
    np.testing.assert_allclose(p.terms(X)[:, 1:], exact.terms(X)[:, 1:], rtol=1e-12)
    assert np.mean(np.isclose(p.cost(X), exact.cost(X))) > 0.9


def test_a_row_without_a_camera_never_sees_but_is_flown():
    rng = np.random.default_rng(14)
    cfg = CostConfig()
    p, _ = _downtown(cfg, rng, n=3, spread=150.0, camera=[1, 0, 1])
    X = rng.uniform(p.lower, p.upper, (200, p.dim))
    np.testing.assert_allclose(p.cost(X), cost_reference(p, X), rtol=1e-9, atol=1e-9)
    blind = dataclasses.replace(p.fleet, camera=np.zeros(3))
    q = HorizonProblem(blind, p.target_hyps, p.buildings, 1.0, cfg, wind_mps=(2.0, -1.0))
    t = q.terms(X)
    ref = terms_reference(q, X)
    np.testing.assert_allclose(t, ref, rtol=1e-9, atol=1e-9)
    assert np.all(t[:, 0] == 100.0 * p.n_steps)  # never seen: P at every step
    assert np.all(t[:, 2] > 0.0)  # still flown: its smoothness counts
    pr = p.rollout(X)
    np.testing.assert_array_equal(pr, q.rollout(X))  # and its decision variables steer it


def test_nadir_defaults_keep_the_bits_and_the_cfunc_agrees():
    rng = np.random.default_rng(15)
    p, sc = _downtown(CostConfig(), rng, n=3)
    nadir = fleet(p.fleet.east, p.fleet.north, p.fleet.yaw, roll=p.fleet.roll, alt=p.fleet.alt)
    spelled = dataclasses.replace(nadir, pointable=np.zeros(3), max_tilt=np.full(3, TILT),
                                  max_range=np.full(3, 600.0), camera=np.ones(3))
    X = rng.uniform(p.lower, p.upper, (100, p.dim))
    a = HorizonProblem(nadir, p.target_hyps, sc.buildings, 1.0, CostConfig()).cost(X)
    b = HorizonProblem(spelled, p.target_hyps, sc.buildings, 1.0, CostConfig()).cost(X)
    assert_identical(a, b, what="a nadir fleet with the pointable fields spelled out")
    f = cfunc_cost(p, X)
    assert_identical(p.cost(X), f, what="the pointable cost through the cfunc")


def test_the_height_filter_drops_only_boxes_that_cannot_block():
    rng = np.random.default_rng(16)
    b = load_scenario("downtown").buildings
    t = np.array([0.5 * (b[:, 0].min() + b[:, 2].max()), 0.5 * (b[:, 1].min() + b[:, 3].max())])
    alt, reach = np.array([200.0]), pointable_reach_m(np.array([199.5]), HALF, TILT, 600.0)
    slope = los_slope(alt, reach, np.array([True]), TARGET_HEIGHT_M)
    kept = near_buildings(b, t, float(reach[0]), slope=slope)
    assert 0 < len(kept) < len(near_buildings(b, t, float(reach[0])))
    r = float(reach[0]) * np.sqrt(rng.uniform(0, 1, 5000))
    a = rng.uniform(0, 2 * np.pi, 5000)
    S = np.column_stack([t[0] + r * np.cos(a), t[1] + r * np.sin(a), np.full(5000, 200.0)])
    T = np.array([t[0], t[1], TARGET_HEIGHT_M])
    assert_identical(line_of_sight_clear(S, T, b), line_of_sight_clear(S, T, kept), what="filtered occlusion")


def test_fleet_state_takes_the_sensor_from_uav_obs_and_checks_it():
    u = UavObs(sysid=1, east=0.0, north=0.0, alt_m=200.0, yaw_rad=0.0, roll_rad=0.0, airspeed_mps=30.0,
               roll_limit_rad=0.7, tan_fov=math.tan(HALF), pointable=True, max_tilt_rad=TILT, max_range_m=600.0,
               has_camera=False)
    fs = FleetState.from_obs([u, dataclasses.replace(u, sysid=2, pointable=False, has_camera=True)])
    np.testing.assert_array_equal(fs.pointable, [1.0, 0.0])
    np.testing.assert_array_equal(fs.has_camera, [False, True])
    np.testing.assert_array_equal(fs.commanded, [True, True])
    with pytest.raises(ValueError):
        FleetState.from_obs([dataclasses.replace(u, max_tilt_rad=math.nan)])
    with pytest.raises(ValueError):
        FleetState.from_obs([dataclasses.replace(u, max_tilt_rad=2.0)])
    with pytest.raises(ValueError):
        FleetState.from_obs([dataclasses.replace(u, max_range_m=0.0)])
