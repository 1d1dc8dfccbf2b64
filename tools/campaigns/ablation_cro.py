"""CRO ablation on the planner's own problems: CRO variants against GA, PSO, CMA-ES and random search.

``python -m tools.ablation_cro --scenario urban1,urban2 --seeds 0-2 --at 10,25,40,55,70,85
--reps 3 --out DIR [--workers 2] [--set KEY=VALUE ...]``

For each (scenario, seed) a CRO closed loop runs (:mod:`tools.closed_loop`, planner defaults, no
wall-clock guard; ``--set`` overrides as in ``tools.experiment``). Right after the decisions at
the instants ``--at``, the planner's own problem of that instant (``planner.last_problem``,
as :mod:`tools.closed_loop.convergence`) is solved again by every variant below, each with the
run's evaluation budget, no time guard, and the same initial population
(:func:`tools.closed_loop.convergence.shared_initial_rows`: warm start, hold row, uniform rows from
``SeedSequence([seed, k, rep, 1])``, the convergence study's draws). Every CRO variant uses the
same optimizer stream (``SeedSequence([seed, k, rep, 2, 0])``, common random numbers); GA, PSO,
CMA-ES and random search use the convergence study's streams. The compiled CRO engine is used
(the problem carries the cost kernel), except for the ``cro-cost/100`` check, which runs the
Python engine on the cost divided by 100 to confirm that ``energy_unit`` is the same thing.

Variants: the references ``ga``, ``pso``, ``cmaes``, ``random``; ``cro`` (Table 1 as is);
``cro-u10|u100|u1000`` (``CROConfig.energy_unit``, i.e. the cost divided by u with Table 1
unchanged); ``cro-ke2|ke20`` (InitialKE); ``cro-nosyn`` (beta = -1: no synthesis);
``cro-alpha50``; ``cro-all`` (perturb all coordinates); ``cro-c1=0.05|0.3``;
``cro-c2=1|5``; ``cro-nowarm`` (the warm-start row left out of the initial population);
``--extra LABEL=KEY=VALUE,...`` adds more CRO variants (CROConfig fields; ``warm=0``;
``cost_scale=S,cost_shift=C``: CRO, Python engine, on ``(J + C) / S``, to probe the cost's
scale and level).

Scores per (decision, rep): ``best`` = the lowest cost any variant reached at that decision
(all reps); ``D`` = random search's mean final cost minus ``best``; normalised gap
``(final - best) / D`` (0 = best of all, 1 = random search); rank among the variants (1 =
best); ``n_1pct`` = first evaluation at which the variant's best-so-far is within ``0.01 D``
of its own final value; ``gap@1000``, ``gap@2500``: the gap of the best-so-far at those
evaluation counts. Writes ``DIR/results.csv`` (one row per variant, decision and rep, with
CRO's reaction counts), ``DIR/curves.csv`` (best-so-far every 100 evaluations),
``DIR/table.md`` (printed too) and ``DIR/convergence.png`` (median gap against evaluations).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from sim_vehicle.scenario import parse_scenario
from tools import cli
from tools.closed_loop import (
    DEFAULT_PLANNER_FACTORY,
    build_config,
    lead_rows,
    load_factory,
    plans_by_sysid,
    read_scenario_text,
    run_closed_loop,
    seed_streams,
    shared_initial_rows,
)
from tools.extras import pyplot

__all__ = ["REFERENCES", "default_variants", "main", "run_ablation", "summarise"]

#: Reference optimizers and their index in the convergence study's method order
#: (``tools.closed_loop.RunSpec.convergence_methods``), which picks their stream.
REFERENCES = {"ga": 1, "pso": 2, "cmaes": 3, "random": 4}
GRID_STEP = 100


def default_variants() -> list[tuple[str, dict[str, Any]]]:
    """(label, spec) of the CRO variants: ``cfg`` CROConfig overrides, ``warm``, ``scale``."""
    v: list[tuple[str, dict[str, Any]]] = [("cro", {})]
    v += [(f"cro-u{u}", {"cfg": {"energy_unit": float(u)}}) for u in (10, 100, 1000)]
    v += [("cro-cost/100", {"scale": 100.0})]
    v += [(f"cro-ke{k}", {"cfg": {"initial_ke": float(k)}}) for k in (2, 20)]
    v += [("cro-nosyn", {"cfg": {"beta": -1.0}}), ("cro-alpha50", {"cfg": {"alpha": 50.0}}),
          ("cro-all", {"cfg": {"perturb": "all"}})]
    v += [(f"cro-c1={c}", {"cfg": {"c1": c}}) for c in (0.05, 0.3)]
    v += [(f"cro-c2={c:g}", {"cfg": {"c2": float(c)}}) for c in (1, 5)]
    v += [("cro-nowarm", {"warm": False})]
    return v


def _parse_extra(text: str) -> tuple[str, dict[str, Any]]:
    """``--extra LABEL=KEY=VALUE,...`` -> (label, spec) of one more CRO variant.

    Raises:
        ValueError: a malformed variant, or CROConfig fields it does not have.
    """
    label, _, rest = text.partition("=")
    cfg: dict[str, Any] = {}
    warm = True
    extra: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        if key == "warm":
            warm = value.lower() in ("1", "true", "yes")
            continue
        if key in ("cost_scale", "cost_shift"):  # CRO (Python engine) on (J + shift) / scale
            extra[key[5:]] = float(value)
            continue
        try:
            cfg[key] = float(value)
        except ValueError:
            cfg[key] = value
    if not label or not (cfg or extra or not warm):
        raise ValueError(f"--extra expects LABEL=KEY=VALUE[,KEY=VALUE...], got {text!r}")
    from gcs_planner.optimizers import CROConfig

    try:
        CROConfig(**cfg)  # fail here, not in a worker
    except TypeError as exc:
        raise ValueError(f"--extra {text!r}: {exc} (the label may not contain '=')") from None
    return label, {"cfg": cfg, "warm": warm, **extra}


def _solve_all(problem: Any, uavs: Any, prev_plans: dict[int, np.ndarray], seed: int, k: int,
               reps: int, max_evals: int, init_rows_cap: int, city_map: Any,
               variants: Sequence[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """Every variant on one decision's problem, ``reps`` times; one row per (variant, rep)."""
    from gcs_planner.optimizers import Budget, Problem, minimize
    from gcs_planner.optimizers.registry import init_rows
    from gcs_planner.planning.cost_cfunc import horizon_kernel
    from gcs_planner.planning.methods import default_config

    lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
    hold, warm = lead_rows(uavs, prev_plans, problem.horizon)
    prob = Problem(problem.cost, lower, upper, name=f"ablation@{k}", kernel=horizon_kernel(problem))
    # Table 1 in raw cost units, whatever the planner's default energy unit is
    cro_base = dataclasses.replace(default_config("cro", city_map).optimizer, energy_unit=1.0)
    rows: list[dict[str, Any]] = []
    for rep in range(reps):
        def pop(with_warm: bool, rep: int = rep) -> np.ndarray:
            rng = np.random.default_rng(np.random.SeedSequence([seed, k, rep, 1]))
            return shared_initial_rows(lower, upper, hold, warm if with_warm else None, init_rows_cap, rng)

        jobs: list[tuple[Any, ...]] = []
        for name, j in REFERENCES.items():
            cfg = default_config(name, city_map).optimizer
            jobs.append((name, name, cfg, prob, pop(True)[: min(init_rows_cap, init_rows(name, cfg))], j))
        for label, spec in variants:
            cfg = dataclasses.replace(cro_base, **spec.get("cfg", {}))
            scale, shift = float(spec.get("scale", 1.0)), float(spec.get("shift", 0.0))
            p = prob
            if scale != 1.0 or shift != 0.0:  # CRO on (J + shift) / scale, Python engine (no kernel)
                p = Problem(lambda X, s=scale, c=shift: (problem.cost(X) + c) / s, lower, upper, name=prob.name)
                cfg = dataclasses.replace(cfg, max_batch=1, engine="python")
            init = pop(spec.get("warm", True))[: min(init_rows_cap, cfg.pop_size)]
            jobs.append((label, "cro", cfg, p, init, 0, scale, shift))
        for label, method, cfg, p, init, j, *affine in jobs:
            scale, shift = affine if affine else (1.0, 0.0)
            rng = np.random.default_rng(np.random.SeedSequence([seed, k, rep, 2, j]))
            t0 = time.perf_counter()
            res = minimize(p, method, Budget(max_evals=max_evals), rng, init=init, config=cfg)
            hist = np.asarray(res.history, dtype=float).reshape(-1, 2).copy()
            hist[:, 1] = hist[:, 1] * scale - shift  # back to the planner's cost
            info = res.info
            row: dict[str, Any] = {
                "variant": label, "rep": rep, "final": float(res.fun) * scale - shift, "nfev": int(res.nfev),
                "solve_ms": 1e3 * (time.perf_counter() - t0), "hist": hist,
            }
            if method == "cro":
                for key in ("reactions", "accepted"):
                    for rname, n in info.get(key, {}).items():
                        row[f"{key[:3]}_{rname}"] = int(n)
                row["pop_final"] = int(info.get("pop_size_final", 0))
                row["engine"] = info.get("engine", "")
            rows.append(row)
    return rows


