"""``python -m tools.ardupilot``: run an ArduPlane SITL fleet for a scenario until told to stop.

Starts ``--count`` ArduPlane SITL instances on free instance numbers with the scenario's vehicle
and wind, homes inside the map, takes them off and hands each over loitering in GUIDED at its
start point (unless ``--no-takeoff``), then waits for SIGINT, SIGTERM or SIGHUP and stops every
instance it started. Handlers for those signals are installed explicitly, so ``kill -INT`` also
works when a shell started the launcher in the background with SIGINT ignored.

Standard output, one line each, flushed::

    vehicle K sysid=K instance=N pid=P gcs=tcp:127.0.0.1:5762+10N mavproxy=tcp:127.0.0.1:5763+10N
    takeoff sysid=K guided_sim_s=.. wall_s=.. alt_m=.. distance_m=..   (after the take-off)
    ready count=C takeoff=0|1 run_dir=DIR
    stopped signal=SIGTERM|SIGINT|SIGHUP

``gcs=`` is SERIAL1, for the ground station or the simulator's world/camera bridge; ``mavproxy=``
is SERIAL2, free once the take-off is done. The run directory (default
``runs/arduplane-<scenario>-<UTC time>/``) holds ``arduplane.parm`` (the parameter overlay),
``arduplane-sysid<K>.log`` (each instance's output) and ``sitl.json`` (instances, ports, homes,
take-off times).

Exit status: 0 when stopped by a signal (at any point, also during the start or the take-off:
everything is stopped either way); 1 when something failed after the launcher started owning
processes (an instance did not start, the take-off failed, an instance ended on its own), after
stopping the rest; 2 for bad arguments or no ArduPlane binary, before anything started.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from tools.ardupilot.allocation import MAX_INSTANCE, NoFreeInstanceError
from tools.ardupilot.binary import ArduPlaneNotFoundError
from tools.ardupilot.instances import SitlFleet, SitlStartError
from tools.ardupilot.launch import LaunchPlan, plan_launch
from tools.ardupilot.takeoff import TakeoffAbortedError, TakeoffError, TakeoffResult
from tools.cli import plain
from uavworld.map import MapError

__all__ = ["EXIT_FAILED", "EXIT_STOPPED", "EXIT_USAGE", "build_parser", "main"]

log = logging.getLogger("tools.ardupilot")

#: Stopped by SIGINT, SIGTERM or SIGHUP.
EXIT_STOPPED = 0
#: A start, take-off or instance failure (everything stopped).
EXIT_FAILED = 1
#: Bad arguments or no binary (nothing started).
EXIT_USAGE = 2
#: The signals that stop the launcher.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def build_parser() -> argparse.ArgumentParser:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(prog="python -m tools.ardupilot", description=plain(__doc__ or "").split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="urban1", help="built-in scenario name or scenario file (default urban1)")
    p.add_argument("--count", type=int, default=None, help="number of vehicles (default: the scenario's)")
    p.add_argument("--speedup", type=float, default=4.0, help="ArduPilot's --speedup (default 4)")
    p.add_argument("--arduplane", default=None, help="the arduplane binary (default $ARDUPLANE, then the PATH)")
    p.add_argument("--arduplane-defaults", default=None,
                   help="its default parameter file (default plane.parm next to it or in its ArduPilot tree)")
    p.add_argument("--run-dir", default=None, help="output directory (default runs/arduplane-<scenario>-<time>)")
    p.add_argument("--no-takeoff", action="store_true", help="start the instances and leave them on the ground")
    p.add_argument("--gcs-failsafe", action="store_true", help="set FS_GCS_ENABL 1 (ArduPlane's GCS failsafe)")
    p.add_argument("--first-instance", type=int, default=0, help="lowest SITL instance number to use (default 0)")
    return p


class _Stop:
    """Which stop signal arrived; an event the waits and the take-off watch."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: signal.Signals | None = None

    def handler(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is None:
            self.signal = signal.Signals(signum)
        self.event.set()


def _emit(line: str) -> None:
    print(line, flush=True)


def _run(plan: LaunchPlan, fleet: SitlFleet, run_dir: Path, takeoff: bool, stop: _Stop) -> int:
    """Start, take off, wait; the exit status. The caller stops the fleet."""
    try:
        fleet.start()
    except (SitlStartError, NoFreeInstanceError, OSError) as exc:
        log.error("%s", exc)
        return EXIT_FAILED
    for v, inst in zip(plan.vehicles, fleet.instances, strict=True):
        _emit(f"vehicle {v.sysid} sysid={v.sysid} instance={inst.instance} pid={inst.pid} "
              f"gcs={inst.url(1)} mavproxy={inst.url(2)}")
    results: list[TakeoffResult] = []
    (run_dir / "sitl.json").write_text(json.dumps(plan.describe(fleet), indent=2) + "\n", encoding="utf-8")
    if takeoff and not stop.event.is_set():
        try:
            results = plan.take_off(fleet, abort=stop.event)
        except TakeoffAbortedError:
            return EXIT_STOPPED
        except TakeoffError as exc:
            log.error("take-off failed: %s", exc)
            return EXIT_FAILED
        for r in results:
            _emit(f"takeoff sysid={r.sysid} guided_sim_s={r.times_s['done']:.1f} wall_s={r.wall_s:.1f} "
                  f"alt_m={r.alt_m:.1f} distance_m={r.distance_m:.1f}")
        (run_dir / "sitl.json").write_text(json.dumps(plan.describe(fleet, results), indent=2) + "\n",
                                           encoding="utf-8")
    if not stop.event.is_set():
        _emit(f"ready count={len(fleet.instances)} takeoff={int(bool(results))} run_dir={run_dir}")
    while not stop.event.wait(0.5):
        ended = [inst for inst in fleet.instances if not inst.running]
        if ended:
            for inst in ended:
                log.error("SITL instance %d (sysid %d) ended on its own (status %s); %s ends:\n%s", inst.instance,
                          inst.sysid, inst.proc.returncode if inst.proc else None, inst.log_path, inst.log_tail())
            return EXIT_FAILED
    return EXIT_STOPPED


def main(argv: list[str] | None = None) -> int:
    """Run the launcher; returns the exit status (see the module docstring)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    stop = _Stop()
    # Before anything starts, so that a signal at any point stops cleanly; explicit, so that
    # SIGINT works also when it was ignored at startup (a shell's ``&``). Restored at the end.
    previous = {sig: signal.signal(sig, stop.handler) for sig in STOP_SIGNALS}
    try:
        return _main(args, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _main(args: argparse.Namespace, stop: _Stop) -> int:
    if args.count is not None and args.count < 1:
        print("python -m tools.ardupilot: error: --count must be >= 1", file=sys.stderr)
        return EXIT_USAGE
    if not args.speedup > 0:
        print("python -m tools.ardupilot: error: --speedup must be > 0", file=sys.stderr)
        return EXIT_USAGE
    if not 0 <= args.first_instance <= MAX_INSTANCE:
        print(f"python -m tools.ardupilot: error: --first-instance must be in 0..{MAX_INSTANCE}", file=sys.stderr)
        return EXIT_USAGE
    try:
        plan = plan_launch(args.scenario, args.count, arduplane=args.arduplane,
                           arduplane_defaults=args.arduplane_defaults, gcs_failsafe=args.gcs_failsafe)
    except (ArduPlaneNotFoundError, MapError, ValueError) as exc:
        print(f"python -m tools.ardupilot: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    run_dir = Path(args.run_dir or f"runs/arduplane-{plan.scenario.name}-{stamp}")
    fleet = plan.fleet(run_dir, args.speedup, first_instance=args.first_instance)
    try:
        status = _run(plan, fleet, run_dir, not args.no_takeoff, stop)
    finally:
        fleet.stop()
    if stop.signal is not None:
        _emit(f"stopped signal={stop.signal.name}")
        return EXIT_STOPPED
    return status


if __name__ == "__main__":
    sys.exit(main())
