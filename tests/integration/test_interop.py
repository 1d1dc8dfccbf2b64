"""Interop with real ground-station software, headless, over loopback UDP.

- MAVProxy 1.8.75 attaches to a simulated plane, downloads its parameters (MAVFTP has no
  files, so it falls back to PARAM_REQUEST_LIST), names its ArduPlane mode, changes it, and
  sets a parameter; a separate pymavlink client checks the vehicle's heartbeat and parameter;
  MAVProxy's fence module sees no fence, its ``ftp list`` an empty file system.
  With ``--signing-key`` MAVProxy is ignored until it uses the same passphrase
  (``signing key``), then works normally.
- MAVSDK 4.1.0 (native libcmavsdk binding) finds the autopilot, reads position, attitude,
  flight mode, health and two parameters, follows a mode change made by another client, and
  its own Action (hold, RTL) and telemetry-rate requests take effect on the vehicle.
"""

from __future__ import annotations

import math
import os
import re
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sim_vehicle.scenario import load_scenario  # noqa: E402
from tests.helpers.interop import MavproxyProcess, MavsdkProbe  # noqa: E402
from tests.helpers.net import free_udp_block  # noqa: E402
from tests.helpers.sim import SimProcess  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.interop, pytest.mark.timeout(120)]

LOITER, RTL, GUIDED = 12, 11, 15


@pytest.fixture
def plane() -> Iterator[tuple[SimProcess, int]]:
    """One vehicle at speed-up 1 (the tools' own timers run on the wall clock)."""
    with SimProcess(count=1, speedup=1.0) as sim:
        assert sim.vehicles[0].sysid == 1
        yield sim, sim.vehicles[0].port


