"""Loss episodes of one run: each maximal run of unseen samples, why it happened and what the planner did.

Pure post-processing of a run's truth log and decision log (the files :mod:`tools.loss_analysis`
reads). A sample is put into one cause by the rules of :func:`tools.reports.loss_analysis.classify_run`
(both use :func:`load_samples`): *searching* (the decision that flew it had no target estimate),
*occluded* (some UAV's footprint, horizontal distance <= h tan theta, covered the target but no UAV
saw it) or *out of reach* (no footprint covered it). With a pointable gimbal (its map's ``[sensor]``) the
footprint is the gimbal's reach (:func:`uavworld.camera.pointable_reach_m`) and the truth log's
pointing splits it: *occluded* (some camera's actual cone, within range, held the target: the line
of sight was blocked) and *mispointed* (within some camera's reach, in no camera's cone). :func:`episodes` groups the unseen samples into
episodes and adds the planner's mode, the estimate error, how far out of reach the target was and
whether it had just turned; :func:`narrate` and :func:`episode_table` put them into words and a
Markdown table, from those numbers only. Not a paper equation: an analysis aid.
"""

from __future__ import annotations

import bisect
import csv
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from uavworld.camera import in_cone, pointable_reach_m
from uavworld.map import SensorConfig
from uavworld.visibility import TARGET_HEIGHT_M

__all__ = ["TURN_DEG", "TURN_WINDOW_S", "Episode", "RunTotals", "Sample", "episode_table", "episodes", "load_samples",
           "narrate"]

TURN_DEG = 45.0        # heading change that counts as a turn
TURN_WINDOW_S = 3.0    # the heading is compared between t - this and t + this around an episode's start
STOPPED_MPS = 1.0      # a target slower than this (at either end of the window) is "stopped"
_FALSE = (None, "", "0", "0.0", "False", "false", "nan")
_MODE_WORDS = {"track": "planner tracking", "search prior": "planner in the prior search (no fix yet)",
               "search lost": "planner in the lost-target search", "search": "planner searching",
               "unknown": "no planner decision logged"}


class RunTotals(Protocol):
    """What :func:`narrate` needs of a run (:class:`tools.reports.loss_analysis.RunLoss` has it)."""

    @property
    def seed(self) -> int:
        """The run's seed."""
        ...

    @property
    def visible_s(self) -> float:
        """Samples with the target seen (s at one sample per second)."""
        ...

    @property
    def unseen(self) -> int:
        """Samples with the target unseen by every UAV."""
        ...


def _truthy(v: str | None) -> bool:
    return v not in _FALSE


def _float(v: str | None) -> float:
    try:
        return float(v) if v not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _rows(path: Path, need: tuple[str, ...]) -> list[dict[str, str]]:
    """The rows of a CSV log; ValueError naming the file if a column in ``need`` is missing."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in need if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        return list(reader)


def _pointed_cause(r: dict[str, str], n: int, tx: float, ty: float, g: SensorConfig) -> tuple[str, float]:
    """("occluded" | "mispointed" | "out_of_reach", miss m) of an unseen sample with a pointable gimbal."""
    xyz = np.array([[_float(r[f"uav{k}_x"]), _float(r[f"uav{k}_y"]), _float(r.get(f"uav{k}_z"))] for k in range(1, n + 1)])
    tgt = np.array([tx, ty, TARGET_HEIGHT_M])
    reach = pointable_reach_m(xyz[:, 2] - TARGET_HEIGHT_M, g.half_angle_rad, g.max_tilt_rad, g.max_range_m)
    miss = float(np.min(np.hypot(xyz[:, 0] - tx, xyz[:, 1] - ty) - reach)) if n else math.inf
    yaw = np.radians([_float(r.get(f"uav{k}_cam_yaw_deg")) for k in range(1, n + 1)])
    pitch = np.radians([_float(r.get(f"uav{k}_cam_pitch_deg")) for k in range(1, n + 1)])
    if np.any(in_cone(xyz, yaw, pitch, tgt, g.half_angle_rad, g.max_range_m)):
        return "occluded", miss
    return ("mispointed" if miss <= 0.0 else "out_of_reach"), miss


@dataclass(frozen=True)
class Sample:
    """One truth-log sample: its time, cause, the planner's mode and estimate error from the decision that flew it."""

    t: float
    cause: str          # "seen" | "searching" | "occluded" | "mispointed" (pointable) | "out_of_reach"
    mode: str           # "track" | "search prior" | "search lost" | "search" (mode not logged) | "unknown"
    est_err_m: float    # nan if the decision had none (or there is no decision)
    miss_m: float       # target to the nearest UAV ground point minus the footprint radius (m)


