"""In-process closed loop with a late start: the fleet loiters on its own before the planner engages.

Live runs (``gcs-planner demo``) start the way ``sim-vehicle`` starts: every vehicle loiters
on its own from its start point (the simulator's own loiter law and centres,
:data:`protocol.arduplane.LOITER_RADIUS_M`, :func:`tools.closed_loop.acquisition.own_loiter_nav`)
until the ground station has identified it and made its first decision, a fraction of a second
to a second of sim time (docs/results/design-notes.md, "Tools"). ``tools.experiment`` starts
planning at t = 0 with wings level. This tool reproduces the live start in-process, to measure
how much of the live/in-process visibility gap the start-up alone explains::

    python -m tools.late_start --scenario urban1,urban2 --seeds 0-19 --late 0,1 --workers 2

It prints, per run, the visible seconds and the visibility string (``1`` seen, ``.`` unseen,
one character per sample time), then the mean, median and minimum and the number of runs under
90 s and 95 s. ``--set KEY=VALUE`` overrides the planner's config as in ``tools.experiment``.
The planner keeps its wall-clock guard (0.8 Ts per solve), as the live ground station does.

**Acquisition** (issue 16): ``--join-at S[,S...]`` runs instead the late joins of
:mod:`tools.campaigns.acquisition`: the fleet loiters on its own until S, the ground station
then starts and the run's duration counts from its first decision; it reports the time to
first fix and every re-acquisition, per run and per map against the physical bound::

    python -m tools.late_start --scenario urban1,urban2 --seeds 0-9 --join-at 20,40,60 --target-origin uniform

``--target-origin uniform`` draws the target's start on the drivable ground independently of
the fleet's (``scenario``, the default, keeps the file's). Those runs have no wall-clock guard.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterable, Sequence

import numpy as np

from gcs_planner.planning.methods import make_planner
from protocol.arduplane import LOITER_RADIUS_M
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tools import cli
from tools.campaigns.acquisition import AcqJob, report_acquisition, run_acquisition_job
from tools.closed_loop import (
    DEFAULT_PLANNER_FACTORY,
    WindReports,
    apply_roll_commands,
    build_config,
    camera_fixes,
    sample_ticks,
    seed_streams,
    step_sample,
    uav_observations,
)
from tools.closed_loop.acquisition import TARGET_ORIGINS, own_loiter_nav
from uavworld.guidance import roll_commands

__all__ = ["late_start_run", "main"]

_NAV_EVERY_TICKS = 5  # the simulator's 10 Hz navigation rate at 50 Hz physics


def late_start_run(scenario_name: str, seed: int, late_s: float, method: str = "cro",
                   loiter_radius_m: float = LOITER_RADIUS_M, overrides: tuple[tuple[str, str], ...] = ()) -> str:
    """Visibility string of one run whose planner engages at ``late_s`` (sim seconds).

    Args:
        scenario_name: built-in name or scenario file.
        seed: run seed (the same world and planner streams as ``tools.experiment``).
        late_s: sim seconds the vehicles loiter before the planner's first decision.
        method: planner method.
        loiter_radius_m: radius of the vehicles' own loiter, m.
        overrides: ``--set`` pairs (:mod:`tools.closed_loop.planner_config`) applied to the
            default config.

    Returns:
        One character per sample time over the scenario's duration: ``1`` seen, ``.`` unseen.
    """
    sc = load_scenario(scenario_name)
    world_seed, planner_rng = seed_streams(seed)
    world = World(sc, seed=world_seed)
    # The planner gets the map only; the World alone reads the scenario's truth.
    config = build_config(DEFAULT_PLANNER_FACTORY, method, sc.map, overrides) if overrides else None
    planner = make_planner(method, sc.map, planner_rng, config)
    nav = own_loiter_nav(world, loiter_radius_m)
    ticks, per_report = sample_ticks(sc, world)
    count = 0
    pending = camera_fixes(world)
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
            pending += camera_fixes(world)
        if count % ticks == 0:
            vis.append(bool(world.visibility().any()))
    while world.t_s < sc.timing.duration_s - 1e-6:
        decision = planner.decide(world.t_s, uav_observations(world, wind), pending)
        apply_roll_commands(world, decision, method)
        pending, count = step_sample(world, ticks, per_report, count, on_tick=wind.on_tick)
        vis.append(bool(world.visibility().any()))
    return "".join("1" if v else "." for v in vis)


def _run(job: tuple[str, int, float, str, tuple[tuple[str, str], ...]]) -> str:
    """:func:`late_start_run` of one job (top-level: a pool's workers call it)."""
    scenario, seed, late, method, overrides = job
    return late_start_run(scenario, seed, late, method, overrides=overrides)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.late_start`` with ``argv``; prints one line per run and the totals."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--scenario", default="urban1", help="scenario name or comma list (default urban1)")
    ap.add_seeds("0")
    ap.add_argument("--late", type=cli.arg_type(cli.parse_times), default="0,1,2", metavar="T[,T...]",
                    help="comma list of late-start times, sim seconds (default 0,1,2)")
    ap.add_argument("--join-at", type=cli.arg_type(cli.parse_times), default=None, metavar="S[,S...]",
                    help="acquisition runs: the ground station joins at these sim times (module docstring)")
    ap.add_argument("--target-origin", choices=TARGET_ORIGINS, default="scenario",
                    help="with --join-at: the file's target start or one drawn on the drivable ground")
    ap.add_argument("--method", default="cro", help="planner method (default cro)")
    ap.add_overrides("planner config override, as in tools.experiment (repeatable)")
    ap.add_workers()
    args = ap.parse_args(argv)
    overrides = tuple(args.overrides)
    if args.join_at is not None:
        acq: list[AcqJob] = [(sc, seed, join, args.method, overrides, args.target_origin)
                             for sc in cli.comma_list(args.scenario) for join in args.join_at for seed in args.seeds]
        if args.workers > 1:
            with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
                report_acquisition(acq, pool.imap(run_acquisition_job, acq))
        else:
            report_acquisition(acq, map(run_acquisition_job, acq))
        return 0
    jobs = [(sc, seed, late, args.method, overrides) for sc in cli.comma_list(args.scenario)
            for seed in args.seeds for late in args.late]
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
    """Print each run's line as its result comes in; returns the visible seconds of each."""
    out = []
    for (sc, seed, late, _m, _o), v in zip(jobs, results):
        out.append(v.count("1"))
        print(f"{sc} seed {seed} late {late:g} s: visible {v.count('1')} s  {v}", flush=True)
    return out


if __name__ == "__main__":
    cli.run(main)