def run_ablation(task: dict[str, Any]) -> list[dict[str, Any]]:
    """One (scenario, seed): the CRO closed loop with the re-solves at ``task["at"]``."""
    name, text = task["scenario_name"], task["scenario_toml"]
    scenario = parse_scenario(text, source=f"<{name}>", default_name=name)
    seed = int(task["seed"])
    world_seed, planner_rng = seed_streams(seed)
    method = task.get("method", "cro")
    # The planner side gets the map only; the world alone reads the scenario's truth.
    config = build_config(DEFAULT_PLANNER_FACTORY, method, scenario.map, task.get("overrides", ()),
                          time_guard=False)
    planner = load_factory(DEFAULT_PLANNER_FACTORY)(method, scenario.map, planner_rng, config)
    targets = {round(float(t), 6) for t in task["at"]}
    prev_plans: dict[int, np.ndarray] = {}

    def hook(k: int, t_s: float, uavs: Any, planner: Any, decision: Any) -> list[dict[str, Any]]:
        nonlocal prev_plans
        out: list[dict[str, Any]] = []
        problem = getattr(planner, "last_problem", None)
        if round(t_s, 6) in targets and problem is not None and np.isfinite(decision.cost):
            cfg = planner.config
            for r in _solve_all(problem, uavs, prev_plans, seed, k, task["reps"], int(cfg.max_evals),
                                int(cfg.init_rows), scenario.map, task["variants"]):
                r.update({"scenario": name, "seed": seed, "t": round(t_s, 6)})
                out.append(r)
        prev_plans = plans_by_sysid(decision, prev_plans)
        return out

    with tempfile.TemporaryDirectory(prefix="cotrack-ablation-") as tmp:
        metrics, _, rows = run_closed_loop(scenario, planner, world_seed, Path(tmp) / "truth.csv",
                                           task.get("duration"), hook)
    for r in rows:
        r["loop_visible_s"] = metrics.get("visible_s")
    return rows


