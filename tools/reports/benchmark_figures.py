"""Figures of a benchmark directory (matplotlib, Agg): visibility per family and method, worst runs.

* ``figures/visibility.png``: visibility time of every run, one group per family, one box
  (with the runs as points, fixed jitter) per method;
* ``figures/topview_<map>_<method>.png``: the worst run of each family (lowest visibility over
  its maps, methods and seeds; ties: report method order, then seed), drawn by
  :func:`tools.reports.report_figures.topview`.
"""

from __future__ import annotations

import logging
from pathlib import Path

from tools.reports.report_data import Campaign, RunRow, label
from tools.reports.report_figures import METHOD_COLORS, UAV_COLORS, plt, topview

__all__ = ["make_figures", "worst_runs"]

log = logging.getLogger(__name__)


def worst_runs(camp: Campaign, family_of: dict[str, str]) -> dict[str, RunRow]:
    """{family: its run with the lowest visibility}."""
    order = {m: k for k, m in enumerate(camp.methods)}
    worst: dict[str, RunRow] = {}
    for r in sorted(camp.rows, key=lambda r: (order.get(r.method, len(order)), r.scenario, r.seed)):
        fam = family_of[r.scenario]
        if fam not in worst or r["visible_s"] < worst[fam]["visible_s"]:
            worst[fam] = r
    return worst


def visibility(camp: Campaign, family_of: dict[str, str], out: Path) -> Path:
    import numpy as np

    families = list(dict.fromkeys(family_of[s] for s in camp.scenarios))
    methods = camp.methods
    fig, ax = plt.subplots(figsize=(max(6.0, 2.0 + 0.55 * len(families) * len(methods)), 4.2), constrained_layout=True)
    jit = np.random.default_rng(0)  # fixed jitter: the same figure on every run
    width = 0.8 / len(methods)
    for k, m in enumerate(methods):
        color = METHOD_COLORS.get(m, UAV_COLORS[k % len(UAV_COLORS)])
        for f, fam in enumerate(families):
            v = np.array([r["visible_s"] for r in camp.rows if r.method == m and family_of[r.scenario] == fam])
            if v.size == 0:
                continue
            x = f + (k - (len(methods) - 1) / 2) * width
            ax.boxplot([v], positions=[x], widths=0.8 * width, showfliers=False, showmeans=True,
                       medianprops={"color": color},
                       meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "black", "ms": 4})
            ax.plot(x + jit.uniform(-0.3, 0.3, v.size) * width, v, "o", color=color, alpha=0.7, ms=4,
                    label=label(m) if f == 0 else None)
    ax.set_xticks(range(len(families)), families)
    ax.set_ylabel("visibility time (s)")
    ax.set_title("Visibility per family and method\n(box: quartiles, diamond: mean, points: runs)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left", frameon=False)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "visibility.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def make_figures(camp: Campaign, family_of: dict[str, str], out: Path) -> list[Path]:
    """Draw the figures into ``out``; a figure that fails is logged and left out."""
    paths: list[Path] = []
    try:
        paths.append(visibility(camp, family_of, out))
    except (OSError, ValueError, KeyError) as exc:
        log.warning("visibility figure failed: %s", exc)
    for fam, run in worst_runs(camp, family_of).items():
        try:
            p = topview(camp, run.scenario, run, out)
        except (OSError, ValueError, KeyError) as exc:
            log.warning("top view of the worst %s run %s failed: %s", fam, run.name, exc)
            continue
        if p is not None:
            paths.append(p)
    return paths
