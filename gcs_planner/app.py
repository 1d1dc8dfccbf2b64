"""Composition root of the live ground station: one asyncio TaskGroup of named tasks.

Wiring only; each concept is its own module:

- :mod:`gcs_planner.link.vehicle_link` (with the rest of :mod:`gcs_planner.link`): one
  ``link[<url>]`` task per vehicle (heartbeat / setpoint / watchdog / bring-up sub-tasks);
  links are async context managers (their sockets) entered before the TaskGroup starts and
  closed after its tasks are done;
- :mod:`gcs_planner.fleet.known_fleet` (with :mod:`gcs_planner.fleet`): what is known of each vehicle;
  :mod:`gcs_planner.fleet.obstacles`: piloted and lost vehicles as obstacle rows;
- :mod:`gcs_planner.decision_loop`: the ``planner.tick`` task (decision timing, pause, commands),
  paced in lockstep by :mod:`gcs_planner.link.lockstep`;
- :mod:`gcs_planner.planner_worker`: the planner off the event loop (a spawned worker process by
  default, ``--planner-executor thread`` for a worker thread), so heartbeats and setpoints
  keep flowing whatever a decision costs (the summary records each link's largest gap
  between two setpoints as evidence);
- :mod:`gcs_planner.adapters.observers`: Rerun / MQTT behind one :class:`~gcs_planner.adapters.
  observers.Observer` protocol (async context managers too, entered like the links);
- ``router[<url>]`` per ``--out`` (:mod:`gcs_planner.link.router`), ``run.stop`` (duration / idle guard).

Lockstep (``--lockstep``): the ground station paces the simulator; a vehicle that refuses the handshake
ends the run (:attr:`GroundStation.error`, the CLI exits 2). Without it, a simulator held in lockstep
(its HELD_TEXT STATUSTEXT, no sim progress for ``min(idle_exit_s, 10)`` wall seconds) ends the run
the same way, with the hint to run with ``--lockstep``.

Duration. ``duration_s`` (``--duration``) counts from the first decision: the run ends at the sim
time of the first decision + ``duration_s`` (a planner started after the vehicles booted still
flies the whole duration; before the first decision the vehicles loiter on their own).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Coroutine
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.adapters.observers import Observers
from gcs_planner.contract import Decision, UavObs
from gcs_planner.cue import CueDesk, CueIntake
from gcs_planner.decision_loop import DecisionLoop
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.obstacles import ObstacleConfig, ObstacleModel
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.fallback import hand_back_fleet
from gcs_planner.link.lockstep import HeldSimulatorWatch, LockstepPacer
from gcs_planner.link.router import Router
from gcs_planner.link.state import LinkState
from gcs_planner.link.summary_rows import vehicle_row
from gcs_planner.link.tlog import TlogWriter
from gcs_planner.link.vehicle_link import VehicleLink
from gcs_planner.planner_worker import PlannerWorker
from gcs_planner.summary import (
    LinkEvent,
    RunSummary,
    VehicleSummary,
    build_summary,
    final_events,
    run_span_s,
    startup_marks_s,
    write_summary,
)
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import signing_key
from uavworld.map import CityMap, load_map

__all__ = ["AppConfig", "GroundStation"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AppConfig:
    """Everything the CLI decides (the flags of :mod:`gcs_planner.__main__`, same names and units).

    ``obstacles`` are the piloted and lost vehicles' settings (:class:`ObstacleConfig`), ``link`` the link
    tuning (its ``lockstep`` is set from ``lockstep``); in lockstep, ``bringup_stall_s`` is the wall time
    without an answer after which a bring-up is taken to need sim time (an impaired uplink) and a span
    is released (long enough for a loaded machine). ``roll_id``: identify each vehicle's roll response
    online and fly it (:mod:`gcs_planner.fleet.roll_tracker`). ``cue``: ``--cue X,Y,R``, an operator's
    cue for the first decision (:mod:`gcs_planner.cue`). ``overrides``: ``--set KEY=VALUE`` pairs of
    the planner's config (:mod:`gcs_planner.planning.config_overrides`).
    """

    scenario: str
    vehicles: tuple[str, ...]
    method: str = "cro"
    duration_s: float | None = None
    seed: int = 0
    sim_seed: int | None = None
    out: tuple[str, ...] = ()
    signing_key: str | None = None
    summary_path: str | None = None
    tlog_path: str | None = None
    rerun_sinks: tuple[str, ...] = ()
    recording_id: str | None = None
    mqtt_url: str | None = None
    fleet_id: str = "cotrack"
    max_evals: int | None = None
    solve_guard_s: float | None = None
    idle_exit_s: float = 10.0
    planner_executor: str = "process"
    timeout_s: float | None = None
    silence_s: float = 2.5
    obstacles: ObstacleConfig = dataclasses.field(default_factory=ObstacleConfig)
    link: LinkConfig = dataclasses.field(default_factory=LinkConfig)
    lockstep: bool = False
    ack_timeout_s: float = 10.0
    bringup_stall_s: float = 2.0
    roll_id: bool = True
    cue: tuple[float, float, float] | None = None
    overrides: tuple[tuple[str, str], ...] = ()


class GroundStation:
    """The wired-up ground station; :meth:`run` is the whole program.

    Args:
        cfg: the configuration.
        scenario: already loaded scenario (None: load ``cfg.scenario``).
        host: the planner worker, already warming up (``gcs-planner`` starts it first); None: made here.
        started_mono: ``time.monotonic()`` of the process's start, origin of ``startup_wall_s`` (None: now).
    """

    def __init__(self, cfg: AppConfig, scenario: CityMap | None = None, *, host: PlannerWorker | None = None,
                 started_mono: float | None = None) -> None:
        self.started_mono = time.monotonic() if started_mono is None else started_mono
        #: start-up steps of the caller (``time.monotonic()``), with the loop's and the worker's in the summary
        self.startup_marks: dict[str, float] = {}
        self.cfg = cfg
        self.scenario = scenario or load_map(cfg.scenario)
        sc = self.scenario
        self.origin = GeoOrigin(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
        self.sample_time_s = sc.timing.sample_time_s
        self.duration_s = cfg.duration_s if cfg.duration_s is not None else sc.timing.duration_s
        # No wind from the map: the ground station learns it from the vehicles' WIND messages.
        self.fleet = KnownFleet(self.origin, self.sample_time_s, cfg.silence_s)
        self.fleet.sensor = sc.sensor  # the map's camera: pointable or nadir, until a vehicle tells its own
        key = signing_key(cfg.signing_key) if cfg.signing_key else None
        self.tlog = TlogWriter(cfg.tlog_path) if cfg.tlog_path else None
        self.cues = CueIntake(CueDesk(sc, self.origin), now=self._now_sim, deliver=lambda c: self.decision_loop.cue(c),
                              announce=self._announce_cue)
        self.routers = [Router(u, self._resolve, on_roi=self.cues.on_roi, key=key) for u in cfg.out]
        # A vehicle without a camera component is planned with the map's nominal camera.
        link_cfg = dataclasses.replace(cfg.link, lockstep=cfg.lockstep, no_camera_tan_fov=sc.sensor.tan_fov)
        self.observers = Observers()
        self.links = [
            VehicleLink(url, self.fleet, key=key, config=link_cfg, link_id=i,
                        on_frame=self._on_frame if self.tlog else None,
                        on_vehicle_frame=self._on_vehicle_frame if self.routers else None,
                        on_event=self._on_event, on_fix=self.observers.fix)
            for i, url in enumerate(cfg.vehicles)
        ]
        self.events: list[LinkEvent] = []
        self.host = host if host is not None else PlannerWorker(cfg.planner_executor)
        self.obstacle_model = ObstacleModel(cfg.obstacles, self.fleet, self.sample_time_s)
        self.decision_loop = DecisionLoop(
            self.scenario, self.fleet, self.links, self.host, method=cfg.method, seed=cfg.seed,
            max_evals=cfg.max_evals, solve_guard_s=cfg.solve_guard_s, duration_s=self.duration_s,
            obstacles=self._obstacles, alive=self.alive, on_decision=self.observers.decision,
            identify=cfg.roll_id, overrides=cfg.overrides)
        self.pacer = LockstepPacer(
            self.links, self.fleet, physics_rate_hz=sc.timing.physics_rate_hz, sample_time_s=self.sample_time_s,
            ack_timeout_s=cfg.ack_timeout_s, handshake_timeout_s=link_cfg.handshake_timeout_s,
            bringup_stall_s=cfg.bringup_stall_s, setpoint_hz=link_cfg.setpoint_hz) if cfg.lockstep else None
        self._held_watch = None if cfg.lockstep else HeldSimulatorWatch(self.links, self.fleet, time.monotonic())
        self._t_start_wall = time.monotonic()
        self._last_t: float | None = None
        self._ever_heard = False
        self._was_lost: set[int] = set()
        self.exit_reason = ""
        self.never_heard = False  # the run ended without a single vehicle heard (exit non-zero)
        #: a lockstep mismatch that ended the run (refused handshake, or a held simulator
        #: facing a ground station without --lockstep): the CLI prints it and exits 2
        self.error: str | None = None
        self.commands: list[dict[str, Any]] = []
        self.summary: RunSummary | None = None
        if cfg.cue is not None:  # checked by the CLI; a refusal here is in the summary's cues
            self.cue("--cue", x=cfg.cue[0], y=cfg.cue[1], radius_m=cfg.cue[2])

    def prepare(self) -> float:
        """Start the planner worker and warm it up (blocking; else the first decision waits for it)."""
        c = self.cfg
        self.host.start_warm_up(c.method, self.scenario, c.seed, c.max_evals, c.overrides)
        return self.host.warm_up_blocking(c.method, self.scenario, c.max_evals, overrides=c.overrides)

    # ------------------------------------------------------------------ views of the decision loop

    @property
    def method(self) -> str:
        """The planner method of the next decision."""
        return self.decision_loop.method

    @property
    def paused(self) -> bool:
        """True while planning is paused (every vehicle holds its roll)."""
        return self.decision_loop.paused

    @property
    def end_t(self) -> float | None:
        """Sim time the run ends (first decision + duration), None before the first decision."""
        return self.decision_loop.end_t

    @property
    def decisions(self) -> list[Decision]:
        """The decisions applied so far."""
        return self.decision_loop.decisions

    def alive(self) -> set[int]:
        """System ids of the vehicles whose link is up (identified, not lost)."""
        return {lk.sysid for lk in self.links
                if lk.sysid is not None and lk.state is not LinkState.LOST and lk.state is not LinkState.CONNECTING}

    # ------------------------------------------------------------------ callbacks

    def handle_command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        """A validated remote command (MQTT): pause / resume / method / weights (:meth:`DecisionLoop.command`), cue."""
        t = self._now_sim()
        self.commands.append({"t_s": t, **cmd})
        if cmd["cmd"] == "cue":
            return self.cue("MQTT", **{k: v for k, v in cmd.items() if k in ("x", "y", "lat", "lon", "radius_m")})
        result = self.decision_loop.command(cmd)
        log.warning("command %s -> %s", cmd, result)
        self.observers.event(LinkEvent("command", 0, t, time.monotonic() - self._t_start_wall, str(cmd)))
        return result

    def cue(self, source: str, **where: Any) -> dict[str, Any]:
        """An operator's cue (:meth:`gcs_planner.cue.CueIntake.offer`: ``x``/``y`` or ``lat``/``lon``, ``radius_m``)."""
        return self.cues.offer(source, **where)

    def _announce_cue(self, t: float | None, text: str) -> None:
        self.observers.event(LinkEvent("cue", 0, t, time.monotonic() - self._t_start_wall, text))

    def _resolve(self, target: int) -> list[VehicleLink]:
        if target == 0:
            return [lk for lk in self.links if lk.sysid is not None]
        return [lk for lk in self.links if lk.sysid == target]

    def _on_frame(self, raw: bytes, sent: bool) -> None:
        assert self.tlog is not None
        self.tlog.write(raw)

    def _on_vehicle_frame(self, raw: bytes, src: int) -> None:
        for r in self.routers:
            r.from_vehicle(raw, src)

    def _now_sim(self) -> float | None:
        return self.fleet.now(time.monotonic())

    def _on_event(self, kind: str, link: VehicleLink, detail: str) -> None:
        sysid = link.sysid if link.sysid is not None else -1
        t, wall = self._now_sim(), time.monotonic()
        if kind == "engaged":
            self.decision_loop.marks.setdefault("first_engaged", wall)
            if sysid not in self._was_lost:
                return
            self._was_lost.discard(sysid)
        elif kind == "lost":
            self._was_lost.add(sysid)
        elif kind not in ("pilot", "handed_back", "bringup_failed", "waiting_airborne"):
            return
        ev = LinkEvent("regained" if kind == "engaged" else kind, sysid, t, wall - self._t_start_wall, detail)
        self.events.append(ev)
        if kind not in ("bringup_failed", "waiting_airborne"):  # the link said those already
            log.warning("vehicle %d %s at t=%s %s", sysid, ev.kind, f"{t:.1f}" if t is not None else "?", detail)
        self.observers.event(ev)

    def _obstacles(self, t_plan: float) -> list[UavObs]:
        """Obstacle rows for a decision at ``t_plan`` (:meth:`gcs_planner.fleet.obstacles.ObstacleModel.obstacles`)."""
        # A vehicle flying but not (yet) ours (a pilot took it, or it is being brought up, e.g.
        # climbing in TAKEOFF after a restart) is avoided as one flying straight.
        piloted = [lk.sysid for lk in self.links if lk.sysid is not None and (
            lk.state is LinkState.PILOT or (lk.state in (LinkState.CONFIGURING, LinkState.ENGAGING)
                                            and lk.flying_unplanned))]
        lost = [lk.sysid for lk in self.links if lk.sysid is not None and lk.state is LinkState.LOST]
        return self.obstacle_model.obstacles(t_plan, piloted, lost)

    # ------------------------------------------------------------------ lifecycle

    async def _stop_guard(self) -> None:
        """Return when the run is over (sets ``exit_reason``).

        - ``duration reached``: the fleet clock reached :attr:`end_t` (sim time of the first
          decision + ``duration_s``: a planner started late still flies the whole duration);
        - ``no vehicle heard for N s``: the fleet went silent for ``idle_exit_s`` wall seconds,
          or no vehicle answered at all within ``idle_exit_s`` of the planner being warm (then
          :attr:`never_heard` is set and the CLI exits non-zero; meanwhile the URLs waited for
          are logged every few seconds);
        - ``timeout``: ``timeout_s`` wall seconds whatever happens;
        - a lockstep mismatch (:attr:`error` set): a refused handshake, or a held simulator.
        """
        next_waiting_log = self._t_start_wall + min(2.0, self.cfg.idle_exit_s / 2)
        while True:
            await asyncio.sleep(0.05)
            wall = time.monotonic()
            if self.cfg.timeout_s is not None and wall - self._t_start_wall > self.cfg.timeout_s:
                self.exit_reason = f"timeout ({self.cfg.timeout_s:.0f} s wall)"
                return
            if self.pacer is not None and self.pacer.error is not None:
                self.error = self.pacer.error
                self.exit_reason = "lockstep handshake refused"
                return
            failed = [lk.bringup_error for lk in self.links if lk.bringup_error]
            if failed and len(failed) == len(self.links):
                self.error = "; ".join(failed)
                self.exit_reason = "no vehicle could be brought up"
                return
            if self._held_watch is not None and self._held_watch.held(wall, min(self.cfg.idle_exit_s, 10.0)):
                self.error = "the simulator is in lockstep: run gcs-planner with --lockstep"
                self.exit_reason = "simulator held in lockstep"
                return
            t = self.fleet.now(wall, self.alive() or None)
            if t is not None:
                self._last_t = t if self._last_t is None else max(self._last_t, t)
                self._ever_heard = True
            if self._last_t is not None and self.end_t is not None and self._last_t >= self.end_t:
                self.exit_reason = "duration reached"
                return
            if self._ever_heard:
                last_rx = max((tr.last_rx_wall for tr in self.fleet.tracks.values()), default=-math.inf)
                if wall - last_rx > self.cfg.idle_exit_s:
                    self.exit_reason = f"no vehicle heard for {self.cfg.idle_exit_s:.0f} s"
                    return
            else:
                # counted from the planner's warm-up's end (a cold one compiles for a while)
                waited = wall - max(self._t_start_wall, self.decision_loop.marks.get("warm_up_awaited", wall))
                if waited > self.cfg.idle_exit_s:
                    self.never_heard = True
                    self.exit_reason = (f"no vehicle heard for {self.cfg.idle_exit_s:.0f} s "
                                        f"(none ever answered at {', '.join(self.cfg.vehicles)})")
                    log.error("%s", self.exit_reason)
                    return
                if wall >= next_waiting_log:
                    log.warning("waiting for vehicles at %s: none heard after %.0f s (exit after %.0f s)",
                                ", ".join(self.cfg.vehicles), waited, self.cfg.idle_exit_s)
                    next_waiting_log = wall + 5.0

    def _decision_task(self) -> Coroutine[Any, Any, None]:
        if self.pacer is None:
            return self.decision_loop.run()
        return self.decision_loop.run_lockstep(self.pacer)

    async def run(self) -> RunSummary:
        """Run until the duration (sim time) is reached, the fleet is silent, or cancelled."""
        self._t_start_wall = self.startup_marks["event_loop"] = time.monotonic()
        try:
            try:
                # The links' sockets and the observers' connections outlive the tasks using them.
                async with contextlib.AsyncExitStack() as stack:
                    for lk in self.links:
                        await stack.enter_async_context(lk)
                    for ob in self.observers:
                        await stack.enter_async_context(ob)
                    try:
                        async with asyncio.TaskGroup() as tg:
                            for lk in self.links:
                                tg.create_task(lk.run(), name=f"link[{lk.url}]")
                            for r in self.routers:
                                tg.create_task(r.run(), name=f"router[{r.url}]")
                            for ob in self.observers:
                                tg.create_task(ob.run(), name=ob.task_name)
                            tg.create_task(self._decision_task(), name="planner.tick")
                            await tg.create_task(self._stop_guard(), name="run.stop")
                            raise _Stop
                    finally:
                        self._hand_back()  # the links are still open
            except* _Stop:
                pass
        except asyncio.CancelledError:  # Ctrl-C / SIGTERM: the summary is still written
            self.exit_reason = self.exit_reason or "interrupted"
            raise
        finally:
            self.host.shutdown()
            self.summary = self.build_summary()
            self._finish(self.summary)
        return self.summary

    def _hand_back(self) -> None:
        """At the end (also on Ctrl-C): each ACTIVE vehicle to its own loiter layer (:func:`hand_back_fleet`)."""
        hand_back_fleet(self.links, self.cfg.link.handback_layer_m)

    def _finish(self, summary: RunSummary) -> None:
        self.observers.close()
        if self.tlog is not None:
            self.tlog.close()
        if self.cfg.summary_path:
            write_summary(summary, self.cfg.summary_path)
            log.info("summary written to %s", self.cfg.summary_path)

    def _vehicle_rows(self) -> list[VehicleSummary]:
        """One summary entry per link (:func:`gcs_planner.link.summary_rows.vehicle_row`)."""
        return [vehicle_row(lk, self.fleet.tracks.get(lk.sysid) if lk.sysid is not None else None,
                            self.cfg.lockstep, self._roll_model_of(lk.sysid)) for lk in self.links]

    def _roll_model_of(self, sysid: int | None) -> dict[str, Any] | None:
        """The summary's ``roll_model`` of a vehicle (None: identification off or never fed)."""
        if not self.cfg.roll_id or sysid not in self.fleet.roll_id.vehicles:
            return None
        return self.fleet.roll_id.vehicles[sysid].as_dict()

    def build_summary(self) -> RunSummary:
        """The run summary from the counters collected so far (also after Ctrl-C)."""
        loop = self.decision_loop
        return build_summary(
            method=loop.method, scenario=self.scenario.name, seed=self.cfg.seed,
            duration_s=self.duration_s, sim_time_s=self._last_t,
            wall_time_s=time.monotonic() - self._t_start_wall, decision_s=loop.decision_s,
            target_detected_s=self.fleet.detected_time_s(self.end_t, loop.first_decision_t)
            if loop.first_decision_t is not None else 0.0,
            run_span_s=run_span_s(loop.first_decision_t, self.end_t, self._last_t),
            detections=self.fleet.detections, min_separation_m=self.fleet.min_separation_m,
            min_separation_at=self.fleet.min_separation_at, vehicles=self._vehicle_rows(),
            events=final_events(self.events, last_rx_s=max(
                (tr.last_rx_wall for tr in self.fleet.tracks.values()), default=-math.inf) - self._t_start_wall),
            setpoints_sent=sum(lk.setpoints_sent for lk in self.links),
            rejected_frames=sum(lk.rejected_frames for lk in self.links)
            + sum(r.rejected_frames for r in self.routers),
            frames_rx=sum(lk.codec.counters.frames_ok for lk in self.links),
            frames_tx=sum(lk.codec.frames_out for lk in self.links),
            skipped_decisions=loop.skipped_decisions, sim_seed=self.cfg.sim_seed,
            exit_reason=self.exit_reason, first_decision_t_s=loop.first_decision_t,
            startup_wall_s=None if loop.first_decision_mono is None else loop.first_decision_mono - self.started_mono,
            first_decision_ms=1000 * loop.decision_s[0] if loop.decision_s else None,
            extra={"routers": [r.counters() for r in self.routers], "source": self.scenario.source,
                   "planner_executor": self.host.kind, "planner_set": dict(self.cfg.overrides),
                   "cpu_s_main_process": time.process_time(), "decision_log": loop.decision_rows,
                   "commands": self.commands, "decision_wall_log": loop.decision_wall_rows,
                   "lockstep": self.cfg.lockstep, "lockstep_steps": self.pacer.steps if self.pacer else 0,
                   "ack_timeouts": self.pacer.ack_timeouts if self.pacer else 0, "error": self.error,
                   "method_at_start": self.cfg.method, "first_decision_t_s": loop.first_decision_t, "end_t_s": self.end_t,
                   "startup_marks_s": startup_marks_s(self.started_mono, self.startup_marks,
                                                      getattr(self.host, "warm_marks", {}), loop.marks),
                   "startup_cpu_s": {"main": loop.first_decision_cpu_s,
                                     "worker": getattr(self.host, "warm_cpu_s", {}).get("warm_up_end")},
                   "cues": self.cues.log, "cues_refused": self.cues.refused, "cues_applied": loop.cue_rows,
                   "decisions_discarded_while_paused": loop.discarded_while_paused,
                   "solve_ms_in_worker_median": 1000 * float(np.median(loop.solve_inner_s))
                   if loop.solve_inner_s else None},
        )


class _Stop(Exception):
    """Internal: the run is over (raised inside the TaskGroup to cancel its tasks)."""
