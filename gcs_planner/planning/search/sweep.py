"""The sweep: each UAV flies the heading whose next seconds of flight see the most belief mass.

[ours] The goal search (:meth:`gcs_planner.planning.search.searcher.Searcher`'s goals) loiters
each UAV on a tight circle about a goal: its camera keeps re-seeing the ground it has cleared,
so a fleet sweeps far less than the ``N x 2 r x v`` of ground per second its cameras could
(docs/results/acquisition.md). The sweep is a receding-horizon coverage plan instead. Every
decision, each UAV in system-id order:

- rolls out ``sweep_headings`` candidate headings (evenly spaced, plus its present heading and
  the heading to its best far goal) for ``sweep_horizon_s`` at 1 s steps: the vehicle turns
  onto the heading with its own heading law (:func:`uavworld.guidance.goto_roll`'s gain) and
  holds it (Dubins steps);
- scores each path by the belief mass its camera would see for the first time along it, what
  the view table (:class:`gcs_planner.planning.search.belief.ViewTable`) says a camera above the
  goal point nearest each step sees, discounted by ``sweep_discount`` per second (mass soon is
  worth more: it may move);
- flies the first roll of the best path, or keeps the heading it flew while that still scores
  ``keep_goal_ratio`` of the best (no dithering); the mass that path sees is then taken out for
  the later UAVs, so the fleet spreads over the map without being told where;
- the mass nearer to another UAV than to this one (the UAVs' Voronoi cells now) counts
  ``sweep_others_weight`` of its value, so that each UAV first clears its own part of the map
  rather than the fleet herding towards the richest one and leaving pockets behind it;
- the mass within a footprint radius of the map's edge counts ``sweep_edge_weight`` times its
  value: a strip along the edge that the sweep passes by is a pocket only a deliberate pass
  along the edge clears;
- when no path sees ``sweep_min_gain`` of the mass within the horizon (the ground near the UAV
  is cleared), it heads for its far goal: the goal point maximising
  ``M / (1 + d / (v T))`` (the goal search's score, ``T`` = ``travel_time_s``).

Steps beyond the map's area (by more than a goal step) see nothing. Pure numpy, no I/O.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.search.belief import ViewTable
from uavworld.angles import wrap_pi
from uavworld.arrays import F64
from uavworld.dynamics import GRAVITY_MPS2, dubins_step
from uavworld.guidance import K_HEADING
from uavworld.map import CityMap

__all__ = ["SweepSettings", "sweep_plan"]


class SweepSettings(Protocol):
    """The settings the sweep reads (:class:`gcs_planner.planning.search.searcher.SearchConfig`)."""

    @property
    def sweep_headings(self) -> int:
        """Candidate headings, evenly spaced."""
    @property
    def sweep_horizon_s(self) -> float:
        """Look-ahead, s."""
    @property
    def sweep_discount(self) -> float:
        """Discount of the mass seen per second."""
    @property
    def sweep_min_gain(self) -> float:
        """Least share of the mass a path must see (else the far goal)."""
    @property
    def sweep_others_weight(self) -> float:
        """Weight of the mass nearer to another UAV than to this one (1: no partition)."""

    @property
    def sweep_edge_weight(self) -> float:
        """Weight of the mass within a footprint radius of the map's edge (1: none)."""

    @property
    def travel_time_s(self) -> float:
        """T of the far goal's score, s."""
    @property
    def keep_goal_ratio(self) -> float:
        """Keep the heading flown while it scores this share of the best."""


def _goal_index(view: ViewTable, city: CityMap, pts: F64) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """(flat goal index, inside) of points (..., 2): the nearest goal point, and whether it is near the area."""
    a = city.area
    gx = np.unique(view.goals_xy[:, 0])
    gy = np.unique(view.goals_xy[:, 1])
    sx = a.width_m / gx.size
    sy = a.height_m / gy.size
    i = np.floor((pts[..., 0] - a.x_min) / sx).astype(np.intp)
    j = np.floor((pts[..., 1] - a.y_min) / sy).astype(np.intp)
    inside = (i >= -1) & (i <= gx.size) & (j >= -1) & (j <= gy.size)
    idx = np.clip(i, 0, gx.size - 1) * gy.size + np.clip(j, 0, gy.size - 1)
    return idx, inside


