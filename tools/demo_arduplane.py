"""The ArduPlane SITL fleet of ``gcs-planner demo --autopilot arduplane``.

:class:`ArduPlaneFleet` starts one ArduPlane SITL instance per UAV with
:mod:`tools.ardupilot` (free instance numbers leased across processes, the scenario's vehicle
and wind as parameters, homes inside the map), takes them off and hands each over loitering in
GUIDED at its start point (over SERIAL2), and gives the demo each instance's SERIAL1 URL for
the simulator's ``--autopilot``. The simulator then is their world and camera, and the ground
station flies them through the simulator's per-UAV UDP endpoints as in the usual demo.

Lifetime: the instances run in their own sessions with ``PR_SET_PDEATHSIG`` (started from the
demo's main thread), a stop signal during the start or the take-off aborts it
(:class:`tools.ardupilot.takeoff.TakeoffAbortedError` is not a failure), and :meth:`stop`
stops every instance started (SIGTERM to its group, bounded wait, SIGKILL), so no autopilot
keeps its ports after the demo.

Run directory additions: ``arduplane.parm`` (the overlay), ``arduplane-sysid<K>.log`` (each
instance's output) and ``sitl.json`` (:meth:`tools.ardupilot.launch.LaunchPlan.describe`:
binary, parameters, per vehicle instance, pid, URLs, home, loiter point, take-off times).
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

from tools.ardupilot.allocation import NoFreeInstanceError
from tools.ardupilot.instances import SitlFleet, SitlStartError
from tools.ardupilot.launch import LaunchPlan
from tools.ardupilot.takeoff import TakeoffAbortedError, TakeoffError, TakeoffResult

__all__ = ["SITL_JSON", "ArduPlaneFleet", "FleetError"]

#: The fleet's account in the run directory.
SITL_JSON = "sitl.json"


class FleetError(RuntimeError):
    """An instance did not start or the take-off failed; the message says which and why."""


class ArduPlaneFleet:
    """N ArduPlane SITL instances for one demo run (see the module docstring).

    Args:
        plan: the launch decided by :func:`tools.ardupilot.launch.plan_launch`.
        run_dir: the demo's run directory.
        speedup: ArduPilot's ``--speedup``.
    """

    def __init__(self, plan: LaunchPlan, run_dir: Path, speedup: float) -> None:
        self.plan = plan
        self.run_dir = Path(run_dir)
        self.fleet: SitlFleet = plan.fleet(self.run_dir, speedup)
        self.results: list[TakeoffResult] = []
        self.aborted = False
        self._stopped = False
        self._ended: list[str] = []

    def start(self, stop: threading.Event) -> list[str]:
        """Start and take off every instance; their SERIAL1 URLs (empty when ``stop`` was set).

        Raises:
            FleetError: an instance did not start, or the take-off failed (already started
                instances keep running until :meth:`stop`).
        """
        n = len(self.plan.vehicles)
        print(f"  ArduPlane SITL: starting {n} instance(s) of {self.plan.binary} at speed-up "
              f"{self.fleet.speedup:g}", flush=True)
        try:
            self.fleet.start()
        except (SitlStartError, NoFreeInstanceError, OSError) as exc:
            raise FleetError(f"ArduPlane SITL did not start: {exc}") from None
        for inst in self.fleet.instances:
            print(f"  ArduPlane sysid {inst.sysid}: instance {inst.instance}, pid {inst.pid}, "
                  f"simulator on {inst.url(1)}, log {inst.log_path.name}", flush=True)
        self._write()
        if stop.is_set():
            self.aborted = True
            return []
        print("  ArduPlane SITL: taking off to GUIDED loiters at the start points ...", flush=True)
        try:
            self.results = self.plan.take_off(self.fleet, abort=stop)
        except TakeoffAbortedError:
            self.aborted = True
            return []
        except TakeoffError as exc:
            raise FleetError(f"ArduPlane take-off failed: {exc}") from None
        finally:
            self._write()
        for r in self.results:
            print(f"  ArduPlane sysid {r.sysid}: in GUIDED at {r.times_s['done']:.1f} s of its clock "
                  f"({r.wall_s:.1f} s wall), {r.alt_m:.0f} m, {r.distance_m:.0f} m from its loiter point",
                  flush=True)
        if stop.is_set():
            self.aborted = True
            return []
        return [inst.url(1) for inst in self.fleet.instances]

    def _write(self) -> None:
        (self.run_dir / SITL_JSON).write_text(json.dumps(self.plan.describe(self.fleet, self.results), indent=2)
                                              + "\n", encoding="utf-8")

    def ended_on_their_own(self) -> list[str]:
        """Instances that ended before :meth:`stop` (each as ``sysid K (status S): log tail``)."""
        if self._stopped:
            return self._ended
        return self._find_ended()

    def _find_ended(self) -> list[str]:
        return [f"sysid {inst.sysid} (status {inst.proc.returncode}), {inst.log_path}"
                for inst in self.fleet.instances if inst.proc is not None and inst.proc.poll() is not None]

    def stop(self) -> None:
        """Stop every instance started (idempotent); notes which had ended on their own first."""
        if not self._stopped:
            self._ended = self._find_ended()
            self._stopped = True
        self.fleet.stop()
        if self.results or self.fleet.instances:
            self._write()

    def report(self) -> dict[str, Any]:
        """What ``demo.json`` keeps of the fleet: ``sitl.json``'s path, instances, take-off."""
        return {"sitl_json": str(self.run_dir / SITL_JSON), "aborted": self.aborted,
                "instances": [{"sysid": i.sysid, "instance": i.instance, "pid": i.pid,
                               "status": i.proc.returncode if i.proc is not None else None}
                              for i in self.fleet.instances],
                "takeoff_wall_s": max((r.wall_s for r in self.results), default=None)}
