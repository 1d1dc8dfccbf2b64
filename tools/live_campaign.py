"""Live end-to-end campaign: ``gcs-planner demo`` (simulator + ground station as separate
processes over loopback UDP) for each scenario x seed, then a Markdown table.

Usage::

    python -m tools.live_campaign --scenarios urban1,urban2 --seeds 0-2 --speedup 4 --out runs/live
        [--method cro] [--inprocess DIR ...]   # DIR/summary.csv of tools.experiment for a side-by-side

Per run the visible time and the minimum separation come from the simulator's truth log
(``visible_s = Ts x rows with visible = 1``, rows 0 < t <= 100 s, the tools.experiment
convention); the ground station's own figures (detected time, reported-position minimum
separation, decision times) are listed beside them. Runs are sequential (one at a time:
the machine's cores are the simulator's and the planner's).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def _load_inprocess(paths: list[str]) -> dict[tuple[str, str, int], dict[str, str]]:
    rows: dict[tuple[str, str, int], dict[str, str]] = {}
    for d in paths:
        f = Path(d) / "summary.csv"
        if f.exists():
            for r in csv.DictReader(open(f, newline="", encoding="utf-8")):
                rows[(r["scenario"], r["method"], int(r["seed"]))] = r
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.live_campaign", description=__doc__.split("\n")[0])
    p.add_argument("--scenarios", default="urban1,urban2")
    p.add_argument("--seeds", default="0-2")
    p.add_argument("--method", default="cro")
    p.add_argument("--speedup", type=float, default=4.0)
    p.add_argument("--out", default="runs/live")
    p.add_argument("--inprocess", nargs="*", default=[], help="tools.experiment output dirs to compare with")
    p.add_argument("--extra", nargs=argparse.REMAINDER, default=[], help="more arguments for the demo")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    inproc = _load_inprocess(a.inprocess)
    results = []
    for sc in a.scenarios.split(","):
        for seed in _seeds(a.seeds):
            run_dir = out / f"{sc}-{a.method}-seed{seed}"
            cmd = [sys.executable, "-m", "gcs_planner", "demo", "--scenario", sc, "--method", a.method,
                   "--seed", str(seed), "--speedup", str(a.speedup), "--run-dir", str(run_dir),
                   "--no-viewer", *a.extra]
            load0 = os.getloadavg()[0]
            t0 = time.monotonic()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            wall = time.monotonic() - t0
            demo = run_dir / "demo.json"
            if proc.returncode != 0 or not demo.exists():
                print(f"{sc} seed {seed}: FAILED (exit {proc.returncode})\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
                continue
            d = json.loads(demo.read_text(encoding="utf-8"))
            s = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
            row = {
                "scenario": sc, "seed": seed, "visible_s": d["truth"]["visible_s"],
                "min_sep_m": d["truth"]["min_sep_m"], "detected_s": s["target_detected_s"],
                "min_sep_reported_m": s["min_separation_m"], "decisions": s["decisions"],
                "p50_ms": s["decision_ms_median"], "p95_ms": s["decision_ms_p95"],
                "skipped": s["skipped_decisions"], "wall_s": round(wall, 1), "load1": round(load0, 2),
                "cmd": " ".join(["python", "-m", "gcs_planner", "demo"] + cmd[4:]),
            }
            ip = inproc.get((sc, a.method, seed))
            row["inprocess_visible_s"] = float(ip["visible_s"]) if ip else None
            row["inprocess_min_sep_m"] = float(ip["min_sep_m"]) if ip else None
            results.append(row)
            print(f"{sc} seed {seed}: visible {row['visible_s']:.0f} s, min sep {row['min_sep_m']:.1f} m "
                  f"(in-process {row['inprocess_visible_s']}, {row['inprocess_min_sep_m']}) "
                  f"p50 {row['p50_ms']:.0f} ms, load {row['load1']}", flush=True)
    (out / "live_summary.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    lines = ["| scenario | seed | visible (truth) s | min sep (truth) m | in-process visible s | in-process min sep m "
             "| GCS detected s | decisions | decide p50 / p95 ms | load avg |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        ipv = "-" if r["inprocess_visible_s"] is None else f"{r['inprocess_visible_s']:.0f}"
        ips = "-" if r["inprocess_min_sep_m"] is None else f"{r['inprocess_min_sep_m']:.1f}"
        lines.append(f"| {r['scenario']} | {r['seed']} | {r['visible_s']:.0f} | {r['min_sep_m']:.1f} | {ipv} | {ips} "
                     f"| {r['detected_s']:.0f} | {r['decisions']} | {r['p50_ms']:.0f} / {r['p95_ms']:.0f} | {r['load1']} |")
    table = "\n".join(lines)
    (out / "live_table.md").write_text(table + "\n", encoding="utf-8")
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
