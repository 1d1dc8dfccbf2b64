"""The acquisition campaign of ``python -m tools.late_start --join-at``: time to first fix and re-acquisition.

Each job is one in-process run (:func:`tools.closed_loop.run_one`) whose ground station joins at
sim time S (``--join-at``; the fleet loiters on its own until then,
:mod:`tools.closed_loop.acquisition`), optionally with the target's start drawn on the drivable
ground independently of the fleet's (``--target-origin uniform``). No wall-clock guard: solves
stop on their evaluation budget, so the figures do not depend on the machine's load.

Per run it prints the time to the first fix (from the first decision), the losses and their
re-acquisition times, the visible seconds and the fleet's closest approach while it loitered on
its own before the join; per map the physical bound
(:func:`tools.closed_loop.acquisition.search_bound`) and the first-fix median and maximum
against it; over all runs the re-acquisition median and 95th percentile (every recovered loss
of every run pooled, the leaderboard's rule).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from sim_vehicle.scenario import load_scenario
from tools.closed_loop import RunSpec, read_scenario_text, run_one
from tools.closed_loop.acquisition import search_bound
from tools.reports.benchmark_stats import occlusion_gaps

__all__ = ["AcqJob", "acquisition_job", "report_acquisition", "run_acquisition_job"]

#: (scenario, seed, join s, method, overrides, target start)
AcqJob = tuple[str, int, float, str, tuple[tuple[str, str], ...], str]


def acquisition_job(job: AcqJob) -> RunSpec:
    """The run spec of one job."""
    scenario, seed, join, method, overrides, start = job
    name, text = read_scenario_text(scenario)
    return RunSpec(scenario_toml=text, scenario_name=name, method=method, seed=int(seed), config=overrides,
                   join_at_s=float(join), target_origin=start)


def run_acquisition_job(job: AcqJob) -> dict[str, Any]:
    """Run one job; its summary row plus ``reacquire`` (every recovered loss, s)."""
    res = run_one(acquisition_job(job))
    vis = [line.split(",") for line in res.truth_csv.splitlines()]
    col = vis[0].index("visible")
    _, rec, _ = occlusion_gaps([float(r[col]) for r in vis[1:]], float(res.summary["sample_time_s"]))
    return {**res.summary, "scenario_arg": job[0], "reacquire": rec}


def _f(x: float, nd: int = 1) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{nd}f}"


def report_acquisition(jobs: Sequence[AcqJob], results: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Print each run's line as it comes in, then the per-map and pooled figures; returns the rows."""
    rows = []
    for (sc, seed, join, *_), r in zip(jobs, results, strict=False):
        rows.append(r)
        rq = r["reacquire"]
        own = f", own-loiter min sep {_f(r['own_min_sep_m'])} m" if "own_min_sep_m" in r else ""
        print(f"{sc} seed {seed} join {join:g} s: first fix {_f(r['first_fix_s'])} s, losses {r['losses']} "
              f"({r['losses_open']} open), re-acquire median {_f(r['reacquire_median_s'])} max "
              f"{_f(r['reacquire_max_s'])} s ({len(rq)}), visible {r['visible_s']:.0f} of {r['duration_s']:.0f} s"
              f"{own}", flush=True)
    print()
    print("| map | N x 2r x v (m2/s) | free ground (km2) | full sweep (s) | perfect median (s) | runs | found | "
          "first fix median (s) [x perfect] | max (s) [x full] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for sc in dict.fromkeys(j[0] for j in jobs):
        rs = [r for r in rows if r["scenario_arg"] == sc]
        if not rs:
            continue
        b = search_bound(load_scenario(sc))
        ff = np.array([r["first_fix_s"] for r in rs], dtype=float)
        found = int(np.isfinite(ff).sum())
        # A run that never found the target counts as its whole duration (a lower bound of its time).
        ffx = np.where(np.isfinite(ff), ff, [r["duration_s"] for r in rs])
        med, mx = float(np.median(ffx)), float(ffx.max())
        print(f"| {sc} | {b['sweep_m2_per_s']:.0f} | {b['free_m2'] / 1e6:.2f} | {b['full_sweep_s']:.1f} | "
              f"{b['perfect_median_s']:.1f} | {len(rs)} | {found} | {med:.1f} [{med / b['perfect_median_s']:.2f}] | "
              f"{mx:.1f} [{mx / b['full_sweep_s']:.2f}] |")
    rec = np.array([x for r in rows for x in r["reacquire"]], dtype=float)
    open_losses = sum(int(r["losses_open"]) for r in rows)
    if rec.size:
        print(f"\nre-acquisition over {len(rows)} runs: {rec.size} recovered losses, median {np.median(rec):.1f} s, "
              f"p95 {np.percentile(rec, 95):.1f} s, max {rec.max():.1f} s; {open_losses} open at the end")
    else:
        print(f"\nre-acquisition over {len(rows)} runs: no recovered loss; {open_losses} open at the end")
    return rows
