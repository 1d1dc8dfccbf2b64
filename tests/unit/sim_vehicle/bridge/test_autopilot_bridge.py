"""sim_vehicle.bridge.autopilot / fleet without sockets: identity, camera, routing, truth into the world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.endpoints import parse_endpoint
from protocol.mavlink_codec import MavlinkCodec, mavlink, signing_key
from sim_vehicle.bridge.autopilot import FALLBACK_STREAMS, REQUEST_RETRY_S, TRUTH_STREAMS
from sim_vehicle.bridge.fleet import BridgeFleet
from sim_vehicle.config import SimConfig
from sim_vehicle.scenario import load_scenario
from tests.helpers.fleet import FakeTransport

GCS = ("127.0.0.1", 5000)
SC = load_scenario("urban1")
SYSID = 7


class Autopilot:
    """What an ArduPilot sends over its link, and what the bridge wrote to it."""

    def __init__(self, key: bytes | None = None) -> None:
        self.tx = MavlinkCodec(SYSID, 1, key=key)
        self.written: list[bytes] = []

    def write(self, data: bytes) -> bool:
        self.written.append(data)
        return True

    def frame(self, msg) -> bytes:
        return self.tx.encode(msg, 1.8e9)

    def received(self) -> list:
        rx = MavlinkCodec(SYSID, 1)
        return [m for d in self.written for m in rx.parse(d)]


def heartbeat() -> object:
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             81, 15, 4, 3)


def make(key: bytes | None = None, n: int = 1) -> tuple[BridgeFleet, list[Autopilot], list[FakeTransport]]:
    eps = tuple(parse_endpoint(f"tcp:127.0.0.1:{5762 + 10 * i}") for i in range(n))
    fleet = BridgeFleet(SimConfig(scenario=SC, count=n, autopilots=eps, signing_key=key))
    aps, trs = [], []
    for b in fleet.bridges:
        aps.append(Autopilot())
        trs.append(FakeTransport())
        b.ap_write, b.udp, b.unix_clock = aps[-1].write, trs[-1], (lambda: 1.8e9)
        b.connected(0.0)
    return fleet, aps, trs


def gcs_msgs(tr: FakeTransport, since: int = 0) -> list:
    rx = MavlinkCodec(255, 190)
    return [m for d in tr.sent[since:] for m in rx.parse(d)]


def test_identity_from_the_heartbeat_then_the_camera_asks_for_the_truth_streams() -> None:
    fleet, (ap,), _ = make()
    b = fleet.bridges[0]
    b.request_streams(0.0)
    assert b.sysid is None and ap.written == []  # nothing to ask before the sysid is known
    b.on_autopilot_bytes(ap.frame(heartbeat()), 0.0)
    assert b.sysid == SYSID and b.autopilot_type == (3, 1)
    (intro,) = ap.received()  # the camera introduces itself, to every link
    assert (intro.get_type(), intro.get_srcComponent(), intro.type) == ("HEARTBEAT", 100, mavlink.MAV_TYPE_CAMERA)
    b.request_streams(0.0)
    reqs = ap.received()[1:]
    assert {(m.get_srcSystem(), m.get_srcComponent(), m.target_system, m.target_component) for m in reqs} == {
        (SYSID, 100, SYSID, 1)}
    assert sorted((int(m.param1), m.param2) for m in reqs) == sorted((mid, 1e6 / hz) for mid, hz in TRUTH_STREAMS)
    b.request_streams(1.0)
    assert len(ap.received()) == 1 + len(reqs)  # retried only after REQUEST_RETRY_S
    b.request_streams(REQUEST_RETRY_S)  # no SIM_STATE came: ask for the other sources too
    again = ap.received()[1 + len(reqs):]
    assert sorted(int(m.param1) for m in again) == sorted(mid for mid, _ in TRUTH_STREAMS + FALLBACK_STREAMS)


def test_autopilot_frames_reach_the_ground_station_byte_for_byte_signed_too_and_acks_to_the_camera_stay() -> None:
    fleet, (ap,), (tr,) = make()
    b = fleet.bridges[0]
    signed_ap = Autopilot(key=signing_key("the autopilot's own key"))
    b.on_gcs_datagram(MavlinkCodec(255, 190).encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), GCS, 0.0)
    hb = ap.frame(heartbeat())
    status = signed_ap.frame(mavlink.MAVLink_sys_status_message(0, 0, 0, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0))
    b.on_autopilot_bytes(hb + status[:7], 0.0)  # a TCP stream cut anywhere
    b.on_autopilot_bytes(status[7:], 0.0)
    assert [f for f in tr.sent if f in (hb, status)] == [hb, status]  # unchanged: same seq, same signature
    assert len(tr.sent) == 3  # and the camera's first heartbeat
    mark = len(tr.sent)
    b.on_autopilot_bytes(ap.frame(mavlink.MAVLink_command_ack_message(511, 0, 0, 0, SYSID, 100)), 0.0)
    assert tr.sent[mark:] == []  # the answer to the camera's stream request is not the GCS's business


def test_ground_station_frames_reach_the_autopilot_unchanged_and_the_camera_answers_for_itself() -> None:
    fleet, (ap,), (tr,) = make()
    b = fleet.bridges[0]
    b.on_autopilot_bytes(ap.frame(heartbeat()), 0.0)
    gcs = MavlinkCodec(255, 190, key=signing_key("the GCS's key"))
    param = gcs.encode(mavlink.MAVLink_param_request_read_message(SYSID, 1, b"AIRSPEED_CRUISE", -1), 1.8e9)
    b.on_gcs_datagram(param, GCS, 0.0)
    assert param in ap.written  # byte for byte
    n_ap = len(ap.written)
    ask = gcs.encode(mavlink.MAVLink_command_long_message(SYSID, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                         mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0, 0, 0),
                     1.8e9)
    b.on_gcs_datagram(ask, GCS, 0.0)
    assert ask not in ap.written[n_ap:]  # addressed to component 100: not the autopilot's
    msgs = gcs_msgs(tr)
    assert msgs[0].get_type() == "HEARTBEAT" and msgs[0].get_srcComponent() == 100  # to the new peer at once
    ack, info = msgs[-2:]
    assert (ack.get_srcSystem(), ack.get_srcComponent(), ack.result) == (SYSID, 100, mavlink.MAV_RESULT_ACCEPTED)
    assert (ack.target_system, ack.target_component) == (255, 190)
    assert info.get_type() == "CAMERA_INFORMATION"
    assert math.degrees(math.atan(info.sensor_size_h / (2 * info.focal_length))) == pytest.approx(
        SC.sensor.fov_half_angle_deg, abs=1e-4)


def test_with_a_signing_key_the_camera_signs_and_ignores_unsigned_commands() -> None:
    key = signing_key("cotrack")
    fleet, (ap,), (tr,) = make(key=key)
    b = fleet.bridges[0]
    b.on_autopilot_bytes(ap.frame(heartbeat()), 0.0)
    cmd = mavlink.MAVLink_command_long_message(SYSID, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0, 0, 0)
    b.on_gcs_datagram(MavlinkCodec(255, 190).encode(cmd), GCS, 0.0)
    assert b.camera is not None and b.camera.counters.commands == 0
    b.on_gcs_datagram(MavlinkCodec(255, 190, key=key).encode(cmd, 1.8e9), GCS, 0.0)
    assert b.camera.counters.commands == 1
    signed = [m for m in MavlinkCodec(255, 190, key=key).parse(b"".join(tr.sent)) if m.get_srcComponent() == 100]
    assert [m.get_type() for m in signed] == ["HEARTBEAT", "COMMAND_ACK", "CAMERA_INFORMATION"]  # all signed


def _sim_state(lat_deg: float, lon_deg: float, alt_m: float, yaw: float) -> object:
    return mavlink.MAVLink_sim_state_message(1, 0, 0, 0, 0.1, 0.0, yaw, 0, 0, -9.8, 0, 0, 0, lat_deg * 1e7,
                                             lon_deg * 1e7, alt_m, 0, 0, 0, 0, 0, round(lat_deg * 1e7),
                                             round(lon_deg * 1e7))


def test_the_world_follows_the_autopilots_truth_and_the_camera_reports_what_it_sees(tmp_path) -> None:
    fleet, (ap,), (tr,) = make()
    b = fleet.bridges[0]
    b.on_gcs_datagram(MavlinkCodec(255, 190).encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), GCS, 0.0)
    b.on_autopilot_bytes(ap.frame(heartbeat()), 0.0)
    fleet.start()
    tgt, _ = fleet.world.target_state()
    dt = fleet.world.dt_phys
    boot0 = 500.0
    for k in range(250):  # 12.5 s of the autopilot's clock at 20 Hz, ahead of the world by boot0
        tb = boot0 + k * 0.05
        east = float(tgt[0]) + 30.0 * (k * 0.05) - 75.0  # flies over the target at 30 m/s, 200 m up
        lat, lon, alt = (float(v) for v in fleet.origin.enu_to_geodetic(east, float(tgt[1]), 200.0))
        msgs = [mavlink.MAVLink_attitude_message(round(tb * 1000), 0.1, 0, 1.5, 0, 0, 0), _sim_state(lat, lon, alt, 1.5)]
        b.on_autopilot_bytes(b"".join(ap.frame(m) for m in msgs), k * 0.05)
        while fleet.world.t_s + dt <= k * 0.05 + 1e-9:
            fleet.tick()
    w = fleet.world
    assert b.track.source == "SIM_STATE"
    # the world shows the autopilot 0.1 s in its past (TRUTH_DELAY_S): east(t - 0.1)
    expect_e = float(tgt[0]) + 30.0 * (w.t_s - 0.1) - 75.0
    assert w.east[0] == pytest.approx(expect_e, abs=0.05) and w.altitude[0] == pytest.approx(200.0, abs=0.1)
    assert w.roll[0] == pytest.approx(0.1, abs=1e-6) and w.yaw[0] == pytest.approx(1.5, abs=1e-6)
    reports = [m for m in gcs_msgs(tr) if m.get_type() == "CAMERA_TRACKING_GEO_STATUS"]
    assert reports and {(m.get_srcSystem(), m.get_srcComponent(), m.camera_device_id) for m in reports} == {
        (SYSID, 100, 0)}
    assert len(reports) <= 12.5 * SC.sensor.report_rate_hz + 1
    assert b.how["interpolated"] > 0.9 * fleet.ticks


def test_a_slower_autopilot_slows_the_world_instead_of_freezing_in_it() -> None:
    fleet, (ap,), _ = make()
    b = fleet.bridges[0]
    b.on_autopilot_bytes(ap.frame(heartbeat()), 0.0)
    fleet.start()
    tgt, _ = fleet.world.target_state()
    dt = fleet.world.dt_phys
    rate = 0.8  # the autopilot's clock runs at 0.8 of the world's nominal pace (a loaded machine)
    for k in range(400):  # 20 wall-equivalent seconds: a 20 Hz truth sample every 0.05 s of wall
        wall = k * 0.05
        tb = 100.0 + rate * wall
        lat, lon, alt = (float(v) for v in fleet.origin.enu_to_geodetic(float(tgt[0]) + 30.0 * tb, 0.0, 200.0))
        msgs = [mavlink.MAVLink_attitude_message(round(tb * 1000), 0.0, 0, 1.5, 0, 0, 0), _sim_state(lat, lon, alt, 1.5)]
        b.on_autopilot_bytes(b"".join(ap.frame(m) for m in msgs), fleet.world.t_s, wall)
        target = min(wall, fleet.horizon(wall))  # what free_loop allows at speed-up 1
        while fleet.world.t_s + dt <= target + 1e-9:
            fleet.tick()
    assert fleet.world.t_s < 0.9 * 20.0  # slowed down with the autopilot (at most 5 % ahead of it)
    assert b.how["held"] <= 5 and b.how["extrapolated"] <= 0.05 * fleet.ticks  # never frozen
    # silent autopilots hold nothing back
    assert fleet.horizon(20.0 + 5.0) == math.inf


def test_target_start_engaged_holds_the_target_until_every_vehicle_has_a_setpoint() -> None:
    eps = tuple(parse_endpoint(f"tcp:127.0.0.1:{5762 + 10 * i}") for i in range(2))
    fleet = BridgeFleet(SimConfig(scenario=SC, count=2, autopilots=eps, target_start="engaged"))
    gcs = MavlinkCodec(255, 190)
    for i, b in enumerate(fleet.bridges):
        tx = MavlinkCodec(SYSID + i, 1)
        b.ap_write, b.udp, b.unix_clock = (lambda d: True), FakeTransport(), (lambda: 1.8e9)
        b.connected(0.0)
        b.on_autopilot_bytes(tx.encode(heartbeat(), 1.8e9), 0.0)
    fleet.start()
    start, _ = fleet.world.target_state()

    def setpoint(sysid: int) -> bytes:
        return gcs.encode(mavlink.MAVLink_set_attitude_target_message(0, sysid, 1, 0b0100_0111,
                                                                      [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5))

    for _ in range(50):
        fleet.tick()
    fleet.bridges[0].on_gcs_datagram(setpoint(SYSID), GCS, 1.0)
    fleet.bridges[1].on_gcs_datagram(setpoint(SYSID + 5), GCS, 1.0)  # another system's: not this vehicle's
    for _ in range(50):
        fleet.tick()
    pos, vel = fleet.world.target_state()
    assert fleet.world.target_started_s is None and pos.tolist() == start.tolist() and not vel.any()
    fleet.bridges[1].on_gcs_datagram(setpoint(SYSID + 1), GCS, 2.0)
    fleet.tick()
    t0 = fleet.world.target_started_s
    assert t0 == pytest.approx(101 * fleet.world.dt_phys)
    for _ in range(50):
        fleet.tick()
    pos, vel = fleet.world.target_state()
    np.testing.assert_allclose(pos, fleet.world.route.state_at(50 * fleet.world.dt_phys)[0], atol=1e-9)
    assert np.hypot(*(pos - start)) > 5.0


def test_target_start_engaged_needs_autopilots() -> None:
    with pytest.raises(ValueError, match="needs --autopilot"):
        SimConfig(scenario=SC, count=1, target_start="engaged")
    with pytest.raises(ValueError, match="must be one of"):
        SimConfig(scenario=SC, count=1, target_start="later")
