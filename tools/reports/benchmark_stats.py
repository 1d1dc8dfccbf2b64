"""Leaderboard statistics of a benchmark directory (``python -m tools.benchmark``).

One row per (family, method), pooled over the family's maps and the run seeds:

* ``runs``, ``maps``;
* visibility time (s): mean, a 95 % percentile-bootstrap interval of the mean
  (:func:`bootstrap_ci`, ``scipy.stats.bootstrap`` with 10,000 resamples of the runs drawn by
  ``default_rng(seed)``, so the same results always give the same interval), minimum and
  standard deviation (ddof = 1);
* ``longest_gap_s``: the longest stretch of consecutive truth-log rows in which no UAV sees the
  target, over every run (sample time x rows, so 1 s resolution at Ts = 1 s);
* ``reacquire_median_s`` and ``reacquire_p95_s``: median and 95th percentile of the durations
  of the losses that ended with the target seen again, every loss of every run pooled (a loss
  starts at the first unseen row after a seen one; losses still open when the run ends are
  counted in ``losses_unrecovered`` instead; an unseen start is no loss, it is the acquisition);
* ``join_s``: the sim time the ground station joined at (``tools.benchmark --join-at``; 0 for
  runs without that column); ``first_fix_mean_s`` with a 95 % bootstrap interval,
  ``first_fix_median_s`` and ``first_fix_max_s``: the time from the first decision to the
  first camera fix (the run's ``first_fix_s``; for runs that lack it, the truth log's first
  seen row less one sample time), over the runs that found the target; ``found``: how many did
  (a run that never did counts in no first-fix figure);
* ``min_sep_m`` (minimum over runs of the sampled inter-UAV distance) and
  ``runs_below_min_sep`` (runs ever closer than the map's ``vehicle.min_separation_m``);
* decision time p50 / p95 (ms) over every decision of every run
  (:func:`tools.reports.report_data.decision_times_ms`) and the mean evaluations per decision.

The run data are read with the report's loaders (:mod:`tools.reports.report_data`:
``summary.csv``, truth logs, decision logs), so the numbers are the ones ``python -m tools.report``
prints per scenario.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tools.closed_loop import format_cell
from tools.reports.report_data import (
    Campaign,
    RunRow,
    decision_times_ms,
    label,
    min_sep_limit,
    read_csv_columns,
)

__all__ = ["LEADERBOARD_COLUMNS", "LeaderRow", "bootstrap_ci", "family_of", "first_fix_of", "leaderboard",
           "occlusion_gaps", "render_markdown", "sensor_of", "write_csv"]

BOOTSTRAP_RESAMPLES = 10_000


def family_of(scenario: str) -> str:
    """The family of a benchmark map name ``<family>-m<k>`` (the name itself otherwise)."""
    head, sep, tail = scenario.rpartition("-m")
    return head if sep and tail.isdigit() else scenario


def sensor_of(family: str) -> tuple[str, str]:
    """(family, sensor) of a leaderboard family: ``dense-pointable`` -> ("dense", "pointable"), else nadir."""
    head, sep, tail = family.rpartition("-")
    return (head, tail) if sep and tail == "pointable" else (family, "nadir")


def bootstrap_ci(values: Sequence[float] | np.ndarray, seed: int = 0, level: float = 0.95,
                 resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """Two-sided percentile-bootstrap interval of the mean of ``values`` (deterministic for a seed).

    ``scipy.stats.bootstrap`` with ``method="percentile"``: ``resamples`` resamples of the values
    with replacement, drawn by ``np.random.default_rng(seed)``; the interval is the
    ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles of the resampled means. It describes
    the uncertainty of the mean over these runs' seeds, not over other maps.

    Args:
        values: one number per run (visible seconds).
        seed: seed of the resampling generator.
        level: confidence level, in (0, 1).
        resamples: number of bootstrap resamples.

    Returns:
        (low, high). One value gives the degenerate interval (v, v) (scipy needs two);
        no value gives (nan, nan).
    """
    from scipy.stats import bootstrap

    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), float(v[0])
    res = bootstrap((v,), np.mean, n_resamples=resamples, confidence_level=level, method="percentile",
                    vectorized=True, rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def occlusion_gaps(visible: Sequence[float] | np.ndarray, sample_time_s: float) -> tuple[float, list[float], int]:
    """(longest unseen stretch (s), durations of the recovered losses (s), unrecovered losses).

    ``visible`` is the truth log's 0/1 column, one row per sample time.
    """
    seen = np.asarray(visible, dtype=np.float64) > 0.5
    longest, recovered, open_losses = 0, [], 0
    run, after_seen, any_seen = 0, False, False
    for s in seen:
        if s:
            if run and after_seen:
                recovered.append(run * sample_time_s)
            run, after_seen, any_seen = 0, True, True
        else:
            run += 1
            longest = max(longest, run)
    if run and any_seen:
        open_losses = 1
    return longest * sample_time_s, recovered, open_losses


def first_fix_of(run: RunRow, visible: Sequence[float] | np.ndarray) -> float:
    """A run's time to first fix (s): its ``first_fix_s``, else from its truth log (module docstring)."""
    if math.isfinite(run["first_fix_s"]):
        return run["first_fix_s"]
    if run["found"] == 0:  # it has the column: no fix came
        return math.nan
    seen = np.flatnonzero(np.asarray(visible, dtype=np.float64) > 0.5)
    return float(seen[0]) * run["sample_time_s"] if seen.size else math.nan


