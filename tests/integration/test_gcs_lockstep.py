"""End to end in lockstep: sim-vehicle and gcs-planner as separate processes over loopback UDP.

Nothing here races the wall clock: in lockstep the results do not depend on the pace, and the
timeouts are only there to fail a hung run.
"""

from __future__ import annotations

import pytest

from tests.helpers.determinism import assert_same_outcome
from tests.helpers.gcs import read_summary, start_planner, start_sim
from tests.helpers.net import free_udp_block

pytestmark = pytest.mark.integration


def _lockstep_run(tmp_path, name: str, speedup: float, sim_extra=(), duration_s: float = 20.0):
    base = free_udp_block(3)
    d = tmp_path / name
    d.mkdir()
    gcs = start_planner(base, max_evals=100, extra=["--lockstep", "--duration", str(duration_s), "--seed", "3",
                                                    "--summary", str(d / "summary.json"), "--timeout", "240"])
    sim = start_sim(base, speedup=speedup, duration_s=duration_s + 30, seed=5,
                    extra=["--lockstep", "--truth-log", str(d / "truth.csv"), "--truth-duration", str(duration_s),
                           *sim_extra])
    try:
        assert gcs.wait(300) == 0, gcs.output()
    finally:
        sim.stop()
        gcs.stop()
    return read_summary(d / "summary.json"), (d / "truth.csv").read_text(encoding="utf-8"), gcs


def _the_run(run) -> dict:
    """What a lockstep run must repeat at any pace: its decisions (t, sysids, roll_cmd_deg,
    nfev, cost: equal, not close) and its truth log, byte for byte."""
    summary, truth, _ = run
    return {"decisions": summary["extra"]["decision_log"], "truth": truth}


def test_two_lockstep_runs_at_different_speedups_write_the_same_truth_and_decisions(tmp_path):
    a, b = assert_same_outcome(lambda: _lockstep_run(tmp_path, "fast", 0), lambda: _lockstep_run(tmp_path, "paced", 8),
                               key=_the_run, names=("speed-up 0", "speed-up 8"))
    for s, _, _ in (a, b):
        assert s["exit_reason"] == "duration reached" and s["extra"]["lockstep"] is True
        assert s["extra"]["ack_timeouts"] == 0 and s["vehicles_lost"] == []
    rows, truth = _the_run(a)["decisions"], a[1]
    assert len(rows) == 20 and [r["t_s"] for r in rows] == [float(t) for t in range(1, 21)]
    assert len(truth.splitlines()) == 21


def test_lockstep_over_a_lossy_delaying_link_declares_no_vehicle_lost_and_repeats(tmp_path):
    link = ["--link", "all:loss=0.3,delay=0.1,jitter=0.05,dup=0.02"]
    # the same seed gives the same fate to every frame at any pace: the same run
    (s, _, _), _ = assert_same_outcome(lambda: _lockstep_run(tmp_path, "lossy", 0, sim_extra=link),
                                       lambda: _lockstep_run(tmp_path, "lossy8", 8, sim_extra=link),
                                       key=_the_run, names=("speed-up 0", "speed-up 8"))
    assert s["exit_reason"] == "duration reached"
    assert s["vehicles_lost"] == [] and not [e for e in s["events"] if e["kind"] == "lost"]
    assert s["decisions"] == 20
    for v in s["vehicles"]:
        q = v["link_quality"]
        assert 0.2 < q["loss"] < 0.4, q  # the sequence gaps measure the simulated loss


def test_lockstep_ground_station_refuses_a_free_running_simulator(tmp_path):
    base = free_udp_block(1)
    sim = start_sim(base, count=1, speedup=4, duration_s=60)
    gcs = start_planner(base, count=1, extra=["--lockstep", "--timeout", "60"])
    try:
        assert gcs.wait(90) == 2, gcs.output()
    finally:
        sim.stop()
        gcs.stop()
    assert any(line == f"gcs-planner: error: vehicle 1 at udp:127.0.0.1:{base} is not in lockstep (start "
               "sim-vehicle with --lockstep, or run gcs-planner without --lockstep)" for line in gcs.lines), gcs.output()


def test_ground_station_without_lockstep_facing_a_held_simulator_exits_with_the_hint(tmp_path):
    base = free_udp_block(1)
    sim = start_sim(base, count=1, speedup=4, duration_s=60, extra=["--lockstep"])
    gcs = start_planner(base, count=1, extra=["--idle-exit", "3", "--timeout", "60"])
    try:
        assert gcs.wait(90) == 2, gcs.output()
    finally:
        sim.stop()
        gcs.stop()
    assert "gcs-planner: error: the simulator is in lockstep: run gcs-planner with --lockstep" in gcs.lines, \
        gcs.output()
