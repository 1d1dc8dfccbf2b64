"""``gcs-planner demo --autopilot arduplane``: ArduPlane SITL flies, cotrack's simulator is world and camera.

Needs the ArduPlane SITL binary (tests.helpers.arduplane: ``$ARDUPLANE``, the shared build next
to the repository, or the PATH; skipped without one, failed under ``CI=true``). Short runs at
speed-up 4: the whole demo (take-off, ground station, simulator around the autopilots) ends on
its own with the run directory complete and nothing left running; SIGTERM during the run or
during the take-off stops every SITL instance (no autopilot keeps its ports) with exit status 0.
Every wait is on an output line or a file, never on the wall clock.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from tests.helpers.arduplane import arduplane_binary, refused  # noqa: F401 - the fixture
from tests.helpers.gcs import Proc
from tests.helpers.net import free_udp_block
from tests.helpers.processes import descendants, still_running

pytestmark = pytest.mark.integration


def _needs_bridge() -> None:
    from sim_vehicle.__main__ import build_parser

    if not any("--autopilot" in a.option_strings for a in build_parser()._actions):
        msg = "sim-vehicle has no --autopilot (sim_vehicle.bridge) in this tree"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg, allow_module_level=True)


_needs_bridge()


def _start(binary: Path, run_dir: Path, duration_s: float) -> Proc:
    cmd = [sys.executable, "-m", "gcs_planner", "demo", "--autopilot", "arduplane", "--arduplane", str(binary),
           "--duration", f"{duration_s:g}", "--speedup", "4", "--no-viewer", "--max-evals", "200",
           "--run-dir", str(run_dir), "--base-port", str(free_udp_block(3))]
    return Proc(cmd, "demo", preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))


def _sitl(run_dir: Path) -> dict:
    return json.loads((run_dir / "sitl.json").read_text(encoding="utf-8"))


def _assert_sitl_gone(run_dir: Path) -> None:
    for v in _sitl(run_dir)["vehicles"]:
        assert not still_running({v["pid"]}), f"ArduPlane sysid {v['sysid']} (pid {v['pid']}) still runs"
        assert refused(int(v["gcs_url"].rsplit(":", 1)[1])), f"SERIAL1 of sysid {v['sysid']} still listens"
        assert refused(int(v["mavproxy_url"].rsplit(":", 1)[1]))


def _wait_file_text(path: Path, text: str, proc: Proc, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in (path.read_text(encoding="utf-8", errors="replace") if path.exists() else ""):
        assert time.monotonic() < deadline and proc.p.poll() is None, proc.output()
        time.sleep(0.1)


def test_the_demo_on_arduplane_runs_to_its_end_and_leaves_nothing(arduplane_binary, tmp_path) -> None:  # noqa: F811
    run_dir = tmp_path / "run"
    proc = _start(arduplane_binary, run_dir, 15.0)
    try:
        proc.wait_line("  simulator and ground station running", 400)
        started = descendants(proc.p.pid)  # 3 autopilots, ground station (+ worker, tracker), simulator
        assert len(started) >= 6, started
        rc = proc.wait(400)
    finally:
        proc.stop()
    out = "\n".join(proc.lines)
    assert rc == 0, out
    assert not still_running(started), f"left running: {still_running(started, 0)}"
    _assert_sitl_gone(run_dir)
    assert out.count("cotrack gcs-planner:") == 1 and "(duration reached)" in out, out
    assert out.count("ArduPlane sysid") == 6 and "in GUIDED at" in out, out  # started, then handed over
    for f in ("map.toml", "summary.json", "truth.csv", "run.tlog", "run.rrd", "demo.json", "planner.log",
              "sim.log", "sitl.json", "arduplane.parm", "arduplane-sysid1.log", "arduplane-sysid2.log",
              "arduplane-sysid3.log"):
        assert (run_dir / f).is_file(), f
    sitl = _sitl(run_dir)
    assert [v["sysid"] for v in sitl["vehicles"]] == [1, 2, 3] and sitl["speedup"] == 4.0
    assert all(v["takeoff"] is not None for v in sitl["vehicles"]), sitl
    assert len({v["instance"] for v in sitl["vehicles"]}) == 3
    d = json.loads((run_dir / "demo.json").read_text(encoding="utf-8"))
    assert (d["status"], d["stopped_by"], d["failure"], d["autopilot"]) == (0, None, None, "arduplane"), d
    assert d["planner"]["decisions"] >= 10, d
    # the truth figures start at the world time of the first decision, after the simulator's start
    assert d["truth"]["from_s"] > 0 and 12 <= d["truth"]["rows"] <= 16, d["truth"]
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    assert summary["extra"]["first_decision_t_s"] > 60.0  # the autopilots' clock: after their take-off
    sim_log = (run_dir / "sim.log").read_text(encoding="utf-8")  # the simulator took each SERIAL1
    assert [f"autopilot={v['gcs_url']}" in sim_log for v in sitl["vehicles"]] == [True] * 3, sim_log


def test_sigterm_during_the_run_stops_every_sitl_instance(arduplane_binary, tmp_path) -> None:  # noqa: F811
    run_dir = tmp_path / "run"
    proc = _start(arduplane_binary, run_dir, 2000.0)
    try:
        proc.wait_line("  simulator and ground station running", 400)
        _wait_file_text(run_dir / "planner.log", "first decision at", proc, 400)
        started = descendants(proc.p.pid)
        assert len(started) >= 6, started
        os.kill(proc.p.pid, signal.SIGTERM)
        rc = proc.wait(180)
    finally:
        proc.stop()
    out = "\n".join(proc.lines)
    assert rc == 0 and "stopped by SIGTERM: exit status 0" in out, out
    assert out.count("cotrack gcs-planner:") == 1, out
    assert not still_running(started), f"left running: {still_running(started, 0)}"
    _assert_sitl_gone(run_dir)
    d = json.loads((run_dir / "demo.json").read_text(encoding="utf-8"))
    assert (d["status"], d["stopped_by"], d["failure"]) == (0, "SIGTERM", None), d
    assert all(i["status"] is not None for i in d["sitl"]["instances"]), d["sitl"]
    assert (run_dir / "run.rrd").is_file() and (run_dir / "summary.json").is_file()


def test_sigterm_during_the_take_off_stops_every_sitl_instance(arduplane_binary, tmp_path) -> None:  # noqa: F811
    run_dir = tmp_path / "run"
    proc = _start(arduplane_binary, run_dir, 20.0)
    try:
        proc.wait_line("  ArduPlane SITL: taking off", 120)
        started = descendants(proc.p.pid)
        assert len(started) == 3, started  # the autopilots only: nothing else started yet
        os.kill(proc.p.pid, signal.SIGTERM)
        rc = proc.wait(120)
    finally:
        proc.stop()
    out = "\n".join(proc.lines)
    assert rc == 0 and "stopped by SIGTERM: exit status 0" in out, out
    assert not still_running(started), f"left running: {still_running(started, 0)}"
    _assert_sitl_gone(run_dir)
    d = json.loads((run_dir / "demo.json").read_text(encoding="utf-8"))
    assert d["sitl"]["aborted"] is True and d["gcs_status"] is None, d
