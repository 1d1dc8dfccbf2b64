"""CRO's compiled engine: bit-identical to the Python engine (max_batch=1), invariants, contract.

One engine signature (the horizon cost cfunc) is compiled for the whole file, so a cold
numba cache costs one compile of the engine and one of the cfunc.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs_planner.optimizers import CRO, Budget, CROConfig, Problem, StopReason, minimize
from gcs_planner.planning.cost import HorizonProblem
from gcs_planner.planning.cost_cfunc import horizon_kernel
from gcs_planner.planning.methods import default_config, make_planner
from sim_vehicle.scenario import load_scenario
from tests.helpers.determinism import assert_identical, assert_same_outcome, fields
from tests.helpers.optim import CountingFun
from tests.helpers.planner import fix, fleet, uav_obs


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("urban1")


@pytest.fixture(scope="module")
def hp(scenario) -> HorizonProblem:
    """A real decision: 3 UAVs near a target crossing urban1, L = 5 (+5 terminal steps)."""
    fl = fleet([600.0, 800.0, 700.0], [600.0, 650.0, 500.0], [0.3, -1.0, 2.0], roll=[0.0, 0.1, -0.2])
    pred = np.array([[700.0 + 15.0 * k, 600.0 + 2.0 * k] for k in range(1, 11)])
    return HorizonProblem(fl, pred, np.asarray(scenario.buildings, dtype=float), 1.0)


def _problems(hp: HorizonProblem) -> tuple[Problem, Problem, CountingFun]:
    counter = CountingFun(hp.cost, hp.lower, hp.upper)  # asserts every row is inside the bounds
    compiled = Problem(hp.cost, hp.lower, hp.upper, kernel=horizon_kernel(hp))
    python = Problem(counter, hp.lower, hp.upper)
    return compiled, python, counter


CONFIGS = {
    "table1": CROConfig(),
    "all_coords_clip": CROConfig(perturb="all", bounds="clip"),
    "decompositions_uniform": CROConfig(alpha=3.0, initial_buffer=50.0, decomp_mode="uniform"),
    "decompositions_gauss": CROConfig(alpha=2.0, beta=-1.0, pop_size=20),
    "syntheses": CROConfig(beta=1e9, mole_coll=0.6),
    "growing": CROConfig(pop_size=3, alpha=0.0, initial_ke=1e4),  # the container outgrows its arrays
    "energy_unit": CROConfig(energy_unit=100.0, initial_buffer=5.0, alpha=50.0),  # beta, KE, buffer scaled
}


#: What both engines must agree on: the result (not its wall time), CRO's diagnostics.
RESULT = fields("x", "fun", "nfev", "nit", "history", "stop_reason")
ENGINE_INFO = ("reactions", "accepted", "decomposition_buffer_used", "pop_size_final", "pop_size_min",
               "pop_size_max", "buffer_final", "energy_final", "unused_evals")


def _engine_run(problem: Problem, cfg: CROConfig, budget: Budget, seed: int) -> dict:
    """One solve: its result, diagnostics, final container and the generator's next draw."""
    rng = np.random.default_rng(seed)
    opt = CRO(problem, rng, budget=budget, config=cfg)
    res = minimize(problem, opt, budget)
    return {"engine": res.info["engine"], "result": RESULT(res),
            "info": {k: res.info[k] for k in ENGINE_INFO}, "population": opt.population(),
            # the generators must be consumed identically (the planner's next decision depends on it)
            "next_draw": rng.random()}


def _engine_agnostic(run: dict) -> dict:
    return {k: v for k, v in run.items() if k != "engine"}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_compiled_engine_is_bit_identical_to_the_python_engine(hp, name: str) -> None:
    cfg = CONFIGS[name]
    compiled, python, counter = _problems(hp)
    budget = Budget(2500)
    rc, rp = assert_same_outcome(
        lambda: _engine_run(compiled, cfg, budget, 5),
        lambda: _engine_run(python, dataclasses.replace(cfg, max_batch=1, engine="python"), budget, 5),
        key=_engine_agnostic, names=("compiled engine", "python engine"))
    assert rc["engine"] == "compiled" and rp["engine"] == "python"
    assert rp["result"]["nfev"] == counter.rows
    assert rc["result"]["stop_reason"] == StopReason.MAX_EVALS
    info = rc["info"]
    if name == "growing":
        assert info["pop_size_max"] > 8  # beyond the initial capacity max(2 * pop_size, 8)
    if name.startswith("decompositions"):
        assert info["reactions"]["decomposition"] > 0
    if name == "syntheses":
        assert info["accepted"]["synthesis"] > 0


@pytest.mark.parametrize("name", ["table1", "decompositions_uniform", "syntheses", "growing"])
def test_energy_invariant_holds_inside_the_engine(hp, name: str) -> None:
    compiled, _, _ = _problems(hp)
    opt = CRO(compiled, np.random.default_rng(1), budget=Budget(3000), config=CONFIGS[name])
    opt.check_energy = True
    res = minimize(compiled, opt, Budget(3000))
    chk = res.info["engine_check"]
    assert chk["energy_max_rel_drift"] <= 1e-9 and chk["ke_min"] >= 0.0 and chk["buffer_min"] >= 0.0
    assert res.info["energy_rel_drift"] <= 1e-9
    pop = opt.population()
    np.testing.assert_allclose(pop["PE"], hp.cost(pop["X"]), rtol=0, atol=1e-9)
    np.testing.assert_allclose(pop["MinPE"], hp.cost(pop["MinStruct"]), rtol=0, atol=1e-9)
    assert np.all(pop["X"] >= hp.lower) and np.all(pop["X"] <= hp.upper)
    assert sum(res.info["reactions"].values()) == res.nit and len(res.history) == res.nit + 1


