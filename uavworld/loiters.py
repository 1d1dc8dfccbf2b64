"""Loiter circles kept apart: where a vehicle may circle without meeting another (pure).

Every vehicle of a fleet circles the same way at one radius R (ArduPlane's ``WP_LOITER_RAD``;
cotrack's simulator flies the same law). Two such circles whose centres are closer than
``2 R + margin`` can bring their planes within ``margin`` of each other (on overlapping
circles, a few metres: the planes' phases decide), so loiter points are kept that far apart.
Both processes use this geometry:

- the ground station's fallback points (``gcs_planner.link.fallback``), with :func:`apart`:
  one point moved away from the other vehicles' at its height;
- the simulator's own start loiters (``sim_vehicle.world.World.own_loiter_centres``, the live
  ``sim-vehicle`` and the in-process late join of ``tools.closed_loop.acquisition``), with
  :func:`start_loiter_centres`: where each vehicle of a fleet circles on its own from its start
  state until a ground station engages it.

:func:`start_loiter_centres` starts from each vehicle's **tangent circle**: the circle through
its start point, tangent to its start heading, on the side the loiter turns (right of the
heading for R > 0, clockwise; left for R < 0), so a vehicle whose circle is free flies it from
its first tick with no approach at all; a fleet whose tangent circles keep ``2 R + margin``
apart keeps them. Otherwise the crowded centres are nudged off any common line (a row of
vehicles on one heading would otherwise be pushed along its line only) and placed by rounds of:

1. relaxing until nothing moves (or ``iterations`` passes): two centres closer than
   ``2 R + margin`` are both pushed straight away from their midpoint to half that distance
   each; a centre closer than ``R + margin / 2`` to another vehicle's *start point* is pushed
   straight away from it to that distance (no vehicle starts inside or near another's circle,
   which it would have to cross to reach its own); with ``bounds`` (the map's area) a centre
   is kept where its circle lies inside them (on an axis too short for a circle: the middle);
2. giving the circles to the vehicles by the shortest total approach (start point to centre;
   :func:`scipy.optimize.linear_sum_assignment`): in a matching of least total length no two
   segments cross, so no two approach flights head across each other.

With an :class:`Airframe` (the simulator passes the fleet's), the approach flights are then
flown (:func:`approach_separation`: the simulator's loiter law, roll response and kinematics
at 10 Hz for 40 s); when they come closer than the margin, further placements from larger
nudges in turned directions are tried (8 in all) and the one whose approach keeps the most
distance is kept (the first that keeps the margin). Fleets of more than 12 get one placement
unchecked, and the passes are bounded so that a fleet of 254 starts in well under a second.

All of it is deterministic. A fleet packed so tightly (or a map so small) that no placement
exists is left as the last pass left it: :func:`loiter_conflicts` lists what remains. Two
vehicles started close together on converging headings can still meet in their first seconds,
before any loiter law turns them: that is their start state, not their circles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from uavworld.arrays import F64
from uavworld.dynamics import dubins_step, roll_autopilot_step
from uavworld.guidance import loiter_roll

__all__ = ["Airframe", "apart", "approach_separation", "loiter_conflicts", "push_from", "start_loiter_centres"]

XY = tuple[float, float]
_NUDGE_M = 1.0  # how far a crowded tangent centre is nudged off a common line, m
_GOLDEN_RAD = math.pi * (3.0 - math.sqrt(5.0))  # the golden angle: nudges in well spread directions
_CANDIDATES = 8  # placements tried (with an airframe), the first one nudged least
_NUDGE_FRACTION = 0.3  # the other candidates' nudge, x R
_CHECKED_FLEET = 12  # fleets up to this size have their approach flights checked
_PAIR_BUDGET = 200_000  # relaxation passes x vehicles^2 at most (a fleet of 254: a few passes)
_ROUNDS = 5  # relaxations, each followed by the shortest assignment of the circles to the vehicles
_TOL_M = 1e-3  # what the relaxation settles to (pushes to exactly the distance leave rounding)


def push_from(point: XY, other: XY, distance_m: float) -> XY:
    """``point`` moved straight away from ``other`` to ``distance_m`` if it is closer (coincident: due east)."""
    e, n = point
    oe, on = other
    d = math.hypot(e - oe, n - on)
    if d >= distance_m - 1e-6:
        return point
    ue, un = ((e - oe) / d, (n - on) / d) if d > 1e-9 else (1.0, 0.0)
    return oe + distance_m * ue, on + distance_m * un


def apart(point: XY, up_m: float, others: list[tuple[float, float, float]], radius_m: float,
          margin_m: float, passes: int = 3) -> XY:
    """``point`` moved so that its loiter circle keeps ``margin_m`` from every other one at its height.

    ``others`` are the other vehicles' loiter points (east, north, up). Two circles of
    ``radius_m`` whose heights differ by less than ``margin_m`` need their centres
    ``2 radius_m + margin_m`` apart; a point closer than that to one is pushed straight away
    from it to that distance (from a coincident one: due east). A few passes over ``others``
    settle three or four vehicles; a point left in conflict is returned as the last pass left it.
    """
    need = 2.0 * radius_m + margin_m
    p = point
    for _ in range(passes):
        moved = False
        for oe, on, ou in others:
            if abs(ou - up_m) >= margin_m:
                continue  # another layer
            q = push_from(p, (oe, on), need)
            moved = moved or q != p
            p = q
        if not moved:
            break
    return p


def _inside(value: float, lo: float, hi: float, keep: float) -> float:
    """``value`` clamped to ``[lo + keep, hi - keep]``; the middle when that is empty."""
    if hi - lo < 2.0 * keep:
        return 0.5 * (lo + hi)
    return min(max(value, lo + keep), hi - keep)


def start_loiter_centres(east: Sequence[float] | F64, north: Sequence[float] | F64, yaw: Sequence[float] | F64,
                         radius_m: float, margin_m: float, bounds: tuple[float, float, float, float] | None = None,
                         airframe: Airframe | None = None, iterations: int = 200) -> list[XY]:
    """Each vehicle's own loiter centre from its start state (module docstring).

    Args:
        east: start positions east, m (one per vehicle).
        north: start positions north, m.
        yaw: start headings, rad clockwise from north.
        radius_m: the loiter radius, m; > 0 clockwise, < 0 counter-clockwise (its sign picks
            the side of the tangent circle).
        margin_m: the gap kept between two circles, m.
        bounds: ``(x_min, y_min, x_max, y_max)`` the circles are kept inside, or None.
        airframe: the fleet's airframe: check the approach flights and try other placements
            (module docstring); None: the first placement, unchecked.
        iterations: at most this many relaxation passes per round.

    Returns:
        One (east, north) centre per vehicle.

    Raises:
        ValueError: inputs of different lengths, or a radius or margin that is not finite.
    """
    if not (len(east) == len(north) == len(yaw)):
        raise ValueError(f"east, north and yaw must have one entry per vehicle, got {len(east)}, {len(north)}, "
                         f"{len(yaw)}")
    if not (math.isfinite(radius_m) and math.isfinite(margin_m)):
        raise ValueError(f"loiter radius and margin must be finite, got {radius_m!r}, {margin_m!r}")
    r = abs(radius_m)
    side = -1.0 if radius_m < 0 else 1.0
    starts = [(float(e), float(n)) for e, n in zip(east, north, strict=True)]
    c = [(e + side * r * math.cos(y), n - side * r * math.sin(y)) for (e, n), y in zip(starts, yaw, strict=True)]
    crowded = sorted({k for i, j, _ in loiter_conflicts(c, r, margin_m) for k in (i, j)})
    if not crowded:
        return c
    best: list[XY] = c
    best_sep = -math.inf
    n = len(c)
    iterations = min(iterations, max(3, _PAIR_BUDGET // (n * n)))  # a big fleet: a bounded start-up
    for cand in range(_CANDIDATES if airframe is not None and n <= _CHECKED_FLEET else 1):
        turn = 2.0 * math.pi * cand / _CANDIDATES
        nudge = _NUDGE_M if cand == 0 else _NUDGE_FRACTION * r
        placed = list(c)
        for k in crowded:  # off a common line (a row of starts on one heading), else pushes never leave it
            a = _GOLDEN_RAD * k + turn
            placed[k] = (c[k][0] + nudge * math.cos(a), c[k][1] + nudge * math.sin(a))
        placed = _place(placed, starts, r, margin_m, bounds, iterations)
        if airframe is None or n > _CHECKED_FLEET:
            return placed
        sep = approach_separation(starts, yaw, placed, radius_m, airframe) - 1e3 * len(
            loiter_conflicts(placed, r, margin_m))
        if sep > best_sep + 1e-6:
            best, best_sep = placed, sep
        if sep >= margin_m:
            break
    return best


def _place(c: list[XY], starts: list[XY], r: float, margin_m: float, bounds: tuple[float, float, float, float] | None,
           iterations: int) -> list[XY]:
    """Relax, then give the circles to the vehicles by the shortest total approach, until that settles."""
    for _ in range(_ROUNDS):
        c = _relax(c, starts, r, margin_m, bounds, iterations)
        cost = np.hypot(*(np.asarray(starts)[:, None, :] - np.asarray(c)[None, :, :]).transpose(2, 0, 1))
        _, order = linear_sum_assignment(cost)  # the shortest total approach: no two approaches cross
        if (order == np.arange(len(c))).all():
            break
        c = [c[k] for k in order]
    return c


@dataclass(frozen=True)
class Airframe:
    """What the approach check flies (:func:`approach_separation`): the fleet's nominal airframe.

    Each field is one value or one per vehicle; rad, s, m/s.
    """

    airspeed_mps: float | F64
    roll_limit_rad: float | F64
    roll_tau_s: float | F64
    roll_rate_rps: float | F64
    wind_mps: tuple[float, float] = (0.0, 0.0)


def approach_separation(starts: Sequence[XY], yaw: Sequence[float] | F64, centres: Sequence[XY], radius_m: float,
                        airframe: Airframe, horizon_s: float = 40.0, step_s: float = 0.1) -> float:
    """The fleet's closest horizontal approach, m, flying its loiters from its start states for ``horizon_s``.

    The simulator's own loiter law (:func:`uavworld.guidance.loiter_roll`), roll response and
    Dubins kinematics (:mod:`uavworld.dynamics`) at ``step_s``: a check of the approach flights
    (a coarser step than the simulator's physics; closest approaches between steps are missed).
    """
    e = np.array([p[0] for p in starts], dtype=np.float64)
    n = np.array([p[1] for p in starts], dtype=np.float64)
    psi = np.asarray(yaw, dtype=np.float64).copy()
    roll = np.zeros_like(e)
    cx = np.array([p[0] for p in centres], dtype=np.float64)
    cy = np.array([p[1] for p in centres], dtype=np.float64)
    rad = np.full_like(e, radius_m)
    v, lim = np.broadcast_to(airframe.airspeed_mps, e.shape), np.broadcast_to(airframe.roll_limit_rad, e.shape)
    ia, ib = np.triu_indices(len(e), k=1)
    best = math.inf
    for _ in range(int(round(horizon_s / step_s))):
        cmd = loiter_roll(e, n, psi, v, cx, cy, rad, lim)
        roll = roll_autopilot_step(roll, cmd, step_s, airframe.roll_tau_s, airframe.roll_rate_rps, lim)
        e, n, psi = dubins_step(e, n, psi, roll, v, step_s, *airframe.wind_mps)
        if len(ia):
            best = min(best, float(np.hypot(e[ia] - e[ib], n[ia] - n[ib]).min()))
    return best


def _relax(c: list[XY], starts: list[XY], r: float, margin_m: float, bounds: tuple[float, float, float, float] | None,
           iterations: int) -> list[XY]:
    """Steps 1-3 of the module docstring until nothing moves (or ``iterations``)."""
    need, clear = 2.0 * r + margin_m, r + 0.5 * margin_m
    c = list(c)
    for _ in range(iterations):
        before = list(c)
        for i in range(len(c)):
            for j in range(i + 1, len(c)):
                (ie, in_), (je, jn) = c[i], c[j]
                if math.hypot(ie - je, in_ - jn) >= need - _TOL_M:
                    continue
                if math.hypot(ie - je, in_ - jn) <= 1e-9:
                    ie, je = ie - 1e-6, je + 1e-6  # coincident: along east-west
                mid = (0.5 * (ie + je), 0.5 * (in_ + jn))
                c[i], c[j] = push_from((ie, in_), mid, 0.5 * need), push_from((je, jn), mid, 0.5 * need)
        for i, p in enumerate(starts):
            for j in range(len(c)):
                if j != i:
                    c[j] = push_from(c[j], p, clear)
        if bounds is not None:
            x0, y0, x1, y1 = bounds
            c = [(_inside(e, x0, x1, r), _inside(n, y0, y1, r)) for e, n in c]
        if c == before:
            break
    return c


def loiter_conflicts(centres: Sequence[XY], radius_m: float, margin_m: float) -> list[tuple[int, int, float]]:
    """Pairs ``(i, j, distance)`` of centres closer than ``2 |radius_m| + margin_m`` (i < j)."""
    need = 2.0 * abs(radius_m) + margin_m
    out = []
    for i in range(len(centres)):
        for j in range(i + 1, len(centres)):
            d = math.hypot(centres[i][0] - centres[j][0], centres[i][1] - centres[j][1])
            if d < need - _TOL_M:
                out.append((i, j, d))
    return out
