"""In-process closed loop with a late start: the fleet loiters on its own before the planner engages.

Live runs (``gcs-planner demo``) start the way ``sim-vehicle`` starts: every vehicle loiters
around its start point (the simulator's own loiter law, 150 m radius) until the ground station
has identified it and switched it to GUIDED, about 1 s of sim time. ``tools.experiment`` starts
planning at t = 0 with wings level. This tool reproduces the live start in-process, to measure
how much of the live/in-process visibility gap the start-up alone explains::

    python -m tools.late_start --scenario urban1 --seeds 0-2 --late 0,1,2

It prints, per seed and late-start time, the visible seconds and the visibility string
(``1`` seen, ``.`` unseen, one character per sample time).
"""

from __future__ import annotations

import argparse

from gcs_planner.planner import make_planner
from sim_vehicle.guidance import FleetNav, roll_commands
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tools.closed_loop import apply_roll_commands, detection_to_fix, seed_streams, step_sample, uav_observations
from tools.experiment import parse_seeds

__all__ = ["late_start_run", "main"]

_NAV_EVERY_TICKS = 5  # the simulator's 10 Hz navigation rate at 50 Hz physics


def late_start_run(scenario_name: str, seed: int, late_s: float, method: str = "cro",
                   loiter_radius_m: float = 150.0) -> str:
    """Visibility string of one 100 s run whose planner engages at ``late_s`` (sim seconds)."""
    sc = load_scenario(scenario_name)
    world_seed, planner_rng = seed_streams(seed)
    world = World(sc, seed=world_seed)
    planner = make_planner(method, sc, planner_rng)
    nav = FleetNav(world.n)
    for i in range(world.n):
        nav.loiter(i, float(world.east[i]), float(world.north[i]), loiter_radius_m)
    ts = sc.timing.sample_time_s
    ticks = int(round(ts / world.dt_phys))
    per_report = max(1, int(round(1.0 / (sc.sensor.report_rate_hz * world.dt_phys))))
    count = 0
    pending = [detection_to_fix(d) for d in world.detections()]
    vis = []
    for k in range(int(round(late_s / world.dt_phys))):  # the vehicles fly their own loiter
        if k % _NAV_EVERY_TICKS == 0:
            world.set_roll_commands(roll_commands(nav, world.east, world.north, world.yaw,
                                                  world.airspeed, world.roll_limit))
        world.tick()
        count += 1
        if count % per_report == 0:
            pending += [detection_to_fix(d) for d in world.detections()]
        if count % ticks == 0:
            vis.append(bool(world.visibility().any()))
    while world.t_s < sc.timing.duration_s - 1e-6:
        decision = planner.decide(world.t_s, uav_observations(world), pending)
        apply_roll_commands(world, decision, method)
        pending, count = step_sample(world, ticks, per_report, count)
        vis.append(bool(world.visibility().any()))
    return "".join("1" if v else "." for v in vis)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.late_start", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="urban1")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--late", default="0,1,2", help="comma list of late-start times, sim seconds")
    ap.add_argument("--method", default="cro")
    args = ap.parse_args(argv)
    for seed in parse_seeds(args.seeds):
        for late in (float(x) for x in args.late.split(",")):
            v = late_start_run(args.scenario, seed, late, args.method)
            print(f"{args.scenario} seed {seed} late {late:g} s: visible {v.count('1')} s  {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
