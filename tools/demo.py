"""The quick start: ``gcs-planner demo`` (also ``python -m tools.demo``).

Starts the ground station and the simulator as two separate processes talking MAVLink over
loopback UDP, runs the scenario (default ``urban1``, 3 UAVs, CRO, the full 100 s of sim
time at speed-up 4, i.e. 25 s of flight and about 33 s of wall time in all once numba's
caches are warm), records to Rerun, and prints the
summary. No broker is needed.

Run directory (default ``runs/<scenario>-<method>-seed<K>-<UTC time>/``)::

    map.toml        the map sections of the scenario: all the ground station is given
    summary.json    the ground station's --summary
    truth.csv       the simulator's --truth-log: ground truth, one row per sample time from
                    t = Ts to t = duration (100 rows for the 100 s scenario at Ts = 1 s)
    run.tlog        every MAVLink frame the ground station sent and received
    run.rrd         one Rerun recording: planner side + simulator truth (merged parts)
    demo.json       the printed figures, how the run ended (status, stopped_by, failure)
    planner.log, sim.log   the two processes' output

With ``--autopilot arduplane`` also ``arduplane.parm`` (the parameter overlay),
``arduplane-sysid<K>.log`` (each SITL instance's output) and ``sitl.json`` (instances, ports,
homes, loiter points, take-off times); see :mod:`tools.demo_arduplane`.

Rerun: a native viewer is spawned when there is a display (``DISPLAY`` or
``WAYLAND_DISPLAY``) unless ``--no-viewer``; the ``.rrd`` file is always written. Both
processes log into one recording id; each saves its part and the parts are merged into
``run.rrd`` at the end (see :mod:`protocol.rerun_sinks`).

Seeds follow ``tools.experiment``: for ``--seed K`` the simulator's world seed is the first
child of ``SeedSequence(K)`` and the planner's generator the second, so a demo run sees the
same world (target route, detection noise) as the in-process experiment with the same seed.

Lockstep (``--lockstep``): both processes get ``--lockstep``, so the ground station paces the
simulator's clock (``protocol.lockstep``): the same seed then gives the same run whatever the
speed-up and the machine load, and ``--speedup 0`` (allowed only with ``--lockstep``) runs as
fast as the planner decides. ``--link SYSIDS:key=value,...`` (repeatable) is passed to the
simulator: seeded loss, bursts, delay, jitter, duplicates, reordering on the vehicles' links
(``sim_vehicle.impairments``).

ArduPlane (``--autopilot arduplane [--arduplane PATH]``; the binary from ``--arduplane``, else
``$ARDUPLANE``, else ``arduplane`` on the PATH): one ArduPlane SITL instance per UAV on free
instance numbers (:mod:`tools.ardupilot`), with the scenario's vehicle parameters, wind and
homes, taken off and handed over loitering in GUIDED at the start points; then the simulator
as their world and camera (``sim-vehicle --autopilot tcp:127.0.0.1:<SERIAL1 port>``, one per
UAV) and the ground station on the simulator's per-UAV UDP endpoints as usual. The target
stands at its start until the ground station has sent every vehicle its first setpoint
(``sim-vehicle --target-start engaged``; ``--target-start ready`` lets it drive from the
simulator's start instead): the hand-over then ends where cotrack's own vehicles begin, in
straight flight under the ground station at t = 0, and the ground station's bring-up through the
autopilots (about 2 s of wall time, 8 s of sim time at speed-up 4) does not run against the
target's clock. ``--speedup`` is
ArduPilot's own, free-running: ``--lockstep`` (and ``--roll-lag``, a property of cotrack's own
vehicle) are refused with it.

Arguments are checked before anything starts (the method against the ground station's list,
the scenario file, counts, speed-up, durations, ports, link outages, link specs, the ArduPlane
binary): a bad one gives one line on standard error and exit status 2, and no run directory.

The launcher owns what it starts (:mod:`tools.processes`): each child runs in its own session
(a terminal's Ctrl-C reaches the launcher only) with ``PR_SET_PDEATHSIG`` (it dies with a
SIGKILLed launcher); SIGINT, SIGTERM and SIGHUP have explicit handlers (so ``kill -INT`` works on
a demo started with ``&``, where the shell ignores SIGINT). On one of them, at any point, the
launcher forwards it to the ground station, then the simulator (bounded waits, then SIGKILL of
the process group), stops the SITL instances, prints the summary once, merges ``run.rrd``,
writes ``demo.json`` and exits 0. Exit status: 0 the run ended or a signal stopped it; 1 a
failure of something it started (a process that did not start, the ground station ending
with an error, an ArduPlane instance or take-off failing); 2 bad arguments.

The visible time is reported twice: by the ground station (sample intervals with at least one
camera fix received) and by the simulator's truth log (``Ts x`` rows with ``visible = 1``,
the ``tools.experiment`` convention), with the minimum true separation from the same log.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from sim_vehicle.config import TARGET_STARTS
from sim_vehicle.separation import SeparationMonitor
from tools.ports import free_udp_block
from tools.processes import OwnedChild, StopSignals
from uavworld.map import map_to_toml
from uavworld.seeding import world_seed_for

__all__ = ["EXIT_DONE", "EXIT_FAILED", "EXIT_USAGE", "DemoArgumentError", "DemoPlan", "build_commands",
           "build_parser", "main", "truth_metrics", "validate"]

#: The run ended, or SIGINT/SIGTERM/SIGHUP stopped it (everything stopped, results written).
EXIT_DONE = 0
#: Something the demo started failed (everything else stopped, results written as far as they go).
EXIT_FAILED = 1
#: Bad arguments or no ArduPlane binary: nothing started or written.
EXIT_USAGE = 2
#: Wall seconds the demo's ground station waits for a silent fleet (``gcs-planner --idle-exit``).
GCS_IDLE_EXIT_S = 60.0


def truth_metrics(path: str | Path, sample_time_s: float, duration_s: float,
                  start_s: float = 0.0) -> dict[str, Any]:
    """Visible time and true separations from a ``--truth-log`` CSV.

    Counts the rows with ``start_s < t <= start_s + duration_s`` (the simulator's own clock
    starts at 0; ArduPlane's counts from its boot, and the run from the first decision).
    ``min_sep_m`` is the smallest distance at the rows; ``min_sep_between_rows_m`` the closest
    approach with each UAV moving on a straight line between consecutive rows
    (:class:`sim_vehicle.separation.SeparationMonitor`), which sees a pair crossing between
    two rows. The simulator's ``<truth log>.summary.json`` has it at the physics rate, but over
    the whole world log (an ArduPlane fleet's also after the ground station let it go).
    """
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            try:
                if start_s < float(row["t"]) <= start_s + duration_s + 1e-6:
                    rows.append(row)
            except (KeyError, ValueError):
                continue
    if not rows:
        return {"rows": 0, "visible_s": 0.0, "min_sep_m": None, "min_sep_between_rows_m": None, "max_sep_m": None}
    n = sum(1 for k in rows[0] if k.startswith("uav") and k.endswith("_x"))
    seps: list[float] = []
    closest = SeparationMonitor(list(range(1, n + 1)))
    for row in rows:
        pos = [(float(row[f"uav{i}_x"]), float(row[f"uav{i}_y"]), float(row[f"uav{i}_z"])) for i in range(1, n + 1)]
        d = [math.dist(a, b) for i, a in enumerate(pos) for b in pos[i + 1:]]
        if d:
            seps.append(min(d))
        closest.update(float(row["t"]), np.array(pos, dtype=np.float64).reshape(n, 3))
    between = closest.minimum_m
    return {
        "rows": len(rows),
        "visible_s": sample_time_s * sum(int(r["visible"]) for r in rows),
        "min_sep_m": min(seps) if seps else None,
        "min_sep_between_rows_m": between if math.isfinite(between) else None,
        "max_sep_m": max(seps) if seps else None,
    }


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error on stderr (exit 2), no usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


DESCRIPTION = ("The cotrack quick start: the ground station and the simulator as two processes "
               "talking MAVLink over loopback UDP, a Rerun recording and the summary.")


#: ``--autopilot``: cotrack's own simulated vehicles, or ArduPlane SITL.
AUTOPILOTS = ("cotrack", "arduplane")


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``gcs-planner demo`` (one-line errors, exit status 2)."""
    p = _Parser(prog="gcs-planner demo", description=DESCRIPTION)
    p.add_argument("--scenario", default="urban1", help="built-in name or scenario TOML (default urban1)")
    p.add_argument("--count", type=int, default=None, help="UAVs, >= 1 (default: the scenario's, 3)")
    p.add_argument("--method", default="cro", help="planner: " + ", ".join(_methods()) + " (default cro)")
    p.add_argument("--speedup", type=float, default=4.0,
                   help="sim speed-up, > 0 (default 4: the 100 s scenario in ~25 s; 1 to watch in real "
                        "time); with --lockstep a pace cap, 0 = as fast as possible")
    p.add_argument("--seed", type=int, default=0, help="run seed, >= 0, as tools.experiment (default 0)")
    p.add_argument("--duration", type=float, default=None, help="sim seconds, > 0 (default: the scenario's)")
    p.add_argument("--base-port", type=int, default=14560, help="first vehicle port (a free block is picked)")
    p.add_argument("--run-dir", default=None, help="output directory (default runs/<name>-<time>)")
    p.add_argument("--no-viewer", action="store_true", help="never spawn a Rerun viewer")
    p.add_argument("--no-rerun", action="store_true", help="no Rerun recording at all")
    p.add_argument("--max-evals", type=int, default=None, help="planner budget per decision, >= 1")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="pass to the ground station: a planner setting (gcs-planner --set), repeatable")
    p.add_argument("--planner-executor", choices=("process", "thread"), default="process",
                   help="where the ground station runs its decisions (default: a worker process)")
    p.add_argument("--link-outage", action="append", default=[], metavar="SYSID:T0:T1",
                   help="pass to the simulator: silence one vehicle's link for a while (repeatable)")
    p.add_argument("--roll-lag", type=float, default=0.0, metavar="S",
                   help="pass to the simulator: hidden roll lag of S seconds the vehicles do not "
                        "report (model mismatch for the planner; default 0)")
    p.add_argument("--lockstep", action="store_true",
                   help="the ground station paces the simulator's clock (both get --lockstep): "
                        "deterministic at any speed-up")
    p.add_argument("--link", action="append", default=[], metavar="SYSIDS:key=value,...",
                   help="pass to the simulator: impair these vehicles' links (loss, burst, delay, "
                        "jitter, dup, reorder; repeatable), e.g. all:loss=0.1,delay=0.05")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="cotrack",
                   help="who flies the UAVs: cotrack's simulated vehicles (default), or one ArduPlane "
                        "SITL instance each, with the simulator as their world and camera")
    p.add_argument("--arduplane", default=None, metavar="PATH",
                   help="with --autopilot arduplane: the arduplane binary (default $ARDUPLANE, then "
                        "'arduplane' on the PATH)")
    p.add_argument("--arduplane-defaults", default=None, metavar="PATH",
                   help="with --autopilot arduplane: its default parameter file (default plane.parm "
                        "next to it or in its ArduPilot tree)")
    p.add_argument("--target-start", choices=TARGET_STARTS, default="engaged",
                   help="with --autopilot arduplane: the target stands at its start until the ground station "
                        "has sent every vehicle a setpoint (engaged, default), or drives from the simulator's "
                        "start (ready)")
    return p


