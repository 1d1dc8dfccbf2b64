"""The ground target: a seeded random route on the reachable free ground.

Route construction ([ours], ``docs/method.md`` §6):

* **Free ground** (:func:`~sim_vehicle.free_ground.free_ground`) is an occupancy grid of
  10 m cells (2.5 m cells on a map whose 10 m grid splits its streets) outside the buildings
  inflated by ``street_margin_m``, with its connected
  components. The target's **reachable ground** is the component of its start (of the start's
  entry cell, the nearest free cell it reaches in a straight line when the start lies inside
  the street margin).
* **Map check** (when the route is built, i.e. at ``World`` construction): a scenario raises
  :class:`~sim_vehicle.scenario.ScenarioError` naming its file if it has no free ground, if
  the reachable ground is less than half of the free ground (a disconnected map: the target
  would be shut in a pocket; on the fine grid streets narrower than ``2 street_margin_m + 5`` m
  may not be drivable) or if no reachable cell is ``min_leg_m`` from the start (too small).
* **Waypoints**: each leg first proposes a goal at a U(-pi, pi) bearing and U[min_leg_m,
  max_leg_m] range from the current point (the first generator's rule, kept so that the
  routes of the existing scenarios stay the same); a proposal whose cell is reachable is
  accepted at once (an O(1) look-up in the component labels).
  After 200 proposals without one (maps whose reachable ground is a thin street network) the
  goal is drawn uniformly from the reachable cells in that annulus, or, if it holds none,
  from the farther half of the reachable cells; so the route always extends.
* **Legs**: grid A* to the goal, shortened by string pulling (a shortcut is kept only if the
  straight segment clears every inflated building). The route is extended lazily, so any run
  length works and the same seed always gives the same route, whatever the query order.

Behaviours (``[target] behaviour``):

* ``"steady"`` (default): constant ``speed_mps``.
* ``"evasive"`` ([ours]): the route generator's rng is split into a geometry and a speed
  stream. Speed: piecewise constant, each value held U[0.5, 1.5] x ``speed_hold_s``; a new
  value is a stop (speed 0 for U[0.5, 1.5] x ``stop_s``) with probability
  ``stop_probability``, else U[``speed_min_mps``, ``speed_max_mps``]. Turns: at each
  waypoint, with probability ``uturn_probability`` the next goal lies behind the target
  (within 45 deg of the reverse heading: a U-turn); otherwise 4 reachable goals are drawn and
  the target takes the one whose first segment turns farthest from straight ahead, the
  branch a constant-velocity forecast (and a planner hedging with +-90 deg turns) least
  expects. Defaults: speeds 0.5x and 1.3x ``speed_mps``, hold 8 s, stop probability 0.2,
  stop 5 s, U-turn probability 0.25.

The planner never sees this module: to it the target's motion is unknown.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import NDArray

from sim_vehicle.free_ground import SEGMENT_Z_M, free_ground
from sim_vehicle.scenario import Scenario, ScenarioError
from uavworld.angles import wrap_pi
from uavworld.arrays import F64
from uavworld.visibility import line_of_sight_clear

__all__ = ["TargetRoute"]

_PROPOSALS = 200  # polar goal proposals per leg before drawing from the reachable cells
_MIN_REACHABLE_SHARE = 0.5  # of the free ground; below it the map counts as disconnected
_EVASIVE_CANDIDATES = 4
_UTURN_CONE_RAD = math.radians(45.0)


def _heading(v: F64) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _turn(a: float, b: float) -> float:
    return abs(float(wrap_pi(b - a)))


class TargetRoute:
    """Polyline route with arc-length parametrisation and a speed profile; extends on demand.

    Raises:
        ScenarioError: the scenario's free ground cannot carry a route (module docstring).
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        cfg = scenario.target
        self.speed_mps = cfg.speed_mps
        self.behaviour = cfg.behaviour
        self._min_leg = cfg.min_leg_m
        self._max_leg = cfg.max_leg_m
        self._area = scenario.area
        ground = free_ground(scenario.area, scenario.buildings, cfg.street_margin_m)
        self.ground = ground
        self._inflated = ground.inflated
        self._buildings = ground.buildings
        self._edge = ground.edge
        src = scenario.source
        if ground.n_free == 0:
            raise ScenarioError(f"{src}: the map has no free ground for the target (every "
                                f"{ground.cell_m:g} m cell is within street_margin_m + "
                                f"{ground.pad_m:g} m of a building or the area edge)")
        if self.behaviour == "evasive":
            self._rng, speed_rng = rng.spawn(2)
            self._speed: _SpeedProfile | None = _SpeedProfile(cfg, speed_rng)
        else:
            self._rng, self._speed = rng, None
        if cfg.start_x is not None and cfg.start_y is not None:
            start = np.array([cfg.start_x, cfg.start_y])
            if not self.is_free(start, inflated=False):
                raise ScenarioError(f"{src}: key 'target.start_x': target start is not on free ground")
        else:
            ii, jj = ground.component_cells(ground.largest_component)
            k = int(self._rng.integers(ii.size))
            start = np.array([ground.xs[ii[k]], ground.ys[jj[k]]])
        self._label = int(ground.labels[ground.entry_cell(start)])
        ci, cj = ground.component_cells(self._label)
        self._comp_xy = np.column_stack([ground.xs[ci], ground.ys[cj]])
        self._comp_cells = np.column_stack([ci, cj])
        share = ci.size / ground.n_free
        where = "key 'target.start_x'" if cfg.start_x is not None else "[target] (random start)"
        if share < _MIN_REACHABLE_SHARE:
            raise ScenarioError(
                f"{src}: {where}: the free ground reachable from the target's start is "
                f"{100 * share:.0f} % of the map's free ground ({ci.size} of {ground.n_free} cells of "
                f"{ground.cell_m:g} m; {ground.n_components} separate pieces): the map is disconnected "
                f"(streets narrower than 2 x street_margin_m + {ground.street_extra_m:g} m are not drivable)")
        far = float(np.hypot(*(self._comp_xy - start).T).max())
        if far < self._min_leg:
            raise ScenarioError(
                f"{src}: key 'target.min_leg_m': the free ground reachable from the target's start "
                f"reaches only {far:.0f} m from it, less than min_leg_m = {self._min_leg:g} m")
        self._points: list[F64] = [start]
        self._cum: list[float] = [0.0]
        self.fallback_legs = 0  # legs whose goal was drawn from the reachable cells

    # ------------------------------------------------------------------ geometry helpers

    def is_free(self, p: F64, *, inflated: bool = True) -> bool:
        """True when point ``p`` (2,) lies outside every building (``inflated``: every inflated box)."""
        boxes = self._inflated if inflated else self._buildings
        if boxes.shape[0] == 0:
            return True
        inside = (boxes[:, 0] <= p[0]) & (p[0] <= boxes[:, 2]) & (boxes[:, 1] <= p[1]) & (p[1] <= boxes[:, 3])
        return not bool(inside.any())

    def _segment_clear(self, a: F64, b: F64) -> bool:
        s = np.array([a[0], a[1], SEGMENT_Z_M])
        t = np.array([b[0], b[1], SEGMENT_Z_M])
        return bool(line_of_sight_clear(s, t, self._inflated)) and self.is_free(b)

    def _string_pull(self, pts: list[F64]) -> list[F64]:
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self._segment_clear(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return out

    def _reachable(self, cell: tuple[int, int]) -> bool:
        return bool(self.ground.labels[cell] == self._label)

    def _propose(self, cur: F64, start_cell: tuple[int, int]) -> tuple[int, int] | None:
        """Polar goal proposals (the first generator's rule and draws), accepted only on reachable cells."""
        a = self._area
        for _ in range(_PROPOSALS):
            ang = self._rng.uniform(-math.pi, math.pi)
            dist = self._rng.uniform(self._min_leg, self._max_leg)
            goal = cur + dist * np.array([math.cos(ang), math.sin(ang)])
            if not (a.x_min + self._edge <= goal[0] <= a.x_max - self._edge
                    and a.y_min + self._edge <= goal[1] <= a.y_max - self._edge):
                continue
            cell = self.ground.cell(goal)
            if self._reachable(cell) and cell != start_cell:
                return cell
        return None

    def _annulus(self, cur: F64, start_cell: tuple[int, int]) -> NDArray[np.intp]:
        """Indices of reachable cells usable as the next goal from ``cur`` (never empty)."""
        d = np.hypot(*(self._comp_xy - cur).T)
        not_here = np.any(self._comp_cells != np.asarray(start_cell), axis=1)
        idx = np.nonzero((d >= self._min_leg) & (d <= self._max_leg) & not_here)[0]
        if idx.size == 0:
            idx = np.nonzero((d >= 0.5 * d.max()) & not_here)[0]
        return idx

    def _leg(self, cur: F64, start_cell: tuple[int, int], goal: tuple[int, int], on_grid: bool) -> list[F64]:
        cells = self.ground.astar(start_cell, goal)
        if cells is None or len(cells) < 2:  # cannot happen: goal is reachable and not start_cell
            raise AssertionError(f"route leg to reachable cell {goal} not found")
        # Off the grid (a start inside the street margin) the entry cell stays on the route:
        # only the straight segment to it is known to clear the buildings.
        pts = [cur] + [self.ground.centre(c) for c in (cells[1:] if on_grid else cells)]
        return self._string_pull(pts)[1:]

    def _evasive_leg(self, cur: F64, start_cell: tuple[int, int], on_grid: bool) -> list[F64]:
        idx = self._annulus(cur, start_cell)
        if len(self._points) < 2:
            k = int(idx[self._rng.integers(idx.size)])
            return self._leg(cur, start_cell, tuple(self._comp_cells[k]), on_grid)
        ahead = _heading(self._points[-1] - self._points[-2])
        if self._rng.uniform() < self._speed.uturn_probability:  # type: ignore[union-attr]
            v = self._comp_xy[idx] - cur
            back = np.abs((np.arctan2(v[:, 1], v[:, 0]) - ahead) % (2.0 * math.pi) - math.pi)
            behind = idx[back <= _UTURN_CONE_RAD]  # bearing within the cone about ahead + pi
            if behind.size:
                k = int(behind[self._rng.integers(behind.size)])
                return self._leg(cur, start_cell, tuple(self._comp_cells[k]), on_grid)
        best: list[F64] = []
        best_turn = -1.0
        for k in idx[self._rng.integers(idx.size, size=_EVASIVE_CANDIDATES)]:
            leg = self._leg(cur, start_cell, tuple(self._comp_cells[int(k)]), on_grid)
            turn = _turn(ahead, _heading(leg[0] - cur))
            if turn > best_turn:
                best, best_turn = leg, turn
        return best

    def _extend(self) -> None:
        cur = self._points[-1]
        on_grid = bool(self.ground.free[self.ground.cell(cur)])
        start_cell = self.ground.cell(cur) if on_grid else self.ground.entry_cell(cur)
        if self._speed is not None:
            new = self._evasive_leg(cur, start_cell, on_grid)
        else:
            goal = self._propose(cur, start_cell)
            if goal is None:
                self.fallback_legs += 1
                idx = self._annulus(cur, start_cell)
                goal = tuple(self._comp_cells[int(idx[self._rng.integers(idx.size)])])
            new = self._leg(cur, start_cell, goal, on_grid)
        for p in new:
            seg = float(np.linalg.norm(p - self._points[-1]))
            if seg < 1e-9:
                continue
            self._points.append(p)
            self._cum.append(self._cum[-1] + seg)

    # ------------------------------------------------------------------ public API

    @property
    def waypoints(self) -> F64:
        """(K, 2) route vertices generated so far."""
        return np.array(self._points)

    def state_at(self, t_s: float) -> tuple[F64, F64]:
        """Position (2,) and velocity (2,) of the target at sim time ``t_s`` >= 0."""
        if self._speed is None:
            s, speed = max(0.0, t_s) * self.speed_mps, self.speed_mps
        else:
            s, speed = self._speed.arc_at(max(0.0, t_s))
        while self._cum[-1] <= s:
            self._extend()
        k = int(np.searchsorted(self._cum, s, side="right")) - 1
        p0, p1 = self._points[k], self._points[k + 1]
        seg = self._cum[k + 1] - self._cum[k]
        u = (p1 - p0) / seg
        pos = p0 + u * (s - self._cum[k])
        vel = u * speed if speed > 0 else np.zeros(2)
        return pos, vel


class _SpeedProfile:
    """Piecewise-constant speed of the evasive target (module docstring), extended lazily."""

    def __init__(self, cfg: object, rng: np.random.Generator) -> None:
        v = float(cfg.speed_mps)  # type: ignore[attr-defined]

        def opt(name: str, default: float) -> float:
            value = getattr(cfg, name, None)
            return default if value is None else float(value)

        self.v_min = opt("speed_min_mps", 0.5 * v)
        self.v_max = max(opt("speed_max_mps", 1.3 * v), self.v_min)
        self.hold_s = opt("speed_hold_s", 8.0)
        self.stop_probability = opt("stop_probability", 0.2)
        self.stop_s = opt("stop_s", 5.0)
        self.uturn_probability = opt("uturn_probability", 0.25)
        self._rng = rng
        # Segment k: from time t[k] and arc length s[k] at speed v[k]; the first is the nominal speed.
        self.t: list[float] = [0.0]
        self.s: list[float] = [0.0]
        self.v: list[float] = [min(max(v, self.v_min), self.v_max)]
        self.t_end = self.hold_s * float(rng.uniform(0.5, 1.5))

    def _next(self) -> None:
        self.s.append(self.s[-1] + self.v[-1] * (self.t_end - self.t[-1]))
        self.t.append(self.t_end)
        if self._rng.uniform() < self.stop_probability:
            self.v.append(0.0)
            dur = self.stop_s * float(self._rng.uniform(0.5, 1.5))
        else:
            self.v.append(float(self._rng.uniform(self.v_min, self.v_max)))
            dur = self.hold_s * float(self._rng.uniform(0.5, 1.5))
        self.t_end += max(dur, 1e-3)

    def arc_at(self, t_s: float) -> tuple[float, float]:
        """(arc length, speed) at time ``t_s``."""
        while self.t_end <= t_s:
            self._next()
        k = bisect.bisect_right(self.t, t_s) - 1
        return self.s[k] + self.v[k] * (t_s - self.t[k]), self.v[k]
