"""Optional observers of the ground station (Rerun logging, MQTT bridge), wired from the CLI.

Every observer is an :class:`Observer` (a :class:`typing.Protocol`): an async context
manager (entered before the ground station's TaskGroup starts, left after its tasks are
done: the MQTT connection), an async ``run()`` started as the task ``task_name``, the
callbacks ``on_decision(decision, uavs, fixes)``, ``on_fix(fix)``, ``on_event(event)`` and
``close()`` after the run. :class:`ObserverBase` gives no-op defaults. Observer failures are
logged and never stop planning.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, Self, runtime_checkable

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.quality import LinkQuality
from gcs_planner.link.state import LinkState
from gcs_planner.summary import LinkEvent
from uavworld.map import CityMap

if TYPE_CHECKING:
    from gcs_planner.adapters.rerun_log import RerunLogger

__all__ = ["MqttObserver", "ObservedLink", "ObservedStation", "Observer", "ObserverBase", "ObserverSettings",
           "Observers", "RerunObserver", "attach_observers"]

log = logging.getLogger(__name__)


@runtime_checkable
class Observer(Protocol):
    """What the ground station asks of an observer (see the module doc)."""

    task_name: str

    async def __aenter__(self) -> Self: ...

    async def __aexit__(self, *exc: object) -> None: ...

    async def run(self) -> None:
        """The observer's background task (the ground station cancels it at the end)."""

    def on_decision(self, decision: Decision, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> None:
        """An applied decision, the UAV rows it planned from and the fixes it fused."""

    def on_fix(self, fix: TargetFix) -> None:
        """A target fix, as it arrives."""

    def on_event(self, ev: LinkEvent) -> None:
        """A link event (lost, regained, pilot, handed back) or a command."""

    def close(self) -> None:
        """The run is over: flush what is left."""


class Observers(list[Observer]):
    """The ground station's observers: each notification reaches every one of them.

    A failing observer is logged and skipped: Rerun or MQTT must never stop the planner.
    """

    def decision(self, decision: Decision, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> None:
        """:meth:`Observer.on_decision` of every observer."""
        for ob in self:
            _safe(ob.on_decision, decision, uavs, fixes)

    def fix(self, fix: TargetFix) -> None:
        """:meth:`Observer.on_fix` of every observer."""
        for ob in self:
            _safe(ob.on_fix, fix)

    def event(self, ev: LinkEvent) -> None:
        """:meth:`Observer.on_event` of every observer."""
        for ob in self:
            _safe(ob.on_event, ev)

    def close(self) -> None:
        """:meth:`Observer.close` of every observer."""
        for ob in self:
            _safe(ob.close)


def _safe(call: Callable[..., None], *args: object) -> None:
    try:
        call(*args)
    except Exception:  # noqa: BLE001 - an observer must never stop the planner
        log.exception("%s failed", getattr(call, "__qualname__", repr(call)))


class ObservedLink(Protocol):
    """What an observer reads of a vehicle link (:class:`gcs_planner.link.vehicle_link.VehicleLink`).

    Attributes:
        sysid: the vehicle's system id (None until identified).
        state: where the link is in its state machine.
        history: its transitions so far, ``(wall time, event, new state)``.
    """

    sysid: int | None
    state: LinkState
    history: list[tuple[float, str, LinkState]]

    @property
    def name(self) -> str:
        """``uav<sysid>``, or the URL before the vehicle is identified."""

    @property
    def quality(self) -> LinkQuality:
        """Loss / duplicate / late counts of the frames received from the vehicle."""


class ObserverSettings(Protocol):
    """The observer settings of the ground station's config (:class:`gcs_planner.app.AppConfig`)."""

    @property
    def rerun_sinks(self) -> tuple[str, ...]:
        """``--rerun`` sink specs (empty: no Rerun)."""

    @property
    def recording_id(self) -> str | None:
        """The Rerun recording id shared with the simulator (None: a new one)."""

    @property
    def mqtt_url(self) -> str | None:
        """``--mqtt`` broker URL (None: no MQTT)."""

    @property
    def fleet_id(self) -> str:
        """The fleet's namespace in the MQTT topic tree."""


class ObservedStation(Protocol):
    """What an observer reads of the ground station (:class:`gcs_planner.app.GroundStation`).

    Attributes:
        scenario: the map.
        fleet: what the ground station knows of each vehicle.
        observers: the observers attached so far (:func:`attach_observers` appends).
    """

    scenario: CityMap
    fleet: KnownFleet
    observers: Observers

    @property
    def cfg(self) -> ObserverSettings:
        """The configuration (its observer settings)."""

    @property
    def links(self) -> Sequence[ObservedLink]:
        """The vehicle links."""

    @property
    def method(self) -> str:
        """The planner method of the next decision."""

    @property
    def end_t(self) -> float | None:
        """Sim time the run ends, None before the first decision."""

    def alive(self) -> set[int]:
        """System ids of the vehicles whose link is up."""

    def handle_command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        """Apply a validated remote command; its result (the MQTT reply)."""


class ObserverBase:
    """No-op defaults of every :class:`Observer` method."""

    task_name = "observer"

    async def __aenter__(self) -> Self:
        """Nothing to open."""
        return self

    async def __aexit__(self, *exc: object) -> None:
        """Nothing to close."""
        return None

    async def run(self) -> None:
        """No background task."""
        return None

    def on_decision(self, decision: Decision, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> None:
        """Ignore the decision."""
        return None

    def on_fix(self, fix: TargetFix) -> None:
        """Ignore the fix."""
        return None

    def on_event(self, ev: LinkEvent) -> None:
        """Ignore the event."""
        return None

    def close(self) -> None:
        """Nothing to flush."""
        return None


#: Sim seconds the fleet clock must go back to count as restarted (as
#: :meth:`gcs_planner.fleet.known_fleet.KnownFleet.on_time` decides it for a vehicle).
CLOCK_RESTART_BACKSTEP_S = 1.0


class RerunObserver(ObserverBase):
    """Feeds :class:`gcs_planner.adapters.rerun_log.RerunLogger` from the ground station.

    Poses are logged at ``pose_hz`` of sim time (trail, footprint, line of sight,
    separation); the plan, estimate and cost at every decision.
    """

    task_name = "rerun.log"

    def __init__(self, gs: ObservedStation, logger: RerunLogger, pose_hz: float = 5.0) -> None:
        self.gs = gs
        self.rr = logger
        self.pose_hz = pose_hz
        self.rr.log_scenario(gs.scenario)
        self._history_seen: dict[int, int] = {}  # link index -> bring-up transitions logged
        self._first_logged = False

    def _log_transitions(self, t: float) -> None:
        """Each link's state transitions (bring-up, engagement, hand-back) as events at ``t``."""
        for i, lk in enumerate(self.gs.links):
            seen = self._history_seen.get(i, 0)
            for _wall, event, state in lk.history[seen:]:
                self.rr.log_event(t, f"{lk.name}: {event} -> {state.value}")
            self._history_seen[i] = len(lk.history)

    async def run(self) -> None:
        """Log the fleet's poses at ``pose_hz`` of sim time, and each link's transitions.

        The fleet clock is an estimate (the last report extrapolated at the estimated rate) and
        steps back by a few milliseconds when a report arrives earlier than extrapolated; a
        pose logged then would go back in time on every pose entity (Rerun marks such an entity
        as unsorted, as the merged demo recording's ``/metrics/roll/<id>`` sometimes was). Such
        steps are skipped. So are the poses while the fleet clock is another vehicle's than the
        last pose's and behind it (autopilots with their own boot clocks, e.g. ArduPlane SITL
        instances, differ by seconds: the reference moves to the next vehicle when the lowest
        system id is lost). Only the same clock gone back by more than
        :data:`CLOCK_RESTART_BACKSTEP_S` (its vehicle restarted) is logged from its new time on.
        """
        last_t = -math.inf
        last_clk: object | None = None
        while True:
            wall = time.monotonic()
            clk = self.gs.fleet.reference_clock(self.gs.alive() or None)
            self._log_transitions(clk.now(wall) if clk is not None else 0.0)
            if clk is not None:
                t = clk.now(wall)
                restarted = clk is last_clk and t < last_t - CLOCK_RESTART_BACKSTEP_S
                if t - last_t >= 1.0 / self.pose_hz or restarted:
                    alive = sorted(self.gs.alive())
                    uavs = self.gs.fleet.observations(t, alive)
                    if uavs:
                        self.rr.log_uavs(t, uavs)
                        self._log_cameras(t, uavs)
                    last_t, last_clk = t, clk
                await asyncio.sleep(min(0.2, 1.0 / (self.pose_hz * max(1.0, clk.rate))))
            else:
                await asyncio.sleep(0.1)

    def _log_cameras(self, t: float, uavs: Sequence[UavObs]) -> None:
        """The frusta of the cameras whose gimbal reported its pointing (gcs_planner.link.gimbal)."""
        cams: dict[int, tuple[float, float]] = {}
        tracks = getattr(self.gs.fleet, "tracks", {})  # a stand-in fleet (tests) may have none
        for u in uavs:
            tr = tracks.get(getattr(u, "sysid", None))
            if tr is not None and tr.cam_yaw_rad is not None and tr.cam_pitch_rad is not None:
                cams[u.sysid] = (tr.cam_yaw_rad, tr.cam_pitch_rad)
        if cams:
            self.rr.log_cameras(t, uavs, cams)

    def on_decision(self, decision: Decision, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> None:
        """The plan, estimate and cost; the first decision also as an event."""
        if not self._first_logged:
            self._first_logged = True
            end = self.gs.end_t
            self.rr.log_event(decision.t_s, f"first decision ({len(decision.sysids)} UAVs)"
                              + (f"; the run ends at t = {end:.1f} s" if end is not None else ""))
        self.rr.log_decision(decision, uavs)
        self.rr.log_metrics(decision.t_s, uavs_planned=float(len(decision.sysids)))
        # per-link loss estimate from the MAVLink sequence numbers (gcs_planner.link.quality)
        self.rr.log_metrics(decision.t_s, **{f"link/{lk.sysid}/loss": lk.quality.loss
                                             for lk in self.gs.links if lk.sysid is not None})

    def on_fix(self, fix: TargetFix) -> None:
        """The raw camera fix."""
        self.rr.log_fix(fix)

    def on_event(self, ev: LinkEvent) -> None:
        """A link event on the event log (a loss or a pilot's take-over as a warning)."""
        level = "WARN" if ev.kind in ("lost", "pilot") else "INFO"
        t = ev.t_s if ev.t_s is not None else 0.0
        self.rr.log_event(t, f"UAV {ev.sysid} {ev.kind} {ev.detail}".strip(), level)

    def close(self) -> None:
        """Flush and close the recording."""
        self.rr.close()


class MqttObserver(ObserverBase):
    """Feeds :class:`gcs_planner.adapters.mqtt_bridge.MqttBridge` and serves its commands.

    Vehicle states at ``state_hz`` of sim time; plan, estimate and metrics per decision;
    link events. Commands (see :mod:`protocol.mqtt_topics`) go to the ground station:
    ``pause`` / ``resume`` planning (while paused each vehicle holds its current roll),
    ``method`` (the planner is rebuilt with the new method at the next decision: a fresh
    target estimate), ``weights`` (w1/w2/w3 of the cost, applied in the planner from the
    next decision on).
    """

    task_name = "mqtt.bridge"

    def __init__(self, gs: ObservedStation, url: str, fleet_id: str, state_hz: float = 2.0) -> None:
        from gcs_planner.adapters.mqtt_bridge import (  # aiomqtt only when asked for
            BridgeConfig,
            MqttBridge,
        )

        self.gs = gs
        self.bridge = MqttBridge(BridgeConfig.from_url(url, fleet=fleet_id), handler=gs.handle_command)
        self.state_hz = state_hz

    async def __aenter__(self) -> MqttObserver:
        """Connect to the broker (in the background: the bridge reconnects on its own)."""
        await self.bridge.__aenter__()
        return self

    async def __aexit__(self, *exc: object) -> None:
        """Publish offline and disconnect."""
        await self.bridge.__aexit__(*exc)

    async def run(self) -> None:
        """Publish each vehicle's state at ``state_hz`` of sim time."""
        last_t = -1.0
        while True:
            clk = self.gs.fleet.reference_clock(self.gs.alive() or None)
            if clk is not None:
                t = clk.now(time.monotonic())
                if t - last_t >= 1.0 / self.state_hz or t < last_t:
                    for lk in self.gs.links:
                        if lk.sysid is None:
                            continue
                        obs = self.gs.fleet.predict(t, [lk.sysid])
                        if obs:
                            self.bridge.publish_state(t, obs[0], link=lk.state.value,
                                                      mode=self.gs.fleet.track(lk.sysid).custom_mode,
                                                      link_quality=lk.quality.as_dict())
                    last_t = t
                await asyncio.sleep(min(0.25, 1.0 / (self.state_hz * max(1.0, clk.rate))))
            else:
                await asyncio.sleep(0.1)

    def on_decision(self, decision: Decision, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> None:
        """Plan, estimate and metrics of the decision."""
        self.bridge.publish_decision(decision, self.gs.method)
        self.bridge.publish_metrics(decision.t_s, cost=decision.cost, decision_time_s=decision.solve_s,
                                    nfev=decision.nfev, fixes=len(fixes), uavs_planned=len(decision.sysids))

    def on_event(self, ev: LinkEvent) -> None:
        """A link event on the events topic."""
        level = "WARN" if ev.kind in ("lost", "pilot") else "INFO"
        self.bridge.publish_event(ev.t_s if ev.t_s is not None else 0.0,
                                  f"UAV {ev.sysid} {ev.kind} {ev.detail}".strip(), level)


def attach_observers(gs: ObservedStation) -> list[str]:
    """Attach the observers the ground station's config asks for (Rerun, MQTT).

    Returns:
        user-facing notices (e.g. "no display: viewer not spawned") for the CLI to print.

    Raises:
        ValueError: a bad sink spec or broker URL.
    """
    notices: list[str] = []
    cfg = gs.cfg
    if cfg.rerun_sinks:
        from gcs_planner.adapters.rerun_log import RerunLogger
        from protocol.rerun_sinks import new_recording_id

        rid = cfg.recording_id or new_recording_id()
        logger = RerunLogger.from_specs(list(cfg.rerun_sinks), rid, app="planner")
        notices += logger.notices
        gs.observers.append(RerunObserver(gs, logger))
    if cfg.mqtt_url:
        gs.observers.append(MqttObserver(gs, cfg.mqtt_url, cfg.fleet_id))
        notices.append(f"MQTT: bridging to {cfg.mqtt_url} (topics cotrack/{cfg.fleet_id}/...)")
    return notices
