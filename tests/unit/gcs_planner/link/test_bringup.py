"""The bring-up against autopilots that lack things: parameters, a camera, flight (in-process, no sockets).

:class:`FakeAutopilot` takes over a real :class:`VehicleLink`'s ``send`` and answers as an
ArduPlane would: PARAM_VALUE for the parameters it has and *nothing* for the others, COMMAND_ACK
for commands to component 1, DO_SET_MODE switching its mode, and optionally a camera component
(100) answering MAV_CMD_REQUEST_MESSAGE(CAMERA_INFORMATION). Request timeouts are shortened so
every bounded wait is short; the tests wait on the link's state or error, never on a guess.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
from typing import Any

import pytest

from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.bringup import airborne
from gcs_planner.link.camera import half_angle_rad
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.state import LinkState
from gcs_planner.link.vehicle_link import VehicleLink
from protocol.arduplane import MODE_GUIDED
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec, mavlink

ORIGIN = GeoOrigin(48.0, 11.0, 500.0)
ARDUPLANE = {"AIRSPEED_CRUISE": 30.0, "ROLL_LIMIT_DEG": 45.0, "RLL2SRV_TCONST": 0.25, "RLL2SRV_RMAX": 75.0,
             "WP_LOITER_RAD": 150.0}  # no GUID_TIMEOUT (cotrack's own), no CAM_FOV_HALF_DEG
FAST = LinkConfig(request_timeout_s=0.02, no_camera_tan_fov=math.tan(math.radians(40.0)))


def _name(param_id: bytes | str) -> str:
    return (param_id.decode() if isinstance(param_id, bytes) else param_id).rstrip("\0")


class FakeAutopilot:
    """ArduPlane as the link sees it (see the module docstring)."""

    def __init__(self, link: VehicleLink, params: dict[str, float], *, camera_deg: float | None = None,
                 armed: bool = True, status: int = mavlink.MAV_STATE_ACTIVE,
                 mode: int = mavlink.PLANE_MODE_LOITER) -> None:
        self.link, self.params, self.camera_deg = link, params, camera_deg
        self.armed, self.status, self.mode = armed, status, mode
        self.ap, self.cam = MavlinkCodec(1, 1), MavlinkCodec(1, 100)
        self.got: list[Any] = []
        link.send = self.receive  # type: ignore[method-assign]
        link.requests._send = link.send

    def emit(self, msg: Any, codec: MavlinkCodec | None = None) -> None:
        self.link._on_datagram((codec or self.ap).encode(msg))

    def heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.emit(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    base, self.mode, self.status, 3))

    def _ack(self, cmd: int, result: int, codec: MavlinkCodec | None = None) -> None:
        self.emit(mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, 255, 190), codec)

    def receive(self, msg: Any) -> None:
        self.got.append(msg)
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_READ":
            name = _name(msg.param_id)
            if name in self.params:  # a missing one: no answer at all, as ArduPlane
                self.emit(mavlink.MAVLink_param_value_message(name.encode(), self.params[name], 9, 1, 0))
        elif kind == "COMMAND_LONG" and msg.target_component == 100:
            if self.camera_deg is None:
                return  # no camera component: nobody answers
            self._ack(msg.command, mavlink.MAV_RESULT_ACCEPTED, self.cam)
            if msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == 259:
                sensor = 2 * 10.0 * math.tan(math.radians(self.camera_deg))
                self.emit(mavlink.MAVLink_camera_information_message(
                    0, list(b"x".ljust(32, b"\0")), list(b"y".ljust(32, b"\0")), 0, 10.0, sensor, sensor,
                    1000, 1000, 0, 0, 0, b""), self.cam)
        elif kind == "COMMAND_LONG":
            if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.mode = int(msg.param2)
                self._ack(msg.command, mavlink.MAV_RESULT_ACCEPTED)
                self.heartbeat()
            elif msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and int(msg.param1) == 276:
                self._ack(msg.command, mavlink.MAV_RESULT_DENIED)  # "No ap_message for mavlink id (276)"
            else:
                self._ack(msg.command, mavlink.MAV_RESULT_ACCEPTED)

    def sent(self, kind: str, **fields: Any) -> list[Any]:
        return [m for m in self.got if m.get_type() == kind
                and all(getattr(m, k) == v for k, v in fields.items())]


@contextlib.asynccontextmanager
async def running(link: VehicleLink, ap: FakeAutopilot):
    """The link's tasks and the autopilot's heartbeats (every 50 ms) while the block runs."""
    async def beat() -> None:
        while True:
            ap.heartbeat()  # the first one identifies the vehicle: the bring-up starts
            await asyncio.sleep(0.05)

    tasks = [asyncio.get_running_loop().create_task(link.run())]
    try:
        await until(lambda: link._tg is not None)  # its tasks run: it can start a bring-up
        tasks.append(asyncio.get_running_loop().create_task(beat()))
        yield
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t


async def until(cond, timeout_s: float = 10.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not cond():
            await asyncio.sleep(0.01)


def _link(cfg: LinkConfig = FAST) -> VehicleLink:
    return VehicleLink("udp:127.0.0.1:9", KnownFleet(ORIGIN), config=cfg)


async def test_a_missing_required_parameter_is_one_error_after_a_bounded_wait(caplog):
    lk = _link()
    ap = FakeAutopilot(lk, {k: v for k, v in ARDUPLANE.items() if k != "ROLL_LIMIT_DEG"})
    with caplog.at_level(logging.ERROR):
        async with running(lk, ap):
            await until(lambda: lk.bringup_error is not None)
            await asyncio.sleep(0.1)
    assert "ROLL_LIMIT_DEG" in lk.bringup_error and "not engaged" in lk.bringup_error
    assert "AIRSPEED_CRUISE" not in lk.bringup_error
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR and "ROLL_LIMIT_DEG" in r.getMessage()]
    assert len(errors) == 1
    asked = [m for m in ap.sent("PARAM_REQUEST_READ") if _name(m.param_id) == "ROLL_LIMIT_DEG"]
    assert len(asked) == FAST.required_retries
    assert lk.state is LinkState.CONFIGURING and not ap.sent("COMMAND_LONG", command=mavlink.MAV_CMD_DO_SET_MODE)


async def test_no_camera_component_engages_with_the_maps_camera_said_once(caplog):
    lk = _link()
    ap = FakeAutopilot(lk, ARDUPLANE)
    with caplog.at_level(logging.WARNING):
        async with running(lk, ap):
            await until(lambda: lk.state is LinkState.ACTIVE and lk.camera is not None and len(
                ap.sent("COMMAND_LONG", command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)) >= 5)
    tr = lk.fleet.track(1)
    assert lk.camera.component is None and lk.camera.source == "none"
    assert tr.tan_fov == pytest.approx(math.tan(math.radians(40.0)))
    assert sum("no camera component" in r.getMessage() for r in caplog.records) == 1
    # optional parameters: read where ArduPlane has them, the default where it does not
    assert tr.roll_tau_s == pytest.approx(0.25) and tr.loiter_radius_m == pytest.approx(150.0)
    assert tr.guided_timeout_s == pytest.approx(3.0)
    assert sum("GUID_TIMEOUT not readable" in r.getMessage() for r in caplog.records) == 1
    # the autopilot's streams per component, and the camera stream asked of the autopilot (transition)
    rates = {(int(m.param1), m.target_component): m.param2
             for m in ap.sent("COMMAND_LONG", command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)}
    assert rates[(mavlink.MAVLINK_MSG_ID_ATTITUDE, 1)] == pytest.approx(1e6 / 20)
    assert rates[(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1)] == pytest.approx(1e6 / 10)
    assert rates[(mavlink.MAVLINK_MSG_ID_WIND, 1)] == pytest.approx(1e6 / 2)
    assert rates[(mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS, 1)] == 0.0


async def test_the_camera_component_gives_the_field_of_view_and_its_stream():
    lk = _link()
    ap = FakeAutopilot(lk, ARDUPLANE, camera_deg=30.0)
    async with running(lk, ap):
        await until(lambda: lk.state is LinkState.ACTIVE and bool(
            ap.sent("COMMAND_LONG", target_component=100, command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)))
    assert lk.camera.component == 100 and lk.camera.half_angle_deg == pytest.approx(30.0)
    assert lk.fleet.track(1).tan_fov == pytest.approx(math.tan(math.radians(30.0)))
    req = ap.sent("COMMAND_LONG", target_component=100, command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert int(req[0].param1) == mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS and req[0].param2 == 0.0


async def test_a_landed_disarmed_vehicle_is_never_commanded_and_engaged_once_it_flies(caplog):
    lk = _link()
    ap = FakeAutopilot(lk, ARDUPLANE, armed=False, status=mavlink.MAV_STATE_STANDBY)
    set_mode = {"command": mavlink.MAV_CMD_DO_SET_MODE}
    with caplog.at_level(logging.WARNING):
        async with running(lk, ap):
            await until(lambda: lk.state is LinkState.ENGAGING and lk.camera is not None)
            await asyncio.sleep(0.3)  # restarted ArduPlane: on the ground, disarmed; it keeps waiting
            assert lk.state is LinkState.ENGAGING and not ap.sent("COMMAND_LONG", **set_mode)
            ap.armed, ap.status, ap.mode = True, mavlink.MAV_STATE_ACTIVE, mavlink.PLANE_MODE_TAKEOFF
            lat, lon, alt = ORIGIN.enu_to_geodetic(0.0, 0.0, 50.0)
            ap.emit(mavlink.MAVLink_global_position_int_message(
                1000, int(float(lat) * 1e7), int(float(lon) * 1e7), int(float(alt) * 1000), 50000, 2500, 0, 0, 0))
            ap.emit(mavlink.MAVLink_attitude_message(1000, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(0.3)  # armed and climbing in TAKEOFF: still not ours
            assert lk.state is LinkState.ENGAGING and not ap.sent("COMMAND_LONG", **set_mode)
            assert lk.flying_unplanned  # but avoided as an obstacle meanwhile
            ap.mode = MODE_GUIDED  # the launcher's DO_REPOSITION handed it over at altitude
            await until(lambda: lk.state is LinkState.ACTIVE)
    assert ap.sent("COMMAND_LONG", **set_mode)
    assert sum("not flying" in r.getMessage() for r in caplog.records) == 1
    assert sum("flying now" in r.getMessage() for r in caplog.records) == 1


async def test_no_vehicle_is_switched_to_guided_before_the_planner_is_ready(caplog):
    # A ground station whose planner is still warming up leaves the vehicle on its own loiter:
    # GUIDED without setpoints would loiter where it happened to be, through its neighbours.
    lk = _link()
    lk.planner_ready = asyncio.Event()  # what the decision loop hands every link
    ap = FakeAutopilot(lk, ARDUPLANE)
    set_mode = {"command": mavlink.MAV_CMD_DO_SET_MODE}
    with caplog.at_level(logging.INFO):
        async with running(lk, ap):
            await until(lambda: lk.state is LinkState.ENGAGING and lk.camera is not None)
            await asyncio.sleep(0.3)
            assert lk.state is LinkState.ENGAGING and not ap.sent("COMMAND_LONG", **set_mode)
            assert ap.mode == mavlink.PLANE_MODE_LOITER
            lk.planner_ready.set()
            await until(lambda: lk.state is LinkState.ACTIVE)
    assert ap.mode == MODE_GUIDED and len(ap.sent("COMMAND_LONG", **set_mode)) == 1
    assert sum("waiting for the planner" in r.getMessage() for r in caplog.records) == 1


def test_airborne_needs_armed_in_flight_and_not_taking_off():
    tr = KnownFleet(ORIGIN).track(1)
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    for base, status, mode, ok in [(armed, mavlink.MAV_STATE_ACTIVE, MODE_GUIDED, True),
                                   (armed, mavlink.MAV_STATE_CRITICAL, MODE_GUIDED, True),
                                   (0, mavlink.MAV_STATE_ACTIVE, MODE_GUIDED, False),
                                   (armed, mavlink.MAV_STATE_STANDBY, MODE_GUIDED, False),
                                   (armed, None, MODE_GUIDED, False),
                                   (armed, mavlink.MAV_STATE_ACTIVE, mavlink.PLANE_MODE_TAKEOFF, False)]:
        tr.base_mode, tr.custom_mode = base, mode
        assert airborne(tr, status)[0] is ok, (base, status, mode)
    assert "disarmed" in airborne(dataclasses.replace(tr, base_mode=0), mavlink.MAV_STATE_STANDBY)[1]


@pytest.mark.parametrize(("focal", "sensor", "deg"), [(10.0, 20.0, 45.0), (10.0, 2 * 10 * math.tan(math.radians(30)), 30.0),
                                                     (0.0, 20.0, None), (10.0, math.nan, None), (-1.0, 5.0, None)])
def test_the_half_angle_from_camera_information(focal, sensor, deg):
    msg = mavlink.MAVLink_camera_information_message(0, [0] * 32, [0] * 32, 0, focal, sensor, sensor, 0, 0, 0, 0, 0, b"")
    got = half_angle_rad(msg)
    assert (got is None) if deg is None else got == pytest.approx(math.radians(deg))
