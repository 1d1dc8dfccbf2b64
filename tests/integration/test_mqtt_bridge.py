"""The MQTT bridge against a real mosquitto broker on a free loopback port."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import textwrap
import time
from typing import Any

import numpy as np
import pytest

from gcs_planner.adapters.mqtt_bridge import BridgeConfig, MqttBridge
from gcs_planner.contract import Decision, UavObs
from tests.helpers.mqtt import (  # noqa: F401
    Collector,
    Mosquitto,
    mosquitto_broker,
    require_mosquitto,
)
from tests.helpers.net import free_tcp_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


def _uav(sysid: int, east: float = 10.0) -> UavObs:
    return UavObs(sysid, east, -20.0, 200.0, math.radians(90.0), math.radians(-10.0), 30.0, math.radians(45.0), 0.6)


def _decision(t_s: float = 4.0) -> Decision:
    n, horizon = 2, 3
    return Decision(
        t_s=t_s, sysids=(1, 2), roll_cmd=np.radians([10.0, -20.0]), plan=np.radians(np.full((n, horizon), 5.0)),
        predicted_paths=np.arange(n * horizon * 2, dtype=float).reshape(n, horizon, 2),
        target_pred=np.ones((horizon, 2)), target_cov=np.tile(np.eye(2), (horizon, 1, 1)),
        target_est=np.array([100.0, 50.0, 3.0, -1.0, 0.0, 0.0]),
        target_est_cov=np.diag([16.0, 9.0, 1.0, 1.0, 0.1, 0.1]), cost=float("nan"), nfev=900, solve_s=0.12,
    )


async def _until(cond, timeout_s: float = 15.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached within {timeout_s} s")
        await asyncio.sleep(0.02)


def _cfg(broker_url: str, **kw: Any) -> BridgeConfig:
    kw.setdefault("reconnect_min_s", 0.1)
    kw.setdefault("reconnect_max_s", 0.5)
    return BridgeConfig.from_url(broker_url, fleet="t1", **kw)


async def test_publishes_json_topics_and_retained_status(mosquitto_broker: Mosquitto) -> None:  # noqa: F811 - the fixture imported above
    async with MqttBridge(_cfg(mosquitto_broker.url)) as bridge:
        await _until(lambda: bridge.stats.connected, what="connected")
        async with Collector(mosquitto_broker.port) as sub:  # subscribes after 'online' was sent
            status = await sub.wait_for(lambda t, d, r: t == "cotrack/t1/status" and r, what="retained status")
            assert status == {"status": "online", "fleet": "t1"}
            bridge.publish_states(3.5, [_uav(1), _uav(2, east=70.0)])
            bridge.publish_decision(_decision(), method="cro")
            bridge.publish_metrics(4.0, cost=1.25, detected=True, min_separation_m=61.0)
            bridge.publish_event(4.0, "vehicle 2 lost", "warning")
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/events", what="event")
            s2 = sub.on("cotrack/t1/vehicle/2/state")[-1]
            assert s2["sysid"] == 2 and s2["east_m"] == 70.0 and s2["t"] == 3.5
            assert s2["yaw_deg"] == pytest.approx(90.0) and s2["roll_deg"] == pytest.approx(-10.0)
            assert sub.on("cotrack/t1/vehicle/1/state")[-1]["east_m"] == 10.0
            plan = sub.on("cotrack/t1/plan")[-1]
            assert plan["method"] == "cro" and plan["sysids"] == [1, 2]
            assert plan["roll_cmd_deg"] == pytest.approx([10.0, -20.0])
            assert np.array(plan["predicted_paths_m"]).shape == (2, 3, 2)
            assert plan["cost"] is None  # NaN cost -> JSON null, never an invalid 'NaN' token
            est = sub.on("cotrack/t1/target/estimate")[-1]
            assert (est["east_m"], est["north_m"], est["ve_mps"]) == (100.0, 50.0, 3.0)
            assert est["cov_m2"] == [[16.0, 0.0], [0.0, 9.0]] and est["sigma_max_m"] == 4.0
            assert sub.on("cotrack/t1/metrics")[-1] == {"t": 4.0, "cost": 1.25, "detected": True,
                                                         "min_separation_m": 61.0}
            assert sub.on("cotrack/t1/events")[-1] == {"t": 4.0, "level": "WARNING", "text": "vehicle 2 lost"}
        assert bridge.stats.published == 6 and bridge.pending == 0  # 2 states, plan, estimate, metrics, event
    # Clean stop: retained offline with clean=true (no will).
    async with Collector(mosquitto_broker.port, "cotrack/t1/status") as sub:
        st = await sub.wait_for(lambda t, d, r: r, what="retained offline")
        assert st == {"status": "offline", "fleet": "t1", "clean": True}


async def test_last_will_on_ungraceful_drop(mosquitto_broker: Mosquitto) -> None:  # noqa: F811 - the fixture imported above
    code = textwrap.dedent(f"""
        import asyncio
        from gcs_planner.adapters.mqtt_bridge import BridgeConfig, MqttBridge
        async def main():
            b = MqttBridge(BridgeConfig.from_url({mosquitto_broker.url!r}, fleet="crash"))
            b.start()
            while not b.stats.connected:
                await asyncio.sleep(0.02)
            print("connected", flush=True)
            await asyncio.sleep(60)
        asyncio.run(main())
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        async with Collector(mosquitto_broker.port, "cotrack/crash/status") as sub:
            line = await asyncio.wait_for(asyncio.to_thread(proc.stdout.readline), 30)
            assert line.strip() == b"connected", proc.stderr.read() if proc.poll() is not None else line
            await sub.wait_for(lambda t, d, r: d.get("status") == "online", what="online")
            proc.kill()  # no DISCONNECT packet: the broker must send the will
            proc.wait(timeout=10)
            will = await sub.wait_for(lambda t, d, r: d.get("status") == "offline", what="last will")
            assert will == {"status": "offline", "fleet": "crash", "clean": False}
        async with Collector(mosquitto_broker.port, "cotrack/crash/status") as late:
            st = await late.wait_for(lambda t, d, r: r, what="retained will")
            assert st["status"] == "offline"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


