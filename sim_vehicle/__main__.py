"""``sim-vehicle`` / ``python -m sim_vehicle``: a fleet of simulated ArduPlane-like UAVs over MAVLink UDP.

Usage::

    sim-vehicle --scenario urban1|PATH [--count N] [--base-port 14560] [--bind 127.0.0.1]
                [--speedup S] [--seed K] [--out udp:HOST:PORT ...] [--signing-key KEY]
                [--truth-log PATH] [--truth-duration S] [--duration S] [--param NAME=VALUE ...]
                [--link-outage SYSID:T_START:T_END ...] [--nav-rate-hz HZ] [--peer-timeout S]
                [--roll-lag S] [--lockstep] [--link SYSIDS:key=value,... ...]
                [--legacy-camera-report on|off] [--log-level LEVEL]
    sim-vehicle --autopilot URL [--autopilot URL ...] [--autopilot-timeout S] [...]

With ``--autopilot`` (``sim_vehicle.bridge``) no vehicle is simulated: the world and each UAV's
camera run around the external autopilots, whose frames are routed to the same UDP ports.

Vehicle i (0-based) is system id i+1 on UDP port base-port + 10*i. Connect with pymavlink
``udpout:127.0.0.1:14560``, MAVProxy ``--master=udpout:127.0.0.1:14560``, or receive the
pushed stream with ``--out udp:127.0.0.1:14550`` (QGroundControl's default port). See
``sim_vehicle.app`` for the stdout line format.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from pathlib import Path

from protocol.endpoints import Endpoint, parse_endpoint
from protocol.mavlink_codec import signing_key
from protocol.udp_url import parse_udp_url
from sim_vehicle.app import run
from sim_vehicle.config import TARGET_STARTS, SimConfig
from sim_vehicle.impairments import LinkOutage, LinkSpecError, parse_link_outage, parse_link_spec
from sim_vehicle.scenario import ScenarioError, load_scenario
from uavworld.map import BUILTIN_SCENARIOS

__all__ = ["build_parser", "main", "parse_args"]


def _udp_address(text: str) -> tuple[str, int]:
    try:
        return parse_udp_url(text, bare_ok=True)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _endpoint(text: str) -> Endpoint:
    try:
        return parse_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _link_outage(text: str) -> LinkOutage:
    try:
        return parse_link_outage(text)
    except LinkSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        return name.strip().upper(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}") from None


#: --help text (plain text: argparse prints it as it is).
DESCRIPTION = "A fleet of simulated ArduPlane-like UAVs, one MAVLink endpoint (UDP) per vehicle."
EPILOG = """\
Vehicle i (0-based) is system id i+1 on UDP port base-port + 10*i. Connect with pymavlink
udpout:127.0.0.1:14560, MAVProxy --master=udpout:127.0.0.1:14560, or receive the pushed
stream with --out udp:127.0.0.1:14550 (QGroundControl's default port).

Standard output: one "vehicle N sysid=N udp:HOST:PORT" line per vehicle, then "ready ...
lockstep=0|1"; at exit one "stats sysid=N ..." line per vehicle (with the link_* impairment
counters) and "done ... lockstep=0|1" (lockstep: also held_s, wall seconds held).
Errors go to standard error. Exit status: 0 clean stop, 2 bad arguments or scenario, 1 a port cannot be bound.

--lockstep: the clock starts held at t = 0 and runs only as far as the ground station
releases it (COMMAND_LONG MAV_CMD_USER_1, see protocol/lockstep.py; gcs-planner --lockstep);
--speedup S then caps the pace (0: as fast as possible; the SIM_SPEEDUP parameter reads 1).
While held it sends HEARTBEAT at 1 Hz of wall time and a "lockstep: sim clock held" STATUSTEXT.

--link SYSIDS:key=value,... impairs the radio links of the vehicles named (all, or a comma
list of system ids) in sim time, seeded by --seed: loss (probability), burst (mean loss-burst
length, frames), delay and jitter (seconds), dup and reorder (probabilities). E.g.
--link all:loss=0.1,delay=0.05 --link 2:loss=0.3,burst=4 (later specs override earlier ones
for the vehicles they name).

--autopilot URL (repeatable, one per UAV; tcp:HOST:PORT, udpin:HOST:PORT or udp:HOST:PORT, e.g.
ArduPilot SITL's SERIAL1 tcp:127.0.0.1:5762): simulate no vehicle; run the world, the truth log
and each UAV's camera (component 100 of the autopilot's system) around these autopilots, and
route frames between each one and the ground stations on UDP base-port + 10*i. Give the
autopilots' own --speedup. See docs/simulator.md, "External autopilots"."""


