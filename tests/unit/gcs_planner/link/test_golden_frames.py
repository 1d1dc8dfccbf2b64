"""The ground station's link against the golden MAVLink frames (``tests/fixtures/mavlink/frames.json``).

(a) What a :class:`VehicleLink` sends (heartbeat, lockstep release, roll setpoint, the bring-up's
parameter reads and commands), encoded by the link's own transport and codec, is byte for byte
the frame pymavlink made from the golden field values, signed ones included (link id, and the
wall clock fixed at the golden time). (b) The golden frames a vehicle sends, received by the
link's transport, reach the link, its requester and the :class:`KnownFleet` as their fields say.
"""

from __future__ import annotations

import asyncio
import time
from types import SimpleNamespace
from typing import Any

import pytest

import gcs_planner.link.transport as transport_module
from gcs_planner.fleet.known_fleet import KnownFleet
from gcs_planner.link.lockstep import LockstepStatus
from gcs_planner.link.state import LinkState
from gcs_planner.link.config import LinkConfig
from gcs_planner.link.vehicle_link import VehicleLink
from protocol.arduplane import MODE_GUIDED
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink
from sim_vehicle.scenario import load_scenario
from tests.helpers.golden import frame, signing

SC = load_scenario("urban1")
ORIGIN = GeoOrigin(SC.origin.lat_deg, SC.origin.lon_deg, SC.origin.alt_m)


class GroundSide:
    """One ground-station link to ``udp:127.0.0.1:9`` whose socket is replaced by a list.

    ``sent`` collects the frames the link's transport encodes; :meth:`receive` hands a golden
    frame to the transport as a datagram. ``sysid`` pre-identifies the vehicle (None: only a
    heartbeat identifies it). A signed link's wall clock reads the golden time.
    """

    def __init__(self, monkeypatch: pytest.MonkeyPatch | None = None, *, sysid: int | None = 1,
                 signed: bool = False, link_id: int = 0, lockstep: bool = False) -> None:
        key = None
        if signed:
            assert monkeypatch is not None, "a signed link needs its clock fixed"
            key, now = signing()
            monkeypatch.setattr(transport_module, "time", SimpleNamespace(time=lambda: now, monotonic=time.monotonic))
        self.fleet = KnownFleet(ORIGIN)
        cfg = LinkConfig(lockstep=lockstep, request_timeout_s=30.0, request_retries=1, handshake_timeout_s=30.0)
        self.link = VehicleLink("udp:127.0.0.1:9", self.fleet, key=key, config=cfg, link_id=link_id)
        self.sent: list[bytes] = []
        self.link.transport.send_raw = self.sent.append  # type: ignore[method-assign]
        if sysid is not None:
            self.link.sysid = self.link.requests.sysid = sysid

    def receive(self, name: str) -> None:
        self.link.transport.on_datagram(frame(name).data)

    def assert_sent(self, *names: str) -> None:
        assert [d.hex() for d in self.sent] == [frame(n).data.hex() for n in names]


async def _sent_once(side: GroundSide, request: Any) -> asyncio.Task[Any]:
    """Start a request; return its task once it has sent its frame."""
    task = asyncio.create_task(request)
    for _ in range(10):
        await asyncio.sleep(0)
        if side.sent:
            break
    return task


# ---------------------------------------------------------------------- (a) what the link sends


def test_a_release_is_the_golden_heartbeat_then_the_golden_release(monkeypatch: pytest.MonkeyPatch) -> None:
    side = GroundSide()
    side.link.lockstep.release(1, 50, 1)
    side.assert_sent("gcs_heartbeat", "lockstep_release")
    assert side.link.lockstep.released_ticks == 50
    signed = GroundSide(monkeypatch, sysid=2, signed=True, link_id=1)  # vehicle 2, the second link
    signed.link.lockstep.release(2, 50, 1)
    assert signed.sent[1].hex() == frame("lockstep_release_signed").data.hex()


@pytest.mark.parametrize(("signed", "sysid", "name"), [(False, 1, "set_attitude_target"),
                                                       (True, 2, "set_attitude_target_signed")])
def test_a_roll_setpoint_is_golden(monkeypatch: pytest.MonkeyPatch, signed: bool, sysid: int, name: str) -> None:
    side = GroundSide(monkeypatch, sysid=sysid, signed=signed, link_id=sysid - 1)
    side.fleet.pin_time(12.5)  # the clock the setpoint is stamped with
    track = side.fleet.track(sysid)
    track.yaw_rad = 1.0
    side.link.send_setpoint(0.35)
    side.assert_sent(name)
    assert list(track.setpoints) == [(12.5, 0.35)] and side.link.setpoints_sent == 1


