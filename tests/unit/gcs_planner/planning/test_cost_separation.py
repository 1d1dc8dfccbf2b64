"""Separation in the horizon cost: J_AC at step midpoints and the [ours] barrier below barrier_m."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.special import erfc

from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_reference import cost_reference, terms_reference
from tests.helpers.determinism import assert_identical
from tests.helpers.planner import cfunc_cost, fleet

NO_BUILDINGS = np.zeros((0, 5))
FAR_TARGET = 5000.0
OLD = dict(barrier_weight=0.0, sep_midpoints=False)  # the J_AC of before the barrier


def _problem(fl, steps, cfg, dt=1.0):
    target = np.full((steps, 2), FAR_TARGET)
    return HorizonProblem(fl, target, NO_BUILDINGS, dt, cfg)


def _close_fleet():
    """Four UAVs within 50 m of each other, the fourth an obstacle row (no camera footprint)."""
    return fleet([0.0, 45.0, -40.0, 20.0], [0.0, 10.0, 30.0, -50.0], [0.0, 3.0, 0.5, 1.5],
                 tan_fov=[1.0, 1.0, 1.0, 1e-9])


def _close_problem(cfg):
    tgt = np.column_stack([np.full(8, 30.0), 20.0 * np.arange(1, 9)])  # L = 5, E = 3
    return HorizonProblem(_close_fleet(), tgt, NO_BUILDINGS, 1.0, cfg)


def test_barrier_off_and_step_ends_only_reproduce_the_old_cost():
    # Values computed with the cost as it was before the barrier (commit b5f1f12), same plans.
    p = _close_problem(CostConfig(**OLD))
    X = np.random.default_rng(7).uniform(p.lower, p.upper, (6, p.dim))
    old_jac = [20.194246961404232, 14.053277450902451, 18.95316417562487, 19.973201715262178,
               20.345835112231523, 21.003466425656548]
    old_total = [1935.7934549584581, 1322.465413081606, 1807.9155253644617, 1918.2161425678735,
                 1959.6291827534442, 2022.7034807466869]
    np.testing.assert_allclose(p.terms(X)[:, 1], old_jac, rtol=1e-12)
    np.testing.assert_allclose(p.cost(X), old_total, rtol=1e-12)
    np.testing.assert_allclose(cost_reference(p, X), old_total, rtol=1e-9)
    # The consts layout of before (it stopped after the hypothesis weights) scores the same.
    pn = _close_problem(CostConfig())
    pn._consts = pn._consts[:-3].copy()
    np.testing.assert_allclose(pn.cost(X), old_total, rtol=1e-12)
    # ...and the default config does not: the barrier is active for these close UAVs.
    assert np.all(_close_problem(CostConfig()).cost(X) > np.asarray(old_total) + 1000.0)


@pytest.mark.parametrize("cfg", [CostConfig(), CostConfig(sep_midpoints=False), CostConfig(barrier_m=90.0,
                                 barrier_weight=3.0, terminal_weight=0.5)], ids=["default", "ends", "wide"])
def test_kernel_equals_reference_with_the_barrier_active(cfg):
    rng = np.random.default_rng(3)
    p = _close_problem(cfg)
    X = rng.uniform(p.lower, p.upper, (200, p.dim))
    kern = p.terms(X)
    ref = terms_reference(p, X)
    np.testing.assert_allclose(kern, ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(p.cost(X), cost_reference(p, X), rtol=1e-9, atol=1e-9)
    old = _close_problem(dataclasses.replace(cfg, **OLD)).terms(X)[:, 1]
    assert np.all(kern[:, 1] > old + 5.0)  # the barrier contributes on every plan
    assert np.ptp(kern[:, 1]) > 10.0  # and discriminates between plans


def test_obstacle_rows_enter_the_barrier():
    # A commanded UAV and an obstacle row 20 m apart, flying parallel: both instants of the one
    # step cost the erfc plus the barrier, as between two commanded UAVs.
    pair = fleet([0.0, 20.0], [0.0, 0.0], [0.0, 0.0], tan_fov=[1.0, 1e-9])
    t = _problem(pair, 1, CostConfig(terminal_hold_steps=0)).cost_terms(np.zeros(2))
    w = CostConfig().barrier_weight
    assert t.j_ac == pytest.approx(2 * (erfc(0.1 * (20.0 - 60.0)) + w * ((60.0 - 20.0) / 10.0) ** 2))
    p = _problem(pair, 1, CostConfig(terminal_hold_steps=0))
    assert terms_reference(p, np.zeros((1, 2)))[0, 1] == pytest.approx(t.j_ac)


def test_a_crossing_between_step_ends_costs_more_than_before():
    # Head-on at 60 m/s closing speed, 10 m apart laterally, one 3 s step: 90 m apart at its
    # start and end (nothing for the old J_AC), 10 m apart at its midpoint.
    pair = fleet([0.0, 10.0], [-45.0, 45.0], [0.0, np.pi])
    cfg = CostConfig(terminal_hold_steps=0)
    p_new = _problem(pair, 1, cfg, dt=3.0)
    p_old = _problem(pair, 1, dataclasses.replace(cfg, **OLD), dt=3.0)
    x = np.zeros(2)
    ends = p_new.predicted_paths(x)[:, 0]
    assert np.linalg.norm(ends[0] - ends[1]) > 90.0  # the positions at the step end are far apart
    old = p_old.cost_terms(x).j_ac
    new = p_new.cost_terms(x).j_ac
    assert old < 1e-3
    end_part = erfc(0.1 * (np.hypot(10.0, 90.0) - 60.0))
    w = cfg.barrier_weight
    assert new == pytest.approx(end_part + erfc(0.1 * (10.0 - 60.0)) + w * 25.0, rel=1e-9)
    assert terms_reference(p_new, x)[0, 1] == pytest.approx(new, rel=1e-9)
    # The midpoint without the barrier already sees the near-collision, the barrier adds 25 w.
    mid_only = _problem(pair, 1, dataclasses.replace(cfg, barrier_weight=0.0), dt=3.0).cost_terms(x).j_ac
    assert mid_only == pytest.approx(end_part + erfc(-5.0), rel=1e-9)


def test_the_barrier_keeps_growing_as_the_distance_shrinks():
    # Two UAVs flying parallel at distance d over one step (both instants at distance d).
    cfg = CostConfig(terminal_hold_steps=0)
    dists = np.arange(0.0, 81.0, 2.0)
    jac = np.array([_problem(fleet([0.0, d], [0.0, 0.0], [0.0, 0.0]), 1, cfg).cost_terms(np.zeros(2)).j_ac
                    for d in dists])
    assert np.all(np.diff(jac) < 0)  # strictly monotonic: closer always costs more
    inc = -np.diff(jac[dists <= 60.0])
    assert np.all(np.diff(inc[::-1]) > 0)  # each metre of shortfall costs more than the last
    expect = 2 * (erfc(0.1 * (dists - 60.0)) + cfg.barrier_weight * np.maximum(60.0 - dists, 0.0) ** 2 / 100.0)
    np.testing.assert_allclose(jac, expect, rtol=1e-12)
    # Where the erfc alone had saturated (10 m vs 40 m cost the same ~2 per instant), the
    # barrier separates them by far more than two unseen steps (2 P / w_ac = 2) per instant.
    j10, j40 = jac[dists == 10.0][0], jac[dists == 40.0][0]
    assert abs(erfc(0.1 * (10.0 - 60.0)) - erfc(0.1 * (40.0 - 60.0))) < 0.01
    assert (j10 - j40) / 2 > 20.0
    # With a 0 weight the old, bounded term comes back.
    flat = _problem(fleet([0.0, 10.0], [0.0, 0.0], [0.0, 0.0]), 1, dataclasses.replace(cfg, barrier_weight=0.0))
    assert flat.cost_terms(np.zeros(2)).j_ac < 4.0


def test_bad_barrier_settings_raise():
    for bad in (dict(barrier_m=-1.0), dict(barrier_weight=-0.1), dict(barrier_m=float("nan")),
                dict(barrier_weight=float("inf"))):
        with pytest.raises(ValueError, match="barrier"):
            CostConfig(**bad)


def test_the_compiled_cfunc_scores_the_barrier_like_the_kernel():
    # The CRO engine calls horizon_cost_cfunc through a function pointer with problem._consts.
    p = _close_problem(CostConfig())
    X = np.ascontiguousarray(np.random.default_rng(5).uniform(p.lower, p.upper, (20, p.dim)))
    f = cfunc_cost(p, X)
    assert_identical(p.cost(X), f, what="the compiled cost kernel called from numba")
    assert np.all(f > _close_problem(CostConfig(**OLD)).cost(X) + 1000.0)
