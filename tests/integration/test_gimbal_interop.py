"""The gimbal protocol v2 against a running simulator: a pymavlink client, MAVProxy and MAVSDK.

- pymavlink: the manager's information, PITCHYAW acknowledged and the device's attitude
  following it within the slew rate, a pitch outside the limits DENIED with nothing moving, a
  region of interest (COMMAND_INT, degE7) tracked from the moving aircraft (checked against
  the vehicle's own GLOBAL_POSITION_INT of the same instant), ROI_NONE back to straight down.
- MAVProxy 1.8.x: its ``gimbal`` module (``angle``, ``roi``, ``rate``, ``mode``; it needs a
  headless stand-in for its map import, ``tests/helpers/mavproxy_headless``) and its generic
  ``long`` command with the v2 commands; the pointing checked through a pymavlink client.
- MAVSDK 4.1.0 (native binding): its Gimbal plugin finds the gimbal (manager 1, device 154),
  takes control, sets angles once and streamed, is refused an angle above the limits, points
  at a region of interest, releases control (``tests/helpers/mavsdk_gimbal.py``).

Rates are sim time at speed-up 1 (the tools' own timers run on the wall clock); every wait is
for a message or an event, with generous timeouts.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from protocol.frames import GeoOrigin  # noqa: E402
from protocol.gimbal import GIMBAL_COMPID, quaternion_pointing  # noqa: E402
from sim_vehicle.scenario import load_scenario  # noqa: E402
from tests.helpers.interop import MavproxyProcess  # noqa: E402
from tests.helpers.paths import REPO  # noqa: E402
from tests.helpers.sim import SimProcess  # noqa: E402
from uavworld.camera import boresight, clamp_tilt, pointing_to  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.interop, pytest.mark.timeout(240)]

ml = mavutil.mavlink
SC = load_scenario("downtown-pointable")
ORIGIN = GeoOrigin(SC.origin.lat_deg, SC.origin.lon_deg, SC.origin.alt_m)
RATE = math.radians(SC.sensor.slew_rate_dps)
TILT = math.radians(SC.sensor.max_tilt_deg)
HEADLESS = str(Path(__file__).resolve().parents[1] / "helpers" / "mavproxy_headless")


@pytest.fixture
def sim() -> Iterator[SimProcess]:
    with SimProcess(count=1, speedup=1.0, scenario="downtown-pointable") as s:
        yield s


def client(port: int) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190)
    conn.mav.heartbeat_send(ml.MAV_TYPE_GCS, ml.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


def wait_msg(conn: mavutil.mavfile, kind: str, timeout_s: float = 20.0, **match: object) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=1.0)
        if m is not None and all(getattr(m, k) == v for k, v in match.items()):
            return m
    raise AssertionError(f"no {kind} {match} within {timeout_s} s")


def ack(conn: mavutil.mavfile, cmd: int, timeout_s: float = 20.0) -> int:
    m = wait_msg(conn, "COMMAND_ACK", timeout_s, command=cmd)
    return int(m.result)  # type: ignore[attr-defined]


def attitudes(conn: mavutil.mavfile, until: object, timeout_s: float = 30.0) -> list[tuple[float, float, float]]:
    """(t_s, yaw, pitch) of the device's attitude reports until ``until(yaw, pitch)`` holds."""
    out: list[tuple[float, float, float]] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="GIMBAL_DEVICE_ATTITUDE_STATUS", blocking=True, timeout=1.0)
        if m is None or m.get_srcComponent() != GIMBAL_COMPID:
            continue
        assert m.flags & ml.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
        yaw, pitch = quaternion_pointing(m.q)
        out.append((m.time_boot_ms * 1e-3, yaw, pitch))
        if until(yaw, pitch):  # type: ignore[operator]
            return out
    raise AssertionError(f"the attitude never got there; last {out[-3:]}")


def off(yaw: float, pitch: float, yaw1: float, pitch1: float) -> float:
    return math.acos(float(np.clip(boresight(yaw, pitch) @ boresight(yaw1, pitch1), -1.0, 1.0)))


def near(yaw: float, pitch: float, tol: float = math.radians(0.05)) -> object:
    return lambda y, p: off(y, p, yaw, pitch) < tol


def drain(conn: mavutil.mavfile) -> None:
    while conn.recv_match(blocking=False) is not None:
        pass


def roi_check(conn: mavutil.mavfile, roi_enu: np.ndarray, samples: int = 5) -> None:
    """Attitude and GLOBAL_POSITION_INT of the same tick: the boresight on the ROI (within the tilt limit)."""
    drain(conn)
    pos: dict[int, object] = {}
    checked = 0
    deadline = time.monotonic() + 30.0
    while checked < samples and time.monotonic() < deadline:
        m = conn.recv_match(type=["GLOBAL_POSITION_INT", "GIMBAL_DEVICE_ATTITUDE_STATUS"], blocking=True, timeout=1.0)
        if m is None:
            continue
        if m.get_type() == "GLOBAL_POSITION_INT":
            pos[m.time_boot_ms] = m
            continue
        p = pos.get(m.time_boot_ms)
        if p is None:
            continue
        e, n, _ = ORIGIN.geodetic_to_enu(p.lat * 1e-7, p.lon * 1e-7, ORIGIN.alt_m)  # type: ignore[attr-defined]
        cam = np.array([float(e), float(n), p.relative_alt * 1e-3])  # type: ignore[attr-defined]
        want = clamp_tilt(*pointing_to(cam, roi_enu), TILT)
        assert off(*quaternion_pointing(m.q), float(want[0]), float(want[1])) < math.radians(0.2)
        checked += 1
    assert checked == samples


