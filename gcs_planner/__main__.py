"""``gcs-planner`` / ``python -m gcs_planner``: the live ground station, and ``gcs-planner demo``.

Usage::

    gcs-planner --scenario urban1|PATH [--fleet N --base-port 14560 | --vehicles URL,URL,...]
        [--method cro|ga|pso|cmaes|lgvf] [--duration S] [--rerun SINK ...] [--mqtt mqtt://HOST:PORT]
        [--out udp:HOST:PORT] [--signing-key KEY] [--summary PATH.json] [--tlog PATH] [--seed K]
        [--lockstep [--ack-timeout S]]   # pace a sim-vehicle --lockstep: deterministic runs
        [--cue X,Y[,R]]                  # an operator's cue: the target within R m of (X, Y)
        [--set KEY=VALUE ...]            # planner settings, e.g. horizon_steps=8
    gcs-planner demo [...]     # the quick start: simulator + planner, see tools.demo

``--duration S`` counts from the first decision (the run ends at its sim time + S), not from
the vehicles' boot. SIGINT and SIGTERM stop the run with its summary (also when started in
the background, where the shell ignores SIGINT). Exit status: 0 done, 2 bad arguments or a
lockstep mismatch (``--lockstep`` facing a simulator not in lockstep, or a held lockstep
simulator facing a ground station without it), 3 no vehicle ever answered within
``--idle-exit`` seconds, 130 interrupted before the run. A ``--cue`` outside the map, in a
building or malformed is refused with exit status 2 (:mod:`gcs_planner.cue`), and so is a
``--set`` key the planner's config does not have (checked in the planner's worker, which
imports the planners: :mod:`gcs_planner.planning.config_overrides`).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
from typing import TYPE_CHECKING

from gcs_planner.planner_worker import process_start_mono
from gcs_planner.planning.methods import METHODS
from uavworld.map import BUILTIN_SCENARIOS

if TYPE_CHECKING:
    from gcs_planner.app import AppConfig, GroundStation
    from uavworld.map import CityMap

__all__ = ["build_parser", "main"]

#: The process's start on the monotonic clock (the summary's ``startup_wall_s`` counts from here).
PROCESS_START_MONO = process_start_mono()

# This module is kept light at import: a spawned planner worker imports it again (as the main
# module of its process) before it runs anything, and the ground station starts that worker
# first, so everything heavy is imported inside the functions that use it.


def build_parser() -> argparse.ArgumentParser:
    """The ``gcs-planner`` argument parser (flags, defaults and help, as the README documents them)."""
    p = argparse.ArgumentParser(
        prog="gcs-planner",
        description="cotrack ground station: plans the fleet's roll commands (RHC) and flies "
                    "them over MAVLink. 'gcs-planner demo' runs the quick start.")
    p.add_argument("--scenario", required=True, help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or a scenario TOML path")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fleet", type=int, default=3,
                   help="N vehicles at udp:HOST:BASE+10*i (default 3)")
    g.add_argument("--vehicles", default=None, help="comma-separated vehicle addresses: tcp:HOST:PORT (ArduPilot SITL serial port), "
                        "udpin:HOST:PORT (the vehicle sends first), udp:HOST:PORT (we send first)")
    p.add_argument("--base-port", type=int, default=14560, help="port of vehicle 0 with --fleet (default 14560)")
    p.add_argument("--host", default="127.0.0.1", help="vehicle host with --fleet (default 127.0.0.1)")
    p.add_argument("--method", default="cro", choices=METHODS, help="planner (default cro)")
    p.add_argument("--duration", type=float, default=None,
                   help="sim seconds to fly, counted from the first decision (the run ends at the sim "
                        "time of the first decision + S; default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    p.add_argument("--sim-seed", type=int, default=None, help="the simulator's seed (recorded in the summary)")
    p.add_argument("--rerun", nargs="+", default=[], metavar="SINK",
                   help="Rerun sinks: spawn, connect[=URL], save=PATH.rrd, serve (combinable)")
    p.add_argument("--recording-id", default=None, help="Rerun recording id shared with the simulator")
    p.add_argument("--mqtt", default=None, metavar="mqtt://HOST:PORT", help="MQTT broker to bridge to")
    p.add_argument("--fleet-id", default="cotrack", help="fleet name in the MQTT topic tree")
    p.add_argument("--out", action="append", default=[], metavar="udp:HOST:PORT",
                   help="route the whole fleet to a tool listening there (repeatable)")
    p.add_argument("--signing-key", default=None, help="MAVLink 2 signing passphrase or 64-hex key")
    p.add_argument("--summary", default=None, metavar="PATH.json", help="write the run summary here at exit")
    p.add_argument("--tlog", default=None, metavar="PATH", help="telemetry log of every frame sent and received")
    p.add_argument("--max-evals", type=int, default=None, help="cost evaluations per decision (planner budget)")
    p.add_argument("--solve-guard", type=float, default=None,
                   help="wall seconds per decision (default 0.6 * sample time / speed-up)")
    p.add_argument("--idle-exit", type=float, default=10.0,
                   help="exit when no vehicle was heard for this many wall seconds (default 10); "
                        "exit status 3 when none ever answered (counted from the planner being warm)")
    p.add_argument("--planner-executor", choices=("process", "thread"), default="process",
                   help="where decisions run: a worker process (default) or a worker thread")
    p.add_argument("--timeout", type=float, default=None,
                   help="stop after this many wall seconds whatever happens (default: none)")
    p.add_argument("--lost-forget", type=float, default=60.0, metavar="S",
                   help="keep a lost vehicle as a predicted obstacle for S s of sim time after it was "
                        "last heard (0: never; default 60)")
    p.add_argument("--lockstep", action="store_true",
                   help="pace the simulator (sim-vehicle --lockstep): decide every sample time of sim "
                        "time after the vehicles acknowledged it, deterministic at any speed-up")
    p.add_argument("--ack-timeout", type=float, default=10.0, metavar="S",
                   help="lockstep: wall seconds to wait for a vehicle's acknowledgement before "
                        "going on without it for that step (default 10)")
    p.add_argument("--no-roll-id", action="store_true",
                   help="fly the advertised roll model (no online identification of each vehicle's roll "
                        "response, no measured separation margin)")
    p.add_argument("--cue", default=None, metavar="X,Y[,R]",
                   help="an operator's cue: the target is within R m (default 150) of X m east, Y m north of "
                        "the map origin; the search starts from it (refused: exit 2)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a planner setting, repeatable: e.g. horizon_steps=8, cost.w_ac=50, cro.c1=0.3, "
                        "search.prior=fleet (docs/ground-station.md; an unknown key: exit 2)")
    p.add_argument("--log-level", default="INFO", help="logging level (default INFO)")
    return p


def vehicle_urls(args: argparse.Namespace) -> tuple[str, ...]:
    """The vehicles' addresses of ``--vehicles`` / ``--fleet`` (and ``--out`` checked).

    Raises:
        ValueError: a bad address or count.
    """
    from gcs_planner.link.router import Router
    from protocol.endpoints import parse_endpoint

    if args.vehicles:
        urls = tuple(u.strip() for u in args.vehicles.split(",") if u.strip())
        if not urls:
            raise ValueError("--vehicles names no vehicle")
    else:
        n = args.fleet
        if n < 1:
            raise ValueError(f"--fleet must be >= 1, got {n}")
        urls = tuple(f"udp:{args.host}:{args.base_port + 10 * i}" for i in range(n))
    urls = tuple(parse_endpoint(u).url for u in urls)  # fail early with a clear message
    for u in args.out:
        Router(u, lambda target: [])  # validates: --out is udp:HOST:PORT
    return urls


def check_cue_arg(text: str | None, scenario: CityMap) -> None:
    """``--cue X,Y[,R]`` checked against the map (:class:`gcs_planner.cue.CueDesk`).

    Raises:
        ValueError: malformed, not finite, outside the map or in a building (the reason).
    """
    if text is None:
        return
    from gcs_planner.cue import CueDesk, parse_cue_arg
    from protocol.frames import GeoOrigin

    x, y, r = parse_cue_arg(text)
    o = scenario.origin
    try:
        CueDesk(scenario, GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m)).check(x, y, r, "--cue")
    except ValueError as exc:
        raise ValueError(f"--cue {text}: {exc}") from None


def config_from_args(args: argparse.Namespace) -> AppConfig:
    """The :class:`~gcs_planner.app.AppConfig` of the parsed command line.

    Raises:
        ValueError: a bad address or count.
    """
    from gcs_planner.app import AppConfig
    from gcs_planner.cue import parse_cue_arg
    from gcs_planner.fleet.obstacles import ObstacleConfig
    from gcs_planner.planning.config_overrides import parse_set_args

    urls = vehicle_urls(args)
    cue = None if args.cue is None else parse_cue_arg(args.cue)
    return AppConfig(
        scenario=args.scenario, vehicles=urls, method=args.method, duration_s=args.duration,
        seed=args.seed, sim_seed=args.sim_seed, out=tuple(args.out), signing_key=args.signing_key,
        summary_path=args.summary, tlog_path=args.tlog, rerun_sinks=tuple(args.rerun),
        recording_id=args.recording_id, mqtt_url=args.mqtt, fleet_id=args.fleet_id,
        max_evals=args.max_evals, solve_guard_s=args.solve_guard, idle_exit_s=args.idle_exit,
        timeout_s=args.timeout, planner_executor=args.planner_executor,
        obstacles=ObstacleConfig(lost_obstacles=args.lost_forget > 0, lost_forget_s=max(0.0, args.lost_forget)),
        lockstep=args.lockstep, ack_timeout_s=args.ack_timeout, roll_id=not args.no_roll_id, cue=cue,
        overrides=parse_set_args(args.set),
    )


async def _amain(gs: GroundStation) -> None:
    import asyncio

    task = asyncio.current_task()
    assert task is not None
    loop = asyncio.get_running_loop()
    # SIGINT too: a ground station started in the background (``&``: the shell ignores
    # SIGINT for it) must stop on SIGINT like the simulator does, with its summary.
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    await gs.run()


def main(argv: list[str] | None = None) -> int:
    """Run ``gcs-planner`` with ``argv`` (default ``sys.argv[1:]``); the exit status (see the module doc)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "demo":
        # The demo launcher starts the simulator too, so it is not part of the ground station
        # (gcs_planner imports no simulator code): hand over to it as a separate program.
        os.execv(sys.executable, [sys.executable, "-m", "tools.demo", *argv[1:]])
    args = build_parser().parse_args(argv)
    # Ctrl-C before the event loop runs (loading, warm-up) stops quietly, even when the
    # shell started us with SIGINT ignored.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return _main(args)
    except KeyboardInterrupt:
        print("gcs-planner: interrupted", file=sys.stderr, flush=True)
        return 130


