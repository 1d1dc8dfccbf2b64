"""Live end-to-end campaign: ``gcs-planner demo`` for each scenario x seed, a Markdown table and a CSV.

Each run is the simulator and the ground station as separate processes over loopback UDP.

Usage::

    python -m tools.live_campaign --scenarios urban1,urban2 --seeds 0-2 --out runs/live
        [--method cro] [--speedup S] [--no-lockstep] [--workers N | --dask ADDRESS]
        [--link SPEC ...] [--inprocess DIR ...] [--extra ARG ...]

Lockstep by default (``gcs-planner --lockstep`` + ``sim-vehicle --lockstep``, see
:mod:`protocol.lockstep`): the ground station paces the simulator, so a run's result does not
depend on the machine's load or the pace, and runs can go in parallel (``--workers N``
processes here, or ``--dask ADDRESS``: ``distributed.Client(ADDRESS).map`` over a cluster's
workers, each of which must see this repository and its interpreter). ``--speedup`` then caps
the pace (default 0: as fast as possible). ``--no-lockstep`` is the free-running mode (default
speed-up 4), where the planner's wall-clock guard and the load shape the results: run those
one at a time. Each run gets its own block of UDP ports (``--base-port`` + 500 x run index,
then the first free block from there, :func:`tools.ports.free_udp_block`). ``--link SPEC``
(repeatable) is handed to the demo, which gives it to the simulator (link impairments,
``sim-vehicle --link``).

Per run the visible time and the minimum separation come from the simulator's truth log
(``visible_s = Ts x rows with visible = 1``, rows 0 < t <= duration, the tools.experiment
convention); the ground station's own figures (detected time, reported-position minimum
separation, decision times, link loss, vehicles lost) and the run's wall time are listed
beside them.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from tools import cli
from tools.extras import require
from tools.ports import free_udp_block

__all__ = ["COLUMNS", "PORTS_PER_RUN", "build_parser", "demo_command", "main", "run_one", "table"]

#: Ports reserved per run: run i scans for its block from ``--base-port + PORTS_PER_RUN * i``.
PORTS_PER_RUN = 500

#: Columns of ``live_summary.csv`` (one row per run).
COLUMNS = ("scenario", "seed", "method", "autopilot", "lockstep", "visible_s", "min_sep_m", "inprocess_visible_s",
           "inprocess_min_sep_m", "detected_s", "min_sep_reported_m", "decisions", "p50_ms", "p95_ms", "skipped",
           "vehicles_lost", "link_loss_max", "max_gap_sim_s", "roll_model", "events", "wall_s", "load1", "base_port",
           "status", "cmd")


def _load_inprocess(paths: list[str]) -> dict[tuple[str, str, int], dict[str, str]]:
    """``summary.csv`` rows of ``tools.experiment`` directories by (scenario, method, seed)."""
    rows: dict[tuple[str, str, int], dict[str, str]] = {}
    for d in paths:
        f = Path(d) / "summary.csv"
        if f.exists():
            with open(f, newline="", encoding="utf-8") as fh:
                for r in csv.DictReader(fh):
                    rows[(r["scenario"], r["method"], int(r["seed"]))] = r
    return rows


def demo_command(spec: dict[str, Any], base_port: int) -> list[str]:
    """The ``gcs-planner demo`` command line of one run (pure)."""
    cmd = [sys.executable, "-m", "gcs_planner", "demo", "--scenario", spec["scenario"], "--method", spec["method"],
           "--seed", str(spec["seed"]), "--speedup", f"{spec['speedup']:g}", "--run-dir", spec["run_dir"],
           "--base-port", str(base_port), "--no-viewer"]
    if spec["lockstep"]:
        cmd.append("--lockstep")
    if spec.get("autopilot", "cotrack") == "arduplane":
        cmd += ["--autopilot", "arduplane"]
        if spec.get("arduplane"):
            cmd += ["--arduplane", spec["arduplane"]]
    for link in spec["links"]:
        cmd += ["--link", link]
    return cmd + list(spec["extra"])


def run_one(spec: dict[str, Any]) -> dict[str, Any]:
    """One demo run (blocking; picklable for a process pool or a dask worker); its table row."""
    base = free_udp_block(spec.get("count", 3), first=spec["base_port"])
    cmd = demo_command(spec, base)
    run_dir = Path(spec["run_dir"])
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=spec.get("cwd"))
    wall = time.monotonic() - t0
    row: dict[str, Any] = {k: None for k in COLUMNS}
    row.update(scenario=spec["scenario"], seed=spec["seed"], method=spec["method"],
               autopilot=spec.get("autopilot", "cotrack"), lockstep=spec["lockstep"],
               wall_s=round(wall, 1), load1=round(load0, 2), base_port=base,
               cmd=" ".join(["python", "-m", "gcs_planner", "demo"] + cmd[4:]))
    demo, summ = run_dir / "demo.json", run_dir / "summary.json"
    if proc.returncode != 0 or not demo.exists() or not summ.exists():
        row["status"] = f"failed (exit {proc.returncode})"
        row["log_tail"] = proc.stdout[-2000:] + proc.stderr[-2000:]
        return row
    d = json.loads(demo.read_text(encoding="utf-8"))
    s = json.loads(summ.read_text(encoding="utf-8"))
    losses = [v["link_quality"]["loss"] for v in s.get("vehicles", []) if isinstance(v.get("link_quality"), dict)]
    truth = d["truth"]
    between = truth.get("min_sep_between_rows_m")
    gaps = [v.get("max_setpoint_gap_sim_ms") for v in s.get("vehicles", [])]
    gaps = [g for g in gaps if g is not None]
    row.update(max_gap_sim_s=round(max(gaps) / 1000.0, 2) if gaps else None,
               roll_model=_roll_models(s.get("vehicles", [])),
               events=[f"{e.get('kind')} uav{e.get('sysid')}" for e in s.get("events", [])
                       if e.get("kind") != "silent_at_end"])
    row.update(status="ok", visible_s=truth["visible_s"], min_sep_m=between if between is not None else truth["min_sep_m"],
               detected_s=s["target_detected_s"], min_sep_reported_m=s["min_separation_m"],
               decisions=s["decisions"], p50_ms=s["decision_ms_median"], p95_ms=s["decision_ms_p95"],
               skipped=s["skipped_decisions"], vehicles_lost=s.get("vehicles_lost", []),
               link_loss_max=max(losses) if losses else None)
    return row


def _roll_models(vehicles: list[dict[str, Any]]) -> str:
    """``uav1 0.35 s x0.70; ...``: each vehicle's identified lag and turn gain ('-': none)."""
    out = []
    for v in vehicles:
        rm = v.get("roll_model")
        if not isinstance(rm, dict):
            continue
        lag, gain = rm.get("lag_s"), rm.get("turn_gain")
        src = "fit" if rm.get("source") == "fit" else "adv"
        out.append(f"uav{v.get('sysid')} {_f(lag, 2)} s x{_f(gain, 2)} ({src})")
    return "; ".join(out) or "-"


