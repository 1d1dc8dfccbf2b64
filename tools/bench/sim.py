"""Benchmark the ``sim-vehicle`` process: real-time factor, CPU per vehicle, telemetry rates.

Usage::

    python -m tools.bench_sim --vehicles 1,10,50,100 --duration 30 [--scenario urban1]
        [--core 0] [--receiver-core 1] [--warmup 3] [--speedup 1] [--json out.json]

For each fleet size N it starts ``python -m sim_vehicle --count N --out udp:127.0.0.1:P``
(speed-up 1 by default) pinned to one core, receives every vehicle's pushed stream on a
loopback socket in this process (pinned to another core when there is one), and after a
warm-up measures over ``--duration`` wall seconds:

- real-time factor: sim time advanced (from each vehicle's ATTITUDE ``time_boot_ms``, i.e.
  the sim clock as the vehicle stamps it) / wall time, mean and worst over the vehicles;
  also the whole run's ``done sim_time=.. wall_time=..`` line printed by the simulator;
- CPU per vehicle: the simulator's process CPU time (user + system, from psutil) / wall
  time / N, in percent of one core, and the core's total load;
- achieved rate per message type per vehicle (mean and minimum over the vehicles) against
  the simulator's configured defaults (``sim_vehicle.vehicle.telemetry.DEFAULT_RATES_HZ``).

Frames are counted from their MAVLink headers (v1 and v2, signed or not) without decoding
payloads, so the receiver stays cheap; only ATTITUDE's first field is read. The machine is
shared with other work, so the load average is printed with the results.
"""

from __future__ import annotations

import json
import os
import platform
import re
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sim_vehicle.vehicle.telemetry import DEFAULT_RATES_HZ
from tools import cli
from tools.extras import require
from tools.ports import free_udp_block

__all__ = ["BenchResult", "FrameCounter", "bench_fleet", "main"]

ATTITUDE_ID = 30
CAMERA_ID = 276
MSG_NAMES = {
    0: "HEARTBEAT", 1: "SYS_STATUS", 2: "SYSTEM_TIME", 24: "GPS_RAW_INT", 30: "ATTITUDE",
    32: "LOCAL_POSITION_NED", 33: "GLOBAL_POSITION_INT", 42: "MISSION_CURRENT", 74: "VFR_HUD",
    242: "HOME_POSITION", 245: "EXTENDED_SYS_STATE", 253: "STATUSTEXT", 276: "CAMERA_TRACKING_GEO_STATUS",
}
REPO = Path(__file__).resolve().parents[2]  # the checkout: tools/bench/sim.py


class FrameCounter:
    """Counts MAVLink frames per (sysid, msgid) from raw datagrams; tracks each sysid's sim clock."""

    def __init__(self) -> None:
        self.counts: dict[tuple[int, int], int] = defaultdict(int)
        self.sim_ms: dict[int, int] = {}  # latest ATTITUDE time_boot_ms per sysid
        self.datagrams = 0
        self.bad = 0

    def feed(self, data: bytes) -> None:
        """Count the frames of one datagram; a truncated or unknown frame stops it (``bad`` += 1)."""
        self.datagrams += 1
        i, n = 0, len(data)
        counts = self.counts
        while i < n:
            stx = data[i]
            if stx == 0xFD and i + 10 <= n:
                plen = data[i + 1]
                signed = data[i + 2] & 0x01
                sysid = data[i + 5]
                msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                size = 12 + plen + (13 if signed else 0)
                payload = data[i + 10:i + 10 + plen]
            elif stx == 0xFE and i + 6 <= n:
                plen = data[i + 1]
                sysid = data[i + 3]
                msgid = data[i + 5]
                size = 8 + plen
                payload = data[i + 6:i + 6 + plen]
            else:
                self.bad += 1
                return
            if i + size > n:
                self.bad += 1
                return
            counts[(sysid, msgid)] += 1
            if msgid == ATTITUDE_ID:  # MAVLink 2 trims trailing zero bytes: pad back
                self.sim_ms[sysid] = struct.unpack_from("<I", payload.ljust(4, b"\0"))[0]
            i += size

    def snapshot(self) -> tuple[dict[tuple[int, int], int], dict[int, int]]:
        """Copies of (frame counts per (sysid, msgid), latest ATTITUDE time_boot_ms per sysid)."""
        return dict(self.counts), dict(self.sim_ms)


