"""The ground station's start-up: ``python -m tools.bench.startup [--runs N] [--scenario urban1]``.

Starts one simulator (``python -m sim_vehicle``, free-running at ``--speedup``, default 4, as in
the README's two-terminal recipe), waits for its ``ready`` line (and ``--join-after`` wall
seconds more), then starts the ground station (``python -m gcs_planner``) ``--runs`` times in a
row against it, each for ``--duration`` sim seconds from its first decision, and reads each
run's summary:

- ``startup_wall_s``: wall seconds from the ground station's process start to its first
  decision applied (imports, the planner worker's warm-up, the links' bring-up, the decision);
- ``first_decision_ms``: the first decision's own wall time (it must fit one sample time of
  sim time: ``Ts / speed-up``, 250 ms at speed-up 4);
- the start-up steps (``extra.startup_marks_s``: the worker's imports, the planner built, the
  warm-up's end, the first engagement), median over the runs;
- the CPU seconds of the main process to its first decision and of the planner worker to its
  warm-up's end (``extra.startup_cpu_s``): on a loaded machine the wall figures are mostly
  waiting for a core, these are the work itself.

The first run of a fresh checkout compiles numba's caches (tens of seconds); ``--discard 1``
(the default) leaves the first run out of the statistics. Printed as Markdown with the machine
(CPU, cores, load average before and after, Python, whether bytecode is cached); ``--json PATH``
also writes every run's figures.
"""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tools import cli
from tools.bench.planner import cpu_model
from tools.ports import free_udp_block

__all__ = ["main", "run_once"]


def _start_sim(scenario: str, speedup: float, base_port: int, log: Path) -> subprocess.Popen[bytes]:
    """The simulator, once it printed ``ready``.

    Raises:
        RuntimeError: it ended or stayed silent for 120 s.
    """
    fh = log.open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "sim_vehicle", "--scenario", scenario, "--speedup", str(speedup),
                             "--base-port", str(base_port)], stdout=fh, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the simulator ended (status {proc.returncode}): {log.read_text(errors='replace')[-800:]}")
        if b"ready " in log.read_bytes():
            return proc
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError("the simulator printed no 'ready' within 120 s")


def run_once(scenario: str, base_port: int, duration_s: float, summary: Path, method: str = "cro") -> dict[str, Any]:
    """One ground-station run against the running simulator; its summary's start-up figures.

    Raises:
        RuntimeError: the ground station failed or made no decision.
    """
    cmd = [sys.executable, "-m", "gcs_planner", "--scenario", scenario, "--base-port", str(base_port),
           "--method", method, "--duration", str(duration_s), "--summary", str(summary), "--log-level", "WARNING"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=600)
    if proc.returncode != 0 or not summary.exists():
        raise RuntimeError(f"gcs-planner exited {proc.returncode}: {proc.stdout[-800:]}{proc.stderr[-800:]}")
    s = json.loads(summary.read_text(encoding="utf-8"))
    if s.get("startup_wall_s") is None:
        raise RuntimeError(f"no decision made: {s.get('exit_reason')}")
    return {"startup_wall_s": float(s["startup_wall_s"]), "first_decision_ms": float(s["first_decision_ms"]),
            "first_decision_t_s": float(s["first_decision_t_s"]), "decision_ms_p95": s.get("decision_ms_p95"),
            "skipped_decisions": int(s.get("skipped_decisions", 0)),
            "marks": dict(s.get("extra", {}).get("startup_marks_s", {})),
            "cpu": dict(s.get("extra", {}).get("startup_cpu_s") or {})}


def _stats(values: Sequence[float], nd: int = 2) -> str:
    if not values:
        return "n/a"
    a = np.asarray(values, dtype=float)
    return f"{np.median(a):.{nd}f} ({a.min():.{nd}f} - {a.max():.{nd}f})"


def build_parser() -> cli.ToolParser:
    """The command line (see the module doc)."""
    p = cli.ToolParser(__name__, __doc__)
    p.add_argument("--scenario", default="urban1", help="built-in name or scenario TOML (default urban1)")
    p.add_argument("--runs", type=cli.arg_type(cli.positive_int), default=6, help="ground-station starts (default 6)")
    p.add_argument("--discard", type=int, default=1, help="first runs left out of the statistics (default 1)")
    p.add_argument("--speedup", type=float, default=4.0, help="the simulator's speed-up (default 4)")
    p.add_argument("--duration", type=float, default=3.0, help="sim seconds each ground station flies (default 3)")
    p.add_argument("--join-after", type=float, default=0.0, metavar="S",
                   help="wall seconds after the simulator's ready line before the first start (default 0)")
    p.add_argument("--method", default="cro", help="planner method (default cro)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write every run's figures here")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; 0 when every run made a decision."""
    args = build_parser().parse_args(argv)
    load0 = os.getloadavg()
    base = free_udp_block(3)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as d:
        sim = _start_sim(args.scenario, args.speedup, base, Path(d) / "sim.log")
        try:
            time.sleep(max(0.0, args.join_after))
            for i in range(args.runs):
                row = run_once(args.scenario, base, args.duration, Path(d) / f"summary{i}.json", args.method)
                rows.append(row)
                print(f"run {i}: startup {row['startup_wall_s']:.2f} s, first decision {row['first_decision_ms']:.0f} ms "
                      f"at t={row['first_decision_t_s']:.1f} s sim", flush=True)
        finally:
            sim.send_signal(signal.SIGINT)
            try:
                sim.wait(15)
            except subprocess.TimeoutExpired:
                sim.kill()
    kept = rows[args.discard:] if len(rows) > args.discard else rows
    load1 = os.getloadavg()
    print(f"\nMachine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, load average "
          f"{load0[0]:.2f} before / {load1[0]:.2f} after; bytecode cache "
          f"{'off (PYTHONDONTWRITEBYTECODE)' if sys.flags.dont_write_bytecode else 'on'}")
    print(f"{args.scenario}, simulator at speed-up {args.speedup:g}, {len(kept)} of {len(rows)} runs "
          f"(first {len(rows) - len(kept)} left out: numba caches); median (min - max)\n")
    print("| figure | value |\n|---|---|")
    print(f"| startup_wall_s (process start to first decision) | {_stats([r['startup_wall_s'] for r in kept])} s |")
    print(f"| first decision | {_stats([r['first_decision_ms'] for r in kept], 0)} ms "
          f"(one sample time at this speed-up: {1000 / args.speedup:.0f} ms) |")
    print(f"| decisions skipped (over-runs) | {_stats([r['skipped_decisions'] for r in kept], 0)} |")
    for who in ("main", "worker"):
        cpu = [float(r["cpu"][who]) for r in kept if r["cpu"].get(who) is not None]
        print(f"| CPU of the {who} process to {'its first decision' if who == 'main' else 'its warm-up end'} "
              f"| {_stats(cpu)} s |")
    names = sorted({k for r in kept for k in r["marks"]}, key=lambda k: float(np.median(
        [r["marks"][k] for r in kept if k in r["marks"]])))
    for k in names:
        print(f"| step: {k} | {_stats([r['marks'][k] for r in kept if k in r['marks']])} s |")
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": rows, "load": [load0, load1], "args": vars(args)}, indent=1),
                                   encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
