"""Why a run lost the target: each unseen second of the worst run per scenario and method, classified.

    python -m tools.loss_analysis DIR [--methods cro] [--per-family] [--out FILE.md] [--episodes]

``DIR`` is a ``tools.experiment`` or ``tools.benchmark`` directory (``summary.csv``, ``runs/``,
``scenarios/``). For the worst run (lowest visible time, then lowest seed) of every scenario and
method it reads the truth log (one row per sample time) and the decision log, and sorts every
sample at which no UAV saw the target into:

- **searching**: the ground station had no target estimate yet (the search loiter);
- **occluded**: some UAV had the target inside its camera cone (horizontal distance <= h tan
  theta, the map's altitude and field of view) but a building blocked the line of sight;
- **out of reach**: no UAV's footprint covered the target, with an estimate: the planner's
  geometry lost it (the fleet behind a turning target, or kept away by separation);
- **mispointed** (a pointable gimbal's map only): the target was within some UAV's reach (the
  gimbal pointed at it would have held it, occlusion aside) but in no camera's actual cone; a
  pointable *occluded* sample had it in some camera's cone (the truth log's pointing, within
  range) and the line of sight blocked (:mod:`tools.reports.loss_episodes`);

and reports the estimate error at those samples (from the decision log) and the longest run of
unseen samples. With ``--episodes`` it adds, per worst run, each loss episode (a maximal run of
unseen samples, :mod:`tools.reports.loss_episodes`): its causes, the planner's mode, the estimate error, how
far out of reach the target was and whether it had just turned, in a few sentences and a table.
Pure post-processing of files: it reruns nothing.
"""

from __future__ import annotations

import csv
import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from tools import cli
from tools.reports.loss_episodes import (
    TURN_DEG,
    TURN_WINDOW_S,
    episode_table,
    episodes,
    load_samples,
    narrate,
)
from uavworld.map import SensorConfig, load_map

__all__ = ["EPISODE_CAP", "RunLoss", "classify_run", "family_of", "main", "worst_runs"]

EPISODE_CAP = 8  # episodes per run in the --episodes tables (the longest)


@dataclass(frozen=True)
class RunLoss:
    """One run's unseen samples by cause (counts of sample times), see the module docstring.

    ``visible_s`` is seen samples x 1 (one per sample time), ``longest_gap`` the longest run of
    unseen samples, ``median_est_err_m`` the median estimate error over the occluded and
    out-of-reach samples (nan without a decision log).
    """

    scenario: str
    method: str
    seed: int
    visible_s: float
    unseen: int
    searching: int
    occluded: int
    out_of_reach: int
    mispointed: int
    longest_gap: int
    median_est_err_m: float


def family_of(scenario: str) -> str:
    """A benchmark map's family and sensor: ``dense-pointable-m3`` -> ``dense-pointable`` (others unchanged)."""
    return re.sub(r"-m\d+$", "", scenario)


def worst_runs(summary_csv: Path, methods: set[str] | None,
               per_family: bool = False) -> list[tuple[str, str, int, float]]:
    """(scenario, method, seed, visible_s) of the worst run of each scenario (or family) and method.

    Ties: the lowest seed, then the first map.
    """
    best: dict[tuple[str, str], tuple[float, int, str]] = {}
    with open(summary_csv, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            if methods and r["method"] not in methods:
                continue
            sc = r["scenario"]
            key = (family_of(sc) if per_family else sc, r["method"])
            val = (float(r["visible_s"]), int(r["seed"]), sc)
            if key not in best or val < best[key]:
                best[key] = val
    return [(sc, m, seed, vis) for (_k, m), (vis, seed, sc) in sorted(best.items())]


def classify_run(truth_csv: Path, decisions_csv: Path | None, reach_m: float,
                 scenario: str = "", method: str = "", seed: int = 0, pointed: SensorConfig | None = None) -> RunLoss:
    """Classify the unseen samples of one run (see the module doc); ``reach_m`` = h tan theta."""
    truth, samples = load_samples(truth_csv, decisions_csv, reach_m, pointed)
    causes = Counter(s.cause for s in samples)
    longest = gap = 0
    for s in samples:
        gap = 0 if s.cause == "seen" else gap + 1
        longest = max(longest, gap)
    errs = sorted(s.est_err_m for s in samples
                  if s.cause in ("occluded", "out_of_reach", "mispointed") and not math.isnan(s.est_err_m))
    med = errs[len(errs) // 2] if errs else math.nan
    unseen = len(samples) - causes["seen"]
    return RunLoss(scenario, method, seed, float(len(truth) - unseen), unseen, causes["searching"],
                   causes["occluded"], causes["out_of_reach"], causes["mispointed"], longest, med)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.loss_analysis`` with ``argv``; 2 for a missing or malformed log."""
    p = cli.ToolParser(__name__, __doc__)
    p.add_argument("dir", help="tools.experiment or tools.benchmark output directory")
    p.add_argument("--methods", default="", help="comma list (default: all)")
    p.add_argument("--per-family", action="store_true",
                   help="the worst run of each benchmark family (and sensor) over its maps, not of each map")
    p.add_argument("--out", default=None, help="also write the Markdown table here")
    p.add_argument("--episodes", action="store_true",
                   help="after the table, each worst run's loss episodes: a narrative and a table "
                        f"(the {EPISODE_CAP} longest)")
    a = p.parse_args(argv)
    root = Path(a.dir)
    if not (root / "summary.csv").is_file():
        return p.fail(f"{root / 'summary.csv'} not found")
    methods = set(cli.comma_list(a.methods)) or None
    lines = [f"Command: `{p.command_line(argv)}`", "",
             "| scenario | method | worst seed | visible s | unseen s | searching | occluded | mispointed | "
             "out of reach | longest gap s | median estimate error m |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    sections: list[str] = []
    for sc, method, seed, _vis in worst_runs(root / "summary.csv", methods, a.per_family):
        city = load_map(root / "scenarios" / f"{sc}.toml")
        reach = city.vehicle.altitude_m * city.sensor.tan_fov
        pointed = city.sensor if city.sensor.pointable else None
        truth = root / "runs" / f"{sc}_{method}_seed{seed}.csv"
        dec_path = root / "runs" / f"{sc}_{method}_seed{seed}_decisions.csv"
        dec = dec_path if dec_path.is_file() else None
        try:
            loss = classify_run(truth, dec, reach, sc, method, seed, pointed)
            eps = episodes(truth, dec, reach, pointed) if a.episodes else []
        except (OSError, ValueError) as e:
            return p.fail(str(e))
        if a.episodes:
            sections += ["", f"### {sc} / {method}, seed {seed}", "", narrate(loss, eps)]
            if dec is None:
                sections += ["", "(no decision log: causes and planner mode without it)"]
            if eps:
                sections += [""] + episode_table(eps, EPISODE_CAP)
        lines.append(f"| {sc} | {method} | {seed} | {loss.visible_s:.0f} | {loss.unseen} | {loss.searching} | "
                     f"{loss.occluded} | {loss.mispointed} | {loss.out_of_reach} | {loss.longest_gap} | {loss.median_est_err_m:.1f} |")
    if sections:
        lines += ["", f"## Loss episodes of the worst runs (footprint radius h tan theta; a turn is a target "
                      f"heading change >= {TURN_DEG:.0f} deg between {TURN_WINDOW_S:.0f} s before and after "
                      f"an episode's start)"] + sections
    text = "\n".join(lines)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    cli.run(main)
