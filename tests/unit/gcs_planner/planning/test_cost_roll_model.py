"""The cost with each vehicle's identified roll model: roll lag, turn gain, separation margin."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.contract import UavObs
from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_kernel import LAG_ARCS
from gcs_planner.planning.cost_reference import cost_reference, terms_reference
from gcs_planner.planning.fleet_state import FleetState
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import assert_identical
from tests.helpers.planner import cfunc_cost, fleet
from uavworld.dynamics import GRAVITY_MPS2


def _urban(cfg, rng, lag=None, gain=None, margin=None, n=3, L=5):
    sc = load_scenario("urban1")
    b = sc.buildings
    t0 = np.array([b[0, 2] + 15.0, 0.5 * (b[0, 1] + b[0, 3])])
    target = t0 + np.arange(1, L + cfg.terminal_hold_steps + 1)[:, None] * np.array([0.0, 15.0])
    fl = fleet(t0[0] + rng.uniform(-80, 80, n), t0[1] + rng.uniform(-80, 80, n), rng.uniform(-3, 3, n),
               roll=rng.uniform(-0.6, 0.6, n))
    extra = {k: np.asarray(v, dtype=float) for k, v in
             (("roll_lag", lag), ("turn_gain", gain), ("sep_margin", margin)) if v is not None}
    fl = dataclasses.replace(fl, **extra)
    return HorizonProblem(fl, target, b, 1.0, cfg, wind_mps=(3.0, -2.0))


@pytest.mark.parametrize("cfg", [CostConfig(), CostConfig(visibility="raster")], ids=["exact", "raster"])
def test_kernel_equals_numpy_reference_with_lag_gain_and_margin(cfg):
    rng = np.random.default_rng(5)
    p = _urban(cfg, rng, lag=[1.25, 0.0, 0.4], gain=[0.72, 1.0, 1.2], margin=[12.0, 0.0, 30.0])
    X = rng.uniform(p.lower, p.upper, (200, p.dim))
    if cfg.visibility == "exact":
        np.testing.assert_allclose(p.cost(X), cost_reference(p, X), rtol=1e-9, atol=1e-8)
    else:  # the raster's cells make J_s differ from the exact test; the other terms must agree
        np.testing.assert_allclose(p.terms(X)[:, 1:], terms_reference(p, X)[:, 1:], rtol=1e-9, atol=1e-8)
    # the kernel's own roll-out (exposed through predicted_paths of the numpy path) equals the
    # compiled one through the cost: a changed lag changes the cost
    q = _urban(cfg, np.random.default_rng(5), lag=[0.0, 0.0, 0.0], gain=[0.72, 1.0, 1.2],
               margin=[12.0, 0.0, 30.0])
    assert np.max(np.abs(q.cost(X) - p.cost(X))) > 1.0


def test_the_cfunc_scores_the_roll_model_like_the_kernel():
    rng = np.random.default_rng(6)
    p = _urban(CostConfig(), rng, lag=[1.0, 0.3, 0.0], gain=[0.7, 1.0, 0.9], margin=[5.0, 20.0, 0.0])
    X = np.ascontiguousarray(rng.uniform(p.lower, p.upper, (50, p.dim)))
    f = cfunc_cost(p, X)
    assert_identical(p.cost(X), f, what="the compiled cost kernel called from numba")


def test_defaults_are_the_paper_model_bit_for_bit():
    """Default fields (lag 0, gain 1, margin 0) give exactly the bits of a fleet without them."""
    rng = np.random.default_rng(7)
    cfg = CostConfig()
    p0 = _urban(cfg, np.random.default_rng(7))
    p1 = _urban(cfg, np.random.default_rng(7), lag=[0.0] * 3, gain=[1.0] * 3, margin=[0.0] * 3)
    X = rng.uniform(p0.lower, p0.upper, (100, p0.dim))
    # a 10-column parameter array (the kernel's layout before the roll model) scores the same bits
    uav10 = np.ascontiguousarray(p0.kernel_inputs()[0][:, :10])
    out = np.empty((X.shape[0], 5))
    from gcs_planner.planning.cost_kernel import terms_kernel

    _, tgt, boxes, nbox, rasters, rorigin, consts = p0.kernel_inputs()
    terms_kernel(X, uav10, tgt, boxes, nbox, rasters, rorigin, consts, out)
    assert_identical(p0.cost(X), p1.cost(X))
    assert_identical(p0.cost(X), out[:, 4])
    assert_identical(p0.rollout(X), p1.rollout(X))


def test_lag_delays_the_turn_exactly_as_a_first_order_response():
    """One UAV rolls from 0 to 30 deg through T = 1 s: its heading after each step is the
    integral of gain g tan(phi(t)) / v with phi(t) = u (1 - exp(-t / T)), to the arcs' resolution."""
    v, u, T, gain = 30.0, math.radians(30.0), 1.0, 0.8
    fl = dataclasses.replace(fleet([0.0], [0.0], [0.0], airspeed=v), roll_lag=np.array([T]),
                             turn_gain=np.array([gain]))
    p = HorizonProblem(fl, np.full((8, 2), 5000.0), np.zeros((0, 5)), 1.0, CostConfig())
    path = p.rollout(np.full(5, u))[0, 0]
    t = np.linspace(0.0, 8.0, 80001)
    rate = gain * GRAVITY_MPS2 * np.tan(u * (1.0 - np.exp(-t / T))) / v
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    for step in range(8):
        exact = psi[(step + 1) * 10000]
        assert path[step, 2] == pytest.approx(exact, abs=2e-3 / LAG_ARCS)  # mean roll per arc
    # without lag the same plan has turned further after the first step
    p0 = HorizonProblem(dataclasses.replace(fl, roll_lag=np.zeros(1)), np.full((8, 2), 5000.0),
                        np.zeros((0, 5)), 1.0, CostConfig())
    assert p0.rollout(np.full(5, u))[0, 0, 0, 2] > path[0, 2] + 0.05


