"""CRO (Lam & Li 2010): each elementary reaction by hand, and the energy invariant over whole runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.optimizers import CRO, Budget, CROConfig, Problem, minimize
from gcs_planner.optimizers.cro.reactions import (
    decomposition,
    inter_ineffective,
    on_wall_ineffective,
    synthesis,
)
from tests.helpers.optim import DIM, LOWER, SHIFT, UPPER, counting_problem, rastrigin, sphere

# --- the pure bookkeeping functions, fixed draws ----------------------------------------


def test_on_wall_accepted_splits_the_surplus_between_ke_and_buffer() -> None:
    # PE + KE - PE' = 10 + 5 - 12 = 3; q = 0.5 -> KE' = 1.5, buffer 3 + 1.5.
    out = on_wall_ineffective(pe=10.0, ke=5.0, pe_new=12.0, buffer=3.0, q=0.5)
    assert out.accepted and out.ke == pytest.approx(1.5) and out.buffer == pytest.approx(4.5)
    # q = 0.2 (= KELossRate, the largest loss): KE' = 0.6, buffer gets 2.4.
    out = on_wall_ineffective(10.0, 5.0, 12.0, 3.0, 0.2)
    assert out.ke == pytest.approx(0.6) and out.buffer == pytest.approx(5.4)
    # Exactly enough energy (PE' = PE + KE) is accepted with KE' = 0.
    out = on_wall_ineffective(10.0, 5.0, 15.0, 3.0, 0.7)
    assert out.accepted and out.ke == 0.0 and out.buffer == 3.0


def test_on_wall_rejected_changes_nothing() -> None:
    out = on_wall_ineffective(pe=10.0, ke=5.0, pe_new=15.5, buffer=3.0, q=0.5)
    assert not out.accepted and out.ke == 5.0 and out.buffer == 3.0


def test_decomposition_without_the_buffer() -> None:
    # PE + KE = 16 >= PE1' + PE2' = 9: E_dec = 7, d3 = 0.25 -> 1.75 / 5.25; buffer untouched.
    out = decomposition(pe=10.0, ke=6.0, pe1=4.0, pe2=5.0, buffer=8.0, d1=0.9, d2=0.9, d3=0.25)
    assert out.success and not out.used_buffer
    assert (out.ke1, out.ke2, out.buffer) == pytest.approx((1.75, 5.25, 8.0))


def test_decomposition_drawing_on_the_buffer() -> None:
    # PE + KE = 12 < 14; d1 d2 buffer = 0.25 * 20 = 5 -> E_dec = 3; buffer <- 0.75 * 20 = 15.
    out = decomposition(pe=10.0, ke=2.0, pe1=6.0, pe2=8.0, buffer=20.0, d1=0.5, d2=0.5, d3=0.5)
    assert out.success and out.used_buffer
    assert (out.ke1, out.ke2, out.buffer) == pytest.approx((1.5, 1.5, 15.0))
    # Energy: 10 + 2 + 20 == 6 + 8 + 1.5 + 1.5 + 15.
    assert 6.0 + 8.0 + out.ke1 + out.ke2 + out.buffer == pytest.approx(32.0)


def test_decomposition_failure_keeps_the_buffer() -> None:
    # 12 + 0.25 * 4 = 13 < 14 -> fails, nothing is taken from the buffer.
    out = decomposition(pe=10.0, ke=2.0, pe1=6.0, pe2=8.0, buffer=4.0, d1=0.5, d2=0.5, d3=0.5)
    assert not out.success and out.buffer == 4.0


def test_inter_molecular_accepted_uses_the_corrected_eq19() -> None:
    # E_inter = 3 + 1 + 4 + 2 - 5 - 4 = 1 (the seed's eq. 19 would give 10 - 5 + 4 = 9).
    out = inter_ineffective(pe1=3.0, ke1=1.0, pe2=4.0, ke2=2.0, pe1_new=5.0, pe2_new=4.0, d4=0.3)
    assert out.accepted and (out.ke1, out.ke2) == pytest.approx((0.3, 0.7))


def test_inter_molecular_rejected_keeps_both() -> None:
    out = inter_ineffective(3.0, 1.0, 4.0, 2.0, 6.0, 5.0, 0.3)
    assert not out.accepted and (out.ke1, out.ke2) == (1.0, 2.0)


def test_synthesis_accepted_and_rejected() -> None:
    out = synthesis(pe1=3.0, ke1=1.0, pe2=4.0, ke2=2.0, pe_new=7.0)
    assert out.accepted and out.ke == pytest.approx(3.0)
    out = synthesis(3.0, 1.0, 4.0, 2.0, 10.5)
    assert not out.accepted


# --- one reaction inside the optimizer ----------------------------------------------------


def _started(config: CROConfig, costs, dim: int = DIM, seed: int = 0) -> tuple[CRO, Problem]:
    """A CRO whose initial population has been evaluated with the given costs."""
    p = Problem(lambda X: np.zeros(len(X)), LOWER[:dim], UPPER[:dim])
    opt = CRO(p, np.random.default_rng(seed), budget=Budget(1000), config=config)
    X = opt.ask()
    opt.tell(X, np.asarray(costs, dtype=float))
    return opt, p


def test_on_wall_step_in_the_optimizer() -> None:
    cfg = CROConfig(pop_size=1, initial_ke=5.0, initial_buffer=3.0)
    opt, _ = _started(cfg, [10.0])
    w = opt.population()["X"][0]
    X = opt.ask()
    assert X.shape == (1, DIM) and np.count_nonzero(X[0] != w) == 1  # RCCRO: one coordinate
    opt.tell(X, np.array([12.0]))  # surplus 3 -> accepted
    s = opt.population()
    assert s["NumHit"][0] == 1 and s["PE"][0] == 12.0 and np.array_equal(s["X"][0], X[0])
    ke, dbuf = s["KE"][0], s["buffer"] - 3.0
    assert ke + dbuf == pytest.approx(3.0) and 0.2 * 3.0 - 1e-12 <= ke <= 3.0  # q in [0.2, 1]
    assert s["MinPE"][0] == 10.0 and s["MinHit"][0] == 0 and np.array_equal(s["MinStruct"][0], w)
    X2 = opt.ask()
    opt.tell(X2, np.array([100.0]))  # rejected
    s2 = opt.population()
    assert s2["NumHit"][0] == 2 and s2["PE"][0] == 12.0 and np.array_equal(s2["X"][0], X[0])
    X3 = opt.ask()
    opt.tell(X3, np.array([1.0]))  # improvement -> MinStruct, MinPE, MinHit follow
    s3 = opt.population()
    assert s3["MinPE"][0] == 1.0 and s3["MinHit"][0] == 3 and np.array_equal(s3["MinStruct"][0], X3[0])
    assert opt.result().info["reactions"]["on_wall"] == 3


def test_decomposition_in_the_optimizer_success_and_failure() -> None:
    cfg = CROConfig(pop_size=1, alpha=-1.0, initial_ke=2.0, initial_buffer=0.0)  # always decompose
    opt, _ = _started(cfg, [10.0])
    w = opt.population()["X"][0]
    X = opt.ask()
    assert X.shape == (2, DIM)
    assert all(np.count_nonzero(x != w) == (DIM + 1) // 2 for x in X)  # half-total-change
    opt.tell(X, np.array([8.0, 9.0]))  # 12 < 17 and the buffer is empty -> fails
    s = opt.population()
    assert opt.size == 1 and s["NumHit"][0] == 1 and np.array_equal(s["X"][0], w)
    X = opt.ask()
    opt.tell(X, np.array([4.0, 5.0]))  # 12 >= 9 -> two molecules, E_dec = 3 shared
    s = opt.population()
    assert opt.size == 2 and sorted(s["PE"]) == [4.0, 5.0]
    assert s["KE"].sum() == pytest.approx(3.0) and np.all(s["NumHit"] == 0)
    assert np.array_equal(s["MinStruct"], s["X"]) and np.array_equal(s["MinPE"], s["PE"])
    info = opt.result().info
    assert info["reactions"]["decomposition"] == 2 and info["accepted"]["decomposition"] == 1


def test_synthesis_in_the_optimizer_success_and_failure() -> None:
    cfg = CROConfig(pop_size=2, mole_coll=1.0, beta=1e9, initial_ke=1.0)  # always synthesis
    opt, _ = _started(cfg, [3.0, 4.0])
    W = opt.population()["X"]
    X = opt.ask()
    assert X.shape == (1, DIM)
    assert np.all((X[0] == W[0]) | (X[0] == W[1]))  # uniform crossover of the parents
    opt.tell(X, np.array([20.0]))  # 9 < 20 -> fails, both parents take a hit
    s = opt.population()
    assert opt.size == 2 and np.all(s["NumHit"] == 1)
    X = opt.ask()
    opt.tell(X, np.array([2.0]))  # KE' = 3 + 1 + 4 + 1 - 2 = 7
    s = opt.population()
    assert opt.size == 1 and s["PE"][0] == 2.0 and s["KE"][0] == pytest.approx(7.0)
    assert s["NumHit"][0] == 0 and np.array_equal(s["X"][0], X[0])
    # One molecule left: only uni-molecular reactions are possible now.
    assert opt.ask().shape == (1, DIM)


def test_inter_molecular_in_the_optimizer() -> None:
    cfg = CROConfig(pop_size=2, mole_coll=1.0, beta=-1.0, initial_ke=1.0)  # never synthesis
    opt, _ = _started(cfg, [3.0, 4.0])
    W = opt.population()["X"]
    X = opt.ask()
    assert X.shape == (2, DIM)
    opt.tell(X, np.array([5.0, 6.0]))  # 9 < 11 -> rejected, both hit
    s = opt.population()
    assert np.all(s["NumHit"] == 1) and np.array_equal(s["X"], W) and list(s["KE"]) == [1.0, 1.0]
    X = opt.ask()
    opt.tell(X, np.array([2.0, 3.0]))  # E_inter = 9 - 5 = 4 shared
    s = opt.population()
    assert s["KE"].sum() == pytest.approx(4.0) and np.all(s["NumHit"] == 2)
    assert sorted(s["PE"]) == [2.0, 3.0]
    assert opt.buffer == 0.0  # never touched by inter-molecular collisions


# --- whole runs ------------------------------------------------------------------------------


CONFIGS = {
    "table1": CROConfig(),
    "all_coords_clip": CROConfig(perturb="all", bounds="clip"),
    "decompositions": CROConfig(alpha=3.0, initial_buffer=50.0, decomp_mode="uniform"),
    "decompositions_gauss": CROConfig(alpha=2.0, beta=-1.0, pop_size=20),
    "syntheses": CROConfig(beta=1e9, mole_coll=0.6),
    "sequential": CROConfig(max_batch=1, alpha=10.0),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_energy_is_conserved_after_every_reaction(name: str) -> None:
    cfg = CONFIGS[name]
    p, _ = counting_problem(rastrigin)
    seen: dict[str, int] = {}
    sizes: list[int] = []
    drift = [0.0]

    def hook(opt: CRO, reaction: str, accepted: bool) -> None:
        e0 = opt.initial_energy
        err = abs(opt.energy() - e0) / max(1.0, abs(e0))
        drift[0] = max(drift[0], err)
        pop = opt.population()
        assert err <= 1e-9, (reaction, accepted, err)
        assert np.all(pop["KE"] >= 0.0) and opt.buffer >= 0.0
        assert len(pop["PE"]) == opt.size == pop["X"].shape[0]
        seen[reaction] = seen.get(reaction, 0) + 1
        sizes.append(opt.size)
        if len(sizes) % 97 == 0:  # now and then: the stored PEs are the costs of the stored structures
            assert np.allclose(pop["PE"], p.fun(pop["X"])) and np.allclose(pop["MinPE"], p.fun(pop["MinStruct"]))

    opt = CRO(p, np.random.default_rng(11), budget=Budget(3000), config=cfg, reaction_hook=hook)
    res = minimize(p, opt, Budget(3000))
    assert sum(seen.values()) == res.nit == sum(res.info["reactions"].values())
    assert res.info["energy_rel_drift"] <= 1e-9
    # PE of every molecule is the cost of its structure (bookkeeping matches the problem).
    pop = opt.population()
    assert np.allclose(pop["PE"], p.fun(pop["X"])) and np.allclose(pop["MinPE"], p.fun(pop["MinStruct"]))
    assert np.all(pop["MinPE"] <= pop["PE"])
    if name.startswith("decompositions"):
        assert seen.get("decomposition", 0) > 0 and max(sizes) > cfg.pop_size
        assert res.info["pop_size_max"] == max(sizes)
    if name == "syntheses":
        assert seen.get("synthesis", 0) > 0 and min(sizes) < cfg.pop_size
        assert res.info["pop_size_min"] == min(sizes)


def test_table1_defaults() -> None:
    c = CROConfig()
    assert (c.ke_loss_rate, c.mole_coll, c.initial_buffer, c.initial_ke, c.pop_size) == (0.2, 0.3, 0.0, 200.0, 100)
    assert (c.alpha, c.beta, c.c1, c.c2) == (500.0, 10.0, 0.15, 2.5)
    assert c.sigma_dec == pytest.approx(0.375) and c.perturb == "one" and c.bounds == "reflect"


def test_batches_hold_disjoint_molecules_and_match_one_reaction_per_ask_in_quality() -> None:
    p, _ = counting_problem(sphere)
    opt = CRO(p, np.random.default_rng(0), budget=Budget(3000), config=CROConfig(alpha=20.0))
    kinds = set()
    while opt.stop_reason is None:
        X = opt.ask()
        batch = list(opt.python_engine.batch)  # (kind, i, j, row) of the reactions behind this ask
        if batch:
            mols = [m for _, i, j, _ in batch for m in (i, j) if m >= 0]
            assert len(mols) == len(set(mols))  # each molecule at most once per batch
            assert all(k in (0, 2) for k, *_ in batch[:-1])  # decomposition/synthesis only last
            kinds.update(k for k, *_ in batch)
        opt.tell(X, p.fun(X))
    assert kinds == {0, 1, 2, 3}
    batched = [minimize(p, "cro", Budget(5000), np.random.default_rng(s)) for s in range(3)]
    single = [minimize(p, "cro", Budget(5000), np.random.default_rng(s), config=CROConfig(max_batch=1)) for s in range(3)]
    assert all(r.info["n_batches"] == r.nit for r in single)
    assert all(r.info["n_batches"] < r.nit for r in batched)
    # Same process, different consumption order of the draws: comparable quality.
    fb, fs = np.median([r.fun for r in batched]), np.median([r.fun for r in single])
    assert fb < 0.05 and fs < 0.05


def test_warm_start_row_reappears_and_is_improved() -> None:
    p, _ = counting_problem(sphere)
    warm = np.clip(SHIFT + 0.05, LOWER, UPPER)
    res = minimize(p, "cro", Budget(3000), np.random.default_rng(2), init=warm[None])
    assert res.fun < float(p.fun(warm[None])[0])
    opt = CRO(p, np.random.default_rng(2), budget=Budget(300), init=warm[None])
    assert np.array_equal(opt.ask()[0], warm)


def test_info_counts_reactions() -> None:
    p, _ = counting_problem(sphere)
    res = minimize(p, "cro", Budget(2000), np.random.default_rng(0))
    info = res.info
    assert set(info["reactions"]) == {"on_wall", "decomposition", "inter_molecular", "synthesis"}
    assert info["reactions"]["on_wall"] > info["reactions"]["inter_molecular"] > 0  # MoleColl 0.3
    assert all(info["accepted"][k] <= info["reactions"][k] for k in info["reactions"])
    assert math.isfinite(info["energy_final"]) and info["pop_size_final"] >= 1


def test_structure_operators_by_hand() -> None:
    from gcs_planner.optimizers.cro.optimizer import half_total_change, uniform_crossover

    w = np.array([0.0, 1.0, 2.0, 3.0])
    kids = half_total_change(w, np.array([[0, 2], [3, 1]]), np.array([[9.0, 8.0], [7.0, 6.0]]))
    assert kids.tolist() == [[9.0, 1.0, 8.0, 3.0], [0.0, 6.0, 2.0, 7.0]]
    assert w.tolist() == [0.0, 1.0, 2.0, 3.0]  # the parent is not modified
    child = uniform_crossover(w, -w, np.array([True, False, True, False]))
    assert child.tolist() == [0.0, -1.0, 2.0, -3.0]


# --- energy unit: CRO is not invariant to the cost's scale; GA/PSO/random are ---------------

_POW2 = 8.0  # a power of two: f / 8 and KE * 8 are exact, so the equivalence is bit-exact


def _scaled_problem(scale: float) -> Problem:
    return Problem(lambda X: rastrigin(X) * 30.0 / scale, LOWER, UPPER)


def test_energy_unit_is_exactly_cro_on_the_cost_divided_by_the_unit() -> None:
    budget = Budget(3000)
    for engine_cfg in ({"max_batch": 1}, {}):
        base = CROConfig(**engine_cfg)
        a = minimize(_scaled_problem(1.0), "cro", budget, np.random.default_rng(3),
                     config=CROConfig(energy_unit=_POW2, **engine_cfg))
        b = minimize(_scaled_problem(_POW2), "cro", budget, np.random.default_rng(3), config=base)
        assert np.array_equal(a.x, b.x) and a.fun == b.fun * _POW2
        assert a.info["reactions"] == b.info["reactions"] and a.info["pop_size_final"] == b.info["pop_size_final"]
        assert a.info["buffer_final"] == b.info["buffer_final"] * _POW2
        # ... and the unit matters: the same cost with Table 1 in raw units runs differently.
        c = minimize(_scaled_problem(1.0), "cro", budget, np.random.default_rng(3), config=base)
        assert not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("name", ["ga", "pso", "random"])
def test_comparison_based_optimizers_ignore_the_cost_scale(name: str) -> None:
    # Why the energy unit is CRO's business only: same seed, cost / 8 -> the identical plan.
    a = minimize(_scaled_problem(1.0), name, Budget(2000), np.random.default_rng(5))
    b = minimize(_scaled_problem(_POW2), name, Budget(2000), np.random.default_rng(5))
    assert np.array_equal(a.x, b.x) and a.fun == b.fun * _POW2


def test_energy_unit_validation() -> None:
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="energy_unit"):
            CROConfig(energy_unit=bad)
