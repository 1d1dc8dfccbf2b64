"""From a scenario to a running, airborne ArduPlane SITL fleet: the pieces put together.

:func:`plan_launch` finds the binary and its defaults (:mod:`tools.ardupilot.binary`), derives
the parameter overlay (:mod:`tools.ardupilot.params`) and the homes and loiter points
(:mod:`tools.ardupilot.homes`) without starting anything, so a launcher can refuse bad
arguments before it owns a process. :meth:`LaunchPlan.fleet` makes the
:class:`~tools.ardupilot.instances.SitlFleet` (writing ``arduplane.parm`` into the run
directory), :meth:`LaunchPlan.take_off` hands it over loitering in GUIDED
(:mod:`tools.ardupilot.takeoff`), and :meth:`LaunchPlan.describe` is what a run directory keeps
of it (``sitl.json``)::

    plan = plan_launch("urban1", 3, arduplane=None)
    with plan.fleet(run_dir, speedup=4) as fleet:
        results = plan.take_off(fleet)
        ...  # the ground station on fleet.instances[k].url(1)
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim_vehicle.scenario import Scenario, load_scenario
from tools.ardupilot.binary import find_arduplane, find_defaults
from tools.ardupilot.homes import VehiclePlan, plan_vehicles
from tools.ardupilot.instances import SitlFleet, SitlInstance
from tools.ardupilot.params import PlaneSetup, setup_from_scenario, write_parameter_file
from tools.ardupilot.takeoff import (
    TakeoffResult,
    TakeoffTarget,
    TakeoffTimeouts,
    VehicleHandle,
    take_off,
)

__all__ = ["OVERLAY_NAME", "LaunchPlan", "plan_launch"]

#: The overlay's file name in the run directory.
OVERLAY_NAME = "arduplane.parm"


def _alive(instance: SitlInstance) -> Callable[[], bool]:
    return lambda: instance.running


@dataclass(frozen=True)
class LaunchPlan:
    """Everything decided before a process starts (see :func:`plan_launch`)."""

    scenario: Scenario
    setup: PlaneSetup
    vehicles: tuple[VehiclePlan, ...]
    binary: Path
    defaults: Path | None

    def targets(self) -> list[TakeoffTarget]:
        """Each vehicle's hand-over: its loiter point at the scenario altitude."""
        s = self.setup
        return [TakeoffTarget(sysid=v.sysid, lat_deg=v.loiter_lat_deg, lon_deg=v.loiter_lon_deg,
                              alt_m=s.altitude_m, radius_m=s.loiter_radius_m, takeoff_alt_m=s.takeoff_alt_m)
                for v in self.vehicles]

    def fleet(self, run_dir: str | os.PathLike[str], speedup: float, first_instance: int = 0) -> SitlFleet:
        """The fleet (not started): writes the overlay into ``run_dir``.

        Args:
            run_dir: the run directory (created): the overlay and each instance's log.
            speedup: ArduPilot's ``--speedup``.
            first_instance: the lowest instance number to lease.
        """
        run = Path(run_dir)
        run.mkdir(parents=True, exist_ok=True)
        overlay = write_parameter_file(self.setup.parameters(), run / OVERLAY_NAME)
        files = ([self.defaults] if self.defaults is not None else []) + [overlay]
        return SitlFleet(binary=self.binary, homes=[v.home for v in self.vehicles], defaults=files,
                         speedup=speedup, run_dir=run, first_instance=first_instance)

    def take_off(self, fleet: SitlFleet, *, timeouts: TakeoffTimeouts | None = None,
                 abort: threading.Event | None = None) -> list[TakeoffResult]:
        """Take the started ``fleet`` off (see :func:`tools.ardupilot.takeoff.take_off`)."""
        handles = [VehicleHandle(target, inst.ports.serial2, _alive(inst))
                   for target, inst in zip(self.targets(), fleet.instances, strict=True)]
        return take_off(handles, speedup=fleet.speedup, timeouts=timeouts, abort=abort)

    def describe(self, fleet: SitlFleet, results: list[TakeoffResult] | None = None) -> dict[str, Any]:
        """A JSON-able account of the fleet (``sitl.json``).

        Binary, parameters, and per vehicle its instance, pid, URLs, home, loiter point and
        take-off times.
        """
        by_sysid = {r.sysid: r for r in results or []}
        vehicles = []
        for v, inst in zip(self.vehicles, fleet.instances, strict=True):
            r = by_sysid.get(v.sysid)
            vehicles.append({
                "sysid": v.sysid, "instance": inst.instance, "pid": inst.pid,
                "gcs_url": inst.url(1), "mavproxy_url": inst.url(2),
                "home": {"lat_deg": v.home.lat_deg, "lon_deg": v.home.lon_deg, "alt_m": v.home.alt_m,
                         "heading_deg": v.home.heading_deg, "x_m": v.home_x_m, "y_m": v.home_y_m},
                "loiter": {"lat_deg": v.loiter_lat_deg, "lon_deg": v.loiter_lon_deg, "x_m": v.loiter_x_m,
                           "y_m": v.loiter_y_m, "alt_m": self.setup.altitude_m, "radius_m": self.setup.loiter_radius_m},
                "log": str(inst.log_path),
                "takeoff": None if r is None else {"times_sim_s": r.times_s, "wall_s": r.wall_s,
                                                   "alt_m": r.alt_m, "distance_m": r.distance_m},
            })
        return {"scenario": self.scenario.name, "binary": str(self.binary),
                "defaults": None if self.defaults is None else str(self.defaults),
                "speedup": fleet.speedup, "parameters": self.setup.parameters(), "vehicles": vehicles}


def plan_launch(scenario: str | os.PathLike[str] | Scenario, count: int | None = None, *,
                arduplane: str | os.PathLike[str] | None = None,
                arduplane_defaults: str | os.PathLike[str] | None = None,
                gcs_failsafe: bool = False) -> LaunchPlan:
    """Decide a launch without starting anything.

    Args:
        scenario: a built-in name, a scenario file, or a loaded scenario.
        count: fleet size (default: the scenario's UAVs).
        arduplane: the binary (``--arduplane``); None: ``$ARDUPLANE``, then the PATH.
        arduplane_defaults: the defaults file (``--arduplane-defaults``); None: found next to
            the binary or in its ArduPilot tree.
        gcs_failsafe: set ``FS_GCS_ENABL`` 1.

    Raises:
        ArduPlaneNotFoundError: no binary (or the given defaults file is missing).
        uavworld.map.MapError: a broken scenario.
        ValueError: a bad count, or an area too small for the loiter circles.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(Path(scenario) if not isinstance(scenario, str) else scenario)
    n = sc.n_uavs if count is None else count
    setup = setup_from_scenario(sc, gcs_failsafe=gcs_failsafe)
    vehicles = plan_vehicles(sc, n, setup)
    binary = find_arduplane(arduplane)
    return LaunchPlan(scenario=sc, setup=setup, vehicles=vehicles, binary=binary,
                      defaults=find_defaults(binary, arduplane_defaults))