def gcs_client(port: int) -> mavutil.mavfile:
    """A separate pymavlink ground station (sysid 250) on the vehicle's port."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190)
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


def wait_heartbeat_mode(conn: mavutil.mavfile, custom_mode: int, timeout_s: float = 15.0) -> object:
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.5)
        if hb is None or hb.get_srcSystem() != 1 or hb.get_srcComponent() != 1:
            continue
        last = hb
        if hb.custom_mode == custom_mode:
            return hb
    raise AssertionError(f"heartbeat never showed custom_mode {custom_mode}; last: {last}")


def median_interval_ms(conn: mavutil.mavfile, msg_type: str, samples: int = 6, timeout_s: float = 20.0) -> float:
    """Median spacing of fresh ``msg_type`` messages in the vehicle's own clock (time_boot_ms)."""
    while conn.recv_match(blocking=False) is not None:  # drop what was queued before the change
        pass
    deadline = time.monotonic() + timeout_s
    stamps: list[int] = []
    while len(stamps) < samples + 1 and time.monotonic() < deadline:
        m = conn.recv_match(type=msg_type, blocking=True, timeout=2.0)
        if m is not None:
            stamps.append(m.time_boot_ms)
    assert len(stamps) == samples + 1, f"only {len(stamps)} {msg_type} in {timeout_s} s"
    gaps = sorted(b - a for a, b in zip(stamps[1:], stamps[2:]))  # skip the first (may predate it)
    return float(gaps[len(gaps) // 2])


def read_param(conn: mavutil.mavfile, name: str, timeout_s: float = 10.0) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if pv is not None and pv.param_id == name:
            return pv
    raise AssertionError(f"no PARAM_VALUE for {name}")


def test_mavproxy_lists_parameters_and_changes_mode(plane: tuple[SimProcess, int], tmp_path: Path) -> None:
    _sim, port = plane
    gcs = gcs_client(port)
    try:
        n_params = read_param(gcs, "SYSID_THISMAV").param_count
        assert n_params > 10
        with MavproxyProcess(f"udpout:127.0.0.1:{port}", tmp_path / "mavproxy",
                             modules="param,mode,ftp,fence") as mp:
            mp.wait_for(r"Detected vehicle 1:1", 60)
            mp.wait_for(r"\bMode LOITER\b|^LOITER>", 20)  # ArduPlane mode 12 named right
            mark = mp.send("mode GUIDED")
            mp.wait_for(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED", 20, since=mark)
            mp.wait_for(r"\bMode GUIDED\b", 20, since=mark)
            assert wait_heartbeat_mode(gcs, GUIDED).base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            # Parameter download: MAVFTP has no param file, MAVProxy falls back to PARAM_REQUEST_LIST.
            m = mp.wait_for(r"Received (\d+) parameters", 60)
            assert int(m.group(1)) == n_params
            assert not any("(ftp)" in line for line in mp.lines)
            mark = mp.send("param show ROLL_LIMIT_DEG")
            m = mp.wait_for(r"ROLL_LIMIT_DEG\s+([-\d.]+)", 10, since=mark)
            assert float(m.group(1)) == pytest.approx(load_scenario("urban1").vehicle.roll_limit_deg)
            mark = mp.send("param set ROLL_LIMIT_DEG 30")
            deadline = time.monotonic() + 15
            while read_param(gcs, "ROLL_LIMIT_DEG").param_value != pytest.approx(30.0):
                assert time.monotonic() < deadline, "MAVProxy's param set never reached the vehicle"
            mark = mp.send("mode RTL")
            mp.wait_for(r"\bMode RTL\b", 20, since=mark)
            wait_heartbeat_mode(gcs, RTL)
            mark = mp.send("mode LOITER")
            wait_heartbeat_mode(gcs, LOITER)
            # No fence is simulated: MAVProxy's fence module heard many SYS_STATUS by now.
            fence = [line for line in mp.lines if re.search(r"fence (present|enabled|breach)", line)]
            assert not fence, fence
            # MAVFTP: two listings in a row (two sessions) are both answered: an empty file system.
            for _ in range(2):
                mark = mp.send("ftp list /")
                mp.wait_for(r"Total size 0\.00 kByte", 20, since=mark)
            assert not any("timed out" in line for line in mp.lines)
    finally:
        gcs.close()


def test_mavproxy_param_ftp_before_it_knows_the_sysid_is_answered(tmp_path: Path) -> None:
    """MAVProxy's first parameter fetch (MAVFTP, 1 s after start) goes to target_system 0 when no
    heartbeat has come yet; the vehicle must answer it (it used to drop it: 'FTP: request timed
    out' after ten retries)."""
    with SimProcess(count=1, speedup=1.0, args=["--link-outage", "1:0:8"]) as sim:  # silent at first
        with MavproxyProcess(f"udpout:127.0.0.1:{sim.vehicles[0].port}", tmp_path / "mavproxy") as mp:
            mp.wait_for(r"Detected vehicle 1:1", 60)
            mp.wait_for(r"Received \d+ parameters", 60)
            # Once the vehicle is detected MAVProxy fetches again (target 1); the first fetch's
            # worker, bound to target 0, must end too: answered, not timed out after ten retries.
            # Its next retry (MAVProxy retries each second, wall clock) gets the answer.
            deadline = time.monotonic() + 30.0
            while True:
                mark = mp.send("ftp status")
                mp.wait_for(r"No transfer in progress|FTP session \d+", 20, since=mark)
                if any("No transfer in progress" in line for line in mp.lines[mark:]):
                    break
                assert time.monotonic() < deadline, mp.lines[-20:]
                time.sleep(0.5)
            assert not any("timed out" in line for line in mp.lines), mp.lines


def heartbeat_armed(conn: mavutil.mavfile, armed: bool, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.5)
        if hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1:
            if bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED) == armed:
                return
    raise AssertionError(f"heartbeat never showed armed={armed}")


def test_mavproxy_mission_upload_readback_arm_and_auto(plane: tuple[SimProcess, int], tmp_path: Path) -> None:
    _sim, port = plane
    sc = load_scenario("urban1")
    o = sc.origin
    items = [(o.lat_deg, o.lon_deg, o.alt_m), (o.lat_deg + 0.003, o.lon_deg + 0.004, 200.0),
             (o.lat_deg + 0.005, o.lon_deg - 0.002, 200.0)]
    mission = tmp_path / "mission.txt"
    rows = ["QGC WPL 110"]
    for k, (lat, lon, alt) in enumerate(items):  # item 0 = home (absolute), then relative-alt waypoints
        rows.append("\t".join(map(str, [k, int(k == 0), 0 if k == 0 else 3, 16, 0, 0, 0, 0, lat, lon, alt, 1])))
    mission.write_text("\n".join(rows) + "\n", encoding="utf-8")
    gcs = gcs_client(port)
    try:
        with MavproxyProcess(f"udpout:127.0.0.1:{port}", tmp_path / "mavproxy", modules="wp,mode,arm") as mp:
            mp.wait_for(r"Detected vehicle 1:1", 60)
            mark = mp.send("wp list")
            mp.wait_for(r"Requesting 0 waypoints", 20, since=mark)  # empty mission at start
            mark = mp.send(f"wp load {mission}")
            mp.wait_for(r"Sent all 3 waypoints", 20, since=mark)
            mp.wait_for(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 20, since=mark)
            mark = mp.send("wp list")
            mp.wait_for(r"Requesting 3 waypoints", 20, since=mark)
            got = []
            for _ in items:
                m = mp.wait_for(r"^16 (\d) ([-\d.]+) ([-\d.]+) ([-\d.]+) ", 20, since=mp.out.after_match)
                got.append((float(m.group(2)), float(m.group(3)), float(m.group(4))))
            for (lat, lon, alt), (glat, glon, galt) in zip(items, got):
                assert (glat, glon) == pytest.approx((lat, lon), abs=2e-7)  # degE7 on the wire
                assert galt == pytest.approx(alt, abs=1e-3)
            mark = mp.send("disarm force")
            mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 20, since=mark)
            heartbeat_armed(gcs, False)
            mark = mp.send("arm throttle")
            mp.wait_for(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 20, since=mark)
            heartbeat_armed(gcs, True)
            mark = mp.send("mode AUTO")
            mp.wait_for(r"\bMode AUTO\b", 20, since=mark)
            wait_heartbeat_mode(gcs, 10)
    finally:
        gcs.close()


@pytest.mark.parametrize("link", ["mavsdk-udpout", "sim-out-to-mavsdk-udpin"])
def test_mavsdk_reads_position_attitude_and_flight_mode(link: str) -> None:
    """MAVSDK either sends to the vehicle's port, or listens where ``--out`` pushes the stream."""
    base = free_udp_block(1)
    args: list[str] = []
    if link == "mavsdk-udpout":
        url = f"udpout://127.0.0.1:{base}"
    else:
        listen = base + 5  # between vehicle ports (base + 10 i); checked free just below
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", listen))
        args += ["--out", f"udp:127.0.0.1:{listen}"]
        url = f"udpin://127.0.0.1:{listen}"
    sc = load_scenario("urban1")
    with SimProcess(count=1, speedup=1.0, args=args, base_port=base):
        gcs = gcs_client(base)
        try:
            hb = wait_heartbeat_mode(gcs, LOITER)
            with MavsdkProbe(url, duration_s=40.0) as sdk:
                system = sdk.wait_event(90, event="system")  # mavsdk_server start-up: ~30 s seen on a loaded machine
                assert system == {"event": "system", "sysid": 1, "autopilot": "ARDUPILOT",
                                  "vehicle": "FIXED_WING", "connected": True}
                # The same instants through pymavlink. What queued on its socket while MAVSDK started
                # is dropped first: a full receive buffer had lost the messages of the instant MAVSDK
                # reported, and the first one after the drain was seconds later (22 vs 1.8 deg roll).
                while gcs.recv_match(blocking=False) is not None:
                    pass
                atts: dict[int, float] = {}
                gps: dict[int, Any] = {}

                def seen(us: object) -> bool:  # an instant pymavlink holds too (within 60 ms)
                    return isinstance(us, (int, float)) and min(abs(us / 1000.0 - t) for t in atts) <= 60

                tel = None
                deadline = time.monotonic() + 30
                while tel is None and time.monotonic() < deadline:
                    stop = time.monotonic() + 1.0
                    while time.monotonic() < stop:
                        m = gcs.recv_match(type=["ATTITUDE", "GLOBAL_POSITION_INT"], blocking=True, timeout=0.5)
                        if m is not None and m.get_type() == "ATTITUDE":
                            atts[m.time_boot_ms] = m.roll
                        elif m is not None:
                            gps[m.time_boot_ms] = m
                    if atts and gps:
                        try:
                            tel = sdk.wait_event(1.0, event="telemetry", att_time_us=seen)
                        except TimeoutError:
                            pass
                assert tel is not None, "no MAVSDK attitude of an instant pymavlink also received"
                t_ms = tel["att_time_us"] / 1000.0
                att_roll = atts[min(atts, key=lambda t: abs(t - t_ms))]
                gp = gps[min(gps, key=lambda t: abs(t - t_ms))]
                # Near the scenario origin (the area is 1.5 km across), at the scenario altitude.
                assert abs(tel["lat"] - sc.origin.lat_deg) < 0.03 and abs(tel["lon"] - sc.origin.lon_deg) < 0.03
                assert tel["lat"] == pytest.approx(gp.lat * 1e-7, abs=0.0006)  # < 1 s of flight apart
                assert tel["lon"] == pytest.approx(gp.lon * 1e-7, abs=0.0006)
                assert tel["alt_rel"] == pytest.approx(sc.vehicle.altitude_m, abs=1.0)
                assert tel["alt_abs"] == pytest.approx(sc.origin.alt_m + sc.vehicle.altitude_m, abs=1.0)
                # Roll agrees with pymavlink's ATTITUDE of the same instant (within 60 ms; the loiter
                # roll varies while the vehicle flies out onto its circle, so no fixed bank is
                # assumed); positive roll = right bank on both sides; level pitch.
                assert abs(tel["roll_deg"]) <= sc.vehicle.roll_limit_deg + 0.5
                assert tel["roll_deg"] == pytest.approx(math.degrees(att_roll), abs=3.0)
                if abs(tel["roll_deg"]) > 5.0:
                    assert math.copysign(1, tel["roll_deg"]) == math.copysign(1, att_roll)
                assert abs(tel["pitch_deg"]) < 1.0
                assert -180.0 <= tel["yaw_deg"] <= 360.0
                assert tel["mode"] == "HOLD"  # MAVSDK's name for ArduPlane LOITER
                # Health from SYS_STATUS / HOME_POSITION, armed and airborne, typed parameters.
                health = sdk.wait_event(20, event="health")
                assert all(health[k] for k in health if k.startswith("is_")), health
                assert health["armed"] is True and health["in_air"] is True
                assert health["roll_limit_deg"] == pytest.approx(sc.vehicle.roll_limit_deg)
                assert health["sysid_thismav"] == 1
                # A mode change made by another GCS shows up in MAVSDK's flight mode.
                gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                          hb.base_mode | mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                          RTL, 0, 0, 0, 0, 0)
                tel = sdk.wait_event(20, event="telemetry", mode="RETURN_TO_LAUNCH")
                assert tel["connected"] is True
                # MAVSDK's own commands (Action -> DO_SET_MODE with ArduPlane numbers, telemetry
                # rate -> SET_MESSAGE_INTERVAL), checked through the other client.
                assert sdk.action("hold")["result"] == "SUCCESS"
                wait_heartbeat_mode(gcs, LOITER)
                assert sdk.action("rtl")["result"] == "SUCCESS"
                wait_heartbeat_mode(gcs, RTL)
                assert sdk.action("position_rate_2hz")["result"] == "SUCCESS"
                assert median_interval_ms(gcs, "GLOBAL_POSITION_INT") == pytest.approx(500.0, abs=25.0)
        finally:
            gcs.close()


