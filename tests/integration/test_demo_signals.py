"""``gcs-planner demo`` owns what it starts: SIGINT and SIGTERM, foreground and background.

Foreground-like: the launcher leads its own process group and the signal goes to the group, as
a terminal's Ctrl-C (or ``kill -TERM -PGID``) does. Background: started with SIGINT ignored, as
a shell starts ``cmd &``, and the signal goes to its pid alone, as ``kill`` sends it. Every case
checks exit status 0, the summary printed once, ``summary.json``, ``truth.csv``, the merged
``run.rrd`` and ``demo.json`` written, and no process left of what the launcher started
(ground station, its planner worker and resource tracker, simulator). A SIGKILLed launcher
leaves nothing either (``PR_SET_PDEATHSIG``, the worker's parent watch).

Each run waits on events (its output lines, the first decision in ``planner.log``), never on
the wall clock; the run's ``--duration`` is far longer than any test waits, so the signal is
what ends it.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from tests.helpers.gcs import Proc
from tests.helpers.net import free_udp_block
from tests.helpers.processes import descendants, still_running

pytestmark = pytest.mark.integration


def _start(run_dir: Path, how: str, *extra: str) -> Proc:
    cmd = [sys.executable, "-m", "gcs_planner", "demo", "--duration", "2000", "--speedup", "4", "--no-viewer",
           "--max-evals", "200", "--run-dir", str(run_dir), "--base-port", str(free_udp_block(3)), *extra]
    if how == "foreground":  # its own process group: the test signals the group, as a terminal does
        return Proc(cmd, "demo", start_new_session=True)
    return Proc(cmd, "demo", preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))


def _wait_run(run_dir: Path, proc: Proc, timeout_s: float = 240.0) -> None:
    proc.wait_line("  simulator and ground station running", timeout_s)
    log = run_dir / "planner.log"
    deadline = time.monotonic() + timeout_s
    while "first decision at" not in (log.read_text(encoding="utf-8") if log.exists() else ""):
        assert time.monotonic() < deadline and proc.p.poll() is None, proc.output()
        time.sleep(0.1)
    truth = run_dir / "truth.csv"  # flushed per row: a few seconds of sim time flown
    while len(truth.read_text(encoding="utf-8").splitlines()) < 6:
        assert time.monotonic() < deadline and proc.p.poll() is None, proc.output()
        time.sleep(0.1)


def _send(proc: Proc, how: str, sig: signal.Signals) -> None:
    if how == "foreground":
        os.killpg(proc.p.pid, sig)
    else:
        os.kill(proc.p.pid, sig)


@pytest.mark.parametrize("how", ["foreground", "background"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_everything_with_the_results_and_status_0(tmp_path, sig, how) -> None:
    run_dir = tmp_path / "run"
    proc = _start(run_dir, how)
    try:
        _wait_run(run_dir, proc)
        started = descendants(proc.p.pid)
        assert len(started) >= 4, started  # ground station, its worker and tracker, simulator
        _send(proc, how, sig)
        rc = proc.wait(180)
    finally:
        proc.stop()
    out = "\n".join(proc.lines)
    assert rc == 0, out
    assert not still_running(started), f"left running: {still_running(started, 0)}\n{out}"
    assert out.count("cotrack gcs-planner:") == 1 and out.count("time with the target in view") == 1, out
    assert "exited with status" not in out and f"stopped by {sig.name}: exit status 0" in out, out
    assert "simulator truth log: target visible" in out and "Rerun recording: " in out, out
    d = json.loads((run_dir / "demo.json").read_text(encoding="utf-8"))
    assert (d["status"], d["stopped_by"], d["failure"], d["gcs_status"]) == (0, sig.name, None, 0), d
    assert d["planner"]["decisions"] >= 1 and d["truth"]["rows"] >= 1, d
    for f in ("summary.json", "truth.csv", "run.rrd", "run.tlog"):
        assert (run_dir / f).is_file(), f
    assert not list(run_dir.glob("run.*.rrd")), "the parts were merged into run.rrd"


def test_a_signal_during_the_start_stops_what_was_started(tmp_path) -> None:
    run_dir = tmp_path / "run"
    proc = _start(run_dir, "background")
    try:
        proc.wait_line("  run directory: ", 120)
        deadline = time.monotonic() + 60
        while not descendants(proc.p.pid):  # the ground station is starting (warming up)
            assert time.monotonic() < deadline, proc.output()
            time.sleep(0.05)
        started = descendants(proc.p.pid)
        os.kill(proc.p.pid, signal.SIGTERM)
        rc = proc.wait(120)
    finally:
        proc.stop()
    out = "\n".join(proc.lines)
    assert rc == 0 and "stopped by SIGTERM: exit status 0" in out, out
    assert not still_running(started | descendants(proc.p.pid)), out
    d = json.loads((run_dir / "demo.json").read_text(encoding="utf-8"))
    assert d["stopped_by"] == "SIGTERM" and d["status"] == 0 and d["failure"] is None, d


def test_a_sigkilled_launcher_leaves_no_process(tmp_path) -> None:
    run_dir = tmp_path / "run"
    proc = _start(run_dir, "background")
    try:
        _wait_run(run_dir, proc)
        started = descendants(proc.p.pid)
        assert len(started) >= 4, started
        proc.p.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        proc.stop()
    assert not still_running(started, 15.0), f"orphans: {still_running(started, 0)}"
