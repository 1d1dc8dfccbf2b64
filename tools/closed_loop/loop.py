"""One closed-loop run: the simulator's own World driven by a planner, in-process, no sockets.

This is the core of ``python -m tools.experiment``. The loop runs on the world's sim clock
(``sim_vehicle.world.World``, the object the ``sim-vehicle`` endpoints drive):

* ``t = 0``: the camera reports of every UAV that sees the target at t = 0 are collected.
* Each sample k = 0 .. K-1 (``K = round(duration / Ts)``), at ``t_k = k * Ts``:
  the planner decides from the UAV states (``UavObs`` built from the world's per-vehicle
  arrays, with each vehicle's simulated onboard wind estimate, as its ``WIND`` message would
  report it) and the fixes received since the previous decision; the first roll command of each
  UAV's plan is applied (``World.set_roll_commands``); the world advances ``Ts`` of sim time,
  tick by tick; camera reports are produced at the sensor's ``report_rate_hz`` on the sim
  clock during the step (as the endpoints emit CAMERA_TRACKING_GEO_STATUS), and one truth row
  is written at ``t_{k+1}``.

**Truth-row convention** (shared with ``sim-vehicle --truth-log``): rows at
``t = Ts, 2 Ts, ..., K Ts = duration``, one after each sample step, none at t = 0. The t = 0
state is the scenario's initial condition that no planner has acted on. Exactly ``K`` rows,
and ``visible_s = Ts * (number of rows with visible = 1)``, so 100 s at 1 s gives 100 rows
and at most 100 s of visibility.

What the planner is given is what the live ground station has: the map (``scenario.map``, a
:class:`uavworld.map.CityMap`), the vehicles' reported states, their wind estimates and the
camera fixes; never the scenario's truth (``[wind]``, ``[target]``, ``[[uavs]]``). An optional
hidden roll lag (``RunSpec.roll_lag_s``, ``World(..., roll_lag_s=...)``) makes the vehicles
follow a roll command more slowly than the planner's model assumes (model mismatch).

Seeding: one ``np.random.SeedSequence(seed)`` is spawned into a world stream and a planner
stream. The world stream yields the integer world seed (``World(scenario, seed=...)``: target
route and detection noise); the planner gets ``default_rng(planner_stream)``. So the same seed
gives the same run, and every method sees the same world for the same seed.
"""

from __future__ import annotations

import csv
import importlib
import io
import math
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, Planner, TargetFix, UavObs
from gcs_planner.fleet.wind import WindFilter
from sim_vehicle.scenario import Scenario, load_scenario, parse_scenario
from sim_vehicle.truth_log import TruthLogWriter
from sim_vehicle.wind_estimate import WIND_RATE_HZ
from sim_vehicle.world import Detection, World
from uavworld.map import CityMap
from uavworld.seeding import planner_rng, world_seed_for

__all__ = [
    "DEFAULT_PLANNER_FACTORY",
    "RunResult",
    "RunSpec",
    "SUMMARY_COLUMNS",
    "WindReports",
    "apply_roll_commands",
    "camera_fixes",
    "detection_to_fix",
    "oracle_fixes",
    "load_factory",
    "run_closed_loop",
    "run_one",
    "seed_streams",
    "step_sample",
    "uav_observations",
]

#: ``module:function`` of the planner factory ``f(method, city_map, rng, config) -> Planner``.
DEFAULT_PLANNER_FACTORY = "gcs_planner.planning.methods:make_planner"

#: Leading columns of ``summary.csv`` (the contract); extra columns follow.
SUMMARY_COLUMNS = (
    "scenario",
    "method",
    "seed",
    "visible_s",
    "min_sep_m",
    "max_sep_m",
    "decision_ms_p50",
    "decision_ms_p95",
    "nfev_per_decision",
)

