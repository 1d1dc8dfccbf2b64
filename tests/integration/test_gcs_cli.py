"""gcs-planner as a program: a fleet that never answers, SIGINT (background and Ctrl-C), --duration."""

from __future__ import annotations

import os
import signal

import pytest

from tests.helpers.gcs import read_summary, start_planner, start_sim
from tests.helpers.net import free_udp_block

pytestmark = pytest.mark.integration


def test_a_fleet_that_never_answers_is_named_and_exits_non_zero():
    port = free_udp_block(1)
    url = f"udp:127.0.0.1:{port}"
    gcs = start_planner(port, count=1, max_evals=200,  # --fleet 1 --base-port PORT: nobody there
                        extra=["--idle-exit", "3", "--timeout", "60", "--planner-executor", "thread"])
    rc = gcs.wait(90)
    out = gcs.output()
    assert rc == 3, out
    assert f"waiting for vehicles at {url}" in out
    assert f"none ever answered at {url}" in out


def _ignore_sigint() -> None:  # what a shell does for a job started with '&'
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("background", [True, False], ids=["background", "ctrl-c"])
def test_sigint_stops_the_planner_cleanly_and_a_stopped_fleet_is_not_lost(tmp_path, background):
    base = free_udp_block(3)
    summary = tmp_path / "run.json"
    gcs = start_planner(base, max_evals=200, extra=["--summary", str(summary), "--duration", "300",
                                                    "--timeout", "150"],
                        start_new_session=True, preexec_fn=_ignore_sigint if background else None)
    sim = start_sim(base, speedup=4, duration_s=400)
    try:
        gcs.wait_line("first decision at t=", 90, contains=True)
        sim.p.send_signal(signal.SIGINT)  # the simulator stops first: the links go silent
        assert sim.wait(30) == 0
        gcs.wait_line("lost at t=", 30, contains=True)  # the ground station notices...
        # ...then it is stopped too: SIGINT to its process group, as Ctrl-C does (the planner
        # worker process gets it as well)
        os.killpg(gcs.p.pid, signal.SIGINT)
        rc = gcs.wait(60)
    finally:
        sim.stop()
        gcs.stop()
    out = "\n".join(gcs.lines)
    assert rc == 0, out
    assert "cotrack gcs-planner:" in out  # the summary was printed
    for bad in ("Traceback", "KeyboardInterrupt", "leaked semaphore"):
        assert bad not in out, out
    s = read_summary(summary)
    assert s["exit_reason"] == "interrupted"
    assert s["vehicles_lost"] == []  # the fleet stopped: not a loss
    assert {e["kind"] for e in s["events"]} == {"silent_at_end"}


def test_duration_counts_from_the_first_decision_not_the_vehicles_boot(tmp_path):
    base = free_udp_block(3)
    summary = tmp_path / "run.json"
    sim = start_sim(base, speedup=4, duration_s=200)  # the vehicles boot first: the planner is late
    gcs = start_planner(base, max_evals=200, extra=["--duration", "12", "--summary", str(summary),
                                                    "--timeout", "120"])
    try:
        rc = gcs.wait(150)
    finally:
        sim.stop()
        gcs.stop()
    assert rc == 0, gcs.output()
    s = read_summary(summary)
    t0 = s["extra"]["first_decision_t_s"]
    assert s["exit_reason"] == "duration reached"
    assert t0 > 1.0  # the planner started late
    assert s["extra"]["end_t_s"] == pytest.approx(t0 + 12.0)
    assert s["sim_time_s"] >= t0 + 12.0 and s["decisions"] >= 10
