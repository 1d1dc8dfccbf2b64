"""RHC planner: determinism, bounds, UAV set changes, warm start, and a short closed loop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs_planner.planning.methods import default_config, make_planner
from gcs_planner.planning.rhc import PlannerConfig, evaluate_plan_terms, shift_plan
from gcs_planner.tracking.forecast import target_hypotheses
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import (
    assert_identical,
    assert_same_outcome,
    check_seed_determinism,
    fields,
)
from tests.helpers.planner import fix, run_loop, uav_obs


@pytest.fixture(scope="module")
def truth_scenario():
    """The whole scenario (map + truth): only the simulated world may see it."""
    return load_scenario("urban1")


@pytest.fixture(scope="module")
def scenario(truth_scenario):
    """What the planner is given: the map alone."""
    return truth_scenario.map


def _cfg(scenario, method="cro", **kw):
    cfg = default_config(method, scenario)
    return dataclasses.replace(cfg, max_evals=600, max_time_s=None, **kw)


def _uavs():
    return [uav_obs(1, 600.0, 600.0, yaw=0.3), uav_obs(2, 800.0, 650.0, yaw=-1.0),
            uav_obs(3, 700.0, 500.0, yaw=2.0, roll=0.2)]


def _fixes(t=0.0):
    return [fix(t, [700.0, 600.0], vel=[15.0, 0.0], sysid=1), fix(t, [702.0, 598.0], vel=[15.0, 0.0], sysid=2)]


def test_same_seed_same_decision(scenario):
    def decisions(seed):
        p = make_planner("cro", scenario, np.random.default_rng(seed), _cfg(scenario))
        return [p.decide(t, _uavs(), _fixes(t)) for t in (0.0, 1.0)]

    runs = check_seed_determinism(decisions, 7, other_seed=8,
                                  key=lambda ds: [fields("plan", "cost", "nfev")(d) for d in ds],
                                  differ_key=lambda ds: ds[-1].plan)
    assert all(590 <= d.nfev <= 600 for d in runs.same[0])


def test_decision_shapes_bounds_and_terms(scenario):
    uavs = _uavs()
    uavs[1] = dataclasses.replace(uavs[1], roll_limit_rad=math.radians(20.0))
    p = make_planner("cro", scenario, np.random.default_rng(0), _cfg(scenario))
    d = p.decide(0.0, uavs, _fixes())
    L = p.config.horizon_steps
    assert d.sysids == (1, 2, 3)
    assert d.plan.shape == (3, L) and d.predicted_paths.shape == (3, L, 2)
    assert d.target_pred.shape == (L, 2) and d.target_cov.shape == (L, 2, 2)
    assert d.target_est.shape == (6,) and d.target_est_cov.shape == (6, 6)
    E = p.config.cost.terminal_hold_steps  # the default forecast: mean + two turning tracks
    assert d.info["target_hypotheses"].shape == (2, L + E, 2)
    np.testing.assert_array_equal(p.last_problem.target_hyps[1:], d.info["target_hypotheses"])
    np.testing.assert_array_equal(d.roll_cmd, d.plan[:, 0])
    lim = np.array([u.roll_limit_rad for u in uavs])[:, None]
    assert np.all(np.abs(d.plan) <= lim + 1e-12)
    assert np.all(np.abs(d.plan[1]) <= math.radians(20.0) + 1e-12)
    terms = evaluate_plan_terms(p.last_problem, d.plan)
    assert terms.total == pytest.approx(d.cost)
    assert d.info["J_s"] == pytest.approx(terms.j_s)
    hist = d.info["history"]
    assert hist.shape[1] == 2 and hist[-1, 0] == d.nfev and hist[-1, 1] == pytest.approx(d.cost)
    assert "reactions" in d.info["optimizer"]


def test_handles_uav_set_changes_and_warm_start(scenario):
    p = make_planner("cro", scenario, np.random.default_rng(1), _cfg(scenario))
    d0 = p.decide(0.0, _uavs(), _fixes(0.0))
    # UAV 2 drops out; the others keep their warm start (shifted plans) by sysid.
    two = [_uavs()[0], _uavs()[2]]
    pop = p._initial_population(
        type(p.last_problem)(type(p.last_problem.fleet).from_obs(two), p.last_problem.target_pred,
                             p.buildings, 1.0, p.config.cost),
        type(p.last_problem.fleet).from_obs(two),
    )
    np.testing.assert_allclose(pop[0].reshape(2, -1), shift_plan(d0.plan[[0, 2]]))
    d1 = p.decide(1.0, two, [])
    assert d1.sysids == (1, 3) and d1.plan.shape == (2, 5)
    # It comes back (in another order) and is planned again.
    d2 = p.decide(2.0, list(reversed(_uavs())), _fixes(2.0))
    assert d2.sysids == (3, 2, 1) and d2.plan.shape == (3, 5)
    d3 = p.decide(3.0, [], [])
    assert d3.sysids == () and d3.roll_cmd.shape == (0,)


def test_shared_initial_population_across_methods(scenario):
    def initial_population(method):
        p = make_planner(method, scenario, np.random.default_rng(3), _cfg(scenario, method))
        p.decide(0.0, _uavs(), _fixes())
        return p._initial_population(p.last_problem, p.last_problem.fleet)

    assert_same_outcome(lambda: initial_population("cro"), lambda: initial_population("random"),
                        key=lambda X: X[2:], names=("cro", "random"))


def test_the_shared_population_has_the_rows_each_optimizer_takes(scenario):
    from gcs_planner.optimizers import OPTIMIZERS, CMAESConfig, CROConfig, PSOConfig
    from gcs_planner.planning.methods import METHODS

    assert set(METHODS) == set(OPTIMIZERS) | {"lgvf"}
    for method in ("cro", "ga", "pso", "cmaes", "random"):  # 100 rows by default, for every method
        assert make_planner(method, scenario, np.random.default_rng(0), _cfg(scenario, method))._init_rows == 100
    for method, opt, rows in (("cro", CROConfig(pop_size=20), 20), ("pso", PSOConfig(swarm_size=30), 30),
                              ("cmaes", CMAESConfig(init_size=40, popsize=8), 40)):
        cfg = _cfg(scenario, method, optimizer=opt)
        assert make_planner(method, scenario, np.random.default_rng(0), cfg)._init_rows == rows
    assert make_planner("cro", scenario, np.random.default_rng(0),
                        _cfg(scenario, init_rows=10))._init_rows == 10  # capped by the planner's own


def test_no_estimate_searches_and_unknown_method_raises(scenario):
    from gcs_planner.planning.fleet_state import FleetState
    from gcs_planner.planning.search.searcher import Searcher

    cfg = _cfg(scenario)
    p = make_planner("cro", scenario, np.random.default_rng(0), cfg)
    uavs = _uavs()
    d = p.decide(0.0, uavs, [])
    fresh = Searcher(scenario, cfg.search, cfg.estimator.nominal_speed_mps, cfg.sample_time_s)
    np.testing.assert_allclose(d.roll_cmd, fresh.rolls(0.0, FleetState.from_obs(uavs), "prior")[0])
    assert d.nfev == 0 and d.info["no_target_estimate"] and d.info["search"]
    with pytest.raises(KeyError):
        make_planner("simplex", scenario, np.random.default_rng(0))
    with pytest.raises(ValueError):
        PlannerConfig(horizon_steps=0)


def test_short_closed_loop_keeps_target_and_separation(scenario, truth_scenario):
    cfg = dataclasses.replace(default_config("cro", scenario), max_evals=2000, max_time_s=None)
    planner = make_planner("cro", scenario, np.random.default_rng(0), cfg)
    visible, min_sep = run_loop(truth_scenario, planner, 20, seed=0)
    assert visible >= 17
    assert min_sep > 50.0


def test_lgvf_via_factory(scenario):
    p = make_planner("lgvf", scenario, np.random.default_rng(0))
    d = p.decide(0.0, _uavs(), _fixes())
    assert p.method == "lgvf" and d.nfev == 0 and d.plan.shape == (3, 5)


def test_cro_reads_table1_energies_in_the_planners_energy_unit_and_nothing_else_changes(scenario):
    from gcs_planner.optimizers import OPTIMIZERS, CROConfig
    from gcs_planner.planning.methods import CRO_ENERGY_UNIT

    cro = default_config("cro", scenario).optimizer
    assert cro == dataclasses.replace(CROConfig(), energy_unit=CRO_ENERGY_UNIT) and CRO_ENERGY_UNIT == 100.0
    for m in ("ga", "pso", "cmaes", "random"):  # the other optimizers keep their own defaults
        assert default_config(m, scenario).optimizer == OPTIMIZERS[m].config_type()
    # The unit changes CRO's decisions (same seed, same problem, same initial population) ...
    raw = _cfg(scenario, optimizer=dataclasses.replace(cro, energy_unit=1.0))
    d_new, d_raw = (make_planner("cro", scenario, np.random.default_rng(3), c).decide(0.0, _uavs(), _fixes())
                    for c in (_cfg(scenario), raw))
    assert not np.array_equal(d_new.plan, d_raw.plan)
    # ... and a GA planner's decision is the same whatever CRO's unit is (scoped override).
    from tools.closed_loop import apply_overrides

    ga_cfg = apply_overrides(_cfg(scenario, "ga"), (("cro.energy_unit", "1"),), "ga")

    def ga_decision(cfg):
        return make_planner("ga", scenario, np.random.default_rng(3), cfg).decide(0.0, _uavs(), _fixes())

    assert_same_outcome(lambda: ga_decision(_cfg(scenario, "ga")), lambda: ga_decision(ga_cfg),
                        key=lambda d: d.plan, names=("ga", "ga with cro.energy_unit=1"))


def _windy(uavs, we, wn):
    return [dataclasses.replace(u, wind_east_mps=we, wind_north_mps=wn) for u in uavs]


def test_planner_rolls_the_fleet_out_in_the_estimated_wind(scenario):
    """The cost's roll-out drifts by wind x t in the ground station's wind estimate; no estimate
    (the fields' default 0) is the calm roll-out."""
    from gcs_planner.planning.cost import HorizonProblem
    from gcs_planner.planning.cost_reference import cost_reference

    calm = make_planner("cro", scenario, np.random.default_rng(5), _cfg(scenario))
    windy = make_planner("cro", scenario, np.random.default_rng(5), _cfg(scenario))
    # Per-vehicle estimates scatter about one field; the planner rolls out in their mean.
    est = [(12.0, -6.0), (13.0, -5.0), (11.0, -7.0)]
    uavs_w = [dataclasses.replace(u, wind_east_mps=e, wind_north_mps=n) for u, (e, n) in zip(_uavs(), est)]
    d_calm = calm.decide(0.0, _uavs(), _fixes())
    d_wind = windy.decide(0.0, uavs_w, _fixes())
    pc, pw = calm.last_problem, windy.last_problem
    assert pc.wind == (0.0, 0.0) and pw.wind == pytest.approx((12.0, -6.0))
    assert d_wind.info["wind_east_mps"] == pytest.approx(12.0)
    # Same plan rolled out in both problems: positions differ by wind * t at every step.
    X = np.random.default_rng(0).uniform(pc.lower, pc.upper, size=(4, pc.dim))
    rc, rw = pc.rollout(X), pw.rollout(X)
    t = pc.dt_s * np.arange(1, pc.n_steps + 1)
    np.testing.assert_allclose(rw[..., 0] - rc[..., 0], np.broadcast_to(12.0 * t, rc.shape[:-1]), atol=1e-9)
    np.testing.assert_allclose(rw[..., 1] - rc[..., 1], np.broadcast_to(-6.0 * t, rc.shape[:-1]), atol=1e-9)
    np.testing.assert_allclose(rw[..., 2], rc[..., 2])  # the wind moves the vehicle, not its heading
    # The compiled cost the optimizers call uses the same wind as the reference roll-out.
    np.testing.assert_allclose(pw.cost(X), cost_reference(pw, X), rtol=1e-9, atol=1e-6)
    assert not np.allclose(pw.cost(X), pc.cost(X))
    # The decision's predicted paths are the windy roll-out of the chosen plan.
    np.testing.assert_allclose(d_wind.predicted_paths, pw.predicted_paths(d_wind.plan.reshape(-1)))
    # Zero wind is the calm problem exactly (the planner before it read the wind).
    ref = HorizonProblem(pc.fleet, pc.target_hyps, pc.buildings, pc.dt_s, pc.config,
                         target_weights=pc.target_weights)
    np.testing.assert_array_equal(ref.cost(X), pc.cost(X))
    zero = make_planner("cro", scenario, np.random.default_rng(5), _cfg(scenario))
    d_zero = zero.decide(0.0, _windy(_uavs(), 0.0, 0.0), _fixes())
    assert_identical(d_calm.plan, d_zero.plan, what="the same seed's plan in zero wind")
    # Before any target fix the fleet holds its roll, and its predicted paths drift too.
    hold_c = make_planner("cro", scenario, np.random.default_rng(5), _cfg(scenario)).decide(0.0, _uavs(), [])
    hold_w = make_planner("cro", scenario, np.random.default_rng(5), _cfg(scenario)).decide(
        0.0, _windy(_uavs(), 10.0, 0.0), [])
    L = hold_c.plan.shape[1]
    np.testing.assert_allclose(hold_w.predicted_paths[..., 0] - hold_c.predicted_paths[..., 0],
                               np.broadcast_to(10.0 * np.arange(1, L + 1), (3, L)), atol=1e-9)


def test_fleet_wind_averages_commanded_vehicles_and_rejects_non_finite():
    from gcs_planner.planning.rhc import fleet_wind

    uavs = _windy(_uavs(), 4.0, 2.0)
    lost = dataclasses.replace(uav_obs(101, 0.0, 0.0), tan_fov=0.0)  # an obstacle row, no estimate
    assert fleet_wind(uavs + [lost]) == pytest.approx((4.0, 2.0))
    assert fleet_wind([]) == (0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        fleet_wind(_windy(_uavs(), math.nan, 0.0))


def _straight_forecast(S=8, v=(15.0, 0.0), p0=(100.0, 200.0), pos_var=(400.0, 100.0)):
    t = np.arange(1, S + 1)[:, None]
    xs = np.zeros((S, 6))
    xs[:, :2] = np.asarray(p0) + t * np.asarray(v)
    xs[:, 2:4] = v
    Ps = np.zeros((S, 6, 6))
    Ps[:, 0, 0], Ps[:, 1, 1] = pos_var
    x0 = np.array([*p0, *v, 0.0, 0.0])
    return xs, Ps, x0


def test_turn_hypotheses_keep_speed_and_turn_by_the_angle_over_the_window():
    cfg = PlannerConfig(forecast="turns", forecast_turns_deg=(90.0,), forecast_mean_weight=0.5)
    xs, Ps, x0 = _straight_forecast()
    hyps, q = target_hypotheses(cfg, xs, Ps, x0, 1.0)
    assert hyps.shape == (3, 8, 2)
    np.testing.assert_array_equal(hyps[0], xs[:, :2])  # the mean forecast first
    np.testing.assert_allclose(q, [0.5, 0.25, 0.25])
    for h, sign in ((1, 1.0), (2, -1.0)):
        path = np.vstack([x0[:2], hyps[h]])
        steps = np.diff(path, axis=0)
        # A constant-turn arc: every 1 s chord is 15 m x sinc, and the heading of the chord
        # turns by 90/8 degrees per step (counter-clockwise for +, ENU), 90 - 90/16 in total.
        np.testing.assert_allclose(np.hypot(*steps.T), 15.0 * np.sinc(np.radians(90 / 8) / (2 * np.pi)), rtol=1e-9)
        heading = np.degrees(np.unwrap(np.arctan2(steps[:, 1], steps[:, 0])))
        np.testing.assert_allclose(np.diff(heading), sign * 90.0 / 8, atol=1e-9)
        assert heading[-1] - heading[0] == pytest.approx(sign * (90.0 - 90.0 / 8))
    assert hyps[1, -1, 1] > 250.0 and hyps[2, -1, 1] < 150.0  # from y = 200 heading east: + goes north


def test_sigma_hypotheses_sit_on_the_covariance_axes_and_mean_alone_is_the_paper():
    xs, Ps, x0 = _straight_forecast()
    hyps, q = target_hypotheses(PlannerConfig(forecast="sigma", forecast_spread=2.0), xs, Ps, x0, 1.0)
    assert hyps.shape == (5, 8, 2) and q.sum() == pytest.approx(1.0)
    offsets = np.sort(np.abs(hyps[1:] - hyps[0]).max(axis=(1, 2)))
    np.testing.assert_allclose(offsets, [20.0, 20.0, 40.0, 40.0])  # 2 sigma: 2 x 10 m and 2 x 20 m
    np.testing.assert_allclose(hyps[1:].mean(axis=0), hyps[0])  # symmetric about the mean
    mean_only, q1 = target_hypotheses(PlannerConfig(forecast="mean"), xs, Ps, x0, 1.0)
    assert mean_only.shape == (1, 8, 2) and q1.tolist() == [1.0]
    with pytest.raises(ValueError):
        PlannerConfig(forecast="oracle")
    with pytest.raises(ValueError):
        PlannerConfig(forecast_mean_weight=0.0)


def test_street_hypotheses_turn_at_openings_and_stay_on_free_ground():
    from gcs_planner.planning.search.belief import TargetBelief
    from gcs_planner.tracking.streets import StreetMap
    from uavworld.map import load_map

    city = load_map("downtown")
    sm = StreetMap(TargetBelief(city, cell_m=20.0, street_margin_m=5.0, speed_mps=15.0, p_miss=0.2))
    cells = np.argwhere(sm.free)
    n_tracks = 0
    for i, j in cells[:: max(1, len(cells) // 40)]:
        p = np.array([sm.x0 + i * sm.dx, sm.y0 + j * sm.dy])
        for v in ([15.0, 0.0], [0.0, -15.0]):
            for h in sm.hypotheses(p, np.array(v), 8, 1.0).values():
                n_tracks += 1
                assert h.shape == (8, 2)
                steps = np.hypot(*np.diff(np.vstack([p, h]), axis=0).T)
                assert np.all(steps <= 15.0 + 1e-9)  # never faster than the estimate
                assert sm.is_free(h[1:]).all()  # the track keeps to the streets (held at a dead end)
    assert n_tracks > 20
    assert sm.hypotheses(np.array([500.0, 500.0]), np.array([0.2, 0.0]), 8, 1.0) == {}  # stopped: none
    # in an open square both sides are open at once: no street track (the caller turns at a rate)
    from scipy.ndimage import binary_erosion

    sq = StreetMap(TargetBelief(load_map("urban1"), cell_m=20.0, street_margin_m=5.0, speed_mps=15.0, p_miss=0.2))
    core = np.argwhere(binary_erosion(sq.free, np.ones((9, 9), dtype=bool)))
    assert len(core) > 0
    i, j = core[len(core) // 2]
    assert sq.hypotheses(np.array([sq.x0 + i * sq.dx, sq.y0 + j * sq.dy]), np.array([15.0, 0.0]), 8, 1.0) == {}
    cfg = PlannerConfig(forecast="streets")
    xs = np.column_stack([np.arange(1, 9) * 15.0 + 490.0, np.full(8, 1210.0), np.full(8, 15.0), np.zeros(8)])
    hyps, q = target_hypotheses(cfg, xs, np.tile(np.eye(4), (8, 1, 1)), np.array([490.0, 1210.0, 15.0, 0.0]), 1.0, sm)
    assert hyps.shape[0] == 3 and math.isclose(q.sum(), 1.0)