PlannerFactory = Callable[[str, CityMap, np.random.Generator, Any], Planner]
#: Hook called after each decision, before the world steps:
#: ``hook(k, t_s, uavs, planner, decision)``; returns rows for the convergence output.
DecisionHook = Callable[[int, float, Sequence[UavObs], Planner, Decision], list[dict[str, Any]]]


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, picklable (it travels to worker processes and Dask workers).

    Attributes:
        scenario_toml: the scenario file's text (so remote workers need no shared files).
        scenario_name: label used in output names (the scenario's ``name``).
        method: planner method name passed to the factory (cro, ga, pso, cmaes, lgvf, ...).
        seed: run seed (see module docstring).
        duration_s: sim duration; ``None`` = the scenario's ``timing.duration_s``.
        planner_factory: ``module:function`` building the planner.
        config: planner configuration overrides as ``((dotted.key, value), ...)``; the
            factory-side translation is done by ``tools.planner_config``.
        convergence_at: decision instants (s) at which the convergence study re-solves the
            planner's problem with every optimizer (empty = off).
        convergence_methods: optimizers compared in the convergence study.
        convergence_reps: independent optimizer seeds per optimizer in that study.
        time_guard: keep the planner's per-solve wall-clock guard (default off: solves stop
            on their evaluation budget only, so results do not depend on machine load).
        planner_method: for a variant (``--variant LABEL=BASE:...``), the factory's method;
            ``method`` is then the label used in outputs.
        roll_lag_s: hidden first-order lag of the vehicles' roll response, seconds (0: the
            planner's model exactly); ``World(..., roll_lag_s=...)``.
        oracle_fixes: a DIAGNOSTIC, never a result: the planner gets a noise-free fix of the true
            target at every report instant, seen or not (:func:`oracle_fixes`), so it always
            knows where the target is and how fast it moves, but not where it will go. What
            such a planner still loses is lost to geometry, the horizon and occlusion, not to
            estimation or search.
    """

    scenario_toml: str
    scenario_name: str
    method: str
    seed: int
    duration_s: float | None = None
    planner_factory: str = DEFAULT_PLANNER_FACTORY
    config: tuple[tuple[str, Any], ...] = ()
    convergence_at: tuple[float, ...] = ()
    convergence_methods: tuple[str, ...] = ("cro", "ga", "pso", "cmaes")
    convergence_reps: int = 1
    time_guard: bool = False
    planner_method: str | None = None
    roll_lag_s: float = 0.0
    oracle_fixes: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.roll_lag_s) and self.roll_lag_s >= 0.0):
            raise ValueError(f"roll_lag_s must be a finite number >= 0, got {self.roll_lag_s!r}")

    @property
    def base_method(self) -> str:
        """The planner method built by the factory (``method`` is the label of a variant)."""
        return self.planner_method or self.method

    @property
    def run_name(self) -> str:
        return f"{self.scenario_name}_{self.method}_seed{self.seed}"

    def scenario(self) -> Scenario:
        return parse_scenario(self.scenario_toml, source=f"<{self.scenario_name}>",
                              default_name=self.scenario_name)


@dataclass(frozen=True)
class RunResult:
    """What a run returns to the campaign driver (plain data, picklable).

    Attributes:
        spec: the run's spec.
        summary: one ``summary.csv`` row (``SUMMARY_COLUMNS`` first, extras after).
        truth_csv: the run's truth log, exactly the ``sim-vehicle --truth-log`` format.
        decisions: one dict per decision (``t, cost, nfev, solve_ms, ...``).
        convergence: convergence-study rows (``t, optimizer, rep, nfev, best_cost``).
    """

    spec: RunSpec
    summary: dict[str, Any]
    truth_csv: str
    decisions: list[dict[str, Any]] = field(default_factory=list)
    convergence: list[dict[str, Any]] = field(default_factory=list)


def seed_streams(seed: int) -> tuple[int, np.random.Generator]:
    """Split a run seed into (world seed, planner generator) via one SeedSequence."""
    return world_seed_for(seed), planner_rng(seed)


def load_factory(ref: str) -> PlannerFactory:
    """Import ``module:function``; a clear error if it does not exist."""
    mod_name, sep, attr = ref.partition(":")
    if not sep or not mod_name or not attr:
        raise ValueError(f"planner factory must be 'module:function', got {ref!r}")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ValueError(f"cannot import planner factory module {mod_name!r}: {exc}") from exc
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ValueError(f"{mod_name!r} has no callable {attr!r}")
    return fn  # type: ignore[no-any-return]


def detection_to_fix(det: Detection) -> TargetFix:
    """A world detection as the ground station receives it (same ENU frame, sysid = index + 1)."""
    return TargetFix(
        sysid=det.uav_index + 1,
        t_s=det.t_s,
        position=np.asarray(det.position, dtype=np.float64).copy(),
        velocity=np.asarray(det.velocity, dtype=np.float64).copy(),
        h_acc_m=float(det.h_acc_m),
        vel_acc_mps=float(det.vel_acc_mps),
    )


class WindReports:
    """The ground station's view of the wind, in-process, as the live one builds it.

    Each vehicle's onboard estimate (``world.wind_estimate``) is "reported" at the simulator's
    ``WIND`` rate (:data:`sim_vehicle.wind_estimate.WIND_RATE_HZ`, sim time) and fused by the
    ground station's own per-vehicle :class:`gcs_planner.fleet.wind.WindFilter`, so the planner gets the
    same filtered wind in-process as over MAVLink (up to the wire's float32 rounding).
    Call :meth:`on_tick` after every physics tick.
    """

    def __init__(self, n: int) -> None:
        self.filters = [WindFilter(name=f"uav{i + 1}") for i in range(n)]
        self._period = 1.0 / WIND_RATE_HZ
        self._next_s = 0.0

    def on_tick(self, world: World) -> None:
        if world.t_s + 1e-9 < self._next_s:
            return
        for i, f in enumerate(self.filters):
            speed, direction = world.wind_estimate.speed_direction(i)
            f.update(world.t_s, direction, speed)
        while self._next_s <= world.t_s + 1e-9:
            self._next_s += self._period

    def en(self) -> np.ndarray:
        """(N, 2) filtered (east, north) winds, m/s."""
        return np.array([f.en for f in self.filters], dtype=np.float64).reshape(-1, 2)


def uav_observations(world: World, wind: WindReports | None = None) -> list[UavObs]:
    """The fleet as the ground station sees it (actual roll, as ATTITUDE reports it).

    The wind is the ground station's filtered view of each vehicle's WIND reports (``wind``);
    without one, each vehicle's raw onboard estimate (``world.wind_estimate``). Never the
    world's true wind.
    """
    wind = wind.en() if wind is not None else world.wind_estimate.estimates()
    return [
        UavObs(
            sysid=i + 1,
            east=float(world.east[i]),
            north=float(world.north[i]),
            alt_m=float(world.altitude[i]),
            yaw_rad=float(world.yaw[i]),
            roll_rad=float(world.roll[i]),
            airspeed_mps=float(world.airspeed[i]),
            roll_limit_rad=float(world.roll_limit[i]),
            tan_fov=float(world.tan_fov[i]),
            wind_east_mps=float(wind[i, 0]),
            wind_north_mps=float(wind[i, 1]),
        )
        for i in range(world.n)
    ]


def _pair_distances(world: World) -> np.ndarray:
    """Pairwise horizontal distances (a<b) of the fleet now, shape (N(N-1)/2,)."""
    xy = np.column_stack([world.east, world.north])
    ia, ib = np.triu_indices(world.n, k=1)
    return np.hypot(xy[ia, 0] - xy[ib, 0], xy[ia, 1] - xy[ib, 1])


def _scalar_info(info: Mapping[str, Any]) -> dict[str, float]:
    """Numeric scalar entries of ``Decision.info`` (J terms, reaction counts, ...)."""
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


def apply_roll_commands(world: World, decision: Decision, method: str = "planner") -> None:
    """Apply the first roll command of each UAV's plan (``decision.roll_cmd``) to ``world``.

    Raises:
        ValueError: for a non-finite roll (a planner bug must not fly silently).
    """
    cmd = np.zeros(world.n)
    for sysid, roll in zip(decision.sysids, np.asarray(decision.roll_cmd, dtype=float), strict=True):
        if not math.isfinite(roll):
            raise ValueError(f"planner {method!r} returned a non-finite roll at t={world.t_s}")
        cmd[int(sysid) - 1] = roll
    world.set_roll_commands(cmd)


def camera_fixes(world: World) -> list[TargetFix]:
    """The fixes the cameras report now (what the live endpoints send)."""
    return [detection_to_fix(d) for d in world.detections()]


def oracle_fixes(world: World) -> list[TargetFix]:
    """DIAGNOSTIC only (``RunSpec.oracle_fixes``): one noise-free fix of the true target now, seen or not."""
    xy, v = world.target_state()
    return [TargetFix(sysid=1, t_s=world.t_s, position=np.asarray(xy, dtype=float).copy(),
                      velocity=np.asarray(v, dtype=float).copy(), h_acc_m=1.0, vel_acc_mps=0.5)]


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


def run_closed_loop(
    scenario: Scenario,
    planner: Planner,
    world_seed: int,
    truth_path: str | Path,
    duration_s: float | None = None,
    hook: DecisionHook | None = None,
    roll_lag_s: float = 0.0,
    oracle: bool = False,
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
        oracle: DIAGNOSTIC: :func:`oracle_fixes` instead of the cameras' (``RunSpec.oracle_fixes``).

    Returns:
        (metrics, decision rows, hook rows). Metrics hold the summary figures except the
        scenario/method/seed labels.
    """
    world = World(scenario, seed=world_seed, roll_lag_s=roll_lag_s)
    ts = scenario.timing.sample_time_s
    duration = scenario.timing.duration_s if duration_s is None else float(duration_s)
    n_samples = int(round(duration / ts))
    if n_samples < 1:
        raise ValueError(f"duration {duration} s is shorter than one sample time ({ts} s)")
    ticks_per_sample = int(round(ts / world.dt_phys))
    ticks_per_report = max(1, int(round(1.0 / (scenario.sensor.report_rate_hz * world.dt_phys))))
    min_sep_limit = scenario.vehicle.min_separation_m

    report = oracle_fixes if oracle else camera_fixes
    pending: list[TargetFix] = report(world)
    decisions: list[dict[str, Any]] = []
    hook_rows: list[dict[str, Any]] = []
    solve_ms: list[float] = []
    nfevs: list[int] = []
    costs: list[float] = []
    est_err: list[float] = []
    row_min_sep: list[float] = []
    row_max_sep: list[float] = []
    stops: list[str] = []
    visible_rows = 0
    tick_min_sep = math.inf
    ticks = 0

    wind_reports = WindReports(world.n)
    wind_reports.on_tick(world)  # the report at t = 0

    def track_sep(w: World) -> None:
        nonlocal tick_min_sep
        wind_reports.on_tick(w)
        if w.n > 1:
            tick_min_sep = min(tick_min_sep, float(_pair_distances(w).min()))

    with TruthLogWriter(truth_path, world.n) as log:
        for k in range(n_samples):
            t = world.t_s
            uavs = uav_observations(world, wind_reports)
            fixes, pending = pending, []
            t0 = time.perf_counter()
            decision = planner.decide(t, uavs, fixes)
            elapsed_ms = (time.perf_counter() - t0) * 1e3
            apply_roll_commands(world, decision, planner.method)
            # Airspeed commands (only LGVF's "phase" variant sets them): applied to the world's
            # per-vehicle airspeed, as the endpoints' AIRSPEED parameter would; the live
            # MAVLink link does not send them.
            speeds = getattr(decision, "airspeed_cmd", None)
            if speeds is not None:
                for sysid, v in zip(decision.sysids, np.asarray(speeds, dtype=float), strict=True):
                    if not (math.isfinite(v) and v > 0):
                        raise ValueError(f"planner {planner.method!r} returned airspeed {v} at t={t}")
                    world.airspeed[int(sysid) - 1] = v

            truth_xy, _ = world.target_state()
            est = np.asarray(decision.target_est, dtype=float)
            err = float(np.hypot(*(est[:2] - truth_xy))) if est.size >= 2 else math.nan
            row: dict[str, Any] = {
                "t": round(t, 6),
                "cost": float(decision.cost),
                "nfev": int(decision.nfev),
                "solve_ms": elapsed_ms,
                "n_fixes": len(fixes),
                "est_err_m": err,
            }
            for i in range(world.n):
                row[f"uav{i + 1}_roll_cmd_deg"] = math.degrees(world.roll_cmd[i])
            if speeds is not None:
                for i in range(world.n):
                    row[f"uav{i + 1}_airspeed_mps"] = float(world.airspeed[i])
            row.update(_scalar_info(decision.info))
            stop = decision.info.get("stop_reason") if isinstance(decision.info, Mapping) else None
            if isinstance(stop, str):
                row["stop_reason"] = stop
                stops.append(stop)
            decisions.append(row)
            solve_ms.append(elapsed_ms)
            nfevs.append(int(decision.nfev))
            costs.append(float(decision.cost))
            est_err.append(err)
            if hook is not None:
                hook_rows.extend(hook(k, t, uavs, planner, decision))

            new_fixes, ticks = step_sample(world, ticks_per_sample, ticks_per_report, ticks, on_tick=track_sep,
                                           report=report)
            pending.extend(new_fixes)
            visible_rows += int(log.write(world))
            if world.n > 1:
                d = _pair_distances(world)
                row_min_sep.append(float(d.min()))
                row_max_sep.append(float(d.max()))

    finite_costs = [c for c in costs if math.isfinite(c)]
    metrics: dict[str, Any] = {
        "visible_s": ts * visible_rows,
        "min_sep_m": min(row_min_sep) if row_min_sep else math.nan,
        "max_sep_m": max(row_max_sep) if row_max_sep else math.nan,
        "decision_ms_p50": float(np.percentile(solve_ms, 50)),
        "decision_ms_p95": float(np.percentile(solve_ms, 95)),
        "nfev_per_decision": float(np.mean(nfevs)),
        "steps_below_min_sep": int(sum(d < min_sep_limit for d in row_min_sep)),
        "time_guard_stops": int(sum(s == "max_time" for s in stops)),
        "min_sep_tick_m": tick_min_sep if math.isfinite(tick_min_sep) else math.nan,
        "mean_cost": float(np.mean(finite_costs)) if finite_costs else math.nan,
        "mean_est_err_m": float(np.nanmean(est_err)) if np.isfinite(est_err).any() else math.nan,
        "rows": n_samples,
        "sample_time_s": ts,
        "duration_s": n_samples * ts,
        "n_uavs": world.n,
        "world_seed": world_seed,
        "roll_lag_s": world.roll_lag_s,
    }
    return metrics, decisions, hook_rows


def run_one(spec: RunSpec) -> RunResult:
    """Run one (scenario, method, seed); top-level and picklable for process pools and Dask."""
    # Imported here so a worker that only runs closed loops never imports the report stack.
    from tools.closed_loop.planner_config import build_config

    scenario = spec.scenario()
    world_seed, planner_rng = seed_streams(spec.seed)
    factory = load_factory(spec.planner_factory)
    # The planner side gets the map only (never the scenario's truth sections).
    config = build_config(spec.planner_factory, spec.base_method, scenario.map, spec.config,
                          time_guard=spec.time_guard)
    planner = factory(spec.base_method, scenario.map, planner_rng, config)
    hook = None
    if spec.convergence_at:
        from tools.closed_loop.convergence import make_convergence_hook

        hook = make_convergence_hook(spec, scenario.map)
    wall0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cotrack-run-") as tmp:
        path = Path(tmp) / "truth.csv"
        metrics, decisions, conv = run_closed_loop(scenario, planner, world_seed, path,
                                                    spec.duration_s, hook, roll_lag_s=spec.roll_lag_s,
                                                    oracle=spec.oracle_fixes)
        truth_csv = path.read_text(encoding="utf-8")
    summary: dict[str, Any] = {"scenario": spec.scenario_name, "method": spec.method, "seed": spec.seed}
    summary.update(metrics)
    summary["wall_s"] = time.perf_counter() - wall0
    return RunResult(spec, summary, truth_csv, decisions, conv)


def read_scenario_text(name_or_path: str) -> tuple[str, str]:
    """(scenario name, TOML text) for a built-in name or a file path (validated)."""
    from importlib import resources

    from sim_vehicle.scenario import BUILTIN_SCENARIOS

    sc = load_scenario(name_or_path)
    if name_or_path in BUILTIN_SCENARIOS:
        text = (resources.files("uavworld") / "scenarios" / f"{name_or_path}.toml").read_text(encoding="utf-8")
    else:
        text = Path(name_or_path).read_text(encoding="utf-8")
    return sc.name, text


def rows_to_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """CSV text of dict rows; columns = union of keys in first-seen order, blanks where absent."""
    cols: list[str] = []
    seen: set[str] = set()
    for r in rows:
        for key in r:
            if key not in seen:
                seen.add(key)
                cols.append(key)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, restval="", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(v) for k, v in r.items()})
    return buf.getvalue()


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(round(v, 6))
    return v
