"""Decision timing of the ground station: when to decide, for which instant, and what to apply.

Decisions are scheduled on the fleet's sim clock (see :mod:`gcs_planner.fleet.known_fleet`) every sample
time Ts, the first one as soon as a vehicle is engaged and a target fix has arrived (or one
sample after the engagement without any; the vehicles loiter on their own until then, and
every second of that costs tracking). Decision latency is compensated: the UAV states are
predicted to ``t + latency`` (latency = median of the last solve times times the sim rate,
capped at 0.7 Ts), the planner decides for that instant, and its first roll is streamed at
once. After an overrun the next decision stays on the grid the first decision set. The
planner is built at the first decision, when the sim rate is known, so its wall-clock solve
guard is ``0.6 * Ts / speedup`` unless ``solve_guard_s`` overrides it.

Duration: the run ends ``duration_s`` of sim time after the first decision (:attr:`end_t`).

Lockstep (:meth:`DecisionLoop.run_lockstep`, ``gcs-planner --lockstep``, protocol in
:mod:`protocol.lockstep`): the ground station paces the simulator. Decision k is at sim time
t_k = k Ts (N_k = round(t_k * physics_rate_hz) ticks). The scheduler waits for the ACKs of
N_k from every live link (a link whose ACK does not come within ``ack_timeout_s`` wall
seconds is skipped for that step, counted in ``ack_timeouts``; a lost link is not waited
for), so it has everything the vehicles sent up to t_k; the fleet clock then reads t_k
(:meth:`gcs_planner.fleet.known_fleet.KnownFleet.set_lockstep_now`), silence is checked in sim time, and the
decision is made for t_k with the solve guard off (evaluations only: deterministic). The span
to t_{k+1} is then released in sub-steps at the setpoint rate (10 Hz of sim time): at each,
every ACTIVE vehicle gets the plan's roll for that instant and every link a HEARTBEAT and the
release of the sub-step's end (the last one N_{k+1}). The first decision is at the first t_k where a vehicle is ACTIVE and
a fix has arrived, or one span later without any (the vehicles loiter on their own
meanwhile). Before a step, vehicles still being brought up are waited for (while their
requests keep being answered, the clock stays held: the bring-up is at a fixed sim time);
a bring-up that needs sim time to pass (an impaired uplink delays the requests in sim time)
stalls for ``bringup_stall_s`` wall and the span is released. Decision rows then hold no
wall-clock value (the solve times go to ``decision_wall_rows``), so two runs compare equal.

Commands (:meth:`DecisionLoop.pause` etc.): paused means held, whenever the pause
arrives: each link holds the roll commanded at that instant, and a decision that was being
computed meanwhile is discarded (counted in ``discarded_while_paused``). A method change
rebuilds the planner at the next decision; new cost weights apply from the next decision.
"""

from __future__ import annotations

import asyncio
import logging
import math
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.bringup import LinkState, lockstep_refusal
from uavworld.map import CityMap

__all__ = ["DecisionLoop"]

log = logging.getLogger(__name__)


