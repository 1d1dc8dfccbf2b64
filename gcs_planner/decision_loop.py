"""Decision timing of the ground station: when to decide, for which instant, and what to apply.

Decisions are scheduled on the fleet's sim clock (see :mod:`gcs_planner.fleet.known_fleet`) every sample
time Ts, the first one as soon as a vehicle is engaged and a target fix has arrived (or one sample after the
engagement without any; the vehicles loiter on their own until then, and every second of that costs
tracking). No vehicle is switched to GUIDED before the planner's warm-up is done
(:attr:`DecisionLoop.ready`, each link's ``planner_ready``): until it can be commanded it flies its own
loiter, not GUIDED's loiter where it was. Decision latency is compensated: the UAV states are predicted to
``t + latency`` (latency = median of the last solve times times the sim rate, capped at 0.7 Ts), the planner
decides for that instant, and its first roll is streamed at once. After an overrun the next decision stays
on the grid the first decision set. The planner is built at the first decision, when the sim rate is known,
so its wall-clock solve guard is ``0.6 * Ts / speedup`` unless ``solve_guard_s`` overrides it.

Duration: the run ends ``duration_s`` of sim time after the first decision (:attr:`DecisionLoop.end_t`).

Roll model (``identify``, default on): each decision's vehicles carry their identified roll lag, turn gain
and separation margin (:meth:`gcs_planner.fleet.known_fleet.KnownFleet.identify`), each applied decision's
one-step predictions are kept to measure the margin, and the decision's ``info["roll_model"]`` holds every
vehicle's fit for the observers (Rerun, MQTT).

Lockstep (:meth:`DecisionLoop.run_lockstep`, ``gcs-planner --lockstep``): the pacer of
:mod:`gcs_planner.link.lockstep` releases the simulator and calls :meth:`DecisionLoop.decide_at` at each
acknowledged sample instant; the planner then has no wall-clock guard (evaluations only), and decision rows
hold no wall-clock value (the solve times go to ``decision_wall_rows``), so two runs compare equal.

Commands (:meth:`DecisionLoop.command`): paused means held, whenever the pause arrives: each link holds the
roll commanded at that instant, and a decision that was being computed meanwhile is discarded (counted in
``discarded_while_paused``). A method change rebuilds the planner at the next decision; new cost weights
apply from the next decision.
"""
from __future__ import annotations

import asyncio
import logging
import math
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TypedDict

import numpy as np

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.cue import Cue
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.vehicle_clock import VehicleClock
from gcs_planner.link.lockstep import LockstepPacer
from gcs_planner.planning.config_overrides import Overrides
from uavworld.arrays import F64
from uavworld.map import CityMap

__all__ = ["DecisionLoop", "DecisionRow", "DecisionWallRow", "PlannedLink", "PlannerHost"]

log = logging.getLogger(__name__)


class PlannedLink(Protocol):
    """What the decision loop needs of a vehicle link (:class:`gcs_planner.link.vehicle_link.VehicleLink`).

    Attributes:
        sysid: the vehicle's system id (None until identified).
        planner_ready: set once the planner can command (the bring-up waits for it before GUIDED).
    """

    sysid: int | None
    planner_ready: asyncio.Event

    @property
    def plannable(self) -> bool:
        """True when the planner may command this vehicle (ACTIVE)."""

    def set_plan(self, t0_s: float, step_s: float, rolls: F64) -> None:
        """Follow a decision's planned rolls (rad, one per step of ``step_s``) from sim time ``t0_s``."""

    def roll_at(self, t_s: float) -> float | None:
        """The roll the link commands at sim time ``t_s`` (None: none)."""

    def current_roll(self) -> float | None:
        """The roll to stream now (None: none)."""

    def send_setpoint(self, roll_rad: float) -> None:
        """Send one roll setpoint now."""

    def hold(self) -> None:
        """Keep streaming the roll commanded now (planning paused)."""


