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

import math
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

__all__ = ["LOITER_LAYER_M", "OVERLAY_NAME", "LaunchPlan", "plan_launch"]

#: The overlay's file name in the run directory.
OVERLAY_NAME = "arduplane.parm"
#: Height between hand-over layers of vehicles whose loiters would overlap, m.
LOITER_LAYER_M = 50.0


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

    def loiter_altitudes(self) -> list[float]:
        """Each vehicle's hand-over altitude: the scenario's, or a layer above where loiters overlap.

        All planes circle the same way at ``WP_LOITER_RAD`` = R. Two loiters whose centres are
        closer than 2 R + the scenario's minimum separation can bring their planes together
        (downtown's start points are 158 m apart with R = 150 m: 15 m was measured), so a
        vehicle gets the lowest layer (the scenario altitude + k x :data:`LOITER_LAYER_M`) in
        which no earlier vehicle's loiter is that close; apart ones (urban1, urban2) stay at k = 0.
        The ground station keeps each vehicle at the height it was engaged at.
        """
        s = self.setup
        clear = 2.0 * s.loiter_radius_m + self.scenario.vehicle.min_separation_m
        layers: list[int] = []
        for i, v in enumerate(self.vehicles):
            k = 0
            while any(layers[j] == k and math.hypot(v.loiter_x_m - w.loiter_x_m, v.loiter_y_m - w.loiter_y_m) < clear
                      for j, w in enumerate(self.vehicles[:i])):
                k += 1
            layers.append(k)
        return [s.altitude_m + LOITER_LAYER_M * k for k in layers]

    def targets(self) -> list[TakeoffTarget]:
        """Each vehicle's hand-over: its loiter point at its altitude (:meth:`loiter_altitudes`)."""
        s = self.setup
        return [TakeoffTarget(sysid=v.sysid, lat_deg=v.loiter_lat_deg, lon_deg=v.loiter_lon_deg,
                              alt_m=alt, radius_m=s.loiter_radius_m, takeoff_alt_m=s.takeoff_alt_m)
                for v, alt in zip(self.vehicles, self.loiter_altitudes(), strict=True)]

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
        for v, inst, alt in zip(self.vehicles, fleet.instances, self.loiter_altitudes(), strict=True):
            r = by_sysid.get(v.sysid)
            vehicles.append({
                "sysid": v.sysid, "instance": inst.instance, "pid": inst.pid,
                "gcs_url": inst.url(1), "mavproxy_url": inst.url(2),
                "home": {"lat_deg": v.home.lat_deg, "lon_deg": v.home.lon_deg, "alt_m": v.home.alt_m,
                         "heading_deg": v.home.heading_deg, "x_m": v.home_x_m, "y_m": v.home_y_m},
                "loiter": {"lat_deg": v.loiter_lat_deg, "lon_deg": v.loiter_lon_deg, "x_m": v.loiter_x_m,
                           "y_m": v.loiter_y_m, "alt_m": alt, "radius_m": self.setup.loiter_radius_m},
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
