"""sim-vehicle over loopback UDP with a plain pymavlink client (no third-party GCS).

One shared fleet (5 vehicles, speed-up 10) serves most tests, each test on its own vehicle;
signing and link outages get their own short-lived processes.
"""

from __future__ import annotations

import csv
import math
import socket
import time

import pytest

from protocol.mavlink_codec import MavlinkCodec, mavlink, signing_key
from tests.helpers.sim import MavClient, SimProcess, unwrap_rate
from uavworld.dynamics import GRAVITY_MPS2

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SPEEDUP = 10.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    log = tmp_path_factory.mktemp("truth") / "truth.csv"
    with SimProcess(count=5, speedup=SPEEDUP, args=["--truth-log", str(log)]) as sim:
        sim.truth_log = log  # type: ignore[attr-defined]
        yield sim


def test_every_vehicle_heartbeats_with_its_own_sysid(fleet) -> None:
    seen = set()
    for v in fleet.vehicles:
        with MavClient(v) as c:
            hb = c.wait_heartbeat()
            assert (hb.type, hb.autopilot) == (1, 3)  # FIXED_WING, ARDUPILOTMEGA
            assert hb.custom_mode == 12 and hb.base_mode & 128 and hb.base_mode & 1
            assert hb.get_srcComponent() == 1
            seen.add(hb.get_srcSystem())
    assert seen == {1, 2, 3, 4, 5}
    assert [v.port - fleet.base_port for v in fleet.vehicles] == [0, 10, 20, 30, 40]


def test_parameters_listed_read_set_and_change_behaviour(fleet) -> None:
    with MavClient(fleet.vehicles[1]) as c:
        params = c.param_list()
        assert params["SYSID_THISMAV"] == 2
        assert {"ROLL_LIMIT_DEG", "AIRSPEED_CRUISE", "FS_GCS_ENABL", "FS_LONG_TIMEOUT", "CAM_FOV_HALF_DEG",
                "GUID_TIMEOUT", "WP_LOITER_RAD"} <= set(params)
        assert c.param_get("ROLL_LIMIT_DEG") == pytest.approx(45.0)
        assert c.param_set("AIRSPEED_CRUISE", 24.0) == pytest.approx(24.0)
        hud = c.recv("VFR_HUD", cond=lambda m: abs(m.airspeed - 24.0) < 1e-3)
        assert hud.groundspeed == pytest.approx(24.0, abs=0.01)
        assert c.param_set("ROLL_LIMIT_DEG", 500.0) == pytest.approx(45.0)  # refused: echo old value
        c.recv("STATUSTEXT", cond=lambda m: "ROLL_LIMIT_DEG" in m.text)


def test_modes_and_command_acks(fleet) -> None:
    with MavClient(fleet.vehicles[2]) as c:
        for name in ("GUIDED", "RTL", "CIRCLE", "FBWA", "MANUAL", "AUTO", "LOITER"):
            ack = c.set_mode(name)
            assert ack.result == 0 and ack.target_system == 255
            c.wait_mode(name)
        assert c.set_mode(99).result == 4  # FAILED
        assert c.command(31000).result == 3  # UNSUPPORTED
        ack = c.command(512, 148)
        assert ack.result == 0
        ver = c.recv("AUTOPILOT_VERSION")
        assert ver.capabilities & 8192
        assert c.command(410).result == 0
        c.recv("HOME_POSITION")
        assert c.command(400, 1).result == 0
        c.mav.mission_request_list_send(3, 1)
        assert c.recv("MISSION_COUNT").count == 0


