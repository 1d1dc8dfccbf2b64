r"""Live campaign over a grid of link impairments, with a table and a figure of visibility vs loss.

    python -m tools.link_sweep --scenarios urban1,urban2 --seeds 0-4 --loss 0,0.1,0.3,0.5 \\
        --delay 0,0.1,0.3 --workers 2 --out DIR

Every cell of the grid is one ``tools.live_campaign`` (lockstep, so a cell's results do not depend
on the machine's load; the simulator's ``--link all:loss=L,delay=D``, seeded by the run seed) in
``DIR/loss<L>-delay<D>/``. Written: ``DIR/link_sweep.csv`` (one row per run),
``DIR/link_sweep.md`` (per cell: runs, mean / min visible s, min true separation, vehicles
declared lost, measured link loss) and ``DIR/visibility_vs_loss.png``. A cell whose directory
already has its ``live_summary.json`` is read, not run again (resumable).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tools import cli
from tools.campaigns import live_campaign
from tools.extras import pyplot

__all__ = ["cell_name", "main", "summarise"]


def cell_name(loss: float, delay: float) -> str:
    """The directory name of one grid cell, e.g. ``loss0.1-delay0.05``."""
    return f"loss{loss:g}-delay{delay:g}"


def _grid_values(what: str) -> Any:
    """An argparse type: a non-empty comma list of numbers for ``--<what>``."""

    def parse(text: str) -> tuple[float, ...]:
        values = cli.parse_floats(text, what)
        if not values:
            raise ValueError(f"--{what} needs at least one number")
        return values

    return cli.arg_type(parse)


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (loss, delay) cell: runs, mean/min visibility, min separation, lost vehicles, loss seen."""
    cells: dict[tuple[float, float], list[dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["loss"], r["delay"]), []).append(r)
    out = []
    for (loss, delay), rs in sorted(cells.items()):
        ok = [r for r in rs if r["status"] == "ok"]
        vis = [float(r["visible_s"]) for r in ok]
        seps = [float(r["min_sep_m"]) for r in ok if r["min_sep_m"] is not None]
        seen = [float(r["link_loss_max"]) for r in ok if r["link_loss_max"] is not None]
        out.append({
            "loss": loss, "delay": delay, "runs": len(rs), "failed": len(rs) - len(ok),
            "mean_visible_s": statistics.fmean(vis) if vis else None, "min_visible_s": min(vis) if vis else None,
            "min_sep_m": min(seps) if seps else None,
            "runs_with_lost_vehicle": sum(1 for r in ok if r["vehicles_lost"] not in ([], "[]", None)),
            "measured_loss_max": max(seen) if seen else None,
        })
    return out


def _fmt(v: Any, nd: int = 1) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def _figure(cells: list[dict[str, Any]], path: Path) -> None:
    """Mean (line) and worst (triangles) visible time against the loss, one line per delay."""
    plt = pyplot("the visibility-vs-loss figure")

    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for delay in sorted({c["delay"] for c in cells}):
        cs = [c for c in cells if c["delay"] == delay and c["mean_visible_s"] is not None]
        ax.plot([100 * c["loss"] for c in cs], [c["mean_visible_s"] for c in cs], marker="o",
                label=f"delay {delay:g} s (mean)")
        ax.scatter([100 * c["loss"] for c in cs], [c["min_visible_s"] for c in cs], marker="v", s=18)
    ax.set_xlabel("frame loss per direction (%)")
    ax.set_ylabel("target visible (s of 100 s); triangles: worst run")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.link_sweep`` with ``argv``; 0 if no run of any cell failed."""
    p = cli.ToolParser(__name__, __doc__)
    p.add_argument("--scenarios", default="urban1,urban2", help="comma list (default urban1,urban2)")
    p.add_seeds("0-4")
    p.add_argument("--method", default="cro", help="planner method (default cro)")
    p.add_argument("--loss", type=_grid_values("loss"), default="0,0.1,0.3,0.5",
                   help="loss probabilities (comma list, default 0,0.1,0.3,0.5)")
    p.add_argument("--delay", type=_grid_values("delay"), default="0,0.1,0.3",
                   help="one-way delays, s (comma list, default 0,0.1,0.3)")
    p.add_workers(help="runs in parallel per cell")
    p.add_out()
    p.add_argument("--extra", nargs=argparse.REMAINDER, default=[], help="more arguments for the demo")
    a = p.parse_args(argv)
    losses, delays = a.loss, a.delay
    seeds = ",".join(str(s) for s in a.seeds)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for delay in delays:
        for loss in losses:
            cell = out / cell_name(loss, delay)
            if not (cell / "live_summary.json").exists():
                args = ["--scenarios", a.scenarios, "--seeds", seeds, "--method", a.method,
                        "--workers", str(a.workers), "--out", str(cell)]
                if loss > 0 or delay > 0:
                    args += ["--link", f"all:loss={loss:g},delay={delay:g}"]
                if a.extra:
                    args += ["--extra", *a.extra]
                print(f"link_sweep: {cell.name}", flush=True)
                live_campaign.main(args)
            data = json.loads((cell / "live_summary.json").read_text(encoding="utf-8"))
            for r in data["runs"]:
                rows.append({**r, "loss": loss, "delay": delay})
    with open(out / "link_sweep.csv", "w", newline="", encoding="utf-8") as fh:
        cols = ["loss", "delay", *live_campaign.COLUMNS]
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    cells = summarise(rows)
    lines = [f"Command: `{p.command_line(argv)}`", "",
             "| loss | delay (s) | runs | mean visible (s) | min visible (s) | min true sep (m) | runs with a "
             "vehicle declared lost | measured loss (max over links) |", "|---|---|---|---|---|---|---|---|"]
    for c in cells:
        lines.append(f"| {100 * c['loss']:.0f} % | {c['delay']:g} | {c['runs']}"
                     f"{' (' + str(c['failed']) + ' failed)' if c['failed'] else ''} | {_fmt(c['mean_visible_s'])} | "
                     f"{_fmt(c['min_visible_s'], 0)} | {_fmt(c['min_sep_m'])} | {c['runs_with_lost_vehicle']} | "
                     f"{_fmt(None if c['measured_loss_max'] is None else 100 * c['measured_loss_max'])} % |")
    (out / "link_sweep.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _figure(cells, out / "visibility_vs_loss.png")
    print("\n".join(lines))
    return 0 if all(c["failed"] == 0 for c in cells) else 1


if __name__ == "__main__":
    cli.run(main)
