"""Contract every optimizer keeps: determinism, budget, bounds, init rows, beats random search."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs_planner.optimizers import (
    OPTIMIZERS,
    Budget,
    CMAESConfig,
    CROConfig,
    OptimizeResult,
    Problem,
    make_optimizer,
    minimize,
)
from tests.helpers.determinism import assert_differ, assert_identical, assert_same_runs, fields
from tests.helpers.optim import DIM, LOWER, SHIFT, UPPER, counting_problem, rastrigin, sphere

ALL = ["cro", "ga", "pso", "cmaes", "random"]
REAL = ["cro", "ga", "pso", "cmaes"]


def test_registry_has_every_optimizer() -> None:
    assert set(ALL) <= set(OPTIMIZERS)


#: What a seed determines in an OptimizeResult (not elapsed_s, a wall time).
SEEDED = fields("x", "fun", "nfev", "nit", "history")


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_result(name: str) -> None:
    p, _ = counting_problem(rastrigin)
    assert_same_runs(lambda: minimize(p, name, Budget(max_evals=600), np.random.default_rng(7)), key=SEEDED)


@pytest.mark.parametrize("name", ALL)
def test_different_seeds_differ(name: str) -> None:
    p, _ = counting_problem(rastrigin)
    a, b = (minimize(p, name, Budget(max_evals=600), np.random.default_rng(seed)) for seed in (1, 2))
    assert_differ(a, b, key=lambda r: r.x)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("max_evals", [1, 7, 99, 100, 101, 333])
def test_budget_never_exceeded(name: str, max_evals: int) -> None:
    p, counter = counting_problem(sphere)
    res = minimize(p, name, Budget(max_evals=max_evals), np.random.default_rng(3))
    assert counter.rows == res.nfev <= max_evals
    # CRO may leave one evaluation unused when its next reaction needs two.
    assert res.nfev >= max_evals - (1 if name == "cro" else 0)
    assert res.stop_reason == "max_evals" and res.success
    assert res.history.shape[1] == 2 and res.history[-1, 0] == res.nfev


@pytest.mark.parametrize("name", ALL)
def test_bounds_respected_when_the_optimum_is_outside(name: str) -> None:
    lower = np.linspace(-1.0, 0.0, DIM)
    upper = lower + np.linspace(0.1, 2.0, DIM)
    target = upper + 0.3  # optimum outside the box: pushes every method onto the bounds

    p, counter = counting_problem(lambda X: ((X - target) ** 2).sum(axis=1), lower, upper)
    res = minimize(p, name, Budget(max_evals=1500), np.random.default_rng(0))
    assert counter.rows == res.nfev  # the counter asserted the bounds on every row
    assert np.all(res.x >= lower) and np.all(res.x <= upper)


@pytest.mark.parametrize("name", REAL)
@pytest.mark.parametrize("fun", [sphere, rastrigin], ids=["sphere", "rastrigin"])
def test_beats_random_search_at_equal_budget(name: str, fun) -> None:
    # The planner's default budget (CRO with Table 1's InitialKE = 200 spends roughly its
    # first 2000 evaluations random-walking while the kinetic energy drains to the buffer,
    # so a smaller budget would not show its real advantage). CMA-ES, whose pycma
    # overhead is ~1 ms per generation, is compared at 2000 to keep the test fast;
    # random search always gets the same budget as the method it is compared with.
    p, _ = counting_problem(fun)
    budget = Budget(max_evals=2000 if name == "cmaes" else 5000)
    seeds = range(3)
    init = [LOWER + (UPPER - LOWER) * np.random.default_rng(100 + s).random((100, DIM)) for s in seeds]
    mine = np.mean([minimize(p, name, budget, np.random.default_rng(s), init=init[s]).fun for s in seeds])
    rand = np.mean([minimize(p, "random", budget, np.random.default_rng(s), init=init[s]).fun for s in seeds])
    assert mine < 0.5 * rand, (name, mine, rand)


@pytest.mark.parametrize("name", ALL)
def test_init_rows_are_evaluated_first_and_fill_is_uniform(name: str) -> None:
    p, _ = counting_problem(sphere)
    init = np.vstack([SHIFT, np.zeros(DIM)])
    opt = make_optimizer(name, p, np.random.default_rng(0), budget=Budget(500), init=init)
    X = opt.ask()
    assert np.array_equal(X[:2], init)
    assert X.shape[0] > 2 and np.all(X >= LOWER) and np.all(X <= UPPER)
    opt.tell(X, p.fun(X))
    x, f = opt.best
    assert f == 0.0 and np.array_equal(x, SHIFT)


@pytest.mark.parametrize("name", ALL)
def test_warm_start_is_kept_as_best_or_improved(name: str) -> None:
    p, _ = counting_problem(rastrigin)
    warm = SHIFT + 0.01
    f_warm = float(p.fun(warm[None])[0])
    cold = minimize(p, name, Budget(400), np.random.default_rng(5))
    hot = minimize(p, name, Budget(400), np.random.default_rng(5), init=warm[None])
    assert hot.fun <= f_warm < cold.fun


@pytest.mark.parametrize("name", ALL)
def test_history_is_monotone_and_ends_at_the_result(name: str) -> None:
    p, _ = counting_problem(rastrigin)
    res = minimize(p, name, Budget(900), np.random.default_rng(4))
    h = res.history
    assert np.all(np.diff(h[:, 0]) > 0) and np.all(np.diff(h[:, 1]) <= 0)
    assert h[-1, 1] == res.fun == float(p.fun(res.x[None])[0])
    assert isinstance(res, OptimizeResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.fun = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("name", ALL)
def test_target_stops_early(name: str) -> None:
    p, counter = counting_problem(sphere)
    res = minimize(p, name, Budget(5000, target=1e9), np.random.default_rng(0))
    assert res.stop_reason == "target" and res.nfev == counter.rows < 5000


def test_time_guard_stops() -> None:
    p, _ = counting_problem(sphere)
    res = minimize(p, "cro", Budget(10**9, max_time_s=0.05), np.random.default_rng(0))
    assert res.stop_reason == "max_time" and res.nfev < 10**9


def test_bad_inputs_raise_clear_errors() -> None:
    p, _ = counting_problem(sphere)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="rows"):
        make_optimizer("cro", p, rng, budget=Budget(100), init=np.zeros((101, DIM))).ask()
    with pytest.raises(ValueError, match="shape"):
        make_optimizer("ga", p, rng, budget=Budget(100), init=np.zeros((3, DIM + 1))).ask()
    with pytest.raises(KeyError, match="unknown optimizer"):
        make_optimizer("nope", p, rng, budget=Budget(100))
    with pytest.raises(TypeError):
        make_optimizer("ga", p, rng, budget=Budget(100), config=CROConfig())
    with pytest.raises(ValueError):
        Budget(max_evals=0)
    with pytest.raises(ValueError):
        Problem(sphere, UPPER, LOWER)
    opt = make_optimizer("pso", p, rng, budget=Budget(300))
    X = opt.ask()
    with pytest.raises(RuntimeError):
        opt.ask()
    f = p.fun(X)
    f[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        opt.tell(X, f)


@pytest.mark.parametrize("isolate", [False, True])
def test_cmaes_leaves_the_global_numpy_rng_alone(isolate: bool) -> None:
    p, _ = counting_problem(rastrigin)
    cfg = CMAESConfig(isolate_global_rng=isolate)
    np.random.seed(123)
    before = np.random.get_state()
    a = minimize(p, "cmaes", Budget(1500), np.random.default_rng(9), config=cfg)
    after = np.random.get_state()
    assert np.array_equal(after[1], before[1]) and after[2] == before[2]
    np.random.seed(999)  # a different global state must not change the result
    b = minimize(p, "cmaes", Budget(1500), np.random.default_rng(9), config=cfg)
    assert_identical(fields("x", "fun")(a), fields("x", "fun")(b), what="the run after another global seed")


def test_cmaes_restarts_spend_the_whole_budget_without_touching_the_global_rng() -> None:
    p, counter = counting_problem(lambda X: np.round(((X - SHIFT) ** 2).sum(axis=1), 1))  # plateaus
    np.random.seed(5)
    before = np.random.get_state()
    res = minimize(p, "cmaes", Budget(3000), np.random.default_rng(1))
    after = np.random.get_state()
    assert res.info["restarts"] >= 1 and res.nfev == counter.rows == 3000
    assert np.array_equal(after[1], before[1]) and after[2] == before[2]


def test_cmaes_writes_no_files(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    p, _ = counting_problem(sphere)
    minimize(p, "cmaes", Budget(300), np.random.default_rng(0))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ALL)
def test_init_rows_is_the_most_rows_accepted(name: str) -> None:
    from gcs_planner.optimizers import init_rows

    p, _ = counting_problem(sphere)
    m = init_rows(name)
    assert m == 100
    rows = np.random.default_rng(0).uniform(LOWER, UPPER, (m, DIM))
    X = make_optimizer(name, p, np.random.default_rng(0), budget=Budget(500), init=rows).ask()
    assert np.array_equal(X[:m], rows)
    with pytest.raises(ValueError, match="rows"):
        make_optimizer(name, p, np.random.default_rng(0), budget=Budget(500), init=np.vstack([rows, rows[:1]])).ask()
    assert init_rows("cro", CROConfig(pop_size=20)) == 20
