"""In-process runs that engage late with an operator's cue: ``python -m tools.campaigns.cue_start``.

The fleet loiters on its own until ``--join S`` of sim time (as a ground station joining a
running world: :mod:`tools.campaigns.late_start`), then the planner engages with an operator's
cue (:meth:`gcs_planner.planning.search.searcher.Searcher.cue`, what ``gcs-planner --cue``, the
MQTT ``cue`` and a MAVLink ROI give the live planner): a position within ``--radius`` R of the
target's true position at the join, the offset drawn uniformly over the disc of radius R from
the run's own generator (``numpy.random.default_rng([seed, CUE_STREAM])``; redrawn when it falls
in a building or off the map, as a cue there is refused). The offset is the experiment's
setting; the planner gets only the cue::

    python -m tools.campaigns.cue_start --scenario urban1,urban2 --seeds 0-9 --join 20 --radius 150

Per run: the first fix after the join (sim seconds from the join), and the share of the
remaining time, from that fix to the end, with the target in view (truth: any camera sees it,
one sample per Ts); then the totals: runs with a fix within 10 s, the median and minimum share.

The physical bound of each run's first fix (``bound_s``, an analysis of the truth, never given to
the planner): at the join the nearest UAV is ``d`` from the target, so no footprint of radius
``r`` can hold the target before ``(d - r) / (v + u)`` (``v`` the airspeed, ``u`` the target's
speed then, as if the two drove straight at each other; occlusion and the turn onto the target
ignored). A run whose bound exceeds 10 s cannot meet "a first fix within 10 s" whatever plans.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Sequence

import numpy as np

from gcs_planner.contract import TargetFix
from gcs_planner.cue import CueDesk, CueError
from gcs_planner.planning.methods import make_planner
from protocol.frames import GeoOrigin
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tools import cli
from tools.closed_loop import (
    WindReports,
    apply_roll_commands,
    camera_fixes,
    sample_ticks,
    seed_streams,
    step_sample,
    uav_observations,
)
from tools.closed_loop.acquisition import fly_own_loiter

__all__ = ["CUE_STREAM", "cue_start_run", "draw_cue", "main"]

#: The second word of the cue offset's seed (``default_rng([seed, CUE_STREAM])``), apart from the run's streams.
CUE_STREAM = 0xC0E


def draw_cue(desk: CueDesk, target_xy: tuple[float, float], radius_m: float,
             rng: np.random.Generator) -> tuple[float, float]:
    """A cue uniform in the disc of ``radius_m`` about ``target_xy`` that ``desk`` accepts (50 draws at most).

    Raises:
        RuntimeError: no acceptable point in 50 draws.
    """
    for _ in range(50):
        r = radius_m * math.sqrt(float(rng.random()))
        a = 2.0 * math.pi * float(rng.random())
        x, y = target_xy[0] + r * math.cos(a), target_xy[1] + r * math.sin(a)
        try:
            desk.check(x, y, radius_m, "experiment")
        except CueError:
            continue
        return x, y
    raise RuntimeError(f"no acceptable cue within {radius_m} m of {target_xy}")


def cue_start_run(scenario_name: str, seed: int, join_s: float, radius_m: float,
                  method: str = "cro", cue: bool = True) -> dict[str, float | int | str | None]:
    """One run: loiter until ``join_s``, then plan from a cue within ``radius_m`` of the target (module doc).

    ``cue`` False: the same run without the cue (the baseline; the offset is drawn all the same).
    """
    sc = load_scenario(scenario_name)
    world_seed, planner_rng = seed_streams(seed)
    world = World(sc, seed=world_seed)
    planner = make_planner(method, sc.map, planner_rng)
    ticks, per_report = sample_ticks(sc, world)
    wind = WindReports(world.n)
    wind.on_tick(world)
    camera_fixes(world)  # the cameras report from t = 0 (the same detection draws as every late start)
    # the vehicles fly their own loiter; a ground station that joins then hears only what comes next
    _, count = fly_own_loiter(world, join_s, per_report, sc.timing.sample_time_s, 0, wind.on_tick, camera_fixes)
    pending: list[TargetFix] = []
    seen_at_join = bool(world.visibility().any())
    tgt, tvel = world.target_state()
    d_min = float(np.min(np.hypot(world.east - tgt[0], world.north - tgt[1])))
    bound = max(0.0, d_min - sc.map.footprint_radius_m) / (float(np.max(world.airspeed)) + float(np.hypot(*tvel)))
    o = sc.map.origin
    desk = CueDesk(sc.map, GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m))
    cx, cy = draw_cue(desk, (float(tgt[0]), float(tgt[1])), radius_m, np.random.default_rng([seed, CUE_STREAM]))
    what = planner.searcher.cue(cx, cy, radius_m, world.t_s) if cue and hasattr(planner, "searcher") else "none"
    t_join = world.t_s
    first_fix: float | None = None
    vis: list[bool] = []
    while world.t_s < sc.timing.duration_s - 1e-6:
        if pending and first_fix is None:
            first_fix = world.t_s - t_join
        decision = planner.decide(world.t_s, uav_observations(world, wind), pending)
        apply_roll_commands(world, decision, method)
        pending, count = step_sample(world, ticks, per_report, count, on_tick=wind.on_tick)
        vis.append(bool(world.visibility().any()))
    Ts = sc.timing.sample_time_s
    after = vis[int(round(first_fix / Ts)):] if first_fix is not None else []
    return {"scenario": sc.name, "seed": seed, "join_s": join_s, "radius_m": radius_m,
            "cue_offset_m": round(math.hypot(cx - float(tgt[0]), cy - float(tgt[1])), 1), "cue": what,
            "seen_at_join": int(seen_at_join), "bound_s": round(bound, 1), "first_fix_s": first_fix,
            "in_view_after_fix": (sum(after) / len(after)) if after else None,
            "visible_s": Ts * sum(vis), "span_s": Ts * len(vis)}


def _run(job: tuple[str, int, float, float, str, bool]) -> dict[str, float | int | str | None]:
    """:func:`cue_start_run` of one job (top-level: a pool's workers call it)."""
    return cue_start_run(*job)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the cue campaign with ``argv``; prints one line per run and the totals."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--scenario", default="urban1,urban2", help="scenario names, comma list (default urban1,urban2)")
    ap.add_seeds("0-9")
    ap.add_argument("--join", type=cli.arg_type(cli.parse_times), default="20", metavar="S[,S...]",
                    help="sim seconds the fleet loiters before the planner engages (default 20)")
    ap.add_argument("--radius", type=float, default=150.0, help="the cue's radius, m (default 150)")
    ap.add_argument("--method", default="cro", help="planner method (default cro)")
    ap.add_argument("--no-cue", action="store_true", help="the same runs without the cue (the baseline)")
    ap.add_workers()
    args = ap.parse_args(argv)
    jobs = [(sc, seed, join, args.radius, args.method, not args.no_cue) for sc in cli.comma_list(args.scenario)
            for join in args.join for seed in args.seeds]
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            rows = list(pool.imap(_run, jobs))
    else:
        rows = [_run(j) for j in jobs]
    for r in rows:
        ff = "never" if r["first_fix_s"] is None else f"{r['first_fix_s']:.0f} s"
        share = "n/a" if r["in_view_after_fix"] is None else f"{100 * float(r['in_view_after_fix']):.1f} %"
        print(f"{r['scenario']} seed {r['seed']} join {r['join_s']:g} s: cue {r['cue_offset_m']:.0f} m off "
              f"({r['cue']}), seen at join {r['seen_at_join']}, first fix after {ff} (bound {r['bound_s']:.0f} s), "
              f"in view after it {share}, "
              f"visible {r['visible_s']:.0f} of {r['span_s']:.0f} s", flush=True)
    fixed = [r for r in rows if r["first_fix_s"] is not None]
    shares = np.array([float(r["in_view_after_fix"]) for r in fixed if r["in_view_after_fix"] is not None])
    within = sum(1 for r in fixed if float(r["first_fix_s"] or 0.0) <= 10.0)
    possible = sum(1 for r in rows if float(r["bound_s"] or 0.0) <= 10.0)
    print(f"first fix within 10 s physically possible (bound <= 10 s) in {possible} of {len(rows)} runs")
    print(f"{len(rows)} runs: first fix within 10 s in {within}, never in {len(rows) - len(fixed)}; in view after "
          f"the first fix: median {100 * np.median(shares):.1f} %, min {100 * shares.min():.1f} %, "
          f">= 97 % in {int((shares >= 0.97).sum())} of {len(shares)}" if shares.size else f"{len(rows)} runs, no fix")
    return 0


if __name__ == "__main__":
    cli.run(main)
