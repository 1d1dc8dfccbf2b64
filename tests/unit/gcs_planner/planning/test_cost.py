"""Horizon cost (paper eqs. 8-12 corrected): hand-computed terms, kernel vs numpy reference."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.special import erfc

from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_kernel import los_clear_kernel, rollout_kernel
from gcs_planner.planning.cost_reference import cost_reference
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import assert_identical
from tests.helpers.planner import fleet
from uavworld.dynamics import dubins_step
from uavworld.visibility import line_of_sight_clear, visible

# The paper's cost: no terminal extension, no approach term, J_AC sampled at step ends, no barrier.
NO_EXT = CostConfig(terminal_hold_steps=0, w_pull=0.0, barrier_weight=0.0, sep_midpoints=False)
NO_BUILDINGS = np.zeros((0, 5))


def _problem(fl, target, buildings=NO_BUILDINGS, cfg=NO_EXT):
    return HorizonProblem(fl, np.asarray(target, dtype=float), buildings, 1.0, cfg)


def test_one_uav_directly_above_target_scores_minus_c_per_step():
    # Flying north at 30 m/s; the target is predicted right below it at every step.
    fl = fleet([0.0], [0.0], [0.0])
    L = 5
    target = np.column_stack([np.zeros(L), 30.0 * np.arange(1, L + 1)])
    p = _problem(fl, target)
    t = p.cost_terms(np.zeros(L))
    assert t.j_s == pytest.approx(-NO_EXT.c_visible * L)
    assert t.j_ac == 0.0 and t.j_reg == 0.0
    assert t.total == pytest.approx(-10.0 * L)


def test_target_hidden_behind_a_building_costs_p():
    # UAV ends the step 150 m east of the target, a 100 m tall block in between.
    fl = fleet([150.0], [-30.0], [0.0])
    wall = np.array([[60.0, -50.0, 100.0, 50.0, 100.0]])
    p = _problem(fl, [[0.0, 0.0]], wall)
    assert p.cost_terms(np.zeros(1)).j_s == pytest.approx(NO_EXT.p_unseen)
    assert not visible(np.array([150.0, 0.0, 200.0]), np.zeros(2), wall, 1.0)
    # Without the block the same geometry is visible: s = -C exp(-150^2 / (2 sigma^2)).
    p2 = _problem(fl, [[0.0, 0.0]])
    assert p2.cost_terms(np.zeros(1)).j_s == pytest.approx(-10.0 * math.exp(-(150.0**2) / (2 * 100.0**2)))


def test_out_of_footprint_costs_p_and_approach_term():
    fl = fleet([300.0], [-30.0], [0.0])  # 300 m from the target, footprint radius 200 m
    cfg = dataclasses.replace(NO_EXT, w_pull=10.0)
    t = _problem(fl, [[0.0, 0.0]], cfg=cfg).cost_terms(np.zeros(1))
    assert t.j_s == pytest.approx(100.0)
    assert t.j_pull == pytest.approx((300.0 - 200.0) / 200.0)
    assert t.total == pytest.approx(100.0 + 10.0 * 0.5)


def test_two_uavs_at_40_m_anticollision_erfc():
    fl = fleet([0.0, 40.0], [-30.0, -30.0], [0.0, 0.0])
    t = _problem(fl, [[1000.0, 1000.0]]).cost_terms(np.zeros(2))
    assert t.j_ac == pytest.approx(erfc(0.1 * (40.0 - 60.0)))
    assert t.j_ac == pytest.approx(1.9953, abs=1e-4)
    assert t.total == pytest.approx(100.0 + 100.0 * 1.99532226)


def test_roll_smoothness_hand_value():
    phi_max = 0.5
    fl = fleet([0.0], [0.0], [0.0], roll=0.1, roll_limit=phi_max)
    p = _problem(fl, np.full((3, 2), 5000.0))
    t = p.cost_terms(np.array([0.2, -0.1, -0.1]))
    # ((0.2-0.1)/0.5)^2 + ((-0.1-0.2)/0.5)^2 + 0 = 0.04 + 0.36
    assert t.j_reg == pytest.approx(0.4)
    assert t.total == pytest.approx(3 * 100.0 + 5.0 * 0.4)


def test_layout_is_row_major_n_by_l():
    fl = fleet([0.0, 500.0], [0.0, 0.0], [0.0, 0.0])
    p = _problem(fl, np.full((3, 2), 5000.0))
    x = np.array([0.3, 0.3, 0.3, 0.0, 0.0, 0.0])  # UAV 1 turns, UAV 2 flies straight
    paths = p.predicted_paths(x)
    assert paths.shape == (2, 3, 2)
    assert paths[1, 2, 0] == pytest.approx(500.0) and paths[1, 2, 1] == pytest.approx(90.0)
    assert paths[0, 2, 0] > 1.0  # positive roll turns right (east) from north


def _urban_problem(cfg, rng, n=3, L=5):
    sc = load_scenario("urban1")
    b = sc.buildings
    # Target near the first building so shadows are in play.
    t0 = np.array([b[0, 2] + 15.0, 0.5 * (b[0, 1] + b[0, 3])])
    target = t0 + np.arange(1, L + cfg.terminal_hold_steps + 1)[:, None] * np.array([0.0, 15.0])
    fl = fleet(t0[0] + rng.uniform(-200, 200, n), t0[1] + rng.uniform(-200, 200, n), rng.uniform(-3, 3, n))
    return HorizonProblem(fl, target, b, 1.0, cfg), sc


@pytest.mark.parametrize("cfg", [NO_EXT, CostConfig()], ids=["paper", "default"])
def test_vectorised_cost_equals_loop_and_numpy_reference(cfg):
    rng = np.random.default_rng(0)
    p, _ = _urban_problem(cfg, rng)
    X = rng.uniform(p.lower, p.upper, (300, p.dim))
    batch = p.cost(X)
    loop = np.array([p.cost(x)[0] for x in X])
    ref = cost_reference(p, X)
    np.testing.assert_allclose(batch, loop, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(batch, ref, rtol=1e-9, atol=1e-9)
    assert np.ptp(batch) > 10.0  # the cost actually discriminates between plans


def test_compiled_rollout_matches_dubins_step():
    rng = np.random.default_rng(1)
    N, L = 4, 6
    uav = np.zeros((N, 10))
    uav[:, 0:3] = rng.uniform(-100, 100, (N, 3))
    uav[:, 3] = rng.uniform(20, 35, N)
    uav[:, 8] = math.radians(45)
    x = rng.uniform(-0.8, 0.8, N * L)
    x[3] = 0.0  # straight branch
    out = np.empty((N, L + 2, 3))
    rollout_kernel(x, uav, L, L + 2, 1.0, 0.0, 0.0, out)
    e, n, psi = uav[:, 0].copy(), uav[:, 1].copy(), uav[:, 2].copy()
    U = np.clip(x.reshape(N, L), -uav[:, 8:9], uav[:, 8:9])
    for l in range(L + 2):
        e, n, psi = dubins_step(e, n, psi, U[:, min(l, L - 1)], uav[:, 3], 1.0)
        np.testing.assert_allclose(out[:, l, 0], e, atol=1e-9)
        np.testing.assert_allclose(out[:, l, 1], n, atol=1e-9)
        np.testing.assert_allclose(np.cos(out[:, l, 2] - psi), 1.0, atol=1e-12)


def test_compiled_slab_matches_reference_line_of_sight():
    rng = np.random.default_rng(2)
    boxes = load_scenario("urban1").buildings
    S = np.column_stack([rng.uniform(0, 1500, (4000, 2)), rng.uniform(20, 250, 4000)])
    T = np.column_stack([rng.uniform(0, 1500, (4000, 2)), np.full(4000, 0.5)])
    ref = line_of_sight_clear(S, T, boxes)
    fast = np.array([los_clear_kernel(*s, *t, boxes, boxes.shape[0]) for s, t in zip(S, T)])
    assert_identical(ref, fast, what="the compiled line-of-sight kernel")
    assert 0.05 < ref.mean() < 0.98  # both outcomes are exercised


def test_visibility_raster_agrees_with_exact_test():
    rng = np.random.default_rng(3)
    cfg = dataclasses.replace(CostConfig(), visibility="raster")
    p, sc = _urban_problem(cfg, rng)
    agree, total, blocked = 0, 0, 0
    for j in range(p.n_steps):
        t = p.target_pred[j]
        r = 200.0 * np.sqrt(rng.uniform(0, 1, 2000))
        a = rng.uniform(0, 2 * np.pi, 2000)
        xy = t + np.column_stack([r * np.cos(a), r * np.sin(a)])
        exact = line_of_sight_clear(np.column_stack([xy, np.full(2000, 200.0)]), np.array([t[0], t[1], 0.5]),
                                    sc.buildings)
        fast = p.raster_clear(j, xy)
        agree += int(np.sum(exact == fast))
        total += exact.size
        blocked += int(np.sum(~exact))
    assert blocked > 0.05 * total  # shadows present
    assert agree / total > 0.99
    # And the raster cost equals the exact cost for almost all random plans.
    exact_p = HorizonProblem(p.fleet, p.target_pred, sc.buildings, 1.0, CostConfig())
    X = rng.uniform(p.lower, p.upper, (500, p.dim))
    assert np.mean(np.isclose(p.cost(X), exact_p.cost(X))) > 0.97


def test_bad_inputs_raise():
    fl = fleet([0.0], [0.0], [0.0])
    with pytest.raises(ValueError):
        _problem(fl, [[math.nan, 0.0]])
    p = _problem(fl, [[0.0, 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError):
        p.cost(np.zeros((3, 5)))
    with pytest.raises(ValueError):
        CostConfig(visibility="magic")


def test_target_hypotheses_average_the_observation_and_approach_terms():
    # One UAV flying north over a target that goes straight (hypothesis 0, seen at every step)
    # or east far out of the footprint (hypothesis 1, never seen): J_s and J_pull are the
    # weighted means of the two single-hypothesis problems; J_AC and J_reg do not change.
    fl = fleet([0.0], [0.0], [0.0])
    L = 5
    steps = np.arange(1, L + 1)
    straight = np.column_stack([np.zeros(L), 30.0 * steps])
    away = np.column_stack([400.0 + 15.0 * steps, np.zeros(L)])
    cfg = dataclasses.replace(NO_EXT, w_pull=10.0)
    both = HorizonProblem(fl, np.stack([straight, away]), NO_BUILDINGS, 1.0, cfg, target_weights=[3.0, 1.0])
    np.testing.assert_allclose(both.target_weights, [0.75, 0.25])
    np.testing.assert_array_equal(both.target_pred, straight)  # hypothesis 0 is the nominal forecast
    x = np.full(L, 0.1)
    t0 = _problem(fl, straight, cfg=cfg).cost_terms(x)
    t1 = _problem(fl, away, cfg=cfg).cost_terms(x)
    t = both.cost_terms(x)
    assert t1.j_s == pytest.approx(100.0 * L) and t0.j_s < 0.0
    assert t.j_s == pytest.approx(0.75 * t0.j_s + 0.25 * t1.j_s)
    assert t.j_pull == pytest.approx(0.75 * t0.j_pull + 0.25 * t1.j_pull) and t1.j_pull > 0.0
    assert t.j_reg == pytest.approx(t0.j_reg)
    with pytest.raises(ValueError):
        HorizonProblem(fl, np.stack([straight, away]), NO_BUILDINGS, 1.0, cfg, target_weights=[1.0])
    with pytest.raises(ValueError):
        HorizonProblem(fl, np.stack([straight, away]), NO_BUILDINGS, 1.0, cfg, target_weights=[0.0, 0.0])


@pytest.mark.parametrize("visibility", ["exact", "raster"])
def test_compiled_cost_equals_reference_with_three_hypotheses_among_buildings(visibility):
    rng = np.random.default_rng(3)
    cfg = CostConfig(visibility=visibility)
    p1, sc = _urban_problem(cfg, rng)
    S = p1.n_steps
    hyps = np.stack([p1.target_pred, p1.target_pred + [[25.0, -10.0]], p1.target_pred + [[-40.0, 5.0]]])
    p = HorizonProblem(p1.fleet, hyps, sc.buildings, 1.0, cfg, target_weights=[0.5, 0.25, 0.25])
    assert p._tgt_flat.shape == (3 * S, 2)
    X = rng.uniform(p.lower, p.upper, (300, p.dim))
    fast = p.cost(X)
    assert np.ptp(fast) > 10.0
    if visibility == "exact":
        np.testing.assert_allclose(fast, cost_reference(p, X), rtol=1e-9, atol=1e-9)
    else:  # the raster of each virtual step agrees with the exact test for nearly every plan
        exact = HorizonProblem(p1.fleet, hyps, sc.buildings, 1.0, CostConfig(), target_weights=[0.5, 0.25, 0.25])
        assert np.mean(np.isclose(fast, exact.cost(X))) > 0.97