@dataclass(frozen=True)
class LeaderRow:
    """One leaderboard row: a (family, method) pooled over the family's maps and the seeds.

    The fields are the module docstring's figures: visibility in s (mean, its bootstrap
    interval, minimum, std), the longest occlusion gap and the median re-acquisition time in s,
    recovered and open losses, the minimum separation in m and the runs under the limit,
    decision-time percentiles in ms and the mean evaluations per decision.
    """

    family: str
    method: str
    runs: int
    maps: int
    vis_mean_s: float
    vis_ci_lo_s: float
    vis_ci_hi_s: float
    vis_min_s: float
    vis_std_s: float
    longest_gap_s: float
    reacquire_median_s: float
    reacquire_p95_s: float
    join_s: float
    first_fix_mean_s: float
    first_fix_ci_lo_s: float
    first_fix_ci_hi_s: float
    first_fix_median_s: float
    first_fix_max_s: float
    found: int
    losses_recovered: int
    losses_unrecovered: int
    min_sep_m: float
    runs_below_min_sep: int
    decision_ms_p50: float
    decision_ms_p95: float
    nfev_per_decision: float


LEADERBOARD_COLUMNS = tuple(LeaderRow.__dataclass_fields__)


def leaderboard(camp: Campaign, seed: int = 0,
                family: Callable[[str], str] = family_of) -> list[LeaderRow]:
    """The leaderboard rows, families in first-seen order, methods in the report's order."""
    families: dict[str, list[str]] = {}
    for sc in camp.scenarios:
        families.setdefault(family(sc), []).append(sc)
    rows = []
    for fam, scenarios in families.items():
        for m in camp.methods:
            runs: list[tuple[str, RunRow]] = [(sc, r) for sc in scenarios for r in camp.runs(sc, m)]
            if not runs:
                continue
            vis = np.array([r["visible_s"] for _, r in runs])
            longest, recovered, unrecovered, first = 0.0, [], 0, []
            for _, r in runs:
                cols = read_csv_columns(camp.truth_path(r))
                g, rec, op = occlusion_gaps(cols["visible"], r["sample_time_s"])
                longest, unrecovered = max(longest, g), unrecovered + op
                recovered += rec
                first.append(first_fix_of(r, cols["visible"]))
            ff = np.array([x for x in first if math.isfinite(x)])
            ff_lo, ff_hi = bootstrap_ci(ff, seed)
            joins = {float(r["join_s"]) if math.isfinite(r["join_s"]) else 0.0 for _, r in runs}
            times = np.concatenate([decision_times_ms(camp, sc, m) for sc in scenarios])
            times = times[np.isfinite(times)]
            lo, hi = bootstrap_ci(vis, seed)
            rows.append(LeaderRow(
                family=fam, method=m, runs=len(runs), maps=len({sc for sc, _ in runs}),
                vis_mean_s=float(vis.mean()), vis_ci_lo_s=lo, vis_ci_hi_s=hi, vis_min_s=float(vis.min()),
                vis_std_s=float(vis.std(ddof=1)) if vis.size > 1 else math.nan,
                longest_gap_s=longest,
                reacquire_median_s=float(np.median(recovered)) if recovered else math.nan,
                reacquire_p95_s=float(np.percentile(recovered, 95)) if recovered else math.nan,
                join_s=joins.pop() if len(joins) == 1 else math.nan,
                first_fix_mean_s=float(ff.mean()) if ff.size else math.nan, first_fix_ci_lo_s=ff_lo,
                first_fix_ci_hi_s=ff_hi, first_fix_median_s=float(np.median(ff)) if ff.size else math.nan,
                first_fix_max_s=float(ff.max()) if ff.size else math.nan, found=int(ff.size),
                losses_recovered=len(recovered), losses_unrecovered=unrecovered,
                min_sep_m=float(min(r["min_sep_m"] for _, r in runs)),
                runs_below_min_sep=sum(r["min_sep_m"] < min_sep_limit(camp, sc) for sc, r in runs),
                decision_ms_p50=float(np.percentile(times, 50)) if times.size else math.nan,
                decision_ms_p95=float(np.percentile(times, 95)) if times.size else math.nan,
                nfev_per_decision=float(np.mean([r["nfev_per_decision"] for _, r in runs])),
            ))
    return rows