class PlannerHost(Protocol):
    """What the decision loop needs of the planner worker (:class:`gcs_planner.planner_worker.PlannerWorker`).

    Attributes:
        built: a planner is built (False: build one at the next decision).
        kind: where decisions run (``"process"`` or ``"thread"``).
    """

    built: bool
    kind: str

    async def warm_up(self, method: str, scenario: CityMap, max_evals: int | None, overrides: Overrides = ()) -> float:
        """Load the planner's compiled code; the seconds it took."""

    async def build(self, method: str, scenario: CityMap, seed: int, max_evals: int | None,
                    guard_s: float | None, overrides: Overrides = ()) -> str:
        """Build the planner (wall-clock guard ``guard_s``, None: evaluations only); a line for the log."""

    async def decide(self, t_s: float, uavs: Sequence[UavObs],
                     fixes: Sequence[TargetFix]) -> tuple[Decision, float]:
        """Decide for ``t_s``: the decision and the solve seconds inside the worker."""

    async def set_weights(self, weights: Mapping[str, float]) -> dict[str, float]:
        """Change the cost weights (w1/w2/w3); the weights now in use."""

    async def cue(self, x_m: float, y_m: float, radius_m: float, t_s: float) -> str:
        """An operator's cue to the planner's search (map frame); what the search did with it."""


class DecisionRow(TypedDict):
    """One applied decision in the run summary's ``decision_log`` (no wall-clock value)."""

    t_s: float
    nfev: int
    cost: float | None
    n_fixes: int
    sysids: list[int]
    roll_cmd_deg: list[float]
    stop: str


class TimedDecisionRow(DecisionRow):
    """A free-running run's decision row: also when it was done (sim s) and its solve time (ms)."""

    t_done_s: float
    solve_ms: float


class DecisionWallRow(TypedDict):
    """The wall-clock side of a lockstep decision (``decision_wall_log``; CPU: the solve's thread time, -1 unknown)."""

    t_s: float
    solve_ms: float
    solve_inner_ms: float
    solve_cpu_ms: float


