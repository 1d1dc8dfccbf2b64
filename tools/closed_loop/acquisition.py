"""Acquisition in the closed loop: a late join, a target start drawn apart from the fleet, its figures.

Issue 16 measures how fast the ground station finds a target it was not placed around:

- **late join** (``RunSpec.join_at_s`` = S): until sim time S the vehicles fly their own loiter
  (:func:`own_loiter_nav`: the simulator's loiter law, :data:`protocol.arduplane.LOITER_RADIUS_M`,
  clockwise, commanded at the simulator's 10 Hz navigation rate, about the centres the live
  simulator's vehicles circle, :meth:`sim_vehicle.world.World.own_loiter_centres`: each start's
  tangent circle, kept ``2 R +`` the minimum separation from the others), exactly as a live fleet
  waits for a ground station started late; no planner runs and no truth row is written. The ground station then starts: its first decision is at
  S, and the run's duration counts from there. It is handed only the camera reports of the last
  sample time before S (what a ground station that has just connected has heard), never the
  older ones. The separation figures cover the planner's window only.
- **independent target start** (``RunSpec.target_origin = "uniform"``): the scenario's target
  start is dropped, so the route generator draws it uniformly over the target's drivable
  ground (the cells of the largest component of :func:`sim_vehicle.free_ground.free_ground`)
  from the world's seeded route generator; the fleet's starts are the scenario's.
- **figures** (:func:`acquisition_metrics`): ``first_fix_s``, the time from the first decision
  to the first camera fix the planner received (0 when it had one at its first decision; NaN
  and ``found = 0`` when none came); the losses (truth-log rows: a loss is a run of unseen rows
  after a seen one; an unseen start is the acquisition, not a loss) and the time to re-acquire
  each (median, 95th percentile, maximum; a loss still open at the end is counted apart).
- **the physical bound** (:func:`search_bound`): N cameras of footprint radius r flying at v
  sweep at most ``N x 2 r x v`` of ground per second; the map's free ground (its area less
  the union of the buildings) takes at least ``free / (N 2 r v)`` for one full sweep, and a
  perfect sweep finds a static target placed uniformly on it in half of that on median.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from gcs_planner.contract import TargetFix
from protocol.arduplane import LOITER_RADIUS_M
from sim_vehicle.scenario import Scenario
from sim_vehicle.world import World
from uavworld.guidance import FleetNav, roll_commands

__all__ = ["TARGET_ORIGINS", "acquisition_metrics", "fly_own_loiter", "independent_target_origin", "own_loiter_nav",
           "search_bound"]

#: ``RunSpec.target_origin`` values: the scenario's start, or uniform over the drivable ground.
TARGET_ORIGINS = ("scenario", "uniform")
_NAV_EVERY_TICKS = 5  # the simulator's 10 Hz navigation rate at 50 Hz physics


def independent_target_origin(scenario: Scenario) -> Scenario:
    """``scenario`` without its target start: the route draws one on the drivable ground (module docstring)."""
    return replace(scenario, target=replace(scenario.target, start_x=None, start_y=None))


def own_loiter_nav(world: World, radius_m: float = LOITER_RADIUS_M) -> FleetNav:
    """The fleet's own loiters from its start states (module docstring), as a navigation table."""
    nav = FleetNav(world.n)
    for i, (cx, cy) in enumerate(world.own_loiter_centres(radius_m)):
        nav.loiter(i, cx, cy, radius_m)
    return nav


def fly_own_loiter(world: World, until_s: float, ticks_per_report: int, sample_time_s: float, tick_count: int,
                   on_tick: Callable[[World], None], report: Callable[[World], list[TargetFix]],
                   loiter_radius_m: float = LOITER_RADIUS_M) -> tuple[list[TargetFix], int]:
    """Fly the vehicles' own loiter until ``until_s``; (the fixes of the last sample time, tick count)."""
    nav = own_loiter_nav(world, loiter_radius_m)
    fixes: list[TargetFix] = []
    for k in range(int(round(until_s / world.dt_phys))):
        if k % _NAV_EVERY_TICKS == 0:
            world.set_roll_commands(roll_commands(nav, world.east, world.north, world.yaw, world.airspeed,
                                                  world.roll_limit))
        world.tick()
        tick_count += 1
        on_tick(world)
        if tick_count % ticks_per_report == 0:
            fixes.extend(report(world))
    recent = [f for f in fixes if f.t_s >= world.t_s - sample_time_s - 1e-9]
    return recent, tick_count


def acquisition_metrics(visible: Sequence[bool], first_fix_t_s: float | None, join_s: float,
                        sample_time_s: float) -> dict[str, Any]:
    """The acquisition figures of one run (module docstring); ``visible`` is one flag per truth row."""
    first = math.nan if first_fix_t_s is None else max(0.0, first_fix_t_s - join_s)
    reacq: list[float] = []
    run, after_seen = 0, False
    for seen in visible:  # the leaderboard's rule (tools.reports.benchmark_stats.occlusion_gaps)
        if seen:
            if run and after_seen:
                reacq.append(run * sample_time_s)
            run, after_seen = 0, True
        else:
            run += 1
    open_losses = int(bool(run and after_seen))
    r = np.asarray(reacq)
    return {
        "join_s": float(join_s),
        "first_fix_s": first,
        "found": int(first_fix_t_s is not None),
        "losses": len(reacq) + open_losses,
        "losses_open": open_losses,
        "reacquire_median_s": float(np.median(r)) if r.size else math.nan,
        "reacquire_p95_s": float(np.percentile(r, 95)) if r.size else math.nan,
        "reacquire_max_s": float(r.max()) if r.size else math.nan,
    }


def search_bound(scenario: Scenario) -> dict[str, float]:
    """The map's physical search bound (module docstring): areas in m^2, times in s."""
    from tools.scenario_gen import ground_cover  # the exact union of the boxes

    a = scenario.area
    free = a.width_m * a.height_m * (1.0 - ground_cover(scenario.buildings, a))
    n = scenario.n_uavs
    r = float(scenario.footprint_radius_m)
    v = float(scenario.vehicle.airspeed_mps)
    rate = n * 2.0 * r * v
    full = free / rate
    return {"free_m2": free, "n_uavs": float(n), "footprint_radius_m": r, "airspeed_mps": v, "sweep_m2_per_s": rate,
            "full_sweep_s": full, "perfect_median_s": 0.5 * full}
