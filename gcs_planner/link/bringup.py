"""Bringing a vehicle up: the steps from an identified vehicle to one the planner commands (asyncio).

Each step is checked and retried (timeouts in wall seconds: they are about the network, not the
simulation); the link state machine (:mod:`gcs_planner.link.state`) records the progress:

1. **identify** the vehicle by its HEARTBEAT from component 1 (done by the link:
   ``identified``); in lockstep the **handshake** follows
   (:meth:`gcs_planner.link.lockstep.LinkLockstep.handshake`), and a refused one ends the
   bring-up of that link;
2. **read parameters by name** (never assumed): ``AIRSPEED_CRUISE`` (m/s),
   ``ROLL_LIMIT_DEG`` (deg), ``CAM_FOV_HALF_DEG`` (camera cone half angle, deg); optional:
   ``RLL2SRV_TCONST`` / ``RLL2SRV_RMAX`` (roll response), ``GUID_TIMEOUT`` / ``WP_LOITER_RAD``
   (ArduPlane's GUIDED fallback, to predict the vehicle once its link is lost; ArduPlane's
   defaults 3 s / 150 m when absent, with a warning);
3. **request telemetry rates** with MAV_CMD_SET_MESSAGE_INTERVAL (each acked): ``configured``;
4. **switch to GUIDED** with MAV_CMD_DO_SET_MODE: the COMMAND_ACK must be ACCEPTED *and* a
   later HEARTBEAT must show custom_mode GUIDED (``PLANE_MODE_GUIDED``): ``engaged``.

MAVLink constants come from pymavlink's ardupilotmega dialect.
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Protocol

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.identity import AUTOPILOT_COMPID
from gcs_planner.link.lockstep import LinkLockstep, LockstepStatus
from gcs_planner.link.requester import Requester
from gcs_planner.link.state import LinkState
from protocol.arduplane import LOITER_RADIUS_M, MODE_GUIDED
from protocol.mavlink_codec import mavlink

__all__ = ["BringUpLink", "bring_up"]

log = logging.getLogger(__name__)


class BringUpLink(Protocol):
    """What :func:`bring_up` needs of a vehicle link (:class:`gcs_planner.link.vehicle_link.VehicleLink`).

    Attributes:
        cfg: the link tuning (parameter names, rates, timeouts, lockstep).
        fleet: the fleet state (the vehicle's track gets its parameters).
        sysid: the vehicle's system id (set once identified).
        url: the vehicle's URL.
        requests: the link's request / response helper.
        guided_heartbeats: autopilot HEARTBEATs showing GUIDED so far.
        lockstep: the link's lockstep side (the handshake).
    """

    cfg: LinkConfig
    fleet: KnownFleet
    sysid: int | None
    url: str
    requests: Requester
    guided_heartbeats: int
    lockstep: LinkLockstep

    @property
    def name(self) -> str:
        """``uav<sysid>`` (for the log)."""

    def transition(self, event: str, detail: str = "") -> LinkState:
        """Apply a named transition of :data:`gcs_planner.link.state.TRANSITIONS`."""

    def emit(self, kind: str, detail: str = "") -> None:
        """Tell the ground station about an event of this link (``engaged``)."""


async def bring_up(link: BringUpLink) -> None:
    """Steps 2-4 of the bring-up (see the module doc), then ``engaged``; cancelled on a loss.

    In lockstep the handshake comes first; a refused one ends the bring-up of this link.
    """
    sysid = link.sysid
    assert sysid is not None, "bring-up starts once the vehicle is identified"
    tr = link.fleet.track(sysid)
    c = link.cfg
    rq = link.requests
    rq.sysid = sysid
    if c.lockstep:
        status = await link.lockstep.handshake(rq, c.handshake_timeout_s, sysid, link.url)
        if status is not LockstepStatus.ACCEPTED:
            return
    while True:  # parameters: keep asking until every one is known (reads in parallel)
        names = (c.param_airspeed, c.param_roll_limit, c.param_fov_half)
        got = await asyncio.gather(*(rq.read_param(n) for n in names))
        values = dict(zip(names, got))
        known = {k: v for k, v in values.items() if v is not None and math.isfinite(v)}
        if len(known) == len(values):
            break
        log.warning("%s: parameters not readable yet: %s", link.name,
                    [k for k, v in values.items() if v is None])
    tr.airspeed_mps = float(known[c.param_airspeed])
    tr.roll_limit_rad = math.radians(float(known[c.param_roll_limit]))
    tr.tan_fov = math.tan(math.radians(float(known[c.param_fov_half])))
    log.info("%s: airspeed %.1f m/s, roll limit %.1f deg, FOV half angle %.1f deg", link.name,
             tr.airspeed_mps, known[c.param_roll_limit], known[c.param_fov_half])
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
