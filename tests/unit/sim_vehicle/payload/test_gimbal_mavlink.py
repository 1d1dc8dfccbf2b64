"""The gimbal protocol v2 of the simulated vehicles: manager (component 1), device (154), commands, streams."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.gimbal import GIMBAL_COMPID, pointing_quaternion, quaternion_pointing
from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.scenario import load_scenario
from tests.helpers.fleet import PEER, FakeTransport, wired_fleet
from uavworld.camera import NADIR_PITCH, boresight, clamp_tilt, pointing_to

ml = mavlink
ACCEPTED, DENIED, UNSUPPORTED = ml.MAV_RESULT_ACCEPTED, ml.MAV_RESULT_DENIED, ml.MAV_RESULT_UNSUPPORTED
GCS = MavlinkCodec(255, 190)
PITCHYAW = ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW
EARTH = ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK


def make(name: str = "downtown-pointable") -> tuple[SimFleet, list[FakeTransport]]:
    return wired_fleet(SimConfig(scenario=load_scenario(name), count=2))


def run(fleet: SimFleet, seconds: float) -> None:
    for _ in range(int(round(seconds / fleet.world.dt_phys))):
        fleet.tick()


def send(fleet: SimFleet, msg: object, index: int = 0) -> None:
    fleet.on_datagram(index, GCS.encode(msg), PEER)


def command(fleet: SimFleet, cmd: int, *params: float, component: int = 1, index: int = 0) -> None:
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    send(fleet, ml.MAVLink_command_long_message(index + 1, component, cmd, 0, *p), index)


def command_int(fleet: SimFleet, cmd: int, frame: int, p1: float, x: int, y: int, z: float, index: int = 0) -> None:
    send(fleet, ml.MAVLink_command_int_message(index + 1, 1, frame, cmd, 0, 0, p1, 0, 0, 0, x, y, z), index)


def received(tr: FakeTransport, since: int = 0) -> list:
    rx = MavlinkCodec(255, 190)
    return [m for data in tr.sent[since:] for m in rx.parse(data)]


def of(msgs: list, kind: str, component: int | None = None) -> list:
    return [m for m in msgs if m.get_type() == kind and (component is None or m.get_srcComponent() == component)]


def acks(msgs: list, cmd: int) -> list[tuple[int, int]]:
    return [(m.get_srcComponent(), m.result) for m in of(msgs, "COMMAND_ACK") if m.command == cmd]


def angle(y0: float, p0: float, y1: float, p1: float) -> float:
    return math.acos(float(np.clip(boresight(y0, p0) @ boresight(y1, p1), -1.0, 1.0)))


def test_quaternion_round_trips_including_straight_down() -> None:
    for yaw, pitch in ((0.3, -1.0), (2.5, NADIR_PITCH), (-3.0, -0.2), (0.0, -0.5 * math.pi + 1e-7)):
        y, p = quaternion_pointing(pointing_quaternion(yaw, pitch))
        assert (y, p) == pytest.approx((yaw, pitch), abs=1e-6)


def test_pointable_streams_and_who_sends_them() -> None:
    fleet, trs = make()
    run(fleet, 5.0)
    msgs = received(trs[0])
    hb = of(msgs, "HEARTBEAT", GIMBAL_COMPID)
    assert hb and all(m.type == ml.MAV_TYPE_GIMBAL and m.autopilot == ml.MAV_AUTOPILOT_INVALID for m in hb)
    assert len(hb) == pytest.approx(5, abs=1)
    att = of(msgs, "GIMBAL_DEVICE_ATTITUDE_STATUS", GIMBAL_COMPID)
    assert len(att) == pytest.approx(50, abs=1)  # 10 Hz
    assert all(m.flags & ml.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME and m.gimbal_device_id == 0 for m in att)
    assert quaternion_pointing(att[-1].q)[1] == pytest.approx(NADIR_PITCH)  # neutral: straight down
    assert len(of(msgs, "GIMBAL_MANAGER_STATUS", 1)) == pytest.approx(5, abs=1)  # 1 Hz from the autopilot
    assert not of(msgs, "GIMBAL_MANAGER_STATUS", GIMBAL_COMPID)


def test_a_nadir_vehicle_streams_nothing_new_but_answers_as_a_fixed_gimbal() -> None:
    fleet, trs = make("downtown")
    run(fleet, 3.0)
    msgs = received(trs[0])
    assert not [m for m in msgs if m.get_srcComponent() == GIMBAL_COMPID or m.get_type().startswith("GIMBAL")]
    since = len(trs[0].sent)
    command(fleet, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, component=0)
    command(fleet, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, component=GIMBAL_COMPID)
    command(fleet, PITCHYAW, -90.0, 0.0, math.nan, math.nan, EARTH)  # where it looks: accepted, nothing moves
    command(fleet, PITCHYAW, -45.0, 0.0, math.nan, math.nan, EARTH)
    command(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 47.398, 8.546, 0.0)
    command(fleet, ml.MAV_CMD_DO_SET_ROI_NONE)
    msgs = received(trs[0], since)
    info = of(msgs, "GIMBAL_MANAGER_INFORMATION", 1)
    assert len(info) == 1 and info[0].gimbal_device_id == GIMBAL_COMPID
    assert (math.degrees(info[0].pitch_min), math.degrees(info[0].pitch_max)) == pytest.approx((-90.0, -90.0))
    assert info[0].cap_flags == ml.GIMBAL_MANAGER_CAP_FLAGS_HAS_NEUTRAL
    assert acks(msgs, ml.MAV_CMD_REQUEST_MESSAGE) == [(1, ACCEPTED), (GIMBAL_COMPID, ACCEPTED)]
    att = of(msgs, "GIMBAL_DEVICE_ATTITUDE_STATUS", GIMBAL_COMPID)
    assert len(att) == 1 and quaternion_pointing(att[0].q)[1] == pytest.approx(NADIR_PITCH)
    assert acks(msgs, PITCHYAW) == [(1, ACCEPTED), (1, DENIED)]
    assert acks(msgs, ml.MAV_CMD_DO_SET_ROI_LOCATION) == [(1, DENIED)]
    assert acks(msgs, ml.MAV_CMD_DO_SET_ROI_NONE) == [(1, ACCEPTED)]
    np.testing.assert_array_equal(fleet.world.pointing(), [[0.0, NADIR_PITCH]] * 2)


def test_information_on_request_from_manager_and_device() -> None:
    fleet, trs = make()
    command(fleet, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, component=0)
    command(fleet, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION, component=GIMBAL_COMPID)
    command(fleet, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, component=GIMBAL_COMPID)
    msgs = received(trs[0])
    # one answer each: the broadcast request reaches the manager only (camera and device stay quiet)
    assert acks(msgs, ml.MAV_CMD_REQUEST_MESSAGE) == [(1, ACCEPTED), (GIMBAL_COMPID, ACCEPTED), (GIMBAL_COMPID, UNSUPPORTED)]
    info = of(msgs, "GIMBAL_MANAGER_INFORMATION", 1)[0]
    assert (math.degrees(info.pitch_min), math.degrees(info.pitch_max)) == pytest.approx((-90.0, -30.0))
    assert info.cap_flags & ml.GIMBAL_MANAGER_CAP_FLAGS_CAN_POINT_LOCATION_GLOBAL
    assert info.cap_flags & ml.GIMBAL_MANAGER_CAP_FLAGS_SUPPORTS_YAW_IN_EARTH_FRAME
    dev = of(msgs, "GIMBAL_DEVICE_INFORMATION", GIMBAL_COMPID)[0]
    command(fleet, ml.MAV_CMD_REQUEST_MESSAGE, ml.MAVLINK_MSG_ID_CAMERA_INFORMATION, component=100)
    cam = of(received(trs[0]), "CAMERA_INFORMATION", 100)[0]
    assert cam.gimbal_device_id == GIMBAL_COMPID  # the camera names the gimbal it sits on
    assert dev.gimbal_device_id == 0 and math.degrees(dev.pitch_max) == pytest.approx(-30.0)


def test_pitchyaw_is_acked_and_the_attitude_follows_within_the_slew_rate() -> None:
    fleet, trs = make()
    run(fleet, 1.0)
    since = len(trs[0].sent)
    command(fleet, PITCHYAW, -40.0, 120.0, math.nan, math.nan, EARTH)
    run(fleet, 2.0)
    msgs = received(trs[0], since)
    assert acks(msgs, PITCHYAW) == [(1, ACCEPTED)]
    att = [(m.time_boot_ms * 1e-3, *quaternion_pointing(m.q)) for m in of(msgs, "GIMBAL_DEVICE_ATTITUDE_STATUS")]
    rate = math.radians(90.0)
    for (t0, y0, p0), (t1, y1, p1) in zip(att, att[1:], strict=False):
        assert angle(y0, p0, y1, p1) <= rate * (t1 - t0) + 1e-4
    assert att[-1][1:] == pytest.approx((math.radians(120.0), math.radians(-40.0)), abs=1e-5)
    assert angle(0.0, NADIR_PITCH, *att[0][1:]) < math.radians(50.0)  # it had to turn, 50 deg at 90 deg/s
    status = of(msgs, "GIMBAL_MANAGER_STATUS", 1)[-1]
    assert status.flags & ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK and not status.flags & ml.GIMBAL_MANAGER_FLAGS_NEUTRAL


@pytest.mark.parametrize(("params", "why"), [
    ((-10.0, 0.0, math.nan, math.nan, EARTH), "80 deg from straight down, limit 60"),
    ((5.0, 0.0, math.nan, math.nan, EARTH), "above the horizon"),
    ((math.inf, 0.0, math.nan, math.nan, EARTH), "infinite pitch"),
    ((-45.0, -math.inf, math.nan, math.nan, EARTH), "infinite yaw"),
    ((-45.0, 0.0, math.nan, math.nan, math.nan), "NaN flags"),
    ((-45.0, 0.0, math.nan, math.nan, EARTH, 0.0, 7.0), "another gimbal device"),
])
def test_bad_pitchyaw_is_denied_and_changes_nothing(params: tuple[float, ...], why: str) -> None:
    fleet, trs = make()
    command(fleet, PITCHYAW, -60.0, 30.0, math.nan, math.nan, EARTH)
    g = fleet.world.gimbals
    assert g is not None
    before = (g.mode.copy(), g.cmd_yaw.copy(), g.cmd_pitch.copy())
    command(fleet, PITCHYAW, *params)
    assert acks(received(trs[0]), PITCHYAW) == [(1, ACCEPTED), (1, DENIED)], why
    for a, b in zip(before, (g.mode, g.cmd_yaw, g.cmd_pitch), strict=True):
        np.testing.assert_array_equal(a, b)
    assert fleet.vehicles[0].gimbal.refused == 1


def test_roi_location_as_command_int_and_long_and_refusals() -> None:
    fleet, trs = make()
    origin = fleet.origin
    lat, lon, _ = (float(v) for v in origin.enu_to_geodetic(600.0, 900.0, 0.0))
    g = fleet.world.gimbals
    assert g is not None
    command_int(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0,
                round(lat * 1e7), round(lon * 1e7), 1.5)
    np.testing.assert_allclose(g.roi[0], [600.0, 900.0, 1.5], atol=0.02)  # degE7: ~1 cm
    command_int(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, ml.MAV_FRAME_GLOBAL_INT, 0,
                round(lat * 1e7), round(lon * 1e7), origin.alt_m + 3.0)  # AMSL
    np.testing.assert_allclose(g.roi[0], [600.0, 900.0, 3.0], atol=0.02)
    command(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, GIMBAL_COMPID, 0, 0, 0, lat, lon, 2.0)  # long: above home
    np.testing.assert_allclose(g.roi[0], [600.0, 900.0, 2.0], atol=0.5)  # float32 degrees: ~0.4 m
    roi = g.roi[0].copy()
    command(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 91.0, lon, 0.0)
    command(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, lat, math.nan, 0.0)
    command(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, lat + 1.0, lon, 0.0)  # 111 km away
    command(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, lat, lon, math.inf)
    command_int(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, ml.MAV_FRAME_LOCAL_NED, 0, 10, 10, 0.0)
    command_int(fleet, ml.MAV_CMD_DO_SET_ROI_LOCATION, ml.MAV_FRAME_GLOBAL_INT, 99, round(lat * 1e7),
                round(lon * 1e7), 0.0)  # another device
    assert acks(received(trs[0]), ml.MAV_CMD_DO_SET_ROI_LOCATION) == [(1, ACCEPTED)] * 3 + [(1, DENIED)] * 6
    np.testing.assert_array_equal(g.roi[0], roi)
    run(fleet, 3.0)  # tracked: the boresight on the region of interest from where the aircraft is now
    want = clamp_tilt(*pointing_to(fleet.world.positions[0], roi), math.radians(60.0))
    assert angle(*fleet.world.pointing()[0], float(want[0]), float(want[1])) < 1e-6
    command(fleet, ml.MAV_CMD_DO_SET_ROI_NONE)
    run(fleet, 2.0)
    assert fleet.world.pointing()[0, 1] == pytest.approx(NADIR_PITCH)


def test_mavproxy_mount_commands_and_set_attitude_messages() -> None:
    fleet, trs = make()
    g = fleet.world.gimbals
    assert g is not None
    # MAVProxy `gimbal angle 0 -45 30`: DO_MOUNT_CONTROL, yaw from the vehicle's heading
    command(fleet, ml.MAV_CMD_DO_MOUNT_CONTROL, -45.0, 0.0, 30.0, 0, 0, 0, ml.MAV_MOUNT_MODE_MAVLINK_TARGETING)
    run(fleet, 2.0)
    y, p = fleet.world.pointing()[0]
    heading = float(fleet.world.yaw[0])
    assert math.degrees(p) == pytest.approx(-45.0)
    assert math.degrees(math.remainder(y - heading, 2 * math.pi)) == pytest.approx(30.0, abs=1e-6)
    # MAVProxy `gimbal roi LAT LON ALT`: DO_MOUNT_CONTROL in GPS_POINT mode, degE7 in param5/6
    lat, lon, _ = (float(v) for v in fleet.origin.enu_to_geodetic(700.0, 800.0, 0.0))
    command(fleet, ml.MAV_CMD_DO_MOUNT_CONTROL, 0, 0, 0, 0.0, int(lat * 1e7), int(lon * 1e7), ml.MAV_MOUNT_MODE_GPS_POINT)
    np.testing.assert_allclose(g.roi[0, :2], [700.0, 800.0], atol=0.5)
    # MAVProxy `gimbal mode neutral`, `gimbal mode rc` (not a mode this gimbal has)
    command(fleet, ml.MAV_CMD_DO_MOUNT_CONFIGURE, ml.MAV_MOUNT_MODE_NEUTRAL, 1, 1, 1)
    command(fleet, ml.MAV_CMD_DO_MOUNT_CONFIGURE, ml.MAV_MOUNT_MODE_RC_TARGETING, 1, 1, 1)
    msgs = received(trs[0])
    assert acks(msgs, ml.MAV_CMD_DO_MOUNT_CONTROL) == [(1, ACCEPTED)] * 2
    assert acks(msgs, ml.MAV_CMD_DO_MOUNT_CONFIGURE) == [(1, ACCEPTED), (1, DENIED)]
    # MAVProxy `gimbal rate 0 10 0`: GIMBAL_MANAGER_SET_ATTITUDE, NaN quaternion, rad/s
    nan4 = [math.nan] * 4
    send(fleet, ml.MAVLink_gimbal_manager_set_attitude_message(1, 1, 0, 0, nan4, 0.0, math.radians(10.0), 0.0))
    p0 = float(fleet.world.pointing()[0, 1])
    run(fleet, 1.0)
    assert math.degrees(float(fleet.world.pointing()[0, 1]) - p0) == pytest.approx(10.0, abs=0.01)
    # MAVSDK's streamed set_angles: a quaternion, earth frame with YAW_LOCK
    q = pointing_quaternion(math.radians(-100.0), math.radians(-50.0))
    send(fleet, ml.MAVLink_gimbal_manager_set_attitude_message(1, 1, EARTH, GIMBAL_COMPID, list(q), *[math.nan] * 3))
    run(fleet, 2.0)
    assert np.degrees(fleet.world.pointing()[0]) == pytest.approx([-100.0, -50.0], abs=1e-4)  # float32 q
    send(fleet, ml.MAVLink_gimbal_manager_set_attitude_message(1, 1, EARTH, 0, [2.0, 0, 0, 0], *[math.nan] * 3))
    send(fleet, ml.MAVLink_gimbal_manager_set_attitude_message(1, 1, EARTH, 0, nan4, 0.0, math.inf, 0.0))
    assert fleet.vehicles[0].gimbal.messages_rejected == 2
    assert np.degrees(fleet.world.pointing()[0]) == pytest.approx([-100.0, -50.0], abs=1e-4)  # float32 q
    assert fleet.counters(0)["gimbal_rejected"] == 2


def test_intervals_control_and_the_pitchyaw_command_int_rate_form() -> None:
    fleet, trs = make()
    command(fleet, ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, 500_000,
            component=GIMBAL_COMPID)
    command(fleet, ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_HEARTBEAT, 100_000, component=GIMBAL_COMPID)
    command(fleet, ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS, -1)
    # MAVSDK's take_control: CONFIGURE with its own ids in primary and secondary control
    command(fleet, ml.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, 255, 190, 255, 190, 0, 0, GIMBAL_COMPID)
    msgs = received(trs[0])
    assert acks(msgs, ml.MAV_CMD_SET_MESSAGE_INTERVAL) == [(GIMBAL_COMPID, ACCEPTED), (GIMBAL_COMPID, DENIED),
                                                           (1, ACCEPTED)]
    assert acks(msgs, ml.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE) == [(1, ACCEPTED)]
    st = of(msgs, "GIMBAL_MANAGER_STATUS", 1)[-1]
    assert (st.primary_control_sysid, st.primary_control_compid) == (255, 190)
    since = len(trs[0].sent)
    # MAVSDK's set_angular_rates (once): COMMAND_INT, angles NaN, rates deg/s, flags in x
    send(fleet, ml.MAVLink_command_int_message(1, 1, 0, PITCHYAW, 0, 0, math.nan, math.nan, 20.0, 45.0,
                                               EARTH, 0, GIMBAL_COMPID))
    run(fleet, 4.0)
    msgs = received(trs[0], since)
    assert acks(msgs, PITCHYAW) == [(1, ACCEPTED)]
    assert len(of(msgs, "GIMBAL_DEVICE_ATTITUDE_STATUS")) == pytest.approx(8, abs=1)  # 2 Hz now
    assert not of(msgs, "GIMBAL_MANAGER_STATUS")  # switched off
    assert not [m for m in of(msgs, "HEARTBEAT", GIMBAL_COMPID)][5:]  # still 1 Hz
    y, p = fleet.world.pointing()[0]
    assert math.degrees(p) == pytest.approx(-30.0)  # 20 deg/s up from straight down, stopped at the tilt limit


def test_the_gimbal_device_has_a_link_channel_of_its_own_and_speaks_while_held() -> None:
    from sim_vehicle.impairments import parse_link_spec

    sc = load_scenario("downtown-pointable")
    fleet, trs = wired_fleet(SimConfig(scenario=sc, count=1, links=(parse_link_spec("1:loss=0.3"),)))
    run(fleet, 5.0)
    c = fleet.counters(0)
    got = len(of(received(trs[0]), "GIMBAL_DEVICE_ATTITUDE_STATUS", GIMBAL_COMPID))
    assert c["gimbal_link_dropped"] > 0 and got == c["gimbal_tx_frames"] - c["gimbal_link_dropped"] - len(
        of(received(trs[0]), "HEARTBEAT", GIMBAL_COMPID))
    nadir, _ = wired_fleet(SimConfig(scenario=load_scenario("downtown"), count=1, links=(parse_link_spec("1:loss=0.3"),)))
    assert "gimbal_link_dropped" not in nadir.counters(0)  # a nadir run's stats line as it was
    held, htrs = wired_fleet(SimConfig(scenario=sc, count=1, lockstep=True, speedup=0.0))
    before = len(htrs[0].sent)
    held.send_held(notice=False)
    assert [m.get_srcComponent() for m in received(htrs[0], before)] == [1, 100, GIMBAL_COMPID]