def _rollouts(fleet: FleetState, i: int, headings: F64, steps: int) -> tuple[F64, F64]:
    """(positions (K, steps, 2), first rolls (K,)) of UAV i turning onto each heading and holding it."""
    k = headings.size
    e = np.full(k, fleet.east[i])
    n = np.full(k, fleet.north[i])
    psi = np.full(k, fleet.yaw[i])
    v = np.full(k, fleet.airspeed[i])
    lim = float(fleet.roll_limit[i])
    out = np.empty((k, steps, 2))
    first = np.zeros(k)
    for s in range(steps):
        roll = np.clip(np.arctan(v * K_HEADING * wrap_pi(headings - psi) / GRAVITY_MPS2), -lim, lim)
        if s == 0:
            first = roll
        e, n, psi = dubins_step(e, n, psi, roll, v, 1.0)
        out[:, s, 0], out[:, s, 1] = e, n
    return out, first


def sweep_plan(view: ViewTable, city: CityMap, cells: F64, p_support: F64, fleet: FleetState, active: list[int],
               cfg: SweepSettings, previous: dict[int, float]) -> tuple[dict[int, float], dict[int, float],
                                                                         dict[int, tuple[float, float]]]:
    """(roll by sysid, heading flown by sysid, goal point by sysid) of the sweep (module docstring).

    ``cells`` (M, 2) are the belief's support cells (the columns of the view table),
    ``p_support`` (M,) the belief on them, ``previous`` the headings flown at the last decision
    (by sysid).
    """
    remaining = np.asarray(p_support, dtype=np.float64).copy()
    owner = None
    if cells is not None and len(active) > 1 and cfg.sweep_others_weight < 1.0:
        d2 = [(cells[:, 0] - fleet.east[i]) ** 2 + (cells[:, 1] - fleet.north[i]) ** 2 for i in active]
        owner = np.asarray(active)[np.argmin(np.vstack(d2), axis=0)]
    if cfg.sweep_edge_weight != 1.0 and active:
        a = city.area
        edge = np.minimum.reduce([cells[:, 0] - a.x_min, a.x_max - cells[:, 0], cells[:, 1] - a.y_min,
                                  a.y_max - cells[:, 1]])
        reach = float(fleet.alt[active[0]] * fleet.tan_fov[active[0]])
        remaining = remaining * np.where(edge < reach, cfg.sweep_edge_weight, 1.0)
    steps = max(1, int(math.ceil(cfg.sweep_horizon_s)))
    weights = cfg.sweep_discount ** np.arange(steps)
    rolls: dict[int, float] = {}
    headings: dict[int, float] = {}
    goals: dict[int, tuple[float, float]] = {}
    base = 2.0 * math.pi * np.arange(cfg.sweep_headings) / cfg.sweep_headings
    for i in sorted(active, key=lambda k: fleet.sysids[k]):
        sysid = fleet.sysids[i]
        total = float(remaining.sum())
        # The far goal: the goal search's score over the view table.
        mass = view.mass(remaining)
        d = np.hypot(view.goals_xy[:, 0] - fleet.east[i], view.goals_xy[:, 1] - fleet.north[i])
        far = int(np.argmax(mass / (1.0 + d / (float(fleet.airspeed[i]) * cfg.travel_time_s))))
        fx, fy = view.goals_xy[far]
        to_far = math.atan2(fx - fleet.east[i], fy - fleet.north[i])
        prev = previous.get(sysid)
        cand = np.r_[base, fleet.yaw[i], to_far, [] if prev is None else [prev]]
        pos, first = _rollouts(fleet, i, cand, steps)
        worth = remaining if owner is None else remaining * np.where(owner == i, 1.0, cfg.sweep_others_weight)
        idx, inside = _goal_index(view, city, pos)
        covered = np.zeros((cand.size, remaining.size), dtype=bool)
        gain = np.zeros(cand.size)
        for s in range(steps):
            rows = view.seen[idx[:, s]] & inside[:, s, None]
            new = rows & ~covered
            gain += weights[s] * (new.astype(np.float64) @ worth)
            covered |= rows
        best = int(np.argmax(gain))
        if prev is not None and gain[-1] >= cfg.keep_goal_ratio * gain[best]:
            best = cand.size - 1
        if not gain[best] >= cfg.sweep_min_gain * float(worth.sum() if owner is not None else total):
            best = cfg.sweep_headings + 1  # the far goal
            goals[sysid] = (float(fx), float(fy))
        else:
            end = pos[best, -1]
            goals[sysid] = (float(end[0]), float(end[1]))
        rolls[sysid] = float(first[best])
        headings[sysid] = float(cand[best])
        remaining[covered[best]] = 0.0
    return rolls, headings, goals
