"""Run summary of the live ground station (``--summary PATH.json``) and its human form.

Pure: the app collects counters as the run goes and calls :func:`build_summary` at exit
(also on Ctrl-C / SIGTERM). Keys of the JSON document (all times in sim seconds unless
named ``_ms``/``wall``):

``method, scenario, seed, sim_seed, duration_s, sim_time_s, run_span_s, wall_time_s, decisions,
decision_ms_median, decision_ms_p95, decision_ms_max, target_detected_s, detections,
min_separation_m, min_separation_at, vehicles, vehicles_lost, vehicles_regained, events,
setpoints_sent, rejected_frames, frames_rx, frames_tx, skipped_decisions, first_decision_t_s,
startup_wall_s, first_decision_ms``.

Start-up: ``first_decision_t_s`` is the sim time the first decision was made for (None: no
decision), ``startup_wall_s`` the wall seconds from the process's start to that decision applied
(the plan streaming; imports, the planner's warm-up, the links' bring-up and the decision itself),
``first_decision_ms`` that decision's own wall time (``python -m tools.bench.startup`` measures both).

``target_detected_s`` counts the sample intervals of the run (from the first decision,
``extra.first_decision_t_s``, to the end) in which at least one CAMERA_TRACKING_GEO_STATUS fix
was received, out of ``run_span_s`` (sim seconds from the first decision to the end; None when
no decision was made); ``min_separation_m`` is the true closest approach of two vehicles'
*reported* tracks, straight between consecutive reports (:mod:`gcs_planner.fleet.separation`),
at ``min_separation_at``.
Each ``vehicles`` entry has ``wind``: the ground station's filtered estimate of that vehicle's
WIND reports (:meth:`gcs_planner.fleet.wind.WindFilter.as_dict`), also printed per vehicle, and
``roll_model``: its identified roll response and separation margin
(:meth:`gcs_planner.fleet.roll_tracker.VehicleRollTracker.as_dict`; None with ``--no-roll-id``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

__all__ = ["LinkEvent", "RunSummary", "SeparationAt", "VehicleSummary", "build_summary", "final_events",
           "format_summary", "run_span_s", "startup_marks_s", "write_summary"]


@dataclass(frozen=True)
class LinkEvent:
    """A vehicle lost / regained / taken over by a pilot / handed back, or ``silent_at_end``.

    ``silent_at_end``: declared lost when no vehicle was heard afterwards (the fleet stopped,
    not a loss). ``t_s`` is sim time (None if no clock ran yet), ``wall_s`` seconds from the start.
    """

    kind: str
    sysid: int
    t_s: float | None
    wall_s: float
    detail: str = ""


class VehicleSummary(TypedDict):
    """One ``vehicles`` entry: a link's counters and what its vehicle reported at bring-up.

    Angles in degrees, speeds in m/s; ``None`` where the vehicle never said (or, for
    ``lockstep``, a run without lockstep).
    """

    url: str
    sysid: int | None
    state: str
    autopilot: int | None
    type: int | None
    setpoints_sent: int
    frames_rx: int
    frames_tx: int
    rejected: dict[str, int]
    max_setpoint_gap_ms: float
    max_setpoint_gap_sim_ms: float
    airspeed_mps: float | None
    roll_limit_deg: float | None
    fov_half_deg: float | None
    wind: dict[str, Any] | None
    link_quality: dict[str, float | int]
    duplicates_dropped: int
    lockstep: str | None
    ack_timeouts: int
    held_notices: int
    camera: dict[str, Any] | None
    bringup_error: str | None
    fallback: dict[str, Any]
    transport: dict[str, Any]
    roll_model: dict[str, Any] | None


class SeparationAt(TypedDict):
    """When and between whom the minimum separation was reported (sim s, the pair's system ids)."""

    t_s: float
    sysids: list[int]


@dataclass(frozen=True)
class RunSummary:
    """The run summary (the JSON document's keys, see the module doc; times in sim seconds)."""

    method: str
    scenario: str
    seed: int
    duration_s: float | None
    sim_time_s: float | None
    wall_time_s: float
    decisions: int
    decision_ms_median: float | None
    decision_ms_p95: float | None
    decision_ms_max: float | None
    target_detected_s: float
    detections: int
    min_separation_m: float | None
    min_separation_at: SeparationAt | None
    vehicles: list[VehicleSummary]
    vehicles_lost: list[int]
    vehicles_regained: list[int]
    events: list[dict[str, Any]]
    setpoints_sent: int
    rejected_frames: int
    frames_rx: int
    frames_tx: int
    skipped_decisions: int
    sim_seed: int | None = None
    exit_reason: str = ""
    run_span_s: float | None = None
    first_decision_t_s: float | None = None
    startup_wall_s: float | None = None
    first_decision_ms: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def run_span_s(first_decision_t_s: float | None, end_t_s: float | None, last_t_s: float | None) -> float | None:
    """Sim seconds the run flew, from the first decision to the end; None before a decision.

    The end is the duration's end, or the last sim time heard when the run stopped earlier.
    """
    if first_decision_t_s is None or last_t_s is None:
        return None
    end = last_t_s if end_t_s is None else min(end_t_s, last_t_s)
    return max(0.0, end - first_decision_t_s)


def startup_marks_s(started_mono: float, *marks: dict[str, float]) -> dict[str, float]:
    """Wall seconds from the process's start to each start-up step (``time.monotonic()`` marks), in order."""
    merged: dict[str, float] = {}
    for m in marks:
        merged.update(m)
    return {k: round(v - started_mono, 4) for k, v in sorted(merged.items(), key=lambda kv: kv[1])}


def final_events(events: list[LinkEvent], last_rx_s: float) -> list[LinkEvent]:
    """The link events, a fleet that stopped talking at the end not counted as losses.

    A loss declared when nothing was heard from *any* vehicle afterwards (the simulator
    stopped, or was stopped with the ground station by Ctrl-C) is the end of the run, not
    a lost vehicle: it is reported as ``silent_at_end``. A vehicle lost while others kept
    talking stays ``lost``.

    Args:
        events: the run's events, in order.
        last_rx_s: wall time (on the events' ``wall_s`` scale) anything was last heard.
    """
    return [replace(ev, kind="silent_at_end") if ev.kind == "lost" and ev.wall_s >= last_rx_s else ev
            for ev in events]


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def build_summary(
    *,
    method: str,
    scenario: str,
    seed: int,
    duration_s: float | None,
    sim_time_s: float | None,
    wall_time_s: float,
    decision_s: list[float],
    target_detected_s: float,
    detections: int,
    min_separation_m: float,
    min_separation_at: tuple[float, int, int] | None,
    vehicles: list[VehicleSummary],
    events: list[LinkEvent],
    setpoints_sent: int,
    rejected_frames: int,
    frames_rx: int,
    frames_tx: int,
    skipped_decisions: int,
    sim_seed: int | None = None,
    exit_reason: str = "",
    run_span_s: float | None = None,
    first_decision_t_s: float | None = None,
    startup_wall_s: float | None = None,
    first_decision_ms: float | None = None,
    extra: dict[str, Any] | None = None,
) -> RunSummary:
    """Assemble the summary from the run's counters (decision_s: wall seconds per decision)."""
    ms = [1000.0 * s for s in decision_s]
    lost = sorted({e.sysid for e in events if e.kind == "lost"})
    regained = sorted({e.sysid for e in events if e.kind == "regained"})
    at = None
    if min_separation_at is not None:
        at = SeparationAt(t_s=min_separation_at[0], sysids=[min_separation_at[1], min_separation_at[2]])
    return RunSummary(
        method=method, scenario=scenario, seed=seed, duration_s=duration_s, sim_time_s=sim_time_s,
        wall_time_s=wall_time_s, decisions=len(ms), decision_ms_median=_pct(ms, 50),
        decision_ms_p95=_pct(ms, 95), decision_ms_max=max(ms) if ms else None,
        target_detected_s=target_detected_s, detections=detections,
        min_separation_m=min_separation_m if math.isfinite(min_separation_m) else None,
        min_separation_at=at, vehicles=vehicles, vehicles_lost=lost, vehicles_regained=regained,
        events=[asdict(e) for e in events], setpoints_sent=setpoints_sent,
        rejected_frames=rejected_frames, frames_rx=frames_rx, frames_tx=frames_tx,
        skipped_decisions=skipped_decisions, sim_seed=sim_seed, exit_reason=exit_reason,
        run_span_s=run_span_s, first_decision_t_s=first_decision_t_s, startup_wall_s=startup_wall_s,
        first_decision_ms=first_decision_ms, extra=dict(extra or {}),
    )


def write_summary(summary: RunSummary, path: str | Path) -> None:
    """Write the summary as JSON (atomically: temp file then rename)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(asdict(summary), indent=2, sort_keys=False) + "\n", encoding="utf-8")
    tmp.replace(p)


def _fmt(v: float | None, unit: str, nd: int = 1) -> str:
    return "n/a" if v is None else f"{v:.{nd}f} {unit}"


def _vehicle_name(v: VehicleSummary) -> str:
    sysid = v.get("sysid")
    return f"uav{sysid}" if sysid is not None else str(v.get("url", "?"))


def format_summary(s: RunSummary) -> str:
    """The human summary printed at exit.

    A run in which no vehicle ever answered says so (what it waited for, and how long) instead
    of sim-time and link figures it never had.
    """
    heard = any(v.get("frames_rx", 0) for v in s.vehicles)
    sim = _fmt(s.sim_time_s, "s sim") if s.sim_time_s is not None else (
        "no vehicle answered" if not heard else "no sim time received")
    span = f" of {s.run_span_s:.0f} s (from the first decision)" if s.run_span_s is not None \
        else " (no decision made)"
    lines = [
        f"cotrack gcs-planner: {s.method} on {s.scenario}, {len(s.vehicles)} vehicle(s), "
        f"{sim} in {s.wall_time_s:.1f} s wall ({s.exit_reason or 'done'})",
        f"  time with the target in view (detections received): {s.target_detected_s:.0f} s{span}",
        f"  minimum separation (closest approach of the reported tracks): {_fmt(s.min_separation_m, 'm')}"
        + (f" at t={s.min_separation_at['t_s']:.1f} s, uav{s.min_separation_at['sysids'][0]}-"
           f"uav{s.min_separation_at['sysids'][1]}" if s.min_separation_at is not None else ""),
        f"  decisions: {s.decisions}, time median {_fmt(s.decision_ms_median, 'ms')}, "
        f"p95 {_fmt(s.decision_ms_p95, 'ms')}, max {_fmt(s.decision_ms_max, 'ms')}",
        f"  setpoints sent: {s.setpoints_sent}, frames rx/tx: {s.frames_rx}/{s.frames_tx}, "
        f"rejected frames: {s.rejected_frames}",
    ]
    if s.startup_wall_s is not None and s.first_decision_t_s is not None:
        lines.insert(1, f"  start-up: first decision {s.startup_wall_s:.2f} s after the process started "
                        f"(for t={s.first_decision_t_s:.1f} s sim; it took {_fmt(s.first_decision_ms, 'ms')})")
    for v in s.vehicles:
        name = _vehicle_name(v)
        err = v.get("bringup_error")
        if err:
            lines.append(f"  {name}: NOT ENGAGED: {err}")
        cam = v.get("camera")
        if isinstance(cam, dict) and cam.get("component") is None:
            lines.append(f"  {name}: no camera component ({cam.get('detail', '')}): flown in the search with "
                         f"the map's nominal camera ({cam.get('half_angle_deg', math.nan):.1f} deg half angle)")
        gap = v.get("max_setpoint_gap_sim_ms")
        if isinstance(gap, (int, float)) and gap > 0:
            lines.append(f"  {name}: largest setpoint gap {gap / 1000:.2f} s sim "
                         f"(ArduPlane keeps a roll for 3 s)")
    for v in s.vehicles:
        w = v.get("wind") if isinstance(v, dict) else None
        if isinstance(w, dict):
            rej = sum(w.get("rejected", {}).values())
            est = (f"{w['speed_mps']:.1f} m/s from {w['from_deg']:.0f} deg "
                   f"(east {w['east_mps']:+.1f}, north {w['north_mps']:+.1f})") if w.get("from_deg") is not None \
                else "none (no WIND received: still air assumed)"
            lines.append(f"  wind estimate of {_vehicle_name(v)}: {est}, {w.get('reports', 0)} WIND report(s)"
                         + (f", {rej} rejected" if rej else ""))
    for v in s.vehicles:
        q = v.get("link_quality") if isinstance(v, dict) else None
        if not v.get("frames_rx", 0):
            lines.append(f"  link of {_vehicle_name(v)}: nothing received ({v.get('frames_tx', 0)} frame(s) sent): "
                         "no vehicle answered there (is the simulator running, on these ports?)")
        elif isinstance(q, dict):
            lines.append(f"  link of {_vehicle_name(v)}: loss {100 * q['loss']:.1f} % "
                         f"(recent {100 * q['loss_recent']:.1f} %), {q['lost']} lost, "
                         f"{q['duplicates']} duplicate(s) dropped, {q['late']} late")
    for v in s.vehicles:
        m = v.get("roll_model") if isinstance(v, dict) else None
        if isinstance(m, dict) and v.get("sysid") is not None:
            fit = (f"delay {m['delay_s']:.2f} s + tau {m['tau_s']:.2f} s, rms {m['rms_deg']:.1f} deg"
                   if "delay_s" in m else "no fit yet")
            if "delay_s" in m and m["source"] != "fit":
                fit = f"last fit, {m.get('samples')} samples, not yet trusted: " + fit
            lines.append(f"  roll model of uav{v.get('sysid')} ({m['source']}): lag {m['lag_s']:.2f} s ({fit}), "
                         f"turn gain {m['turn_gain']:.2f}, separation margin {m['sep_margin_m']:.1f} m")
    if s.vehicles_lost or s.vehicles_regained:
        lines.append(f"  vehicles lost: {s.vehicles_lost}, regained: {s.vehicles_regained}")
    return "\n".join(lines)