def _methods() -> tuple[str, ...]:
    """The planners the ground station's CLI accepts (the list its ``--method`` choices are, so the two never disagree)."""
    from gcs_planner.planning.methods import METHODS

    return tuple(METHODS)


class DemoArgumentError(ValueError):
    """A demo argument that cannot work; the message says which and why."""


@dataclass(frozen=True)
class DemoPlan:
    """The validated run: the scenario, fleet size and sim duration everything else follows from."""

    scenario: Any  # sim_vehicle.scenario.Scenario
    count: int
    duration_s: float
    arduplane: Any = None  # tools.ardupilot.launch.LaunchPlan with --autopilot arduplane


def validate(args: argparse.Namespace) -> DemoPlan:
    """Check every argument before anything is started or written.

    Raises:
        DemoArgumentError: naming the option and what is wrong with it.
    """
    from sim_vehicle.impairments import (
        LinkSpecError,
        check_link_specs,
        parse_link_outage,
        parse_link_spec,
    )
    from sim_vehicle.scenario import ScenarioError, load_scenario

    methods = _methods()
    if args.method not in methods:
        raise DemoArgumentError(f"--method must be one of {', '.join(methods)}, got {args.method!r}")
    if not (math.isfinite(args.speedup) and (args.speedup > 0 or args.lockstep and args.speedup == 0)):
        raise DemoArgumentError(f"--speedup must be a positive number (0, as fast as possible, only "
                                f"with --lockstep), got {args.speedup:g}")
    if args.seed < 0:
        raise DemoArgumentError(f"--seed must be >= 0, got {args.seed}")
    if args.count is not None and not 1 <= args.count <= 254:
        raise DemoArgumentError(f"--count must be 1..254 (one system id each), got {args.count}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise DemoArgumentError(f"--duration must be a positive number of seconds, got {args.duration:g}")
    if args.max_evals is not None and args.max_evals < 1:
        raise DemoArgumentError(f"--max-evals must be >= 1, got {args.max_evals}")
    if not (math.isfinite(args.roll_lag) and args.roll_lag >= 0):
        raise DemoArgumentError(f"--roll-lag must be a finite number of seconds >= 0, got {args.roll_lag:g}")
    if not 1024 <= args.base_port <= 65535:
        raise DemoArgumentError(f"--base-port must be 1024..65535, got {args.base_port}")
    if args.run_dir is not None and Path(args.run_dir).exists() and not Path(args.run_dir).is_dir():
        raise DemoArgumentError(f"--run-dir {args.run_dir} exists and is not a directory")
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise DemoArgumentError(f"--scenario: {exc}") from None
    count = args.count if args.count is not None else scenario.n_uavs
    if args.base_port + 10 * (count - 1) > 65535:
        raise DemoArgumentError(f"--base-port {args.base_port} leaves no room for {count} vehicles (+10 each)")
    for text in args.link_outage:
        try:
            outage = parse_link_outage(text)
        except LinkSpecError as exc:
            raise DemoArgumentError(f"--link-outage: {exc}") from None
        if outage.sysid > count:
            raise DemoArgumentError(f"--link-outage {text}: there is no vehicle {outage.sysid} of {count}")
    specs = []
    for text in args.link:
        try:
            specs.append(parse_link_spec(text))
        except LinkSpecError as exc:
            msg = str(exc)
            raise DemoArgumentError(msg if msg.startswith("--link") else f"--link {text!r}: {msg}") from None
    try:
        check_link_specs(tuple(specs), count)
    except LinkSpecError as exc:
        raise DemoArgumentError(str(exc)) from None
    duration = args.duration if args.duration is not None else scenario.timing.duration_s
    launch = None
    if args.autopilot == "arduplane":
        launch = _validate_arduplane(args, scenario, count)
    elif args.arduplane is not None or args.arduplane_defaults is not None:
        raise DemoArgumentError("--arduplane and --arduplane-defaults need --autopilot arduplane")
    return DemoPlan(scenario, count, float(duration), launch)


def _validate_arduplane(args: argparse.Namespace, scenario: Any, count: int) -> Any:
    """The ArduPlane launch of ``--autopilot arduplane`` (nothing started yet)."""
    from tools.ardupilot.binary import ArduPlaneNotFoundError
    from tools.ardupilot.launch import plan_launch

    if args.lockstep:
        raise DemoArgumentError("--lockstep cannot be used with --autopilot arduplane: ArduPilot's lockstep "
                                "is with its physics backend, not over MAVLink; ArduPlane SITL runs free "
                                "at --speedup (ArduPilot's own speed-up)")
    unsupported = [flag for flag, used in (("--roll-lag", bool(args.roll_lag)), ("--link", bool(args.link)),
                                           ("--link-outage", bool(args.link_outage))) if used]
    if unsupported:
        raise DemoArgumentError(f"{', '.join(unsupported)} cannot be used with --autopilot arduplane: ArduPlane "
                                "flies the vehicles, not the simulator (sim-vehicle refuses them with --autopilot)")
    try:
        return plan_launch(scenario, count, arduplane=args.arduplane, arduplane_defaults=args.arduplane_defaults)
    except ArduPlaneNotFoundError as exc:
        raise DemoArgumentError(f"--autopilot arduplane: {exc}") from None
    except ValueError as exc:
        raise DemoArgumentError(f"--autopilot arduplane: {exc}") from None


def build_commands(args: argparse.Namespace, plan: DemoPlan, run_dir: Path, base_port: int,
                   recording_id: str, viewer: bool, autopilots: Sequence[str] = ()) -> tuple[list[str], list[str]]:
    """The ground station's and the simulator's command lines (pure).

    ``autopilots``: with ``--autopilot arduplane``, each SITL instance's SERIAL1 URL
    (``tcp:127.0.0.1:5762+10N``), in system id order: the simulator gets one ``--autopilot`` each
    and runs until stopped (the autopilots' clock counts from their boot, not from the run).
    """
    from protocol.rerun_merge import part_path

    py = sys.executable
    rrd = run_dir / "run.rrd"
    count, duration = plan.count, plan.duration_s
    # The ground station gets the map alone (map.toml, written by main): it cannot read the
    # scenario's truth sections even by mistake.
    gcs_args = [py, "-m", "gcs_planner", "--scenario", str(run_dir / "map.toml"), "--fleet", str(count),
                "--base-port", str(base_port), "--method", args.method, "--duration", str(duration),
                "--seed", str(args.seed), "--sim-seed", str(world_seed_for(args.seed)),
                "--summary", str(run_dir / "summary.json"), "--tlog", str(run_dir / "run.tlog"),
                "--timeout", str(duration / (args.speedup or 1.0) * 3 + 60),
                # The simulator starts after the ground station is ready; on a loaded machine its
                # start took more than the ground station's default 10 s of patience. The demo
                # watches both processes, so a long wait here does not hide a dead simulator.
                "--idle-exit", str(GCS_IDLE_EXIT_S)]
    if args.lockstep:
        gcs_args.append("--lockstep")
    if args.max_evals is not None:
        gcs_args += ["--max-evals", str(args.max_evals)]
    for kv in args.set:
        gcs_args += ["--set", kv]
    gcs_args += ["--planner-executor", args.planner_executor]
    if not args.no_rerun:
        gcs_args += ["--recording-id", recording_id, "--rerun", f"save={part_path(rrd, 'planner')}"]
        if viewer:
            gcs_args.append("spawn")
    # The simulator runs until the demo stops it, after the ground station ended: the ground
    # station's run counts from its first decision, which a loaded machine delays (a simulator
    # stopping at its own duration + 10 s once went silent under a ground station still flying).
    # Its truth log stops at the duration: duration / Ts rows.
    sim_args = [py, "-m", "sim_vehicle", "--scenario", args.scenario, "--count", str(count),
                "--base-port", str(base_port), "--speedup", str(args.speedup),
                "--seed", str(world_seed_for(args.seed)), "--truth-log", str(run_dir / "truth.csv")]
    if autopilots:
        if len(autopilots) != count:
            raise ValueError(f"{len(autopilots)} autopilot URLs for {count} vehicles")
        for url in autopilots:
            sim_args += ["--autopilot", url]
        sim_args += ["--target-start", args.target_start]
    else:
        sim_args += ["--truth-duration", str(duration)]
    for o in args.link_outage:
        sim_args += ["--link-outage", o]
    for spec in args.link:
        sim_args += ["--link", spec]
    if args.lockstep:
        sim_args.append("--lockstep")
    if args.roll_lag:
        sim_args += ["--roll-lag", str(args.roll_lag)]
    if not args.no_rerun:
        sim_args += ["--rerun-recording-id", recording_id, "--rerun", f"save={part_path(rrd, 'sim')}"]
        if viewer:
            sim_args.append("connect")
    return gcs_args, sim_args


def _truth_window(summary: dict[str, Any], duration_s: float, world_first_s: float | None) -> tuple[float, float]:
    """(start, length) of the truth log's part the ground station flew, in the world's sim seconds.

    cotrack's simulator starts its clock with the run: (0, duration). Around ArduPlane
    (``world_first_s`` given) the world's clock starts when the simulator is ready while the
    ground station's counts from the autopilots' boot, so the run starts at the world time of
    the first decision. A run stopped early (a signal) ends at the ground station's last sim time.
    """
    extra = summary.get("extra") or {}
    first = extra.get("first_decision_t_s")
    last = summary.get("sim_time_s")
    span = duration_s
    if isinstance(first, int | float) and isinstance(last, int | float) and math.isfinite(last - first):
        span = min(span, max(0.0, float(last) - float(first)))
    if world_first_s is not None:
        return world_first_s, span
    return 0.0, span if isinstance(first, int | float) else duration_s


def world_time_of_first_decision(speedup: float, sim_ready_at: float | None,
                                 first_decision_at: float | None) -> float | None:
    """The world's sim time at the ground station's first decision, around external autopilots.

    ``sim-vehicle --autopilot`` runs its world clock at ``speedup`` x the wall time since its
    ``ready`` line (``sim_vehicle.bridge.app``); both instants are the launcher's
    ``time.monotonic()`` when it read the two lines (milliseconds late each, a few hundredths
    of a sim second at speed-up 4). None when either is unknown.
    """
    if sim_ready_at is None or first_decision_at is None:
        return None
    return max(0.0, speedup * (first_decision_at - sim_ready_at))


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MAVLINK20", "1")
    # the Rerun viewer binary sits next to the interpreter in a venv that may not be active
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    return env


#: What the ground station logs at its first decision (``gcs_planner.decision_loop``).
FIRST_DECISION_MARK = "first decision at t="


def _gcs_output(run: _Run) -> Any:
    """The ground station's line callback: echo its progress lines, note its first decision's wall time."""
    def on_line(line: str) -> None:
        if line.startswith("gcs-planner: ["):
            print(line, flush=True)
        if run.first_decision_at is None and FIRST_DECISION_MARK in line:
            run.first_decision_at = time.monotonic()
    return on_line


#: The ground station's summary lines (``format_summary``): printed once, at the end.
_SUMMARY_PREFIXES = ("cotrack gcs-planner:", "  ")


class _Run:
    """What one demo run started and how it ended (the launcher's bookkeeping)."""

    def __init__(self, stop: StopSignals) -> None:
        self.stop = stop
        self.gcs: OwnedChild | None = None
        self.sim: OwnedChild | None = None
        self.fleet: Any = None  # tools.demo_arduplane.ArduPlaneFleet with --autopilot arduplane
        self.failure: str | None = None
        self.gcs_status: int | None = None
        self.sim_status: int | None = None
        #: ``time.monotonic()`` when the ground station logged its first decision.
        self.first_decision_at: float | None = None

    def fail(self, message: str) -> None:
        if self.failure is None:
            self.failure = message

    def shutdown(self) -> None:
        """Stop everything in order: the ground station, the simulator, the autopilots.

        The signal that stopped the launcher is forwarded (SIGTERM when the run ended on its
        own): each writes what it writes at exit (summary, truth log, recording part).
        """
        sig = self.stop.signal if self.stop.signal is not None else signal.SIGTERM
        if self.gcs is not None:
            self.gcs_status = self.gcs.stop(sig, GCS_STOP_TIMEOUT_S)
        if self.sim is not None:
            self.sim_status = self.sim.stop(sig, SIM_STOP_TIMEOUT_S)
        if self.fleet is not None:
            self.fleet.stop()


#: Wall seconds for the ground station's first line (imports; the planner's warm-up took up to
#: 90 s on a loaded 2-core machine).
GCS_READY_TIMEOUT_S = 300.0
#: Wall seconds the ground station gets to write its summary and recording after the signal.
GCS_STOP_TIMEOUT_S = 30.0
#: Wall seconds the simulator gets to close its truth log and recording.
SIM_STOP_TIMEOUT_S = 15.0


def _start_processes(run: _Run, gcs_args: list[str], sim_args: list[str], run_dir: Path) -> None:
    """Start the ground station, then the simulator; wait for the ground station to end.

    Returns when the ground station ended, a stop signal arrived, or a start failed
    (:attr:`_Run.failure`).
    """
    env = _child_env()
    # The ground station first: it sends first (udpout-style), and the simulator starts once its
    # planner is warm ("planner ready"), so the world does not run ahead during a cold warm-up.
    run.gcs = OwnedChild("gcs-planner", gcs_args, run_dir / "planner.log", env=env,
                         ready_prefixes=("gcs-planner: planner ready", "gcs-planner: error"),
                         on_line=_gcs_output(run))
    if not run.gcs.wait_ready(GCS_READY_TIMEOUT_S, run.stop.event):
        if not run.stop.requested:
            run.fail("gcs-planner failed to start:\n" + "\n".join(run.gcs.lines[-20:]))
        return
    run.sim = OwnedChild("sim-vehicle", sim_args, run_dir / "sim.log", env=env)
    if not run.sim.wait_ready(60, run.stop.event):
        if not run.stop.requested:
            run.fail("sim-vehicle failed to start:\n" + "\n".join(run.sim.lines[-20:]))
        return
    print(f"  simulator and ground station running (logs: {run_dir}/sim.log, planner.log)", flush=True)
    code = run.gcs.wait(run.stop.event)
    if code is not None and code != 0:
        tail = [line for line in run.gcs.lines if line.strip() and not line.startswith(_SUMMARY_PREFIXES)][-10:]
        run.fail(f"gcs-planner exited with status {code}:\n" + "\n".join(tail))


def main(argv: list[str] | None = None) -> int:
    """Run the demo with ``argv``: every process, the merged recording, the summary; the exit status.

    Exit status (:data:`EXIT_DONE`, :data:`EXIT_FAILED`, :data:`EXIT_USAGE`): 0 when the run
    ended, also when SIGINT, SIGTERM or SIGHUP stopped it (at any point: everything it started
    is stopped, and the summary, ``run.rrd`` and ``demo.json`` are written as far as the run
    got); 1 when something it started failed (a process that did not start, the ground
    station ending with an error, an ArduPlane instance or take-off failing); 2 for bad
    arguments, before anything is started or written.
    """
    # Before anything starts, so that a signal at any point stops cleanly; explicit, so that
    # SIGINT works also when the shell started us with it ignored (``&``). Restored at the end.
    with StopSignals() as stop:
        return _main(build_parser().parse_args(argv), stop)


def _main(args: argparse.Namespace, stop: StopSignals) -> int:
    try:
        plan = validate(args)
    except DemoArgumentError as exc:
        print(f"gcs-planner demo: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    from protocol.rerun_merge import merge_recordings, part_path
    from protocol.rerun_sinks import has_display, new_recording_id

    scenario, count, duration = plan.scenario, plan.count, plan.duration_s
    try:
        base = free_udp_block(count, first=args.base_port)
    except RuntimeError as exc:
        print(f"gcs-planner demo: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    run_dir = Path(args.run_dir or f"runs/{scenario.name}-{args.method}-seed{args.seed}-{stamp}")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "map.toml").write_text(
        f"# The map of {scenario.source} for the ground station (no [wind], [target], [[uavs]]).\n"
        + map_to_toml(scenario.map), encoding="utf-8")
    wseed = world_seed_for(args.seed)
    rrd = run_dir / "run.rrd"
    rid = new_recording_id()
    viewer = has_display() and not args.no_viewer and not args.no_rerun

    pace = f"speed-up {args.speedup:g}" if args.speedup > 0 else "full speed"
    if args.lockstep:
        pace += " in lockstep"
    who = " on ArduPlane SITL" if plan.arduplane is not None else ""
    ports = "UDP ports picked after the take-off" if plan.arduplane is not None else \
        f"ports {base}..{base + 10 * (count - 1)}"
    print(f"cotrack demo: {scenario.name}, {count} UAVs{who}, {args.method}, {duration:.0f} s of sim time at "
          f"{pace}, seed {args.seed} (world seed {wseed}), {ports}", flush=True)
    print(f"  run directory: {run_dir}", flush=True)
    if not args.no_rerun and not viewer:
        print("  Rerun: no display (or --no-viewer): no viewer spawned; recording to " + str(rrd), flush=True)
    t0 = time.monotonic()
    run = _Run(stop)
    autopilots: list[str] = []
    try:
        if plan.arduplane is not None:
            from tools.demo_arduplane import ArduPlaneFleet, FleetError

            run.fleet = ArduPlaneFleet(plan.arduplane, run_dir, args.speedup)
            try:
                autopilots = run.fleet.start(stop.event)
                # picked now, not before the take-off: another program may take a free port
                # in those seconds (one did: the simulator then could not bind it)
                base = free_udp_block(count, first=args.base_port)
                print(f"  simulator's UDP ports for the ground station: {base}..{base + 10 * (count - 1)}",
                      flush=True)
            except (FleetError, RuntimeError) as exc:
                run.fail(str(exc))
        if run.failure is None and not stop.requested:
            gcs_args, sim_args = build_commands(args, plan, run_dir, base, rid, viewer, autopilots)
            _start_processes(run, gcs_args, sim_args, run_dir)
        if stop.signal is not None:
            print(f"  {stop.signal.name} received: stopping everything (the summary is still written)",
                  flush=True)
    finally:
        run.shutdown()
    wall = time.monotonic() - t0
    if stop.signal is None and run.fleet is not None and run.failure is None:
        ended = run.fleet.ended_on_their_own()
        if ended:
            run.fail("ArduPlane SITL instance(s) ended during the run: " + "; ".join(ended))
    if run.failure is not None:
        print(run.failure, file=sys.stderr, flush=True)

    # --- results
    gcs_lines = run.gcs.lines if run.gcs is not None else []
    for line in gcs_lines:
        if line.startswith(_SUMMARY_PREFIXES):
            print(line)
    summary_path = run_dir / "summary.json"
    status = EXIT_FAILED if run.failure is not None else EXIT_DONE
    result: dict[str, Any] = {
        "run_dir": str(run_dir), "wall_s": wall, "speedup": args.speedup, "seed": args.seed, "world_seed": wseed,
        "autopilot": args.autopilot, "status": status, "stopped_by": stop.signal.name if stop.signal else None,
        "failure": run.failure, "gcs_status": run.gcs_status, "sim_status": run.sim_status}
    summary: dict[str, Any] = {}
    if summary_path.exists():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        result["planner"] = {k: summary.get(k) for k in (
            "decisions", "decision_ms_median", "decision_ms_p95", "target_detected_s", "min_separation_m",
            "vehicles_lost", "vehicles_regained", "setpoints_sent", "rejected_frames")}
    if run.fleet is not None:
        result["sitl"] = run.fleet.report()
    truth = run_dir / "truth.csv"
    if truth.exists():
        world_first = None
        if plan.arduplane is not None:
            world_first = world_time_of_first_decision(args.speedup, run.sim.ready_at if run.sim else None,
                                                       run.first_decision_at)
        start, span = _truth_window(summary, duration, world_first)
        ts = scenario.timing.sample_time_s
        tm = truth_metrics(truth, ts, span, start_s=start)
        result["truth"] = {**tm, "from_s": start, "to_s": start + span}
        best = tm["min_sep_between_rows_m"]
        sep = "n/a" if best is None else f"{best:.1f} m"
        print(f"  simulator truth log: target visible {tm['visible_s']:.0f} s of {tm['rows'] * ts:.0f} s, "
              f"minimum true separation {sep} (limit {scenario.vehicle.min_separation_m:.0f} m)")
        closest = truth.with_name(truth.name + ".summary.json")  # the simulator's, at the physics rate
        if closest.exists():
            result["truth_closest_approach"] = json.loads(closest.read_text(encoding="utf-8"))
    if not args.no_rerun:
        parts = [part_path(rrd, "planner"), part_path(rrd, "sim")]
        try:
            merge_recordings(parts, rrd, remove_parts=True)
            print(f"  Rerun recording: {rrd}  (view: rerun {rrd})")
            result["rrd"] = str(rrd)
        except (FileNotFoundError, RuntimeError) as exc:
            print(f"  Rerun recording could not be written: {exc}")
    (run_dir / "demo.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    if stop.signal is not None:
        print(f"  stopped by {stop.signal.name}: exit status {status}", flush=True)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
