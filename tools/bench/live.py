"""Where a live decision's time goes: ``python -m tools.bench_live [--duration S] [--seed K]``.

Runs the live system (``tools.demo``: simulator and ground station as two processes over
loopback UDP) in lockstep at ``--speedup 0``, so every variant makes the same decisions on the
same states, and compares its decision times with the in-process reference
(``tools.bench.planner.run_case``: the same planner called directly, N = 3, L = 5, 5000
evaluations) measured in the same invocation on the same machine. Variants:

- ``process``: the default ground station (planner in a worker process, Rerun recording on);
- ``process-no-rerun``: the same without the Rerun recording;
- ``thread``: the planner in a worker thread of the ground station's process (``--planner-executor thread``).

For each it reports, over all decisions after the first ``--warmup``:

- ``worker``: the time of ``planner.decide`` inside the executor (``solve_inner_ms``);
- ``loop``: the time the ground station's loop waited for the decision (``solve_ms``: the
  worker time plus the hand-off: pickling the UAV states and fixes, the executor's queues,
  waking the event loop);
- ``hop = loop - worker``.

Printed as Markdown (machine, load average, one row per variant); numbers are medians and 95th
percentiles of per-decision wall times, in ms.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tools import cli

__all__ = ["VARIANTS", "decision_times", "main"]

#: Ground-station variants compared: name -> extra ``tools.demo`` arguments.
VARIANTS: dict[str, list[str]] = {
    "process": [],
    "process-no-rerun": ["--no-rerun"],
    "thread": ["--planner-executor", "thread"],
}


def decision_times(summary: dict[str, Any], warmup: int) -> dict[str, np.ndarray]:
    """(loop, worker, hop) per-decision times in ms from a ground-station summary."""
    rows = summary.get("extra", {}).get("decision_wall_log") or []
    rows = rows[warmup:]
    loop = np.array([float(r["solve_ms"]) for r in rows])
    worker = np.array([float(r["solve_inner_ms"]) for r in rows])
    return {"loop": loop, "worker": worker, "hop": loop - worker}


def _pct(a: np.ndarray) -> str:
    """``median / p95`` of ``a`` with one decimal ("n/a" if empty)."""
    if a.size == 0:
        return "n/a"
    return f"{np.median(a):.1f} / {np.percentile(a, 95):.1f}"


def _run_demo(extra: list[str], duration: float, seed: int, scenario: str) -> dict[str, Any]:
    """One lockstep demo at full speed with ``extra`` arguments; its ground-station summary.

    Raises:
        RuntimeError: the demo failed (its output's tail is in the message).
    """
    with tempfile.TemporaryDirectory(prefix="bench_live_") as d:
        cmd = [sys.executable, "-m", "tools.demo", "--scenario", scenario, "--lockstep", "--speedup", "0",
               "--duration", str(duration), "--seed", str(seed), "--no-viewer", "--run-dir", d, *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        summ = Path(d) / "summary.json"
        if proc.returncode != 0 or not summ.exists():
            raise RuntimeError(f"demo failed (exit {proc.returncode}): {proc.stdout[-1500:]}{proc.stderr[-1500:]}")
        return json.loads(summ.read_text(encoding="utf-8"))


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.bench_live`` with ``argv``; prints the Markdown table."""
    p = cli.ToolParser(__name__, __doc__)
    p.add_argument("--scenario", default="urban1", help="scenario (default urban1)")
    p.add_argument("--duration", type=float, default=100.0, help="sim seconds per live run (default 100)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--warmup", type=int, default=3, help="decisions not counted (default 3)")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma list of: " + ", ".join(VARIANTS))
    a = p.parse_args(argv)
    names = cli.comma_list(a.variants)
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        return p.fail(f"unknown variant(s) {unknown}; known: {list(VARIANTS)}")
    from tools.bench.planner import cpu_model, run_case

    ref = run_case("cro", 3, 5, decisions=int(a.duration), warmup=a.warmup, seed=a.seed, guard=False,
                   max_evals=5000)
    print(f"Machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
          f"load average at start {os.getloadavg()[0]:.2f}")
    print(f"In-process reference (tools.bench_planner, cro, N=3, L=5, 5000 evals): decide p50 / p95 "
          f"{ref['median_ms']:.1f} / {ref['p95_ms']:.1f} ms\n")
    print("| variant | decisions | worker p50 / p95 ms | loop p50 / p95 ms | hop p50 / p95 ms | loop p95 / in-process p95 |")
    print("|---|---|---|---|---|---|")
    for name in names:
        s = _run_demo(VARIANTS[name], a.duration, a.seed, a.scenario)
        t = decision_times(s, a.warmup)
        ratio = (np.percentile(t["loop"], 95) / ref["p95_ms"]) if t["loop"].size else float("nan")
        print(f"| {name} | {t['loop'].size} | {_pct(t['worker'])} | {_pct(t['loop'])} | {_pct(t['hop'])} | "
              f"{ratio:.2f} |", flush=True)
    print(f"\nload average at end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    cli.run(main)
