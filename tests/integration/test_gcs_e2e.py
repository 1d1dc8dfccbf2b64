"""End to end: simulator and ground station as separate processes over loopback UDP."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from tests.helpers.gcs import read_summary, read_tlog, start_planner, start_sim
from tests.helpers.net import free_udp_block

pytestmark = pytest.mark.integration


def test_planner_flies_the_fleet_and_writes_summary_and_tlog(tmp_path):
    base = free_udp_block(3)
    summary, tlog = tmp_path / "run.json", tmp_path / "run.tlog"
    gcs = start_planner(base, max_evals=400, extra=["--duration", "30", "--summary", str(summary),
                                                    "--tlog", str(tlog), "--timeout", "90"])
    sim = start_sim(base, speedup=10, duration_s=60, seed=1, extra=["--truth-log", str(tmp_path / "truth.csv")])
    try:
        assert gcs.wait(120) == 0, gcs.output()
    finally:
        sim.stop()
        gcs.stop()
    s = read_summary(summary)
    assert s["exit_reason"] == "duration reached"
    assert s["sim_time_s"] >= 30
    assert s["decisions"] >= 15, s
    assert s["decision_ms_median"] > 0 and s["decision_ms_p95"] >= s["decision_ms_median"]
    assert s["setpoints_sent"] > 3 * 10 * 15  # >= 10 Hz of sim time per vehicle between decisions
    assert s["target_detected_s"] > 0 and s["detections"] > 0
    assert math.isfinite(s["min_separation_m"]) and s["min_separation_m"] > 0
    assert s["rejected_frames"] == 0
    assert [v["sysid"] for v in s["vehicles"]] == [1, 2, 3]
    for v in s["vehicles"]:
        assert v["state"] == "active"
        # parameters were read from the vehicle, not assumed
        assert v["airspeed_mps"] == pytest.approx(30.0) and v["roll_limit_deg"] == pytest.approx(45.0)
        assert v["fov_half_deg"] == pytest.approx(45.0)
        assert v["setpoints_sent"] > 0

    # The tlog reads back with pymavlink's log reader: both directions, every vehicle.
    msgs = read_tlog(tlog)
    kinds = Counter((m.get_type(), m.get_srcSystem()) for m in msgs)
    for sysid in (1, 2, 3):
        assert kinds[("HEARTBEAT", sysid)] > 0 and kinds[("GLOBAL_POSITION_INT", sysid)] > 0
    assert kinds[("HEARTBEAT", 255)] > 0
    sat = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert {m.target_system for m in sat} == {1, 2, 3}
    assert all(m.type_mask == 198 for m in sat)
    assert sum(kinds[("SET_ATTITUDE_TARGET", 255)] for _ in [0]) == s["setpoints_sent"]
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps) and stamps[0] > 1.6e9  # unix-time stamps, in order
    modes = [m for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 176]
    assert {m.target_system for m in modes} == {1, 2, 3} and all(m.param2 == 15 for m in modes)