class DecisionLoop:
    """The planner loop (:meth:`run`, the ``planner.tick`` task) and its record of decisions.

    Args:
        scenario: the map (planner input).
        fleet: the fleet state (its clock schedules decisions).
        links: the vehicle links (objects with ``sysid``, ``state``, ``plannable``,
            ``set_plan``, ``roll_at``, ``current_roll``, ``send_setpoint``, ``hold``).
        host: the planner host (:class:`gcs_planner.planner_worker.PlannerWorker`).
        method: planner method at start.
        seed, max_evals, solve_guard_s: planner settings.
        duration_s: sim seconds to fly from the first decision.
        obstacles: ``obstacles(t_plan)`` -> extra obstacle rows for a decision.
        alive: ``alive()`` -> system ids whose link is up (their clocks schedule decisions).
        on_decision: called with (decision, uavs, fixes) after each applied decision.
    """

    def __init__(self, scenario: CityMap, fleet: KnownFleet, links: Sequence[Any], host: Any, *, method: str,
                 seed: int, max_evals: int | None, solve_guard_s: float | None, duration_s: float,
                 obstacles: Callable[[float], list[UavObs]], alive: Callable[[], set[int]],
                 on_decision: Callable[[Decision, list[UavObs], list[TargetFix]], None]) -> None:
        self.scenario = scenario
        self.sample_time_s = scenario.timing.sample_time_s
        self.fleet = fleet
        self.links = links
        self.host = host
        self.method = method
        self.method_at_start = method
        self.seed = seed
        self.max_evals = max_evals
        self.solve_guard_s = solve_guard_s
        self.duration_s = duration_s
        self._obstacles = obstacles
        self._alive = alive
        self._on_decision = on_decision
        self.paused = False
        self._pending_weights: dict[str, float] | None = None
        # the record
        self.decision_s: list[float] = []
        self.solve_inner_s: list[float] = []
        self.decisions: list[Decision] = []
        self.decision_rows: list[dict[str, Any]] = []
        self.skipped_decisions = 0
        self.discarded_while_paused = 0
        self.first_decision_t: float | None = None
        #: sim time the run ends: the first decision's time + duration (None until then)
        self.end_t: float | None = None
        # lockstep
        self.lockstep = False
        self.decision_wall_rows: list[dict[str, Any]] = []  # lockstep: the wall-clock side
        self.ack_timeouts = 0
        self.lockstep_steps = 0
        #: lockstep: why the run cannot go on (a refused handshake), None otherwise
        self.lockstep_error: str | None = None

    # ------------------------------------------------------------------ commands

    def pause(self) -> None:
        """Hold every vehicle at the roll commanded now, until :meth:`resume`."""
        self.paused = True
        for lk in self.links:
            lk.hold()

    def resume(self) -> None:
        self.paused = False

    def set_method(self, method: str) -> None:
        """Plan with ``method`` from the next decision (a fresh planner and target estimate)."""
        if method != self.method:
            self.method = method
            self.host.built = False

    def set_weights(self, weights: dict[str, float]) -> None:
        """Cost weights (w1, w2, w3) to apply from the next decision on."""
        self._pending_weights = {**(self._pending_weights or {}), **weights}

    # ------------------------------------------------------------------ the loop

    async def run(self) -> None:
        Ts = self.sample_time_s
        next_t: float | None = None
        engaged_t: float | None = None  # sim time the first vehicle was seen plannable
        try:
            warm = await self.host.warm_up(self.method, self.scenario, self.max_evals)
            log.info("planner %s warmed up in %.2f s", self.method, warm)
        except Exception:  # noqa: BLE001 - the real decisions will report the problem
            log.exception("planner warm-up failed")
        while True:
            clk = self.fleet.reference_clock(self._alive())
            if clk is None:
                await asyncio.sleep(0.02)
                continue
            wall = time.monotonic()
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

    async def _decide_once(self, t_plan: float, next_t: float, clk: Any) -> bool:
        """Decide for ``t_plan`` and apply the plan; False when no decision was applied."""
        Ts = self.sample_time_s
        active = sorted(lk.sysid for lk in self.links if lk.plannable)
        if self.paused or not active:
            if self.paused:
                self.fleet.drain_fixes()  # stale by the time planning resumes
            return False
        if not self.host.built:
            if self.lockstep:
                guard = None  # evaluations only: the same decisions at any pace
            else:
                guard = self.solve_guard_s if self.solve_guard_s is not None else 0.6 * Ts / max(1.0, clk.rate)
            info = await self.host.build(self.method, self.scenario, self.seed, self.max_evals, guard)
            log.info("planner %s (%s executor): seed %d, %s (%s)", self.method, self.host.kind, self.seed,
                     info, "lockstep" if self.lockstep else f"sim rate {clk.rate:.2f}")
        by_sysid = {lk.sysid: lk for lk in self.links}
        uavs = self.fleet.predict(t_plan, active, roll_at=lambda sid, tt: by_sysid[sid].roll_at(tt))
        if not uavs:
            return False
        uavs += self._obstacles(t_plan)
        if self._pending_weights is not None:
            w, self._pending_weights = self._pending_weights, None
            try:
                log.info("cost weights now %s", await self.host.set_weights(w))
            except Exception:  # noqa: BLE001 - e.g. a planner without weights
                log.exception("could not change the cost weights")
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
        row = {
            "t_s": round(float(t_plan), 3),
            "nfev": int(decision.nfev), "cost": float(decision.cost) if math.isfinite(decision.cost) else None,
            "n_fixes": len(fixes), "sysids": list(decision.sysids),
            "roll_cmd_deg": [round(math.degrees(float(r)), 2) for r in decision.roll_cmd],
            "stop": str(decision.info.get("stop_reason", "")) if isinstance(decision.info, dict) else "",
        }
        timing = {"t_s": row["t_s"], "solve_ms": round(1000 * solve, 2), "solve_inner_ms": round(1000 * solve_inner, 2)}
        if self.lockstep:
            self.decision_rows.append(row)  # nothing wall-clock in it: two runs compare equal
            self.decision_wall_rows.append(timing)
        else:
            t = clk.now(time.monotonic())
            self.decision_rows.append({**row, "t_done_s": round(float(t), 3), "solve_ms": timing["solve_ms"]})
        plan = np.asarray(decision.plan, dtype=float).reshape(len(decision.sysids), -1)
        for i, sysid in enumerate(decision.sysids):
            lk = by_sysid.get(sysid)
            if lk is not None and lk.plannable:
                lk.set_plan(t_plan, Ts, plan[i])
                if not self.lockstep:  # lockstep: the loop streams the span's setpoints
                    roll = lk.current_roll()
                    if roll is not None:
                        lk.send_setpoint(roll)
        if self.lockstep:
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

    # ------------------------------------------------------------------ lockstep

    async def run_lockstep(self, physics_rate_hz: float, *, ack_timeout_s: float = 10.0,
                           handshake_timeout_s: float = 10.0, bringup_stall_s: float = 2.0,
                           setpoint_hz: float = 10.0) -> None:
        """The lockstep decision loop (see the module doc); returns at the end of the run.

        Between decisions the span is released in ``round(Ts * setpoint_hz)`` sub-steps, each
        after the vehicles got the plan's roll for its instant: setpoints at the same sim-time
        rate as the free-running stream (10 Hz by default), so a lossy uplink costs a tenth of
        a span per lost setpoint.

        Sets :attr:`lockstep_error` and returns when a vehicle refused the handshake.
        """
        self.lockstep = True
        Ts = self.sample_time_s
        substeps = max(1, int(round(Ts * setpoint_hz)))
        try:
            warm = await self.host.warm_up(self.method, self.scenario, self.max_evals)
            log.info("planner %s warmed up in %.2f s", self.method, warm)
        except Exception:  # noqa: BLE001 - the real decisions will report the problem
            log.exception("planner warm-up failed")
        if not await self._await_handshakes(handshake_timeout_s):
            return
        # A simulator already past t = 0 (a ground station restarted against a held world)
        # answered the handshake with the ticks it reached: start on the first grid point there.
        reached = max((lk.acked_ticks for lk in self._lockstep_live()), default=0)
        k = max(0, math.ceil(reached / (Ts * physics_rate_hz) - 1e-9))
        if k:
            log.warning("lockstep: the simulator is at tick %d already: the first step is t=%.2f s", reached, k * Ts)
        plannable_since: int | None = None
        while True:
            t_k = k * Ts
            n_k = int(round(t_k * physics_rate_hz))
            for lk in self._lockstep_live():
                if lk.released_ticks < n_k:  # the first step of a world already under way
                    lk.send_release(n_k, k)
            await self._await_acks(n_k, ack_timeout_s)
            self.fleet.set_lockstep_now(n_k / physics_rate_hz)
            for lk in self.links:
                lk.check_silence()
            await self._await_bringup(bringup_stall_s)
            if self.end_t is not None and t_k >= self.end_t - 1e-9:
                log.info("lockstep: the run ends at t=%.2f s (%d steps)", t_k, k)
                return
            if any(lk.plannable for lk in self.links):
                plannable_since = k if plannable_since is None else plannable_since
            else:
                plannable_since = None
            if self.first_decision_t is not None or (
                    plannable_since is not None and (self.fleet.has_fixes or k > plannable_since)):
                await self._decide_once(t_k, t_k + Ts, None)
            # The span to the next decision in sub-steps at the setpoint rate (as the free-running
            # stream): at each, every vehicle gets the plan's roll for that instant, then the
            # release of the sub-step (a lost setpoint costs one sub-step, not the whole span).
            n_next = int(round((k + 1) * Ts * physics_rate_hz))
            bounds = sorted({int(round((t_k + j * Ts / substeps) * physics_rate_hz)) for j in range(1, substeps)}
                            - {n_k, n_next}) + [n_next]
            for n_rel in bounds:
                for lk in self.links:
                    if lk.plannable:
                        roll = lk.current_roll()
                        if roll is not None:
                            lk.send_setpoint(roll)
                for lk in self.links:
                    if lk.sysid is not None and lk.lockstep_status == "accepted":
                        lk.send_release(n_rel, k + 1 if n_rel == n_next else k)
                if n_rel != n_next:
                    await self._await_acks(n_rel, ack_timeout_s)
                    self.fleet.set_lockstep_now(n_rel / physics_rate_hz)
                    for lk in self.links:
                        lk.check_silence()
            self.lockstep_steps += 1
            k += 1

    def _lockstep_live(self) -> list[Any]:
        return [lk for lk in self.links if lk.sysid is not None and lk.lockstep_status == "accepted"
                and lk.state is not LinkState.LOST]

    async def _await_handshakes(self, timeout_s: float) -> bool:
        """Wait until every link is identified and handshaken (at most ``timeout_s`` wall for
        the stragglers once one answered); False (and :attr:`lockstep_error`) on a refusal."""
        loop = asyncio.get_running_loop()
        deadline: float | None = None
        while True:
            for lk in self.links:
                why = lockstep_refusal(lk)
                if why is not None:
                    self.lockstep_error = why
                    return False
            done = [lk for lk in self.links if lk.lockstep_status == "accepted"]
            if len(done) == len(self.links):
                return True
            if done:
                deadline = deadline or loop.time() + timeout_s
                if loop.time() > deadline:
                    log.warning("lockstep: going on without %s (no handshake within %.0f s)",
                                [lk.url for lk in self.links if lk.lockstep_status != "accepted"], timeout_s)
                    return True
            await asyncio.sleep(0.01)

    #: wall seconds a link that missed its last ACK is waited for once the others answered
    STRAGGLER_GRACE_S = 0.2

    async def _await_acks(self, ticks: int, timeout_s: float) -> None:
        """Wait for the ACKs of ``ticks``: ``timeout_s`` for a link that answered last time;
        a link that missed its previous ACK (silent: in an outage, or gone) only until the
        others have answered plus :attr:`STRAGGLER_GRACE_S`, so an outage costs the run one
        timeout, not one per sub-step, until the vehicle is declared lost."""
        live = self._lockstep_live()
        fresh = [lk for lk in live if not lk.missed_last_ack]
        stale = [lk for lk in live if lk.missed_last_ack]
        oks = dict(zip(fresh, await asyncio.gather(*(lk.wait_acked(ticks, timeout_s) for lk in fresh)),
                       strict=True))
        if stale:
            grace = self.STRAGGLER_GRACE_S if fresh else timeout_s
            oks.update(zip(stale, await asyncio.gather(*(lk.wait_acked(ticks, grace) for lk in stale)),
                           strict=True))
        for lk, ok in oks.items():
            lk.missed_last_ack = not ok
            if not ok:
                lk.ack_timeouts += 1
                self.ack_timeouts += 1
                if lk.ack_timeouts <= 3 or lk.ack_timeouts % 50 == 0:
                    log.warning("lockstep: %s did not acknowledge tick %d (%d missed so far): skipped",
                                lk.name, ticks, lk.ack_timeouts)

    async def _await_bringup(self, stall_s: float) -> None:
        """Hold the clock while identified vehicles are being brought up and answering."""
        def pending() -> list[Any]:
            return [lk for lk in self._lockstep_live() if lk.state is not LinkState.ACTIVE
                    and lk.state is not LinkState.PILOT]
        loop = asyncio.get_running_loop()
        answers = -1
        last_progress = loop.time()
        while pending():
            now_answers = sum(lk.requests.answers for lk in pending())
            if now_answers != answers:
                answers, last_progress = now_answers, loop.time()
            elif loop.time() - last_progress > stall_s:
                return  # its requests wait for sim time: release the span
            await asyncio.sleep(0.005)
