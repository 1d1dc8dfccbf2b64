"""Speed of the search belief: its predict and observe steps on each map, medians.

``python -m tools.bench_belief [--scenarios urban1,downtown,oldtown] [--repeats 200]``

For each map the belief grid of the default search settings
(:func:`gcs_planner.planning.search.searcher.belief_grid`) is built once (its build time is
printed), then ``--repeats`` times: one ``predict(Ts)`` and one ``observe(fleet)`` with the
scenario's UAVs at their start points. Prints the grid (cells, support, sub-sampled or not) and
the median and p95 of each step in ms. The first call of each step is not counted (warm-up).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from gcs_planner.contract import UavObs
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.methods import default_config
from gcs_planner.planning.search.searcher import belief_grid
from sim_vehicle.scenario import load_scenario
from tools import cli

__all__ = ["bench_map", "main"]


def bench_map(name: str, repeats: int) -> dict[str, float]:
    """Times (ms) of one map's belief: build, predict and observe medians and p95."""
    sc = load_scenario(name)
    city = sc.map
    cfg = default_config("cro", city)
    search = cfg.search
    t0 = time.perf_counter()
    b = belief_grid(city, search, 15.0)
    build_ms = (time.perf_counter() - t0) * 1e3
    v = city.vehicle
    fleet = FleetState.from_obs([UavObs(i + 1, u.x, u.y, v.altitude_m, np.radians(u.heading_deg), 0.0,
                                        v.airspeed_mps, np.radians(v.roll_limit_deg), city.sensor.tan_fov)
                                 for i, u in enumerate(sc.uavs)])
    pred, obs = [], []
    for k in range(repeats + 1):
        t = time.perf_counter()
        b.predict(city.timing.sample_time_s)
        t1 = time.perf_counter()
        b.observe(fleet)
        t2 = time.perf_counter()
        if k:
            pred.append((t1 - t) * 1e3)
            obs.append((t2 - t1) * 1e3)
    return {"cells": float(b.nx * b.ny), "support": float(b.cells_xy.shape[0]), "subsampled": float(b.subsampled),
            "build_ms": build_ms, "predict_p50": float(np.median(pred)), "predict_p95": float(np.percentile(pred, 95)),
            "observe_p50": float(np.median(obs)), "observe_p95": float(np.percentile(obs, 95))}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.bench_belief`` with ``argv``; prints a Markdown table."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--scenarios", default="urban1,downtown,oldtown", help="comma list of maps")
    ap.add_argument("--repeats", type=cli.arg_type(cli.positive_int), default=200)
    args = ap.parse_args(argv)
    print("| map | cells | support | sub-sampled | build (ms) | predict p50 / p95 (ms) | observe p50 / p95 (ms) |")
    print("|---|---|---|---|---|---|---|")
    for name in cli.comma_list(args.scenarios):
        r = bench_map(name, args.repeats)
        print(f"| {name} | {r['cells']:.0f} | {r['support']:.0f} | {'yes' if r['subsampled'] else 'no'} | "
              f"{r['build_ms']:.1f} | {r['predict_p50']:.2f} / {r['predict_p95']:.2f} | "
              f"{r['observe_p50']:.2f} / {r['observe_p95']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    cli.run(main)