@pytest.mark.parametrize("max_evals", [1, 2, 99, 100, 101, 102, 777])
def test_budget_is_never_exceeded(hp, max_evals: int) -> None:
    compiled, python, _ = _problems(hp)
    cfg = CROConfig(alpha=2.0)  # decompositions need two evaluations: the last one may not fit
    res, _ = assert_same_outcome(
        lambda: minimize(compiled, "cro", Budget(max_evals), np.random.default_rng(0), config=cfg),
        lambda: minimize(python, "cro", Budget(max_evals), np.random.default_rng(0),
                         config=dataclasses.replace(cfg, max_batch=1, engine="python")),
        key=lambda r: (r.nfev, r.info["unused_evals"]), names=("compiled engine", "python engine"))
    assert max_evals - 1 <= res.nfev <= max_evals and res.stop_reason == StopReason.MAX_EVALS
    assert res.history[-1, 0] == res.nfev and np.all(np.diff(res.history[:, 1]) <= 0)
    assert np.all(res.x >= hp.lower) and np.all(res.x <= hp.upper)


def test_target_stop_matches_the_python_engine(hp) -> None:
    compiled, python, _ = _problems(hp)
    full = minimize(python, "cro", Budget(2000), np.random.default_rng(3), config=CROConfig(max_batch=1))
    target = float(full.history[len(full.history) // 3, 1])  # reached about a third of the way
    b = Budget(2000, target=target)
    res, _ = assert_same_outcome(
        lambda: minimize(compiled, "cro", b, np.random.default_rng(3)),
        lambda: minimize(python, "cro", b, np.random.default_rng(3), config=CROConfig(max_batch=1, engine="python")),
        key=fields("stop_reason", "nfev", "fun"), names=("compiled engine", "python engine"))
    assert res.stop_reason == StopReason.TARGET and res.fun <= target and res.nfev < 2000


def test_wall_clock_guard_stops_and_the_solve_can_continue_identically(hp) -> None:
    compiled, python, _ = _problems(hp)
    guard = Budget(10**6, max_time_s=0.05)
    res = minimize(compiled, "cro", guard, np.random.default_rng(4))
    assert res.stop_reason == StopReason.MAX_TIME and res.nfev < 10**6
    assert res.elapsed_s < 0.05 + 2.0  # one chunk of reactions late at most (generous: shared CI)
    # Stopped by the clock after some chunk, then continued by ask/tell: still the same run.
    budget = Budget(3000, max_time_s=1e-4)
    opt = CRO(compiled, np.random.default_rng(8), budget=budget)
    opt.solve_native()
    mid = opt.result()
    assert mid.info["engine"] == "compiled" and mid.stop_reason == StopReason.MAX_TIME and mid.nfev < 3000
    while opt.nfev < 3000 and not opt.state.exhausted:
        X = opt.ask()
        opt.tell(X, hp.cost(X))
    ref = minimize(python, "cro", Budget(3000), np.random.default_rng(8), config=CROConfig(max_batch=1))
    continued = fields("x", "history", "nit")
    assert_identical(continued(ref), continued(opt.result()), what="the solve continued by ask/tell")


def test_engine_choice_and_bad_kernels(hp) -> None:
    compiled, python, _ = _problems(hp)
    with pytest.raises(ValueError, match="compiled kernel"):
        CRO(python, np.random.default_rng(0), budget=Budget(10), config=CROConfig(engine="compiled"))
    with pytest.raises(TypeError, match="cfunc"):
        Problem(hp.cost, hp.lower, hp.upper, kernel=(hp.cost, ()))
    with pytest.raises(TypeError, match="pair"):
        Problem(hp.cost, hp.lower, hp.upper, kernel=horizon_kernel(hp)[0])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="engine"):
        CROConfig(engine="fast")  # type: ignore[arg-type]
    # A reaction hook needs the Python engine ("auto" falls back to it).
    seen = []
    opt = CRO(compiled, np.random.default_rng(0), budget=Budget(300),
              reaction_hook=lambda o, r, a: seen.append(r))
    res = minimize(compiled, opt, Budget(300))
    assert res.info["engine"] == "python" and len(seen) == res.nit
    res = minimize(compiled, "cro", Budget(300), np.random.default_rng(0), config=CROConfig(engine="python"))
    assert res.info["engine"] == "python"


def test_planner_decisions_use_the_compiled_engine_and_match_the_reference(scenario) -> None:
    base = dataclasses.replace(default_config("cro", scenario), max_evals=1500, max_time_s=None)
    uavs = [uav_obs(1, 600.0, 600.0, yaw=0.3), uav_obs(2, 800.0, 650.0, yaw=-1.0),
            uav_obs(3, 700.0, 500.0, yaw=2.0, roll=0.2)]
    python = dataclasses.replace(base, optimizer=dataclasses.replace(base.optimizer, max_batch=1, engine="python"))

    def decisions(cfg):  # the warm start and the generator carry over between decisions
        planner = make_planner("cro", scenario, np.random.default_rng(7), cfg)
        return [planner.decide(t, uavs, [fix(t, [700.0 + 15.0 * t, 600.0], vel=[15.0, 0.0])])
                for t in (0.0, 1.0, 2.0)]

    fast, ref = assert_same_outcome(lambda: decisions(base), lambda: decisions(python),
                                    key=lambda ds: [fields("plan", "cost", "nfev")(d) for d in ds],
                                    names=("compiled engine", "python engine"))
    assert [d.info["optimizer"]["engine"] for d in fast] == ["compiled"] * 3
    assert [d.info["optimizer"]["engine"] for d in ref] == ["python"] * 3