def test_pymavlink_commands_acks_and_the_attitude_following_within_the_slew_rate(sim: SimProcess) -> None:
    conn = client(sim.vehicles[0].port)
    try:
        conn.mav.command_long_send(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0, ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION,
                                   0, 0, 0, 0, 0, 0)
        assert ack(conn, ml.MAV_CMD_REQUEST_MESSAGE) == ml.MAV_RESULT_ACCEPTED
        info = wait_msg(conn, "GIMBAL_MANAGER_INFORMATION")
        assert info.gimbal_device_id == GIMBAL_COMPID  # type: ignore[attr-defined]
        assert math.degrees(info.pitch_max) == pytest.approx(-90.0 + SC.sensor.max_tilt_deg)  # type: ignore[attr-defined]
        attitudes(conn, near(0.0, -0.5 * math.pi, tol=1e-3))  # streaming at 10 Hz, straight down at first
        conn.mav.command_long_send(1, 1, ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -40.0, 120.0, math.nan,
                                   math.nan, ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0, 0)
        assert ack(conn, ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == ml.MAV_RESULT_ACCEPTED
        track = attitudes(conn, near(math.radians(120.0), math.radians(-40.0)))
        assert len(track) >= 4  # 50 deg at 90 deg/s: over half a second of 10 Hz reports
        for (t0, y0, p0), (t1, y1, p1) in zip(track, track[1:], strict=False):
            assert off(y0, p0, y1, p1) <= RATE * (t1 - t0) + 1e-3
        # refused: pitch above the limit, nothing moves
        conn.mav.command_long_send(1, 1, ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0, -10.0, 0.0, math.nan,
                                   math.nan, ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK, 0, 0)
        assert ack(conn, ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) == ml.MAV_RESULT_DENIED
        drain(conn)
        still = [attitudes(conn, lambda y, p: True)[0] for _ in range(10)]  # the next second of reports
        assert all(off(y, p, math.radians(120.0), math.radians(-40.0)) < 1e-4 for _, y, p in still), still
        # a region of interest, COMMAND_INT in degE7, tracked from the moving aircraft
        start = SC.uavs[0]
        roi = np.array([start.x + 120.0, start.y - 80.0, 0.0])
        lat, lon, _ = (float(v) for v in ORIGIN.enu_to_geodetic(roi[0], roi[1], 0.0))
        conn.mav.command_int_send(1, 1, ml.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ml.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0,
                                  0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 0.0)
        assert ack(conn, ml.MAV_CMD_DO_SET_ROI_LOCATION) == ml.MAV_RESULT_ACCEPTED
        conn.mav.command_long_send(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                   100_000, 0, 0, 0, 0, 0)  # 10 Hz, in step with the attitude reports
        assert ack(conn, ml.MAV_CMD_SET_MESSAGE_INTERVAL) == ml.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 30.0
        while True:  # converged once a same-tick pair agrees; then five more must
            try:
                roi_check(conn, roi, samples=5)
                break
            except AssertionError:
                assert time.monotonic() < deadline, "the gimbal never settled on the region of interest"
        conn.mav.command_long_send(1, 1, ml.MAV_CMD_DO_SET_ROI_NONE, 0, 0, 0, 0, 0, 0, 0, 0)
        assert ack(conn, ml.MAV_CMD_DO_SET_ROI_NONE) == ml.MAV_RESULT_ACCEPTED
        attitudes(conn, lambda y, p: p < -0.5 * math.pi + 1e-4)
    finally:
        conn.close()


def test_mavproxy_gimbal_module_and_long_commands(sim: SimProcess, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    port = sim.vehicles[0].port
    conn = client(port)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([HEADLESS, os.environ.get("PYTHONPATH", "")]))
    try:
        with MavproxyProcess(f"udpout:127.0.0.1:{port}", tmp_path / "mavproxy", modules="param,mode,cmdlong") as mp:
            mp.wait_for(r"Detected vehicle 1:1", 60)
            mp.wait_for(r"Detected vehicle 1:154", 30)  # the gimbal device's heartbeat
            mark = mp.send("module load gimbal")
            mp.wait_for(r"Loaded module gimbal", 30, since=mark)
            # `gimbal angle ROLL PITCH YAW`: DO_MOUNT_CONTROL, yaw from the heading (ArduPilot's mount)
            mark = mp.send("gimbal angle 0 -45 30")
            mp.wait_for(r"COMMAND_ACK: DO_MOUNT_CONTROL: ACCEPTED", 20, since=mark)
            drain(conn)
            attitudes(conn, lambda y, p: abs(math.degrees(p) + 45.0) < 0.01)
            # `gimbal roi LAT LON ALT`: DO_MOUNT_CONTROL in GPS_POINT mode
            start = SC.uavs[0]
            roi = np.array([start.x - 100.0, start.y + 60.0, 0.0])
            lat, lon, _ = (float(v) for v in ORIGIN.enu_to_geodetic(roi[0], roi[1], 0.0))
            mark = mp.send(f"gimbal roi {lat:.7f} {lon:.7f} 0")
            mp.wait_for(r"COMMAND_ACK: DO_MOUNT_CONTROL: ACCEPTED", 20, since=mark)
            conn.mav.command_long_send(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                       ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000, 0, 0, 0, 0, 0)
            deadline = time.monotonic() + 30.0
            while True:
                try:
                    roi_check(conn, roi, samples=3)
                    break
                except AssertionError:
                    assert time.monotonic() < deadline, "MAVProxy's ROI never pointed the gimbal"
            # `gimbal mode neutral` then `gimbal mode rc` (no RC input here: DENIED)
            mark = mp.send("gimbal mode neutral")
            mp.wait_for(r"COMMAND_ACK: DO_MOUNT_CONFIGURE: ACCEPTED", 20, since=mark)
            attitudes(conn, lambda y, p: p < -0.5 * math.pi + 1e-4)
            mark = mp.send("gimbal mode rc")
            mp.wait_for(r"COMMAND_ACK: DO_MOUNT_CONFIGURE: DENIED", 20, since=mark)
            # `gimbal rate ROLL PITCH YAW` (deg/s): GIMBAL_MANAGER_SET_ATTITUDE every second, no ACK
            mp.send("gimbal rate 0 20 0")
            track = attitudes(conn, lambda y, p: p > math.radians(-60.0))
            rising = [p for _, _, p in track if p > -0.5 * math.pi + 1e-3]
            assert rising == sorted(rising)  # pitching up
            mp.send("gimbal angle 0 -90 0")  # stops the rate stream (and looks down)
            # the v2 command through MAVProxy's generic `long`
            mark = mp.send(f"long DO_GIMBAL_MANAGER_PITCHYAW -40 120 nan nan {ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK} 0 154")
            mp.wait_for(r"COMMAND_ACK: DO_GIMBAL_MANAGER_PITCHYAW: ACCEPTED", 20, since=mark)
            attitudes(conn, near(math.radians(120.0), math.radians(-40.0)))
            mark = mp.send(f"long DO_GIMBAL_MANAGER_PITCHYAW 20 0 nan nan {ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK} 0 154")
            mp.wait_for(r"COMMAND_ACK: DO_GIMBAL_MANAGER_PITCHYAW: DENIED", 20, since=mark)
            mark = mp.send("long DO_SET_ROI_NONE")
            mp.wait_for(r"COMMAND_ACK: DO_SET_ROI_NONE: ACCEPTED", 20, since=mark)
            attitudes(conn, lambda y, p: p < -0.5 * math.pi + 1e-4)
    finally:
        conn.close()


def test_mavsdk_gimbal_plugin(sim: SimProcess) -> None:
    start = SC.uavs[0]
    lat, lon, _ = (float(v) for v in ORIGIN.enu_to_geodetic(start.x + 100.0, start.y + 100.0, 0.0))
    proc = subprocess.run([sys.executable, "-m", "tests.helpers.mavsdk_gimbal", f"udpout://127.0.0.1:{sim.vehicles[0].port}",
                           f"{lat:.7f}", f"{lon:.7f}"], cwd=REPO, capture_output=True, text=True, timeout=200,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))
    # each JSON object without anything MAVSDK's C++ log might write after it
    events = [json.JSONDecoder().raw_decode(line)[0] for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    by = {(e["event"], e.get("call") or e.get("after")): e for e in events}
    gimbals = next(e for e in events if e["event"] == "gimbals")["list"]
    assert gimbals == [{"gimbal_id": 1, "manager_compid": 1, "device_id": GIMBAL_COMPID, "vendor": "cotrack",
                        "model": "sim pointable"}]
    control = next(e for e in events if e["event"] == "control")
    assert control["mode"] == "PRIMARY"  # from GIMBAL_MANAGER_STATUS
    results = {e["call"]: e["result"] for e in events if e["event"] == "result"}
    assert results == {"take_control": "SUCCESS", "set_angles_once": "SUCCESS", "set_angles_too_high": "ERROR",
                       "set_angles_stream": "SUCCESS", "set_roi_location": "SUCCESS", "release_control": "SUCCESS"}
    for step in ("set_angles_once", "set_angles_stream", "set_roi_location"):
        assert by[("attitude", step)]["off_deg"] < 0.5, by[("attitude", step)]
    once, refused = by[("attitude", "set_angles_once")], by[("attitude", "set_angles_too_high")]
    assert (refused["pitch_deg"], refused["yaw_deg"]) == pytest.approx((once["pitch_deg"], once["yaw_deg"]), abs=1e-3)
