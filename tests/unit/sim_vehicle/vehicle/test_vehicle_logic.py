"""sim_vehicle.vehicle.plane / vehicle_state / guidance / params / mission: MAVLink behaviour without sockets.

Messages go through a real codec (GCS sysid 255 -> vehicle) so headers are as on the wire;
sim time is advanced by stepping the World and the vehicle's nav update.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.frames import GeoOrigin, euler_to_quaternion
from protocol.mavlink_codec import MavlinkCodec, mavlink
from sim_vehicle.scenario import load_scenario
from sim_vehicle.vehicle.params import ParamSpec, ParamTable
from sim_vehicle.vehicle.plane import Mode, Vehicle
from sim_vehicle.vehicle.telemetry import fleet_snapshot
from sim_vehicle.world import World
from uavworld.dynamics import GRAVITY_MPS2
from uavworld.guidance import FleetNav, NavKind, roll_commands

ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
UNSUPPORTED, FAILED = mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_FAILED


class Rig:
    """One World with vehicles and a GCS codec; ``send`` delivers to vehicle ``i``."""

    def __init__(self, n: int = 1, **params: float) -> None:
        self.sc = load_scenario("urban1")
        self.world = World(self.sc, seed=3, n_uavs=n)
        self.nav = FleetNav(n)
        self.origin = GeoOrigin(self.sc.origin.lat_deg, self.sc.origin.lon_deg, self.sc.origin.alt_m)
        self.vehicles = [Vehicle(i, self.world, self.nav, self.origin, self.snap, param_overrides=params)
                         for i in range(n)]
        self.gcs = MavlinkCodec(255, 190)
        self.rx = [MavlinkCodec(i + 1, 1, own_system_id=i + 1) for i in range(n)]
        self.events: list = []

    def snap(self):
        return fleet_snapshot(self.world, self.origin, None)

    def send(self, msg, i: int = 0) -> list:
        out = []
        for m in self.rx[i].parse(self.gcs.encode(msg)):
            out += self.vehicles[i].handle(m, self.world.t_s)
        return out

    def cmd(self, command: int, *p: float, i: int = 0) -> list:
        params = list(p) + [0.0] * (7 - len(p))
        return self.send(mavlink.MAVLink_command_long_message(i + 1, 1, command, 0, *params), i)

    def run(self, seconds: float) -> None:
        w = self.world
        every = int(round(self.sc.timing.physics_rate_hz / 10))
        for k in range(int(round(seconds / w.dt_phys))):
            if k % every == 0:
                for v in self.vehicles:
                    self.events += v.nav_update(w.t_s)
                w.set_roll_commands(roll_commands(self.nav, w.east, w.north, w.yaw, w.airspeed, w.roll_limit))
            w.tick()

    def texts(self) -> list[str]:
        return [m.text.decode() if isinstance(m.text, bytes) else m.text
                for m in self.events if m.get_type() == "STATUSTEXT"]


def acks(msgs: list) -> list:
    return [m for m in msgs if m.get_type() == "COMMAND_ACK"]


def heartbeat(rig: Rig, i: int = 0):
    return rig.vehicles[i].build_message(0, rig.world.t_s)


# ------------------------------------------------------------------ identity & modes


def test_heartbeat_identifies_an_armed_arduplane_loitering() -> None:
    rig = Rig()
    hb = heartbeat(rig)
    assert (hb.type, hb.autopilot, hb.custom_mode) == (1, 3, 12)
    assert hb.base_mode & 1 and hb.base_mode & 128 and hb.base_mode & 8  # custom, armed, guided
    assert hb.system_status == 4
    assert rig.nav.kind[0] == NavKind.LOITER


def test_sys_status_reports_no_geofence() -> None:
    """No fence is simulated: MAVProxy must not announce 'fence present/enabled' (nor 'breach')."""
    st = Rig().vehicles[0].build_message(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 0.0)
    fence = mavlink.MAV_SYS_STATUS_GEOFENCE
    assert not st.onboard_control_sensors_present & fence
    assert not st.onboard_control_sensors_enabled & fence
    assert st.onboard_control_sensors_health & fence  # not failed, as ArduPilot reports it
    for bit in (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink.MAV_SYS_STATUS_SENSOR_GPS,
                mavlink.MAV_SYS_STATUS_AHRS, mavlink.MAV_SYS_STATUS_PREARM_CHECK):
        assert st.onboard_control_sensors_present & st.onboard_control_sensors_enabled \
            & st.onboard_control_sensors_health & bit


@pytest.mark.parametrize("mode", [0, 1, 5, 10, 11, 12, 15])
def test_do_set_mode_acks_once_and_heartbeat_shows_mode(mode: int) -> None:
    rig = Rig()
    out = rig.cmd(176, 1 | 128, mode)
    assert [(a.command, a.result) for a in acks(out)] == [(176, ACCEPTED)]
    assert acks(out)[0].target_system == 255 and acks(out)[0].target_component == 190
    hb = heartbeat(rig)
    assert hb.custom_mode == mode
    if mode == 0:
        assert hb.base_mode & 64 and not hb.base_mode & 16
    elif mode == 5:
        assert hb.base_mode & 16 and not hb.base_mode & 8


def test_bad_mode_requests_fail_and_set_mode_message_is_acked() -> None:
    rig = Rig()
    assert acks(rig.cmd(176, 1, 99))[0].result == FAILED
    assert acks(rig.cmd(176, 0, 15))[0].result == DENIED  # no custom-mode flag
    out = rig.send(mavlink.MAVLink_set_mode_message(1, 1, 15))
    assert [(a.command, a.result) for a in acks(out)] == [(11, ACCEPTED)]
    assert rig.vehicles[0].mode == Mode.GUIDED


def test_arm_disarm_and_unknown_command() -> None:
    rig = Rig()
    assert acks(rig.cmd(400, 0))[0].result == FAILED  # flying: needs force
    assert rig.vehicles[0].armed
    assert acks(rig.cmd(400, 0, 21196))[0].result == ACCEPTED
    assert not heartbeat(rig).base_mode & 128
    assert acks(rig.cmd(400, 1))[0].result == ACCEPTED
    assert heartbeat(rig).base_mode & 128
    out = rig.cmd(31337)
    assert [(a.command, a.result) for a in acks(out)] == [(31337, UNSUPPORTED)]


def test_request_message_acks_then_sends_and_capabilities() -> None:
    rig = Rig()
    out = rig.cmd(512, 148)
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert out[0].result == ACCEPTED
    caps = out[1].capabilities
    assert caps & 8192 and caps & 4 and caps & 64 and caps & 2 and not caps & 32  # no FTP claimed
    out = rig.cmd(520)
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    out = rig.cmd(410)
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "HOME_POSITION"]
    assert acks(rig.cmd(512, 435))[0].result == UNSUPPORTED


# ------------------------------------------------------------------ parameters


def test_param_list_read_set_and_effects() -> None:
    rig = Rig()
    v = rig.vehicles[0]
    lst = rig.send(mavlink.MAVLink_param_request_list_message(1, 1))
    n = len(v.params)
    assert len(lst) == n and sorted(m.param_index for m in lst) == list(range(n))
    assert all(m.param_count == n for m in lst)
    names = {m.param_id for m in lst}
    assert {"SYSID_THISMAV", "ROLL_LIMIT_DEG", "AIRSPEED_CRUISE", "FS_GCS_ENABL", "FS_LONG_TIMEOUT",
            "CAM_FOV_HALF_DEG", "GUID_TIMEOUT"} <= names
    by_name = rig.send(mavlink.MAVLink_param_request_read_message(1, 1, b"ROLL_LIMIT_DEG", -1))
    assert by_name[0].param_value == pytest.approx(45.0)
    by_idx = rig.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", by_name[0].param_index))
    assert by_idx[0].param_id == "ROLL_LIMIT_DEG"
    echo = rig.send(mavlink.MAVLink_param_set_message(1, 1, b"ROLL_LIMIT_DEG", 30.0, 9))
    assert echo[0].param_id == "ROLL_LIMIT_DEG" and echo[0].param_value == pytest.approx(30.0)
    assert rig.world.roll_limit[0] == pytest.approx(math.radians(30))
    rig.send(mavlink.MAVLink_param_set_message(1, 1, b"AIRSPEED_CRUISE", 22.0, 9))
    assert rig.world.airspeed[0] == pytest.approx(22.0)
    rig.send(mavlink.MAVLink_param_set_message(1, 1, b"CAM_FOV_HALF_DEG", 30.0, 9))
    assert rig.world.tan_fov[0] == pytest.approx(math.tan(math.radians(30)))
    # refused: out of range, read-only, NaN -> echo of the old value + STATUSTEXT
    for name, val in ((b"ROLL_LIMIT_DEG", 200.0), (b"SYSID_THISMAV", 7.0), (b"ROLL_LIMIT_DEG", math.nan)):
        out = rig.send(mavlink.MAVLink_param_set_message(1, 1, name, val, 9))
        assert out[0].get_type() == "PARAM_VALUE" and out[1].get_type() == "STATUSTEXT"
    assert v.params["ROLL_LIMIT_DEG"] == 30.0 and v.params["SYSID_THISMAV"] == 1
    assert v.counters.params_rejected == 3


def test_param_table_types_and_integer_rounding() -> None:
    t = ParamTable([ParamSpec("A_INT", 4, 3, 0, 10), ParamSpec("B_REAL", 9, 0.5, 0, 1)])
    assert t.set("A_INT", 4.6).value == 5.0
    assert not t.set("B_REAL", 1.5).ok and t["B_REAL"] == 0.5
    assert not t.set("NOPE", 1).ok
    with pytest.raises(ValueError):
        ParamSpec("X" * 17, 9, 0, 0, 1)


def test_changed_roll_limit_changes_the_flight() -> None:
    rig = Rig(n=1)
    rig.cmd(176, 1, 15)
    rig.send(mavlink.MAVLink_param_set_message(1, 1, b"ROLL_LIMIT_DEG", 20.0, 9))
    q = euler_to_quaternion(math.radians(40), 0, 0)
    rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0))
    rig.run(2.0)
    assert math.degrees(rig.world.roll[0]) == pytest.approx(20.0, abs=0.1)


# ------------------------------------------------------------------ guided setpoints


def test_attitude_setpoint_sets_roll_and_turn_rate_matches_closed_form() -> None:
    rig = Rig()
    rig.cmd(176, 1, 15)
    q = euler_to_quaternion(math.radians(25), math.radians(3), 1.0)
    for _ in range(40):  # 10 Hz for 4 s
        rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0))
        rig.run(0.1)
    assert math.degrees(rig.world.roll[0]) == pytest.approx(25.0, abs=0.05)
    expect = GRAVITY_MPS2 * math.tan(math.radians(25)) / rig.world.airspeed[0]
    assert rig.world.yaw_rate[0] == pytest.approx(expect, rel=1e-3)
    assert rig.vehicles[0].counters.setpoints_ok == 40


def test_attitude_setpoint_clamped_ignored_outside_guided_and_bad_quaternions_rejected() -> None:
    rig = Rig()
    v = rig.vehicles[0]
    q60 = euler_to_quaternion(math.radians(60), 0, 0)
    rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q60, 0, 0, 0, 0))
    assert v.counters.setpoints_ignored == 1  # LOITER: ignored like ArduPlane
    rig.cmd(176, 1, 15)
    rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q60, 0, 0, 0, 0))
    assert rig.world.roll_cmd[0] == pytest.approx(math.radians(45))
    rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 128 | 64 | 7, q60, 0, 0, 0, 0))
    assert v.counters.setpoints_ignored == 2  # attitude ignored and roll not selected
    before = rig.world.roll_cmd[0]
    bad = [(math.nan, 0, 0, 0), (math.inf, 0, 0, 0), (0.5, 0.5, 0, 0), (0, 0, 0, 0)]
    outs = [rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0)) for q in bad]
    assert v.counters.setpoints_rejected == 4
    assert outs[0][0].get_type() == "STATUSTEXT"  # first rejection is announced
    assert rig.world.roll_cmd[0] == before


def test_setpoint_timeout_then_loiter_where_it_is() -> None:
    rig = Rig(GUID_TIMEOUT=2.0)
    rig.cmd(176, 1, 15)
    q = euler_to_quaternion(math.radians(-20), 0, 0)
    rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0))
    rig.run(1.9)
    assert rig.nav.kind[0] == NavKind.FIXED_ROLL
    here = (rig.world.east[0], rig.world.north[0])
    rig.run(0.4)
    assert rig.nav.kind[0] == NavKind.LOITER
    assert math.hypot(rig.nav.cx[0] - here[0], rig.nav.cy[0] - here[1]) < 30.0
    assert any("timeout" in t for t in rig.texts())
    assert rig.vehicles[0].mode == Mode.GUIDED


# ------------------------------------------------------------------ failsafe


@pytest.mark.parametrize(("action", "mode"), [(0, Mode.LOITER), (1, Mode.RTL), (3, Mode.LOITER)])
def test_gcs_failsafe_after_heartbeat_loss(action: int, mode: Mode) -> None:
    rig = Rig(FS_GCS_ENABL=1, FS_LONG_TIMEOUT=3.0, FS_LONG_ACTN=action)
    rig.cmd(176, 1, 15)
    rig.run(5.0)
    assert rig.vehicles[0].mode == Mode.GUIDED  # no GCS heartbeat seen yet: timer not armed
    rig.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    rig.run(2.9)
    assert rig.vehicles[0].mode == Mode.GUIDED
    rig.run(0.3)
    assert rig.vehicles[0].mode == mode
    assert any("failsafe on" in t for t in rig.texts())
    assert heartbeat(rig).system_status == 5  # CRITICAL
    rig.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert not rig.vehicles[0].failsafe


def test_failsafe_disabled_does_nothing() -> None:
    rig = Rig()
    rig.cmd(176, 1, 15)
    rig.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    rig.run(8.0)
    assert rig.vehicles[0].mode == Mode.GUIDED


# ------------------------------------------------------------------ streams, misc


def test_message_interval_and_data_stream_change_rates() -> None:
    rig = Rig()
    v = rig.vehicles[0]
    assert acks(rig.cmd(511, 30, 50_000))[0].result == ACCEPTED  # ATTITUDE at 20 Hz
    counts: dict[int, int] = {}
    w = rig.world
    for _ in range(int(round(2.0 / w.dt_phys))):
        w.tick()
        for m in v.telemetry(w.t_s):
            counts[m.get_msgId()] = counts.get(m.get_msgId(), 0) + 1
    assert counts[30] == pytest.approx(40, abs=1)
    assert counts[0] == pytest.approx(2, abs=1)
    assert counts[33] == pytest.approx(10, abs=1)
    rig.cmd(511, 33, -1)
    rig.send(mavlink.MAVLink_request_data_stream_message(1, 1, 10, 2, 1))  # EXTRA1 (ATTITUDE) 2 Hz
    counts = {}
    for _ in range(int(round(2.0 / w.dt_phys))):
        w.tick()
        for m in v.telemetry(w.t_s):
            counts[m.get_msgId()] = counts.get(m.get_msgId(), 0) + 1
    assert 33 not in counts
    assert counts[30] == pytest.approx(4, abs=1)
    out = rig.cmd(510, 30)
    assert out[1].get_type() == "MESSAGE_INTERVAL" and out[1].interval_us == 500_000
    assert acks(rig.cmd(511, 9999, 1000))[0].result == UNSUPPORTED


def test_timesync_and_ftp_nak() -> None:
    rig = Rig()
    rig.run(1.0)
    out = rig.send(mavlink.MAVLink_timesync_message(0, 12345))
    assert out[0].ts1 == 12345 and out[0].tc1 == int(rig.world.t_s * 1e9)
    assert rig.send(mavlink.MAVLink_timesync_message(5, 6)) == []
    payload = [0] * 251
    payload[0], payload[3] = 7, 4  # seq 7, OpenFileRO
    out = rig.send(mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
    p = bytes(out[0].payload)
    assert p[3] == 129 and p[5] == 4 and int.from_bytes(p[0:2], "little") == 8


def test_telemetry_positions_match_world() -> None:
    rig = Rig()
    rig.run(3.0)
    v = rig.vehicles[0]
    gpi = v.build_message(33, rig.world.t_s)
    lpn = v.build_message(32, rig.world.t_s)
    e, n, _ = rig.origin.geodetic_to_enu(gpi.lat * 1e-7, gpi.lon * 1e-7, rig.origin.alt_m)
    assert float(e) == pytest.approx(rig.world.east[0], abs=0.05)
    assert float(n) == pytest.approx(rig.world.north[0], abs=0.05)
    assert gpi.relative_alt == 200_000 and gpi.time_boot_ms == 3000
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((rig.world.north[0], rig.world.east[0], -200.0))
    att = v.build_message(30, rig.world.t_s)
    assert att.roll == pytest.approx(rig.world.roll[0], abs=1e-6)


def test_heights_follow_the_mavlink_definitions() -> None:
    """relative_alt = height above home (200 m, home on the ground); alt fields are AMSL.

    (MAVProxy announces this as "height 205": its readout computes
    altreadout * ((altreadout / 2 + int(h)) / altreadout) with Python 3 division, i.e. h + 5
    for the default altreadout 10; its ``relative_alt`` is 200 m.)
    """
    rig = Rig()
    rig.run(2.0)
    v, t = rig.vehicles[0], rig.world.t_s
    ground = rig.origin.alt_m  # urban1: 488 m AMSL
    agl = rig.sc.vehicle.altitude_m
    gpi = v.build_message(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t)
    home = v.build_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION, t)
    assert gpi.relative_alt == round(agl * 1000) == 200_000
    assert gpi.alt == round((ground + agl) * 1000)
    assert home.altitude == round(ground * 1000) and home.z == 0.0
    assert gpi.relative_alt == gpi.alt - home.altitude  # height above home
    assert v.build_message(mavlink.MAVLINK_MSG_ID_VFR_HUD, t).alt == pytest.approx(ground + agl)  # MSL
    assert v.build_message(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, t).alt == gpi.alt  # MSL
    assert v.build_message(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, t).z == pytest.approx(-agl)
    assert v.build_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, t).altitude == home.altitude
    rig.send(mavlink.MAVLink_param_set_message(1, 1, b"SIM_ALT_M", 150.0, 9))
    assert v.build_message(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t).relative_alt == 150_000


def test_camera_report_geolocates_detection() -> None:
    rig = Rig()
    w = rig.world
    tgt, _ = w.target_state()
    w.east[0], w.north[0] = tgt[0] + 20.0, tgt[1] - 10.0  # right above the target
    dets = w.detections()
    assert len(dets) == 1
    det = dets[0]
    m = rig.vehicles[det.uav_index].camera_report(det)
    e, n, _ = rig.origin.geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt)
    assert (float(e), float(n)) == pytest.approx(tuple(det.position), abs=0.05)
    assert m.h_acc == det.h_acc_m and m.dist == pytest.approx(det.distance_m)
    assert (m.vel_e, m.vel_n) == pytest.approx(tuple(det.velocity))
    assert m.tracking_status == 1
    assert m.alt == pytest.approx(rig.origin.alt_m)  # on the ground, AMSL (as HOME_POSITION)


# ------------------------------------------------------------------ mission and AUTO


def _item(seq: int, east: float, north: float, rig: Rig, cmd: int = 16):
    lat, lon, _ = rig.origin.enu_to_geodetic(east, north, 0.0)
    return mavlink.MAVLink_mission_item_int_message(1, 1, seq, 6, cmd, 0, 1, 0, 0, 0, 0,
                                                    int(round(float(lat) * 1e7)),
                                                    int(round(float(lon) * 1e7)), 200.0)


def upload(rig: Rig, items: list) -> list:
    out = rig.send(mavlink.MAVLink_mission_count_message(1, 1, len(items)))
    for it in items:
        assert out[-1].get_type() == "MISSION_REQUEST_INT" and out[-1].seq == it.seq
        out = rig.send(it)
    return out


def test_empty_mission_upload_and_read_back() -> None:
    rig = Rig()
    out = rig.send(mavlink.MAVLink_mission_request_list_message(1, 1))
    assert out[0].get_type() == "MISSION_COUNT" and out[0].count == 0
    items = [_item(0, 750, 750, rig), _item(1, 400, 400, rig), _item(2, 1100, 400, rig)]
    out = upload(rig, items)
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == 0
    out = rig.send(mavlink.MAVLink_mission_request_list_message(1, 1))
    assert out[0].count == 3
    got = [rig.send(mavlink.MAVLink_mission_request_int_message(1, 1, k))[0] for k in range(3)]
    assert [(g.seq, g.x, g.y, g.command) for g in got] == [(i.seq, i.x, i.y, i.command) for i in items]
    legacy = rig.send(mavlink.MAVLink_mission_request_message(1, 1, 1))[0]
    assert legacy.get_type() == "MISSION_ITEM" and legacy.x == pytest.approx(items[1].x * 1e-7)


def test_auto_flies_the_waypoints_then_loiters() -> None:
    rig = Rig()
    wps = [(400.0, 400.0), (1100.0, 500.0)]
    upload(rig, [_item(0, 750, 750, rig)] + [_item(k + 1, *p, rig) for k, p in enumerate(wps)])
    rig.cmd(176, 1, 10)
    rig.run(150.0)
    reached = [m.seq for m in rig.events if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 2]
    assert any("Mission complete" in t for t in rig.texts())
    assert rig.nav.kind[0] == NavKind.LOITER
    assert (rig.nav.cx[0], rig.nav.cy[0]) == pytest.approx(wps[-1], abs=1.0)


# ------------------------------------------------------------------ guidance


def test_loiter_converges_to_radius_both_directions_and_circle_roll() -> None:
    sc = load_scenario("urban1")
    w = World(sc, seed=0, n_uavs=3)
    nav = FleetNav(3)
    centers = [(500.0, 500.0), (w.east[1] + 400, w.north[1]), (w.east[2], w.north[2])]
    for i, (r, c) in enumerate(zip((150.0, -200.0, 300.0), centers)):
        nav.loiter(i, *c, r)
    yaw_sign = []
    for k in range(int(120 / w.dt_phys)):
        if k % 5 == 0:
            w.set_roll_commands(roll_commands(nav, w.east, w.north, w.yaw, w.airspeed, w.roll_limit))
        w.tick()
        if k > 100 / w.dt_phys:
            yaw_sign.append(np.sign(w.yaw_rate))
    d = np.hypot(w.east - nav.cx, w.north - nav.cy)
    assert d == pytest.approx([150.0, 200.0, 300.0], rel=0.01)
    s = np.array(yaw_sign)
    assert (s[:, 0] > 0).all() and (s[:, 1] < 0).all()  # clockwise / counter-clockwise
    rig = Rig()
    rig.cmd(176, 1, 1)  # CIRCLE
    rig.run(3.0)
    assert rig.world.roll[0] == pytest.approx(rig.world.roll_limit[0] / 3, rel=1e-3)


def test_upload_retries_missing_items_and_clear_all() -> None:
    rig = Rig()
    out = rig.send(mavlink.MAVLink_mission_count_message(1, 1, 2))
    assert out[-1].seq == 0
    rig.run(1.2)  # the item never came: re-requested after 1 s sim
    req = [m for m in rig.events if m.get_type() == "MISSION_REQUEST_INT"]
    assert req and req[-1].seq == 0
    rig.send(_item(0, 750, 750, rig))
    legacy = mavlink.MAVLink_mission_item_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, 47.4, 8.55, 100.0)
    out = rig.send(legacy)
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == 0
    stored = rig.vehicles[0].mission.mission[1]
    assert (stored.x, stored.y) == pytest.approx((474000000, 85500000), abs=50)  # float32 degrees
    out = rig.send(mavlink.MAVLink_mission_clear_all_message(1, 1))
    assert out[0].type == 0 and rig.vehicles[0].mission.mission == []


def test_auto_loiter_time_then_rtl_item() -> None:
    rig = Rig()
    here = (float(rig.world.east[0]), float(rig.world.north[0]))
    items = [_item(0, *here, rig), _item(1, here[0] + 300, here[1], rig, cmd=19), _item(2, 0, 0, rig, cmd=20)]
    items[1] = mavlink.MAVLink_mission_item_int_message(1, 1, 1, 6, 19, 0, 1, 10.0, 0, 0, 0, items[1].x, items[1].y, 200.0)
    upload(rig, items)
    rig.cmd(176, 1, 10)
    rig.run(12.0)
    assert rig.vehicles[0].mode == Mode.AUTO and rig.nav.kind[0] == NavKind.LOITER
    rig.run(40.0)
    assert rig.vehicles[0].mode == Mode.RTL
    assert (rig.nav.cx[0], rig.nav.cy[0]) == pytest.approx(rig.vehicles[0].home)


def test_reposition_and_guided_waypoint_loiter_at_the_point() -> None:
    rig = Rig()
    lat, lon, _ = rig.origin.enu_to_geodetic(300.0, 1200.0, 0.0)
    out = rig.send(mavlink.MAVLink_command_int_message(1, 1, 6, 192, 0, 0, -1, 0, 0, 0,
                                                       int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), 200))
    assert acks(out)[0].result == ACCEPTED and rig.vehicles[0].mode == Mode.GUIDED
    assert rig.nav.kind[0] == NavKind.LOITER
    assert (rig.nav.cx[0], rig.nav.cy[0]) == pytest.approx((300.0, 1200.0), abs=0.05)
    lat, lon, _ = rig.origin.enu_to_geodetic(100.0, 100.0, 0.0)
    it = mavlink.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 2, 0, 0, 0, 0, 0,
                                                  int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), 200.0)
    out = rig.send(it)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == 0
    assert (rig.nav.cx[0], rig.nav.cy[0]) == pytest.approx((100.0, 100.0), abs=0.05)


def test_camera_report_interval_is_settable() -> None:
    rig = Rig()
    v = rig.vehicles[0]
    assert v.camera_interval_s == pytest.approx(0.5)  # scenario report_rate_hz = 2
    assert acks(rig.cmd(511, 276, 200_000))[0].result == ACCEPTED
    w = rig.world
    due = 0
    for _ in range(int(round(2.0 / w.dt_phys))):
        w.tick()
        due += v.camera_due(w.t_s)
    assert due == pytest.approx(10, abs=1)
    rig.cmd(511, 276, -1)
    assert not any(v.camera_due(w.t_s + k) for k in range(5))


def test_roll_stick_in_fbwa_then_wings_level_when_it_stops() -> None:
    rig = Rig()
    rig.cmd(176, 1, 5)  # FBWA
    rig.run(1.0)
    assert rig.nav.kind[0] == NavKind.LEVEL
    rig.send(mavlink.MAVLink_rc_channels_override_message(1, 1, 1750, 0, 0, 0, 0, 0, 0, 0))
    rig.run(0.5)
    assert rig.world.roll_cmd[0] == pytest.approx(0.5 * math.radians(45))
    rig.send(mavlink.MAVLink_manual_control_message(1, 0, -1000, 500, 0, 0))
    rig.run(0.5)
    assert rig.world.roll_cmd[0] == pytest.approx(-math.radians(45))
    rig.run(1.0)  # no more stick input
    assert rig.nav.kind[0] == NavKind.LEVEL and rig.world.roll_cmd[0] == 0.0


def test_reposition_in_guided_keeps_the_held_roll() -> None:
    """As ArduPlane: DO_REPOSITION while GUIDED moves the GUIDED point but leaves a forced roll alone."""
    rig = Rig(GUID_TIMEOUT=2.0)
    rig.cmd(176, 1, 15)
    q = euler_to_quaternion(math.radians(-20), 0, 0)
    rig.send(mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 198, q, 0, 0, 0, 0))
    lat, lon, _ = rig.origin.enu_to_geodetic(-400.0, 900.0, 0.0)
    out = rig.send(mavlink.MAVLink_command_int_message(1, 1, 6, 192, 0, 0, -1, 0, 0, 0,
                                                       int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), 200))
    assert acks(out)[0].result == ACCEPTED and rig.vehicles[0].guided_center == pytest.approx((-400.0, 900.0), abs=0.05)
    assert rig.nav.kind[0] == NavKind.FIXED_ROLL
    assert rig.world.roll_cmd[0] == pytest.approx(math.radians(-20))
    rig.run(1.5)
    assert rig.nav.kind[0] == NavKind.FIXED_ROLL  # still the held roll, 1.5 s after the reposition
