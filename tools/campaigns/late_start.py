"""In-process closed loop with a late start: the fleet loiters on its own before the planner engages.

Live runs (``gcs-planner demo``) start the way ``sim-vehicle`` starts: every vehicle loiters
around its start point (the simulator's own loiter law, 150 m radius) until the ground station
has identified it and made its first decision (about 0.4 s of sim time; 1.1 s before the
ground station took the heartbeat that comes with the mode ack). ``tools.experiment`` starts
planning at t = 0 with wings level. This tool reproduces the live start in-process, to measure
how much of the live/in-process visibility gap the start-up alone explains::

    python -m tools.late_start --scenario urban1,urban2 --seeds 0-19 --late 0,1 --workers 2

It prints, per run, the visible seconds and the visibility string (``1`` seen, ``.`` unseen,
one character per sample time), then the mean, median and minimum and the number of runs under
90 s and 95 s. ``--set KEY=VALUE`` overrides the planner's config as in ``tools.experiment``.
The planner keeps its wall-clock guard (0.8 Ts per solve), as the live ground station does.
"""

from __future__ import annotations

import argparse
import multiprocessing
from collections.abc import Iterable

import numpy as np

from gcs_planner.planning.methods import make_planner
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tools.cli import parse_seeds, summary_line
from tools.closed_loop.loop import (
    DEFAULT_PLANNER_FACTORY,
    WindReports,
    apply_roll_commands,
    detection_to_fix,
    seed_streams,
    step_sample,
    uav_observations,
)
from tools.closed_loop.planner_config import build_config, parse_set_args
from uavworld.guidance import FleetNav, roll_commands

__all__ = ["late_start_run", "main"]

_NAV_EVERY_TICKS = 5  # the simulator's 10 Hz navigation rate at 50 Hz physics


def late_start_run(scenario_name: str, seed: int, late_s: float, method: str = "cro",
                   loiter_radius_m: float = 150.0, overrides: tuple[tuple[str, str], ...] = ()) -> str:
    """Visibility string of one 100 s run whose planner engages at ``late_s`` (sim seconds).

    ``overrides`` are ``--set`` pairs (``tools.planner_config``) applied to the default config.
    """
    sc = load_scenario(scenario_name)
    world_seed, planner_rng = seed_streams(seed)
    world = World(sc, seed=world_seed)
    # The planner gets the map only; the World alone reads the scenario's truth.
    config = build_config(DEFAULT_PLANNER_FACTORY, method, sc.map, overrides) if overrides else None
    planner = make_planner(method, sc.map, planner_rng, config)
    nav = FleetNav(world.n)
    for i in range(world.n):
        nav.loiter(i, float(world.east[i]), float(world.north[i]), loiter_radius_m)
    ts = sc.timing.sample_time_s
    ticks = int(round(ts / world.dt_phys))
    per_report = max(1, int(round(1.0 / (sc.sensor.report_rate_hz * world.dt_phys))))
    count = 0
    pending = [detection_to_fix(d) for d in world.detections()]
    vis = []
    wind = WindReports(world.n)
    wind.on_tick(world)
    for k in range(int(round(late_s / world.dt_phys))):  # the vehicles fly their own loiter
        if k % _NAV_EVERY_TICKS == 0:
            world.set_roll_commands(roll_commands(nav, world.east, world.north, world.yaw,
                                                  world.airspeed, world.roll_limit))
        world.tick()
        wind.on_tick(world)
        count += 1
        if count % per_report == 0:
            pending += [detection_to_fix(d) for d in world.detections()]
        if count % ticks == 0:
            vis.append(bool(world.visibility().any()))
    while world.t_s < sc.timing.duration_s - 1e-6:
        decision = planner.decide(world.t_s, uav_observations(world, wind), pending)
        apply_roll_commands(world, decision, method)
        pending, count = step_sample(world, ticks, per_report, count, on_tick=wind.on_tick)
        vis.append(bool(world.visibility().any()))
    return "".join("1" if v else "." for v in vis)


def _run(job: tuple[str, int, float, str, tuple[tuple[str, str], ...]]) -> str:
    scenario, seed, late, method, overrides = job
    return late_start_run(scenario, seed, late, method, overrides=overrides)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.late_start", description=summary_line(__doc__))
    ap.add_argument("--scenario", default="urban1", help="scenario name or comma list")
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--late", default="0,1,2", help="comma list of late-start times, sim seconds")
    ap.add_argument("--method", default="cro")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="planner config override, as in tools.experiment (repeatable)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes")
    args = ap.parse_args(argv)
    overrides = parse_set_args(args.set)
    jobs = [(sc, seed, float(late), args.method, overrides) for sc in args.scenario.split(",")
            for seed in parse_seeds(args.seeds) for late in args.late.split(",")]
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            results = pool.imap(_run, jobs)
            visible = _report(jobs, results)
    else:
        visible = _report(jobs, map(_run, jobs))
    v = np.array(visible)
    print(f"{len(v)} runs: visible mean {v.mean():.2f} s, median {np.median(v):.0f}, min {v.min()}, "
          f"runs < 90 s: {int((v < 90).sum())}, runs < 95 s: {int((v < 95).sum())}")
    return 0


def _report(jobs: list[tuple[str, int, float, str, tuple[tuple[str, str], ...]]],
            results: Iterable[str]) -> list[int]:
    out = []
    for (sc, seed, late, _m, _o), v in zip(jobs, results):
        out.append(v.count("1"))
        print(f"{sc} seed {seed} late {late:g} s: visible {v.count('1')} s  {v}", flush=True)
    return out


if __name__ == "__main__":
    raise SystemExit(main())
