"""Tables and figures of an experiment directory (the paper's Tables 2-3 and Figures 6-11).

Usage::

    python -m tools.report DIR [--out DIR/report] [--no-figures]

Reads what ``python -m tools.experiment`` wrote (``summary.csv``, ``runs/``, optionally
``convergence/``) and writes ``report.md`` with, per scenario and for every method side by
side:

* Tables 2/3: visibility time mean, max, min, standard deviation (ddof = 1) and range
  (max - min) over the seeds: the paper's "variation" is undefined, so both are given; the
  range of inter-UAV distances [min, max] over every run; runs and sample steps below the
  scenario's minimum separation; decision time p50/p95 over every decision; evaluations per
  decision.
* Paired Wilcoxon signed-rank tests of CRO against each other method on visibility time
  (pairs = same seed, hence the same world). ``zero_method="pratt"`` keeps zero differences
  in the ranking (ties are common, visibility is a whole number of samples); with every
  difference zero the test is undefined and says so.
* Per-seed visibility matrix.

and PNG figures (see :mod:`tools.reports.report_figures`; both read the campaign through
:mod:`tools.reports.report_data`). The representative run of a method is
the seed whose visibility is closest to that method's median (lowest seed on ties).
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tools import cli
from tools.reports.report_data import (
    Campaign,
    RunRow,
    decision_times_ms,
    label,
    load_campaign,
    min_sep_limit,
)

__all__ = ["Campaign", "PairedTest", "RunRow", "load_campaign", "main", "render_markdown", "wilcoxon_vs"]

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class PairedTest:
    """CRO vs another method on visibility, paired by seed."""

    method: str
    n_pairs: int
    mean_diff: float
    median_diff: float
    wins: int
    ties: int
    losses: int
    statistic: float
    pvalue: float
    note: str = ""


def wilcoxon_vs(base: dict[int, float], other: dict[int, float], method: str) -> PairedTest:
    """Paired Wilcoxon signed-rank test of ``base - other`` over the seeds both have."""
    from scipy.stats import wilcoxon

    seeds = sorted(set(base) & set(other))
    d = np.array([base[s] - other[s] for s in seeds], dtype=float)
    n = len(seeds)
    wins, ties, losses = int((d > 0).sum()), int((d == 0).sum()), int((d < 0).sum())
    if n == 0:
        return PairedTest(method, 0, math.nan, math.nan, 0, 0, 0, math.nan, math.nan, "no common seeds")
    mean_d, med_d = float(d.mean()), float(np.median(d))
    if wins + losses == 0:
        return PairedTest(method, n, mean_d, med_d, wins, ties, losses, math.nan, 1.0,
                          "all paired differences are zero: no evidence of a difference")
    note = ""
    if n < 6:
        note = f"only {n} pairs: the two-sided test cannot reach p < 0.05"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = wilcoxon(d, zero_method="pratt", alternative="two-sided")
    return PairedTest(method, n, mean_d, med_d, wins, ties, losses, float(res.statistic), float(res.pvalue), note)


def _fmt(x: float, nd: int = 1) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{nd}f}"


def scenario_table(camp: Campaign, scenario: str) -> list[str]:
    """Markdown lines of the Table-2/3 style comparison for one scenario."""
    methods = [m for m in camp.methods if camp.runs(scenario, m)]
    head = "| Performance | " + " | ".join(label(m) for m in methods) + " |"
    lines = [head, "|---|" + "---|" * len(methods)]

    def row(name: str, cells: list[str]) -> None:
        lines.append(f"| {name} | " + " | ".join(cells) + " |")

    vis = {m: np.array([r["visible_s"] for r in camp.runs(scenario, m)]) for m in methods}
    dur = {m: np.array([r["duration_s"] for r in camp.runs(scenario, m)]) for m in methods}
    row("Runs (seeds)", [str(len(vis[m])) for m in methods])
    row("Sim duration per run (s)", [_fmt(float(np.nanmax(dur[m])), 0) if np.isfinite(dur[m]).any() else "n/a" for m in methods])
    row("Mean visibility time (s)", [_fmt(float(v.mean())) for v in vis.values()])
    row("Maximum visibility time (s)", [_fmt(float(v.max())) for v in vis.values()])
    row("Minimum visibility time (s)", [_fmt(float(v.min())) for v in vis.values()])
    row("Std of visibility time (s)", [_fmt(float(v.std(ddof=1))) if v.size > 1 else "n/a" for v in vis.values()])
    row("Range of visibility time, max - min (s)", [_fmt(float(v.max() - v.min())) for v in vis.values()])
    rng_cells, below_runs, below_steps = [], [], []
    for m in methods:
        runs = camp.runs(scenario, m)
        lo = min(r["min_sep_m"] for r in runs)
        hi = max(r["max_sep_m"] for r in runs)
        rng_cells.append(f"[{_fmt(lo, 0)}, {_fmt(hi, 0)}]")
        limit = min_sep_limit(camp, scenario)
        below_runs.append(f"{sum(r['min_sep_m'] < limit for r in runs)} / {len(runs)}")
        steps = [r["steps_below_min_sep"] for r in runs]
        below_steps.append(str(int(np.nansum(steps))) if np.isfinite(steps).any() else "n/a")
    row("Range of relative distances (m)", rng_cells)
    limit = min_sep_limit(camp, scenario)
    row(f"Runs ever closer than {limit:g} m", below_runs)
    row(f"Sample steps closer than {limit:g} m (all runs)", below_steps)
    tick = [min(r["min_sep_tick_m"] for r in camp.runs(scenario, m)) for m in methods]
    row("Min distance at physics rate (m)", [_fmt(t, 0) for t in tick])
    p50, p95 = [], []
    for m in methods:
        t = decision_times_ms(camp, scenario, m)
        if t.size:
            p50.append(_fmt(float(np.percentile(t, 50)), 1))
            p95.append(_fmt(float(np.percentile(t, 95)), 1))
        else:
            p50.append(_fmt(float(np.median([r["decision_ms_p50"] for r in camp.runs(scenario, m)])), 1))
            p95.append(_fmt(float(np.median([r["decision_ms_p95"] for r in camp.runs(scenario, m)])), 1))
    row("Decision time p50 (ms)", p50)
    row("Decision time p95 (ms)", p95)
    guard = [[r["time_guard_stops"] for r in camp.runs(scenario, m)] for m in methods]
    if any(np.isfinite(g).any() for g in guard):
        row("Decisions cut by the wall-clock guard", [str(int(np.nansum(g))) for g in guard])
    row("Mean target estimate error (m)",
        [_fmt(float(np.nanmean([r["mean_est_err_m"] for r in camp.runs(scenario, m)])), 1) for m in methods])
    row("Cost evaluations per decision", [_fmt(float(np.mean([r["nfev_per_decision"] for r in camp.runs(scenario, m)])), 0) for m in methods])
    return lines


def wilcoxon_table(camp: Campaign, scenario: str, base: str = "cro") -> list[str]:
    if not camp.runs(scenario, base):
        return [f"_No {label(base)} runs: no paired tests._"]
    b = {r.seed: r["visible_s"] for r in camp.runs(scenario, base)}
    lines = [f"| {label(base)} vs | pairs | mean diff (s) | median diff (s) | {label(base)} better / tie / worse | W | p (two-sided) | note |",
             "|---|---|---|---|---|---|---|---|"]
    any_row = False
    for m in camp.methods:
        if m == base or not camp.runs(scenario, m):
            continue
        any_row = True
        o = {r.seed: r["visible_s"] for r in camp.runs(scenario, m)}
        t = wilcoxon_vs(b, o, m)
        lines.append(f"| {label(m)} | {t.n_pairs} | {_fmt(t.mean_diff)} | {_fmt(t.median_diff)} | "
                     f"{t.wins} / {t.ties} / {t.losses} | {_fmt(t.statistic)} | {_fmt(t.pvalue, 4)} | {t.note} |")
    return lines if any_row else [f"_Only {label(base)} was run: no paired tests._"]


def seed_matrix(camp: Campaign, scenario: str) -> list[str]:
    methods = [m for m in camp.methods if camp.runs(scenario, m)]
    seeds = sorted({r.seed for r in camp.rows if r.scenario == scenario})
    lines = ["| seed | " + " | ".join(f"{label(m)} vis (s) / min sep (m)" for m in methods) + " |",
             "|---|" + "---|" * len(methods)]
    for s in seeds:
        cells = []
        for m in methods:
            r = next((x for x in camp.runs(scenario, m) if x.seed == s), None)
            cells.append("-" if r is None else f"{_fmt(r['visible_s'])} / {_fmt(r['min_sep_m'], 0)}")
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    return lines


#: The seed paper's Tables 2-3 (10 runs each; LGVF max/min printed swapped, corrected here).
PAPER_TABLES = {
    "urban1": ("Table 2, scenario 1", "CRO mean 95 s, max 96, min 91, variation 4, distances [51, 588] m; "
               "LGVF mean 82 s, max 84, min 79, variation 3, distances [11, 548] m"),
    "urban2": ("Table 3, scenario 2", "CRO mean 94 s, max 97, min 91, variation 4, distances [54, 608] m; "
               "LGVF mean 83 s, max 89, min 81, variation 7, distances [15, 611] m"),
}


def render_markdown(camp: Campaign, figures: dict[str, list[Path]], out_dir: Path) -> str:
    """The whole report.md text."""
    lines = [f"# Experiment report: {camp.root}", ""]
    man = camp.root / "manifest.json"
    if man.is_file():
        import json
        import shlex

        try:
            doc = json.loads(man.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            doc = {}
        argv = doc.get("argv") or []
        if argv:
            lines += ["Command (last invocation): `python -m tools.experiment " + shlex.join(argv) + "`", ""]
        if doc.get("git_commit"):
            mod = doc.get("git_modified") or []
            lines += [f"Code: commit `{doc['git_commit'][:12]}`"
                      + (f", with uncommitted changes in {', '.join(mod)}" if mod else ", clean"), ""]
        if doc.get("failures"):
            lines += [f"**Failed runs: {len(doc['failures'])}** (see manifest.json)", ""]
    lines += ["Visibility time = sample time x number of truth-log rows (t = Ts .. duration) in which at "
              "least one UAV sees the true target by the camera model. Std uses ddof = 1; range = max - min "
              "(the paper's \"variation\" is undefined). Distances are horizontal inter-UAV distances at the "
              "sample instants; the physics-rate row checks between samples too. Decision times are wall "
              "times of `planner.decide` in the experiment (contention included; see `tools.bench_planner` "
              "for the speed reference).", ""]
    for sc in camp.scenarios:
        lines += [f"## Scenario {sc}", "", f"### Table: tracking performance ({sc})", ""]
        lines += scenario_table(camp, sc)
        if sc in PAPER_TABLES:
            title, text = PAPER_TABLES[sc]
            lines += ["", f"Paper ({title}, its own map; ours is a reproduction of the setup, not of the map): {text}."]
        lines += ["", f"### Paired Wilcoxon signed-rank on visibility time ({sc})", ""]
        lines += wilcoxon_table(camp, sc)
        lines += ["", f"### Per-seed results ({sc})", ""]
        lines += seed_matrix(camp, sc)
        reps = [f"{label(m)}: seed {camp.representative(sc, m).seed}" for m in camp.methods  # type: ignore[union-attr]
                if camp.representative(sc, m) is not None]
        lines += ["", "Representative runs (median visibility): " + ", ".join(reps), ""]
        if figures and not any(p.stem.startswith("convergence_") for p in figures.get(sc, [])):
            lines += ["_No convergence figure: run the experiment with `--convergence-at T[,T...]`._", ""]
        for p in figures.get(sc, []):
            lines += [f"![{p.stem}]({p.relative_to(out_dir).as_posix()})", ""]
    if figures.get(""):
        lines += ["## Across scenarios", ""]
        for p in figures[""]:
            lines += [f"![{p.stem}]({p.relative_to(out_dir).as_posix()})", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.report`` with ``argv``; 2 if the directory holds no campaign."""
    cli.setup_logging()
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("dir", help="experiment directory (with summary.csv and runs/)")
    ap.add_argument("--out", default=None, help="report directory (default DIR/report)")
    ap.add_argument("--no-figures", action="store_true", help="tables only (no matplotlib needed)")
    args = ap.parse_args(argv)
    try:
        camp = load_campaign(args.dir)
    except (OSError, ValueError) as exc:
        return ap.fail(str(exc))
    if not camp.rows:
        return ap.fail(f"{args.dir}/summary.csv has no runs")
    out = Path(args.out) if args.out else Path(args.dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    figures: dict[str, list[Path]] = {}
    if not args.no_figures:
        from tools.reports.report_figures import make_figures

        figures = make_figures(camp, out)
    md = render_markdown(camp, figures, out)
    (out / "report.md").write_text(md, encoding="utf-8")
    print(f"report: {out / 'report.md'} ({sum(len(v) for v in figures.values())} figures)")
    return 0


if __name__ == "__main__":
    cli.run(main)