class _Receiver(threading.Thread):
    """A thread feeding every datagram of ``sock`` to a :class:`FrameCounter` (pinned to ``core``)."""

    def __init__(self, sock: socket.socket, counter: FrameCounter, core: int | None) -> None:
        super().__init__(name="bench.receiver", daemon=True)
        self.sock = sock
        self.counter = counter
        self.core = core
        self.lock = threading.Lock()
        self.stop = threading.Event()

    def run(self) -> None:
        """Receive until :attr:`stop` is set or the socket closes."""
        if self.core is not None:
            os.sched_setaffinity(threading.get_native_id(), {self.core})
        self.sock.settimeout(0.2)
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            with self.lock:
                self.counter.feed(data)

    def snapshot(self) -> tuple[float, dict[tuple[int, int], int], dict[int, int]]:
        """(monotonic time, frame counts, sim clocks) at one instant."""
        with self.lock:
            counts, sim = self.counter.snapshot()
            return time.monotonic(), counts, sim


@dataclass
class BenchResult:
    """One fleet size's measurements (see the module docstring; rates keyed by MAVLink message id).

    ``rtf_*`` are real-time factors, ``run_rtf`` the simulator's own whole-run figure, ``cpu_*``
    percent of one core, ``rates_*`` frames per second per vehicle, ``lag_s`` how far the
    slowest vehicle's sim clock trails the wall clock x speed-up, ``peer_*`` what a second
    (GCS) destination received.
    """

    n: int
    window_s: float
    rtf_mean: float
    rtf_min: float
    run_rtf: float | None
    cpu_per_vehicle_pct: float
    cpu_total_pct: float
    rates_mean: dict[int, float] = field(default_factory=dict)
    rates_min: dict[int, float] = field(default_factory=dict)
    msgs_per_s: float = 0.0
    lag_s: float = 0.0
    bad_frames: int = 0
    vehicles_heard: int = 0
    peer_msgs_per_s: float | None = None
    peer_attitude_hz: float | None = None


