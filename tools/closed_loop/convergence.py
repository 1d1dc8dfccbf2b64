"""Convergence study: re-solve one decision's problem with every optimizer at equal budget.

Enabled by ``python -m tools.experiment --convergence-at T[,T...]``. During the chosen runs
(CRO by default), right after the planner decides at an instant ``T``, the planner's own
problem of that instant (``planner.last_problem``, a ``gcs_planner.planning.cost.HorizonProblem``:
same fleet state, same target forecast, same cost) is solved again by each optimizer in
``RunSpec.convergence_methods`` with:

* the same evaluation budget (the run's ``max_evals``) and **no** wall-clock guard, so the
  histories are complete whatever the machine load;
* the same initial population for every optimizer: the planner's composition (warm start =
  the previous decision's plan shifted one step, then "hold the current roll", then uniform
  rows) with the uniform rows drawn from ``SeedSequence([seed, k, rep, 1])`` (k: the decision
  index), each optimizer given as many leading rows as it takes
  (:func:`gcs_planner.optimizers.registry.init_rows`, capped at the planner's ``init_rows``);
* ``convergence_reps`` independent optimizer seeds per optimizer (optimizer ``j`` of
  ``RunSpec.convergence_methods`` draws from ``SeedSequence([seed, k, rep, 2, j])``).

The study never touches the run's own generators, so the closed loop is identical with or
without it. Rows: ``t, optimizer, rep, nfev, best_cost`` (best cost so far after each tell).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, Planner, UavObs
from tools.closed_loop.planner_config import apply_overrides
from tools.closed_loop.run_spec import RunSpec
from uavworld.map import CityMap

__all__ = ["lead_rows", "make_convergence_hook", "plans_by_sysid", "shared_initial_rows"]

log = logging.getLogger(__name__)


def shared_initial_rows(lower: np.ndarray, upper: np.ndarray, hold: np.ndarray, warm: np.ndarray | None,
                        rows: int, rng: np.random.Generator) -> np.ndarray:
    """(rows, dim) population: warm start (if any), hold row, then uniform rows in the bounds."""
    pop = lower + (upper - lower) * rng.random((rows, lower.size))
    lead = [r for r in (warm, hold) if r is not None][:rows]
    for i, r in enumerate(lead):
        pop[i] = np.clip(r, lower, upper)
    return pop


def lead_rows(uavs: Sequence[UavObs], prev_plans: dict[int, np.ndarray],
              L: int) -> tuple[np.ndarray, np.ndarray | None]:
    """(hold, warm) leading rows of a decision's initial population, each of length N * L.

    ``hold`` holds every UAV's roll now applied over the horizon; ``warm`` is the previous
    plan shifted one step (its last element repeated) when every UAV has one, else None.
    """
    hold = np.repeat(np.array([u.roll_rad for u in uavs])[:, None], L, axis=1).reshape(-1)
    warm = None
    if prev_plans and all(u.sysid in prev_plans for u in uavs):
        warm = np.concatenate([np.r_[prev_plans[u.sysid][1:], prev_plans[u.sysid][-1]] for u in uavs])
    return hold, warm


def plans_by_sysid(decision: Decision, previous: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """``{sysid: (L,) roll plan}`` of ``decision``, or ``previous`` if it holds no plan per UAV.

    What :func:`lead_rows` warm-starts the next decision's re-solve from.
    """
    plan = np.asarray(decision.plan, dtype=float)
    if plan.ndim == 2 and plan.shape[0] == len(decision.sysids):
        return {int(s): plan[i].copy() for i, s in enumerate(decision.sysids)}
    return previous


def _optimizer_config(spec: RunSpec, opt: str, city_map: CityMap) -> Any:
    """The optimizer's config as the run would build it (``--set`` overrides included)."""
    from gcs_planner.planning.methods import default_config

    cfg = default_config(opt, city_map)
    if spec.config:
        # method-scoped keys reach their optimizer; a variant's own overrides are scoped to its
        # base method by tools.experiment, so they too apply only to that optimizer
        cfg = apply_overrides(cfg, spec.config, opt)
    return cfg.optimizer


def make_convergence_hook(
    spec: RunSpec, city_map: CityMap,
) -> Callable[[int, float, Sequence[UavObs], Planner, Decision], list[dict[str, Any]]]:
    """The per-decision hook of :func:`tools.closed_loop.loop.run_closed_loop` for ``spec``.

    Args:
        spec: the run (``convergence_at``, ``convergence_methods``, ``convergence_reps``,
            ``config`` and ``seed`` are read).
        city_map: the map the planner knows, for the optimizers' default configs.
    """
    from gcs_planner.optimizers import Budget, Problem, minimize
    from gcs_planner.optimizers.registry import init_rows as accepted_rows

    targets = sorted(float(t) for t in spec.convergence_at)
    prev_plans: dict[int, np.ndarray] = {}
    done: set[float] = set()

    def hook(k: int, t_s: float, uavs: Sequence[UavObs], planner: Planner, decision: Decision) -> list[dict[str, Any]]:
        nonlocal prev_plans
        rows: list[dict[str, Any]] = []
        due = [t for t in targets if t not in done and abs(t - t_s) < 1e-6]
        problem = getattr(planner, "last_problem", None)
        if due and (problem is None or not np.isfinite(decision.cost)):
            log.warning("convergence at t=%g skipped: planner %s has no problem for this decision",
                        t_s, planner.method)
            done.update(due)
        elif due:
            done.update(due)
            cfg = getattr(planner, "config", None)
            max_evals = int(getattr(cfg, "max_evals", 5000))
            init_rows = int(getattr(cfg, "init_rows", 100))
            lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
            L = problem.horizon
            hold, warm = lead_rows(uavs, prev_plans, L)
            prob = Problem(problem.cost, lower, upper, name=f"convergence@{t_s:g}")
            for rep in range(spec.convergence_reps):
                pop_rng = np.random.default_rng(np.random.SeedSequence([spec.seed, k, rep, 1]))
                pop = shared_initial_rows(lower, upper, hold, warm, init_rows, pop_rng)
                for j, opt in enumerate(spec.convergence_methods):
                    opt_cfg = _optimizer_config(spec, opt, city_map)
                    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, k, rep, 2, j]))
                    res = minimize(prob, opt, Budget(max_evals=max_evals), rng,
                                   init=pop[:min(init_rows, accepted_rows(opt, opt_cfg))], config=opt_cfg)
                    for nfev, best in np.asarray(res.history).reshape(-1, 2):
                        rows.append({"t": round(t_s, 6), "optimizer": opt, "rep": rep,
                                     "nfev": int(nfev), "best_cost": float(best)})
        prev_plans = plans_by_sysid(decision, prev_plans)
        return rows

    return hook