def test_mavproxy_with_signing_key(tmp_path: Path) -> None:
    """MAVProxy's ``signing key <passphrase>`` (SHA-256 of it) talks to ``--signing-key <passphrase>``."""
    with SimProcess(count=1, speedup=1.0, args=["--signing-key", "cotrack-interop"]) as sim:
        base = sim.vehicles[0].port
        with MavproxyProcess(f"udpout:127.0.0.1:{base}", tmp_path / "mavproxy", modules="signing,mode") as mp:
            mp.wait_for(r"Waiting for heartbeat", 60)
            # Unsigned heartbeats from MAVProxy are rejected, so the vehicle does not answer it.
            time.sleep(2.5)
            assert not any("Detected vehicle" in line for line in mp.lines)
            mark = mp.send("signing key cotrack-interop")
            mp.wait_for(r"Setup signing key", 10, since=mark)
            mp.wait_for(r"Detected vehicle 1:1", 20, since=mark)
            mp.wait_for(r"\bMode LOITER\b|^LOITER>", 20, since=mark)
            mark = mp.send("mode GUIDED")
            mp.wait_for(r"\bMode GUIDED\b", 20, since=mark)
    result = sim.result
    assert result is not None
    assert result.stats[1]["unsigned"] >= 1, result.stats  # MAVProxy's frames before the key was set
