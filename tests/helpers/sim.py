"""Test helpers for the simulator: run ``sim-vehicle`` in a subprocess, talk to it with pymavlink.

Reusable by any test that needs live vehicles (the GCS tests too)::

    from tests.helpers.sim import MavClient, SimProcess

    with SimProcess(count=3, speedup=10) as sim:          # waits for the "ready" line
        v = sim.vehicles[0]                                # VehicleAddress(sysid=1, host, port)
        with MavClient(v) as c:                            # pymavlink udpout, GCS sysid 255
            hb = c.wait_heartbeat()
            assert c.set_mode("GUIDED").result == 0
            c.param_set("ROLL_LIMIT_DEG", 30)
            c.send_roll(math.radians(20))                  # SET_ATTITUDE_TARGET type_mask 198
    result = sim.result                                    # stats per sysid + the "done" line

- :class:`SimProcess` starts ``python -m sim_vehicle`` with a free port block (via
  ``tests.helpers.net.free_udp_block``), parses the ``vehicle N sysid=S udp:HOST:PORT``
  lines up to ``ready``, and on exit sends SIGINT, waits, and parses the ``stats`` and
  ``done`` lines into :class:`SimResult`. Extra CLI flags go in ``args``. stderr is kept for
  error messages. A reader thread drains stdout so the child never blocks.
- :class:`MavClient` wraps ``pymavlink.mavutil`` for one vehicle: ``recv`` / ``collect`` with
  wall-clock timeouts, ``command`` (waits for the matching COMMAND_ACK), modes by name,
  parameters, message intervals, signing. All waits raise ``TimeoutError`` with a clear
  message instead of returning None.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from protocol.frames import euler_to_quaternion  # noqa: E402
from tests.helpers.net import free_udp_block  # noqa: E402
from tests.helpers.paths import REPO

__all__ = ["MODES", "MavClient", "SimProcess", "SimResult", "VehicleAddress", "parse_kv"]

#: ArduPlane mode numbers (pymavlink's table) of the modes the simulator supports.
MODES = {name: number for number, name in
         mavutil.mode_mapping_bynumber(mavutil.mavlink.MAV_TYPE_FIXED_WING).items()
         if name in ("MANUAL", "CIRCLE", "STABILIZE", "FBWA", "FBWB", "CRUISE", "AUTO", "RTL", "LOITER",
                     "GUIDED")}


@dataclass(frozen=True)
class VehicleAddress:
    """One vehicle endpoint as printed by ``sim-vehicle``."""

    sysid: int
    host: str
    port: int

    @property
    def udpout(self) -> str:
        """pymavlink / MAVProxy connection string to reach it (``udpout:HOST:PORT``)."""
        return f"udpout:{self.host}:{self.port}"


@dataclass
class SimResult:
    """What the process printed at exit."""

    returncode: int | None
    stats: dict[int, dict[str, int]] = field(default_factory=dict)
    done: dict[str, str] = field(default_factory=dict)
    stdout: list[str] = field(default_factory=list)
    stderr: str = ""


def parse_kv(line: str) -> dict[str, str]:
    """``'a=1 b=x'`` -> ``{'a': '1', 'b': 'x'}`` (tokens without '=' are skipped)."""
    return dict(tok.split("=", 1) for tok in line.split() if "=" in tok)


class SimProcess:
    """Run ``python -m sim_vehicle`` for a test.

    Args:
        count: vehicles (``--count``).
        speedup: ``--speedup`` (high values keep tests short; rates are in sim time).
        scenario: ``--scenario`` name or path.
        args: extra CLI arguments, e.g. ``["--signing-key", "pw", "--duration", "30"]``.
        base_port: first port; default: a free block on 127.0.0.1.
        ready_timeout_s: wall seconds to wait for the ``ready`` line.
    """

    def __init__(self, count: int = 1, speedup: float = 10.0, scenario: str = "urban1",
                 args: Iterable[str] = (), base_port: int | None = None,
                 ready_timeout_s: float = 60.0) -> None:
        self.count = count
        self.speedup = speedup
        self.base_port = base_port if base_port is not None else free_udp_block(count, 10)
        self.cmd = [sys.executable, "-m", "sim_vehicle", "--scenario", scenario, "--count", str(count),
                    "--speedup", str(speedup), "--base-port", str(self.base_port), *args]
        self.ready_timeout_s = ready_timeout_s
        self.vehicles: list[VehicleAddress] = []
        self.lines: list[str] = []
        self.result: SimResult | None = None
        self._q: queue.Queue[str | None] = queue.Queue()
        self.proc: subprocess.Popen[str] | None = None

    def start(self) -> SimProcess:
        env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(self.cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        threading.Thread(target=self._pump, daemon=True).start()
        deadline = time.monotonic() + self.ready_timeout_s
        while True:
            line = self._next_line(deadline)
            if line.startswith("vehicle "):
                kv = parse_kv(line)
                host, port = line.split()[-1].removeprefix("udp:").rsplit(":", 1)
                self.vehicles.append(VehicleAddress(int(kv["sysid"]), host, int(port)))
            elif line.startswith("ready"):
                return self

    def _pump(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def _next_line(self, deadline: float) -> str:
        try:
            line = self._q.get(timeout=max(0.01, deadline - time.monotonic()))
        except queue.Empty:
            self.stop()
            raise TimeoutError(f"sim-vehicle not ready after {self.ready_timeout_s} s: {self.cmd}") from None
        if line is None:
            assert self.proc is not None
            self.proc.wait(5)
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise RuntimeError(f"sim-vehicle exited early ({self.proc.returncode}): {err}")
        self.lines.append(line)
        return line

    def stop(self, timeout_s: float = 20.0) -> SimResult:
        """SIGINT, wait for a clean exit (kill after ``timeout_s``), parse the final lines."""
        if self.result is not None:
            return self.result
        proc = self.proc
        assert proc is not None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        return self._collect(proc)

    def wait(self, timeout_s: float = 60.0) -> SimResult:
        """Wait for the process to end by itself (``--duration``), then parse its output."""
        assert self.proc is not None
        self.proc.wait(timeout_s)
        return self._collect(self.proc)

    def _collect(self, proc: subprocess.Popen[str]) -> SimResult:
        end = time.monotonic() + 5.0
        while True:
            try:
                line = self._q.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
        res = SimResult(proc.returncode, stdout=list(self.lines),
                        stderr=proc.stderr.read() if proc.stderr else "")
        for line in self.lines:
            if line.startswith("stats "):
                kv = parse_kv(line)
                sysid = int(kv.pop("sysid"))
                res.stats[sysid] = {k: int(v) for k, v in kv.items()}
            elif line.startswith("done "):
                res.done = parse_kv(line)
        self.result = res
        return res

    def __enter__(self) -> SimProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class MavClient:
    """A pymavlink ground-station connection to one vehicle (``udpout``), sysid 255 by default.

    The vehicle only learns of the client when it receives a valid frame, so the
    constructor sends one GCS HEARTBEAT (pass ``hello=False`` to stay silent).

    Args:
        vehicle: the endpoint to talk to.
        source_system / source_component: our ids (255/190 like MAVProxy/QGC).
        signing_key: 32-byte key to sign with (and to require on incoming frames).
        hello: send one heartbeat at once.
        components: the vehicle's component ids whose messages ``recv`` / ``collect`` return
            (default: the autopilot, 1, as before the camera became component 100); None: all.
    """

    def __init__(self, vehicle: VehicleAddress, source_system: int = 255, source_component: int = 190,
                 signing_key: bytes | None = None, hello: bool = True,
                 components: tuple[int, ...] | None = (1,)) -> None:
        self.vehicle = vehicle
        self.components = components
        self.conn = mavutil.mavlink_connection(vehicle.udpout, source_system=source_system,
                                               source_component=source_component, dialect="ardupilotmega",
                                               autoreconnect=True)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        self.mav = self.conn.mav
        self.target = (vehicle.sysid, 1)
        if hello:
            self.heartbeat()

    # ------------------------------------------------------------- receiving

    def _ours(self, m: Any) -> bool:
        return m.get_srcSystem() == self.vehicle.sysid and (
            self.components is None or m.get_srcComponent() in self.components)

    def recv(self, msg_type: str | list[str] | None = None, timeout_s: float = 10.0,
             cond: Callable[[Any], bool] | None = None) -> Any:
        """Next message of ``msg_type`` (from the vehicle) satisfying ``cond``; TimeoutError if none."""
        types = [msg_type] if isinstance(msg_type, str) else msg_type
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {msg_type} from sysid {self.vehicle.sysid} within {timeout_s} s")
            try:
                m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.5))
            except Exception:  # noqa: BLE001 - pymavlink raises on rejected (e.g. unsigned) frames
                continue
            if m is None or m.get_type() == "BAD_DATA":
                continue
            if not self._ours(m):
                continue
            if cond is None or cond(m):
                return m

    def collect(self, duration_s: float, msg_type: str | list[str] | None = None) -> list[Any]:
        """Every message (of ``msg_type``) received during ``duration_s`` wall seconds."""
        out = []
        end = time.monotonic() + duration_s
        types = [msg_type] if isinstance(msg_type, str) else msg_type
        while (left := end - time.monotonic()) > 0:
            try:
                m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            except Exception:  # noqa: BLE001
                continue
            if m is not None and m.get_type() != "BAD_DATA" and self._ours(m):
                out.append(m)
        return out

    def collect_until(self, stop: Callable[[Any], bool], msg_type: str | list[str] | None = None,
                      timeout_s: float = 30.0) -> list[Any]:
        """Messages (of ``msg_type``) up to and including the first one for which ``stop`` is true.

        Use it to wait for *sim* time (e.g. ``lambda m: m.time_boot_ms >= 17000``) rather than
        wall time, so a loaded machine that slows the simulator does not break the test.
        """
        out: list[Any] = []
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"stop condition not met within {timeout_s} s ({len(out)} messages)")
            m = self.recv(msg_type, timeout_s=left)
            out.append(m)
            if stop(m):
                return out

    def wait_heartbeat(self, timeout_s: float = 10.0) -> Any:
        return self.recv("HEARTBEAT", timeout_s, cond=lambda m: m.get_srcComponent() == 1)

    def drain(self) -> None:
        """Discard everything already received."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    # ------------------------------------------------------------- sending

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def command(self, command: int, *params: float, timeout_s: float = 10.0) -> Any:
        """Send COMMAND_LONG and return its COMMAND_ACK (raises TimeoutError without one)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.mav.command_long_send(*self.target, command, 0, *p)
        return self.recv("COMMAND_ACK", timeout_s, cond=lambda m: m.command == command)

    def set_mode(self, mode: str | int, timeout_s: float = 10.0) -> Any:
        """MAV_CMD_DO_SET_MODE with an ArduPlane mode name or number; returns the ack."""
        number = MODES[mode] if isinstance(mode, str) else int(mode)
        return self.command(176, 1 | 128, number, timeout_s=timeout_s)

    def wait_mode(self, mode: str | int, timeout_s: float = 10.0) -> Any:
        number = MODES[mode] if isinstance(mode, str) else int(mode)
        return self.recv("HEARTBEAT", timeout_s, cond=lambda m: m.custom_mode == number)

    def set_message_interval(self, msg_id: int, hz: float) -> Any:
        """MAV_CMD_SET_MESSAGE_INTERVAL (hz <= 0 stops the stream); returns the ack."""
        return self.command(511, msg_id, 1e6 / hz if hz > 0 else -1)

    def param_get(self, name: str, timeout_s: float = 10.0) -> float:
        self.mav.param_request_read_send(*self.target, name.encode(), -1)
        return float(self.recv("PARAM_VALUE", timeout_s, cond=lambda m: m.param_id == name).param_value)

    def param_set(self, name: str, value: float, timeout_s: float = 10.0) -> float:
        """PARAM_SET; returns the echoed (stored) value."""
        self.mav.param_set_send(*self.target, name.encode(), float(value), 9)
        return float(self.recv("PARAM_VALUE", timeout_s, cond=lambda m: m.param_id == name).param_value)

    def param_list(self, timeout_s: float = 15.0) -> dict[str, float]:
        """PARAM_REQUEST_LIST; returns every parameter (re-reads missing indices once)."""
        self.mav.param_request_list_send(*self.target)
        got: dict[int, Any] = {}
        count = None
        deadline = time.monotonic() + timeout_s
        while count is None or len(got) < count:
            try:
                m = self.recv("PARAM_VALUE", max(0.1, deadline - time.monotonic()))
            except TimeoutError:
                if count is None:
                    raise
                missing = [k for k in range(count) if k not in got]
                for k in missing:
                    self.mav.param_request_read_send(*self.target, b"", k)
                deadline = time.monotonic() + 5.0
                continue
            count = m.param_count
            got[m.param_index] = m
        return {m.param_id: float(m.param_value) for m in got.values()}

    def send_roll(self, roll_rad: float, type_mask: int = 198) -> None:
        """SET_ATTITUDE_TARGET with a roll-only quaternion (type_mask 198 by default)."""
        q = euler_to_quaternion(roll_rad, 0.0, 0.0)
        self.mav.set_attitude_target_send(0, *self.target, type_mask, q, 0.0, 0.0, 0.0, 0.0)

    def release(self, ticks: int, decision: int = 0, timeout_s: float = 60.0) -> list[Any]:
        """Act as a lockstep ground station (``protocol.lockstep``): release the vehicle's world
        up to ``ticks`` physics ticks and return everything received up to and including the
        ACK (raises AssertionError unless it is ACCEPTED with ``result_param2 == ticks``)."""
        from protocol.lockstep import LOCKSTEP_COMMAND, release_message

        def is_ack(m: Any) -> bool:
            return bool(m.get_type() == "COMMAND_ACK" and m.command == LOCKSTEP_COMMAND)

        self.mav.send(release_message(self.vehicle.sysid, ticks, decision))
        msgs = self.collect_until(lambda m: is_ack(m) and (m.result != 0 or m.result_param2 >= ticks),
                                  timeout_s=timeout_s)
        ack = msgs[-1]
        assert (ack.result, ack.result_param2) == (0, ticks), f"release {ticks}: {ack}"
        return msgs

    def send_raw(self, data: bytes) -> None:
        """Send raw bytes to the vehicle over this connection's socket."""
        self.conn.write(data)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> MavClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def unwrap_rate(times_s: list[float], angles_rad: list[float]) -> float:
    """Least-squares slope (rad/s) of an unwrapped angle series."""
    import numpy as np

    t = np.asarray(times_s)
    a = np.unwrap(np.asarray(angles_rad))
    return float(np.polyfit(t, a, 1)[0]) if len(t) >= 2 else math.nan
