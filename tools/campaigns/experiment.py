"""Closed-loop experiment campaigns on the simulator's own world (no sockets).

Usage::

    python -m tools.experiment --scenario urban1 [--scenario urban2|PATH ...]
        --method cro,lgvf [--method ga ...] --seeds 0-9 --out DIR
        [--duration S] [--workers N | --dask tcp://HOST:8786]
        [--max-evals N] [--set KEY=VALUE ...] [--variant LABEL=METHOD:KEY=VALUE,...] [--time-guard]
        [--roll-lag S] [--turn-gain K] [--identify [--identify-set KEY=VALUE ...]]
        [--convergence-at T[,T...] [--convergence-seeds 0,1] [--convergence-reps R]
         [--convergence-methods cro,ga,pso,cmaes]]

Every (scenario, method, seed) is one run of :func:`tools.closed_loop.run_one`; see that
module for the loop, the seeding and the truth-row convention (rows at t = Ts .. duration,
exactly duration / Ts rows). The planner is given what the live ground station has (the map,
the vehicles' reports and their onboard wind estimates), never the scenario's truth.

Model mismatch, measured in-process as the live stack would meet it: a scenario file with a
``[wind]`` section (``east_mps``, ``north_mps``, ``estimate_noise_mps``, ...) flies the world
in that wind while the planner rolls out in the vehicles' noisy, settling estimate of it;
``--roll-lag S`` gives the vehicles a hidden first-order roll lag of S seconds
(``World(..., roll_lag_s=S)``) that the planner's model does not have, ``--turn-gain K`` makes
them turn at K times the coordinated rate (``World(..., turn_gain=K)``; ArduPlane SITL's
airframe turns at ~0.7). ``--identify`` runs
the ground station's online roll identification and separation margins in the loop
(:class:`gcs_planner.fleet.roll_tracker.RollTracker`; ``--identify-set`` overrides a field of
its :class:`~gcs_planner.fleet.roll_tracker.RollTrackConfig`, e.g. ``margin_percentile=95``);
the summary then also has ``id_lag_s, id_turn_gain, id_sep_margin_m`` (fleet means at the end)
and ``roll_model`` (JSON, per vehicle). Outputs in DIR:

* ``summary.csv``: one row per run, columns ``scenario, method, seed, visible_s, min_sep_m,
  max_sep_m, decision_ms_p50, decision_ms_p95, nfev_per_decision`` then extras
  (``steps_below_min_sep, time_guard_stops, min_sep_tick_m, mean_cost, mean_est_err_m, rows, sample_time_s,
  duration_s, n_uavs, world_seed, roll_lag_s, wall_s``).
* ``runs/<scenario>_<method>_seed<k>.csv``: the truth log (``sim-vehicle --truth-log`` format).
* ``runs/<scenario>_<method>_seed<k>_decisions.csv``: per decision ``t, cost, nfev, solve_ms,
  n_fixes, est_err_m, uav{i}_roll_cmd_deg`` and the planner's numeric diagnostics.
* ``convergence/<scenario>_<method>_seed<k>.csv`` (with ``--convergence-at``): best cost vs
  evaluations of every optimizer re-solving the same problem at the chosen instants.
* ``scenarios/<name>.toml``: the scenario files used.
* ``manifest.json``: the command line, the run list, resumed runs and failures.

``--resume`` re-uses the runs already in ``DIR/summary.csv`` (with their files) and runs only
the missing ones, e.g. after an interrupted campaign or to add seeds or methods.

Budgets: by default each solve stops on its evaluation budget only (the planner's wall-clock
guard ``max_time_s`` is switched off), so every optimizer gets exactly the same number of
evaluations and a run is identical on any machine; ``--time-guard`` restores the guard
(``time_guard_stops`` in the summary then counts the solves it cut). ``--set`` overrides the
planner config (``tools.closed_loop.planner_config``), e.g. ``--set cro.c1=0.3 --set cost.w_ac=50``;
``--max-evals N`` is ``--set max_evals=N``. ``--variant cro-ke20=cro:initial_ke=20`` adds a
method column "cro-ke20" (CRO with that override) next to the others, on the same seeds, for
ablations in one report.

Decision times are wall times measured around ``planner.decide``; with ``--workers`` > 1 or a
loaded machine they include contention, so the benchmark (``tools.bench_planner``) is the
reference for speed. All other outputs are identical whatever the worker count.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import multiprocessing
import subprocess
import sys
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from gcs_planner.fleet.roll_tracker import RollTrackConfig
from tools import cli
from tools.closed_loop import (
    DEFAULT_PLANNER_FACTORY,
    SUMMARY_COLUMNS,
    RunResult,
    RunSpec,
    format_cell,
    read_scenario_text,
    rows_to_csv,
    run_one,
)
from tools.extras import require
from uavworld.map import BUILTIN_SCENARIOS

__all__ = ["METHODS", "build_specs", "check_methods", "git_provenance", "main", "make_parser", "parse_variant",
           "run_campaign", "write_result", "write_summary"]

log = logging.getLogger(__name__)

#: The planner methods named in ``--help`` (the ground station's list is the one checked).
METHODS = ("cro", "ga", "pso", "cmaes", "lgvf")


def parse_variant(text: str) -> tuple[str, str, tuple[tuple[str, str], ...]]:
    """``"cro-ke20=cro:initial_ke=20,c1=0.3"`` -> ``("cro-ke20", "cro", (("initial_ke", "20"), ...))``.

    The overrides are scoped to the base method (``cro.initial_ke``...) so they apply to its
    optimizer config first (see :mod:`tools.closed_loop.planner_config`).

    Raises:
        ValueError: a malformed variant, or a label that is a method name.
    """
    label, sep, rest = text.partition("=")
    base, _, sets = rest.partition(":")
    label, base = label.strip(), base.strip()
    if not sep or not label or not base or not label.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"--variant expects LABEL=METHOD[:KEY=VALUE,...], got {text!r}")
    if label in METHODS:
        raise ValueError(f"--variant label {label!r} is a method name; pick another label")
    pairs = cli.parse_set_args([x for x in sets.split(",") if x.strip()])
    scoped = tuple((k if k.split(".")[0] == base else f"{base}.{k}", v) for k, v in pairs)
    return label, base, scoped


def build_specs(
    scenarios: Sequence[str],
    methods: Sequence[str],
    seeds: Sequence[int],
    *,
    variants: Sequence[tuple[str, str, tuple[tuple[str, str], ...]]] = (),
    duration_s: float | None = None,
    planner_factory: str = DEFAULT_PLANNER_FACTORY,
    overrides: Sequence[tuple[str, Any]] = (),
    convergence_at: Sequence[float] = (),
    convergence_seeds: Sequence[int] | None = None,
    convergence_method: str = "cro",
    convergence_reps: int = 1,
    convergence_methods: Sequence[str] = ("cro", "ga", "pso", "cmaes"),
    time_guard: bool = False,
    roll_lag_s: float = 0.0,
    oracle_fixes: bool = False,
    identify: bool = False,
    identify_config: Sequence[tuple[str, float]] = (),
    join_at_s: float = 0.0,
    target_origin: str = "scenario",
    acquisition: bool = False,
    turn_gain: float = 1.0,
) -> list[RunSpec]:
    """The run list: scenarios x methods x seeds, in that order.

    The convergence study is attached to the ``convergence_method`` runs whose seed is in
    ``convergence_seeds`` (default: the first seed).
    """
    conv_seeds = set(convergence_seeds if convergence_seeds is not None else seeds[:1])
    var = {label: (base, sets) for label, base, sets in variants}
    labels = list(dict.fromkeys(list(methods) + [v[0] for v in variants]))
    specs = []
    for sc in scenarios:
        name, text = read_scenario_text(sc)
        for m in labels:
            base, extra = var.get(m, (None, ()))
            for s in seeds:
                conv = tuple(convergence_at) if (m == convergence_method and s in conv_seeds) else ()
                specs.append(RunSpec(
                    scenario_toml=text, scenario_name=name, method=m, seed=int(s),
                    duration_s=duration_s, planner_factory=planner_factory,
                    config=tuple(overrides) + tuple(extra), convergence_at=conv,
                    convergence_reps=convergence_reps, convergence_methods=tuple(convergence_methods),
                    time_guard=time_guard, planner_method=base, roll_lag_s=roll_lag_s, turn_gain=turn_gain,
                    oracle_fixes=oracle_fixes, identify=identify, identify_config=tuple(identify_config),
                    join_at_s=join_at_s, target_origin=target_origin, acquisition=acquisition,
                ))
    names = [s.run_name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError("two scenarios share a name; give the files distinct `name =` values")
    return specs


def _identify_pair(text: str) -> tuple[str, float]:
    """``KEY=VALUE`` of ``--identify-set`` (a RollTrackConfig number field), checked."""
    key, sep, value = text.partition("=")
    fields = {f.name for f in dataclasses.fields(RollTrackConfig)} - {"identification"}
    if not sep or key not in fields:
        raise ValueError(f"--identify-set expects KEY=VALUE with KEY one of {sorted(fields)}, got {text!r}")
    try:
        return key, float(value)
    except ValueError:
        raise ValueError(f"--identify-set {key}: not a number: {value!r}") from None


def write_result(out: Path, res: RunResult) -> None:
    """Write one run's truth log, decisions and convergence rows under ``out``."""
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    name = res.spec.run_name
    (runs / f"{name}.csv").write_text(res.truth_csv, encoding="utf-8", newline="")
    (runs / f"{name}_decisions.csv").write_text(rows_to_csv(res.decisions), encoding="utf-8", newline="")
    if res.convergence:
        conv = out / "convergence"
        conv.mkdir(parents=True, exist_ok=True)
        (conv / f"{name}.csv").write_text(rows_to_csv(res.convergence), encoding="utf-8", newline="")