def build_parser() -> argparse.ArgumentParser:
    """The ``sim-vehicle`` argument parser (its ``--help`` is the CLI reference of ``docs/simulator.md``)."""
    p = argparse.ArgumentParser(prog="sim-vehicle", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="urban1", help=f"built-in name ({', '.join(BUILTIN_SCENARIOS)}) or TOML path")
    p.add_argument("--count", type=int, default=None, help="number of UAVs (default: the scenario's)")
    p.add_argument("--base-port", type=int, default=14560, help="UDP port of sysid 1; +10 per vehicle")
    p.add_argument("--bind", default="127.0.0.1", help="local address to bind (default 127.0.0.1)")
    p.add_argument("--speedup", type=float, default=1.0, help="sim clock / wall clock (default 1)")
    p.add_argument("--seed", type=int, default=0, help="world seed (target route, detection noise)")
    p.add_argument("--out", type=_udp_address, action="append", default=[], metavar="udp:HOST:PORT",
                   help="also push every vehicle's stream to this address (repeatable)")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: passphrase (key = SHA-256) or 64 hex characters")
    p.add_argument("--truth-log", type=Path, default=None, metavar="PATH",
                   help="CSV truth log: one row per sample time, t = Ts, 2 Ts, ... (Ts = the scenario's "
                        "sample time)")
    p.add_argument("--truth-duration", type=float, default=None, metavar="S",
                   help="truth log rows up to t = S only (default: the whole run)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds of sim time (default: run until SIGINT/SIGTERM)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="start-up parameter value for every vehicle (repeatable)")
    p.add_argument("--link-outage", type=_link_outage, action="append", default=[], metavar="SYSID:T0:T1",
                   help="vehicle SYSID's link is silent (no rx, no tx) during sim time [T0, T1)")
    p.add_argument("--nav-rate-hz", type=float, default=10.0, help="guidance rate (default 10)")
    p.add_argument("--peer-timeout", type=float, default=0.0, metavar="S",
                   help="forget a peer after S wall seconds without a valid frame (default 0: never)")
    p.add_argument("--rerun", nargs="+", default=[], metavar="SINK",
                   help="log the ground truth to Rerun: spawn, connect[=URL], save=PATH.rrd, serve")
    p.add_argument("--rerun-recording-id", default=None, metavar="ID",
                   help="Rerun recording id shared with the ground station (one recording per run)")
    p.add_argument("--roll-lag", type=float, default=0.0, metavar="S",
                   help="hidden roll lag: a further first-order stage of S seconds before the roll "
                        "loop, not reported in the parameters (model mismatch; default 0)")
    p.add_argument("--lockstep", action="store_true",
                   help="hold the clock until the ground station releases it (gcs-planner --lockstep)")
    p.add_argument("--link", action="append", default=[], metavar="SYSIDS:key=value,...",
                   help="impair these vehicles' links: loss, burst, delay, jitter, dup, reorder "
                        "(repeatable; e.g. all:loss=0.1,delay=0.05)")
    p.add_argument("--legacy-camera-report", choices=("on", "off"), default="off",
                   help="the autopilot (component 1) also sends the camera's "
                        "CAMERA_TRACKING_GEO_STATUS besides the camera component (100), for ground "
                        "stations older than the camera component (default off)")
    p.add_argument("--autopilot", type=_endpoint, action="append", default=[], metavar="URL",
                   help="run the world and the camera around this external autopilot instead of simulating "
                        "a vehicle (repeatable, one per UAV): tcp:HOST:PORT (e.g. ArduPilot SITL's SERIAL1 "
                        "tcp:127.0.0.1:5762), udpin:HOST:PORT or udp:HOST:PORT")
    p.add_argument("--autopilot-timeout", type=float, default=60.0, metavar="S",
                   help="wall seconds to wait for every autopilot's first HEARTBEAT (default 60)")
    p.add_argument("--target-start", choices=TARGET_STARTS, default="ready",
                   help="with --autopilot: 'ready' (default) the target drives from the world's start; "
                        "'engaged' it stands at its start until a ground station has sent every vehicle "
                        "an attitude setpoint (the hand-over done, as cotrack's own vehicles are at t = 0)")
    p.add_argument("--log-level", default="WARNING", help="logging level on stderr")
    return p


def parse_args(argv: list[str] | None = None) -> SimConfig:
    """Parse the command line into a :class:`SimConfig` (exits with status 2 on errors)."""
    parser = build_parser()
    a = parser.parse_args(argv)
    logging.basicConfig(level=getattr(logging, str(a.log_level).upper(), logging.WARNING),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        scenario = load_scenario(a.scenario)
    except ScenarioError as exc:
        parser.exit(2, f"sim-vehicle: {exc}\n")
    links = []
    for text in a.link:
        try:
            links.append(parse_link_spec(text))
        except LinkSpecError as exc:
            msg = str(exc) if str(exc).startswith("--link") else f"--link {text!r}: {exc}"
            parser.exit(2, f"sim-vehicle: error: {msg}\n")
    try:
        key = signing_key(a.signing_key) if a.signing_key is not None else None
        cfg = SimConfig(
            scenario=scenario, count=a.count if a.count is not None else len(a.autopilot) or scenario.n_uavs,
            base_port=a.base_port, bind=a.bind, speedup=a.speedup, seed=a.seed, outs=tuple(a.out),
            signing_key=key, truth_log=a.truth_log, duration_s=a.duration,
            link_outages=tuple(a.link_outage), rerun_sinks=tuple(a.rerun),
            rerun_recording_id=a.rerun_recording_id, params=dict(a.param), nav_rate_hz=a.nav_rate_hz,
            peer_timeout_s=a.peer_timeout, roll_lag_s=a.roll_lag, truth_duration_s=a.truth_duration,
            lockstep=a.lockstep, links=tuple(links), legacy_camera_report=a.legacy_camera_report == "on",
            autopilots=tuple(a.autopilot), autopilot_timeout_s=a.autopilot_timeout, target_start=a.target_start,
        )
    except LinkSpecError as exc:  # e.g. a vehicle the fleet does not have
        parser.exit(2, f"sim-vehicle: error: {exc}\n")
    except ValueError as exc:
        parser.exit(2, f"sim-vehicle: {exc}\n")
    return cfg


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sim-vehicle``; returns the exit status."""
    cfg = parse_args(argv)

    def emit(line: str) -> None:
        print(line, flush=True)

    try:
        if cfg.autopilots:
            from sim_vehicle.bridge.app import run_bridge

            return asyncio.run(run_bridge(cfg, emit=emit))
        return asyncio.run(run(cfg, emit=emit))
    except ValueError as exc:  # e.g. a bad --param value, found while building the fleet
        print(f"sim-vehicle: {exc}", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:  # pragma: no cover - signal handlers normally catch it
        return 0


if __name__ == "__main__":
    sys.exit(main())
