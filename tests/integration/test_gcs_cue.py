"""An operator's cue, the three ways in, against real processes: MAVLink ROI through the router, MQTT, --cue.

- A pymavlink tool on ``--out`` sends ``MAV_CMD_DO_SET_ROI_LOCATION`` (COMMAND_LONG, then
  COMMAND_INT) to vehicle 2: the ground station answers COMMAND_ACK ACCEPTED as vehicle 2,
  does not forward it, and hands the cue to the planner's search; one in a building is DENIED,
  one in a local frame UNSUPPORTED, and both change nothing.
- The MQTT command ``cue`` through a real mosquitto broker: accepted, refused with the reason
  (building, outside the map, NaN), the rejections counted.
- ``--cue`` in a building: exit status 2 with the reason; a good one reaches the first decision.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time

import pytest

from gcs_planner.adapters.mqtt_bridge import BridgeConfig, MqttBridge
from protocol.frames import GeoOrigin
from tests.helpers.gcs import ROOT, _env, read_summary, start_planner, start_sim
from tests.helpers.mqtt import Collector, Mosquitto, mosquitto_broker  # noqa: F401
from tests.helpers.net import free_udp_block
from uavworld.map import load_map

pytestmark = pytest.mark.integration

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

CITY = load_map("urban1")
ORIGIN = GeoOrigin(CITY.origin.lat_deg, CITY.origin.lon_deg, CITY.origin.alt_m)
FREE, HOUSE = (100.0, 100.0), (600.0, 800.0)  # open ground / inside a building of urban1
ROI = 195  # MAV_CMD_DO_SET_ROI_LOCATION


def _latlon(xy: tuple[float, float]) -> tuple[float, float]:
    lat, lon, _ = ORIGIN.enu_to_geodetic(xy[0], xy[1], 0.0)
    return float(lat), float(lon)


def _acks(conn, send, timeout_s: float = 20.0) -> list:
    """Send (again, UDP) until a COMMAND_ACK of the ROI arrives; then every ACK of the next second."""
    deadline = time.monotonic() + timeout_s
    got: list = []
    while not got and time.monotonic() < deadline:
        send()
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if m is not None and m.command == ROI:
                got.append(m)
    return got


def test_roi_from_a_router_tool_is_a_cue_acknowledged_as_the_vehicle(tmp_path):
    base, out_port = free_udp_block(3), free_udp_block(1)
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{out_port}", source_system=250, source_component=190)
    summary = tmp_path / "run.json"
    gcs = start_planner(base, method="lgvf", max_evals=None,
                        extra=["--out", f"udp:127.0.0.1:{out_port}", "--duration", "25", "--summary", str(summary),
                               "--timeout", "120"])
    sim = start_sim(base, speedup=4, duration_s=80)
    try:
        assert client.recv_match(type="HEARTBEAT", blocking=True, timeout=30) is not None
        lat, lon = _latlon(FREE)
        ok = _acks(client, lambda: client.mav.command_long_send(2, 1, ROI, 0, 0, 0, 0, 0, lat, lon, 0.0))
        assert [(a.result, a.get_srcSystem(), a.target_system) for a in ok] == [(0, 2, 250)]  # ACCEPTED, once
        hlat, hlon = _latlon(HOUSE)
        denied = _acks(client, lambda: client.mav.command_int_send(2, 1, 6, ROI, 0, 0, 0, 0, 0, 0, int(hlat * 1e7),
                                                                  int(hlon * 1e7), 0.0))
        assert [a.result for a in denied] == [2]  # MAV_RESULT_DENIED
        local = _acks(client, lambda: client.mav.command_int_send(2, 1, 4, ROI, 0, 0, 0, 0, 0, 0, 100, 100, 0.0))
        assert [a.result for a in local] == [3]  # MAV_RESULT_UNSUPPORTED (a local frame)
        assert gcs.wait(150) == 0, gcs.output()
    finally:
        client.close()
        sim.stop()
        gcs.stop()
    s = read_summary(summary)
    extra = s["extra"]
    accepted = [c for c in extra["cues"] if "refused" not in c]
    assert len(accepted) == 1 and accepted[0]["x_m"] == pytest.approx(FREE[0], abs=0.5)
    assert extra["cues_refused"] == 2
    applied = extra["cues_applied"]
    assert len(applied) == 1 and applied[0]["search"] in ("applied", "kept"), applied
    assert extra["routers"][0]["roi_commands"] >= 3


async def test_mqtt_cue_command_is_checked_and_answered(mosquitto_broker: Mosquitto) -> None:  # noqa: F811
    from gcs_planner.app import AppConfig, GroundStation

    gs = GroundStation(AppConfig(scenario="urban1", vehicles=("udp:127.0.0.1:9",), planner_executor="thread"))
    try:
        cfg = BridgeConfig.from_url(mosquitto_broker.url, fleet="cue", reconnect_min_s=0.1, reconnect_max_s=0.5)
        async with MqttBridge(cfg, gs.handle_command) as bridge:
            deadline = time.monotonic() + 15
            while not bridge.stats.connected:
                assert time.monotonic() < deadline, "bridge never connected"
                await asyncio.sleep(0.02)
            lat, lon = _latlon(FREE)
            sent = [{"id": 1, "cmd": "cue", "x": FREE[0], "y": FREE[1], "radius_m": 120},
                    {"id": 2, "cmd": "cue", "x": HOUSE[0], "y": HOUSE[1]},
                    {"id": 3, "cmd": "cue", "x": 2000, "y": 100},
                    {"id": 4, "cmd": "cue", "lat": lat, "lon": lon}]
            async with Collector(mosquitto_broker.port, "cotrack/cue/cmd/reply") as sub:
                for c in sent:
                    await sub.publish("cotrack/cue/cmd", json.dumps(c))
                await sub.publish("cotrack/cue/cmd", '{"id": 5, "cmd": "cue", "x": NaN, "y": 1}')
                deadline = time.monotonic() + 15
                while len(sub.messages) < 5:
                    assert time.monotonic() < deadline, f"replies: {sub.messages}"
                    await asyncio.sleep(0.02)
                replies = {d["id"]: d for _, d, _ in sub.messages}
        assert replies[1]["ok"] is True and replies[1]["result"]["cue"]["radius_m"] == 120.0
        assert replies[2]["ok"] is False and "inside a building" in replies[2]["error"]
        assert replies[3]["ok"] is False and "outside the map" in replies[3]["error"]
        assert replies[4]["ok"] is True and replies[4]["result"]["cue"]["x_m"] == pytest.approx(FREE[0], abs=0.5)
        assert replies[5]["ok"] is False and "finite" in replies[5]["error"]
        assert bridge.stats.commands_ok == 2 and bridge.stats.commands_rejected == 3
        assert [c.radius_m for c in gs.decision_loop._pending_cues] == [120.0, 150.0]  # the refused changed nothing
        assert gs.cues.refused == 2
    finally:
        gs.host.shutdown()


def test_cli_cue_in_a_building_exits_2_and_a_good_one_reaches_the_search(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "gcs_planner", "--scenario", "urban1", "--cue", "600,800,100"],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--cue 600,800,100: cue (600.0, 800.0) m is inside a building" in bad.stderr
    nan = subprocess.run([sys.executable, "-m", "gcs_planner", "--scenario", "urban1", "--cue", "nan,3"],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=120)
    assert nan.returncode == 2 and "finite" in nan.stderr
    base = free_udp_block(3)
    summary = tmp_path / "run.json"
    gcs = start_planner(base, method="lgvf", max_evals=None,
                        extra=["--cue", "100,100,120", "--duration", "5", "--summary", str(summary), "--timeout", "90"])
    sim = start_sim(base, speedup=4, duration_s=60)
    try:
        assert gcs.wait(120) == 0, gcs.output()
    finally:
        sim.stop()
        gcs.stop()
    s = read_summary(summary)
    applied = s["extra"]["cues_applied"]
    assert len(applied) == 1 and applied[0]["source"] == "--cue" and applied[0]["radius_m"] == 120.0
    assert applied[0]["t_s"] == pytest.approx(s["first_decision_t_s"], abs=0.001)
    assert s["startup_wall_s"] > 0 and s["first_decision_ms"] > 0