def _main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, str(args.log_level).upper(), logging.INFO),
                        format="%(asctime)s %(levelname).1s %(name)s: %(message)s")
    # The planner worker first, so that its imports and warm-up (compiled kernels, the run's
    # planner and its map tables) run while this process loads the map, imports the rest and
    # brings the links up.
    from gcs_planner.planner_worker import PlannerWorker
    from gcs_planner.planning.config_overrides import parse_set_args

    host = PlannerWorker(args.planner_executor)
    host.preload()
    from uavworld.map import MapError, load_map

    try:
        scenario = load_map(args.scenario)
        vehicle_urls(args)
        check_cue_arg(args.cue, scenario)
        overrides = parse_set_args(args.set)
        bad = host.check_config(args.method, scenario, args.max_evals, overrides) if overrides else ""
        if bad:
            raise ValueError(f"--set: {bad}")
    except (MapError, ValueError) as exc:
        print(f"gcs-planner: error: {exc}", file=sys.stderr)
        host.shutdown()
        return 2
    host.start_warm_up(args.method, scenario, args.seed, args.max_evals, overrides)
    submitted = time.monotonic()
    from gcs_planner.adapters.observers import attach_observers
    from gcs_planner.app import GroundStation
    from gcs_planner.summary import format_summary

    cfg = config_from_args(args)  # checked above
    gs = GroundStation(cfg, scenario, host=host, started_mono=PROCESS_START_MONO)
    gs.startup_marks.update(warm_up_submitted=submitted, station_built=time.monotonic())
    gs.decision_loop.on_warm = lambda s: print(f"gcs-planner: planner ready (warm-up {s:.1f} s)", flush=True)
    try:
        for line in attach_observers(gs):
            print(f"gcs-planner: {line}", flush=True)
    except Exception as exc:  # noqa: BLE001 - e.g. a bad --rerun sink: say so and stop
        print(f"gcs-planner: error: {exc}", file=sys.stderr)
        host.shutdown()
        return 2
    print(f"gcs-planner: {cfg.method} on {scenario.name}, vehicles {', '.join(cfg.vehicles)} "
          f"(planner warming up in its {host.kind} worker)", flush=True)
    import asyncio

    try:
        asyncio.run(_amain(gs))
    except (KeyboardInterrupt, asyncio.CancelledError):
        pass
    if gs.summary is not None:
        print(format_summary(gs.summary), flush=True)
    if gs.error is not None:
        print(f"gcs-planner: error: {gs.error}", file=sys.stderr, flush=True)
        return 2
    if gs.never_heard:
        print(f"gcs-planner: error: {gs.exit_reason}", file=sys.stderr, flush=True)
        return 3
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
