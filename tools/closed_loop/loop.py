"""The stepping loop: the simulator's own World driven by a planner, in-process, no sockets.

The loop runs on the world's sim clock (``sim_vehicle.world.World``, the object the
``sim-vehicle`` endpoints drive):

* ``t = 0``: the camera reports of every UAV that sees the target at t = 0 are collected.
* Each sample k = 0 .. K-1 (``K = round(duration / Ts)``), at ``t_k = k * Ts``: the planner
  decides from the UAV states and the fixes received since the previous decision
  (:mod:`tools.closed_loop.world_adapters`); the first roll command of each UAV's plan is
  applied; the world advances ``Ts`` of sim time, tick by tick (:func:`step_sample`), with
  camera reports at the sensor's ``report_rate_hz`` on the sim clock (as the endpoints emit
  CAMERA_TRACKING_GEO_STATUS); one truth row is written at ``t_{k+1}``.

**Truth-row convention** (shared with ``sim-vehicle --truth-log``): rows at
``t = Ts, 2 Ts, ..., K Ts = duration``, one after each sample step, none at t = 0. The t = 0
state is the scenario's initial condition that no planner has acted on. Exactly ``K`` rows,
and ``visible_s = Ts * (number of rows with visible = 1)``, so 100 s at 1 s gives 100 rows and
at most 100 s of visibility.

What the planner is given is what the live ground station has: the map (``scenario.map``, a
:class:`uavworld.map.CityMap`), the vehicles' reported states, their wind estimates and the
camera fixes; never the scenario's truth (``[wind]``, ``[target]``, ``[[uavs]]``). An optional
hidden roll lag (``RunSpec.roll_lag_s``) makes the vehicles follow a roll command more slowly
than the planner's model assumes (model mismatch). With ``RunSpec.identify`` the loop runs the
ground station's online identification (:class:`gcs_planner.fleet.roll_tracker.RollTracker`)
from what a ground station sees: the roll commands it applied and the vehicles' attitude at
the simulator's ATTITUDE rate (10 Hz; never the hidden lag); the fit and the margins go into
the vehicles' ``UavObs`` at every decision and into the metrics (``roll_model``).

:func:`run_one` is the whole run of a :class:`~tools.closed_loop.run_spec.RunSpec` (planner
built, loop flown, truth log read back), top-level so process pools and Dask can call it;
:func:`run_closed_loop` is the loop with a planner the caller built.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, Planner, TargetFix, UavObs
from gcs_planner.fleet.roll_tracker import RollTrackConfig, RollTracker
from sim_vehicle.scenario import Scenario
from sim_vehicle.truth_log import TruthLogWriter
from sim_vehicle.world import World
from tools.closed_loop.acquisition import (
    acquisition_metrics,
    fly_own_loiter,
    independent_target_origin,
)
from tools.closed_loop.convergence import make_convergence_hook
from tools.closed_loop.planner_config import build_config
from tools.closed_loop.planner_factory import load_factory
from tools.closed_loop.run_spec import RunResult, RunSpec, seed_streams
from tools.closed_loop.world_adapters import (
    WindReports,
    apply_airspeed_commands,
    apply_gimbal_commands,
    apply_roll_commands,
    camera_fixes,
    oracle_fixes,
    uav_observations,
)

__all__ = ["ATTITUDE_RATE_HZ", "DecisionHook", "run_closed_loop", "run_one", "sample_ticks", "step_sample"]

#: The rate the identification samples the vehicles' attitude at (the simulator's ATTITUDE rate).
ATTITUDE_RATE_HZ = 10.0

#: Hook called after each decision, before the world steps:
#: ``hook(k, t_s, uavs, planner, decision)``; returns rows for the convergence output.
DecisionHook = Callable[[int, float, Sequence[UavObs], Planner, Decision], list[dict[str, Any]]]


def sample_ticks(scenario: Scenario, world: World) -> tuple[int, int]:
    """(physics ticks per sample time, physics ticks per camera report) of ``world``."""
    ticks_per_sample = int(round(scenario.timing.sample_time_s / world.dt_phys))
    ticks_per_report = max(1, int(round(1.0 / (scenario.sensor.report_rate_hz * world.dt_phys))))
    return ticks_per_sample, ticks_per_report


def step_sample(
    world: World,
    ticks_per_sample: int,
    ticks_per_report: int,
    tick_count: int = 0,
    on_tick: Callable[[World], None] | None = None,
    report: Callable[[World], list[TargetFix]] = camera_fixes,
) -> tuple[list[TargetFix], int]:
    """Advance ``world`` by one sample time, collecting camera fixes as the endpoints emit them.

    Fixes are taken every ``ticks_per_report`` physics ticks counted from the start of the run
    (``tick_count`` ticks so far), i.e. at the sensor's report rate, from ``report``. ``on_tick``
    runs after every tick. Returns the new fixes and the updated tick count.
    """
    fixes: list[TargetFix] = []
    for _ in range(ticks_per_sample):
        world.tick()
        tick_count += 1
        if on_tick is not None:
            on_tick(world)
        if tick_count % ticks_per_report == 0:
            fixes.extend(report(world))
    return fixes, tick_count


def _pair_distances(world: World) -> np.ndarray:
    """Pairwise horizontal distances (a<b) of the fleet now, shape (N(N-1)/2,)."""
    xy = np.column_stack([world.east, world.north])
    ia, ib = np.triu_indices(world.n, k=1)
    dist: np.ndarray = np.hypot(xy[ia, 0] - xy[ib, 0], xy[ia, 1] - xy[ib, 1])
    return dist


def _scalar_info(info: Mapping[str, Any]) -> dict[str, float]:
    """Numeric scalar entries of ``Decision.info`` (J terms, reaction counts, ...), flattened."""
    out: dict[str, float] = {}
    for key, value in info.items():
        if isinstance(value, bool):
            out[key] = float(value)
        elif isinstance(value, (int, float, np.integer, np.floating)):
            out[key] = float(value)
        elif isinstance(value, Mapping):
            for sub, v in value.items():
                if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                    out[f"{key}.{sub}"] = float(v)
    return out


def _decision_row(t: float, decision: Decision, world: World, n_fixes: int, solve_ms: float,
                  est_err_m: float, airspeeds: bool) -> dict[str, Any]:
    """One ``*_decisions.csv`` row: the decision's figures, the commands applied, its diagnostics."""
    row: dict[str, Any] = {
        "t": round(t, 6),
        "cost": float(decision.cost),
        "nfev": int(decision.nfev),
        "solve_ms": solve_ms,
        "n_fixes": n_fixes,
        "est_err_m": est_err_m,
    }
    for i in range(world.n):
        row[f"uav{i + 1}_roll_cmd_deg"] = math.degrees(world.roll_cmd[i])
    if airspeeds:
        for i in range(world.n):
            row[f"uav{i + 1}_airspeed_mps"] = float(world.airspeed[i])
    row.update(_scalar_info(decision.info))
    stop = decision.info.get("stop_reason") if isinstance(decision.info, Mapping) else None
    if isinstance(stop, str):
        row["stop_reason"] = stop
    return row


