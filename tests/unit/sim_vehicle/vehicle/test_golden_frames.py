"""The simulated vehicle against the golden MAVLink frames (``tests/fixtures/mavlink/frames.json``).

(a) What the vehicle builds, from fixed inputs, encoded by the vehicle's codec, is byte for byte
the frame pymavlink made from the golden field values: the telemetry builders, the state-based
messages, the camera report, and every answer the vehicle gives to a golden request.
(b) The golden frames of what ground stations send (cotrack's and other tools') go through the
fleet's real receive path (``SimFleet.on_datagram``: codec, lockstep gate, vehicle handlers)
and do what the fields say.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.fleet import SimConfig, SimFleet
from sim_vehicle.payload.camera import tracking_geo_status
from sim_vehicle.scenario import load_scenario
from sim_vehicle.vehicle import telemetry as tm
from sim_vehicle.vehicle.messages import MSG_AUTOPILOT_VERSION, MSG_GPS_GLOBAL_ORIGIN
from sim_vehicle.vehicle.modes import Mode
from sim_vehicle.wind_estimate import WindEstimate
from sim_vehicle.world import Detection
from tests.helpers.fleet import PEER
from tests.helpers.golden import encode_as, frame, signing

BOOT_UNIX_S = 1_800_000_000.0
T_S = 12.5  # the golden telemetry's sim time

#: The fleet state the golden telemetry frames were made from (vehicle 0 of one).
SNAPSHOT = tm.FleetSnapshot(
    t_s=T_S, time_boot_ms=12500, lat_e7=[473981234], lon_e7=[85467890], alt_mm=[688000], rel_alt_mm=[200000],
    east=[120.5], north=[-340.25], alt_m=[200.0], vn=[-12.5], ve=[26.75], yaw=[2.0], roll=[0.25],
    rollspeed=[0.125], yaw_rate=[0.0625], airspeed=[30.0], groundspeed=[29.5])


class VehicleSide:
    """urban1's simulated fleet, fed golden frames as datagrams from one ground station.

    Every message a vehicle sends is recorded (``answers``) instead of going to a socket;
    :meth:`wire` encodes one the way the golden frame was, with a fresh codec of that vehicle.
    """

    def __init__(self, *, count: int = 1, signed: bool = False, lockstep: bool = False, **params: float) -> None:
        self.cfg = SimConfig(scenario=load_scenario("urban1"), count=count, seed=0, lockstep=lockstep,
                             speedup=0.0 if lockstep else 1.0, params=params,
                             signing_key=signing()[0] if signed else None)
        self.fleet = SimFleet(self.cfg, boot_unix_s=BOOT_UNIX_S)
        self.answers: list[list[Any]] = [[] for _ in range(count)]
        self.fleet.send = self._record  # type: ignore[method-assign]

    def _record(self, index: int, msgs: list[Any], *, impaired: bool = True) -> None:
        self.answers[index].extend(msgs)

    @property
    def vehicle(self) -> Any:
        return self.fleet.vehicles[0]

    def receive(self, name: str, index: int = 0) -> list[Any]:
        """Deliver golden frame ``name`` to vehicle ``index``; what it answered (oldest first)."""
        before = len(self.answers[index])
        self.fleet.on_datagram(index, frame(name).data, PEER)
        return self.answers[index][before:]

    def wire(self, msg: Any, name: str, index: int = 0) -> bytes:
        """``msg`` as vehicle ``index`` would put it on the wire in golden frame ``name``'s place."""
        return encode_as(SimFleet(self.cfg, boot_unix_s=BOOT_UNIX_S).codecs[index], msg, frame(name))

    def assert_golden(self, msg: Any, name: str, index: int = 0) -> None:
        assert msg is not None and msg.get_type() == frame(name).message, msg
        assert self.wire(msg, name, index).hex() == frame(name).data.hex(), f"{name}: {msg}"


def one(msgs: list[Any], kind: str) -> Any:
    found = [m for m in msgs if m.get_type() == kind]
    assert len(found) == 1, f"expected one {kind} in {[m.get_type() for m in msgs]}"
    return found[0]


# ---------------------------------------------------------------------- (a) what the vehicle builds


@pytest.mark.parametrize(("name", "build"), [
    ("gps_raw_int", tm.build_gps_raw_int), ("global_position_int", tm.build_global_position_int),
    ("local_position_ned", tm.build_local_position_ned), ("attitude", tm.build_attitude),
    ("vfr_hud", tm.build_vfr_hud),
])
def test_telemetry_builders_make_the_golden_frames(name: str, build: Any) -> None:
    VehicleSide().assert_golden(build(SNAPSHOT, 0), name)