def write_summary(out: Path, summaries: Sequence[dict[str, Any]]) -> Path:
    """Write ``out/summary.csv``: :data:`SUMMARY_COLUMNS`, then every extra in first-seen order."""
    path = out / "summary.csv"
    extras: list[str] = []
    for s in summaries:
        extras += [k for k in s if k not in SUMMARY_COLUMNS and k not in extras]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(SUMMARY_COLUMNS) + extras, restval="", lineterminator="\n")
        w.writeheader()
        for s in summaries:
            w.writerow({k: format_cell(v) for k, v in s.items()})
    return path


def _iter_results(specs: Sequence[RunSpec], workers: int,
                  dask: str | None) -> Iterator[tuple[RunSpec, RunResult | BaseException]]:
    """(spec, result or the exception it raised) of every run, in completion order.

    Serial with one worker, else a pool of ``workers`` spawned processes, or the Dask cluster at
    ``dask``; a run that fails is yielded with its exception and the others go on.
    """
    if dask:
        distributed = require("dask.distributed", "--dask")
        with distributed.Client(dask, timeout=30) as client:
            futs = client.map(run_one, list(specs), pure=False, key=[f"cotrack-{s.run_name}" for s in specs])
            spec_of = {f.key: s for f, s in zip(futs, specs, strict=True)}
            for fut in distributed.as_completed(futs):
                try:
                    yield spec_of[fut.key], fut.result()
                except Exception as exc:  # a failed run is reported, the campaign goes on
                    yield spec_of[fut.key], exc
        return
    if workers <= 1:
        for s in specs:
            try:
                yield s, run_one(s)
            except Exception as exc:
                yield s, exc
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        fmap = {pool.submit(run_one, s): s for s in specs}
        for fut in as_completed(fmap):
            try:
                yield fmap[fut], fut.result()
            except Exception as exc:
                yield fmap[fut], exc


