"""Shared helpers for the planner-core unit tests (fleets, fixes, a short closed loop)."""

from __future__ import annotations

import math

import numpy as np

from gcs_planner.contract import TargetFix, UavObs
from gcs_planner.planning.fleet_state import FleetState

ROLL_LIMIT = math.radians(45.0)


def fleet(east, north, yaw, roll=None, airspeed=30.0, alt=200.0, roll_limit=ROLL_LIMIT, tan_fov=1.0):
    """A FleetState from per-UAV lists (scalars broadcast)."""
    e = np.asarray(east, dtype=float)
    n = e.size

    def b(v):
        return np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()

    return FleetState(
        sysids=tuple(range(1, n + 1)), east=e.copy(), north=b(north), yaw=b(yaw),
        roll=b(0.0 if roll is None else roll), airspeed=b(airspeed), alt=b(alt),
        roll_limit=b(roll_limit), tan_fov=b(tan_fov),
    )


def uav_obs(sysid, east, north, yaw=0.0, roll=0.0, roll_limit=ROLL_LIMIT):
    """One UavObs with the scenario defaults (30 m/s, 200 m, 45 deg cone)."""
    return UavObs(sysid=sysid, east=east, north=north, alt_m=200.0, yaw_rad=yaw, roll_rad=roll,
                  airspeed_mps=30.0, roll_limit_rad=roll_limit, tan_fov=1.0)


def fix(t, pos, vel=None, h_acc=5.0, sysid=1):
    """One TargetFix."""
    return TargetFix(sysid=sysid, t_s=float(t), position=np.asarray(pos, dtype=float),
                     velocity=None if vel is None else np.asarray(vel, dtype=float), h_acc_m=h_acc,
                     vel_acc_mps=1.0)


def run_loop(scenario, planner, seconds, seed=0):
    """Closed loop on the sim World (as tools.closed_loop does): (visible rows, min separation)."""
    from sim_vehicle.world import World
    from tools.closed_loop import (
        apply_roll_commands,
        camera_fixes,
        sample_ticks,
        step_sample,
        uav_observations,
    )

    world = World(scenario, seed=seed)
    pending = camera_fixes(world)
    ticks, per_report = sample_ticks(scenario, world)
    visible_rows, min_sep, count = 0, math.inf, 0

    def track(w):
        nonlocal min_sep
        xy = w.positions[:, :2]
        for a in range(w.n):
            for b in range(a + 1, w.n):
                min_sep = min(min_sep, float(np.hypot(*(xy[a] - xy[b]))))

    for _ in range(seconds):
        d = planner.decide(world.t_s, uav_observations(world), pending)
        apply_roll_commands(world, d, planner.method)
        pending, count = step_sample(world, ticks, per_report, count, on_tick=track)
        visible_rows += int(world.visibility().any())
    return visible_rows, min_sep


def cfunc_cost(problem, X):
    """(n,) costs of the rows of X through the compiled cfunc, called from numba as CRO's engine calls it."""
    from numba import njit

    from gcs_planner.planning.cost_cfunc import horizon_kernel

    @njit
    def call(k, X, f, args):
        k(X, f, *args)

    cfunc, args = horizon_kernel(problem)
    X = np.ascontiguousarray(X, dtype=np.float64)
    f = np.zeros(X.shape[0])
    call(cfunc, X, f, args)
    return f