def _decision_modes(decisions: list[dict[str, str]]) -> list[str]:
    """The planner mode of each decision, in time order.

    A decision is a search decision if ``search`` is true or it had no target estimate (both planners'
    search loiter). Its mode is ``search_mode`` when the log has it, else "lost" / "prior" from the
    numeric ``search_lost`` column (what the experiment logs write: numbers only); otherwise
    "prior" as long as no earlier decision had an estimate (no fix yet, which is what prior
    means), else plain "search".
    """
    modes, had_estimate = [], False
    for d in decisions:
        no_est = _truthy(d.get("no_target_estimate"))
        if _truthy(d.get("search")) or no_est:
            sm = (d.get("search_mode") or "").strip()
            lost = (d.get("search_lost") or "").strip()
            if sm in ("prior", "lost"):
                modes.append(f"search {sm}")
            elif lost:
                modes.append("search lost" if _truthy(lost) else "search prior")
            else:
                modes.append("search" if had_estimate else "search prior")
        else:
            modes.append("track")
        had_estimate = had_estimate or not no_est
    return modes


def load_samples(truth_csv: Path, decisions_csv: Path | None, reach_m: float,
                 pointed: SensorConfig | None = None) -> tuple[list[dict[str, str]], list[Sample]]:
    """The truth rows and one :class:`Sample` per row (``pointed``: a pointable gimbal's ``[sensor]``, module doc).

    The decision that flew sample ``t`` is the latest one logged strictly before ``t`` (with a 1 s
    sample and decision period: the one at ``t - 1``), or the one at ``t`` if none is earlier.
    """
    need = ("t", "target_x", "target_y", "visible") + (("uav1_z", "uav1_cam_yaw_deg", "uav1_cam_pitch_deg")
                                                       if pointed is not None else ())
    truth = _rows(truth_csv, need)
    dec = sorted(_rows(decisions_csv, ("t",)), key=lambda r: float(r["t"])) if decisions_csv else []
    dec_t = [float(r["t"]) for r in dec]
    modes = _decision_modes(dec)
    n = sum(1 for k in truth[0] if k.startswith("uav") and k.endswith("_x")) if truth else 0
    out: list[Sample] = []
    for r in truth:
        t = float(r["t"])
        i = bisect.bisect_left(dec_t, t - 1e-6) - 1
        if i < 0 and dec_t and abs(dec_t[0] - t) <= 1e-6:
            i = 0
        d, mode = (dec[i], modes[i]) if i >= 0 else (None, "unknown")
        tx, ty = float(r["target_x"]), float(r["target_y"])
        miss = min((math.hypot(float(r[f"uav{k}_x"]) - tx, float(r[f"uav{k}_y"]) - ty) for k in range(1, n + 1)),
                   default=math.inf) - reach_m
        if r["visible"] == "1":
            cause = "seen"
        elif d is not None and _truthy(d.get("no_target_estimate")):
            cause = "searching"
        elif pointed is not None:
            cause, miss = _pointed_cause(r, n, tx, ty, pointed)
        else:
            cause = "occluded" if miss <= 0.0 else "out_of_reach"
        out.append(Sample(t, cause, mode, _float(d.get("est_err_m")) if d is not None else math.nan, miss))
    return truth, out