def bench_fleet(n: int, duration_s: float, *, scenario: str = "urban1", warmup_s: float = 3.0,
                speedup: float = 1.0, core: int | None = 0, receiver_core: int | None = 1,
                extra_args: tuple[str, ...] = (), with_peer: bool = False) -> BenchResult:
    """Run one fleet of ``n`` vehicles and measure it over ``duration_s`` wall seconds.

    With ``with_peer`` a second loopback socket plays a ground station attached to every
    vehicle (a GCS HEARTBEAT to each vehicle's port once a second), so every message goes to
    two destinations, as with a planner plus QGroundControl. Unsigned: with a signing key
    the vehicles ignore it.
    """
    psutil = require("psutil", "tools.bench_sim (the simulator's CPU time)")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    counter = FrameCounter()
    rx = _Receiver(sock, counter, receiver_core)
    rx.start()
    peer: _Receiver | None = None
    peer_counter = FrameCounter()
    if with_peer:
        psock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        psock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
        psock.bind(("127.0.0.1", 0))
        peer = _Receiver(psock, peer_counter, receiver_core)
        peer.start()
    base = free_udp_block(n)
    total_sim = (warmup_s + duration_s) * speedup + 5.0 * speedup
    cmd = [sys.executable, "-m", "sim_vehicle", "--scenario", scenario, "--count", str(n),
           "--base-port", str(base), "--speedup", f"{speedup:g}", "--out", f"udp:127.0.0.1:{port}",
           "--duration", f"{total_sim:g}", *extra_args]

    def pin() -> None:
        if core is not None:
            os.sched_setaffinity(0, {core})

    env = dict(os.environ, MAVLINK20="1", PYTHONUNBUFFERED="1")
    errlog = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=errlog, text=True, cwd=REPO,
                            env=env, preexec_fn=pin)
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("ready"):
                break
        else:
            proc.wait()
            errlog.seek(0)
            raise RuntimeError(f"sim-vehicle exited before ready: {errlog.read()[-2000:]}")
        ready_wall = time.monotonic()
        beat: threading.Thread | None = None
        if peer is not None:
            beat = threading.Thread(target=_gcs_heartbeats, args=(peer.sock, base, n, rx.stop),
                                    name="bench.gcs_heartbeat", daemon=True)
            beat.start()
        ps = psutil.Process(proc.pid)
        time.sleep(warmup_s)
        ct0 = ps.cpu_times()
        t0, c0, s0 = rx.snapshot()
        p0 = peer.snapshot()[1] if peer is not None else {}
        time.sleep(duration_s)
        ct1 = ps.cpu_times()
        t1, c1, s1 = rx.snapshot()
        p1 = peer.snapshot()[1] if peer is not None else {}
        window = t1 - t0
        cpu = (ct1.user + ct1.system) - (ct0.user + ct0.system)
        proc.send_signal(signal.SIGTERM)
        out, _err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        rx.stop.set()
        rx.join(timeout=5)
        if peer is not None:
            peer.stop.set()
            peer.join(timeout=5)
            peer.sock.close()
        sock.close()
        errlog.close()
    run_rtf = None
    m = re.search(r"done sim_time=([\d.]+) wall_time=([\d.]+)", out)
    if m and float(m.group(2)) > 0:
        run_rtf = float(m.group(1)) / float(m.group(2))
    sysids = range(1, n + 1)
    rtfs = [(s1[k] - s0[k]) / 1000.0 / window for k in sysids if k in s0 and k in s1]
    lag = max(((t1 - ready_wall) * speedup - s1.get(k, 0) / 1000.0 for k in sysids), default=0.0)
    msg_ids = sorted({mid for (_, mid) in c1} | set(DEFAULT_RATES_HZ))
    rates_mean: dict[int, float] = {}
    rates_min: dict[int, float] = {}
    for mid in msg_ids:
        per = [(c1.get((k, mid), 0) - c0.get((k, mid), 0)) / window for k in sysids]
        rates_mean[mid] = sum(per) / n
        rates_min[mid] = min(per)
    total = sum(c1.values()) - sum(c0.values())
    return BenchResult(
        n=n, window_s=window, rtf_mean=sum(rtfs) / len(rtfs) if rtfs else 0.0,
        rtf_min=min(rtfs) if rtfs else 0.0, run_rtf=run_rtf,
        cpu_per_vehicle_pct=100.0 * cpu / window / n, cpu_total_pct=100.0 * cpu / window,
        rates_mean=rates_mean, rates_min=rates_min, msgs_per_s=total / window, lag_s=lag,
        bad_frames=counter.bad + peer_counter.bad, vehicles_heard=len(rtfs),
        peer_msgs_per_s=(sum(p1.values()) - sum(p0.values())) / window if peer is not None else None,
        peer_attitude_hz=(sum(p1.get((k, ATTITUDE_ID), 0) - p0.get((k, ATTITUDE_ID), 0) for k in sysids)
                          / window / n) if peer is not None else None,
    )


def _gcs_heartbeats(sock: socket.socket, base: int, n: int, stop: threading.Event) -> None:
    """Send a GCS HEARTBEAT (sysid 255, compid 190) to every vehicle once a second."""
    from pymavlink.dialects.v20 import common as v2

    mav = v2.MAVLink(None, srcSystem=255, srcComponent=190)
    while not stop.is_set():
        frame = v2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)  # GCS, INVALID autopilot
        for k in range(n):
            try:
                sock.sendto(frame, ("127.0.0.1", base + 10 * k))
            except OSError:
                return
        stop.wait(1.0)