class DecisionLoop:
    """The planner loop (:meth:`run`, the ``planner.tick`` task) and its record of decisions.

    Args:
        scenario: the map (planner input).
        fleet: the fleet state (its clock schedules decisions).
        links: the vehicle links.
        host: the planner host; method: planner method at start.
        seed, max_evals, solve_guard_s, overrides: planner settings (``overrides``: ``--set``).
        duration_s: sim seconds to fly from the first decision.
        obstacles: ``obstacles(t_plan)`` -> extra obstacle rows for a decision.
        alive: ``alive()`` -> system ids whose link is up (their clocks schedule decisions).
        on_decision: called with (decision, uavs, fixes) after each applied decision.
        identify: fly each vehicle's identified roll model and separation margin (module doc).
    """

    def __init__(self, scenario: CityMap, fleet: KnownFleet, links: Sequence[PlannedLink], host: PlannerHost, *,
                 method: str, seed: int, max_evals: int | None, solve_guard_s: float | None, duration_s: float,
                 obstacles: Callable[[float], list[UavObs]], alive: Callable[[], set[int]],
                 on_decision: Callable[[Decision, list[UavObs], list[TargetFix]], None],
                 identify: bool = True, overrides: Overrides = ()) -> None:
        self.scenario = scenario
        self.sample_time_s = scenario.timing.sample_time_s
        self.fleet = fleet
        self.links = links
        self.host = host
        self.method = self.method_at_start = method
        self.seed = seed
        self.max_evals = max_evals
        self.overrides = overrides
        self.ready = asyncio.Event()  # the warm-up is over (done or failed): links may engage
        for lk in links:
            lk.planner_ready = self.ready
        self.solve_guard_s = solve_guard_s
        self.duration_s = duration_s
        self._obstacles = obstacles
        self._alive = alive
        self._on_decision = on_decision
        self.identify = identify
        self.paused = False
        self._pending_weights: dict[str, float] | None = None
        self._pending_cues: list[Cue] = []
        #: the cues handed to the planner: the cue, the decision's sim time, what the search did
        self.cue_rows: list[dict[str, Any]] = []
        # the record
        self.decision_s: list[float] = []
        self.solve_inner_s: list[float] = []
        self.decisions: list[Decision] = []
        self.decision_rows: list[DecisionRow | TimedDecisionRow] = []
        self.skipped_decisions = 0
        self.discarded_while_paused = 0
        self.first_decision_t: float | None = None
        #: ``time.monotonic()`` when the first decision was applied (its plan streaming)
        self.first_decision_mono: float | None = None
        #: called once the planner is warm, with the warm-up's seconds (``gcs-planner`` prints "planner ready")
        self.on_warm: Callable[[float], None] | None = None
        #: this process's CPU seconds when the first decision was applied
        self.first_decision_cpu_s: float | None = None
        #: start-up steps on ``time.monotonic()`` (the summary's ``extra.startup_marks_s``)
        self.marks: dict[str, float] = {}
        #: sim time the run ends: the first decision's time + duration (None until then)
        self.end_t: float | None = None
        self.decision_wall_rows: list[DecisionWallRow] = []  # lockstep: the wall-clock side

    # ------------------------------------------------------------------ commands

    def pause(self) -> None:
        """Hold every vehicle at the roll commanded now, until :meth:`resume`."""
        self.paused = True
        for lk in self.links:
            lk.hold()

    def resume(self) -> None:
        """Plan again from the next decision on."""
        self.paused = False

    def set_method(self, method: str) -> None:
        """Plan with ``method`` from the next decision (a fresh planner and target estimate)."""
        if method != self.method:
            self.method = method
            self.host.built = False

    def set_weights(self, weights: Mapping[str, float]) -> None:
        """Cost weights (w1, w2, w3) to apply from the next decision on."""
        self._pending_weights = {**(self._pending_weights or {}), **weights}

    def cue(self, cue: Cue) -> None:
        """An operator's cue, handed to the planner at the next decision (:meth:`Searcher.cue`)."""
        self._pending_cues.append(cue)

    def command(self, cmd: Mapping[str, Any]) -> dict[str, Any]:
        """Apply a validated remote command (:func:`protocol.mqtt_topics.parse_command`); its result.

        ``pause`` / ``resume`` planning, ``method`` (a fresh planner at the next decision),
        ``weights`` (w1/w2/w3 of the cost, from the next decision on).

        Raises:
            ValueError: an unknown command.
        """
        name = cmd["cmd"]
        if name == "pause":
            self.pause()
            return {"paused": True}
        if name == "resume":
            self.resume()
            return {"paused": False}
        if name == "method":
            self.set_method(cmd["method"])  # rebuilt at the next decision (fresh estimator)
            return {"method": self.method}
        if name == "weights":
            w = {k: float(v) for k, v in cmd.items() if k in ("w1", "w2", "w3")}
            self.set_weights(w)
            return {"weights": w, "applied_from": "next decision"}
        raise ValueError(f"unknown command {name!r}")  # parse_command only lets the known ones through

    # ------------------------------------------------------------------ the loop

    async def _warm_up(self) -> None:
        warm = math.nan
        try:
            warm = await self.host.warm_up(self.method, self.scenario, self.max_evals, self.overrides)
            log.info("planner %s warmed up in %.2f s", self.method, warm)
        except Exception:  # noqa: BLE001 - the real decisions will report the problem
            log.exception("planner warm-up failed")
        self.ready.set()
        self.marks.setdefault("warm_up_awaited", time.monotonic())
        if self.on_warm is not None:
            self.on_warm(warm)

    async def run(self) -> None:
        """The free-running loop: decide every Ts of the fleet's sim clock (see the module doc)."""
        # The warm-up runs while the links come up: the engagement is timed meanwhile, and the
        # first decision waits for both.
        warm = asyncio.ensure_future(self._warm_up())
        try:
            await self._run(warm)
        finally:
            warm.cancel()

    async def _run(self, warm: asyncio.Future[None]) -> None:
        Ts = self.sample_time_s
        next_t: float | None = None
        engaged_t: float | None = None  # sim time the first vehicle was seen plannable
        while True:
            wall = time.monotonic()
            clk = self.fleet.reference_clock(self._alive(), wall)
            if clk is None:
                await asyncio.sleep(0.02)
                continue
            t = clk.now(wall)
            if next_t is None or t < next_t - 2 * Ts:  # first decision or a restarted sim clock
                # The first decision as soon as one vehicle is engaged, the sim rate is
                # measured (the solve guard depends on it) and a fix has arrived (or one
                # sample after the engagement without any); the following ones every Ts.
                if not clk.settled or not any(lk.plannable for lk in self.links):
                    engaged_t = None
                    await asyncio.sleep(0.005)
                    continue
                if engaged_t is None or t < engaged_t:
                    engaged_t = t
                if not self.fleet.has_fixes and t < engaged_t + Ts:
                    await asyncio.sleep(0.005)
                    continue
                if not warm.done():
                    await asyncio.wait([warm], timeout=0.05)
                    continue
                next_t = t
            # Start early by the expected decision latency, so the plan is ready at next_t.
            recent = self.decision_s[-5:]
            lead = min(0.7 * Ts, (statistics.median(recent) + 0.01) * clk.rate) if recent else 0.0
            if t < next_t - lead:
                await asyncio.sleep(max(0.001, min(0.05, clk.wall_for(next_t - lead, wall))))
                continue
            t_plan = next_t
            # the next sample after now on this decision grid (its phase set by the first one)
            next_t = next_t + Ts * (1 + max(0, math.floor((t - next_t) / Ts)))
            await self._decide_once(t_plan, next_t, clk)

    async def run_lockstep(self, pacer: LockstepPacer) -> None:
        """The lockstep loop: ``pacer`` paces the simulator and calls :meth:`decide_at`."""
        await self._warm_up()
        await pacer.run(self)

    async def decide_at(self, t_s: float) -> bool:
        """Lockstep: decide for the acknowledged instant ``t_s``; False when no decision was applied."""
        return await self._decide_once(t_s, t_s + self.sample_time_s, None)

    async def _decide_once(self, t_plan: float, next_t: float, clk: VehicleClock | None) -> bool:
        """Decide for ``t_plan`` and apply the plan; False when no decision was applied.

        ``clk`` is the fleet clock the free-running loop schedules on; None in lockstep (the
        instant is the acknowledged one: no solve guard, no wall-clock value in the record).
        """
        Ts = self.sample_time_s
        active = sorted(lk.sysid for lk in self.links if lk.plannable and lk.sysid is not None)
        if self.paused or not active:
            if self.paused:
                self.fleet.drain_fixes()  # stale by the time planning resumes
            return False
        if not self.host.built:
            guard: float | None = None  # lockstep: evaluations only, the same decisions at any pace
            if clk is not None:
                guard = self.solve_guard_s if self.solve_guard_s is not None else 0.6 * Ts / max(1.0, clk.rate)
            info = await self.host.build(self.method, self.scenario, self.seed, self.max_evals, guard, self.overrides)
            log.info("planner %s (%s executor): seed %d, %s (%s)", self.method, self.host.kind, self.seed,
                     info, "lockstep" if clk is None else f"sim rate {clk.rate:.2f}")
        by_sysid = {lk.sysid: lk for lk in self.links if lk.sysid is not None}
        uavs = self.fleet.predict(t_plan, active, roll_at=lambda sid, tt: by_sysid[sid].roll_at(tt),
                                  identified=self.identify)
        if not uavs:
            return False
        if self.identify:
            uavs = self.fleet.identify(t_plan, uavs)
        uavs += self._obstacles(t_plan)
        if self._pending_weights is not None:
            w, self._pending_weights = self._pending_weights, None
            try:
                log.info("cost weights now %s", await self.host.set_weights(w))
            except Exception:  # noqa: BLE001 - e.g. a planner without weights
                log.exception("could not change the cost weights")
        while self._pending_cues:  # each dated back by its age in sim time (lockstep: the clock was held)
            c = self._pending_cues.pop(0)
            age = 0.0 if clk is None else max(0.0, time.monotonic() - c.received_mono) * clk.rate  # Cue's doc
            try:
                what = await self.host.cue(c.x_m, c.y_m, c.radius_m, t_plan - age)
            except Exception as exc:  # noqa: BLE001 - a cue must not stop the decisions
                log.exception("cue %s not applied", c)
                what = f"failed: {exc}"
            self.cue_rows.append({**c.as_dict(), "t_s": round(float(t_plan), 3), "age_s": round(age, 3), "search": what})
            log.warning("cue (%.0f, %.0f) m, radius %.0f m from %s at t=%.2f s (%.1f s old): %s", c.x_m, c.y_m, c.radius_m, c.source, t_plan, age, what)
        if self.first_decision_t is None:
            self.first_decision_t = t_plan
            self.end_t = t_plan + self.duration_s
            log.info("first decision at t=%.2f s: the run ends at t=%.2f s (--duration %.1f s)",
                     t_plan, self.end_t, self.duration_s)
        fixes = self.fleet.drain_fixes()
        t0 = time.perf_counter()
        try:
            decision, solve_inner = await self.host.decide(t_plan, uavs, fixes)
        except Exception:  # noqa: BLE001 - a failed decision must not stop the links
            log.exception("planner.decide failed at t=%.2f", t_plan)
            self.skipped_decisions += 1
            return False
        solve = time.perf_counter() - t0  # as the loop sees it (includes the hand-off)
        if self.paused:
            # A pause that arrived while this decision was computed: paused means held,
            # so its plan is not applied (the links hold the roll of the pause instant).
            self.discarded_while_paused += 1
            log.info("decision at t=%.2f discarded: planning was paused meanwhile", t_plan)
            self.fleet.drain_fixes()
            return False
        self.decision_s.append(solve)
        self.solve_inner_s.append(solve_inner)
        self.decisions.append(decision)
        if self.identify:
            self.fleet.roll_id.on_decision(decision)
            if isinstance(decision.info, dict):
                decision.info["roll_model"] = self.fleet.roll_id.summary()
        row = DecisionRow(
            t_s=round(float(t_plan), 3),
            nfev=int(decision.nfev), cost=float(decision.cost) if math.isfinite(decision.cost) else None,
            n_fixes=len(fixes), sysids=list(decision.sysids),
            roll_cmd_deg=[round(math.degrees(float(r)), 2) for r in decision.roll_cmd],
            stop=str(decision.info.get("stop_reason", "")) if isinstance(decision.info, dict) else "",
        )
        cpu = decision.info.get("solve_cpu_s") if isinstance(decision.info, dict) else None
        timing = DecisionWallRow(t_s=row["t_s"], solve_ms=round(1000 * solve, 2),
                                 solve_inner_ms=round(1000 * solve_inner, 2),
                                 solve_cpu_ms=round(1000 * float(cpu), 2) if cpu is not None else -1.0)
        if clk is None:  # lockstep
            self.decision_rows.append(row)  # nothing wall-clock in it: two runs compare equal
            self.decision_wall_rows.append(timing)
        else:
            t = clk.now(time.monotonic())
            self.decision_rows.append(TimedDecisionRow(**row, t_done_s=round(float(t), 3),
                                                       solve_ms=timing["solve_ms"]))
        plan = np.asarray(decision.plan, dtype=float).reshape(len(decision.sysids), -1)
        roi = decision.gimbal_roi  # None: no gimbal to point (a nadir fleet), nothing sent
        for i, sysid in enumerate(decision.sysids):
            lk = by_sysid.get(sysid)
            if lk is not None and lk.plannable:
                lk.set_plan(t_plan, Ts, plan[i])
                aim = getattr(lk, "gimbal", None)  # gcs_planner.link.gimbal.GimbalAim
                if roi is not None and aim is not None:
                    aim.point(int(sysid), roi[i], t_plan)
                if clk is not None:  # lockstep: the pacer streams the span's setpoints
                    roll = lk.current_roll()
                    if roll is not None:
                        lk.send_setpoint(roll)
        if self.first_decision_mono is None:
            self.first_decision_mono = self.marks["first_decision_applied"] = time.monotonic()
            self.first_decision_cpu_s = time.process_time()
            self.marks["first_decision_start"] = time.monotonic() - solve
        if clk is None:
            self._on_decision(decision, uavs, fixes)
            return True
        # a decision that overran one or more sample times
        t_after = clk.now(time.monotonic())
        if t_after >= next_t + Ts:
            missed = int((t_after - next_t) // Ts)
            self.skipped_decisions += missed
            log.warning("decision at t=%.2f took %.0f ms (%.0f ms in the worker, %.2f s sim, "
                        "%d evals, %d fixes): %d sample(s) skipped", t_plan, 1000 * solve,
                        1000 * solve_inner, solve * clk.rate, decision.nfev, len(fixes), missed)
        self._on_decision(decision, uavs, fixes)
        return True
