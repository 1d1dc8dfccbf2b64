"""The ground station with its optional outputs: Rerun recording + MQTT bridge, and the demo."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys

import pytest

from tests.helpers.gcs import ROOT, _env, read_summary, start_planner, start_sim
from tests.helpers.mqtt import Collector, Mosquitto, mosquitto_broker  # noqa: F401
from tests.helpers.net import free_udp_block

pytestmark = pytest.mark.integration


def _entities(path) -> set[str]:
    from rerun.chunk import RrdReader

    return {str(p) for p in RrdReader(str(path)).store().schema().entity_paths()}


async def test_rerun_and_mqtt_with_commands(tmp_path, mosquitto_broker: Mosquitto):  # noqa: F811 - the fixture imported above
    """Every step waits on an event (a reply, a plan, a state at a later sim time), never on
    the wall clock: the run lasts until the test stops it (SIGTERM), so a slow machine only
    makes it longer (it failed on a loaded 2-core machine when the run ended by --duration
    before the last reply)."""
    base = free_udp_block(3)
    rrd, summary = tmp_path / "planner.rrd", tmp_path / "run.json"
    async with Collector(mosquitto_broker.port) as sub:
        gcs = start_planner(base, max_evals=300, extra=[
            "--rerun", f"save={rrd}", "--mqtt", mosquitto_broker.url, "--fleet-id", "t1",
            "--duration", "3000", "--summary", str(summary), "--timeout", "400"])
        sim = start_sim(base, speedup=4, duration_s=4000)
        try:
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/status" and d["status"] == "online", 60, "online")
            for sysid in (1, 2, 3):
                await sub.wait_for(lambda t, d, r, s=sysid: t == f"cotrack/t1/vehicle/{s}/state", 60, f"state {sysid}")
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/plan" and d.get("cost") is not None
                               and d.get("method") == "cro", 90, "a CRO plan with a cost")
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/target/estimate", 60, "estimate")

            async def command(cid: int, body: dict) -> dict:
                await sub._client.publish("cotrack/t1/cmd", json.dumps({"id": cid, **body}), qos=1)
                return await sub.wait_for(lambda t, d, r: t == "cotrack/t1/cmd/reply" and d.get("id") == cid,
                                          90, f"reply {cid}")

            def last_state_t() -> float:
                return max(d["t"] for d in sub.on("cotrack/t1/vehicle/1/state"))

            rep = await command(1, {"cmd": "pause"})
            assert rep["ok"] and rep["result"]["paused"] is True
            n_plans = len(sub.on("cotrack/t1/plan"))
            t_pause = last_state_t()
            # 6 s of sim time (6 sample times) later: no decision while paused (one published
            # around the pause instant is allowed: its reply and the plan may cross)
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/vehicle/1/state" and d["t"] >= t_pause + 6.0,
                               120, "a state 6 s of sim time after the pause")
            assert len(sub.on("cotrack/t1/plan")) <= n_plans + 1
            assert (await command(2, {"cmd": "resume"}))["ok"]
            assert (await command(3, {"cmd": "weights", "w3": 0.5}))["ok"]
            rep = await command(4, {"cmd": "method", "method": "lgvf"})
            assert rep["ok"] and rep["result"]["method"] == "lgvf"
            bad = await command(5, {"cmd": "method", "method": "nope"})
            assert not bad["ok"] and bad["error"]
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/plan" and d.get("method") == "lgvf", 90, "lgvf plan")
            gcs.p.send_signal(signal.SIGTERM)  # the end of the run is the test's to choose
            rc = await asyncio.to_thread(gcs.wait, 120)
            assert rc == 0, gcs.output()
            await sub.wait_for(lambda t, d, r: t == "cotrack/t1/status" and d["status"] == "offline", 30, "offline")
        finally:
            sim.stop()
            gcs.stop()
    s = read_summary(summary)
    assert s["method"] == "lgvf" and s["extra"]["method_at_start"] == "cro"
    assert [c["cmd"] for c in s["extra"]["commands"]] == ["pause", "resume", "weights", "method"]
    ents = _entities(rrd)
    for e in ("/world/buildings", "/world/uav/1/pose", "/world/uav/2/plan", "/world/target/estimate",
              "/metrics/cost", "/events/planner"):
        assert e in ents, sorted(ents)


def test_demo_launcher_runs_sim_and_planner_and_reports_truth(tmp_path):
    run_dir = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_planner", "demo", "--duration", "20", "--speedup", "8", "--no-viewer",
         "--max-evals", "300", "--run-dir", str(run_dir), "--base-port", str(free_udp_block(3))],
        cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=180, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert "time with the target in view" in out and "minimum separation" in out and "decisions:" in out
    assert "simulator truth log: target visible" in out
    d = json.loads((run_dir / "demo.json").read_text())
    assert d["truth"]["rows"] == 20 and d["planner"]["decisions"] >= 10
    ents = _entities(run_dir / "run.rrd")  # one recording: planner side and simulator truth
    assert {"/world/uav/1/pose", "/world/target/estimate", "/world/target/truth", "/world/truth/uav/1",
            "/events/planner", "/events/sim"} <= ents
    # The merged file is compacted and every entity's rows are in sim-time order.
    from protocol.rerun_sinks import rerun_cli_binary

    stats = subprocess.run([str(rerun_cli_binary()), "rrd", "stats", str(run_dir / "run.rrd")],
                           capture_output=True, text=True, timeout=60, check=True).stdout
    assert "UNSORTED" not in stats, stats
    chunks = int(next(line.split("=")[1] for line in stats.splitlines() if line.startswith("num_chunks =")))
    assert chunks < 200, chunks  # ~100 for 20 s; unmerged parts hold about ten times as many
    for f in ("summary.json", "truth.csv", "run.tlog", "planner.log", "sim.log", "map.toml"):
        assert (run_dir / f).is_file()
    map_lines = (run_dir / "map.toml").read_text(encoding="utf-8").splitlines()
    assert not {"[target]", "[wind]", "[[uavs]]"} & set(map_lines)  # the map alone reaches the ground station
