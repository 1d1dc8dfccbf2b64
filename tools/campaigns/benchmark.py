"""Leaderboard of the planners over the scenario families ("hard cities"), resumable.

Usage::

    python -m tools.benchmark --families all|NAME,... --methods cro,ga,pso,cmaes,lgvf --seeds 0-19
        [--maps-per-family M] [--join-at S] [--target-origin scenario|uniform]
        [--workers N | --dask ADDRESS] --out DIR
        [--duration S] [--max-evals N] [--set KEY=VALUE ...] [--bootstrap-seed 0]
        [--no-figures] [--no-progress]

1. Maps: for each family (:mod:`tools.scenario_gen`; ``all`` = every family) the maps of
   seeds 0 .. M-1 (default M = 5; map 0 is the family's built-in city) are generated into
   ``DIR/maps/<family>-m<k>.toml``.
2. Campaign: every (map, method, seed) is one closed-loop run of
   :func:`tools.closed_loop.run_one`, driven by :func:`tools.campaigns.experiment.run_campaign` (same
   seeding, outputs and ``--workers`` / ``--dask`` execution as ``python -m tools.experiment``:
   ``DIR/summary.csv``, ``DIR/runs/``, ``DIR/scenarios/``, ``DIR/manifest.json``). It is always
   resumable: runs whose results are already in ``DIR`` are skipped, so an interrupted
   benchmark continues where it stopped and more seeds or methods can be added later. The
   options that change results (duration, overrides, planner) are kept in
   ``DIR/benchmark.json``; a second invocation with other ones is refused, as is a map file
   that no longer matches what the generator makes.
3. Budget: every optimizer method gets the same number of cost evaluations per decision
   (the planner's ``max_evals``, 5000 unless ``--max-evals`` / ``--set``) and no wall-clock
   guard, so a run is the same on any machine and under any load. LGVF evaluates nothing.
4. Leaderboard (:mod:`tools.reports.benchmark_stats`): ``DIR/leaderboard.csv`` and
   ``DIR/leaderboard.md``, one row per family and method, pooled over the family's maps x seeds
   (visibility mean with a seeded 95 % bootstrap interval, minimum and std; longest occlusion
   gap; the join time; time to first fix, mean with its interval, median and maximum, and the
   runs that found the target; re-acquisition after a loss, median and 95th percentile;
   minimum separation and runs under the limit; decision time p50 / p95; evaluations
   per decision), and figures in ``DIR/figures/`` (:mod:`tools.reports.benchmark_figures`).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tools import cli
from tools.campaigns.experiment import build_specs, check_methods, git_provenance, run_campaign
from tools.closed_loop import DEFAULT_PLANNER_FACTORY, build_config
from tools.scenario_gen import FAMILIES, describe, generate_family, scenario_file_text

__all__ = ["main", "write_leaderboard", "write_maps"]

log = logging.getLogger(__name__)


class BenchmarkError(ValueError):
    """A benchmark directory that does not fit the options given."""


def map_name(family: str, k: int) -> str:
    return f"{family}-m{k}"


def write_maps(out: Path, families: Sequence[str], maps_per_family: int) -> list[Path]:
    """Generate (or check) ``out/maps/<family>-m<k>.toml``; returns the paths in order."""
    d = out / "maps"
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for fam in families:
        for k in range(maps_per_family):
            name = map_name(fam, k)
            sc = generate_family(fam, k, name=name)
            text = scenario_file_text(sc, f"python -m tools.scenario_gen --family {fam} --seed {k} --name {name}")
            path = d / f"{name}.toml"
            if path.is_file() and path.read_text(encoding="utf-8") != text:
                raise BenchmarkError(f"{path} differs from what tools.scenario_gen makes now (the generator "
                                     f"changed?): its runs are not comparable; use a new --out")
            if not path.is_file():
                path.write_text(text, encoding="utf-8")
            paths.append(path)
    return paths


def _check_options(out: Path, options: dict[str, Any]) -> None:
    path = out / "benchmark.json"
    if path.is_file():
        old = json.loads(path.read_text(encoding="utf-8"))
        if old != options:
            diff = sorted(k for k in set(old) | set(options) if old.get(k) != options.get(k))
            raise BenchmarkError(f"{out} holds a benchmark run with other options ({', '.join(diff)}: "
                                 f"{ {k: old.get(k) for k in diff} }); use those or a new --out")
    else:
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(options, indent=2), encoding="utf-8")


def write_leaderboard(out: Path, *, bootstrap_seed: int = 0, figures: bool = True,
                      header: Sequence[str] = ()) -> list[Any]:
    """Read ``out`` (summary and run logs) and write leaderboard.csv/.md and the figures."""
    from tools.reports.benchmark_stats import family_of, leaderboard, render_markdown, write_csv
    from tools.reports.report_data import load_campaign

    camp = load_campaign(out)
    rows = leaderboard(camp, bootstrap_seed)
    write_csv(out / "leaderboard.csv", rows)
    paths: list[Path] = []
    if figures:
        from tools.reports.benchmark_figures import make_figures

        paths = make_figures(camp, {s: family_of(s) for s in camp.scenarios}, out / "figures")
    limits = {camp.scenario(s).vehicle.min_separation_m for s in camp.scenarios if camp.scenario(s) is not None}  # type: ignore[union-attr]
    lines = list(header)
    lines += ["### Maps", ""]
    for s in camp.scenarios:
        sc = camp.scenario(s)
        lines.append(f"- `{s}`: " + (describe(sc) if sc is not None else "(map file missing)"))
    lines.append("")
    md = render_markdown(rows, lines, paths, out, limits.pop() if len(limits) == 1 else 50.0)
    (out / "leaderboard.md").write_text(md, encoding="utf-8")
    return rows


def make_parser() -> cli.ToolParser:
    """The command line of ``python -m tools.benchmark``."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--families", default="all", help=f"all or a comma list of {','.join(FAMILIES)}")
    ap.add_argument("--methods", default="cro,ga,pso,cmaes,lgvf", help="comma list of planner methods")
    ap.add_seeds("0-19")
    ap.add_argument("--maps-per-family", type=cli.arg_type(cli.positive_int), default=5, metavar="M",
                    help="maps per family, seeds 0..M-1 (default 5)")
    ap.add_argument("--join-at", type=float, default=0.0, metavar="S",
                    help="the ground station joins at sim time S; the fleet loiters on its own until then "
                         "(tools.closed_loop.acquisition; default 0)")
    ap.add_argument("--target-origin", choices=("scenario", "uniform"), default="scenario",
                    help="the maps' target start or one drawn on the drivable ground apart from the fleet's")
    ap.add_out("benchmark directory (resumed if it exists)")
    ap.add_workers(dask=True)
    ap.add_argument("--duration", type=float, default=None, help="sim seconds per run (default: the map's, 100 s)")
    ap.add_max_evals()
    ap.add_overrides("planner config override for every run (tools.closed_loop.planner_config), repeatable")
    ap.add_argument("--bootstrap-seed", type=int, default=0, help="seed of the bootstrap intervals (default 0)")
    ap.add_argument("--planner-factory", default=DEFAULT_PLANNER_FACTORY, help=argparse.SUPPRESS)
    ap.add_argument("--oracle-fixes", action="store_true",
                    help="DIAGNOSTIC, not a result: the planners get a noise-free fix of the true target every "
                         "report, seen or not (what is lost then is lost to geometry, not to estimation or search)")
    ap.add_argument("--no-figures", action="store_true", help="tables only (no matplotlib needed)")
    ap.add_progress()
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.benchmark`` with ``argv``; 0 if every run succeeded, 1 otherwise."""
    cli.setup_logging()
    ap = make_parser()
    args = ap.parse_args(argv)
    wall0 = time.perf_counter()
    out = Path(args.out)
    try:
        families = list(FAMILIES) if args.families.strip() == "all" else cli.comma_list(args.families)
        unknown = [f for f in families if f not in FAMILIES]
        if unknown or not families:
            raise ValueError(f"unknown famil{'y' if len(unknown) == 1 else 'ies'} {unknown}; known: {', '.join(FAMILIES)}")
        methods = cli.comma_list(args.methods)
        check_methods(methods, args.planner_factory)
        seeds = args.seeds
        overrides = cli.overrides_of(args)
        if not (args.join_at >= 0 and args.join_at < float("inf")):
            raise ValueError(f"--join-at must be a finite number >= 0, got {args.join_at}")
        acq = {"join_at_s": args.join_at} if args.join_at else {}
        if args.target_origin != "scenario":
            acq["target_origin"] = args.target_origin
        _check_options(out, {"duration_s": args.duration, "overrides": [list(o) for o in overrides],
                             "planner_factory": args.planner_factory, "time_guard": False,
                             **({"oracle_fixes": True} if args.oracle_fixes else {}), **acq})
        maps = write_maps(out, families, args.maps_per_family)
        specs = build_specs([str(p) for p in maps], methods, seeds, duration_s=args.duration,
                            planner_factory=args.planner_factory, overrides=overrides,
                            oracle_fixes=args.oracle_fixes, join_at_s=args.join_at,
                            target_origin=args.target_origin, acquisition=True)
    except ValueError as exc:  # includes BenchmarkError and ScenarioError
        ap.error(str(exc))
    argv_list = list(sys.argv[1:] if argv is None else argv)
    manifest = {"argv": argv_list, "families": families, "methods": methods, "seeds": seeds,
                "maps_per_family": args.maps_per_family, "duration_s": args.duration,
                "overrides": [list(o) for o in overrides], "time_guard": False, "oracle_fixes": args.oracle_fixes,
                "join_at_s": args.join_at, "target_origin": args.target_origin,
                **git_provenance()}
    print(f"{len(specs)} runs ({len(maps)} maps x {len(methods)} methods x {len(seeds)} seeds) -> {out}", flush=True)
    _, failures = run_campaign(specs, out, workers=args.workers, dask=args.dask, progress=not args.no_progress,
                               manifest=manifest, resume=True)
    doc = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    budget = _budget_line(args.planner_factory, maps[0], overrides)
    header = ["# Benchmark leaderboard", "",
              f"Command: `{ap.command_line(argv)}`", ""]
    if args.oracle_fixes:
        header += ["**DIAGNOSTIC (`--oracle-fixes`), not a result:** every planner was handed a noise-free fix of "
                   "the true target at every report instant, seen or not. It knew where the target was and how "
                   "fast it moved, never where it would go; what it still lost is lost to the fleet's geometry, "
                   "the horizon and occlusion.", ""]
    if doc.get("git_commit"):
        mod = doc.get("git_modified") or []
        header += [f"Code: commit `{doc['git_commit'][:12]}`" + (f", uncommitted changes in {', '.join(mod)}" if mod else ", clean"), ""]
    header += [f"{len(doc['runs'])} runs, {len(doc['resumed'])} of them kept from earlier invocations"
               + (f"; **{len(failures)} failed** (manifest.json)" if failures else "") + ". " + budget,
               "Statistics: tools/reports/benchmark_stats.py (bootstrap: 10,000 resamples, seed "
               f"{args.bootstrap_seed}; gaps and re-acquisition from the truth logs at the sample time).", ""]
    rows = write_leaderboard(out, bootstrap_seed=args.bootstrap_seed, figures=not args.no_figures, header=header)
    for r in rows:
        print(f"{r.family:>9} {r.method:>6}: {r.runs:3d} runs, visible {r.vis_mean_s:6.1f} s "
              f"[{r.vis_ci_lo_s:.1f}, {r.vis_ci_hi_s:.1f}], min {r.vis_min_s:5.1f}, longest gap {r.longest_gap_s:4.0f} s, "
              f"first fix median {r.first_fix_median_s:.0f} s ({r.found}/{r.runs} found), "
              f"re-acquire median / p95 {r.reacquire_median_s:.1f} / {r.reacquire_p95_s:.1f} s, "
              f"min sep {r.min_sep_m:4.0f} m, decide p50 {r.decision_ms_p50:.1f} ms")
    print(f"leaderboard: {out / 'leaderboard.md'} ({time.perf_counter() - wall0:.0f} s wall)")
    for name, err in failures:
        print(f"FAILED {name}: {err}", file=sys.stderr)
    return 1 if failures else 0


def _budget_line(factory: str, a_map: Path, overrides: Sequence[tuple[str, Any]]) -> str:
    """The evaluation budget every optimizer gets, from the planner config the runs use."""
    from sim_vehicle.scenario import load_scenario

    try:
        cfg = build_config(factory, "cro", load_scenario(a_map).map, overrides, time_guard=False)
    except (ValueError, ImportError):
        return "Budget: as configured by the planner factory."
    evals = getattr(cfg, "max_evals", None)
    if evals is None:
        return "Budget: as configured by the planner factory."
    return (f"Budget: every optimizer gets {evals} cost evaluations per decision and no wall-clock "
            "guard (results independent of machine load); LGVF evaluates nothing.")


if __name__ == "__main__":
    cli.run(main)