def run_closed_loop(
    scenario: Scenario,
    planner: Planner,
    world_seed: int,
    truth_path: str | Path,
    duration_s: float | None = None,
    hook: DecisionHook | None = None,
    roll_lag_s: float = 0.0,
    oracle: bool = False,
    turn_gain: float = 1.0,
    identify: bool = False,
    identify_config: RollTrackConfig | None = None,
    join_at_s: float = 0.0,
    acquisition: bool = False,
) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Run one closed loop and write its truth log.

    Args:
        scenario: the scenario.
        planner: a planner obeying ``gcs_planner.contract.Planner``.
        world_seed: seed of ``World`` (route and detection noise).
        truth_path: where the truth-log CSV goes.
        duration_s: sim duration (default: the scenario's).
        hook: optional per-decision hook (the convergence study).
        roll_lag_s: hidden roll lag of the world's vehicles, seconds (0: none).
        turn_gain: hidden turn gain of the world's vehicles (1: none).
        oracle: DIAGNOSTIC: :func:`~tools.closed_loop.world_adapters.oracle_fixes` instead of
            the cameras' (``RunSpec.oracle_fixes``).
        identify: run the online roll identification and separation margins (module docstring).
        identify_config: its settings (None: the defaults).
        join_at_s: the ground station joins at this sim time; the vehicles fly their own loiter
            until then (:mod:`tools.closed_loop.acquisition`); the duration counts from it, and
            the metrics carry ``own_min_sep_m``, the fleet's closest approach (horizontal, at
            the physics rate) while it loitered on its own.
        acquisition: add the acquisition figures (time to first fix, re-acquisitions) to the
            metrics (always with ``join_at_s`` > 0).

    Returns:
        (metrics, decision rows, hook rows). Metrics hold the summary figures except the
        scenario/method/seed labels.

    Raises:
        ValueError: a duration shorter than one sample time, or a planner command that is
            not finite.
    """
    world = World(scenario, seed=world_seed, roll_lag_s=roll_lag_s, turn_gain=turn_gain)
    ts = scenario.timing.sample_time_s
    duration = scenario.timing.duration_s if duration_s is None else float(duration_s)
    n_samples = int(round(duration / ts))
    if n_samples < 1:
        raise ValueError(f"duration {duration} s is shorter than one sample time ({ts} s)")
    ticks_per_sample, ticks_per_report = sample_ticks(scenario, world)
    min_sep_limit = scenario.vehicle.min_separation_m

    report = oracle_fixes if oracle else camera_fixes
    pending: list[TargetFix] = report(world)
    decisions: list[dict[str, Any]] = []
    hook_rows: list[dict[str, Any]] = []
    row_min_sep: list[float] = []
    row_max_sep: list[float] = []
    visible_rows = 0
    tick_min_sep = math.inf
    ticks = 0

    wind_reports = WindReports(world.n)
    wind_reports.on_tick(world)  # the report at t = 0
    tracker = RollTracker(identify_config, sample_time_s=ts) if identify else None
    att_every = max(1, int(round(1.0 / (ATTITUDE_RATE_HZ * world.dt_phys))))

    def report_attitude(w: World) -> None:
        if tracker is not None and int(round(w.t_s / w.dt_phys)) % att_every == 0:
            for i in range(w.n):
                tracker.vehicle(i + 1, float(w.roll_tau[i]))  # RLL2SRV_TCONST, as advertised
                tracker.add_attitude(i + 1, w.t_s, float(w.roll[i]), float(w.yaw[i]), float(w.airspeed[i]))

    report_attitude(world)
    own_min_sep = math.inf  # the true closest approach while the fleet loiters on its own
    if join_at_s > 0:
        def own_tick(w: World) -> None:
            nonlocal own_min_sep
            wind_reports.on_tick(w)
            report_attitude(w)
            if w.n > 1:
                own_min_sep = min(own_min_sep, float(_pair_distances(w).min()))

        pending, ticks = fly_own_loiter(world, join_at_s, ticks_per_report, ts, ticks, own_tick, report)
    join_s = world.t_s
    first_fix: float | None = None
    seen_rows: list[bool] = []

    def track_sep(w: World) -> None:
        nonlocal tick_min_sep
        wind_reports.on_tick(w)
        report_attitude(w)
        if w.n > 1:
            tick_min_sep = min(tick_min_sep, float(_pair_distances(w).min()))

    with TruthLogWriter(truth_path, world.n, pointable=world.pointable) as log:
        for k in range(n_samples):
            t = world.t_s
            uavs = uav_observations(world, wind_reports)
            fixes, pending = pending, []
            if fixes and first_fix is None:
                first_fix = min(f.t_s for f in fixes)
            t0 = time.perf_counter()
            if tracker is not None:
                uavs = tracker.apply(t, uavs)
            decision = planner.decide(t, uavs, fixes)
            elapsed_ms = (time.perf_counter() - t0) * 1e3
            apply_roll_commands(world, decision, planner.method)
            apply_gimbal_commands(world, decision)
            if tracker is not None:
                tracker.on_decision(decision)
                for sysid, roll in zip(decision.sysids, decision.roll_cmd, strict=True):
                    tracker.add_command(int(sysid), t, float(roll))
            airspeeds = apply_airspeed_commands(world, decision, planner.method)

            truth_xy, _ = world.target_state()
            est = np.asarray(decision.target_est, dtype=float)
            err = float(np.hypot(*(est[:2] - truth_xy))) if est.size >= 2 else math.nan
            decisions.append(_decision_row(t, decision, world, len(fixes), elapsed_ms, err, airspeeds))
            if hook is not None:
                hook_rows.extend(hook(k, t, uavs, planner, decision))

            new_fixes, ticks = step_sample(world, ticks_per_sample, ticks_per_report, ticks,
                                           on_tick=track_sep, report=report)
            pending.extend(new_fixes)
            seen = bool(log.write(world))
            seen_rows.append(seen)
            visible_rows += int(seen)
            if world.n > 1:
                d = _pair_distances(world)
                row_min_sep.append(float(d.min()))
                row_max_sep.append(float(d.max()))

    solve_ms = [r["solve_ms"] for r in decisions]
    costs = [r["cost"] for r in decisions]
    est_err = [r["est_err_m"] for r in decisions]
    finite_costs = [c for c in costs if math.isfinite(c)]
    metrics: dict[str, Any] = {
        "visible_s": ts * visible_rows,
        "min_sep_m": min(row_min_sep) if row_min_sep else math.nan,
        "max_sep_m": max(row_max_sep) if row_max_sep else math.nan,
        "decision_ms_p50": float(np.percentile(solve_ms, 50)),
        "decision_ms_p95": float(np.percentile(solve_ms, 95)),
        "nfev_per_decision": float(np.mean([r["nfev"] for r in decisions])),
        "steps_below_min_sep": int(sum(d < min_sep_limit for d in row_min_sep)),
        "time_guard_stops": int(sum(r.get("stop_reason") == "max_time" for r in decisions)),
        "min_sep_tick_m": tick_min_sep if math.isfinite(tick_min_sep) else math.nan,
        "mean_cost": float(np.mean(finite_costs)) if finite_costs else math.nan,
        "mean_est_err_m": float(np.nanmean(est_err)) if np.isfinite(est_err).any() else math.nan,
        "rows": n_samples,
        "sample_time_s": ts,
        "duration_s": n_samples * ts,
        "n_uavs": world.n,
        "world_seed": world_seed,
        "roll_lag_s": world.roll_lag_s,
        **({"turn_gain": world.turn_gain} if world.turn_gain != 1.0 else {}),
    }
    if acquisition or join_at_s > 0:
        metrics.update(acquisition_metrics(seen_rows, first_fix, join_s, ts))
    if join_at_s > 0:
        metrics["own_min_sep_m"] = own_min_sep if math.isfinite(own_min_sep) else math.nan
    if tracker is not None:
        models = tracker.summary()
        metrics["roll_model"] = json.dumps(models, sort_keys=True)  # one CSV cell
        for key in ("lag_s", "turn_gain", "sep_margin_m"):
            metrics[f"id_{key}"] = float(np.mean([m[key] for m in models.values()]))
    return metrics, decisions, hook_rows


def _track_config(spec: RunSpec) -> RollTrackConfig:
    """The spec's RollTrackConfig (its ``identify_config`` overrides; ints where the field is one)."""
    kinds = {f.name: f.type for f in dataclasses.fields(RollTrackConfig)}
    cast = {"int": int, "bool": bool}
    over = {k: cast.get(str(getattr(kinds.get(k), "__name__", kinds.get(k))), float)(v)
            for k, v in spec.identify_config}
    return RollTrackConfig(**over)


