"""PNG figures of an experiment directory (matplotlib, Agg backend).

Per scenario (paper Figs. 6-11 and 8-9):

* ``topview_<sc>_<method>.png``: buildings (shaded by height), target path with the
  undetected instants marked, UAV paths, for the representative run of each method;
* ``separation_<sc>.png``: inter-UAV distances over time with the safety line, one panel per
  method (representative runs);
* ``roll_<sc>.png``: commanded and actual roll of each UAV (representative CRO run, or the
  first method);
* ``undetected_<sc>.png``: undetected instants of every seed, one panel per method;
* ``cost_<sc>.png``: cost per decision (representative run of each method with a cost);
* ``convergence_<sc>.png``: best cost against evaluations for every optimizer re-solving the
  same decision problems (needs ``--convergence-at`` in the experiment);
* ``visibility_<sc>.png``: visibility time per method over the seeds (box + points);
* ``decision_time_<sc>.png``: per-decision wall time per method (box, log scale).
"""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from tools.extras import pyplot, require
from tools.reports.report_data import (
    Campaign,
    RunRow,
    decision_times_ms,
    label,
    min_sep_limit,
    read_csv_columns,
)

plt = pyplot("the report's figures (or --no-figures)")
Rectangle = require("matplotlib.patches", "the report's figures (or --no-figures)").Rectangle

__all__ = ["make_figures"]

log = logging.getLogger(__name__)

DPI = 110
UAV_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
              "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
METHOD_COLORS = {"cro": "tab:blue", "ga": "tab:orange", "pso": "tab:green", "cmaes": "tab:purple",
                 "lgvf": "tab:red", "random": "tab:gray"}


def _mcolor(method: str, k: int) -> str:
    return METHOD_COLORS.get(method, UAV_COLORS[k % len(UAV_COLORS)])


def _n_uavs(cols: dict[str, np.ndarray]) -> int:
    n = 0
    while f"uav{n + 1}_x" in cols:
        n += 1
    return n


def _pair_dist(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    n = _n_uavs(cols)
    out = {}
    for a in range(1, n + 1):
        for b in range(a + 1, n + 1):
            out[f"UAV{a}-UAV{b}"] = np.hypot(cols[f"uav{a}_x"] - cols[f"uav{b}_x"], cols[f"uav{a}_y"] - cols[f"uav{b}_y"])
    return out


def _ms(v: float) -> str:
    return f"{v:.0f}" if v >= 100 else f"{v:.3g}"


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def topview(camp: Campaign, sc: str, run: RunRow, out: Path) -> Path | None:
    scenario = camp.scenario(sc)
    cols = read_csv_columns(camp.truth_path(run))
    fig, ax = plt.subplots(figsize=(8.4, 6.6), constrained_layout=True)
    if scenario is not None:
        b = scenario.buildings
        hmax = float(b[:, 4].max()) if len(b) else 1.0
        cmap = plt.get_cmap("Greys")
        for x0, y0, x1, y1, h in b:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=cmap(0.25 + 0.6 * h / hmax),
                                   edgecolor="0.3", linewidth=0.6, zorder=1))
        a = scenario.area
        ax.set_xlim(a.x_min, a.x_max)
        ax.set_ylim(a.y_min, a.y_max)
    n = _n_uavs(cols)
    for i in range(1, n + 1):
        c = UAV_COLORS[(i - 1) % len(UAV_COLORS)]
        x, y = cols[f"uav{i}_x"], cols[f"uav{i}_y"]
        if scenario is not None and i <= len(scenario.uavs):  # the t = 0 start (rows begin at Ts)
            x = np.r_[scenario.uavs[i - 1].x, x]
            y = np.r_[scenario.uavs[i - 1].y, y]
        ax.plot(x, y, color=c, lw=1.3, label=f"UAV {i}", zorder=3)
        ax.plot(x[0], y[0], "o", color=c, ms=6, zorder=4)
        ax.plot(x[-1], y[-1], ">", color=c, ms=7, zorder=4)
    tx, ty = cols["target_x"], cols["target_y"]
    ax.plot(tx, ty, color="black", lw=2.2, label="target", zorder=5)
    ax.plot(tx[0], ty[0], "s", color="black", ms=6, zorder=6)
    unseen = cols["visible"] < 0.5
    if unseen.any():
        ax.plot(tx[unseen], ty[unseen], "x", color="red", ms=7, mew=2, label="target unseen", zorder=7)
    # the area, widened to any path that leaves it
    xs = [cols[f"uav{i}_x"] for i in range(1, n + 1)] + [tx]
    ys = [cols[f"uav{i}_y"] for i in range(1, n + 1)] + [ty]
    x0, x1 = ax.get_xlim() if scenario is not None else (np.inf, -np.inf)
    y0, y1 = ax.get_ylim() if scenario is not None else (np.inf, -np.inf)
    pad = 20.0
    ax.set_xlim(min(x0, min(float(np.nanmin(v)) for v in xs) - pad), max(x1, max(float(np.nanmax(v)) for v in xs) + pad))
    ax.set_ylim(min(y0, min(float(np.nanmin(v)) for v in ys) - pad), max(y1, max(float(np.nanmax(v)) for v in ys) + pad))
    if scenario is not None:
        a = scenario.area
        ax.add_patch(Rectangle((a.x_min, a.y_min), a.width_m, a.height_m, fill=False, edgecolor="0.5",
                               linestyle=":", linewidth=1.0, zorder=0))
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{sc}: {label(run.method)} seed {run.seed}, visible {run['visible_s']:.0f} s "
                 f"(o start, > end; buildings darker = taller)", fontsize=9)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.grid(alpha=0.2)
    return _save(fig, out / f"topview_{sc}_{run.method}.png")