async def test_the_bring_ups_requests_are_golden_and_so_are_their_answers() -> None:
    msg_id, hz = LinkConfig().rates_hz[0]  # the first rate the bring-up asks for: GLOBAL_POSITION_INT
    side = GroundSide()
    task = await _sent_once(side, side.link.requests.command_ack(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                                 float(msg_id), 1e6 / hz))
    side.assert_sent("command_long_set_message_interval")
    side.receive("command_ack_set_message_interval")
    assert await task == mavlink.MAV_RESULT_ACCEPTED

    side = GroundSide()
    side.receive("vehicle_heartbeat")  # armed: the bring-up keeps the armed flag in DO_SET_MODE
    armed = side.fleet.track(1).base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    task = await _sent_once(side, side.link.requests.command_ack(
        mavlink.MAV_CMD_DO_SET_MODE, float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed), float(MODE_GUIDED)))
    side.assert_sent("command_long_do_set_mode")
    side.receive("command_ack_do_set_mode")
    assert await task == mavlink.MAV_RESULT_ACCEPTED

    side = GroundSide()
    task = await _sent_once(side, side.link.read_param("AIRSPEED_CRUISE"))
    side.assert_sent("param_request_read")
    side.receive("param_value")
    assert await task == 30.0


# ---------------------------------------------------------------------- (b) what the link reads


@pytest.mark.parametrize(("signed", "name"), [(False, "vehicle_heartbeat"), (True, "vehicle_heartbeat_signed")])
async def test_a_golden_heartbeat_identifies_the_vehicle_and_starts_the_bring_up(
        monkeypatch: pytest.MonkeyPatch, signed: bool, name: str) -> None:
    side = GroundSide(monkeypatch, sysid=None, signed=signed)
    link = side.link
    async with asyncio.TaskGroup() as tg:
        link._tg = tg  # what VehicleLink.run provides
        side.receive(name)
        assert (link.sysid, link.autopilot, link.mav_type) == (1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                               mavlink.MAV_TYPE_FIXED_WING)
        assert link.state is LinkState.CONFIGURING and link.codec.counters.rejected == 0
        track = side.fleet.track(1)
        assert (track.custom_mode, track.base_mode) == (12, 217)  # LOITER, armed
        for _ in range(10):
            await asyncio.sleep(0)
        assert link._bringup is not None
        link._bringup.cancel()
    if not signed:  # the bring-up's first frame: the first parameter read, at seq 0
        assert side.sent[0].hex() == frame("param_request_read").data.hex()


@pytest.mark.parametrize("signed", [False, True])
def test_golden_telemetry_reaches_the_fleet(monkeypatch: pytest.MonkeyPatch, signed: bool) -> None:
    side = GroundSide(monkeypatch, signed=signed)
    side.receive("global_position_int_signed" if signed else "global_position_int")
    tr = side.fleet.track(1)
    e, n, u = ORIGIN.geodetic_to_enu(47.3981234, 8.546789, 688.0)
    assert (tr.east, tr.north, tr.alt_m) == pytest.approx((float(e), float(n), float(u)), abs=1e-9)
    assert (tr.vel_n, tr.vel_e, tr.pos_t_s) == (-12.5, 26.75, 12.5)
    assert side.link.codec.counters.rejected == 0 and side.link.frames_rx == 1
    if signed:
        return
    att = frame("attitude").fields
    side.receive("attitude")
    assert (tr.roll_rad, tr.yaw_rad, tr.yaw_rate, tr.att_t_s) == (0.25, 2.0, att["yawspeed"], 12.5)
    side.receive("system_time")
    assert tr.rx_sim_s == 12.5 and tr.clock.running
    side.receive("wind")
    assert side.link.wind_reports == 1
    side.receive("camera_tracking_geo_status")
    (fix,) = side.fleet.drain_fixes()
    assert (fix.sysid, fix.t_s, fix.h_acc_m, fix.vel_acc_mps) == (1, 12.5, 4.5, 1.5)
    assert fix.position == pytest.approx([250.0, -120.0], abs=0.02)  # 1e-7 deg is about 1 cm
    assert fix.velocity is not None and fix.velocity.tolist() == [3.0, -4.0]
    assert side.link.quality.lost == 0 and side.link.frames_rx == 5  # seq 42..46, none lost


def test_the_golden_lockstep_ack_and_held_notice() -> None:
    side = GroundSide(lockstep=True)
    side.receive("lockstep_ack")
    assert side.link.lockstep.acked_ticks == 50
    free = GroundSide()
    free.receive("held_statustext")
    assert free.link.lockstep.held_notices == 1


async def test_a_golden_denial_ends_the_lockstep_handshake() -> None:
    side = GroundSide(lockstep=True)
    link = side.link
    task = await _sent_once(side, link.lockstep.handshake(link.requests, 30.0, 1, link.url))
    assert side.sent[0].hex() == frame("gcs_heartbeat").data.hex()  # then the release of horizon 0
    side.receive("lockstep_denied")
    assert await task is LockstepStatus.DENIED
    assert "is not in lockstep" in (link.lockstep.refusal(1, link.url) or "")