async def test_commands_are_acknowledged(mosquitto_broker: Mosquitto) -> None:  # noqa: F811 - the fixture imported above
    calls: list[dict[str, Any]] = []

    def handle(cmd: dict[str, Any]) -> dict[str, Any]:
        calls.append(cmd)
        if cmd["cmd"] == "resume":
            raise RuntimeError("not paused")
        if cmd["cmd"] == "method" and cmd["method"] == "lgvf":
            return {"ok": False, "error": "lgvf is not available in this build"}
        return {"state": "paused" if cmd["cmd"] == "pause" else "ok"}

    async with MqttBridge(_cfg(mosquitto_broker.url), handle) as bridge:
        await _until(lambda: bridge.stats.connected, what="connected")
        async with Collector(mosquitto_broker.port, "cotrack/t1/cmd/reply") as sub:
            sent = [
                json.dumps({"id": 1, "cmd": "pause"}),
                "{not json",
                json.dumps({"id": "m", "cmd": "method", "method": "simplex"}),
                json.dumps({"id": 3, "cmd": "weights", "w1": 2, "w3": 0.5}),
                json.dumps({"id": 4, "cmd": "resume"}),
                json.dumps({"id": 5, "cmd": "method", "method": "LGVF"}),
                json.dumps([1, 2]),
                json.dumps({"id": 7, "cmd": "method", "method": "pso"}),
            ]
            for s in sent:
                await sub.publish("cotrack/t1/cmd", s)
            await _until(lambda: len(sub.messages) >= len(sent), what="all replies")
            replies = {json.dumps(d["id"]): d for _, d, _ in sub.messages}
        assert replies["1"] == {"id": 1, "ok": True, "error": None, "result": {"state": "paused"}}
        assert replies["3"]["ok"] is True
        assert replies["7"]["ok"] is True
        assert replies['"m"']["ok"] is False and "cro, ga, pso, cmaes, lgvf" in replies['"m"']["error"]
        assert replies["4"] == {"id": 4, "ok": False, "error": "RuntimeError: not paused", "result": None}
        assert replies["5"]["ok"] is False and "not available" in replies["5"]["error"]
        nulls = [d for _, d, _ in sub.messages if d["id"] is None]
        assert len(nulls) == 2 and all(not d["ok"] for d in nulls)
        assert any("not valid JSON" in d["error"] for d in nulls)
        assert {"cmd": "weights", "w1": 2.0, "w3": 0.5} in calls
        assert {"cmd": "method", "method": "pso"} in calls
        assert all(c["cmd"] != "method" or c["method"] in ("lgvf", "pso") for c in calls)  # 'simplex' never reached
        st = bridge.stats
        assert (st.commands_ok, st.commands_rejected, st.commands_malformed) == (3, 5, 3)