def _map_local(specs: list[dict[str, Any]], workers: int) -> Iterable[dict[str, Any]]:
    """The runs' rows in order, ``workers`` at a time on this machine."""
    # Threads suffice: each run is two child processes; a thread only waits for them.
    with ThreadPoolExecutor(max_workers=max(1, workers)) as ex:
        yield from ex.map(run_one, specs)


def _map_dask(specs: list[dict[str, Any]], address: str) -> Iterable[dict[str, Any]]:
    """The runs' rows as they complete on the Dask cluster at ``address``."""
    distributed = require("distributed", "--dask")
    with distributed.Client(address) as client:
        futures = client.map(run_one, specs, pure=False)
        for fut in distributed.as_completed(futures):
            yield fut.result()


def _f(v: Any, nd: int = 0) -> str:
    return "-" if v is None else f"{float(v):.{nd}f}"


def table(results: list[dict[str, Any]]) -> str:
    """``live_table.md``: one Markdown row per run (a failed run: its status and wall time)."""
    lines = ["| scenario | seed | autopilot | visible (truth) s | min sep (truth) m | in-process visible s "
             "| in-process min sep m | GCS detected s | decisions | decide p50 / p95 ms | link loss max | lost "
             "| max setpoint gap (sim) s | roll model (lag, turn gain) | events | wall s | load avg |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        ap = r.get("autopilot") or "cotrack"
        if r["status"] != "ok":
            lines.append(f"| {r['scenario']} | {r['seed']} | {ap} | {r['status']} | | | | | | | | | | | "
                         f"| {_f(r['wall_s'], 1)} | {r['load1']} |")
            continue
        lines.append(f"| {r['scenario']} | {r['seed']} | {ap} | {_f(r['visible_s'])} | {_f(r['min_sep_m'], 1)} "
                     f"| {_f(r['inprocess_visible_s'])} | {_f(r['inprocess_min_sep_m'], 1)} | {_f(r['detected_s'])} "
                     f"| {r['decisions']} | {_f(r['p50_ms'])} / {_f(r['p95_ms'])} | {_f(r['link_loss_max'], 3)} "
                     f"| {r['vehicles_lost']} | {_f(r.get('max_gap_sim_s'), 2)} | {r.get('roll_model') or '-'} "
                     f"| {', '.join(r.get('events') or []) or '-'} | {_f(r['wall_s'], 1)} | {r['load1']} |")
    return "\n".join(lines)


def build_parser() -> cli.ToolParser:
    """The command line of ``python -m tools.live_campaign``."""
    p = cli.ToolParser(__name__, __doc__)
    p.add_argument("--scenarios", default="urban1,urban2", help="comma list (default urban1,urban2)")
    p.add_seeds("0-2")
    p.add_argument("--method", default="cro", help="planner method (default cro)")
    p.add_argument("--speedup", type=float, default=None,
                   help="pace cap in lockstep (default 0: as fast as possible); speed-up without (default 4)")
    p.add_argument("--no-lockstep", action="store_true",
                   help="free-running clocks: the wall-clock solve guard and the load shape the results")
    p.add_workers(dask=True, help="runs in parallel on this machine")
    p.add_argument("--link", action="append", default=[], metavar="SPEC",
                   help="link impairment for the simulator, e.g. all:loss=0.3,delay=0.1 (repeatable)")
    p.add_argument("--base-port", type=int, default=20000, help="ports of run i from base + 500 i (default 20000)")
    p.add_out(default="runs/live")
    p.add_argument("--inprocess", nargs="*", default=[], help="tools.experiment output dirs to compare with")
    p.add_argument("--autopilot", default="cotrack",
                   help="comma list of cotrack (cotrack's simulated planes) and arduplane (ArduPlane SITL "
                        "through sim-vehicle --autopilot; free-running only); each run once per autopilot")
    p.add_argument("--arduplane", default=None, metavar="PATH", help="the ArduPlane SITL binary (else $ARDUPLANE)")
    p.add_argument("--extra", nargs=argparse.REMAINDER, default=[], help="more arguments for the demo")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.live_campaign`` with ``argv``; 0 if every run succeeded."""
    ap = build_parser()
    a = ap.parse_args(argv)
    lockstep = not a.no_lockstep
    speedup = a.speedup if a.speedup is not None else (0.0 if lockstep else 4.0)
    if not lockstep and speedup <= 0:
        return ap.fail("--speedup must be > 0 without lockstep")
    if not lockstep and (a.workers > 1 or a.dask):
        print(f"{ap.prog}: warning: parallel runs without lockstep share the cores: the wall-clock "
              "solve guard makes their results depend on the load", file=sys.stderr)
    autopilots = cli.comma_list(a.autopilot)
    if not autopilots or any(x not in ("cotrack", "arduplane") for x in autopilots):
        return ap.fail(f"--autopilot: cotrack and/or arduplane, got {a.autopilot!r}")
    if "arduplane" in autopilots and lockstep:
        return ap.fail("--autopilot arduplane needs --no-lockstep (ArduPilot's lockstep is with its physics "
                       "backend, not over MAVLink)")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    inproc = _load_inprocess(a.inprocess)
    specs: list[dict[str, Any]] = []
    for sc in cli.comma_list(a.scenarios):
        for seed in a.seeds:
            for pilot in autopilots:
                i = len(specs)
                tag = "" if pilot == "cotrack" and len(autopilots) == 1 else f"-{pilot}"
                specs.append({"scenario": sc, "seed": seed, "method": a.method, "speedup": speedup,
                              "lockstep": lockstep, "links": list(a.link), "extra": list(a.extra),
                              "autopilot": pilot, "arduplane": a.arduplane,
                              "run_dir": str((out / f"{sc}-{a.method}-seed{seed}{tag}").resolve()),
                              "base_port": a.base_port + PORTS_PER_RUN * (i % 80), "cwd": os.getcwd()})
    mapper: Callable[[], Iterable[dict[str, Any]]] = (
        (lambda: _map_dask(specs, a.dask)) if a.dask else (lambda: _map_local(specs, a.workers)))
    t0 = time.monotonic()
    results = []
    for row in mapper():
        ip = inproc.get((row["scenario"], a.method, row["seed"])) or inproc.get(
            (Path(row["scenario"]).stem, a.method, row["seed"]))  # a scenario file: by its stem
        row["inprocess_visible_s"] = float(ip["visible_s"]) if ip else None
        row["inprocess_min_sep_m"] = float(ip["min_sep_m"]) if ip else None
        results.append(row)
        if row["status"] == "ok":
            print(f"{row['scenario']} seed {row['seed']} {row['autopilot']}: visible {row['visible_s']:.0f} s, min sep "
                  f"{_f(row['min_sep_m'], 1)} m, p50 {_f(row['p50_ms'])} ms, lost {row['vehicles_lost']}, "
                  f"wall {row['wall_s']:.1f} s, load {row['load1']}", flush=True)
        else:
            print(f"{row['scenario']} seed {row['seed']}: {row['status']}\n{row.get('log_tail', '')}", flush=True)
    results.sort(key=lambda r: (r["scenario"], r["seed"], r["autopilot"]))
    total = time.monotonic() - t0
    (out / "live_summary.json").write_text(json.dumps({"total_wall_s": round(total, 1), "runs": results},
                                                      indent=2) + "\n", encoding="utf-8")
    with open(out / "live_summary.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS), extrasaction="ignore")
        w.writeheader()
        w.writerows(results)
    text = table(results) + f"\n\n{len(results)} run(s) in {total:.1f} s wall"
    (out / "live_table.md").write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0 if all(r["status"] == "ok" for r in results) else 1


if __name__ == "__main__":
    cli.run(main)