def separation(camp: Campaign, sc: str, runs: list[RunRow], out: Path) -> Path:
    limit = min_sep_limit(camp, sc)
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 2.3 * len(runs) + 0.6), sharex=True,
                             squeeze=False, constrained_layout=True)
    for ax, run in zip(axes[:, 0], runs, strict=True):
        cols = read_csv_columns(camp.truth_path(run))
        for k, (name, d) in enumerate(_pair_dist(cols).items()):
            ax.plot(cols["t"], d, lw=1.3, label=name, color=UAV_COLORS[k % len(UAV_COLORS)])
        ax.axhline(limit, color="red", ls="--", lw=1.2, label=f"safety {limit:g} m")
        ax.set_ylabel("distance (m)")
        ax.set_ylim(bottom=0)
        ax.set_title(f"{label(run.method)} seed {run.seed}: min {run['min_sep_m']:.0f} m", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{sc}: inter-UAV distances", fontsize=10)
    return _save(fig, out / f"separation_{sc}.png")


def roll(camp: Campaign, sc: str, run: RunRow, out: Path) -> Path:
    cols = read_csv_columns(camp.truth_path(run))
    n = _n_uavs(cols)
    fig, ax = plt.subplots(figsize=(8, 3.6), constrained_layout=True)
    for i in range(1, n + 1):
        c = UAV_COLORS[(i - 1) % len(UAV_COLORS)]
        if f"uav{i}_roll_cmd_deg" in cols:
            ax.step(cols["t"], cols[f"uav{i}_roll_cmd_deg"], where="pre", color=c, lw=1.0, ls="--", alpha=0.8)
        ax.plot(cols["t"], cols[f"uav{i}_roll_deg"], color=c, lw=1.4, label=f"UAV {i}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("roll (deg)")
    ax.set_title(f"{sc}: roll of each UAV, {label(run.method)} seed {run.seed} (solid: actual at samples; "
                 "dashed: command held over the preceding step)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=n, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    return _save(fig, out / f"roll_{sc}.png")


def undetected(camp: Campaign, sc: str, methods: list[str], out: Path) -> Path:
    fig, axes = plt.subplots(len(methods), 1, figsize=(8, 1.0 + 0.28 * max(len(camp.runs(sc, m)) for m in methods) * len(methods) + 0.5 * len(methods)),
                             sharex=True, squeeze=False, constrained_layout=True)
    for ax, m in zip(axes[:, 0], methods, strict=True):
        runs = camp.runs(sc, m)
        for k, run in enumerate(runs):
            cols = read_csv_columns(camp.truth_path(run))
            t = cols["t"][cols["visible"] < 0.5]
            ax.plot(t, np.full(t.size, k), "|", color="red", ms=9, mew=2)
        if all(r["visible_s"] >= r["duration_s"] for r in runs):
            ax.text(0.5, 0.5, "target seen at every sample of every seed", transform=ax.transAxes,
                    ha="center", va="center", fontsize=9, color="0.35")
        ax.set_yticks(range(len(runs)), [f"seed {r.seed} ({r['visible_s']:.0f} s)" for r in runs], fontsize=7)
        ax.set_ylim(-0.7, len(runs) - 0.3)
        ax.set_title(f"{label(m)}: instants with the target unseen by every UAV", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    last = camp.runs(sc, methods[0])[0]
    axes[-1, 0].set_xlim(0, last["duration_s"] if math.isfinite(last["duration_s"]) else None)
    axes[-1, 0].set_xlabel("t (s)")
    return _save(fig, out / f"undetected_{sc}.png")


def cost(camp: Campaign, sc: str, runs: list[RunRow], out: Path) -> Path | None:
    series = []
    for run in runs:
        p = camp.decisions_path(run)
        if not p.is_file():
            continue
        d = read_csv_columns(p)
        if "cost" in d and np.isfinite(d["cost"]).any():
            series.append((run, d))
    if not series:
        return None
    main = next((x for x in series if x[0].method == "cro"), series[0])
    terms = [k for k in ("J_s", "J_AC", "J_reg", "J_pull") if k in main[1] and np.isfinite(main[1][k]).any()]
    nrow = 2 if terms else 1
    fig, axes = plt.subplots(nrow, 1, figsize=(8, 3.3 * nrow), sharex=True, squeeze=False,
                             constrained_layout=True)
    ax = axes[0, 0]
    for k, (run, d) in enumerate(series):
        ax.plot(d["t"], d["cost"], lw=1.3, color=_mcolor(run.method, k), label=f"{label(run.method)} seed {run.seed}")
        truth = read_csv_columns(camp.truth_path(run))
        # a truth row at t = t_k + Ts is the outcome of the decision at t_k
        unseen_t = truth["t"][truth["visible"] < 0.5] - run["sample_time_s"]
        on = np.isin(np.round(d["t"], 6), np.round(unseen_t, 6))
        ax.plot(d["t"][on], d["cost"][on], "x", color=_mcolor(run.method, k), ms=6)
    ax.set_ylabel("cost J of the chosen plan")
    seeds = sorted({r.seed for r, _ in series})
    same = f"seed {seeds[0]}, same world for every method" if len(seeds) == 1 else "representative runs"
    ax.set_title(f"{sc}: cost per decision, {same} (x: target unseen at the next sample)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if terms:
        ax2 = axes[1, 0]
        run, d = main
        for k, name in enumerate(terms):
            ax2.plot(d["t"], d[name], lw=1.2, color=UAV_COLORS[k], label=f"{name} (unweighted)")
        ax2.set_ylabel("cost terms")
        ax2.set_yscale("symlog", linthresh=1.0)
        ax2.set_title(f"{label(run.method)} seed {run.seed}: terms of the chosen plan "
                      "(J_s observation, J_AC anti-collision, J_reg smoothness, J_pull approach)", fontsize=9)
        ax2.grid(alpha=0.3)
        ax2.legend(fontsize=8, ncol=len(terms))
    axes[-1, 0].set_xlabel("decision time t (s)")
    return _save(fig, out / f"cost_{sc}.png")


def convergence(camp: Campaign, sc: str, out: Path) -> Path | None:
    files = sorted((camp.root / "convergence").glob(f"{sc}_*.csv")) if (camp.root / "convergence").is_dir() else []
    panels: list[tuple[str, float, dict[str, list[tuple[np.ndarray, np.ndarray]]]]] = []
    for f in files:
        with open(f, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        by_t: dict[float, dict[str, dict[str, list[tuple[float, float]]]]] = {}
        for r in rows:
            by_t.setdefault(float(r["t"]), {}).setdefault(r["optimizer"], {}).setdefault(r["rep"], []).append(
                (float(r["nfev"]), float(r["best_cost"])))
        for t, opts in sorted(by_t.items()):
            curves = {o: [(np.array([p[0] for p in pts]), np.array([p[1] for p in pts])) for pts in reps.values()]
                      for o, reps in opts.items()}
            panels.append((f.stem.removeprefix(f"{sc}_"), t, curves))
    if not panels:
        return None
    panels = panels[:6]
    ncol = min(3, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 3.4 * nrow), squeeze=False, constrained_layout=True)
    for ax, (run, t, curves) in zip(axes.flat, panels, strict=False):
        for k, (opt, reps) in enumerate(curves.items()):
            grid = np.unique(np.concatenate([x for x, _ in reps]))
            Y = np.array([np.interp(grid, x, y, left=np.nan) for x, y in reps])
            med = np.nanmedian(Y, axis=0)
            c = _mcolor(opt, k)
            ax.plot(grid, med, color=c, lw=1.6, label=f"{label(opt)} (final {np.nanmedian(Y[:, -1]):.1f})")
            if len(reps) > 1:
                ax.fill_between(grid, np.nanmin(Y, axis=0), np.nanmax(Y, axis=0), color=c, alpha=0.15, lw=0)
        ax.set_xlabel("cost evaluations")
        ax.set_ylabel("best cost")
        ax.set_title(f"{run}, decision at t = {t:g} s", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        # y range: from the best of the initial population down to the best found
        lo = min(float(np.nanmin(y)) for reps in curves.values() for _, y in reps)
        hi = max(float(y[0]) for reps in curves.values() for _, y in reps)
        pad = 0.06 * (hi - lo) if hi > lo else max(1.0, 0.01 * abs(hi))
        ax.set_ylim(lo - pad, hi + pad)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"{sc}: convergence at equal budget from the same initial population "
                 "(median over optimizer seeds, band min-max)", fontsize=9)
    return _save(fig, out / f"convergence_{sc}.png")


def visibility(camp: Campaign, sc: str, methods: list[str], out: Path) -> Path:
    data = [np.array([r["visible_s"] for r in camp.runs(sc, m)]) for m in methods]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(methods), 3.8), constrained_layout=True)
    ax.boxplot(data, tick_labels=[label(m) for m in methods], widths=0.5, showmeans=True, showfliers=False,
               meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "black"})
    jit = np.random.default_rng(0)  # fixed jitter: the figure is the same on every run
    for k, (m, v) in enumerate(zip(methods, data, strict=True)):
        ax.plot(k + 1 + jit.uniform(-0.12, 0.12, v.size), v, "o", color=_mcolor(m, k), alpha=0.7, ms=5)
    ax.set_ylabel("visibility time (s)")
    dur = max(r["duration_s"] for r in camp.rows if r.scenario == sc)
    if math.isfinite(dur):
        ax.axhline(dur, color="0.5", ls=":", lw=1)
    ax.set_title(f"{sc}: visibility per method\n({len(data[0])} seeds; diamond = mean)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, out / f"visibility_{sc}.png")


def decision_time(camp: Campaign, sc: str, methods: list[str], out: Path) -> Path | None:
    data = [decision_times_ms(camp, sc, m) for m in methods]
    keep = [(m, d[np.isfinite(d) & (d > 0)]) for m, d in zip(methods, data, strict=True)]
    keep = [(m, d) for m, d in keep if d.size]
    if not keep:
        return None
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(keep), 3.8), constrained_layout=True)
    ax.boxplot([d for _, d in keep], tick_labels=[label(m) for m, _ in keep], widths=0.5, whis=(5, 95),
               showfliers=False)
    for k, (_m, d) in enumerate(keep):
        ax.annotate(f"p50 {_ms(np.percentile(d, 50))}\np95 {_ms(np.percentile(d, 95))}", (k + 1.28, np.percentile(d, 50)),
                    fontsize=7, va="center")
    ax.set_xlim(0.5, len(keep) + 0.95)
    ax.set_yscale("log")
    ax.set_ylabel("wall time per decision (ms)")
    ax.set_title(f"{sc}: decision time\n(box 25-75 %, whiskers 5-95 %)", fontsize=9)
    ax.grid(axis="y", alpha=0.3, which="both")
    return _save(fig, out / f"decision_time_{sc}.png")


def make_figures(camp: Campaign, out: Path) -> dict[str, list[Path]]:
    """Draw every figure; returns {scenario: [png paths]}."""
    out.mkdir(parents=True, exist_ok=True)
    figs: dict[str, list[Path]] = {}
    for sc in camp.scenarios:
        methods = [m for m in camp.methods if camp.runs(sc, m)]
        reps = [r for r in (camp.representative(sc, m) for m in methods) if r is not None]
        main = next((r for r in reps if r.method == "cro"), reps[0])
        # cost curves are only comparable on one world: every method's run on main's seed
        same_seed = [r for r in (next((x for x in camp.runs(sc, m) if x.seed == main.seed), None)
                                 for m in methods) if r is not None]
        paths: list[Path | None] = []
        for fn, args in (
            (visibility, (methods,)),
            (separation, (reps,)),
            (undetected, (methods,)),
            (cost, (same_seed,)),
            (roll, (main,)),
            (convergence, ()),
            (decision_time, (methods,)),
        ):
            try:
                paths.append(fn(camp, sc, *args, out))  # type: ignore[operator]
            except (OSError, ValueError, KeyError) as exc:
                log.warning("figure %s for %s failed: %s", fn.__name__, sc, exc)
        for r in reps:
            try:
                paths.append(topview(camp, sc, r, out))
            except (OSError, ValueError, KeyError) as exc:
                log.warning("top view for %s failed: %s", r.name, exc)
        figs[sc] = [p for p in paths if p is not None]
    return figs