def test_commanded_roll_turn_rate_then_setpoint_timeout_loiter(fleet) -> None:
    roll = math.radians(25.0)
    with MavClient(fleet.vehicles[0]) as c:
        assert c.set_mode("GUIDED").result == 0
        c.set_message_interval(30, 20.0)  # ATTITUDE 20 Hz (sim)
        c.param_set("GUID_TIMEOUT", 30.0)  # a stalled test process must not time the turn out
        times, yaws, rolls = [], [], []
        end = time.monotonic() + 1.5  # 15 s sim
        next_send = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_send:
                c.send_roll(roll)
                next_send = time.monotonic() + 0.05  # 0.5 s sim between setpoints
            try:
                m = c.recv("ATTITUDE", timeout_s=0.1)
            except TimeoutError:
                continue
            times.append(m.time_boot_ms / 1000.0)
            yaws.append(m.yaw)
            rolls.append(m.roll)
        # skip the roll-in transient: use samples once the roll has settled
        settled = [k for k, r in enumerate(rolls) if abs(r - roll) < 1e-3]
        assert len(settled) > 50, "commanded roll never reached"
        k0 = settled[0]
        assert all(abs(r - roll) < 1e-3 for r in rolls[k0:])  # held while setpoints flowed
        rate = unwrap_rate(times[k0:], yaws[k0:])
        v = c.param_get("AIRSPEED_CRUISE")
        assert rate == pytest.approx(GRAVITY_MPS2 * math.tan(roll) / v, rel=0.02)
        # setpoints stop -> hold GUID_TIMEOUT (3 s sim) -> loiter where it is (still GUIDED)
        assert c.param_set("GUID_TIMEOUT", 3.0) == 3.0
        c.send_roll(roll)
        t_last = c.recv("ATTITUDE").time_boot_ms / 1000.0
        text = c.recv("STATUSTEXT", timeout_s=10, cond=lambda m: "timeout" in m.text)
        att = c.recv("ATTITUDE", timeout_s=10, cond=lambda m: abs(m.roll - roll) > math.radians(2))
        assert att.time_boot_ms / 1000.0 - t_last >= 2.0
        assert c.wait_heartbeat().custom_mode == 15
        assert text.severity <= 4


def test_gcs_failsafe_switches_to_rtl(fleet) -> None:
    with MavClient(fleet.vehicles[3]) as c:
        assert c.param_set("FS_LONG_TIMEOUT", 2.0) == 2.0
        assert c.param_set("FS_LONG_ACTN", 1) == 1
        assert c.set_mode("GUIDED").result == 0
        c.heartbeat()  # the last GCS heartbeat: 2 s sim later the failsafe fires
        t0 = c.recv("SYSTEM_TIME").time_boot_ms / 1000.0  # not later than the heartbeat's arrival
        assert c.param_set("FS_GCS_ENABL", 1) == 1
        text = c.recv("STATUSTEXT", timeout_s=20, cond=lambda m: "failsafe on" in m.text)
        t1 = c.recv("SYSTEM_TIME").time_boot_ms / 1000.0
        assert "RTL" in text.text
        hb = c.wait_mode("RTL")
        assert hb.system_status == 5  # MAV_STATE_CRITICAL while in failsafe
        assert t1 - t0 >= 2.0  # FS_LONG_TIMEOUT in sim time
        c.heartbeat()
        c.recv("STATUSTEXT", timeout_s=10, cond=lambda m: "failsafe off" in m.text)


