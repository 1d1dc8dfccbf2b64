"""Process helpers for the ground-station integration tests (loopback only).

Start ``sim-vehicle`` and ``gcs-planner`` as separate processes (``python -m ...`` from the
project's interpreter), wait for the simulator's ``ready`` line, read summaries and tlogs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tests.helpers.paths import REPO

ROOT = REPO


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["MAVLINK20"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class Proc:
    """A child process whose stdout/stderr lines are collected by a reader thread."""

    def __init__(self, args: Sequence[str], name: str, **popen: Any) -> None:
        self.name = name
        self.args = list(args)
        self.p = subprocess.Popen(self.args, cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1, **popen)
        self.lines: list[str] = []
        self._cv = threading.Condition()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            with self._cv:
                self.lines.append(line.rstrip("\n"))
                self._cv.notify_all()
        with self._cv:
            self._cv.notify_all()

    def wait_line(self, prefix: str, timeout_s: float = 60.0, *, contains: bool = False) -> str:
        """Block until a line starting with (or, ``contains``, holding) ``prefix`` appears (or fail)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for line in self.lines:
                    if (prefix in line) if contains else line.startswith(prefix):
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.p.poll() is not None and not self._t.is_alive()):
                    raise AssertionError(f"{self.name}: no line {prefix!r} after {timeout_s} s:\n" + self.output())
                self._cv.wait(min(left, 0.2))

    def wait(self, timeout_s: float = 120.0) -> int:
        try:
            rc = self.p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired as exc:
            self.stop()
            raise AssertionError(f"{self.name} did not finish in {timeout_s} s:\n{self.output()}") from exc
        self._t.join(5)
        return rc

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=timeout_s)
        self._t.join(5)

    def output(self) -> str:
        return "\n".join(self.lines[-80:])


def start_sim(base_port: int, *, scenario: str = "urban1", count: int = 3, speedup: float = 10.0,
              duration_s: float | None = 30.0, seed: int = 0, extra: Sequence[str] = ()) -> Proc:
    args = [sys.executable, "-m", "sim_vehicle", "--scenario", scenario, "--count", str(count),
            "--base-port", str(base_port), "--speedup", str(speedup), "--seed", str(seed)]
    if duration_s is not None:
        args += ["--duration", str(duration_s)]
    proc = Proc(args + list(extra), "sim-vehicle")
    proc.wait_line("ready", 60.0)
    return proc


def start_planner(base_port: int, *, scenario: str = "urban1", count: int = 3, method: str = "cro",
                  max_evals: int | None = 500, extra: Sequence[str] = (), **popen: Any) -> Proc:
    args = [sys.executable, "-m", "gcs_planner", "--scenario", scenario, "--fleet", str(count),
            "--base-port", str(base_port), "--method", method, "--log-level", "INFO"]
    if max_evals is not None:
        args += ["--max-evals", str(max_evals)]
    proc = Proc(args + list(extra), "gcs-planner", **popen)
    # printed once the planner worker is warm (the links are already probing): a simulator started
    # now meets a ground station that decides at once, as one started after the planner's warm-up
    proc.wait_line("gcs-planner: planner ready", 120.0)
    return proc


def read_summary(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def read_tlog(path: str | Path) -> list[Any]:
    """Every message in a .tlog, read back with pymavlink's own log reader."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        out.append(m)
    conn.close()
    return out
