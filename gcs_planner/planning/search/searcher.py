"""What the fleet flies while the ground station has no usable target estimate: the search.

[ours] The paper's planner needs a target estimate; before the first camera fix (a target that
starts hidden by buildings or outside every footprint) it has nothing to optimise, and after a
long loss its estimate is a straight-line extrapolation through blocks. Holding the current
roll flies a UAV that starts wings-level straight out of the map (docs/results/design-notes.md,
"The search"). Two searches (``SearchConfig.mode``):

**"belief"** (default, :class:`Searcher`): a probability grid over the free ground
(:mod:`gcs_planner.planning.search.belief`) cleared by what the cameras see. Every decision, each UAV in
system-id order is given a goal: the cell maximising ``M(c) / (1 + d(c) / (v T))``, ``M(c)`` the
belief mass within the UAV's footprint radius of ``c`` (what a camera overhead would cover),
``d`` its distance from the UAV, ``v`` its airspeed and ``T`` = ``travel_time_s`` (a near goal
is worth more than a slightly richer far one); the mass a goal covers is then taken out for the
later UAVs, and goals closer than two loiter radii plus the separation to an earlier goal are
excluded, so the fleet spreads. A UAV keeps its previous goal while that is still worth
``keep_goal_ratio`` of the best (no dithering between equal goals). It loiters, clockwise, on a
circle of the loiter radius around its goal (:func:`uavworld.guidance.loiter_roll`; the goal
moves on as the cameras clear the mass there, which gives a sweep). Separation guard: each
UAV's roll is held over ``guard_steps`` sample times and rolled out (Dubins arcs); when it would
come closer than ``guard_factor`` x the map's minimum separation to a UAV already decided (or
an obstacle row), it takes instead the roll of seven, evenly spaced over the roll range, that
keeps the largest distance. The search starts with the uniform prior before the first fix
("prior", from the ``prior`` of :class:`SearchConfig`) and with the estimator's Gaussian when no
fix came for ``lost_after_s`` ("lost").

**"ring"** (the first version, kept for comparison): each UAV loiters, clockwise, on its own
circle around a point of a ring about the map's centre:

- centre i: the area centre + ``ring`` x (cos, sin)(2 pi i / N + pi/2), ``ring`` =
  :data:`RING_FRACTION` x min(width, height) (UAVs ordered by system id, so the assignment is
  stable);
- radius: the camera footprint radius h tan(theta) (the circle's footprints sweep an annulus of
  twice that width), at least :data:`MIN_RADIUS_FACTOR` x the minimum turn radius v^2 / (g tan
  roll_limit), and shrunk when neighbouring circles would come closer than the map's
  ``min_separation_m`` (never below that turn-radius floor);
- the roll command: :func:`uavworld.guidance.loiter_roll` (the vehicle's own loiter law),
  held over the horizon (the planner replans every sample time anyway).

Either search ends at the next fix: from then on the estimator predicts the target (through
short occlusions too) and the planner's own law (RHC cost, LGVF) takes over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.search.belief import TargetBelief, ViewTable
from gcs_planner.planning.search.sweep import sweep_plan
from gcs_planner.tracking.estimator import TargetEstimator
from uavworld.arrays import F64
from uavworld.dynamics import GRAVITY_MPS2, dubins_step
from uavworld.guidance import loiter_roll
from uavworld.map import CityMap

__all__ = ["MIN_RADIUS_FACTOR", "RING_FRACTION", "SearchConfig", "Searcher", "belief_grid", "search_circles", "search_mode", "search_rolls"]

#: Ring of the search centres, as a fraction of the map's shorter side.
RING_FRACTION = 0.3
#: Richest belief cells a search decision hands to the viewers (``info["search_cells"]``).
SHOWN_CELLS = 300
#: Search circles are at least this many minimum turn radii.
MIN_RADIUS_FACTOR = 1.2


def search_circles(city: CityMap, fleet: FleetState) -> tuple[F64, F64, F64]:
    """(cx, cy, radius), each (N,), of the UAVs' search circles (fleet order = sysid order)."""
    n = len(fleet.sysids)
    a = city.area
    ring = RING_FRACTION * min(a.width_m, a.height_m)
    order = np.argsort(np.asarray(fleet.sysids))
    slot = np.empty(n, dtype=np.int64)
    slot[order] = np.arange(n)
    ang = 2.0 * math.pi * slot / max(n, 1) + 0.5 * math.pi
    cx0, cy0 = a.center
    cx = cx0 + (ring * np.cos(ang) if n > 1 else np.zeros(n))
    cy = cy0 + (ring * np.sin(ang) if n > 1 else np.zeros(n))
    r_min = fleet.airspeed**2 / (GRAVITY_MPS2 * np.tan(np.maximum(fleet.roll_limit, 1e-3)))
    floor = MIN_RADIUS_FACTOR * r_min
    radius = np.maximum(fleet.alt * fleet.tan_fov, floor)
    if n > 1:
        chord = 2.0 * ring * math.sin(math.pi / n)  # neighbouring centres
        fit = 0.5 * (chord - city.vehicle.min_separation_m)
        radius = np.maximum(np.minimum(radius, fit), floor)
    return cx, cy, radius


