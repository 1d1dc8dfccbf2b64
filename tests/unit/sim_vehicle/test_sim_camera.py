"""The simulated vehicles' camera component (100) in the fleet, and the transitional compid-1 report."""

from __future__ import annotations

import math

import pytest

from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.__main__ import parse_args
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.payload.camera import half_angle_rad
from sim_vehicle.scenario import load_scenario
from tests.helpers.fleet import PEER, FakeTransport, wired_fleet

TRACKING = mavlink.MAVLINK_MSG_ID_CAMERA_TRACKING_GEO_STATUS


def make(**kw) -> tuple[SimFleet, list[FakeTransport]]:
    return wired_fleet(SimConfig(scenario=load_scenario("urban1"), count=3, **kw))


def run(fleet: SimFleet, seconds: float) -> None:
    for _ in range(int(round(seconds / fleet.world.dt_phys))):
        fleet.tick()


def ask(fleet: SimFleet, index: int, component: int, cmd: int, *params: float) -> None:
    gcs = MavlinkCodec(255, 190)
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    fleet.on_datagram(index, gcs.encode(mavlink.MAVLink_command_long_message(index + 1, component, cmd, 0, *p)), PEER)


def received(tr: FakeTransport, since: int = 0) -> list:
    rx = MavlinkCodec(255, 190)
    return [m for data in tr.sent[since:] for m in rx.parse(data)]


def of(msgs: list, component: int, kind: str) -> list:
    return [m for m in msgs if m.get_srcComponent() == component and m.get_type() == kind]


def test_cli_switch_for_the_compid1_report() -> None:
    assert parse_args([]).legacy_camera_report is False
    assert parse_args(["--legacy-camera-report", "on"]).legacy_camera_report is True
    with pytest.raises(SystemExit):
        parse_args(["--legacy-camera-report", "maybe"])


def test_switch_on_both_components_report_the_same_detections() -> None:
    fleet, trs = make(legacy_camera_report=True)
    run(fleet, 10.0)
    msgs = received(trs[2])
    legacy, component = of(msgs, 1, "CAMERA_TRACKING_GEO_STATUS"), of(msgs, 100, "CAMERA_TRACKING_GEO_STATUS")
    assert legacy and component  # UAV 3 starts next to the target
    assert {m.camera_device_id for m in legacy} == {1} and {m.camera_device_id for m in component} == {0}
    # both streams are due in the same ticks: the same fixes (one noise draw per detection)
    assert [(m.lat, m.lon, m.vel_n, m.dist) for m in legacy] == [(m.lat, m.lon, m.vel_n, m.dist) for m in component]
    assert len(of(msgs, 100, "HEARTBEAT")) == pytest.approx(11, abs=1)  # 1 Hz and one to the new peer


def test_a_changed_camera_rate_draws_its_own_fixes_and_leaves_the_autopilot_stream_alone() -> None:
    base, base_trs = make(legacy_camera_report=True)
    run(base, 10.0)
    fleet, trs = make(legacy_camera_report=True)
    ask(fleet, 2, 100, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, TRACKING, 200000)  # the camera at 5 Hz
    run(fleet, 10.0)
    msgs = received(trs[2])
    component = of(msgs, 100, "CAMERA_TRACKING_GEO_STATUS")
    legacy = of(msgs, 1, "CAMERA_TRACKING_GEO_STATUS")
    assert len(component) > len(legacy) > 0
    assert len(legacy) == len(of(received(base_trs[2]), 1, "CAMERA_TRACKING_GEO_STATUS"))


def test_switch_off_only_the_camera_component_reports() -> None:
    fleet, trs = make(legacy_camera_report=False)
    ask(fleet, 2, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, TRACKING, 500000)  # to the autopilot: ArduPlane's DENIED
    ask(fleet, 2, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, TRACKING)
    ask(fleet, 2, 100, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, TRACKING, 500000)
    run(fleet, 10.0)
    msgs = received(trs[2])
    acks = [(m.get_srcComponent(), m.command, m.result) for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert (1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_DENIED) in acks
    assert (100, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED) in acks
    assert [m.interval_us for m in of(msgs, 1, "MESSAGE_INTERVAL")] == [0]  # not available
    assert not of(msgs, 1, "CAMERA_TRACKING_GEO_STATUS")
    assert 1 <= len(of(msgs, 100, "CAMERA_TRACKING_GEO_STATUS")) <= 21


def test_camera_information_follows_cam_fov_half_deg_and_requests_reach_only_the_camera() -> None:
    fleet, trs = make()
    gcs = MavlinkCodec(255, 190)
    fleet.on_datagram(0, gcs.encode(mavlink.MAVLink_param_set_message(1, 1, b"CAM_FOV_HALF_DEG", 30.0,
                                                                      mavlink.MAV_PARAM_TYPE_REAL32)), PEER)
    ask(fleet, 0, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION)
    msgs = received(trs[0])
    (info,) = of(msgs, 100, "CAMERA_INFORMATION")
    assert math.degrees(half_angle_rad(info.focal_length, info.sensor_size_h)) == pytest.approx(30.0, abs=1e-5)
    acks = [(m.get_srcComponent(), m.command) for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert acks == [(100, mavlink.MAV_CMD_REQUEST_MESSAGE)]  # the autopilot does not answer it too
    assert fleet.vehicles[0].counters.other_component == 0
    assert fleet.counters(0)["camera_commands"] == 1 and fleet.counters(0)["camera_tx_frames"] >= 2


def test_with_signing_the_camera_signs_its_own_stream_and_answers_only_signed_commands() -> None:
    from protocol.mavlink_codec import signing_key

    key = signing_key("cotrack")
    fleet, trs = make(signing_key=key)
    gcs = MavlinkCodec(255, 190)
    cmd = mavlink.MAVLink_command_long_message(1, 100, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0, 0, 0)
    fleet.on_datagram(0, gcs.encode(cmd), PEER)  # unsigned: rejected by the vehicle's codec
    assert fleet.counters(0)["camera_commands"] == 0
    fleet.on_datagram(0, MavlinkCodec(255, 190, key=key).encode(cmd, 1.8e9), PEER)
    run(fleet, 2.0)
    signed = MavlinkCodec(255, 190, key=key)
    msgs = [m for d in trs[0].sent for m in signed.parse(d)]
    assert signed.counters.unsigned == signed.counters.bad_signature == 0
    camera = [m.get_type() for m in msgs if m.get_srcComponent() == 100]
    assert "CAMERA_INFORMATION" in camera and camera.count("HEARTBEAT") >= 1