def run_one(spec: RunSpec) -> RunResult:
    """Run one (scenario, method, seed); top-level and picklable for process pools and Dask."""
    scenario = spec.scenario()
    if spec.target_origin == "uniform":
        scenario = independent_target_origin(scenario)
    world_seed, planner_rng = seed_streams(spec.seed)
    factory = load_factory(spec.planner_factory)
    # The planner side gets the map only (never the scenario's truth sections).
    config = build_config(spec.planner_factory, spec.base_method, scenario.map, spec.config,
                          time_guard=spec.time_guard)
    planner = factory(spec.base_method, scenario.map, planner_rng, config)
    hook = make_convergence_hook(spec, scenario.map) if spec.convergence_at else None
    wall0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cotrack-run-") as tmp:
        path = Path(tmp) / "truth.csv"
        metrics, decisions, conv = run_closed_loop(scenario, planner, world_seed, path,
                                                   spec.duration_s, hook, roll_lag_s=spec.roll_lag_s, turn_gain=spec.turn_gain,
                                                   oracle=spec.oracle_fixes, identify=spec.identify,
                                                   identify_config=_track_config(spec),
                                                   join_at_s=spec.join_at_s,
                                                   acquisition=spec.acquisition or spec.target_origin != "scenario")
        truth_csv = path.read_text(encoding="utf-8")
    summary: dict[str, Any] = {"scenario": spec.scenario_name, "method": spec.method, "seed": spec.seed}
    summary.update(metrics)
    summary["wall_s"] = time.perf_counter() - wall0
    return RunResult(spec, summary, truth_csv, decisions, conv)
