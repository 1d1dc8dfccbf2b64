"""Vehicle loss and return, and MAVLink 2 signing between the ground station and the simulator."""

from __future__ import annotations

import csv
import itertools
import math
import re

import pytest

from tests.helpers.gcs import ROOT, read_summary, read_tlog, start_planner, start_sim
from tests.helpers.net import free_udp_block

pytestmark = pytest.mark.integration

KEY = "cotrack test passphrase"


def _run(tmp_path, *, sim_extra=(), gcs_extra=(), duration=20.0, speedup=10.0, tlog=False, timeout=60.0):
    base = free_udp_block(3)
    summary = tmp_path / "run.json"
    extra = ["--duration", str(duration), "--summary", str(summary), "--timeout", str(timeout)] + list(gcs_extra)
    if tlog:
        extra += ["--tlog", str(tmp_path / "run.tlog")]
    gcs = start_planner(base, method="cro", max_evals=300, extra=extra)
    sim = start_sim(base, speedup=speedup, duration_s=duration + 30, extra=list(sim_extra))
    try:
        assert gcs.wait(90) == 0, gcs.output()
    finally:
        gcs.stop()
        sim.stop()
    return read_summary(summary), sim


def test_vehicle_loss_and_return(tmp_path):
    # The return's bring-up takes wall time: 40 s of sim after the outage at x4 is 10 s of wall
    # time for it (at x8 with 15 s, a suite beside two live campaigns ran out of it once).
    s, _ = _run(tmp_path, sim_extra=["--link-outage", "2:10:20"], duration=60, speedup=4, tlog=True)
    assert s["exit_reason"] == "duration reached"
    assert s["vehicles_lost"] == [2] and s["vehicles_regained"] == [2], s["events"]
    lost = next(e for e in s["events"] if e["kind"] == "lost")
    back = next(e for e in s["events"] if e["kind"] == "regained")
    assert 10.0 < lost["t_s"] <= 10.0 + 3.0 + 0.5  # dropped within 3 s of sim time (+ jitter)
    assert 20.0 <= back["t_s"] < 26.0
    msgs = read_tlog(tmp_path / "run.tlog")
    sp = [(m.target_system, m.time_boot_ms / 1000.0) for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    # the others were replanned and flown through the outage; vehicle 2 again after its return
    for sysid in (1, 3):
        assert any(lost["t_s"] + 1 < t < 20.0 for k, t in sp if k == sysid)
    assert any(t > back["t_s"] for k, t in sp if k == 2)
    assert s["decisions"] >= 25


def _slow_target_scenario(tmp_path, speed_mps: float):
    """urban1 with a slower target: the fleet keeps circling where the lost vehicle loiters."""
    src = (ROOT / "uavworld" / "scenarios" / "urban1.toml").read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^speed_mps = 15\.0$", f"speed_mps = {speed_mps}", src)
    assert n == 1
    path = tmp_path / "urban1_slow.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _truth_min_separation(path, t_max: float) -> tuple[float, int]:
    """(minimum over rows and pairs of the horizontal UAV distance, rows) of a --truth-log CSV, t <= t_max."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["t"]) <= t_max]
    ids = sorted(int(k[3:-2]) for k in rows[0] if re.fullmatch(r"uav\d+_x", k))
    d = min(math.hypot(float(r[f"uav{a}_x"]) - float(r[f"uav{b}_x"]), float(r[f"uav{a}_y"]) - float(r[f"uav{b}_y"]))
            for r in rows for a, b in itertools.combinations(ids, 2))
    return d, len(rows)


def test_a_lost_vehicle_stays_an_obstacle_the_others_keep_clear_of(tmp_path):
    """Vehicle 2's link goes silent for good at t = 3 s; it keeps flying (holds its last
    setpoint GUID_TIMEOUT s, then loiters 150 m around where it is) next to a slow target
    the other two circle. Before lost vehicles were kept as predicted obstacles the others
    flew through its loiter circle (true separations 17.6 / 19.1 / 25.5 m in 3 of 5 runs of
    this set-up); now the truth log keeps every pair >= 50 m apart while the planner flies."""
    scenario = _slow_target_scenario(tmp_path, 3.0)
    base = free_udp_block(3)
    summary, truth = tmp_path / "run.json", tmp_path / "truth.csv"
    duration, t_out = 40.0, 3.0
    gcs = start_planner(base, scenario=str(scenario), method="cro", max_evals=300,
                        extra=["--duration", str(duration), "--summary", str(summary), "--timeout", "80"])
    # speed-up 2: bring-up (wall-time bound) is done well before the outage at t = 3 s
    sim = start_sim(base, scenario=str(scenario), speedup=2, duration_s=duration + 20,
                    extra=["--link-outage", f"2:{t_out}:1000", "--truth-log", str(truth)])
    try:
        assert gcs.wait(120) == 0, gcs.output()
    finally:
        gcs.stop()
        sim.stop()
    s = read_summary(summary)
    assert s["exit_reason"] == "duration reached"
    assert s["vehicles_lost"] == [2] and s["vehicles_regained"] == [], s["events"]
    lost = next(e for e in s["events"] if e["kind"] == "lost")
    assert t_out < lost["t_s"] <= t_out + 3.0 + 0.5
    # it was flown in GUIDED by the planner before it went silent (else nothing to predict)
    i_active = next(i for i, ln in enumerate(gcs.lines) if "uav2: engaging -> active" in ln)
    i_lost = next(i for i, ln in enumerate(gcs.lines) if "uav2: active -> lost" in ln)
    assert i_active < i_lost
    d_min, rows = _truth_min_separation(truth, duration)  # while the planner flies them
    assert rows >= duration - 1
    assert d_min >= 50.0, f"true separation {d_min:.1f} m < 50 m"


def test_signed_both_sides_flies(tmp_path):
    s, _ = _run(tmp_path, sim_extra=["--signing-key", KEY], gcs_extra=["--signing-key", KEY], tlog=True)
    assert s["decisions"] > 5 and s["setpoints_sent"] > 0
    assert s["rejected_frames"] == 0
    assert all(v["state"] == "active" for v in s["vehicles"])
    msgs = read_tlog(tmp_path / "run.tlog")
    ours = [m for m in msgs if m.get_srcSystem() == 255]
    theirs = [m for m in msgs if m.get_srcSystem() in (1, 2, 3)]

    def signed(m) -> bool:  # MAVLink 2 incompat flag 0x01 and the 13-byte signature block
        buf = m.get_msgbuf()
        return buf[0] == 0xFD and bool(buf[2] & 0x01) and len(buf) == 12 + buf[1] + 13

    assert ours and all(signed(m) for m in ours)
    assert theirs and all(signed(m) for m in theirs)


def test_unsigned_planner_against_signed_sim_flies_nothing(tmp_path):
    s, sim = _run(tmp_path, sim_extra=["--signing-key", KEY], duration=10, timeout=8)
    assert s["setpoints_sent"] == 0 and s["decisions"] == 0
    # the signed vehicles never accepted us as a peer: nothing engaged, nothing commanded
    assert all(v["state"] in ("connecting", "configuring", "engaging") for v in s["vehicles"]), s["vehicles"]
    # the simulator rejected and counted our unsigned frames
    unsigned = [int(m.group(1)) for line in sim.lines if (m := re.search(r"\bunsigned=(\d+)", line))]
    assert unsigned and all(n > 0 for n in unsigned), sim.output()


def test_signed_planner_rejects_unsigned_sim(tmp_path):
    base = free_udp_block(3)
    summary = tmp_path / "run.json"
    gcs = start_planner(base, max_evals=300, extra=["--signing-key", KEY, "--summary", str(summary),
                                                    "--duration", "10", "--timeout", "6"])
    sim = start_sim(base, speedup=10, duration_s=60)
    try:
        assert gcs.wait(60) == 0, gcs.output()
    finally:
        gcs.stop()
        sim.stop()
    s = read_summary(summary)
    assert s["rejected_frames"] > 50 and s["frames_rx"] == 0
    assert s["setpoints_sent"] == 0 and s["decisions"] == 0
    assert all(v["sysid"] is None and v["rejected"]["unsigned"] > 0 for v in s["vehicles"])


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_summary_is_written_on_signal(tmp_path, sig):
    import signal
    import time

    base = free_udp_block(3)
    summary = tmp_path / "run.json"
    gcs = start_planner(base, max_evals=300, extra=["--duration", "100", "--summary", str(summary), "--timeout", "60"])
    sim = start_sim(base, speedup=4, duration_s=100)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not any("planner cro (process executor)" in ln for ln in gcs.lines):
            time.sleep(0.1)
        time.sleep(1.0)  # a few decisions
        gcs.p.send_signal(getattr(signal, sig))
        assert gcs.wait(30) == 0, gcs.output()
    finally:
        gcs.stop()
        sim.stop()
    s = read_summary(summary)
    assert s["exit_reason"] == "interrupted" and s["decisions"] > 0 and s["sim_time_s"] < 90
    assert any("time with the target in view" in ln for ln in gcs.lines)  # the human summary too