def test_system_time_wind_and_the_signed_position_are_golden() -> None:
    side = VehicleSide()
    side.assert_golden(tm.build_system_time(SNAPSHOT, BOOT_UNIX_S), "system_time")
    # an estimate that knows the wind exactly: 6 m/s blowing west, so it comes from the east (90 deg)
    estimate = WindEstimate((-6.0, 0.0), 1, noise_std_mps=0.0, settle_s=0.0, rng=np.random.default_rng(0))
    side.assert_golden(tm.build_wind(estimate, 0), "wind")
    VehicleSide(signed=True).assert_golden(tm.build_global_position_int(SNAPSHOT, 0), "global_position_int_signed")


@pytest.mark.parametrize(("name", "mid"), [
    ("vehicle_heartbeat", tm.MSG_HEARTBEAT), ("sys_status", tm.MSG_SYS_STATUS),
    ("home_position", tm.MSG_HOME_POSITION), ("gps_global_origin", MSG_GPS_GLOBAL_ORIGIN),
    ("extended_sys_state", tm.MSG_EXTENDED_SYS_STATE), ("mission_current", tm.MSG_MISSION_CURRENT),
    ("autopilot_version", MSG_AUTOPILOT_VERSION),
])
def test_a_fresh_vehicle_builds_the_golden_state_messages(name: str, mid: int) -> None:
    side = VehicleSide()
    side.assert_golden(side.vehicle.build_message(mid, T_S), name)


def test_the_signed_heartbeat_and_the_camera_report_are_golden() -> None:
    signed = VehicleSide(signed=True)
    signed.assert_golden(signed.vehicle.build_message(tm.MSG_HEARTBEAT, T_S), "vehicle_heartbeat_signed")
    side = VehicleSide()
    det = Detection(0, T_S, np.array([250.0, -120.0]), np.array([3.0, -4.0]), h_acc_m=4.5, vel_acc_mps=1.5,
                    distance_m=212.5)
    side.assert_golden(side.vehicle.camera_report(det), "camera_tracking_geo_status")
    msg = tracking_geo_status(det, side.vehicle.origin, camera_device_id=0)  # the camera component's
    golden = frame("camera_tracking_geo_status_camera")
    codec = SimFleet(side.cfg, boot_unix_s=BOOT_UNIX_S).camera_codecs[0]
    assert encode_as(codec, msg, golden).hex() == golden.data.hex()


def test_a_held_lockstep_fleet_sends_the_golden_heartbeat_and_notice() -> None:
    side = VehicleSide(lockstep=True)
    side.fleet.send_held(notice=True)
    hb, text = side.answers[0]
    codec = SimFleet(side.cfg, boot_unix_s=BOOT_UNIX_S).codecs[0]  # one send: seq 0, then 1
    assert codec.encode(hb).hex() == frame("vehicle_heartbeat").data.hex()
    assert codec.encode(text).hex() == frame("held_statustext").data.hex()


# ---------------------------------------------------------------------- (b) ground station -> vehicle


def test_cotracks_bring_up_requests_get_golden_answers() -> None:
    side = VehicleSide()
    out = side.receive("param_request_read")
    side.assert_golden(one(out, "PARAM_VALUE"), "param_value")
    assert one(out, "HEARTBEAT").get_type() == "HEARTBEAT"  # a new peer is greeted at once
    out = side.receive("command_long_set_message_interval")
    side.assert_golden(one(out, "COMMAND_ACK"), "command_ack_set_message_interval")
    assert side.vehicle.schedule.interval_us(33) == 100_000  # GLOBAL_POSITION_INT at 10 Hz
    out = side.receive("command_long_do_set_mode")
    side.assert_golden(one(out, "COMMAND_ACK"), "command_ack_do_set_mode")
    assert side.vehicle.mode == Mode.GUIDED and one(out, "HEARTBEAT").custom_mode == Mode.GUIDED


def test_a_golden_roll_setpoint_is_flown_in_guided() -> None:
    side = VehicleSide()
    side.vehicle.set_mode(Mode.GUIDED, 0.0)
    assert side.receive("set_attitude_target") == [one(side.answers[0], "HEARTBEAT")]  # no answer but the greeting
    v = side.vehicle
    assert v.counters.setpoints_ok == 1 and v.att_roll == pytest.approx(0.35, abs=1e-6)
    signed = VehicleSide(count=2, signed=True)
    for vehicle in signed.fleet.vehicles:
        vehicle.set_mode(Mode.GUIDED, 0.0)
    signed.receive("set_attitude_target_signed", index=1)
    assert signed.fleet.vehicles[1].counters.setpoints_ok == 1 and signed.fleet.codecs[1].counters.rejected == 0
    # the same setpoint unsigned on the signed link is dropped and reported in SYS_STATUS
    assert signed.receive("set_attitude_target") == []
    counters = signed.fleet.vehicles[0].counters
    assert counters.setpoints_ok == counters.setpoints_ignored == counters.setpoints_rejected == 0
    status = signed.fleet.vehicles[0].build_message(tm.MSG_SYS_STATUS, 0.0)
    assert (status.errors_comm, status.errors_count3) == (1, 1)


