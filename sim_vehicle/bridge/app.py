"""``sim-vehicle --autopilot URL ...``: the world and the cameras around external autopilots.

Composition root of the bridge (sockets and clocks live here; the rest of
``sim_vehicle.bridge`` is sans-IO). Per ``--autopilot`` (slot i, 0-based):

- the autopilot's link (``protocol.endpoints``): ``tcp:HOST:PORT`` a TCP client that
  reconnects every :data:`RECONNECT_S` wall seconds while the server is away;
  ``udpin:HOST:PORT`` bound there, answering the address the autopilot last sent from;
  ``udp:HOST:PORT`` sending to it, with a hello HEARTBEAT (system 1, component 240) every wall
  second until the autopilot is identified;
- a UDP endpoint on ``bind:base_port + 10 i`` for ground stations, as the simulated vehicles
  have (peers answered, ``--out`` pushed, ``--peer-timeout``).

Start-up: the endpoints are bound and the links opened; every autopilot must send its first
HEARTBEAT within ``--autopilot-timeout`` wall seconds (else exit 1 naming it). Frames are
routed from the first byte. Then one ``vehicle`` line per autopilot and ``ready``; the world
clock starts there and runs free at ``--speedup`` (give the autopilots' own speed-up), in whole
physics ticks, as ``sim_vehicle.app`` runs it, but never further than the autopilots' truth has
come (``BridgeFleet.horizon``: a slower autopilot slows the world; ``truth_waits`` counts it). Standard output::

    vehicle 1 sysid=1 autopilot=tcp:127.0.0.1:5762 autopilot_type=3 mav_type=1 udp:127.0.0.1:14560
    ready count=1 speedup=4 scenario=urban1 lockstep=0 autopilots=1
    autopilot sysid=1 url=tcp:127.0.0.1:5762 truth_source=SIM_STATE       # at exit, per autopilot
    stats sysid=1 from_autopilot=.. to_gcs=.. route_forwarded=.. truth_samples=.. ...   # integers only
    done sim_time=.. wall_time=.. rtf=.. cpu_s=.. reason=duration|signal lockstep=0 min_separation_m=.. truth_waits=..

Exit status: 0 clean stop, 1 a port cannot be bound, an autopilot was not heard in time or two
autopilots share a system id, 2 a bad ``--rerun`` sink.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import time
from collections.abc import Callable
from typing import Any

from protocol.endpoints import EndpointKind
from sim_vehicle.app import _stderr, add_stop_handlers, free_loop, remove_stop_handlers
from sim_vehicle.bridge.autopilot import AutopilotBridge, hello
from sim_vehicle.bridge.fleet import BridgeFleet
from sim_vehicle.config import SimConfig
from sim_vehicle.separation import summary_path, write_summary
from sim_vehicle.truth_log import TruthLogWriter

__all__ = ["RECONNECT_S", "run_bridge"]

log = logging.getLogger(__name__)

#: Wall seconds between TCP connection attempts.
RECONNECT_S = 1.0


class _WorldClock:
    """World time now: 0 before the start, then ``speedup`` x wall seconds since it (continuous)."""

    def __init__(self, speedup: float) -> None:
        self.speedup = speedup
        self.wall0: float | None = None

    def __call__(self) -> float:
        return 0.0 if self.wall0 is None else (time.monotonic() - self.wall0) * self.speedup


class _GcsEndpoint(asyncio.DatagramProtocol):
    def __init__(self, bridge: AutopilotBridge) -> None:
        self.bridge = bridge

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self.bridge.on_gcs_datagram(data, addr, time.monotonic())
        except Exception:  # noqa: BLE001 - one bad datagram must never stop the endpoint
            log.exception("autopilot %s: error handling a datagram from %s", self.bridge.endpoint, addr)


class _AutopilotDatagrams(asyncio.DatagramProtocol):
    """An autopilot over UDP: ``udpin`` answers the last sender, ``udp`` its fixed address."""

    def __init__(self, bridge: AutopilotBridge, clock: _WorldClock, fixed: tuple[str, int] | None) -> None:
        self.bridge, self.clock, self.peer = bridge, clock, fixed
        self.connected_socket = fixed is not None  # udp: a connected socket, sendto without an address
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport
        self.bridge.ap_write = self._write
        if self.peer is not None:
            self.bridge.connected(time.monotonic())

    def _write(self, data: bytes) -> bool:
        if self.peer is None or self.transport is None:
            return False
        self.transport.sendto(data, None if self.connected_socket else self.peer)
        return True

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        first = self.peer is None
        if first:
            self.peer = addr
        try:
            self.bridge.on_autopilot_bytes(data, self.clock(), time.monotonic())
            if first:
                self.bridge.connected(time.monotonic())
        except Exception:  # noqa: BLE001
            log.exception("autopilot %s: error handling a datagram", self.bridge.endpoint)


async def _tcp_client(bridge: AutopilotBridge, clock: _WorldClock, stop: asyncio.Event) -> None:
    """Keep a TCP connection to the autopilot, reconnecting while it is away."""
    ep = bridge.endpoint
    while not stop.is_set():
        try:
            reader, writer = await asyncio.open_connection(ep.host, ep.port)
        except OSError as exc:
            log.info("autopilot %s: connect failed (%s), retrying", ep, exc)
            try:
                await asyncio.wait_for(stop.wait(), RECONNECT_S)
            except TimeoutError:
                pass
            continue

        def write(data: bytes, w: asyncio.StreamWriter = writer) -> bool:
            if w.is_closing():
                return False
            w.write(data)
            return True

        bridge.ap_write = write
        bridge.connected(time.monotonic())
        try:
            while not stop.is_set():
                data = await reader.read(65536)
                if not data:
                    break
                bridge.on_autopilot_bytes(data, clock(), time.monotonic())
        except OSError as exc:
            log.info("autopilot %s: connection lost (%s)", ep, exc)
        finally:
            bridge.ap_write = None
            writer.close()
        if not stop.is_set():
            log.warning("autopilot %s: disconnected, reconnecting", ep)
            try:
                await asyncio.wait_for(stop.wait(), RECONNECT_S)
            except TimeoutError:
                pass


async def _duties(fleet: BridgeFleet, stop: asyncio.Event) -> None:
    """Once per wall second: stream requests due, hellos to unidentified UDP autopilots."""
    while not stop.is_set():
        now = time.monotonic()
        for b in fleet.bridges:
            b.request_streams(now)
            if b.sysid is None and b.endpoint.kind is EndpointKind.UDPOUT and b.ap_write is not None:
                b.ap_write(hello())
        try:
            await asyncio.wait_for(stop.wait(), 1.0)
        except TimeoutError:
            pass


async def _open(cfg: SimConfig, fleet: BridgeFleet, clock: _WorldClock, stop: asyncio.Event,
                error: Callable[[str], None]) -> tuple[list[Any], list[asyncio.Task[None]]] | None:
    loop = asyncio.get_running_loop()
    transports: list[Any] = []
    tasks: list[asyncio.Task[None]] = []
    for i, b in enumerate(fleet.bridges):
        port = cfg.base_port + 10 * i
        ep = b.endpoint
        try:
            tr, _ = await loop.create_datagram_endpoint(functools.partial(_GcsEndpoint, b),
                                                        local_addr=(cfg.bind, port))
            b.udp = tr
            transports.append(tr)
            if ep.kind is EndpointKind.TCP:
                tasks.append(asyncio.create_task(_tcp_client(b, clock, stop)))
            else:
                fixed = (ep.host, ep.port) if ep.kind is EndpointKind.UDPOUT else None
                kw: dict[str, Any] = {"local_addr": (ep.host, ep.port)} if fixed is None else {}
                if fixed is not None:
                    kw["remote_addr"] = fixed
                atr, _ = await loop.create_datagram_endpoint(
                    functools.partial(_AutopilotDatagrams, b, clock, fixed), **kw)
                transports.append(atr)
        except OSError as exc:
            for t in transports:
                t.close()
            for task in tasks:
                task.cancel()
            what = f"UDP {cfg.bind}:{port}" if b.udp is None else f"the autopilot link {ep}"
            error(f"sim-vehicle: error: vehicle {i + 1} ({ep}) cannot bind {what}: {exc.strerror or exc}")
            return None
        b.unix_clock = time.time
    tasks.append(asyncio.create_task(_duties(fleet, stop)))
    return transports, tasks


async def _identified(fleet: BridgeFleet, cfg: SimConfig, stop: asyncio.Event) -> bool:
    deadline = time.monotonic() + cfg.autopilot_timeout_s
    while not stop.is_set() and time.monotonic() < deadline:
        if all(s is not None for s in fleet.sysids):
            return True
        try:
            await asyncio.wait_for(stop.wait(), 0.05)
        except TimeoutError:
            pass
    return all(s is not None for s in fleet.sysids)


async def run_bridge(cfg: SimConfig, *, emit: Callable[[str], None] = print,
                     error: Callable[[str], None] = _stderr) -> int:
    """Run the world around ``cfg.autopilots`` until ``cfg.duration_s`` or a signal; the exit status."""
    loop = asyncio.get_running_loop()
    fleet = BridgeFleet(cfg)
    clock = _WorldClock(cfg.speedup)
    stop = asyncio.Event()
    reason = "duration"

    def _stop(signame: str) -> None:
        nonlocal reason
        reason = signame
        stop.set()

    add_stop_handlers(loop, _stop, "signal")
    opened = await _open(cfg, fleet, clock, stop, error)
    if opened is None:
        return 1
    transports, tasks = opened
    status = 0
    wall0 = time.monotonic()
    try:
        if not await _identified(fleet, cfg, stop):
            if not stop.is_set():
                for b in fleet.bridges:
                    if b.sysid is None:
                        how = "connected, no HEARTBEAT" if b.stats["connections"] else "never connected"
                        error(f"sim-vehicle: error: autopilot {b.endpoint} (vehicle {b.index + 1}) not heard "
                              f"within {cfg.autopilot_timeout_s:g} s ({how})")
                status = 1
            return status
        sysids = fleet.sysids
        twins = sorted({s for s in sysids if sysids.count(s) > 1}, key=lambda s: s or 0)
        if twins:
            for s in twins:
                urls = ", ".join(str(b.endpoint) for b in fleet.bridges if b.sysid == s)
                error(f"sim-vehicle: error: autopilots {urls} share system id {s}: give each its own (MAV_SYSID)")
            return 1
        status = await _run_world(cfg, fleet, clock, stop, emit, error)
        if status:
            return status
        wall0 = clock.wall0 or wall0
    finally:
        stop.set()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if fleet.truth is not None:
            fleet.truth.close()
        if fleet.rerun is not None:
            fleet.rerun.close()
        for t in transports:
            t.close()
        remove_stop_handlers(loop)
    _report(cfg, fleet, time.monotonic() - wall0, reason, emit)
    return 0


async def _run_world(cfg: SimConfig, fleet: BridgeFleet, clock: _WorldClock, stop: asyncio.Event,
                     emit: Callable[[str], None], error: Callable[[str], None]) -> int:
    if cfg.rerun_sinks:
        from protocol.rerun_sinks import RerunSinkError, new_recording_id
        from sim_vehicle.rerun_truth import TruthRecorder

        try:
            fleet.rerun = TruthRecorder.from_specs(list(cfg.rerun_sinks), cfg.rerun_recording_id or new_recording_id(),
                                                   sysids=[s or i + 1 for i, s in enumerate(fleet.sysids)])
        except RerunSinkError as exc:
            error(f"sim-vehicle: error: --rerun: {exc}")
            return 2
        for note in fleet.rerun.notices:
            emit(f"rerun: {note}")
    if cfg.truth_log is not None:
        fleet.truth = TruthLogWriter(cfg.truth_log, len(fleet.bridges), pointable=fleet.world.pointable)
    for i, b in enumerate(fleet.bridges):
        ap, mav = b.autopilot_type or (0, 0)
        emit(f"vehicle {i + 1} sysid={b.sysid} autopilot={b.endpoint} autopilot_type={ap} mav_type={mav} "
             f"udp:{cfg.bind}:{cfg.base_port + 10 * i}")
    emit(f"ready count={len(fleet.bridges)} speedup={cfg.speedup:g} scenario={cfg.scenario.name} lockstep=0 "
         f"autopilots={len(fleet.bridges)}")
    clock.wall0 = time.monotonic()
    fleet.start()
    await free_loop(fleet, cfg, stop, clock.wall0, horizon=fleet.horizon)
    return 0


def _report(cfg: SimConfig, fleet: BridgeFleet, wall: float, reason: str, emit: Callable[[str], None]) -> None:
    for b in fleet.bridges:
        emit(f"autopilot sysid={b.sysid} url={b.endpoint} truth_source={b.track.source or 'none'}")
        emit(f"stats sysid={b.sysid} " + " ".join(f"{k}={v}" for k, v in b.counters().items()))
    t = fleet.world.t_s
    if cfg.truth_log is not None:
        write_summary(summary_path(cfg.truth_log), fleet.separation,
                      {"source": "autopilots", "scenario": cfg.scenario.name, "seed": cfg.seed, "sim_time_s": round(t, 3),
                       "truth_duration_s": cfg.truth_duration_s, "target_start": cfg.target_start,
                       "target_started_s": fleet.world.target_started_s,
                       "autopilots": [{"url": str(b.endpoint), "sysid": b.sysid, "truth_source": b.track.source}
                                      for b in fleet.bridges]})
    rtf = t / (wall * cfg.speedup) if wall > 0 else math.nan
    emit(f"done sim_time={t:.3f} wall_time={wall:.3f} rtf={rtf:.3f} cpu_s={time.process_time():.3f} "
         f"reason={reason} lockstep=0 min_separation_m={fleet.separation.minimum_m:.3f} truth_waits={fleet.waits}")