@dataclass(frozen=True)
class Episode:
    """A maximal run of unseen samples."""

    start_t: float              # first unseen sample
    last_t: float               # last unseen sample
    end_t: float | None         # first sample seen again (the re-acquisition); None if open at the end of the run
    length_s: float             # number of samples x the sample time
    searching: int              # sample counts by cause
    occluded: int
    out_of_reach: int
    mispointed: int             # pointable gimbal: in reach, in no camera's cone
    mode: str                   # majority planner mode over its samples (see Sample.mode)
    err_start_m: float          # estimate error at its first and last sample (nan if none)
    err_end_m: float
    miss_m: float               # how far out of reach at its start (m; <= 0: inside a footprint)
    turn: str                   # "turned" | "straight" | "stopped" | "unknown" around its start
    heading_change_deg: float   # nan unless turn is "turned" or "straight"
    reacquire_s: float | None   # = length_s if recovered, None if open
    from_start: bool            # it begins at the run's first sample

    @property
    def open(self) -> bool:
        """Still lost when the run ended (no re-acquisition)."""
        return self.end_t is None


def _turn(truth: list[dict[str, str]], times: list[float], t: float) -> tuple[str, float]:
    """Heading change of the target between ``t - TURN_WINDOW_S`` and ``t + TURN_WINDOW_S`` (clipped to the run)."""
    if not truth or "target_vx" not in truth[0] or "target_vy" not in truth[0]:
        return "unknown", math.nan

    def vel(tq: float) -> tuple[float, float]:
        i = min(max(bisect.bisect_left(times, tq - 1e-6), 0), len(times) - 1)
        return _float(truth[i]["target_vx"]), _float(truth[i]["target_vy"])

    (ax, ay), (bx, by) = vel(t - TURN_WINDOW_S), vel(t + TURN_WINDOW_S)
    if any(math.isnan(v) for v in (ax, ay, bx, by)):
        return "unknown", math.nan
    if math.hypot(ax, ay) < STOPPED_MPS or math.hypot(bx, by) < STOPPED_MPS:
        return "stopped", math.nan
    d = abs(math.degrees(math.atan2(by, bx) - math.atan2(ay, ax))) % 360.0
    d = min(d, 360.0 - d)
    return ("turned" if d >= TURN_DEG else "straight"), d


def episodes(truth_csv: Path, decisions_csv: Path | None, reach_m: float,
             pointed: SensorConfig | None = None) -> list[Episode]:
    """The loss episodes of one run in time order; ``reach_m`` = h tan theta (the footprint radius)."""
    truth, samples = load_samples(truth_csv, decisions_csv, reach_m, pointed)
    times = [s.t for s in samples]
    dt = (times[-1] - times[0]) / (len(times) - 1) if len(times) > 1 else 1.0
    out: list[Episode] = []
    i = 0
    while i < len(samples):
        if samples[i].cause == "seen":
            i += 1
            continue
        j = i
        while j < len(samples) and samples[j].cause != "seen":
            j += 1
        ep = samples[i:j]
        causes = Counter(s.cause for s in ep)
        mode = Counter(s.mode for s in ep).most_common(1)[0][0]
        turn, dh = _turn(truth, times, ep[0].t)
        length = len(ep) * dt
        end_t = samples[j].t if j < len(samples) else None
        out.append(Episode(ep[0].t, ep[-1].t, end_t, length, causes["searching"], causes["occluded"],
                           causes["out_of_reach"], causes["mispointed"], mode, ep[0].est_err_m, ep[-1].est_err_m, ep[0].miss_m,
                           turn, dh, None if end_t is None else length, i == 0))
        i = j
    return out


def _s(x: float) -> str:
    return f"{x:.0f} s"