async def test_broker_restart_reconnects_without_blocking(mosquitto_broker: Mosquitto) -> None:  # noqa: F811 - the fixture imported above
    cmds: list[dict[str, Any]] = []
    bridge = MqttBridge(_cfg(mosquitto_broker.url, keepalive_s=2, max_pending=50), lambda c: cmds.append(c) or {})
    async with bridge:
        await _until(lambda: bridge.stats.connected, what="connected")
        mosquitto_broker.kill()
        await _until(lambda: not bridge.stats.connected, what="disconnect noticed")
        worst = 0.0
        for k in range(300):  # a 'planner' keeps publishing while the broker is down
            t0 = time.perf_counter()
            bridge.publish_states(float(k), [_uav(1, east=float(k)), _uav(2), _uav(3)])
            bridge.publish_event(float(k), f"tick {k}")
            worst = max(worst, time.perf_counter() - t0)
            if k % 50 == 0:
                await asyncio.sleep(0)  # let the bridge run its reconnect attempts
        assert worst < 0.05, f"a publish call took {worst * 1e3:.1f} ms"
        assert bridge.pending <= 50
        assert bridge.stats.superseded > 0 and bridge.stats.dropped > 0
        await asyncio.sleep(0.6)  # a few failed attempts against the dead port
        assert bridge.stats.connect_failures >= 1
        mosquitto_broker.start()
        async with Collector(mosquitto_broker.port) as sub:
            await _until(lambda: bridge.stats.reconnects >= 1 and bridge.stats.connected, what="reconnected")
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/status" and d["status"] == "online", what="online")
            # The latest coalesced state per topic survived the outage and was sent on reconnect.
            await _until(lambda: bridge.pending == 0, what="backlog flushed")
            bridge.publish_state(1000.0, _uav(1, east=1234.0))
            got = await sub.wait_for(lambda t, d, r: t == "cotrack/t1/vehicle/1/state" and d["t"] == 1000.0,
                                     what="state after reconnect")
            assert got["east_m"] == 1234.0
            await sub.publish("cotrack/t1/cmd", json.dumps({"id": 9, "cmd": "pause"}))  # re-subscribed?
            rep = await sub.wait_for(lambda t, d, r: t == "cotrack/t1/cmd/reply", what="reply after reconnect")
            assert rep["ok"] is True and cmds == [{"cmd": "pause"}]
        assert bridge.stats.disconnects >= 1


async def test_unreachable_broker_at_start_is_retried(tmp_path) -> None:
    binary = require_mosquitto()
    port = free_tcp_port()  # tools.ports: below the ephemeral range, so the retrying client never self-connects
    bridge = MqttBridge(_cfg(f"mqtt://127.0.0.1:{port}"))
    async with bridge:
        bridge.publish_event(0.0, "queued before any broker")
        await _until(lambda: bridge.stats.connect_failures >= 2, what="retries")
        assert not bridge.stats.connected
        broker = Mosquitto(binary, port, tmp_path)
        broker.start()
        try:
            async with Collector(port, "cotrack/t1/status") as sub:
                await sub.wait_for(lambda t, d, r: d["status"] == "online", what="online after late broker")
            await _until(lambda: bridge.pending == 0, what="queued event sent")
            assert bridge.stats.connects == 1 and bridge.stats.reconnects == 0
        finally:
            await bridge.stop()
            broker.stop()