def machine_info() -> dict[str, object]:
    """CPU model, logical cores, Python, kernel and load average of this machine."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": model, "logical_cores": os.cpu_count(), "python": platform.python_version(),
        "kernel": platform.release(), "loadavg": os.getloadavg(),
    }


def render(results: list[BenchResult], info: dict[str, object], cmdline: str) -> str:
    """The Markdown report: the command, the machine, one row per fleet size, the rate table."""
    lines = [f"Command: `{cmdline}`", "",
             f"Machine: {info['cpu']}, {info['logical_cores']} logical cores, Python {info['python']}, "
             f"load average at start {tuple(round(x, 2) for x in info['loadavg'])}"
             f" / end {tuple(round(x, 2) for x in os.getloadavg())}", ""]
    lines += ["| vehicles | RTF mean (min) | RTF whole run | max lag s | CPU / vehicle | sim core load | msgs/s rx (--out) | msgs/s rx (GCS peer) | vehicles heard |",
              "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        run_rtf = f"{r.run_rtf:.3f}" if r.run_rtf is not None else "-"
        lines.append(f"| {r.n} | {r.rtf_mean:.3f} ({r.rtf_min:.3f}) | {run_rtf} | {r.lag_s:.2f} | "
                     f"{r.cpu_per_vehicle_pct:.2f} % | {r.cpu_total_pct:.1f} % | {r.msgs_per_s:.0f} | "
                     f"{'-' if r.peer_msgs_per_s is None else f'{r.peer_msgs_per_s:.0f}'} | "
                     f"{r.vehicles_heard}/{r.n} |")
    window = results[0].window_s if results else 0.0
    lines += ["", "Achieved telemetry rate per vehicle, Hz: mean (min over vehicles), counted over the "
              f"{window:.1f} s window (one message more or less is {100.0 / max(window, 1e-9):.1f} % at 1 Hz)", ""]
    head = "| message | default | " + " | ".join(f"N={r.n}" for r in results) + " |"
    lines += [head, "|---|---:|" + "---:|" * len(results)]
    ids = sorted(set().union(*(r.rates_mean for r in results)) if results else set())
    for mid in ids:
        dflt = DEFAULT_RATES_HZ.get(mid)
        cells = []
        for r in results:
            if mid in r.rates_mean:
                cells.append(f"{r.rates_mean[mid]:.2f} ({r.rates_min[mid]:.2f})")
            else:
                cells.append("-")
        name = MSG_NAMES.get(mid, str(mid))
        dtext = f"{dflt:g}" if dflt is not None else ("on visibility" if mid == CAMERA_ID else "events")
        lines.append(f"| {name} | {dtext} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.bench_sim`` with ``argv``; prints the Markdown report."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--vehicles", default="1,10,50,100", help="comma-separated fleet sizes")
    ap.add_argument("--duration", type=float, default=30.0, help="measured wall seconds per fleet size")
    ap.add_argument("--warmup", type=float, default=3.0, help="wall seconds after 'ready' before measuring")
    ap.add_argument("--scenario", default="urban1")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--core", type=int, default=0, help="CPU core for the simulator (-1: no pinning)")
    ap.add_argument("--receiver-core", type=int, default=None,
                    help="CPU core for the receiver (default: another core if there is one; -1: none)")
    ap.add_argument("--with-peer", action="store_true",
                    help="also attach a GCS peer to every vehicle (two destinations per message)")
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    ap.add_argument("sim_args", nargs="*", help="extra sim-vehicle arguments after --")
    a = ap.parse_args(argv)
    cores = sorted(os.sched_getaffinity(0))
    core = None if a.core < 0 else a.core
    if a.receiver_core is None:
        others = [c for c in cores if c != core]
        rcore = others[0] if others else None
    else:
        rcore = None if a.receiver_core < 0 else a.receiver_core
    info = machine_info()
    results = []
    for n in (int(x) for x in a.vehicles.split(",") if x.strip()):
        r = bench_fleet(n, a.duration, scenario=a.scenario, warmup_s=a.warmup, speedup=a.speedup,
                        core=core, receiver_core=rcore, extra_args=tuple(a.sim_args), with_peer=a.with_peer)
        print(f"N={n}: RTF {r.rtf_mean:.3f} (min {r.rtf_min:.3f}), CPU/vehicle {r.cpu_per_vehicle_pct:.2f} %, "
              f"core load {r.cpu_total_pct:.1f} %", file=sys.stderr, flush=True)
        results.append(r)
    cmdline = ap.command_line(argv)
    print(render(results, info, cmdline))
    if a.json is not None:
        a.json.write_text(json.dumps({"machine": info, "results": [r.__dict__ for r in results]}, indent=2))
    return 0


if __name__ == "__main__":
    cli.run(main)
