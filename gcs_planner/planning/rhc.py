"""The receding-horizon planner (RHC): one optimised plan per sample time, its first step applied.

One :meth:`RhcPlanner.decide` per sample time (the paper's §3.1 with the errata of
docs/method.md §2: only the first step of the optimised plan is applied, then re-plan):

1. fuse the new target fixes and predict the target estimate to the decision time;
2. forecast the target over the horizon (``L`` steps of ``Ts``, :mod:`gcs_planner.tracking.forecast`);
3. build the :class:`~gcs_planner.planning.cost.HorizonProblem` for the UAVs present now;
4. solve it with :func:`gcs_planner.optimizers.minimize` under an evaluation budget and a
   wall-clock guard, from a shared initial population plus the warm start;
5. return a :class:`~gcs_planner.contract.Decision` whose ``roll_cmd`` is each UAV's first roll.

Fair comparison between optimizers (docs/method.md §4): the planner's generator is split with
``spawn`` into a population stream and an optimizer stream. The shared initial population
(uniform in the bounds) comes from the population stream, whose draws depend only on the
seed and the problem sizes, so for a given seed every method starts each decision from the
same random rows. Rows 0 and 1 are replaced by the warm start (the previous best plan shifted
one step, last column repeated, matched by sysid) and by "hold the roll now applied".

The UAV set may change between calls (a vehicle lost or regained): plans are keyed by sysid;
a newcomer starts from its current roll. Planners are built by :mod:`gcs_planner.planning.methods`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.optimizers import OPTIMIZERS, Budget, Problem, minimize
from gcs_planner.planning.cost import CostConfig, CostTerms, HorizonProblem
from gcs_planner.planning.cost_cfunc import horizon_kernel
from gcs_planner.planning.fleet_state import FleetState, is_obstacle
from gcs_planner.planning.gimbal import search_roi, tracking_roi
from gcs_planner.planning.lgvf import LgvfConfig
from gcs_planner.planning.search.searcher import SearchConfig, Searcher, belief_grid, search_mode
from gcs_planner.tracking.estimator import EstimatorConfig, TargetEstimator
from gcs_planner.tracking.forecast import FORECASTS, target_hypotheses
from gcs_planner.tracking.streets import StreetMap
from uavworld.arrays import F64
from uavworld.map import CityMap

__all__ = ["PlannerConfig", "RhcPlanner", "evaluate_plan_terms", "fleet_wind", "shift_plan"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings (frozen; override with ``dataclasses.replace`` or ``--set``).

    Attributes:
        horizon_steps: L, steps of the receding horizon.
        sample_time_s: Ts; the factory takes it from the map.
        cost: cost constants and weights.
        estimator: target estimator settings.
        max_evals: cost evaluations per decision (equal for every optimizer).
        max_time_s: wall-clock guard per solve (None: evaluations only). [ours] 0.8 Ts.
        warm_start: seed the population with the previous plan shifted one step.
        hold_row: also seed a "hold the current roll" plan.
        init_rows: rows of the shared initial population (capped at the rows the optimizer
            takes, :meth:`gcs_planner.optimizers.base.Optimizer.init_rows`).
        optimizer: the optimizer's own config dataclass (None: its defaults).
        lgvf: settings of the LGVF baseline (method "lgvf").
        forecast: target hypotheses the cost averages over
            (:func:`gcs_planner.tracking.forecast.target_hypotheses`):
            "mean" (the paper: the predicted mean only), "sigma" (the mean and 4 sigma points
            of the predicted position covariance per step, docs/method.md §5's extension),
            "turns" (the mean and constant-turn forecasts that turn by +-each angle of
            ``forecast_turns_deg`` over the whole window) or "streets" (default: the mean and
            the next left and right turn along the street network, :mod:`gcs_planner.tracking.streets`;
            the "turns" tracks when there is no opening ahead).
        forecast_spread: sigma points at +-spread x the standard deviation along each axis.
        forecast_turns_deg: total turn over L + E steps of each pair of turn hypotheses.
        forecast_mean_weight: weight of the mean forecast; the other hypotheses share the rest.
        search: the search flown with no target estimate, or a stale one
            (:mod:`gcs_planner.planning.search.searcher`; the same for every method, LGVF included).
    """

    horizon_steps: int = 5
    sample_time_s: float = 1.0
    cost: CostConfig = field(default_factory=CostConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    max_evals: int = 5000
    max_time_s: float | None = 0.8
    warm_start: bool = True
    hold_row: bool = True
    init_rows: int = 100
    optimizer: object | None = None
    lgvf: LgvfConfig = field(default_factory=LgvfConfig)
    forecast: str = "streets"
    forecast_spread: float = 1.0
    forecast_turns_deg: tuple[float, ...] = (90.0,)
    forecast_mean_weight: float = 0.5
    search: SearchConfig = field(default_factory=SearchConfig)

    def __post_init__(self) -> None:
        if self.forecast not in FORECASTS:
            raise ValueError(f"PlannerConfig.forecast must be one of {FORECASTS}, not {self.forecast!r}")
        if not (0.0 < self.forecast_mean_weight <= 1.0 and self.forecast_spread >= 0.0):
            raise ValueError("PlannerConfig: forecast_mean_weight must be in (0, 1], forecast_spread >= 0")
        if self.horizon_steps < 1:
            raise ValueError("PlannerConfig.horizon_steps must be >= 1")
        if not self.sample_time_s > 0:
            raise ValueError("PlannerConfig.sample_time_s must be > 0")
        if self.max_evals < 1 or self.init_rows < 1:
            raise ValueError("PlannerConfig.max_evals and init_rows must be >= 1")


def shift_plan(plan: F64) -> F64:
    """Previous plan (..., L) shifted one step left, its last column repeated (warm start)."""
    p = np.asarray(plan, dtype=np.float64)
    return np.concatenate([p[..., 1:], p[..., -1:]], axis=-1)


def fleet_wind(uavs: Sequence[UavObs]) -> tuple[float, float]:
    """The steady wind (east, north), m/s, the cost rolls the fleet out in.

    The mean of the ground station's per-vehicle estimates (``UavObs.wind_east_mps /
    wind_north_mps``).

    [ours] The paper's kinematics (eqs. 2-3) have no wind. The compiled kernel takes one wind
    for the whole fleet (in its constants), and the wind over a few square kilometres is one
    field: each vehicle's estimate is that field plus its own error, so their mean is the
    better estimate of it. Obstacle rows (vehicles the ground station does not command, e.g.
    a lost vehicle's points, whose estimate is stale or absent) are left out, unless every row
    is one. Zero until the first ``WIND`` message of a vehicle arrives.

    Raises:
        ValueError: for a non-finite estimate (a bad value must not steer the roll-out).
    """
    rows = [u for u in uavs if not is_obstacle(u)] or list(uavs)
    if not rows:
        return (0.0, 0.0)
    we = np.array([float(u.wind_east_mps) for u in rows])
    wn = np.array([float(u.wind_north_mps) for u in rows])
    if not (np.all(np.isfinite(we)) and np.all(np.isfinite(wn))):
        raise ValueError("UavObs wind estimates must be finite")
    return (float(we.mean()), float(wn.mean()))


def evaluate_plan_terms(problem: HorizonProblem, plan: F64) -> CostTerms:
    """J_s, J_AC, J_reg and the weighted total of a (N, L) plan (for reports)."""
    return problem.cost_terms(np.asarray(plan, dtype=np.float64).reshape(-1))


def _nan_prediction(L: int) -> tuple[F64, F64, F64, F64]:
    return (np.full((L, 2), np.nan), np.full((L, 2, 2), np.nan), np.full(6, np.nan),
            np.full((6, 6), np.nan))


class RhcPlanner:
    """Receding-horizon planner solved by one of the registered optimizers.

    Args:
        method: optimizer name in :data:`gcs_planner.optimizers.OPTIMIZERS`.
        city_map: the map (buildings, timing): all the planner knows besides its links.
        rng: the planner's generator (split into population and optimizer streams).
        config: planner settings.
    """

    def __init__(self, method: str, city_map: CityMap, rng: np.random.Generator,
                 config: PlannerConfig) -> None:
        if method not in OPTIMIZERS:
            raise KeyError(f"unknown optimizer {method!r}; known: {sorted(OPTIMIZERS)}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        self.method = method
        self.city_map = city_map
        self.config = config
        self.buildings = np.asarray(city_map.buildings, dtype=np.float64)
        self._pop_rng, self._opt_rng = rng.spawn(2)
        self.estimator = TargetEstimator(config.estimator)
        self._plans: dict[int, F64] = {}
        self.last_problem: HorizonProblem | None = None
        self.n_decisions = 0
        # the shared initial population: as many rows as the optimizer takes, at most init_rows
        self._init_rows = min(config.init_rows, OPTIMIZERS[method].init_rows(config.optimizer))
        self.searcher = Searcher(city_map, config.search, config.estimator.nominal_speed_mps, config.sample_time_s)
        self.streets: StreetMap | None = None
        if config.forecast == "streets":  # the free ground of the search's belief grid, if it has one
            self.streets = StreetMap(self.searcher.belief or belief_grid(
                city_map, config.search, config.estimator.nominal_speed_mps))

    # ------------------------------------------------------------------ helpers

    def _warm_rows(self, fleet: FleetState, L: int) -> list[F64]:
        rows: list[F64] = []
        hold = np.repeat(fleet.roll[:, None], L, axis=1)
        if self.config.warm_start and any(s in self._plans for s in fleet.sysids):
            warm = hold.copy()
            for i, s in enumerate(fleet.sysids):
                prev = self._plans.get(s)
                if prev is not None and prev.shape[0] == L:
                    warm[i] = shift_plan(prev)
            rows.append(warm.reshape(-1))
        if self.config.hold_row:
            rows.append(hold.reshape(-1))
        return rows

    def _initial_population(self, problem: HorizonProblem, fleet: FleetState) -> F64:
        m = self._init_rows
        # Drawn from the population stream every decision, whatever the method: the same
        # seed gives every optimizer the same random rows (docs/method.md §4 fairness).
        U = self._pop_rng.random((m, problem.dim))
        pop = problem.lower + (problem.upper - problem.lower) * U
        rows = self._warm_rows(fleet, problem.horizon)[:m]
        for r, row in enumerate(rows):
            pop[r] = np.clip(row, problem.lower, problem.upper)
        return pop

    # ------------------------------------------------------------------ contract

    def decide(self, t_s: float, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> Decision:
        """Fuse ``fixes``, plan for ``uavs`` (any subset, any order) and return the decision."""
        t0 = time.perf_counter()
        cfg = self.config
        L, Ts = cfg.horizon_steps, cfg.sample_time_s
        self.estimator.update(fixes, t_s)
        self.n_decisions += 1
        if len(uavs) == 0:
            pred = _nan_prediction(L) if not self.estimator.initialised else None
            return Decision(t_s, (), np.zeros(0), np.zeros((0, L)), np.zeros((0, L, 2)),
                            *(pred if pred else self._prediction(L, Ts)), cost=math.nan, nfev=0,
                            solve_s=time.perf_counter() - t0, info={"no_uavs": True})
        fleet = FleetState.from_obs(uavs)
        mode = search_mode(self.estimator, cfg.search, t_s)
        if mode is not None:
            return self._search_decision(t_s, fleet, fleet_wind(uavs), L, Ts, t0, mode)
        self.searcher.stop()
        E = cfg.cost.terminal_hold_steps
        xs, Ps = self.estimator.horizon(L + E, Ts)
        est, est_cov = self.estimator.x, self.estimator.P
        hyps, weights = target_hypotheses(cfg, xs, Ps, est, Ts, self.streets)
        problem = HorizonProblem(fleet, hyps, self.buildings, Ts, cfg.cost, wind_mps=fleet_wind(uavs),
                                 target_weights=weights)
        target_pred, target_cov = xs[:L, :2].copy(), Ps[:L, :2, :2].copy()
        self.last_problem = problem
        init = self._initial_population(problem, fleet)
        res = minimize(
            # kernel: the same cost as a numba cfunc, for compiled optimizers (CRO's engine)
            Problem(problem.cost, problem.lower, problem.upper, name=f"rhc@{t_s:g}",
                    kernel=horizon_kernel(problem)),
            self.method,
            Budget(max_evals=cfg.max_evals, max_time_s=cfg.max_time_s),
            self._opt_rng,
            init=init,
            config=cfg.optimizer,
        )
        x = np.clip(np.asarray(res.x, dtype=np.float64), problem.lower, problem.upper)
        plan = x.reshape(fleet.n, L)
        self._plans = {s: plan[i].copy() for i, s in enumerate(fleet.sysids)}
        terms = problem.cost_terms(x)
        info: dict[str, Any] = {
            "method": self.method,
            "J_s": terms.j_s, "J_AC": terms.j_ac, "J_reg": terms.j_reg, "J_pull": terms.j_pull,
            "nit": int(res.nit), "stop_reason": res.stop_reason,
            "history": np.asarray(res.history), "optimizer": dict(res.info),
            "gap_steps": self.estimator.gap_steps(t_s), "n_fixes_fused": self.estimator.n_fixes,
            "warm_start_used": bool(self.config.warm_start and self.n_decisions > 1),
            "wind_east_mps": problem.wind[0], "wind_north_mps": problem.wind[1],
        }
        if len(hyps) > 1:  # the extra target tracks the cost also scored (for the viewers)
            info["target_hypotheses"] = hyps[1:].copy()
        mu = self.estimator.mode_probabilities
        if mu is not None:
            info["imm_mu_cv"] = float(mu[0])
        return Decision(
            t_s=t_s, sysids=fleet.sysids, roll_cmd=plan[:, 0].copy(), plan=plan,
            predicted_paths=problem.predicted_paths(x), target_pred=target_pred,
            target_cov=target_cov, target_est=est, target_est_cov=est_cov,
            cost=float(res.fun), nfev=int(res.nfev), solve_s=time.perf_counter() - t0, info=info,
            gimbal_roi=tracking_roi(fleet, est, Ts, cfg.cost.target_height_m),
        )

    def _prediction(self, L: int, Ts: float) -> tuple[F64, F64, F64, F64]:
        xs, Ps = self.estimator.horizon(L, Ts)
        return xs[:, :2].copy(), Ps[:, :2, :2].copy(), self.estimator.x, self.estimator.P

    def _search_decision(self, t_s: float, fleet: FleetState, wind: tuple[float, float], L: int, Ts: float,
                         t0: float, mode: str) -> Decision:
        """No usable target estimate: the search (:mod:`gcs_planner.planning.search.searcher`), nothing to optimise."""
        roll, info = self.searcher.search(t_s, fleet, mode, self.estimator)
        tp, tc, x, P = self._prediction(L, Ts) if mode == "lost" else _nan_prediction(L)
        self._plans = {}  # a plan from before the search is no warm start after it
        plan = np.repeat(roll[:, None], L, axis=1)
        E = self.config.cost.terminal_hold_steps
        dummy = HorizonProblem(fleet, np.zeros((L + E, 2)), np.zeros((0, 5)), Ts, self.config.cost, wind_mps=wind)
        b = self.searcher.belief
        return Decision(t_s, fleet.sysids, plan[:, 0].copy(), plan, dummy.predicted_paths(plan.reshape(-1)),
                        tp, tc, x, P, cost=math.nan, nfev=0, solve_s=time.perf_counter() - t0, info=info,
                        gimbal_roi=search_roi(fleet, None if b is None else b.last_aims))