def _finished_runs(out: Path, specs: Sequence[RunSpec]) -> dict[str, dict[str, Any]]:
    """Summary rows already in ``out/summary.csv`` whose run files exist (for ``--resume``)."""
    path = out / "summary.csv"
    if not path.is_file():
        return {}
    wanted = {s.run_name: s for s in specs}
    done: dict[str, dict[str, Any]] = {}
    with open(path, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            name = f"{row.get('scenario')}_{row.get('method')}_seed{row.get('seed')}"
            spec = wanted.get(name)
            if spec is None:
                continue
            files = [out / "runs" / f"{name}.csv", out / "runs" / f"{name}_decisions.csv"]
            if spec.convergence_at:
                files.append(out / "convergence" / f"{name}.csv")
            if all(f.is_file() for f in files):
                row["seed"] = int(row["seed"])
                done[name] = row
    return done


class _NoBar:
    """The progress bar's interface, doing nothing (``progress=False``: no tqdm needed)."""

    def set_postfix_str(self, text: str) -> None:
        pass

    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, initial: int) -> Any:
    """A tqdm bar of runs on standard error."""
    tqdm = require("tqdm", "the progress bar (or --no-progress)").tqdm
    return tqdm(total=total, initial=initial, desc="runs", unit="run", file=sys.stderr)