def test_malformed_flood_leaves_vehicle_healthy_and_counted(fleet) -> None:
    v = fleet.vehicles[4]
    gcs = MavlinkCodec(255, 190)
    good = gcs.encode(mavlink.MAVLink_command_long_message(5, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x55
    other = gcs.encode(mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    junk = [b"\x00" * 40, bytes(range(256)), good[:7], bytes(bad_crc), other, b"\xfd\xff\x00",
            b"\xfe\x09" + b"\x00" * 3, b""]
    with MavClient(v) as c:
        before = c.recv("SYS_STATUS")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = 0
        try:
            after = before
            for _ in range(20):  # rounds of 400 bad datagrams until 300+ were counted
                for k in range(400):
                    sock.sendto(junk[k % len(junk)], (v.host, v.port))
                    if k % 20 == 19:
                        time.sleep(0.01)  # a starved simulator drops what overflows its socket
                sent += 400
                c.wait_heartbeat()  # the heartbeat keeps going
                after = c.recv("SYS_STATUS", timeout_s=10)
                after = c.recv("SYS_STATUS", timeout_s=10)  # one full status period later
                if after.errors_comm >= before.errors_comm + 300:
                    break
        finally:
            sock.close()
        assert after.errors_comm >= before.errors_comm + 300, (sent, before.errors_comm, after.errors_comm)
        assert after.errors_count1 > before.errors_count1  # bad CRC
        assert after.errors_count2 > before.errors_count2  # garbage + truncated
        for _ in range(3):
            c.wait_heartbeat()
        assert c.command(400, 1).result == 0  # still answers


def test_speedup_runs_sim_clock_faster_than_wall() -> None:
    speedup = 5.0
    with SimProcess(count=1, speedup=speedup) as sim, MavClient(sim.vehicles[0]) as c:
        a = c.recv("SYSTEM_TIME")
        w0 = time.monotonic()
        msgs = c.collect_until(lambda m: m.get_type() == "SYSTEM_TIME" and m.time_boot_ms >= a.time_boot_ms + 15000,
                               ["HEARTBEAT", "SYSTEM_TIME"])
        w1 = time.monotonic()
    b = msgs[-1]
    sim_dt = (b.time_boot_ms - a.time_boot_ms) / 1000.0
    assert sim_dt / (w1 - w0) == pytest.approx(speedup, rel=0.2)
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert len(beats) == pytest.approx(sim_dt, abs=2)  # 1 Hz in sim time, not wall time


def test_truth_log_rows_and_columns(fleet) -> None:
    deadline = time.monotonic() + 15.0
    rows: list[dict[str, str]] = []
    while time.monotonic() < deadline:  # rows are flushed as the run goes
        with open(fleet.truth_log, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if len(rows) >= 3:
            break
        time.sleep(0.05)
    assert len(rows) >= 3
    cols = rows[0].keys()
    for k in ("t", "target_x", "target_y", "visible"):
        assert k in cols
    for i in range(1, 6):
        for k in ("x", "y", "z", "roll_deg"):
            assert f"uav{i}_{k}" in cols
    ts = [float(r["t"]) for r in rows]
    assert ts[:3] == [1.0, 2.0, 3.0]  # one row per sample step, first at t = Ts
    assert float(rows[1]["uav1_z"]) == pytest.approx(200.0)


def test_signing_accepts_signed_and_rejects_unsigned_and_wrong_key() -> None:
    key = signing_key("correct horse")
    with SimProcess(count=1, speedup=SPEEDUP, args=["--signing-key", "correct horse"]) as sim:
        v = sim.vehicles[0]
        with MavClient(v, signing_key=key) as good:
            hb = good.wait_heartbeat()
            assert hb._signed
            assert good.set_mode("GUIDED").result == 0
            with MavClient(v, source_system=250) as unsigned, \
                    MavClient(v, source_system=251, signing_key=signing_key("wrong")) as wrong:
                for bad in (unsigned, wrong):
                    bad.mav.command_long_send(1, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0)
                    with pytest.raises(TimeoutError):
                        bad.recv("COMMAND_ACK", timeout_s=1.0)
            good.heartbeat()
            assert good.wait_heartbeat().custom_mode == 15  # the rejected mode changes did nothing
            st = good.recv("SYS_STATUS", cond=lambda m: m.errors_count3 >= 4)
            assert st.errors_comm >= 4
    stats = sim.result.stats[1]
    assert stats["unsigned"] >= 2 and stats["bad_signature"] >= 2
    assert sim.result.done["reason"] == "signal" and sim.result.returncode == 0


def test_link_outage_and_duration_end(tmp_path) -> None:
    log = tmp_path / "t.csv"
    sim = SimProcess(count=1, speedup=SPEEDUP,
                     args=["--link-outage", "1:5:15", "--duration", "25", "--truth-log", str(log)])
    with sim:
        with MavClient(sim.vehicles[0]) as c:
            msgs = c.collect_until(lambda m: m.time_boot_ms >= 18000, "SYSTEM_TIME")
            stamps = [m.time_boot_ms / 1000.0 for m in msgs]
        res = sim.wait(30)
    gaps = [(a, b) for a, b in zip(stamps, stamps[1:]) if b - a > 5]
    assert len(gaps) == 1
    a, b = gaps[0]
    assert 3.5 <= a <= 5.0 and 15.0 <= b <= 16.5
    assert res.returncode == 0 and res.done["reason"] == "duration"
    assert float(res.done["sim_time"]) == pytest.approx(25.0)
    with open(log) as fh:
        assert sum(1 for _ in fh) == 1 + 25  # header + t = 1..25


def test_camera_reports_target_only_while_visible(tmp_path) -> None:
    """CAMERA_TRACKING_GEO_STATUS (276) geolocates the true target (within the noise)."""
    import numpy as np

    from protocol.frames import GeoOrigin
    from sim_vehicle.scenario import load_scenario

    sc = load_scenario("urban1")
    origin = GeoOrigin(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
    log = tmp_path / "t.csv"
    sim = SimProcess(count=3, speedup=5.0, args=["--truth-log", str(log), "--duration", "14"])
    with sim:
        # UAV 3 starts 80 m from the target; its fixes come from its camera component (100)
        with MavClient(sim.vehicles[2], components=(1, 100)) as c:
            c.set_message_interval(30, 20.0)
            msgs = c.collect_until(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms >= 10000,
                                   ["ATTITUDE", "CAMERA_TRACKING_GEO_STATUS"])
        sim.wait(30)
    with open(log, newline="") as fh:
        rows = list(csv.DictReader(fh))
    t_rows = np.array([float(r["t"]) for r in rows])
    tx = np.array([float(r["target_x"]) for r in rows])
    ty = np.array([float(r["target_y"]) for r in rows])
    sees = np.array([int(r["uav3_sees"]) for r in rows])
    t_now, reports = None, []
    for m in msgs:
        if m.get_type() == "ATTITUDE":
            t_now = m.time_boot_ms / 1000.0
        elif t_now is not None:
            reports.append((t_now, m))
    assert len(reports) >= 4, f"{len(reports)} reports, uav3 saw the target {int(sees.sum())} of {len(sees)} s"
    assert {m.get_srcComponent() for _, m in reports} == {100}  # the autopilot's legacy copy is off
    for t, m in reports:
        e, n, _ = origin.geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt)
        ex, ey = np.interp(t, t_rows, tx), np.interp(t, t_rows, ty)
        assert math.hypot(float(e) - ex, float(n) - ey) < 30.0  # 5 m noise, 0.05 s timing slack
        assert m.tracking_status == 1 and m.h_acc > 0 and m.dist >= 200.0
        k = int(round(t))
        assert sees[max(0, k - 1):k + 2].any()  # only while visible (1 s truth samples)
    # 2 Hz while visible: never more than the report rate allows
    span = reports[-1][0] - reports[0][0]
    assert len(reports) <= 2.0 * span + 2


def _wind_en(m) -> tuple[float, float]:
    """(east, north) the wind blows towards, from WIND's 'comes from' direction and speed."""
    d = math.radians(m.direction)
    return -m.speed * math.sin(d), -m.speed * math.cos(d)


def _late_winds(client: MavClient, after_s: float, until_s: float) -> list:
    """WIND frames received after sim time ``after_s`` (told by GLOBAL_POSITION_INT), up to ``until_s``."""
    t_now, out = 0.0, []
    for m in client.collect_until(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms >= until_s * 1000,
                                  ["GLOBAL_POSITION_INT", "WIND"], timeout_s=60.0):
        if m.get_type() == "GLOBAL_POSITION_INT":
            t_now = m.time_boot_ms / 1000.0
        elif t_now >= after_s:
            out.append(m)
    return out


def test_wind_message_converges_on_the_scenario_wind(tmp_path) -> None:
    """A pymavlink client gets WIND (168) from each sysid: the seeded estimate of [wind] 6 E, -5 N."""
    from dataclasses import replace

    from sim_vehicle.scenario import WindConfig, load_scenario, scenario_to_toml

    base = load_scenario("urban1")
    path = tmp_path / "windy.toml"
    path.write_text(scenario_to_toml(replace(base, wind=WindConfig(east_mps=6.0, north_mps=-5.0))))
    noise = WindConfig().estimate_noise_mps
    with SimProcess(count=2, speedup=SPEEDUP, scenario=str(path)) as sim:
        for v in sim.vehicles:
            with MavClient(v) as c:
                t0 = c.recv("GLOBAL_POSITION_INT").time_boot_ms / 1000.0
                after = max(t0, 25.0)  # five settling time constants on
                late = _late_winds(c, after, after + 7.0)
            assert len(late) >= 8, f"sysid {v.sysid}: {len(late)} WIND frames in 7 s of sim time"
            for m in late:
                e, n = _wind_en(m)
                assert math.hypot(e - 6.0, n + 5.0) < 4.0 * noise
                assert 290.0 < m.direction < 330.0  # from the north-west (truth 309.8)


def test_wind_message_reports_about_zero_without_wind(fleet) -> None:
    with MavClient(fleet.vehicles[4]) as c:
        t0 = c.recv("GLOBAL_POSITION_INT").time_boot_ms / 1000.0
        winds = _late_winds(c, t0, t0 + 5.0)
    assert len(winds) >= 6
    assert all(m.speed < 4.0 * 0.5 for m in winds)  # urban1 has no wind: noise only (0.5 m/s)
