"""One vehicle's MAVLink link (the ground-station side): the pieces wired into asyncio tasks.

- :mod:`gcs_planner.link.transport`: the socket (UDP sending first, UDP bound, or TCP client:
  :mod:`gcs_planner.link.tcp_transport`) and the codec;
- :mod:`gcs_planner.link.state`: the link state machine (:class:`~gcs_planner.link.state.LinkState`);
- :mod:`gcs_planner.link.bringup`: the bring-up steps (read parameters by name, request telemetry
  rates, switch to GUIDED), over :mod:`gcs_planner.link.requester`;
- :mod:`gcs_planner.link.plan_follower`: the roll to stream between decisions;
- :mod:`gcs_planner.link.lockstep`, :mod:`gcs_planner.link.gimbal`: the link's lockstep side and gimbal.

Here: decoded messages go to the :class:`~gcs_planner.fleet.known_fleet.KnownFleet`, and, in ACTIVE, the link
streams the planner's latest roll as SET_ATTITUDE_TARGET (roll-only type mask 198) at
``setpoint_hz`` of sim time (at least that rate in wall time). The GCS HEARTBEAT (sysid 255,
compid 190, MAV_TYPE_GCS) goes out once per second of sim time (at least 1 Hz wall), so the
vehicle's sim-time GCS failsafe never fires at speed-up. A watchdog declares the vehicle lost
when it is silent (see :mod:`gcs_planner.fleet.known_fleet`). A :class:`VehicleLink` is an async context
manager (entering opens its socket) whose :meth:`VehicleLink.run` runs its tasks.

Link quality: every received frame's (sysid, compid, seq) goes to a :class:`~gcs_planner.link.quality.SeqTracker`;
a duplicate is dropped before it is acted on; the counts (:attr:`VehicleLink.quality`) go to the summary, MQTT, Rerun.

Lockstep (``LinkConfig.lockstep``, :mod:`gcs_planner.link.lockstep`): nothing on this link is
timed by the wall clock once the vehicle is identified. The pacer sends, per sub-step, the
setpoint (:meth:`VehicleLink.send_setpoint`), a HEARTBEAT and the release, and waits for the
release's COMMAND_ACK (fed to :attr:`VehicleLink.lockstep`); the watchdog is the pacer's
:meth:`VehicleLink.check_silence` at each acknowledged horizon. Without lockstep, a
:data:`~protocol.lockstep.HELD_TEXT` STATUSTEXT (a simulator held in lockstep) is counted
(:attr:`gcs_planner.link.lockstep.LinkLockstep.held_notices`) and reported once as an error.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from typing import Any

from gcs_planner.contract import TargetFix
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.bringup import FLYING_STATES, bring_up, ready_event
from gcs_planner.link.camera import FIX_COMPONENTS, CameraInfo
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.fallback import FallbackStream, fallback_point, reposition_command
from gcs_planner.link.gimbal import GIMBAL_MESSAGES, ROI_COMMANDS, GimbalAim
from gcs_planner.link.identity import AUTOPILOT_COMPID, GCS_COMPID, GCS_HEARTBEAT, GCS_SYSID
from gcs_planner.link.lockstep import LinkLockstep
from gcs_planner.link.plan_follower import PlanFollower
from gcs_planner.link.quality import LinkQuality, SeqTracker
from gcs_planner.link.requester import Requester
from gcs_planner.link.state import IDENTIFIED, TRANSITIONS, LinkState
from gcs_planner.link.tcp_transport import open_transport
from protocol.arduplane import MODE_GUIDED
from protocol.endpoints import parse_endpoint
from protocol.frames import euler_to_quaternion
from protocol.lockstep import LOCKSTEP_COMMAND
from protocol.mavlink_codec import MavlinkCodec, mavlink
from uavworld.arrays import F64

__all__ = ["ROLL_ONLY_TYPE_MASK", "VehicleLink"]

log = logging.getLogger(__name__)

#: SET_ATTITUDE_TARGET type mask of a roll-only setpoint: 198 (as ArduPlane's GUIDED takes it).
ROLL_ONLY_TYPE_MASK = (mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
                       | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                       | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE)


class VehicleLink:
    """The ground station's link to one vehicle endpoint.

    Args:
        url: the vehicle's address, ``tcp:``, ``udpin:`` or ``udp:HOST:PORT``
            (:func:`protocol.endpoints.parse_endpoint`).
        fleet: shared fleet state, fed with every decoded message.
        key: 32-byte signing key or None.
        config: link tuning.
        on_frame: called with (raw frame bytes, sent: bool) for every frame (tlog).
        on_vehicle_frame: called with each raw frame received from the vehicle (router).
        on_event: called with (kind, link, detail) on lost/regained/pilot/handed_back.
        on_fix: called with each target fix the vehicle reports.
        link_id: signing link id for our frames.
    """

    def __init__(
        self,
        url: str,
        fleet: KnownFleet,
        *,
        key: bytes | None = None,
        config: LinkConfig | None = None,
        on_frame: Callable[[bytes, bool], None] | None = None,
        on_vehicle_frame: Callable[[bytes, int], None] | None = None,
        on_event: Callable[[str, VehicleLink, str], None] | None = None,
        on_fix: Callable[[TargetFix], None] | None = None,
        link_id: int = 0,
    ) -> None:
        self.endpoint = parse_endpoint(url)
        self.url = self.endpoint.url
        self.fleet = fleet
        self.cfg = config or LinkConfig()
        self.codec = MavlinkCodec(GCS_SYSID, GCS_COMPID, key=key, link_id=link_id)
        self.transport = open_transport(self.endpoint, self.codec, self._on_message,
                                        on_frame=on_frame, on_vehicle_frame=on_vehicle_frame)
        self.requests = Requester(self.send, self.cfg.request_timeout_s, self.cfg.request_retries)
        self.follower = PlanFollower(url)
        self.state = LinkState.CONNECTING
        self.sysid: int | None = None
        self.autopilot: int | None = None
        self.mav_type: int | None = None
        self.setpoints_sent = self.frames_rx = self.wind_reports = 0
        self.max_setpoint_gap_s = 0.0
        self._last_setpoint_wall: float | None = None
        #: the largest sim-time gap between two setpoints while ACTIVE (ArduPlane drops a
        #: forced roll after 3 s of sim time: protocol.arduplane.GUIDED_TIMEOUT_S)
        self.max_setpoint_gap_sim_s = 0.0
        self._last_setpoint_sim: float | None = None
        self.history: list[tuple[float, str, LinkState]] = []
        self._on_event, self._on_fix = on_event, on_fix
        self._state_changed = asyncio.Event()
        self._bringup: asyncio.Task[None] | None = None
        self._tg: asyncio.TaskGroup | None = None
        self.guided_heartbeats = 0  # autopilot heartbeats showing GUIDED, ever
        self.planner_ready = ready_event()  # GUIDED waits for it (the decision loop's warm-up)
        self.system_status: int | None = None  # the autopilot heartbeat's MAV_STATE
        self.camera: CameraInfo | None = None  # what the bring-up learnt of the camera
        self.bringup_error: str | None = None  # why the vehicle cannot be engaged
        self.engaged_up_m: float | None = None  # height when engaged: the fallback's altitude
        self.fallback = FallbackStream()
        self.seq = SeqTracker()
        # CAMERA_TRACKING_GEO_STATUS from another component; duplicated frames dropped
        self.fixes_ignored = self.duplicates_dropped = 0
        # Late-bound send: a replaced ``send`` (an in-process simulator in the tests) is used too.
        self.lockstep = LinkLockstep(lambda msg: self.send(msg))
        self.gimbal = GimbalAim(lambda msg: self.send(msg), fleet.origin)

    # ------------------------------------------------------------------ state machine

    @property
    def name(self) -> str:
        """``uav<sysid>``, or the URL before the vehicle is identified."""
        return f"uav{self.sysid}" if self.sysid is not None else self.url

    def transition(self, event: str, detail: str = "") -> LinkState:
        """Apply a named transition; raises KeyError for an illegal one."""
        new = TRANSITIONS[(event, self.state)]
        log.info("%s: %s -> %s (%s) %s", self.name, self.state.value, new.value, event, detail)
        self.state = new
        if new is LinkState.ACTIVE and event == "engaged":
            self.fallback.restart()
        if new is not LinkState.ACTIVE:
            self.follower.reset()
            self._last_setpoint_wall = None  # never stream a stale roll after a hand-back or a loss
            self._last_setpoint_sim = None
        self.history.append((time.monotonic(), event, new))
        self._state_changed.set()
        self._state_changed = asyncio.Event()
        return new

    @property
    def flying_unplanned(self) -> bool:
        """True when the vehicle is armed and in flight (TAKEOFF included) but not commanded by us."""
        if self.sysid is None or self.state is LinkState.ACTIVE:
            return False
        tr = self.fleet.track(self.sysid)
        return bool(tr.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) and self.system_status in FLYING_STATES \
            and tr.state_known

    @property
    def plannable(self) -> bool:
        """True when the planner may command this vehicle."""
        return self.state is LinkState.ACTIVE

    def emit(self, kind: str, detail: str = "") -> None:
        """Tell the ground station about an event of this link (lost, engaged, pilot, handed_back, ...)."""
        if self._on_event is not None:
            self._on_event(kind, self, detail)

    def send(self, msg: Any) -> None:
        """Encode (and sign) ``msg`` and send it to the vehicle."""
        self.transport.send(msg)

    def send_raw(self, raw: bytes) -> None:
        """Send an already encoded frame (routed from a tool) to the vehicle."""
        self.transport.send_raw(raw)

    def _on_datagram(self, data: bytes) -> None:
        self.transport.on_datagram(data)

    @property
    def socket_errors(self) -> int:
        """Errors the socket reported (nobody listening, ...)."""
        return self.transport.socket_errors

    @property
    def quality(self) -> LinkQuality:
        """Loss / duplicate / late counts of the frames received from the vehicle."""
        return self.seq.quality()

    def _on_message(self, msg: Any, now: float) -> None:
        mtype = msg.get_type()
        src = msg.get_srcSystem()
        if self.sysid is not None and src != self.sysid:
            return  # another system's traffic on this port (e.g. a second GCS)
        if not self.seq.observe(src, msg.get_srcComponent(), msg.get_seq()):
            self.duplicates_dropped += 1
            return  # a duplicate: never acted on twice
        if self.sysid is None:
            if mtype == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPID \
                    and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.sysid, self.autopilot, self.mav_type = src, msg.autopilot, msg.type
                self.system_status = int(msg.system_status)
                self.follower.name = self.name
                self.fleet.heard(src, now)
                self.fleet.on_heartbeat(src, msg)
                self.transition("identified", f"sysid {src} autopilot {msg.autopilot} type {msg.type}")
                self._start_bringup()
            return
        self.frames_rx += 1
        self.fleet.heard(src, now)
        if self.state is LinkState.LOST:
            self.transition("heard_again")
            self.emit("regained_link")
            self._start_bringup()
        if mtype == "HEARTBEAT":
            if msg.get_srcComponent() == AUTOPILOT_COMPID:
                self.fleet.on_heartbeat(src, msg)
                self.system_status = int(msg.system_status)
                if msg.custom_mode == MODE_GUIDED:
                    self.guided_heartbeats += 1
                self._check_mode(msg.custom_mode)
        elif mtype == "GLOBAL_POSITION_INT":
            self.fleet.on_global_position(src, msg, now)
        elif mtype == "ATTITUDE":
            self.fleet.on_attitude(src, msg, now)
        elif mtype == "SYSTEM_TIME":
            self.fleet.on_time(src, msg.time_boot_ms, now)
        elif mtype == "WIND":
            self.wind_reports += 1
            self.fleet.on_wind(src, msg, now)
        elif mtype == "CAMERA_TRACKING_GEO_STATUS":
            if msg.get_srcComponent() not in FIX_COMPONENTS:
                self.fixes_ignored += 1
                self.requests.feed(msg)
                return
            fix = self.fleet.on_tracking(src, msg, now)
            if fix is not None and self._on_fix is not None:
                self._on_fix(fix)
        elif mtype == "COMMAND_ACK" and msg.command == LOCKSTEP_COMMAND:
            self.lockstep.on_ack(msg)
        elif mtype == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_DO_REPOSITION:
            self.fallback.on_ack(int(msg.result))
        elif mtype in GIMBAL_MESSAGES or (mtype == "COMMAND_ACK" and msg.command in ROI_COMMANDS):
            self.gimbal.on_message(self.fleet.track(src), msg, now)
        elif mtype == "STATUSTEXT" and not self.cfg.lockstep:
            self.lockstep.on_statustext(msg, self.name)
        self.requests.feed(msg)

    def _check_mode(self, custom_mode: int) -> None:
        if self.state is LinkState.ACTIVE and custom_mode != MODE_GUIDED:
            self.transition("pilot_took_over", f"mode {custom_mode}")
            self.emit("pilot", f"mode {custom_mode}")
        elif self.state is LinkState.PILOT and custom_mode == MODE_GUIDED:
            self.transition("handed_back")
            self.emit("handed_back")

    async def read_param(self, name: str, retries: int | None = None) -> float | None:
        """PARAM_REQUEST_READ by name; the value, or None if the vehicle never answered."""
        self.requests.sysid = self.sysid
        return await self.requests.read_param(name, retries)

    def _start_bringup(self) -> None:
        if self._bringup is not None and not self._bringup.done():
            self._bringup.cancel()
        assert self._tg is not None
        self._bringup = self._tg.create_task(bring_up(self), name=f"link[{self.name}].bringup")

    # ------------------------------------------------------------------ plan following

    def _sim_now(self) -> float:
        return self.fleet.track(self.sysid).clock.now(time.monotonic())  # type: ignore[arg-type]

    def set_plan(self, t0_s: float, step_s: float, rolls: F64) -> None:
        """Follow a decision's planned rolls from sim time ``t0_s`` (see :mod:`gcs_planner.link.plan_follower`)."""
        self.follower.set_plan(t0_s, step_s, rolls)

    def roll_at(self, t_s: float) -> float | None:
        """The roll this link commands at sim time ``t_s`` (None: not ACTIVE, no plan, plan exhausted)."""
        if self.state is not LinkState.ACTIVE:
            return None
        return self.follower.roll_at(t_s)

    def hold(self) -> None:
        """Planning paused: keep streaming the roll commanded now (the vehicle circles)."""
        self.follower.hold(self._sim_now() if self.follower.plan is not None else 0.0)

    def current_roll(self) -> float | None:
        """The roll to stream now; also kept as ``roll_cmd``."""
        if self.follower.plan is None:
            return self.follower.roll_cmd
        if self.state is not LinkState.ACTIVE:
            return None
        return self.follower.current_roll(self._sim_now())

    @property
    def roll_cmd(self) -> float | None:
        """The roll streamed last (or held while paused), rad."""
        return self.follower.roll_cmd

    @roll_cmd.setter
    def roll_cmd(self, value: float | None) -> None:
        self.follower.roll_cmd = value

    @property
    def plan_steps_followed(self) -> int:
        """The most whole steps of one plan followed before a newer one replaced it (decisions late or missing)."""
        return self.follower.plan_steps_followed

    # ------------------------------------------------------------------ watchdog

    def check_silence(self) -> bool:
        """Declare the vehicle lost when it is silent (sim time, see :mod:`gcs_planner.fleet.known_fleet`)."""
        if self.state in IDENTIFIED and self.fleet.is_silent(self.sysid, time.monotonic()):  # type: ignore[arg-type]
            if self._bringup is not None:
                self._bringup.cancel()
            self.transition("lost", f"silent > {self.fleet.silence_s:.1f} s sim")
            self.emit("lost")
            return True
        return False

    # ------------------------------------------------------------------ periodic tasks

    def _rate(self) -> float:
        if self.sysid is None:
            return 1.0
        return max(1.0, self.fleet.track(self.sysid).clock.rate)

    async def _heartbeat_loop(self) -> None:
        hb = GCS_HEARTBEAT
        while True:
            if self.cfg.lockstep and self.state is not LinkState.CONNECTING:
                # lockstep: the pacer sends the heartbeat with each release
                await self._state_changed.wait()
                continue
            self.send(hb)
            if self.state is LinkState.CONNECTING or self.state is LinkState.LOST:
                # Probing: a vehicle that answers every peer starts talking once it hears us.
                await asyncio.sleep(self.cfg.probe_interval_s)
            else:
                await asyncio.sleep(1.0 / min(self.cfg.max_wall_hz, self.cfg.heartbeat_hz * self._rate()))

    async def _setpoint_loop(self) -> None:
        while True:
            if self.state is LinkState.ACTIVE:
                roll = self.current_roll()
                if roll is not None:
                    self.send_setpoint(roll)
                    self._send_fallback()
            await asyncio.sleep(1.0 / min(self.cfg.max_wall_hz, self.cfg.setpoint_hz * self._rate()))

    def send_setpoint(self, roll_rad: float) -> None:
        """One roll-only SET_ATTITUDE_TARGET (NaN/inf never leaves the ground station)."""
        if not math.isfinite(roll_rad):
            log.error("%s: refusing non-finite roll setpoint %r", self.name, roll_rad)
            return
        tr = self.fleet.track(self.sysid)  # type: ignore[arg-type]
        q = euler_to_quaternion(roll_rad, 0.0, tr.yaw_rad)
        t_sim = tr.clock.now(time.monotonic())
        t_ms = int(t_sim * 1000) & 0xFFFFFFFF
        self.send(mavlink.MAVLink_set_attitude_target_message(
            t_ms, self.sysid, AUTOPILOT_COMPID, ROLL_ONLY_TYPE_MASK, q, 0.0, 0.0, 0.0, 0.0))
        self.setpoints_sent += 1
        tr.setpoints.append((t_sim, float(roll_rad)))  # what a lost vehicle is predicted to hold
        now = time.monotonic()
        if self._last_setpoint_wall is not None and now - self._last_setpoint_wall < 1.0:
            self.max_setpoint_gap_s = max(self.max_setpoint_gap_s, now - self._last_setpoint_wall)
        self._last_setpoint_wall = now
        if self._last_setpoint_sim is not None and 0.0 <= t_sim - self._last_setpoint_sim < 60.0:
            self.max_setpoint_gap_sim_s = max(self.max_setpoint_gap_sim_s, t_sim - self._last_setpoint_sim)
        self._last_setpoint_sim = t_sim

    def _send_fallback(self) -> bool:
        """The periodic DO_REPOSITION to where the plan is going (:mod:`gcs_planner.link.fallback`); True if sent."""
        c = self.cfg
        if c.reposition_period_s <= 0 or c.lockstep or self.sysid is None or self.follower.plan is None:
            return False
        tr = self.fleet.track(self.sysid)
        now = tr.clock.now(time.monotonic())
        if not self.fallback.due(now, c.reposition_period_s):
            return False
        return self._reposition(now, 0.0) is not None

    def _reposition(self, now: float, layer_up_m: float) -> tuple[float, float] | None:
        """DO_REPOSITION to the plan's point ``reposition_lead_s`` ahead, ``layer_up_m`` above the engaged height (kept apart from the others' on the ground as well: a vehicle that holds its height, cotrack's, loiters through one a layer up)."""
        assert self.sysid is not None
        tr = self.fleet.track(self.sysid)
        point = fallback_point(tr, now, self.cfg.reposition_lead_s, self.follower.roll_at)
        if point is not None:
            base = self.engaged_up_m if self.engaged_up_m is not None else tr.alt_m
            point = self.fallback.place(self.sysid, point, base, self.fleet.fallback_points, tr.loiter_radius_m,
                                        self.cfg.fallback_margin_m)
            self.send(reposition_command(self.sysid, AUTOPILOT_COMPID, self.fleet.origin, point[0], point[1], base + layer_up_m))
            self.fallback.sent(now, point)
        return point

    def hand_back(self, layer_up_m: float) -> tuple[float, float] | None:
        """End of a run: DO_REPOSITION to where the plan goes, ``layer_up_m`` higher; the point sent.

        Only to an ACTIVE vehicle with a plan, never in lockstep (docs/ground-station.md, "Flying ArduPlane").
        """
        if self.cfg.lockstep or self.sysid is None or self.state is not LinkState.ACTIVE or self.follower.plan is None:
            return None
        return self._reposition(self.fleet.track(self.sysid).clock.now(time.monotonic()), layer_up_m)

    async def _watchdog_loop(self) -> None:
        while True:
            await asyncio.sleep(0.05)
            self.check_silence()

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> VehicleLink:
        await self.transport.__aenter__()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.transport.__aexit__(*exc)

    async def run(self) -> None:
        """Run the link's tasks until cancelled (opens the socket itself if not entered)."""
        if not self.transport.opened:
            async with self:
                await self._run_tasks()
        else:
            await self._run_tasks()

    async def _run_tasks(self) -> None:
        async with asyncio.TaskGroup() as tg:
            self._tg = tg
            tg.create_task(self._heartbeat_loop(), name=f"link[{self.url}].heartbeat")
            if not self.cfg.lockstep:  # lockstep: the pacer streams and watches, in sim time
                tg.create_task(self._setpoint_loop(), name=f"link[{self.url}].setpoints")
                tg.create_task(self._watchdog_loop(), name=f"link[{self.url}].watchdog")

    @property
    def rejected_frames(self) -> int:
        """Frames from the vehicle the codec rejected (bad CRC, signature, ...)."""
        return self.codec.counters.rejected