def _grid_best(hist: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Best-so-far at each evaluation count of ``grid`` (NaN before the first tell)."""
    idx = np.searchsorted(hist[:, 0], grid, side="right") - 1
    out = np.where(idx >= 0, hist[np.clip(idx, 0, None), 1], np.nan)
    return out


def summarise(rows: list[dict[str, Any]], max_evals: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]], np.ndarray]:
    """Add gap, rank and n_1pct to every row; return (rows, table rows, grid)."""
    grid = np.arange(GRID_STEP, max_evals + 1, GRID_STEP)
    by_dec: dict[tuple[str, int, float], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_dec[(r["scenario"], r["seed"], r["t"])].append(r)
    for dec_rows in by_dec.values():
        best = min(r["final"] for r in dec_rows)
        rand = [r["final"] for r in dec_rows if r["variant"] == "random"]
        D = float(np.mean(rand)) - best if rand else math.nan
        by_rep: dict[int, list[dict[str, Any]]] = defaultdict(list)
        for r in dec_rows:
            by_rep[r["rep"]].append(r)
        for rep_rows in by_rep.values():
            finals = np.array([r["final"] for r in rep_rows])
            ranks = 1.0 + np.array([np.sum(finals < f) + 0.5 * (np.sum(finals == f) - 1) for f in finals])
            for r, rank in zip(rep_rows, ranks):
                r["rank"] = float(rank)
        for r in dec_rows:
            ok = D > 1e-9
            r["D"] = D
            r["gap"] = (r["final"] - best) / D if ok else math.nan
            h = r["hist"]
            g = _grid_best(h, grid)
            r["curve_gap"] = (g - best) / D if ok else np.full(grid.size, np.nan)
            within = np.nonzero(h[:, 1] <= r["final"] + 0.01 * D)[0] if ok else []
            r["n_1pct"] = int(h[within[0], 0]) if len(within) else math.nan
            r["gap@1000"] = float(r["curve_gap"][min(grid.size - 1, 1000 // GRID_STEP - 1)])
            r["gap@2500"] = float(r["curve_gap"][min(grid.size - 1, 2500 // GRID_STEP - 1)])
    labels = list(dict.fromkeys(r["variant"] for r in rows))
    table: list[dict[str, Any]] = []
    for lab in labels:
        for scen in sorted({r["scenario"] for r in rows}) + ["all"]:
            rs = [r for r in rows if r["variant"] == lab and (scen == "all" or r["scenario"] == scen)]
            if not rs:
                continue
            gaps = np.array([r["gap"] for r in rs], dtype=float)
            table.append({
                "variant": lab, "scenario": scen, "n": len(rs),
                "gap_mean": float(np.nanmean(gaps)), "gap_median": float(np.nanmedian(gaps)),
                "rank_mean": float(np.mean([r["rank"] for r in rs])),
                "gap@1000": float(np.nanmedian([r["gap@1000"] for r in rs])),
                "gap@2500": float(np.nanmedian([r["gap@2500"] for r in rs])),
                "n_1pct_median": float(np.nanmedian([r["n_1pct"] for r in rs])),
                "pop_final": float(np.mean([r["pop_final"] for r in rs])) if "pop_final" in rs[0] else math.nan,
                "syn_acc": float(np.mean([r.get("acc_synthesis", 0) for r in rs])) if "pop_final" in rs[0] else math.nan,
                "dec_acc": float(np.mean([r.get("acc_decomposition", 0) for r in rs])) if "pop_final" in rs[0] else math.nan,
                "wall_ms": float(np.median([r["solve_ms"] for r in rs])),
            })
    return rows, table, grid


def markdown(table: list[dict[str, Any]], scenario: str = "all") -> str:
    """The Markdown table of :func:`summarise`'s table rows of one scenario (or "all")."""
    head = ("| variant | gap mean | gap median | rank mean | gap@1000 (median) | gap@2500 (median) "
            "| evals to 1% (median) | final pop | syntheses | decompositions | ms/solve |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for t in table:
        if t["scenario"] != scenario:
            continue
        def f(x: float, fmt: str = ".3f") -> str:
            return "-" if not math.isfinite(x) else format(x, fmt)
        lines.append(f"| {t['variant']} | {f(t['gap_mean'])} | {f(t['gap_median'])} | {f(t['rank_mean'], '.2f')} "
                     f"| {f(t['gap@1000'])} | {f(t['gap@2500'])} | {f(t['n_1pct_median'], '.0f')} "
                     f"| {f(t['pop_final'], '.1f')} | {f(t['syn_acc'], '.1f')} | {f(t['dec_acc'], '.1f')} "
                     f"| {f(t['wall_ms'], '.0f')} |")
    return head + "\n".join(lines) + "\n"


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], skip: Sequence[str] = ()) -> None:
    cols = list(dict.fromkeys(k for r in rows for k in r if k not in skip))
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})


