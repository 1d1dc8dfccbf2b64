"""Drive third-party MAVLink tools (MAVProxy, MAVSDK) headless from tests, over loopback only.

- :class:`MavproxyProcess` runs ``mavproxy.py`` with its console on pipes: commands go in on
  stdin (MAVProxy's ``--non-interactive`` ignores stdin, so it is not used), every output
  line is collected by a reader thread and :meth:`MavproxyProcess.wait_for` waits for a
  regular expression.
- :class:`MavsdkProbe` runs ``python -m tests.helpers.interop mavsdk ...`` in a child process
  (the mavsdk 4.x package is a ctypes binding to libcmavsdk; keeping it out of the pytest
  process keeps its C++ threads and logging out too). The child prints one JSON object per
  line: ``{"event": "system", ...}`` once the autopilot is found, ``{"event": "health", ...}``
  once MAVSDK's health flags, armed and in-air state are all set or after 10 s (with two parameters read
  through MAVSDK's param plugin), and ``{"event": "telemetry", ...}`` samples with position,
  attitude and flight mode.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from tests.helpers.paths import REPO


def _bin(name: str) -> str:
    """Path of a console script of the running interpreter's environment."""
    cand = Path(sys.executable).with_name(name)
    if cand.exists():
        return str(cand)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(name)
    return found