def _describe(e: Episode) -> str:
    """One loss episode as a sentence: when, how long, why, what the planner did, how it ended."""
    n = e.searching + e.occluded + e.out_of_reach + e.mispointed
    dt = e.length_s / n if n else 1.0
    by = f" by {e.miss_m:.0f} m" if e.miss_m > 0 else ""
    counts = [(c, name) for c, name in ((e.out_of_reach, "out of reach"), (e.mispointed, "mispointed"),
                                        (e.occluded, "occluded"), (e.searching, "searching")) if c]
    if len(counts) == 1:
        why = counts[0][1] + (by if counts[0][1] == "out of reach" else "")
    else:
        why = ", ".join(f"{_s(c * dt)} {name}" for c, name in counts)
        if e.out_of_reach and by:
            why += f" (out of reach{by} at its start)"
    if e.turn == "turned":
        why += f", right after the target turned ({e.heading_change_deg:.0f} deg)"
    elif e.turn == "stopped":
        why += ", with the target stopped"
    elif e.turn == "straight":
        why += f", no turn (target heading change {e.heading_change_deg:.0f} deg)"
    parts = [f"At t={e.start_t:.0f} s, for {_s(e.length_s)}: {why}"]
    if math.isnan(e.err_start_m):
        parts.append("no estimate error logged at its start")
    elif math.isnan(e.err_end_m) or round(e.err_end_m) == round(e.err_start_m):
        parts.append(f"estimate error {e.err_start_m:.0f} m")
    else:
        parts.append(f"estimate error {e.err_start_m:.0f} m ({e.err_end_m:.0f} m at its last sample)")
    parts.append(_MODE_WORDS.get(e.mode, f"planner mode {e.mode}"))
    parts.append("still lost at the end of the run" if e.reacquire_s is None
                 else f"re-acquired after {_s(e.reacquire_s)}")
    return "; ".join(parts) + "."


def narrate(run_loss: RunTotals, eps: list[Episode], detail: int = 3) -> str:
    """A few plain sentences about one run from its numbers only; the ``detail`` longest losses are described."""
    total = run_loss.visible_s + run_loss.unseen
    text = [f"Seed {run_loss.seed}, {run_loss.visible_s:.0f} s visible of {total:.0f} s."]
    losses = list(eps)
    first = losses[0] if losses else None
    if first is not None and first.from_start and first.mode == "search prior":
        losses = losses[1:]
        if first.open:
            text.append(f"Searching for the whole run ({_s(first.length_s)}) without a fix (prior search).")
            return " ".join(text)
        text.append(f"Searching for {_s(first.length_s)} before the first fix (prior search).")
    if not losses:
        text.append("After that, no loss." if len(text) > 1 else "No loss.")
        return " ".join(text)
    lost_s = sum(e.length_s for e in losses)
    shown = sorted(sorted(losses, key=lambda e: (-e.length_s, e.start_t))[:detail], key=lambda e: e.start_t)
    n = len(losses)
    first_words = "After that, " if len(text) > 1 else ""
    text.append(f"{first_words}{n} loss{'es' if n > 1 else ''}" + (f" ({_s(lost_s)} unseen in all)." if n > 1 else "."))
    text += [_describe(e) for e in shown]
    rest = [e for e in losses if e not in shown]
    if rest:
        text.append(f"{len(rest)} shorter loss{'es' if len(rest) > 1 else ''} "
                    f"({_s(sum(e.length_s for e in rest))} in all) not described.")
    return " ".join(text)


def _num(x: float, fmt: str = ".0f") -> str:
    return "-" if math.isnan(x) else format(x, fmt)


def episode_table(eps: list[Episode], cap: int = 8) -> list[str]:
    """Markdown lines: the ``cap`` longest episodes in time order, and a line on how many were left out."""
    shown = sorted(sorted(eps, key=lambda e: (-e.length_s, e.start_t))[:cap], key=lambda e: e.start_t)
    lines = ["| start t s | end t s | length s | searching | occluded | mispointed | out of reach | planner | "
             "est. error start m | est. error end m | out of reach by m (< 0: inside a footprint) | target | "
             "re-acquired after s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in shown:
        target = e.turn if math.isnan(e.heading_change_deg) else f"{e.turn} ({e.heading_change_deg:.0f} deg)"
        lines.append(f"| {e.start_t:.0f} | {'open' if e.end_t is None else f'{e.end_t:.0f}'} | {e.length_s:.0f} | "
                     f"{e.searching} | {e.occluded} | {e.mispointed} | {e.out_of_reach} | {e.mode} | {_num(e.err_start_m)} | "
                     f"{_num(e.err_end_m)} | {_num(e.miss_m)} | {target} | "
                     f"{'open' if e.reacquire_s is None else f'{e.reacquire_s:.0f}'} |")
    left = len(eps) - len(shown)
    if left:
        lines += ["", f"{left} shorter episode{'s' if left > 1 else ''} "
                      f"({sum(e.length_s for e in eps if e not in shown):.0f} s in all) left out."]
    return lines