def write_csv(path: Path, rows: Sequence[LeaderRow]) -> Path:
    """Write ``leaderboard.csv`` (:data:`LEADERBOARD_COLUMNS`, the campaigns' number format)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(LEADERBOARD_COLUMNS), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: format_cell(v) for k, v in asdict(r).items()})
    return path


def _f(x: float, nd: int = 1) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{nd}f}"


def render_markdown(rows: Sequence[LeaderRow], header: Sequence[str], figures: Sequence[Path],
                    out_dir: Path, limit_m: float) -> str:
    """leaderboard.md: ``header`` lines, one table per family, then the figures."""
    lines = list(header)
    # [ours] the pointable variant of a family (maps <family>-pointable-m<k>, issue 17) is shown
    # in the family's table with a Sensor column; a leaderboard without one is as before
    sensors = any(sensor_of(r.family)[1] != "nadir" for r in rows)
    cols = ("Method", *(("Sensor",) if sensors else ()), "Runs", "Visibility mean (s) [95 % CI]", "Min (s)",
            "Std (s)", "Longest gap (s)", "Join (s)", "First fix mean (s) [95 % CI]", "First fix median / max (s)",
            "Found", "Re-acquire median / p95 (s)", "Losses recovered / open", "Min sep (m)",
            f"Runs < {limit_m:g} m", "Decision p50 / p95 (ms)", "Evals / decision")
    for fam in dict.fromkeys(sensor_of(r.family)[0] for r in rows):
        fr = [r for r in rows if sensor_of(r.family)[0] == fam]
        if sensors:
            order = list(dict.fromkeys(r.method for r in fr))
            fr.sort(key=lambda r: (order.index(r.method), sensor_of(r.family)[1] != "nadir"))
        lines += [f"## {fam} ({fr[0].maps} map{'s' if fr[0].maps > 1 else ''})", "",
                  "| " + " | ".join(cols) + " |", "|---" * len(cols) + "|"]
        for r in fr:
            lines.append("| " + " | ".join([
                label(r.method), *((sensor_of(r.family)[1],) if sensors else ()), str(r.runs),
                f"{_f(r.vis_mean_s)} [{_f(r.vis_ci_lo_s)}, {_f(r.vis_ci_hi_s)}]",
                _f(r.vis_min_s), _f(r.vis_std_s), _f(r.longest_gap_s, 0), _f(r.join_s, 0),
                f"{_f(r.first_fix_mean_s)} [{_f(r.first_fix_ci_lo_s)}, {_f(r.first_fix_ci_hi_s)}]",
                f"{_f(r.first_fix_median_s)} / {_f(r.first_fix_max_s)}", f"{r.found} / {r.runs}",
                f"{_f(r.reacquire_median_s)} / {_f(r.reacquire_p95_s)}",
                f"{r.losses_recovered} / {r.losses_unrecovered}", _f(r.min_sep_m, 0),
                f"{r.runs_below_min_sep} / {r.runs}", f"{_f(r.decision_ms_p50)} / {_f(r.decision_ms_p95)}",
                _f(r.nfev_per_decision, 0)]) + " |")
        lines.append("")
    for p in figures:
        lines += [f"![{p.stem}]({p.relative_to(out_dir).as_posix()})", ""]
    return "\n".join(lines)