def run_campaign(
    specs: Sequence[RunSpec], out: str | Path, *, workers: int = 1, dask: str | None = None,
    progress: bool = True, manifest: dict[str, Any] | None = None, resume: bool = False,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """Run every spec, write the outputs; returns (summary rows in spec order, failures).

    With ``resume``, runs already recorded in ``out/summary.csv`` (with their files) are kept
    and not run again; the caller must use the same options as the first invocation.

    Args:
        specs: the runs, in the order of the summary.
        out: the campaign directory.
        workers: local worker processes (1: in this process).
        dask: a Dask scheduler address instead of local workers.
        progress: show a progress bar on standard error (needs the 'tools' extra's tqdm).
        manifest: more entries for ``manifest.json`` (the command line, provenance).
        resume: keep the finished runs already in ``out``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    order = {s.run_name: i for i, s in enumerate(specs)}
    kept = _finished_runs(out, specs) if resume else {}
    todo = [s for s in specs if s.run_name not in kept]
    (out / "scenarios").mkdir(exist_ok=True)
    for s in specs:  # the exact scenario files, so the report can draw any map
        (out / "scenarios" / f"{s.scenario_name}.toml").write_text(s.scenario_toml, encoding="utf-8")
    summaries: list[dict[str, Any]] = list(kept.values())
    failures: list[tuple[str, str]] = []
    bar = _progress_bar(len(specs), len(kept)) if progress else _NoBar()
    try:
        for spec, res in _iter_results(todo, workers, dask) if todo else ():
            if isinstance(res, BaseException):
                log.error("run %s failed: %s: %s", spec.run_name, type(res).__name__, res)
                failures.append((spec.run_name, f"{type(res).__name__}: {res}"))
            else:
                write_result(out, res)
                summaries.append(res.summary)
                bar.set_postfix_str(f"{spec.run_name} vis={res.summary['visible_s']:.0f}s")
                write_summary(out, sorted(summaries, key=lambda r: order[f"{r['scenario']}_{r['method']}_seed{r['seed']}"]))
            bar.update(1)
    finally:
        bar.close()
    summaries.sort(key=lambda r: order[f"{r['scenario']}_{r['method']}_seed{r['seed']}"])
    write_summary(out, summaries)
    doc = dict(manifest or {})
    doc.update({
        "runs": [s.run_name for s in specs],
        "resumed": sorted(kept),
        "failures": [{"run": n, "error": e} for n, e in failures],
    })
    (out / "manifest.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return summaries, failures


def _check_optimizers(names: Sequence[str]) -> None:
    """Refuse optimizer names the registry does not know (ValueError naming them)."""
    from gcs_planner.optimizers import OPTIMIZERS

    unknown = [n for n in names if n not in OPTIMIZERS]
    if unknown:
        raise ValueError(f"--convergence-methods: unknown optimizer(s) {unknown}; registered: {sorted(OPTIMIZERS)}")


def check_methods(methods: Sequence[str], planner_factory: str) -> None:
    """Refuse planner methods the default factory does not know; other factories check their own.

    Raises:
        ValueError: naming the unknown methods and the known ones.
    """
    if planner_factory != DEFAULT_PLANNER_FACTORY:
        return
    from gcs_planner.planning.methods import METHODS as known

    bad = [m for m in methods if m not in known]
    if bad or not methods:
        raise ValueError(f"unknown method(s) {bad}; known: {', '.join(known)}")


def git_provenance() -> dict[str, Any]:
    """Commit and dirty files of the code that ran (best effort; empty outside a git tree)."""
    root = Path(__file__).resolve().parents[2]  # the checkout: tools/campaigns/experiment.py
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                "uavworld", "protocol", "gcs_planner", "sim_vehicle", "tools"], cwd=root, capture_output=True,
                               text=True, timeout=10, check=True).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        return {}
    return {"git_commit": rev, "git_modified": sorted(x[3:] for x in dirty if x.strip())}


def make_parser() -> cli.ToolParser:
    """The command line of ``python -m tools.experiment``."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--scenario", action="append", required=True,
                    help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or scenario TOML path; repeat or comma-list")
    ap.add_argument("--method", action="append", required=True,
                    help=f"planner method ({'|'.join(METHODS)}); repeat or comma-list")
    ap.add_seeds("0-9")
    ap.add_out()
    ap.add_argument("--duration", type=float, default=None, help="sim seconds (default: the scenario's)")
    ap.add_workers(dask=True)
    ap.add_max_evals()
    ap.add_overrides()
    ap.add_argument("--variant", action="append", default=[], metavar="LABEL=METHOD[:KEY=VALUE,...]",
                    help="an extra method column: METHOD with config overrides, e.g. "
                         "cro-ke20=cro:initial_ke=20 (ablations side by side; repeatable)")
    ap.add_argument("--convergence-at", type=cli.arg_type(cli.parse_times), default=(), metavar="T[,T...]",
                    help="decision instants (s) at which CRO runs re-solve the problem with every optimizer")
    ap.add_argument("--convergence-seeds", type=cli.arg_type(cli.parse_seeds), default=None, metavar="LIST",
                    help="seeds whose CRO run gets the convergence study (default: the first seed)")
    ap.add_argument("--convergence-methods", default="cro,ga,pso,cmaes",
                    help="optimizers compared in the convergence study (default cro,ga,pso,cmaes)")
    ap.add_argument("--convergence-reps", type=cli.arg_type(cli.positive_int), default=3, metavar="R",
                    help="optimizer seeds per optimizer in the convergence study (default 3)")
    ap.add_argument("--time-guard", action="store_true",
                    help="keep the planner's per-solve wall-clock guard (default: evaluations only, "
                         "so results do not depend on machine load or --workers)")
    ap.add_argument("--roll-lag", type=float, default=0.0, metavar="S",
                    help="hidden roll lag of the simulated vehicles, seconds (model mismatch; default 0)")
    ap.add_argument("--turn-gain", type=float, default=1.0, metavar="K",
                    help="hidden turn gain of the simulated vehicles: they turn at K x g tan(roll) / v "
                         "(model mismatch; default 1; ArduPlane SITL's airframe: ~0.7)")
    ap.add_argument("--identify", action="store_true",
                    help="identify each vehicle's roll response online and widen the separation by its "
                         "measured prediction error (the ground station's RollTracker)")
    ap.add_argument("--identify-set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a RollTrackConfig field (number), e.g. margin_percentile=95 (repeatable)")
    ap.add_argument("--planner-factory", default=DEFAULT_PLANNER_FACTORY, help=argparse.SUPPRESS)
    ap.add_argument("--resume", action="store_true",
                    help="keep runs already in DIR/summary.csv (same options as before) and run the rest")
    ap.add_progress()
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.experiment`` with ``argv``; 0 if every run succeeded, 1 otherwise."""
    cli.setup_logging()
    ap = make_parser()
    args = ap.parse_args(argv)
    try:
        seeds = args.seeds
        methods = cli.comma_list(args.method)
        scenarios = cli.comma_list(args.scenario)
        overrides = cli.overrides_of(args)
        conv_methods = cli.comma_list(args.convergence_methods)
        if args.convergence_at:
            _check_optimizers(conv_methods)
        variants = [parse_variant(v) for v in args.variant]
        check_methods(methods + [v[1] for v in variants], args.planner_factory)
        specs = build_specs(
            scenarios, methods, seeds, variants=variants, duration_s=args.duration, planner_factory=args.planner_factory,
            overrides=overrides, convergence_at=args.convergence_at,
            convergence_seeds=args.convergence_seeds, convergence_reps=args.convergence_reps,
            convergence_methods=conv_methods, time_guard=args.time_guard, roll_lag_s=args.roll_lag,
            identify=args.identify, identify_config=[_identify_pair(kv) for kv in args.identify_set],
            turn_gain=args.turn_gain,
        )
    except ValueError as exc:  # includes ScenarioError
        ap.error(str(exc))
    manifest = {"argv": list(sys.argv[1:] if argv is None else argv), "scenarios": scenarios, "methods": methods,
                "seeds": seeds, "duration_s": args.duration, "overrides": [list(o) for o in overrides],
                "variants": [[lab, base, [list(x) for x in sets]] for lab, base, sets in variants],
                "time_guard": args.time_guard, "roll_lag_s": args.roll_lag, "identify": args.identify,
                "identify_set": list(args.identify_set),
                **({"turn_gain": args.turn_gain} if args.turn_gain != 1.0 else {}), **git_provenance()}
    print(f"{len(specs)} runs -> {args.out}" + (" (resume)" if args.resume else ""), flush=True)
    summaries, failures = run_campaign(specs, args.out, workers=args.workers, dask=args.dask,
                                       progress=not args.no_progress, manifest=manifest,
                                       resume=args.resume)
    for s in summaries:
        print(f"{s['scenario']:>10} {s['method']:>6} seed {s['seed']:>3}: visible {float(s['visible_s']):6.1f} s, "
              f"sep [{float(s['min_sep_m']):.0f}, {float(s['max_sep_m']):.0f}] m, "
              f"decide p50 {float(s['decision_ms_p50']):.1f} ms")
    print(f"summary: {Path(args.out) / 'summary.csv'}")
    if failures:
        for name, err in failures:
            print(f"FAILED {name}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    cli.run(main)