def test_the_golden_release_paces_a_lockstep_fleet_and_gets_the_golden_ack() -> None:
    side = VehicleSide(lockstep=True)
    side.receive("lockstep_release")  # up to 50 ticks, after decision 1
    assert side.fleet.gate.pending(0) == 1 and side.fleet.lockstep_target() == 50
    while side.fleet.ticks < side.fleet.lockstep_target():
        side.fleet.tick()
    acks = [m for m in side.answers[0] if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1
    side.assert_golden(acks[0], "lockstep_ack")
    free = VehicleSide()  # a free-running simulator denies it
    free.assert_golden(one(free.receive("lockstep_release"), "COMMAND_ACK"), "lockstep_denied")
    signed = VehicleSide(count=2, signed=True, lockstep=True)
    signed.receive("lockstep_release_signed", index=1)
    assert signed.fleet.gate.pending(1) == 1 and signed.fleet.gate.horizon[1] == 50


def test_the_golden_gcs_heartbeat_feeds_the_gcs_failsafe() -> None:
    heard = VehicleSide(FS_GCS_ENABL=1.0)
    heard.receive("gcs_heartbeat")
    assert PEER in heard.fleet.peers[0]
    assert any("GCS failsafe on" in m.text for m in heard.vehicle.nav_update(6.0) if m.get_type() == "STATUSTEXT")
    never = VehicleSide(FS_GCS_ENABL=1.0)  # no heartbeat from sysid 255 ever: no failsafe to declare
    assert never.vehicle.nav_update(6.0) == []


def test_other_ground_stations_commands_and_parameters() -> None:
    side = VehicleSide()
    out = side.receive("command_long_get_message_interval")
    assert one(out, "COMMAND_ACK").result == ml.MAV_RESULT_ACCEPTED
    side.assert_golden(one(out, "MESSAGE_INTERVAL"), "message_interval")
    values = [m for m in side.receive("param_request_list") if m.get_type() == "PARAM_VALUE"]
    assert len(values) == 16
    side.assert_golden(values[3], "param_value")
    (echo,) = [m for m in side.receive("param_set") if m.get_type() == "PARAM_VALUE"]
    assert (echo.param_id, echo.param_value, echo.param_index) == ("ROLL_LIMIT_DEG", 35.0, 2)
    assert side.fleet.world.roll_limit[0] == pytest.approx(math.radians(35.0))
    out = side.receive("request_data_stream")  # EXTRA1 (ATTITUDE) at 4 Hz
    assert side.vehicle.schedule.interval_us(tm.MSG_ATTITUDE) == 250_000
    out = side.receive("command_int_do_reposition")
    assert (one(out, "COMMAND_ACK").command, one(out, "COMMAND_ACK").result) == (192, ml.MAV_RESULT_ACCEPTED)
    origin = side.fleet.origin
    point = origin.geodetic_to_enu(47.399, 8.547, origin.alt_m)[:2]
    assert side.vehicle.mode == Mode.GUIDED
    assert side.vehicle.guided_center == pytest.approx((float(point[0]), float(point[1])), abs=1e-6)


def test_other_ground_stations_modes_sticks_and_guided_targets() -> None:
    side = VehicleSide()
    ack = one(side.receive("set_mode"), "COMMAND_ACK")
    assert (ack.command, ack.result) == (ml.MAVLINK_MSG_ID_SET_MODE, ml.MAV_RESULT_ACCEPTED)
    assert side.vehicle.mode == Mode.FBWA
    side.receive("rc_channels_override")  # channel 1 at 1750: half right stick
    assert side.vehicle.stick == 0.5
    side.receive("manual_control")  # y = -400: 40 % left
    assert side.vehicle.stick == -0.4
    guided = VehicleSide()
    guided.vehicle.set_mode(Mode.GUIDED, 0.0)
    guided.receive("set_position_target_global_int")
    origin: GeoOrigin = guided.fleet.origin
    e, n, _ = origin.geodetic_to_enu(47.399, 8.547, origin.alt_m)
    assert guided.vehicle.guided_center == pytest.approx((float(e), float(n)), abs=1e-6)
    fly_here = VehicleSide()
    ack = one(fly_here.receive("mission_item_guided"), "MISSION_ACK")
    assert ack.type == ml.MAV_MISSION_ACCEPTED and fly_here.vehicle.mode == Mode.GUIDED
    e, n, _ = origin.geodetic_to_enu(473989983e-7, 85469999e-7, origin.alt_m)  # the float32 degrees, in degE7
    assert fly_here.vehicle.guided_center == pytest.approx((float(e), float(n)), abs=1e-6)


def test_timesync_and_ftp_answers_are_golden() -> None:
    side = VehicleSide()
    side.fleet.world.step(2.5)
    side.assert_golden(one(side.receive("timesync_request"), "TIMESYNC"), "timesync_reply")
    side.assert_golden(one(side.receive("file_transfer_protocol_list"), "FILE_TRANSFER_PROTOCOL"),
                       "file_transfer_protocol_nak")


def test_a_golden_mission_upload_download_and_flight() -> None:
    side = VehicleSide()
    side.assert_golden(one(side.receive("mission_count"), "MISSION_REQUEST_INT"), "mission_request_int_vehicle")
    assert one(side.receive("mission_item_int_0"), "MISSION_REQUEST_INT").seq == 1
    side.assert_golden(one(side.receive("mission_item_int_1"), "MISSION_ACK"), "mission_ack_vehicle")
    mission = side.vehicle.mission.mission
    assert [(it.seq, it.x, it.y, it.z) for it in mission] == [(0, 473977420, 85455940, 0.0),
                                                              (1, 473990000, 85470000, 120.0)]
    side.assert_golden(one(side.receive("mission_request_list"), "MISSION_COUNT"), "mission_count_vehicle")
    side.assert_golden(one(side.receive("mission_request_int"), "MISSION_ITEM_INT"), "mission_item_int_vehicle")
    side.assert_golden(one(side.receive("mission_request"), "MISSION_ITEM"), "mission_item_vehicle")
    current = one(side.receive("mission_set_current"), "MISSION_CURRENT")
    assert (current.seq, current.total) == (1, 2)
    # AUTO flies item 1; where it is reached, the vehicle reports it
    v = side.vehicle
    v.set_mode(Mode.AUTO, 0.0)
    waypoint = v.item_position(mission[1])
    step = v.auto.step(1.0, waypoint, v.params["WP_RADIUS"], v.loiter_radius(), 30.0)
    side.assert_golden(one(step.messages, "MISSION_ITEM_REACHED"), "mission_item_reached")
    ack = one(side.receive("mission_clear_all"), "MISSION_ACK")
    assert ack.type == ml.MAV_MISSION_ACCEPTED and v.mission.mission == []


def test_a_cancelled_golden_upload_takes_no_more_items() -> None:
    side = VehicleSide()
    side.receive("mission_count")
    assert side.receive("mission_ack_cancel") == []
    ack = one(side.receive("mission_item_int_0"), "MISSION_ACK")
    assert ack.type == ml.MAV_MISSION_ERROR and side.vehicle.mission.mission == []


# ---------------------------------------------------------------------- (c) the gimbal (docs/interop.md §10)


def pointable_fleet() -> SimFleet:
    return SimFleet(SimConfig(scenario=load_scenario("downtown-pointable"), count=1, seed=0), boot_unix_s=BOOT_UNIX_S)


def test_the_gimbal_device_and_manager_build_the_golden_frames() -> None:
    fleet = pointable_fleet()
    g = fleet.world.gimbals
    assert g is not None
    g.set_angles(0, 1.0, -0.5)  # earth frame: YAW_LOCK
    g.yaw[0], g.pitch[0], g.pitch_speed[0], g.yaw_speed[0] = 1.0, -0.5, 0.25, -0.5
    fleet.world.yaw[0], fleet.world.yaw_rate[0] = 2.0, 0.125
    att = fleet.gimbals[0].attitude(T_S)
    gf = frame("gimbal_device_attitude_status")
    assert encode_as(SimFleet(fleet.cfg, boot_unix_s=BOOT_UNIX_S).gimbal_codecs[0], att, gf).hex() == gf.data.hex()
    info = fleet.vehicles[0].gimbal.build(ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, T_S)
    gf = frame("gimbal_manager_information")
    assert encode_as(SimFleet(fleet.cfg, boot_unix_s=BOOT_UNIX_S).codecs[0], info, gf).hex() == gf.data.hex()


def test_other_ground_stations_gimbal_messages_point_the_gimbal() -> None:
    fleet = pointable_fleet()
    g = fleet.world.gimbals
    assert g is not None
    fleet.on_datagram(0, frame("gimbal_manager_set_pitchyaw").data, PEER)
    assert (g.mode[0], g.cmd_yaw[0], g.cmd_pitch[0], g.yaw_vehicle_frame[0]) == (1, 2.0, -0.75, False)
    fleet.on_datagram(0, frame("gimbal_manager_set_attitude_rates").data, PEER)  # MAVProxy's `gimbal rate`
    assert math.isnan(g.cmd_pitch[0]) and g.pitch_rate[0] == 0.25 and g.yaw_rate[0] == 0.0
    assert fleet.vehicles[0].gimbal.messages_rejected == 0
