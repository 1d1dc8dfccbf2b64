"""Compare target-estimator variants against the simulator's true route.

``python -m tools.bench_estimator [--scenarios urban1,urban2] [--seeds 0-4] [--duration 100]``

Fix streams are recorded once per (scenario, seed) from a closed loop on
``sim_vehicle.world.World`` flown by a planner (``--recorder``, default CRO with 2000
evaluations per decision, so the streams have the occlusion gaps of a tracking planner, not of
a lost target); the detections are those of ``World.detections()`` at the sensor's report
rate. Every variant then replays the same streams. Metrics, over the decision instants (1 per
sample time) whose last fix is at most ``MAX_GAP_STEPS`` old (a target lost for longer is a
planner failure, not an estimator property; the count excluded is printed):

* ``pos_rmse``: filtered position at t_k vs the true target position at t_k;
* ``pred5_rmse``: the 5-step forecast made at t_k vs the truth at t_k + 5 Ts;
* ``gap_pos_rmse``: position RMSE over the instants with no fix in the last sample time;
* ``turn_pred5_rmse``: 5-step forecast RMSE over the instants within 5 s before a route turn
  (the target changes heading by more than 20 deg between t_k and t_k + 5 Ts).

Prints a Markdown table.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from gcs_planner.contract import TargetFix
from gcs_planner.planning.methods import default_config, make_planner
from gcs_planner.tracking.estimator import EstimatorConfig, TargetEstimator
from sim_vehicle.scenario import load_scenario
from sim_vehicle.world import World
from tools import cli
from tools.closed_loop import (
    apply_roll_commands,
    camera_fixes,
    sample_ticks,
    step_sample,
    uav_observations,
)
from uavworld.angles import wrap_pi

__all__ = ["HORIZON", "MAX_GAP_STEPS", "VARIANTS", "main", "record", "replay"]

#: Forecast steps scored (``pred5_rmse``).
HORIZON = 5
#: Instants whose last fix is older than this many sample times are excluded (a lost target).
MAX_GAP_STEPS = 5

#: The estimator variants compared, by table label.
VARIANTS: dict[str, EstimatorConfig] = {
    "ca sigma_a=1.5 (docs/method.md §5)": EstimatorConfig(model="ca", sigma_a_mps2=1.5, use_fix_velocity=False),
    "ca sigma_a=0.5": EstimatorConfig(model="ca", sigma_a_mps2=0.5, use_fix_velocity=False),
    "ca sigma_a=1.5 +vel": EstimatorConfig(model="ca", sigma_a_mps2=1.5, use_fix_velocity=True),
    "ca sigma_a=0.5 +vel (default)": EstimatorConfig(model="ca", sigma_a_mps2=0.5, use_fix_velocity=True),
    "imm cv/ca": EstimatorConfig(model="imm", use_fix_velocity=False),
    "imm cv/ca +vel": EstimatorConfig(model="imm", use_fix_velocity=True),
}


def record(scenario_name: str, seed: int, duration_s: float,
           recorder: str = "cro") -> tuple[list[list[TargetFix]], np.ndarray, np.ndarray, float]:
    """Fly one recording loop with the ``recorder`` planner (2000 evaluations, no wall-clock guard).

    The loop runs :data:`HORIZON` samples past ``duration_s``, so every scored instant has the
    truth its forecast is compared with.

    Returns:
        (fix batches, one per decision; true target positions (K, 2), m, and velocities (K, 2),
        m/s, at each decision time; the sample time Ts, s).
    """
    sc = load_scenario(scenario_name)
    world = World(sc, seed=seed)
    cfg = replace(default_config(recorder, sc.map), max_evals=2000, max_time_s=None)
    planner = make_planner(recorder, sc.map, np.random.default_rng(seed), cfg)
    ts = sc.timing.sample_time_s
    ticks, per_report = sample_ticks(sc, world)
    n = int(round(duration_s / ts)) + HORIZON
    batches: list[list[TargetFix]] = []
    truth_p, truth_v = [], []
    pending = camera_fixes(world)
    count = 0
    for _ in range(n):
        p, v = world.target_state()
        truth_p.append(p.copy())
        truth_v.append(v.copy())
        batches.append(pending)
        d = planner.decide(world.t_s, uav_observations(world), pending)
        apply_roll_commands(world, d, planner.method)
        pending, count = step_sample(world, ticks, per_report, count)
    return batches, np.array(truth_p), np.array(truth_v), ts


def replay(cfg: EstimatorConfig, batches: list[list[TargetFix]], truth_p: np.ndarray, truth_v: np.ndarray,
           ts: float) -> dict[str, list[float]]:
    """Run one estimator over a recording (:func:`record`); the errors (m) by metric.

    Returns:
        ``pos``, ``pred``, ``gap``, ``turn``: the errors entering each RMSE; ``lost``: one entry
        per instant excluded for a fix older than :data:`MAX_GAP_STEPS`.
    """
    est = TargetEstimator(cfg)
    n = len(batches) - HORIZON
    out: dict[str, list[float]] = {"pos": [], "pred": [], "gap": [], "turn": [], "lost": []}
    for k in range(len(batches)):
        est.update(batches[k], k * ts)
        if k >= n or not est.initialised:
            continue
        if est.gap_steps(k * ts) > MAX_GAP_STEPS:
            out["lost"].append(1.0)
            continue
        e = float(np.hypot(*(est.x[:2] - truth_p[k])))
        xs, _ = est.horizon(HORIZON, ts)
        ep = float(np.hypot(*(xs[-1, :2] - truth_p[k + HORIZON])))
        out["pos"].append(e)
        out["pred"].append(ep)
        if not batches[k]:
            out["gap"].append(e)
        h0 = math.atan2(*truth_v[k][::-1])
        h1 = math.atan2(*truth_v[k + HORIZON][::-1])
        if abs(float(wrap_pi(h1 - h0))) > math.radians(20):
            out["turn"].append(ep)
    return out


def _rmse(a: list[float]) -> float:
    """Root mean square of ``a`` (nan if empty)."""
    return float(np.sqrt(np.mean(np.square(a)))) if a else math.nan


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m tools.bench_estimator`` with ``argv``; prints the Markdown table."""
    ap = cli.ToolParser(__name__, __doc__)
    ap.add_argument("--scenarios", default="urban1,urban2", help="comma list (default urban1,urban2)")
    ap.add_seeds("0-4")
    ap.add_argument("--duration", type=float, default=100.0, help="sim seconds scored per recording (default 100)")
    ap.add_argument("--recorder", default="cro", help="planner flying the recording loop (default cro)")
    args = ap.parse_args(argv)
    seeds = args.seeds
    print(f"fix streams: {args.recorder} closed loop, seeds {','.join(map(str, seeds))}, {args.duration:g} s; "
          f"instants with a fix older than {MAX_GAP_STEPS} steps excluded")
    print()
    print("| scenario | estimator | pos RMSE m | 5-step pred RMSE m | gap pos RMSE m | pre-turn 5-step RMSE m | excluded |")
    print("|---|---|---|---|---|---|---|")
    for name in cli.comma_list(args.scenarios):
        streams = [record(name, s, args.duration, args.recorder) for s in seeds]
        sc = load_scenario(name)
        for label, cfg in VARIANTS.items():
            # The estimator's nominal speed stays its own setting (the truth's speed is not
            # known to a ground station); only the sample time comes from the map.
            cfg = replace(cfg, sample_time_s=sc.timing.sample_time_s)
            acc: dict[str, list[float]] = {"pos": [], "pred": [], "gap": [], "turn": [], "lost": []}
            for st in streams:
                r = replay(cfg, *st)
                for k in acc:
                    acc[k].extend(r[k])
            print(f"| {name} | {label} | {_rmse(acc['pos']):.2f} | {_rmse(acc['pred']):.2f} | "
                  f"{_rmse(acc['gap']):.2f} (n={len(acc['gap'])}) | {_rmse(acc['turn']):.2f} (n={len(acc['turn'])}) | "
                  f"{len(acc['lost'])} |")
    return 0


if __name__ == "__main__":
    cli.run(main)
