"""Bringing a vehicle up, and the link state machine (asyncio; the link owns the socket).

States (:class:`LinkState`) change only through the named transitions of
:data:`TRANSITIONS`:

``CONNECTING --identified--> CONFIGURING --configured--> ENGAGING --engaged--> ACTIVE``;
``ACTIVE --pilot_took_over--> PILOT --handed_back--> ACTIVE`` (another tool switched the
vehicle out of GUIDED: no mode change, no setpoints until it is back in GUIDED);
any identified state ``--lost--> LOST`` (silent for 3 s of sim time, see
:mod:`gcs_planner.fleet.known_fleet`) ``--heard_again--> CONFIGURING`` (bring-up again, re-GUIDED).

Bring-up (:func:`bring_up`), each step checked and retried (timeouts in wall seconds: they
are about the network, not the simulation):

1. **identify** the vehicle by its HEARTBEAT from component 1 (done by the link);
2. **read parameters by name** (never assumed): ``AIRSPEED_CRUISE`` (m/s),
   ``ROLL_LIMIT_DEG`` (deg), ``CAM_FOV_HALF_DEG`` (camera cone half angle, deg); optional:
   ``RLL2SRV_TCONST`` / ``RLL2SRV_RMAX`` (roll response), ``GUID_TIMEOUT`` / ``WP_LOITER_RAD``
   (ArduPlane's GUIDED fallback, to predict the vehicle once its link is lost; ArduPlane's
   defaults 3 s / 150 m when absent, with a warning);
3. **request telemetry rates** with MAV_CMD_SET_MESSAGE_INTERVAL (each acked);
4. **switch to GUIDED** with MAV_CMD_DO_SET_MODE: the COMMAND_ACK must be ACCEPTED *and* a
   later HEARTBEAT must show custom_mode GUIDED (``PLANE_MODE_GUIDED``).

In lockstep (``gcs-planner --lockstep``) step 1 is followed by the **handshake**
(:func:`lockstep_handshake`): a release of the horizon already released (0 at start) must be
answered ACCEPTED; DENIED (a simulator whose clock runs freely), UNSUPPORTED or no answer
within ``handshake_timeout_s`` stops the bring-up of that link with a clear error
(:func:`lockstep_refusal`, the CLI exits 2).

MAVLink constants come from pymavlink's ardupilotmega dialect.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import math
from collections.abc import Callable
from typing import Any, Protocol

from protocol.arduplane import LOITER_RADIUS_M, MODE_GUIDED
from protocol.lockstep import LOCKSTEP_COMMAND
from protocol.mavlink_codec import mavlink

__all__ = ["GCS_SYSID", "LinkState", "MODE_GUIDED", "Requester", "TRANSITIONS", "bring_up",
           "lockstep_handshake", "lockstep_refusal"]

log = logging.getLogger(__name__)

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1


class LinkState(enum.Enum):
    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    ENGAGING = "engaging"
    ACTIVE = "active"
    PILOT = "pilot"
    LOST = "lost"


IDENTIFIED = (LinkState.CONFIGURING, LinkState.ENGAGING, LinkState.ACTIVE, LinkState.PILOT)

#: (event, from-state) -> to-state. Any other (event, state) pair is a programming error.
TRANSITIONS: dict[tuple[str, LinkState], LinkState] = {
    ("identified", LinkState.CONNECTING): LinkState.CONFIGURING,
    ("configured", LinkState.CONFIGURING): LinkState.ENGAGING,
    ("engaged", LinkState.ENGAGING): LinkState.ACTIVE,
    ("pilot_took_over", LinkState.ACTIVE): LinkState.PILOT,
    ("handed_back", LinkState.PILOT): LinkState.ACTIVE,
    ("heard_again", LinkState.LOST): LinkState.CONFIGURING,
    **{("lost", s): LinkState.LOST for s in IDENTIFIED},
}


class Requester:
    """Request / response over a link: send, wait for a matching message, retry.

    Args:
        send: sends one MAVLink message to the vehicle.
        timeout_s: wall seconds to wait for each answer.
        retries: attempts by default.
    """

    def __init__(self, send: Callable[[Any], None], timeout_s: float, retries: int) -> None:
        self._send = send
        self.timeout_s = timeout_s
        self.retries = retries
        self.sysid: int | None = None  # the vehicle's, once identified
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future[Any]]] = []
        self.answers = 0  # requests answered, ever (bring-up progress)

    def feed(self, msg: Any) -> None:
        """Every message from the vehicle: completes the requests it answers."""
        for pred, fut in list(self._waiters):
            if not fut.done() and pred(msg):
                fut.set_result(msg)
                self.answers += 1

    async def request(self, send: Callable[[], None], pred: Callable[[Any], bool],
                      retries: int | None = None) -> Any | None:
        """Send, wait for a matching message, retry; None after all retries."""
        loop = asyncio.get_running_loop()
        for _ in range(self.retries if retries is None else retries):
            fut: asyncio.Future[Any] = loop.create_future()
            entry = (pred, fut)
            self._waiters.append(entry)
            try:
                send()
                return await asyncio.wait_for(fut, self.timeout_s)
            except TimeoutError:
                continue
            finally:
                self._waiters.remove(entry)
        return None

    async def command_ack(self, command: int, *params: float) -> int | None:
        """Send COMMAND_LONG until its COMMAND_ACK arrives; the result, or None."""
        p = list(params) + [0.0] * (7 - len(params))
        msg = mavlink.MAVLink_command_long_message(self.sysid, AUTOPILOT_COMPID, command, 0, *p)

        def pred(m: Any) -> bool:
            return m.get_type() == "COMMAND_ACK" and m.command == command and \
                getattr(m, "target_system", GCS_SYSID) in (0, GCS_SYSID)
        ack = await self.request(lambda: self._send(msg), pred)
        return None if ack is None else int(ack.result)

    async def read_param(self, name: str, retries: int | None = None) -> float | None:
        """PARAM_REQUEST_READ by name; the value, or None if the vehicle never answered."""
        def pred(m: Any) -> bool:
            return bool(m.get_type() == "PARAM_VALUE" and m.param_id == name)
        msg = mavlink.MAVLink_param_request_read_message(
            self.sysid, AUTOPILOT_COMPID, name.encode("ascii"), -1)
        ans = await self.request(lambda: self._send(msg), pred, retries)
        return None if ans is None else float(ans.param_value)


class _Link(Protocol):
    """What :func:`bring_up` needs of a vehicle link."""

    @property
    def name(self) -> str: ...

    cfg: Any
    fleet: Any
    sysid: int | None
    url: str
    requests: Requester
    guided_heartbeats: int
    lockstep_status: str
    released_ticks: int

    def send_release(self, ticks: int, decision: int) -> None: ...

    def transition(self, event: str, detail: str = "") -> LinkState: ...

    def emit(self, kind: str, detail: str = "") -> None: ...


def lockstep_refusal(link: _Link) -> str | None:
    """The one-line error of a link whose handshake failed (None: accepted or pending)."""
    where = f"vehicle {link.sysid} at {link.url}"
    if link.lockstep_status == "denied":
        return (f"{where} is not in lockstep (start sim-vehicle with --lockstep, "
                "or run gcs-planner without --lockstep)")
    if link.lockstep_status in ("unsupported", "no answer"):
        return (f"{where} does not speak cotrack's lockstep release (MAV_CMD_USER_1): "
                f"{link.lockstep_status}")
    return None


async def lockstep_handshake(link: _Link) -> str:
    """Release the horizon already released (0 at start) until its COMMAND_ACK; the outcome.

    Sets and returns ``link.lockstep_status``: ``accepted``, ``denied`` (ACK DENIED),
    ``unsupported`` (any other result) or ``no answer`` (none within ``handshake_timeout_s``).
    """
    rq = link.requests
    tries = max(1, int(math.ceil(link.cfg.handshake_timeout_s / rq.timeout_s)))

    def pred(m: Any) -> bool:
        return m.get_type() == "COMMAND_ACK" and m.command == LOCKSTEP_COMMAND and \
            getattr(m, "target_system", GCS_SYSID) in (0, GCS_SYSID)
    ack = await rq.request(lambda: link.send_release(link.released_ticks, 0), pred, retries=tries)
    if ack is None:
        status = "no answer"
    elif ack.result == mavlink.MAV_RESULT_ACCEPTED:
        status = "accepted"
    elif ack.result == mavlink.MAV_RESULT_DENIED:
        status = "denied"
    else:
        status = "unsupported"
    link.lockstep_status = status
    if status == "accepted":
        log.info("%s: lockstep handshake accepted (sim at tick %s)", link.name,
                 int(getattr(ack, "result_param2", 0)))
    else:
        log.error("%s", lockstep_refusal(link))
    return status


async def bring_up(link: _Link) -> None:
    """Steps 2-4 of the bring-up (see the module doc), then ``engaged``; cancelled on a loss.

    In lockstep the handshake comes first; a refused one ends the bring-up of this link.
    """
    tr = link.fleet.track(link.sysid)
    c = link.cfg
    rq = link.requests
    rq.sysid = link.sysid
    if getattr(c, "lockstep", False):
        if await lockstep_handshake(link) != "accepted":
            return
    while True:  # parameters: keep asking until every one is known (reads in parallel)
        names = (c.param_airspeed, c.param_roll_limit, c.param_fov_half)
        got = await asyncio.gather(*(rq.read_param(n) for n in names))
        values = dict(zip(names, got))
        if all(v is not None and math.isfinite(v) for v in values.values()):
            break
        log.warning("%s: parameters not readable yet: %s", link.name,
                    [k for k, v in values.items() if v is None])
    tr.airspeed_mps = float(values[c.param_airspeed])
    tr.roll_limit_rad = math.radians(float(values[c.param_roll_limit]))
    tr.tan_fov = math.tan(math.radians(float(values[c.param_fov_half])))
    log.info("%s: airspeed %.1f m/s, roll limit %.1f deg, FOV half angle %.1f deg", link.name,
             tr.airspeed_mps, values[c.param_roll_limit], values[c.param_fov_half])
    # Optional (latency compensation only): the roll response; absent -> hold the roll.
    tau, rmax = await asyncio.gather(rq.read_param(c.param_roll_tau, retries=3),
                                     rq.read_param(c.param_roll_rate, retries=3))
    if tau is not None and rmax is not None and tau > 0 and rmax > 0:
        tr.roll_tau_s, tr.roll_rate_rps = float(tau), math.radians(float(rmax))
    # Optional (predicting a lost vehicle, see gcs_planner.fleet.vehicle_prediction): ArduPlane's GUIDED
    # fallback. Absent or unusable -> ArduPlane's defaults, said once in the log.
    gto, rad = await asyncio.gather(rq.read_param(c.param_guided_timeout, retries=3),
                                    rq.read_param(c.param_loiter_radius, retries=3))
    if gto is not None and math.isfinite(gto) and gto > 0:
        tr.guided_timeout_s = float(gto)
    else:
        log.warning("%s: %s not readable: a lost vehicle is predicted with ArduPlane's default %.0f s",
                    link.name, c.param_guided_timeout, tr.guided_timeout_s)
    if rad is not None and math.isfinite(rad):
        tr.loiter_radius_m = float(rad) if rad != 0 else LOITER_RADIUS_M
    else:
        log.warning("%s: %s not readable: a lost vehicle is predicted with ArduPlane's default %.0f m",
                    link.name, c.param_loiter_radius, tr.loiter_radius_m)
    for msg_id, hz in c.rates_hz:  # one at a time: COMMAND_ACK does not say which message
        res = await rq.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / hz)
        if res != mavlink.MAV_RESULT_ACCEPTED:
            log.warning("%s: SET_MESSAGE_INTERVAL(%d, %.1f Hz) -> %s", link.name, msg_id, hz, res)
    link.transition("configured")
    while True:
        armed = tr.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        seen = link.guided_heartbeats
        res = await rq.command_ack(mavlink.MAV_CMD_DO_SET_MODE,
                                   float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed),
                                   float(MODE_GUIDED))
        if res != mavlink.MAV_RESULT_ACCEPTED:
            log.warning("%s: DO_SET_MODE GUIDED -> %s", link.name, res)
            await asyncio.sleep(c.request_timeout_s)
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
    link.transition("engaged", "heartbeat shows GUIDED")
    link.emit("engaged")
