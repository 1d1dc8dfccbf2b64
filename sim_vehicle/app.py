"""The ``sim-vehicle`` process: one World, N MAVLink UDP endpoints, one asyncio loop.

Composition root of the simulator (the only module here with sockets and clocks). Vehicle i
(0-based) is system id i+1 and owns one UDP socket bound to ``bind:base_port + 10*i``. It
answers every peer that sends it a valid frame (up to 16 at once, least recently heard
dropped first: planner, MAVProxy and QGroundControl together; with ``--peer-timeout S`` a
peer silent for S wall seconds is forgotten, a transport matter and so wall time; GCS tools
heartbeat at 1 Hz) and also pushes its whole
stream to every ``--out`` address, from the same socket so replies come back to it.

Clock: sim time advances ``speedup`` times faster than the wall clock, in whole physics
ticks (scenario ``physics_rate_hz``); guidance runs every ``physics_rate / nav_rate`` ticks,
telemetry schedules and camera reports are checked every tick, the truth log writes a row
every ``timing.sample_time_s``. Everything (rates, timeouts, timestamps) is sim time, except
MAVLink signing timestamps, which follow the wall clock as the signing spec requires. (So
with ``--speedup`` below 1 the heartbeat is slower than 1 Hz of wall time and a GCS's
link-loss timer, 3-3.5 s wall, may fire.) A starved process runs late and then catches up in
whole ticks; ``rtf`` on the ``done`` line says how well it kept up.

Lockstep (``--lockstep``; ``protocol.lockstep``, ``sim_vehicle.lockstep_gate``): the world
starts held at t = 0 and advances only to the smallest horizon the ground station released
(per vehicle link, see ``sim_vehicle.fleet``). ``--speedup S`` is then a pace cap, never
faster than S x wall time measured from the moment the clock was last released (no catch-up
burst after a hold), and ``--speedup 0`` runs as fast as possible, yielding to the socket
handlers every few ticks. While held the loop sleeps until a datagram arrives (an event the
endpoints set; no polling) or a wall-clock duty is due: every vehicle's HEARTBEAT once per
wall second and a ``HELD_TEXT`` STATUSTEXT every ``HELD_NOTICE_S`` wall seconds, both after
the hold has lasted that long (a normal lockstep step holds for milliseconds and sends
neither).

Standard output (flushed line by line; parse it, e.g. with ``tests.helpers.sim``)::

    vehicle 1 sysid=1 udp:127.0.0.1:14560        # one per vehicle, once bound
    ready count=3 speedup=4 scenario=urban1 lockstep=0   # all endpoints up, sim clock starts
    stats sysid=1 frames_ok=.. garbage=.. ...     # at exit: one per vehicle, all counters
    done sim_time=20.000 wall_time=5.004 rtf=1.000 cpu_s=1.234 reason=duration|signal lockstep=0 min_separation_m=71.250

``rtf`` is the achieved real-time factor relative to the requested speed-up
(sim_time / (wall_time * speedup); 1.0 = kept up), ``cpu_s`` the process CPU time (user +
system) since start-up, ``tx_frames`` in ``stats`` the frames sent (each to every destination;
with ``--link``, before the impairments), ``link_dropped`` / ``link_duplicated`` /
``link_delayed`` what the impairments did (both directions; 0 for a perfect link).
With ``--lockstep`` the ``ready`` and ``done`` lines say ``lockstep=1``, ``rtf`` is the
achieved sim_time / wall_time (the pace is the ground station's), ``done`` adds ``held_s``
(wall seconds the clock was held) and ``stats`` adds ``releases`` and ``release_acks``;
without it ``stats`` counts ``releases_denied``. ``min_separation_m`` is the true closest
approach of any two UAVs over the truth window (``sim_vehicle.separation``; nan for one UAV);
with ``--truth-log PATH`` the same figure, its time and every pair's go to ``PATH.summary.json``.

Errors go to standard error, one line each. Exit status 0 on a clean stop (--duration
reached, SIGINT, SIGTERM), 2 on bad arguments, a broken scenario file or a bad --rerun sink,
1 if a port cannot be bound (the line names the address and the vehicle's system id).
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

from protocol.lockstep import HELD_NOTICE_S
from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet
from sim_vehicle.separation import summary_path, write_summary
from sim_vehicle.truth_log import TruthLogWriter

__all__ = ["free_loop", "run"]

log = logging.getLogger(__name__)

_MAX_TICKS_PER_SLICE = 25  # physics ticks between yields to the socket handlers
_HORIZON_POLL_S = 0.005  # wall seconds between looks while a horizon holds the world back


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, fleet: SimFleet, index: int, wake: asyncio.Event) -> None:
        self.fleet = fleet
        self.index = index
        self.wake = wake

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self.fleet.on_datagram(self.index, data, addr)
        except Exception:  # noqa: BLE001 - one bad datagram must never stop the endpoint
            log.exception("vehicle %d: error handling datagram from %s", self.index + 1, addr)
        self.wake.set()  # a held lockstep loop re-checks its horizon

    def error_received(self, exc: Exception) -> None:
        log.debug("vehicle %d: socket error %s", self.index + 1, exc)


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


#: The signals that end a simulator run cleanly (its report still printed).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def add_stop_handlers(loop: asyncio.AbstractEventLoop, callback: Callable[..., None], *args: Any) -> None:
    """Call ``callback(*args)`` on SIGINT / SIGTERM (nothing where the loop cannot: non-Unix)."""
    for sig in STOP_SIGNALS:
        try:
            loop.add_signal_handler(sig, callback, *args)
        except (NotImplementedError, RuntimeError):  # pragma: no cover - non-Unix
            pass


def remove_stop_handlers(loop: asyncio.AbstractEventLoop) -> None:
    """Undo :func:`add_stop_handlers`."""
    for sig in STOP_SIGNALS:
        try:
            loop.remove_signal_handler(sig)
        except (NotImplementedError, RuntimeError):  # pragma: no cover
            pass


async def run(cfg: SimConfig, *, emit: Callable[[str], None] = print,
              error: Callable[[str], None] = _stderr) -> int:
    """Run the fleet until ``cfg.duration_s`` (sim) or SIGINT/SIGTERM; return exit status.

    ``emit`` gets the stdout protocol lines, ``error`` the error messages (stderr): a port
    that cannot be bound (exit 1, naming the address and the vehicle) or a bad ``--rerun``
    sink (exit 2). Nothing is left open on those early exits.
    """
    loop = asyncio.get_running_loop()
    boot_unix = time.time()
    fleet = SimFleet(cfg, boot_unix)
    wake = asyncio.Event()
    transports: list[Any] = []
    for i in range(cfg.count):
        port = cfg.base_port + 10 * i
        try:
            tr, _ = await loop.create_datagram_endpoint(functools.partial(_Endpoint, fleet, i, wake),
                                                        local_addr=(cfg.bind, port))
        except OSError as exc:
            for t in transports:
                t.close()
            reason = exc.strerror or str(exc)
            error(f"sim-vehicle: error: vehicle sysid {i + 1} cannot bind UDP {cfg.bind}:{port}: {reason}")
            return 1
        fleet.transports[i] = tr
        transports.append(tr)
    if cfg.rerun_sinks:
        from protocol.rerun_sinks import RerunSinkError, new_recording_id
        from sim_vehicle.rerun_truth import TruthRecorder

        try:
            fleet.rerun = TruthRecorder.from_specs(list(cfg.rerun_sinks),
                                                   cfg.rerun_recording_id or new_recording_id())
        except RerunSinkError as exc:
            for t in transports:
                t.close()
            error(f"sim-vehicle: error: --rerun: {exc}")
            return 2
        for note in fleet.rerun.notices:
            emit(f"rerun: {note}")
    stop = asyncio.Event()
    reason = "duration"

    def _stop(signame: str) -> None:
        nonlocal reason
        reason = signame
        stop.set()
        wake.set()

    add_stop_handlers(loop, _stop, "signal")
    if cfg.truth_log is not None:
        fleet.truth = TruthLogWriter(cfg.truth_log, cfg.count, pointable=fleet.world.pointable)
    for i in range(cfg.count):
        emit(f"vehicle {i + 1} sysid={i + 1} udp:{cfg.bind}:{cfg.base_port + 10 * i}")
    lock = int(cfg.lockstep)
    emit(f"ready count={cfg.count} speedup={cfg.speedup:g} scenario={cfg.scenario.name} lockstep={lock}")
    wall0 = time.monotonic()
    held_s = 0.0
    try:
        fleet.start()
        if cfg.lockstep:
            held_s = await _lockstep_loop(fleet, cfg, stop, wake)
        else:
            await free_loop(fleet, cfg, stop, wall0)
    finally:
        wall = time.monotonic() - wall0
        if fleet.truth is not None:
            fleet.truth.close()
        if fleet.rerun is not None:
            fleet.rerun.close()
        for tr in transports:
            tr.close()
        remove_stop_handlers(loop)
    for i, (c, v) in enumerate(zip(fleet.codecs, fleet.vehicles)):
        counters = {**c.counters.as_dict(), **v.counters.as_dict(), **fleet.counters(i)}
        emit(f"stats sysid={i + 1} " + " ".join(f"{k}={val}" for k, val in counters.items()))
    pace = 1.0 if cfg.lockstep else cfg.speedup
    rtf = fleet.world.t_s / (wall * pace) if wall > 0 else math.nan
    tail = f" lockstep=1 held_s={held_s:.3f}" if cfg.lockstep else " lockstep=0"
    if cfg.truth_log is not None:
        write_summary(summary_path(cfg.truth_log), fleet.separation,
                      {"source": "simulator", "scenario": cfg.scenario.name, "seed": cfg.seed,
                       "sim_time_s": round(fleet.world.t_s, 3), "truth_duration_s": cfg.truth_duration_s})
    emit(f"done sim_time={fleet.world.t_s:.3f} wall_time={wall:.3f} rtf={rtf:.3f} "
         f"cpu_s={time.process_time():.3f} reason={reason}{tail} "
         f"min_separation_m={fleet.separation.minimum_m:.3f}")
    return 0


def _duration_reached(fleet: SimFleet, cfg: SimConfig) -> bool:
    return cfg.duration_s is not None and fleet.world.t_s >= cfg.duration_s - 1e-9


async def free_loop(fleet: Any, cfg: SimConfig, stop: asyncio.Event, wall0: float,
                    horizon: Callable[[float], float] | None = None) -> None:
    """The free-running clock: sim time = speedup x wall time since ``wall0``, whole ticks.

    ``fleet`` is a :class:`SimFleet` or a ``sim_vehicle.bridge`` fleet: ``world``, ``tick()``,
    ``prune_peers(now)``. ``horizon(now_wall)``, if given, is how far the world may run now
    (the bridge: as far as its autopilots' truth has come); while it holds the world back the
    loop looks again every :data:`_HORIZON_POLL_S` wall seconds.
    """
    next_prune = wall0 + 1.0
    dt = fleet.world.dt_phys
    while not stop.is_set():
        now = time.monotonic()
        target = (now - wall0) * cfg.speedup
        limit = target if horizon is None else min(target, horizon(now))
        n = 0
        while fleet.world.t_s + dt <= limit + 1e-9 and n < _MAX_TICKS_PER_SLICE:
            fleet.tick()
            n += 1
            if _duration_reached(fleet, cfg):
                stop.set()
                break
        if stop.is_set():
            break
        now = time.monotonic()
        if now >= next_prune:
            fleet.prune_peers(now)
            next_prune = now + 1.0
        delay = wall0 + (fleet.world.t_s + dt) / cfg.speedup - now
        if n == 0 and limit < target:  # held back by the horizon, not by the wall clock
            delay = max(delay, _HORIZON_POLL_S)
        try:
            await asyncio.wait_for(stop.wait(), timeout=max(0.0, delay)) if delay > 0.002 \
                else await asyncio.sleep(0)
        except TimeoutError:
            pass


async def _lockstep_loop(fleet: SimFleet, cfg: SimConfig, stop: asyncio.Event,
                         wake: asyncio.Event) -> float:
    """The released clock (see the module docstring); returns the wall seconds spent held."""
    dt = fleet.world.dt_phys
    now = time.monotonic()
    held, held_since, held_total = True, now, 0.0
    next_hb, next_notice = now + 1.0, now + HELD_NOTICE_S
    pace_wall, pace_ticks = now, fleet.ticks
    next_prune = now + 1.0
    while not stop.is_set():
        target = fleet.lockstep_target()
        now = time.monotonic()
        if now >= next_prune:
            fleet.prune_peers(now)
            next_prune = now + 1.0
        if fleet.ticks < target:
            if held:  # released: the pace cap counts from now
                held = False
                held_total += now - held_since
                pace_wall, pace_ticks = now, fleet.ticks
            limit = target
            if cfg.speedup > 0:
                limit = min(limit, pace_ticks + int((now - pace_wall) * cfg.speedup / dt + 1e-6))
            n = 0
            while fleet.ticks < limit and n < _MAX_TICKS_PER_SLICE:
                fleet.tick()
                n += 1
                if _duration_reached(fleet, cfg):
                    stop.set()
                    break
                limit = min(limit, fleet.lockstep_target())  # an outage may start mid-span
            if stop.is_set():
                break
            if n == 0:  # pace-capped: sleep until the next tick is due
                delay = pace_wall + (fleet.ticks + 1 - pace_ticks) * dt / cfg.speedup - time.monotonic()
                try:
                    await asyncio.wait_for(stop.wait(), timeout=max(0.0, delay))
                except TimeoutError:
                    pass
            else:
                await asyncio.sleep(0)  # let the socket handlers run
            continue
        if not held:
            held, held_since = True, now
            next_hb, next_notice = now + 1.0, now + HELD_NOTICE_S
        if now >= next_hb or now >= next_notice:
            notice = now >= next_notice
            fleet.send_held(notice)
            next_hb = now + 1.0
            if notice:
                next_notice = now + HELD_NOTICE_S
        wake.clear()
        try:
            await asyncio.wait_for(wake.wait(), timeout=max(0.0, min(next_hb, next_notice, next_prune) - now))
        except TimeoutError:
            pass
    if held:
        held_total += time.monotonic() - held_since
    return held_total