def test_margin_widens_the_separation_terms_of_the_pair():
    # two UAVs 70 m apart flying north: no barrier without margins, a barrier with 2 x 10 m
    fl = fleet([0.0, 70.0], [0.0, 0.0], [0.0, 0.0])
    cfg = CostConfig(terminal_hold_steps=0, w_pull=0.0)
    tgt = np.full((3, 2), 5000.0)
    plain = HorizonProblem(fl, tgt, np.zeros((0, 5)), 1.0, cfg).cost_terms(np.zeros(6)).j_ac
    wide_fl = dataclasses.replace(fl, sep_margin=np.array([10.0, 10.0]))
    wide = HorizonProblem(wide_fl, tgt, np.zeros((0, 5)), 1.0, cfg)
    assert wide.cost_terms(np.zeros(6)).j_ac > plain + 3 * cfg.barrier_weight * 0.9
    np.testing.assert_allclose(wide.terms(np.zeros((1, 6))), terms_reference(wide, np.zeros((1, 6))),
                               rtol=1e-10, atol=1e-10)


def test_fleet_state_takes_the_fields_from_uav_obs_and_checks_them():
    u = UavObs(1, 0.0, 0.0, 200.0, 0.0, 0.0, 30.0, 0.7, 1.0, roll_lag_s=1.1, turn_gain=0.75, sep_margin_m=8.0)
    fs = FleetState.from_obs([u])
    assert fs.roll_lag.tolist() == [1.1] and fs.turn_gain.tolist() == [0.75] and fs.sep_margin.tolist() == [8.0]
    for bad in ({"roll_lag_s": -0.1}, {"turn_gain": 0.0}, {"sep_margin_m": math.nan}):
        with pytest.raises(ValueError, match="FleetState"):
            FleetState.from_obs([dataclasses.replace(u, **bad)])
