"""Decision-time benchmark of the RHC planner: ``python -m tools.bench_planner``.

For every N in ``--fleets`` (default 3, 6, 10) and L in ``--horizons`` (default 5, 10) it flies a
closed loop on ``urban1`` (``sim_vehicle.world.World`` with N UAVs, the planner in the loop at
the default budget of 5000 evaluations, no wall-clock guard unless ``--guard``) and times every
``decide`` call with ``time.perf_counter``: these are realistic decision states (warm start,
target estimate, UAVs near the target). The first ``--warmup`` decisions are not counted
(numba's cached kernels load on the first call). Threads are limited to 1 before numpy is
imported, so BLAS/OpenMP cannot use a second core. Both wall time and the process's CPU time
are reported: on a shared machine the CPU time is the one-core figure. A second table times the cost function
alone (5000 candidates, in batches of 1, 2 and 100) at the first counted decision state.

``--sensor nadir,pointable`` times both cameras in one run, one after the other for each (N, L)
(the pointable one on the same city with the pointable gimbal,
:func:`tools.closed_loop.sensor_variant.with_sensor`), and prints the p95 ratio.

Prints Markdown: machine, method, then one row per (N, L, sensor).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import dataclasses  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from gcs_planner.planning.methods import default_config, make_planner  # noqa: E402
from sim_vehicle.scenario import parse_scenario  # noqa: E402
from sim_vehicle.world import World  # noqa: E402
from tools import cli  # noqa: E402
from tools.closed_loop import (  # noqa: E402
    apply_gimbal_commands,
    apply_roll_commands,
    camera_fixes,
    sample_ticks,
    step_sample,
    uav_observations,
)
from tools.closed_loop.run_spec import read_scenario_text  # noqa: E402
from tools.closed_loop.sensor_variant import SENSORS, with_sensor  # noqa: E402

__all__ = ["bench_cost", "cpu_model", "main", "run_case"]


def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (or platform.processor())."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def run_case(method: str, n: int, L: int, decisions: int, warmup: int, seed: int, guard: bool,
             max_evals: int, scenario: str = "urban1", sensor: str = "nadir") -> dict[str, float]:
    """Time the decisions of one closed loop on ``scenario`` with ``n`` UAVs and horizon ``L``.

    Args:
        method: planner method.
        n: fleet size.
        L: horizon steps.
        decisions: decisions timed (after the warm-up).
        warmup: decisions run first and not counted.
        seed: world seed and planner generator seed.
        guard: keep the planner's wall-clock guard.
        max_evals: cost evaluations per decision.
        scenario: the scenario flown (default urban1).
        sensor: "nadir" (the scenario's camera) or "pointable" (its city with the pointable
            gimbal, :func:`tools.closed_loop.sensor_variant.with_sensor`; the gimbals pointed
            from the decisions, as in the campaigns).

    Returns:
        Wall and CPU median / p95 (ms), the wall maximum, evaluations per decision, and the
        cost-only timings of :func:`bench_cost` at the first counted decision.
    """
    name, text = read_scenario_text(scenario)
    sc = parse_scenario(with_sensor(text, sensor, name), name)
    world = World(sc, seed=seed, n_uavs=n)
    cfg = default_config(method, sc.map)
    cfg = dataclasses.replace(cfg, horizon_steps=L, max_evals=max_evals,
                              max_time_s=cfg.max_time_s if guard else None)
    planner = make_planner(method, sc.map, np.random.default_rng(seed), cfg)
    ticks, per_report = sample_ticks(sc, world)
    pending = camera_fixes(world)
    count = 0
    times, cpu, nfev = [], [], []
    cost_bench: dict[str, float] = {}
    for k in range(warmup + decisions):
        uavs = uav_observations(world)
        t0, c0 = time.perf_counter(), time.process_time()
        d = planner.decide(world.t_s, uavs, pending)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        pending = []
        if k >= warmup:
            times.append(dt)
            cpu.append(dc)
            nfev.append(d.nfev)
            problem = getattr(planner, "last_problem", None)  # RHC planners only
            if not cost_bench and problem is not None:
                cost_bench = bench_cost(problem, max_evals, seed)
        apply_roll_commands(world, d, method)
        apply_gimbal_commands(world, d)
        pending, count = step_sample(world, ticks, per_report, count)
    ms = np.array(times) * 1e3
    cms = np.array(cpu) * 1e3
    out = {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
           "max_ms": float(ms.max()), "nfev": float(np.mean(nfev)),
           "cpu_median_ms": float(np.median(cms)), "cpu_p95_ms": float(np.percentile(cms, 95))}
    out.update(cost_bench)
    return out


def bench_cost(problem: Any, evals: int, seed: int) -> dict[str, float]:
    """Wall time of ``evals`` cost evaluations in batches of 1, 2 and 100 (ms).

    Args:
        problem: a planner's ``last_problem`` (``lower``, ``upper``, ``dim``, vectorised ``cost``).
        evals: candidates evaluated per batch size, uniform in the bounds.
        seed: seed of the candidates.
    """
    rng = np.random.default_rng(seed)
    X = rng.uniform(problem.lower, problem.upper, (evals, problem.dim))
    res = {}
    for b in (1, 2, 100):
        t0 = time.perf_counter()
        for i in range(0, evals, b):
            problem.cost(X[i:i + b])
        res[f"cost_b{b}_ms"] = (time.perf_counter() - t0) * 1e3
    return res


def _int_list(text: str) -> list[int]:
    """``"3,6,10"`` -> [3, 6, 10], every entry >= 1."""
    return [cli.positive_int(x.strip()) for x in text.split(",") if x.strip()]


def _sensor_list(text: str) -> list[str]:
    """``"nadir,pointable"`` -> ["nadir", "pointable"] (each one of :data:`SENSORS`)."""
    out = [x.strip() for x in text.split(",") if x.strip()]
    bad = [x for x in out if x not in SENSORS]
    if bad or not out:
        raise ValueError(f"sensors are {', '.join(SENSORS)}, got {text!r}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.bench_planner`` with ``argv``; prints the Markdown tables."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--method", default="cro", help="planner method (default cro)")
    ap.add_argument("--fleets", type=cli.arg_type(_int_list), default="3,6,10", metavar="N[,N...]",
                    help="fleet sizes (default 3,6,10)")
    ap.add_argument("--horizons", type=cli.arg_type(_int_list), default="5,10", metavar="L[,L...]",
                    help="horizon steps (default 5,10)")
    ap.add_argument("--decisions", type=cli.arg_type(cli.positive_int), default=30,
                    help="decisions timed per case (default 30)")
    ap.add_argument("--warmup", type=int, default=3, help="decisions not counted first (default 3)")
    ap.add_argument("--seed", type=int, default=0, help="world and planner seed (default 0)")
    ap.add_argument("--max-evals", type=cli.arg_type(cli.positive_int), default=5000,
                    help="cost evaluations per decision (default 5000)")
    ap.add_argument("--guard", action="store_true", help="keep the planner's wall-clock guard")
    ap.add_argument("--scenario", default="urban1", help="scenario flown (default urban1)")
    ap.add_argument("--sensor", type=cli.arg_type(_sensor_list), default="nadir", metavar="S[,S...]",
                    help="cameras timed one after the other in this run: nadir, pointable (default nadir)")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {platform.platform()}, {cpu_model()}, {os.cpu_count()} logical CPUs, "
          f"load avg {load:.2f}; python {platform.python_version()}, numpy {np.__version__}; threads 1")
    print(f"method: {args.method}, budget {args.max_evals} evaluations per decision, "
          f"wall-clock guard {'on' if args.guard else 'off'}, {args.scenario} closed loop seed {args.seed}, "
          f"{args.decisions} decisions after {args.warmup} warm-up")
    print()
    ratios = []
    print("| N | L | sensor | wall median ms | wall p95 ms | wall max ms | CPU median ms | CPU p95 ms | nfev/decision "
          "| cost only: 5000 evals b=1 / b=2 / b=100 ms (wall) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in args.fleets:
        for L in args.horizons:
            by: dict[str, dict[str, float]] = {}
            for sensor in args.sensor:
                r = run_case(args.method, n, L, args.decisions, args.warmup, args.seed, args.guard, args.max_evals,
                             args.scenario, sensor)
                by[sensor] = r
                cb = (f"{r.get('cost_b1_ms', float('nan')):.1f} / {r.get('cost_b2_ms', float('nan')):.1f} / "
                      f"{r.get('cost_b100_ms', float('nan')):.1f}")
                print(f"| {n} | {L} | {sensor} | {r['median_ms']:.1f} | {r['p95_ms']:.1f} | {r['max_ms']:.1f} | "
                      f"{r['cpu_median_ms']:.1f} | {r['cpu_p95_ms']:.1f} | {r['nfev']:.0f} | {cb} |", flush=True)
            if "nadir" in by and "pointable" in by:
                ratios.append((n, L, by["pointable"]["p95_ms"] / by["nadir"]["p95_ms"],
                               by["pointable"]["cpu_p95_ms"] / by["nadir"]["cpu_p95_ms"]))
    print()
    for n, L, wall, cpu in ratios:
        print(f"N={n} L={L}: p95 pointable / nadir = {wall:.2f} (wall), {cpu:.2f} (CPU)")
    if ratios:
        print()
    print("CPU = time.process_time() of this single-threaded process: the one-core figure when the "
          "machine is shared (wall time includes waiting for the CPU).")
    return 0


if __name__ == "__main__":
    cli.run(main)