def search_rolls(city: CityMap, fleet: FleetState) -> F64:
    """(N,) roll commands (rad) of the search loiter for the fleet now."""
    cx, cy, radius = search_circles(city, fleet)
    return loiter_roll(fleet.east, fleet.north, fleet.yaw, fleet.airspeed, cx, cy, radius, fleet.roll_limit)


@dataclass(frozen=True)
class SearchConfig:
    """Search settings (ground-station settings; see the module docstring).

    Attributes:
        mode: "belief" (probability grid, default) or "ring" (fixed circles, prior search only).
        lost_after_s: seconds without a fix after which the planner gives up tracking the stale
            estimate and searches from it ("lost"); ``inf`` never does (belief mode only).
        prior: the belief before the first fix: "uniform" (default: no cue, the target is
            anywhere on the map's drivable ground, uniform over the belief's support) or "fleet"
            (an operator's setting: a Gaussian of std ``prior_std_m`` about the fleet's centroid
            when the search starts, for a fleet that was sent to where the target was reported;
            the default before issue 16, which suited the scenario families' habit of starting
            the target near the fleet).
        prior_std_m: std of the "fleet" prior, metres.
        cell_m, street_margin_m, p_miss, spread, floor: the belief grid
            (:class:`gcs_planner.planning.search.belief.TargetBelief`).
        goal_value: what a goal is worth: "view" (default) the belief mass a camera above it would
            see past the buildings (:class:`gcs_planner.planning.search.belief.ViewTable`, goal points every
            ``goal_step_m``, computed once per map at the first search), or "disc" the mass
            inside its footprint radius (belief cells as goal points; no occlusion).
        goal_step_m: spacing of the "view" goal points, metres.
        travel_time_s: T of the goal score.
        keep_goal_ratio: keep the previous goal while it scores at least this share of the best.
        guard_steps, guard_factor: the separation guard (steps held, share of the minimum
            separation).
        prior_plan, lost_plan: what the fleet flies in the prior and the lost search: "sweep"
            (:mod:`gcs_planner.planning.search.sweep`, the prior's default) or "goals" (loiter
            about the goals above, the lost search's default and the only plan before issue 16).
        sweep_headings, sweep_horizon_s, sweep_discount, sweep_min_gain, sweep_others_weight:
            the sweep's candidate headings, look-ahead (s), discount per second, least share of
            the mass worth sweeping (else the far goal), the weight of the mass nearer to
            another UAV and that of the mass along the map's edge.
        refill_s: the belief's refill of searched ground, time constant in s (0: none;
            :class:`gcs_planner.planning.search.belief.TargetBelief`).
        prior_spread: ``spread`` of the prior search (the lost search keeps ``spread``): a
            target nobody has seen yet may have driven anywhere, and a walk with twice the
            reach refills the ground swept behind the fleet sooner, nearer to how a vehicle that
            holds its course crosses it (measured in docs/results/acquisition.md).
    """

    mode: Literal["belief", "ring"] = "belief"
    lost_after_s: float = 10.0
    prior: Literal["fleet", "uniform"] = "uniform"
    prior_std_m: float = 300.0
    cell_m: float = 20.0
    street_margin_m: float = 5.0
    p_miss: float = 0.2
    spread: float = 2.0
    floor: float = 0.2
    goal_value: Literal["view", "disc"] = "view"
    goal_step_m: float = 40.0
    travel_time_s: float = 10.0
    keep_goal_ratio: float = 0.7
    guard_steps: int = 6
    guard_factor: float = 1.5
    prior_plan: Literal["sweep", "goals"] = "sweep"
    lost_plan: Literal["sweep", "goals"] = "goals"
    sweep_headings: int = 16
    sweep_horizon_s: float = 20.0
    sweep_discount: float = 0.95
    sweep_min_gain: float = 0.01
    sweep_others_weight: float = 0.3
    sweep_edge_weight: float = 1.0
    refill_s: float = 0.0
    prior_spread: float = 4.0

    def __post_init__(self) -> None:
        if self.mode not in ("belief", "ring"):
            raise ValueError(f"SearchConfig.mode must be 'belief' or 'ring', not {self.mode!r}")
        if self.goal_value not in ("view", "disc") or not self.goal_step_m > 0:
            raise ValueError(f"SearchConfig.goal_value must be 'view' or 'disc' (not {self.goal_value!r}), "
                             "goal_step_m > 0")
        if self.prior not in ("fleet", "uniform") or not self.prior_std_m > 0:
            raise ValueError(f"SearchConfig.prior must be 'fleet' or 'uniform' (not {self.prior!r}), prior_std_m > 0")
        if self.prior_plan not in ("sweep", "goals") or self.lost_plan not in ("sweep", "goals"):
            raise ValueError(f"SearchConfig.prior_plan / lost_plan must be 'sweep' or 'goals', not "
                             f"{self.prior_plan!r} / {self.lost_plan!r}")
        if not (self.sweep_headings >= 1 and self.sweep_horizon_s > 0 and 0.0 < self.sweep_discount <= 1.0
                and 0.0 <= self.sweep_min_gain < 1.0 and math.isfinite(self.refill_s) and self.refill_s >= 0
                and 0.0 <= self.sweep_others_weight <= 1.0 and self.sweep_edge_weight > 0 and self.prior_spread > 0):
            raise ValueError("SearchConfig: sweep_headings >= 1, sweep_horizon_s > 0, 0 < sweep_discount <= 1, "
                             "0 <= sweep_min_gain < 1, refill_s >= 0, 0 <= sweep_others_weight <= 1, sweep_edge_weight > 0, "
                             "prior_spread > 0")
        if not (self.lost_after_s > 0 and self.travel_time_s > 0 and 0.0 <= self.keep_goal_ratio <= 1.0
                and self.guard_steps >= 1 and self.guard_factor >= 0):
            raise ValueError("SearchConfig: lost_after_s, travel_time_s > 0, keep_goal_ratio in [0, 1], "
                             "guard_steps >= 1, guard_factor >= 0")