def _figure(path: Path, rows: list[dict[str, Any]], grid: np.ndarray, labels: Sequence[str]) -> None:
    """Median normalised gap against evaluations, one curve per variant."""
    plt = pyplot("the convergence figure")

    fig, ax = plt.subplots(figsize=(9, 5.5))
    for lab in labels:
        curves = np.array([r["curve_gap"] for r in rows if r["variant"] == lab])
        if curves.size == 0:
            continue
        med = np.nanmedian(curves, axis=0)
        style = "-" if lab in REFERENCES or lab in ("cro", "cro-u100") else ":"
        ax.plot(grid, med, style, label=lab, lw=2 if style == "-" else 1)
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_xlabel("cost evaluations")
    ax.set_ylabel("normalised gap (median): 0 = best of all, 1 = random search")
    ax.set_title("CRO ablation on planner decisions (same problem, same initial population)")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def make_parser() -> cli.ToolParser:
    """The command line of ``python -m tools.ablation_cro``."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--scenario", default="urban1,urban2", help="comma-separated built-ins or paths")
    ap.add_seeds("0-2")
    ap.add_argument("--at", type=cli.arg_type(cli.parse_times), default=(10.0, 25.0, 40.0, 55.0, 70.0, 85.0),
                    metavar="T[,T...]", help="decision instants (s) to re-solve (default 10,25,40,55,70,85)")
    ap.add_argument("--reps", type=cli.arg_type(cli.positive_int), default=3,
                    help="optimizer seeds per variant and decision (default 3)")
    ap.add_out()
    ap.add_workers(2)
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds of each loop (default: just past the last --at)")
    ap.add_overrides("planner config override of the closed loops (as tools.experiment)")
    ap.add_argument("--extra", action="append", default=[], metavar="LABEL=KEY=VALUE,...",
                    type=cli.arg_type(_parse_extra),
                    help="another CRO variant, e.g. u100-c1=energy_unit=100,c1=0.3 (warm=0 drops the warm row)")
    ap.add_argument("--only", default=None, help="comma-separated built-in CRO variant labels to keep (references and --extra always run)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.ablation_cro`` with ``argv``; writes the tables and the figure."""
    ap = make_parser()
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    variants = default_variants()
    if args.only:
        keep = set(cli.comma_list(args.only))
        variants = [v for v in variants if v[0] in keep]
    variants += args.extra
    overrides = tuple(args.overrides)
    duration = args.duration if args.duration is not None else max(args.at) + 1.0
    tasks = []
    for scen in cli.comma_list(args.scenario):
        name, text = read_scenario_text(scen)
        for seed in args.seeds:
            tasks.append({"scenario_name": name, "scenario_toml": text, "seed": seed, "at": args.at,
                          "reps": args.reps, "variants": variants, "overrides": overrides,
                          "duration": duration})
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as ex:
            for i, res in enumerate(ex.map(run_ablation, tasks), 1):
                rows.extend(res)
                print(f"[{i}/{len(tasks)}] done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    else:
        for i, task in enumerate(tasks, 1):
            rows.extend(run_ablation(task))
            print(f"[{i}/{len(tasks)}] done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    if not rows:
        return ap.fail("no decision was re-solved (check --at against the run's duration)", status=1)
    max_evals = max(r["nfev"] for r in rows)
    rows, table, grid = summarise(rows, max_evals)
    _write_csv(out / "results.csv", rows, skip=("hist", "curve_gap"))
    curves = [{"scenario": r["scenario"], "seed": r["seed"], "t": r["t"], "variant": r["variant"], "rep": r["rep"],
               "nfev": int(n), "gap": float(g)} for r in rows for n, g in zip(grid, r["curve_gap"])]
    _write_csv(out / "curves.csv", curves)
    _write_csv(out / "table.csv", table)
    cmd = ap.command_line(argv)
    n_dec = len({(r["scenario"], r["seed"], r["t"]) for r in rows})
    text = (f"Command: `{cmd}`\n\n{n_dec} decisions x {args.reps} reps, budget {max_evals} evaluations.\n\n"
            "All scenarios:\n\n" + markdown(table))
    for scen in sorted({r["scenario"] for r in rows}):
        text += f"\n{scen}:\n\n" + markdown(table, scen)
    (out / "table.md").write_text(text, encoding="utf-8")
    labels = list(dict.fromkeys(r["variant"] for r in rows))
    _figure(out / "convergence.png", rows, grid, labels)
    print(text)
    return 0


if __name__ == "__main__":
    cli.run(main)
