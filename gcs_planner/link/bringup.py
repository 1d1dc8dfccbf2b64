"""Bringing a vehicle up: the steps from an identified vehicle to one the planner commands (asyncio).

Nothing here waits on something the vehicle does not have: ArduPlane answers *nothing* to a
PARAM_REQUEST_READ of a parameter it lacks, and a vehicle may have no camera component. Each
step is a bounded request (timeouts in wall seconds: they are about the network, not the
simulation); the link state machine (:mod:`gcs_planner.link.state`) records the progress:

1. **identify** the vehicle by its HEARTBEAT from component 1 (done by the link:
   ``identified``); in lockstep the **handshake** follows
   (:meth:`gcs_planner.link.lockstep.LinkLockstep.handshake`), and a refused one ends the
   bring-up of that link;
2. **required parameters** by name, ArduPlane's: ``AIRSPEED_CRUISE`` (m/s), ``ROLL_LIMIT_DEG``
   (deg). Unanswered after ``required_retries`` attempts (10 s by default): one error
   (:attr:`BringUpLink.bringup_error`, logged, in the summary), the vehicle is never engaged;
3. **optional parameters**, each with a documented default and one warning when unanswered:
   ``RLL2SRV_TCONST`` / ``RLL2SRV_RMAX`` (roll response; none: the roll is held in latency
   compensation), ``GUID_TIMEOUT`` (cotrack's simulator only; ArduPlane's hard-coded 3 s) and
   ``WP_LOITER_RAD`` (150 m), ArduPlane's GUIDED fallback to predict a lost vehicle;
4. **the camera** (:mod:`gcs_planner.link.camera`), alongside 2-7 (each unanswered request
   costs its bounded wait once): CAMERA_INFORMATION from component 100 of the same system gives
   the field of view, and its CAMERA_TRACKING_GEO_STATUS stream is asked of it at its own rate
   (SET_MESSAGE_INTERVAL, interval 0). Until it answers the vehicle is planned with the map's
   nominal camera (``LinkConfig.no_camera_tan_fov``); no answer: it stays so, engaged and flown
   in the search, said once in the log and in the summary's ``camera``, and the stream is asked
   of the autopilot (cotrack's simulator before the camera became a component). A vehicle
   brought up again after a loss keeps the camera it had. In lockstep the camera is awaited
   before step 5 (the clock is held during a bring-up: the run stays deterministic);
5. **telemetry rates** of the autopilot with MAV_CMD_SET_MESSAGE_INTERVAL (each acked):
   ``configured``;
6. **wait for the planner, then until it flies**: no vehicle is switched to GUIDED before the
   planner can command it (``planner_ready``, set by the decision loop once its warm-up is
   over), so a vehicle keeps its own loiter meanwhile, not GUIDED's loiter where it happened to
   be (circles that overlap when vehicles are close); a vehicle is engaged only when its HEARTBEAT says armed, in flight
   (MAV_STATE_ACTIVE, or CRITICAL: a failsafe in flight) and not in TAKEOFF. ArduPlane restarted
   comes back on the ground and disarmed: it is never commanded there; the wait is said once;
7. **switch to GUIDED** with MAV_CMD_DO_SET_MODE: the COMMAND_ACK must be ACCEPTED *and* a
   later HEARTBEAT must show custom_mode GUIDED (``PLANE_MODE_GUIDED``): ``engaged``.

MAVLink constants come from pymavlink's ardupilotmega dialect.
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Any, Protocol

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.fleet.vehicle_track import VehicleTrack
from gcs_planner.link.camera import CameraInfo, half_angle_rad, request_information
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.identity import AUTOPILOT_COMPID
from gcs_planner.link.lockstep import LinkLockstep, LockstepStatus
from gcs_planner.link.requester import Requester
from gcs_planner.link.state import LinkState
from protocol.arduplane import LOITER_RADIUS_M, MODE_GUIDED
from protocol.mavlink_codec import mavlink

__all__ = ["FLYING_STATES", "BringUpLink", "airborne", "bring_up", "ready_event"]

log = logging.getLogger(__name__)

#: System states of a vehicle in flight (CRITICAL: a failsafe, still flying).
FLYING_STATES = (mavlink.MAV_STATE_ACTIVE, mavlink.MAV_STATE_CRITICAL)


class BringUpLink(Protocol):
    """What :func:`bring_up` needs of a vehicle link (:class:`gcs_planner.link.vehicle_link.VehicleLink`).

    Attributes:
        cfg: the link tuning (parameter names, rates, timeouts, lockstep).
        fleet: the fleet state (the vehicle's track gets its parameters).
        sysid: the vehicle's system id (set once identified).
        url: the vehicle's URL.
        requests: the link's request / response helper.
        guided_heartbeats: autopilot HEARTBEATs showing GUIDED so far.
        system_status: the autopilot HEARTBEAT's MAV_STATE (None before one).
        lockstep: the link's lockstep side (the handshake).
        camera: what the bring-up learnt of the camera (None before step 4).
        bringup_error: why the vehicle cannot be engaged (None: no error).
        engaged_up_m: the vehicle's height when it was engaged (its DO_REPOSITION altitude).
        planner_ready: set once the planner can command it (:func:`ready_event` until then a set one).
    """

    cfg: LinkConfig
    fleet: KnownFleet
    sysid: int | None
    url: str
    requests: Requester
    guided_heartbeats: int
    system_status: int | None
    lockstep: LinkLockstep
    camera: CameraInfo | None
    bringup_error: str | None
    engaged_up_m: float | None
    planner_ready: asyncio.Event

    @property
    def name(self) -> str:
        """``uav<sysid>`` (for the log)."""

    def transition(self, event: str, detail: str = "") -> LinkState:
        """Apply a named transition of :data:`gcs_planner.link.state.TRANSITIONS`."""

    def emit(self, kind: str, detail: str = "") -> None:
        """Tell the ground station about an event of this link (``engaged``, ``bringup_failed``)."""


def airborne(tr: VehicleTrack, system_status: int | None) -> tuple[bool, str]:
    """Whether a vehicle may be engaged (armed, in flight, not taking off), and what it is doing."""
    armed = bool(tr.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    status = mavlink.enums["MAV_STATE"][system_status].name if system_status in mavlink.enums["MAV_STATE"] \
        else str(system_status)
    what = f"{'armed' if armed else 'disarmed'}, {status}, mode {tr.custom_mode}"
    ok = armed and system_status in FLYING_STATES and tr.custom_mode != mavlink.PLANE_MODE_TAKEOFF
    return ok, what


async def _required(link: BringUpLink) -> dict[str, float] | None:
    c, rq = link.cfg, link.requests
    names = (c.param_airspeed, c.param_roll_limit)
    got = await asyncio.gather(*(rq.read_param(n, retries=c.required_retries) for n in names))
    values = {n: v for n, v in zip(names, got, strict=True) if v is not None and math.isfinite(v) and v > 0}
    missing = [n for n in names if n not in values]
    if missing:
        wait = c.required_retries * c.request_timeout_s
        link.bringup_error = (f"{link.name}: required parameter(s) {', '.join(missing)} not answered "
                              f"(or not > 0) within {wait:.1f} s: not engaged (an ArduPlane has them; "
                              f"is this a fixed-wing ArduPilot?)")
        log.error("%s", link.bringup_error)
        link.emit("bringup_failed", link.bringup_error)
        return None
    return values


async def _optional(link: BringUpLink, tr: VehicleTrack) -> None:
    c, rq = link.cfg, link.requests
    n = c.optional_retries
    tau, rmax, gto, rad = await asyncio.gather(
        rq.read_param(c.param_roll_tau, retries=n), rq.read_param(c.param_roll_rate, retries=n),
        rq.read_param(c.param_guided_timeout, retries=n), rq.read_param(c.param_loiter_radius, retries=n))
    if tau is not None and rmax is not None and tau > 0 and rmax > 0:
        tr.roll_tau_s, tr.roll_rate_rps = float(tau), math.radians(float(rmax))
    else:
        log.warning("%s: %s / %s not readable: latency compensation holds the reported roll",
                    link.name, c.param_roll_tau, c.param_roll_rate)
    if gto is not None and math.isfinite(gto) and gto > 0:
        tr.guided_timeout_s = float(gto)
    else:
        log.warning("%s: %s not readable: ArduPlane's hard-coded %.0f s GUIDED roll timeout assumed",
                    link.name, c.param_guided_timeout, tr.guided_timeout_s)
    if rad is not None and math.isfinite(rad):
        tr.loiter_radius_m = float(rad) if rad != 0 else LOITER_RADIUS_M
    else:
        log.warning("%s: %s not readable: a lost vehicle is predicted with ArduPlane's default %.0f m",
                    link.name, c.param_loiter_radius, tr.loiter_radius_m)


async def _query_camera(link: BringUpLink, sysid: int) -> CameraInfo:
    c, rq = link.cfg, link.requests
    msg = request_information(sysid, c.camera_compid)

    def pred(m: Any) -> bool:
        return bool(m.get_type() == "CAMERA_INFORMATION" and m.get_srcComponent() == c.camera_compid)

    ans = await rq.request(lambda: link.requests.send(msg), pred, c.camera_retries)
    default_deg = math.degrees(math.atan(c.no_camera_tan_fov))
    if ans is None:
        wait = c.camera_retries * c.request_timeout_s
        return CameraInfo(None, default_deg, "none",
                          detail=f"no CAMERA_INFORMATION from component {c.camera_compid} within {wait:.1f} s")
    theta = half_angle_rad(ans)
    f, w = float(ans.focal_length), float(ans.sensor_size_h)
    if theta is None:
        return CameraInfo(None, default_deg, "none", f, w,
                          detail=f"CAMERA_INFORMATION without a field of view (focal length {f} mm, "
                                 f"sensor {w} mm)")
    return CameraInfo(c.camera_compid, math.degrees(theta), "CAMERA_INFORMATION", f, w)


async def _camera(link: BringUpLink, sysid: int, tr: VehicleTrack) -> None:
    """Step 4: learn the camera (or keep the one known), plan with its cone, ask for its reports."""
    c, rq = link.cfg, link.requests
    known = link.camera
    await asyncio.sleep(0)  # the parameter reads (started just before) go out first
    camera = known if known is not None else await _query_camera(link, sysid)
    link.camera = camera
    tr.tan_fov = math.tan(math.radians(camera.half_angle_deg))
    if known is None:
        if camera.component is None:
            log.warning("%s: no camera component (%s): engaged and flown in the search with the map's nominal "
                        "camera (half angle %.1f deg); fixes only if its autopilot reports them", link.name,
                        camera.detail, camera.half_angle_deg)
        else:
            log.info("%s: camera component %d: half angle %.1f deg (focal length %.2f mm, sensor %.2f mm)",
                     link.name, camera.component, camera.half_angle_deg, camera.focal_length_mm,
                     camera.sensor_size_h_mm)
    comp = camera.component if camera.component is not None else AUTOPILOT_COMPID
    for msg_id in c.camera_streams:  # interval 0: the component's own rate
        res = await rq.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 0.0, component=comp,
                                   retries=c.optional_retries if camera.component is None else None)
        if res != mavlink.MAV_RESULT_ACCEPTED:
            level = logging.INFO if camera.component is None else logging.WARNING
            log.log(level, "%s: SET_MESSAGE_INTERVAL(%d) to component %d -> %s", link.name, msg_id, comp, res)


async def _rates(link: BringUpLink) -> None:
    c, rq = link.cfg, link.requests
    for msg_id, hz in c.rates_hz:  # one at a time: COMMAND_ACK does not say which message
        res = await rq.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)
        if res != mavlink.MAV_RESULT_ACCEPTED:
            log.warning("%s: SET_MESSAGE_INTERVAL(%d, %.1f Hz) -> %s", link.name, msg_id, hz, res)


async def _until_airborne(link: BringUpLink, tr: VehicleTrack) -> None:
    said = False
    while True:
        ok, what = airborne(tr, link.system_status)
        if ok:
            if said:
                log.warning("%s: flying now (%s): engaging", link.name, what)
            return
        if not said:
            log.warning("%s: not flying (%s): it is not engaged until it is armed and in flight", link.name, what)
            link.emit("waiting_airborne", what)
            said = True
        await asyncio.sleep(0.1)


def ready_event() -> asyncio.Event:
    """An event already set: a link nobody holds back (the decision loop replaces it with its own)."""
    e = asyncio.Event()
    e.set()
    return e


async def bring_up(link: BringUpLink) -> None:
    """Steps 2-7 of the bring-up (see the module doc), then ``engaged``; cancelled on a loss.

    In lockstep the handshake comes first; a refused one ends the bring-up of this link.
    """
    sysid = link.sysid
    assert sysid is not None, "bring-up starts once the vehicle is identified"
    tr = link.fleet.track(sysid)
    c = link.cfg
    rq = link.requests
    rq.sysid = sysid
    link.bringup_error = None
    if c.lockstep:
        status = await link.lockstep.handshake(rq, c.handshake_timeout_s, sysid, link.url)
        if status is not LockstepStatus.ACCEPTED:
            return
    # The camera is learnt alongside (each unanswered request costs its bounded wait once); the
    # vehicle is planned with the map's nominal camera until it answers. In lockstep the clock
    # is held during the bring-up, so it is awaited before "configured" (a deterministic run).
    params = asyncio.gather(_required(link), _optional(link, tr))  # asked first
    camera = asyncio.get_running_loop().create_task(_camera(link, sysid, tr), name=f"{link.name}.camera")
    try:
        values, _ = await params
        if values is None:
            camera.cancel()
            return
        tr.airspeed_mps = float(values[c.param_airspeed])
        tr.roll_limit_rad = math.radians(float(values[c.param_roll_limit]))
        if tr.tan_fov is None:
            tr.tan_fov = c.no_camera_tan_fov
        log.info("%s: airspeed %.1f m/s, roll limit %.1f deg", link.name, tr.airspeed_mps,
                 values[c.param_roll_limit])
        if c.lockstep:
            await camera
        await _rates(link)
        await _engage(link, tr)
        await camera
    finally:
        params.cancel()
        camera.cancel()


async def _engage(link: BringUpLink, tr: VehicleTrack) -> None:
    """Steps 6-7: wait until it flies, then GUIDED (ack and heartbeat): ``configured``, ``engaged``."""
    c, rq = link.cfg, link.requests
    link.transition("configured")
    if not link.planner_ready.is_set():
        log.info("%s: waiting for the planner's warm-up before GUIDED (it flies its own loiter)", link.name)
        await link.planner_ready.wait()
    await _until_airborne(link, tr)
    while True:
        armed = tr.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        seen = link.guided_heartbeats
        res = await rq.command_ack(mavlink.MAV_CMD_DO_SET_MODE,
                                   float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed),
                                   float(MODE_GUIDED))
        if res != mavlink.MAV_RESULT_ACCEPTED:
            log.warning("%s: DO_SET_MODE GUIDED -> %s", link.name, res)
            await asyncio.sleep(c.request_timeout_s)
            await _until_airborne(link, tr)
            continue
        # The ack alone is not enough: a later heartbeat must show the mode. One that
        # arrived with the ack (ArduPilot and our simulator send one at once after a mode
        # change) counts; waiting for the next one cost up to a heartbeat period (1 s of
        # sim time) of the fleet loitering on its own before the first plan.
        if link.guided_heartbeats > seen:
            break
        hb = await rq.request(
            lambda: None,
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == AUTOPILOT_COMPID
            and m.custom_mode == MODE_GUIDED, retries=6)
        if hb is not None:
            break
    link.engaged_up_m = tr.alt_m
    link.transition("engaged", "heartbeat shows GUIDED")
    link.emit("engaged")