class LineReader:
    """Collect a child's output lines on a thread; wait for patterns without sleeping blindly."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self._proc = proc
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()
        self.after_match = 0  # index just past the last line wait_for matched

    def _run(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def _drain(self, timeout: float) -> bool:
        """Move queued lines into ``lines``; False once the child's output has ended."""
        try:
            item = self._q.get(timeout=timeout) if timeout > 0 else self._q.get_nowait()
        except queue.Empty:
            return True
        while True:
            if item is None:
                return False
            self.lines.append(item)
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return True

    def drain(self) -> list[str]:
        """Every line received so far (without waiting)."""
        self._drain(0.0)
        return self.lines

    def wait_for(self, pattern: str, timeout_s: float, *, since: int = 0) -> re.Match[str]:
        """First line at index >= ``since`` matching ``pattern`` (regex search)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        i = since
        alive = True
        while True:
            while i < len(self.lines):
                m = rx.search(self.lines[i])
                if m:
                    self.after_match = i + 1
                    return m
                i += 1
            left = deadline - time.monotonic()
            if left <= 0 or not alive:
                tail = "\n".join(self.lines[-40:])
                raise TimeoutError(f"no line matching {pattern!r} within {timeout_s} s; last output:\n{tail}")
            alive = self._drain(min(left, 0.2))


class MavproxyProcess:
    """A headless MAVProxy 1.8.x attached to ``--master`` with a minimal module set."""

    def __init__(self, master: str, state_dir: Path, modules: str = "param,mode,ftp",
                 extra_args: tuple[str, ...] = ()) -> None:
        state_dir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        cmd = [sys.executable, _bin("mavproxy.py"), f"--master={master}",
               f"--state-basedir={state_dir}", f"--default-modules={modules}", "--no-state",
               *extra_args]
        self.proc: subprocess.Popen[str] = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1, cwd=state_dir, env=env, start_new_session=True,
        )
        self.out = LineReader(self.proc)

    @property
    def lines(self) -> list[str]:
        """Every output line so far (drains what the reader thread has queued)."""
        self.out.drain()
        return self.out.lines

    def send(self, command: str) -> int:
        """Type one console command; returns the output index to search from."""
        mark = len(self.out.lines)
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return mark

    def wait_for(self, pattern: str, timeout_s: float = 30.0, since: int = 0) -> re.Match[str]:
        return self.out.wait_for(pattern, timeout_s, since=since)

    def close(self) -> None:
        """End of input makes MAVProxy's console loop stop; SIGTERM, then SIGKILL, as fallbacks."""
        if self.proc.stdin and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except BrokenPipeError:
                pass
        for sig, wait_s in ((None, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                return
            if sig is not None:
                os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                continue

    def __enter__(self) -> MavproxyProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: How every event of the MAVSDK child starts (``emit``: ``json.dumps`` of keyword arguments, ``event`` first).
_EVENT_START = '{"event": '


class MavsdkProbe:
    """MAVSDK (native 4.x binding) in a child process, reporting telemetry as JSON lines."""

    def __init__(self, url: str, duration_s: float = 20.0, period_s: float = 0.2) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        cmd = [sys.executable, "-m", "tests.helpers.interop", "mavsdk", url, str(duration_s), str(period_s)]
        self.proc: subprocess.Popen[str] = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            bufsize=1, cwd=REPO, env=env, start_new_session=True,
        )
        self.out = LineReader(self.proc)

    def action(self, name: str, timeout_s: float = 20.0) -> dict[str, Any]:
        """Run a MAVSDK action in the child (see ``_ACTIONS``); returns its ``action`` event."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(name + "\n")
        self.proc.stdin.flush()
        return self.wait_event(timeout_s, event="action", name=name)

    def wait_event(self, timeout_s: float, **match: Any) -> dict[str, Any]:
        """First JSON event (from the start) whose fields equal ``match`` (a callable tests a field)."""
        deadline = time.monotonic() + timeout_s
        since = 0
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no MAVSDK event {match}; output:\n" + "\n".join(self.out.lines[-30:]))
            try:
                self.out.wait_for(re.escape(_EVENT_START), left, since=since)
            except TimeoutError:
                continue
            since = self.out.after_match
            # the JSON object alone: MAVSDK's C++ log shares the pipe and may have written on the same
            # line before it (an event missed that way once failed a fresh-clone suite) or after it
            line = self.out.lines[since - 1]
            ev, _ = json.JSONDecoder().raw_decode(line, line.index(_EVENT_START))
            if all((v(ev.get(k)) if callable(v) else ev.get(k) == v) for k, v in match.items()):
                return ev

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)

    def __enter__(self) -> MavsdkProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: Actions the MAVSDK child runs when it reads their name on stdin (plugin, method, args).
_ACTIONS: dict[str, tuple[str, str, tuple[float, ...]]] = {
    "rtl": ("action", "return_to_launch", ()),
    "hold": ("action", "hold", ()),
    "position_rate_2hz": ("telemetry", "set_rate_position", (2.0,)),
    "attitude_rate_4hz": ("telemetry", "set_rate_attitude_euler", (4.0,)),
}


def _mavsdk_main(url: str, duration_s: float, period_s: float) -> int:
    """Child side of :class:`MavsdkProbe`."""
    import math

    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    requests: queue.Queue[str] = queue.Queue()

    def read_stdin() -> None:
        for line in sys.stdin:
            requests.put(line.strip())

    threading.Thread(target=read_stdin, daemon=True).start()

    def emit(**kw: Any) -> None:
        print(json.dumps(kw, allow_nan=False, default=str), flush=True)

    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    res = sdk.add_any_connection(url)
    emit(event="connection", result=str(res), version=sdk.version())
    system = sdk.first_autopilot(timeout_s=min(duration_s, 15.0))
    if system is None:
        emit(event="error", what="no autopilot found")
        return 2
    emit(event="system", sysid=system.get_system_id(), autopilot=system.autopilot_type().name,
         vehicle=system.vehicle_type().name, connected=system.is_connected())
    tel = Telemetry(system)
    param = Param(system)
    plugins = {"telemetry": tel, "action": Action(system)}
    end = time.monotonic() + duration_s
    reported_health = False
    health_deadline = time.monotonic() + min(duration_s, 10.0)
    try:
        while time.monotonic() < end:
            while not requests.empty():
                name = requests.get()
                plugin, method, call_args = _ACTIONS[name]
                try:
                    result: object = getattr(plugins[plugin], method)(*call_args)
                except Exception as exc:  # noqa: BLE001 - reported to the test as the result
                    result = f"{type(exc).__name__}: {exc}"
                emit(event="action", name=name, result=getattr(result, "name", str(result)))
            h = tel.health()
            flags = {k: getattr(h, k) for k in vars(h) if k.startswith("is_")}
            armed, in_air = tel.armed(), tel.in_air()
            # MAVSDK fills these in from several messages: report once all are in, or
            # whatever it has at the deadline.
            settled = all(flags.values()) and armed and in_air
            if not reported_health and (settled or time.monotonic() > health_deadline):
                emit(event="health", **flags, armed=armed, in_air=in_air,
                     roll_limit_deg=param.get_param_float("ROLL_LIMIT_DEG"),
                     sysid_thismav=param.get_param_int("SYSID_THISMAV"))
                reported_health = True
            pos = tel.position()
            att = tel.attitude_euler()
            mode = tel.flight_mode()
            vals = [pos.latitude_deg, pos.longitude_deg, pos.relative_altitude_m, att.roll_deg, att.yaw_deg]
            if all(v is not None and math.isfinite(v) for v in vals):
                emit(event="telemetry", lat=pos.latitude_deg, lon=pos.longitude_deg,
                     alt_abs=pos.absolute_altitude_m, alt_rel=pos.relative_altitude_m,
                     roll_deg=att.roll_deg, pitch_deg=att.pitch_deg, yaw_deg=att.yaw_deg,
                     att_time_us=att.timestamp_us, mode=mode.name, connected=system.is_connected())
            time.sleep(period_s)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "mavsdk":
        raise SystemExit(_mavsdk_main(sys.argv[2], float(sys.argv[3]), float(sys.argv[4])))
    raise SystemExit("usage: python -m tests.helpers.interop mavsdk URL DURATION_S PERIOD_S")