class Searcher:
    """The stateful search of one planner (see the module docstring).

    Args:
        city: the map.
        config: search settings.
        speed_mps: the ground station's nominal target speed (spreads the belief).
        sample_time_s: the planner's sample time (the guard's step).
    """

    def __init__(self, city: CityMap, config: SearchConfig, speed_mps: float, sample_time_s: float) -> None:
        self.city = city
        self.config = config
        self.sample_time_s = float(sample_time_s)
        self.belief = belief_grid(city, config, speed_mps) if config.mode == "belief" else None
        self._speed_mps = float(speed_mps)
        #: "prior", "lost" or None (not searching).
        self.mode: str | None = None
        self._t_s: float | None = None
        self._goals: dict[int, tuple[float, float]] = {}
        self._headings: dict[int, float] = {}
        self._view: ViewTable | None = None
        #: an operator's cue for the next search (x, y, radius, sim time), :meth:`cue`
        self._cue: tuple[float, float, float, float] | None = None

    def prepare(self) -> None:
        """Compute the map's goal-view table now rather than at the first search decision.

        The ground station's warm-up calls it, so the first decision (a search, when no fix came
        yet) fits one sample time; the table depends on the map and the settings only.
        """
        if self.belief is not None and self.config.goal_value == "view" and self._view is None:
            self._view = ViewTable(self.belief, self.city, self.config.goal_step_m)

    def cue(self, x_m: float, y_m: float, radius_m: float, t_s: float) -> str:
        """An operator's cue at sim time ``t_s``: the target is within ``radius_m`` of (``x_m``, ``y_m``).

        Searching now (no fix yet, or the estimate went stale): the belief restarts from the
        cue's prior at once (:meth:`TargetBelief.reset_cue`), "applied". Tracking: the cue is kept
        as the prior of the next search, unless a fix comes after it (the estimate then knows
        better), "kept". The ring search has no belief: "ignored". Either way the belief is
        dated ``t_s``: the next search step spreads it by the motion model over the time since
        (a cue given before the ground station's first decision is that much older).
        """
        if self.belief is None:
            return "ignored (the ring search has no belief)"
        if self.mode is not None:
            self.belief.reset_cue(x_m, y_m, radius_m)
            self._goals, self._cue, self._t_s = {}, None, float(t_s)
            return "applied"
        self._cue = (float(x_m), float(y_m), float(radius_m), float(t_s))
        return "kept"

    def stop(self) -> None:
        """Tracking again: the next search starts from a fresh prior."""
        self.mode = None
        self._t_s = None
        self._goals = {}
        self._headings = {}

    def search(self, t_s: float, fleet: FleetState, mode: str, estimator: TargetEstimator) -> tuple[F64, dict[str, Any]]:
        """:meth:`rolls` for a planner's ``mode`` (:func:`search_mode`) and its estimator.

        The lost search starts from the estimate; a prior search's info says there is none.
        """
        last_fix = estimator.t_last_fix_s
        if self._cue is not None and last_fix is not None and last_fix > self._cue[3]:
            self._cue = None  # a fix came after the cue
        if mode == "lost":
            return self.rolls(t_s, fleet, mode, estimator.x[:2], estimator.P[:2, :2])
        roll, info = self.rolls(t_s, fleet, mode)
        info["no_target_estimate"] = True
        return roll, info

    def rolls(self, t_s: float, fleet: FleetState, mode: str, est_mean: NDArray[np.float64] | None = None,
              est_cov: NDArray[np.float64] | None = None) -> tuple[F64, dict[str, Any]]:
        """(N,) roll commands of the search now and the decision's info entries.

        ``mode`` is "prior" (no estimate yet) or "lost" (``est_mean`` / ``est_cov``: the
        estimator's position and its covariance, the lost search's prior).
        """
        info: dict[str, Any] = {"search": True, "search_mode": mode, "search_lost": mode == "lost"}
        if self.belief is None:
            return search_rolls(self.city, fleet), info
        b = self.belief
        if mode != self.mode:
            cue_t = None
            if self._cue is not None:  # an operator's cue (:meth:`cue`) is the prior of this search
                b.reset_cue(*self._cue[:3])
                cue_t, self._cue = self._cue[3], None
                info["search_from_cue"] = True
            elif mode == "lost" and est_mean is not None and est_cov is not None:
                b.reset_gaussian(est_mean, est_cov)
            elif self.config.prior == "fleet":
                cam = fleet.has_camera
                pts = np.column_stack([fleet.east, fleet.north])[cam if cam.any() else slice(None)]
                b.reset_gaussian(pts.mean(axis=0), np.eye(2) * self.config.prior_std_m**2)
            else:
                b.reset_uniform()
            self.mode, self._t_s, self._goals, self._headings = mode, None, {}, {}
            b.speed_mps = self._speed_mps * (self.config.prior_spread if mode == "prior" else self.config.spread)
            if cue_t is not None and cue_t < t_s:
                self._t_s = cue_t  # the cue is older than this step: spread it over the time since
        if self._t_s is not None:
            b.predict(t_s - self._t_s)
        self._t_s = t_s
        info["search_mass_in_view"] = b.observe(fleet)
        roll = fleet.roll.copy()
        active = [int(i) for i in np.flatnonzero(fleet.has_camera)]
        plan = self.config.lost_plan if mode == "lost" else self.config.prior_plan
        if plan == "sweep":
            sweep_rolls, self._headings, goals = sweep_plan(self._view_table(), self.city, b.cells_xy, b.p[b.support], fleet,
                                                            active, self.config, self._headings)
            for i in active:
                roll[i] = sweep_rolls[fleet.sysids[i]]
        else:
            goals = self._assign_goals(fleet)
            for i in active:
                gx, gy = goals[fleet.sysids[i]]
                roll[i] = float(loiter_roll(fleet.east[i:i + 1], fleet.north[i:i + 1], fleet.yaw[i:i + 1],
                                            fleet.airspeed[i:i + 1], np.array([gx]), np.array([gy]),
                                            np.array([self._loiter_radius(fleet, i)]), fleet.roll_limit[i:i + 1])[0])
        info["search_plan"] = plan
        roll = self._guard(fleet, roll, active)
        info["search_goals"] = np.array([goals[fleet.sysids[i]] for i in active]).reshape(-1, 2)
        top = np.argsort(b.p, axis=None)[::-1][:SHOWN_CELLS]  # for the viewers (Rerun)
        ti, tj = np.unravel_index(top, b.p.shape)
        keep = b.p[ti, tj] > 0
        info["search_cells"] = np.column_stack([b.xs[ti], b.ys[tj], b.p[ti, tj]])[keep]
        return roll, info

    # ------------------------------------------------------------------ internals

    def _loiter_radius(self, fleet: FleetState, i: int) -> float:
        r_min = fleet.airspeed[i] ** 2 / (GRAVITY_MPS2 * math.tan(max(float(fleet.roll_limit[i]), 1e-3)))
        return float(MIN_RADIUS_FACTOR * r_min)

    def _view_table(self) -> ViewTable:
        """The map's view table (computed at the first search that needs it)."""
        if self._view is None:
            assert self.belief is not None
            self._view = ViewTable(self.belief, self.city, self.config.goal_step_m)
        return self._view

    def _assign_goals(self, fleet: FleetState) -> dict[int, tuple[float, float]]:
        b = self.belief
        assert b is not None
        cfg = self.config
        view = self._view_table() if cfg.goal_value == "view" else None
        if view is not None:
            gxy = view.goals_xy
        else:
            X, Y = np.meshgrid(b.xs, b.ys, indexing="ij")
            gxy = np.column_stack([X.ravel(), Y.ravel()])
        remaining = b.p[b.support].copy()  # (M,) the support's mass not yet given to a goal
        taken: list[tuple[float, float, float]] = []  # (x, y, exclusion radius)
        goals: dict[int, tuple[float, float]] = {}
        for i in sorted(np.flatnonzero(fleet.has_camera), key=lambda k: fleet.sysids[k]):
            reach = float(fleet.reach_m[i])  # the nadir footprint, or the pointed gimbal's reach
            if view is not None:
                mass = view.mass(remaining)
            else:
                grid = np.zeros((b.nx, b.ny))
                grid[b.support] = remaining
                mass = b.footprint_mass(reach, grid).ravel()
            d = np.hypot(gxy[:, 0] - fleet.east[i], gxy[:, 1] - fleet.north[i])
            score = mass / (1.0 + d / (float(fleet.airspeed[i]) * cfg.travel_time_s))
            excl = 2.0 * self._loiter_radius(fleet, int(i)) + self.city.vehicle.min_separation_m
            for gx, gy, r in taken:
                score[np.hypot(gxy[:, 0] - gx, gxy[:, 1] - gy) < max(r, excl)] = 0.0
            best = int(np.argmax(score))
            prev = self._goals.get(fleet.sysids[i])
            if prev is not None:
                k = int(np.argmin(np.hypot(gxy[:, 0] - prev[0], gxy[:, 1] - prev[1])))
                if score[k] > 0 and score[k] >= cfg.keep_goal_ratio * score[best]:
                    best = k
            goal = (float(gxy[best, 0]), float(gxy[best, 1]))
            goals[fleet.sysids[i]] = goal
            taken.append((goal[0], goal[1], excl))
            if view is not None:
                remaining[view.seen[best]] = 0.0
            else:
                remaining[np.hypot(b.cells_xy[:, 0] - goal[0], b.cells_xy[:, 1] - goal[1]) <= reach] = 0.0
        self._goals = goals
        return goals

    def _path(self, fleet: FleetState, i: int, roll: float) -> F64:
        """(guard_steps + 1, 2) positions of UAV i holding ``roll``."""
        n = self.config.guard_steps
        e, nn, psi = np.array([fleet.east[i]]), np.array([fleet.north[i]]), np.array([fleet.yaw[i]])
        out = np.empty((n + 1, 2))
        out[0] = e[0], nn[0]
        for k in range(n):
            e, nn, psi = dubins_step(e, nn, psi, np.array([roll]), fleet.airspeed[i:i + 1], self.sample_time_s)
            out[k + 1] = e[0], nn[0]
        return out

    def _guard(self, fleet: FleetState, roll: F64, active: list[int]) -> F64:
        safe = self.config.guard_factor * self.city.vehicle.min_separation_m
        if safe <= 0 or fleet.n < 2:
            return roll
        fixed = [self._path(fleet, k, float(roll[k])) for k in range(fleet.n) if k not in active]
        for i in sorted(active, key=lambda k: fleet.sysids[k]):
            lim = float(fleet.roll_limit[i])
            cands = [float(roll[i])] + list(np.linspace(-lim, lim, 7))
            best_roll, best_d = float(roll[i]), -1.0
            for c in cands:
                path = self._path(fleet, i, c)
                dmin = min((float(np.min(np.hypot(*(path - q).T))) for q in fixed), default=math.inf)
                if dmin >= safe:
                    best_roll = c
                    break
                if dmin > best_d:
                    best_roll, best_d = c, dmin
            roll[i] = best_roll
            fixed.append(self._path(fleet, i, best_roll))
        return roll


def belief_grid(city: CityMap, config: SearchConfig, speed_mps: float) -> TargetBelief:
    """The belief grid of ``config`` on ``city`` (its support is the free ground the streets use too)."""
    return TargetBelief(city, cell_m=config.cell_m, street_margin_m=config.street_margin_m, speed_mps=speed_mps,
                        p_miss=config.p_miss, spread=config.spread, floor=config.floor, refill_s=config.refill_s)


def search_mode(estimator: TargetEstimator, config: SearchConfig, t_s: float) -> str | None:
    """The search to fly, or None (track the estimate).

    "prior" before the first fix, "lost" once no fix came for ``lost_after_s`` (belief search
    only), else None.
    """
    if not estimator.initialised or estimator.t_last_fix_s is None:
        return "prior"
    if config.mode == "belief" and t_s - estimator.t_last_fix_s >= config.lost_after_s:
        return "lost"
    return None
