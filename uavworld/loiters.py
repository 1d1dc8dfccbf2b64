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
its first tick with no approach at all. It then relaxes, until nothing moves (or
``iterations``):

1. two centres closer than ``2 R + margin`` are both pushed straight away from their midpoint
   to half that distance each (coincident centres: along east-west, the lower index west);
2. a centre closer than ``R + margin / 2`` to another vehicle's *start point* is pushed
   straight away from it to that distance, so no vehicle starts inside or near another's
   circle and must cross it to reach its own;
3. with ``bounds`` (the map's area), a centre is kept where its circle lies inside them (on an
   axis too short for a circle: the middle).

The pushes are symmetric and order-free in effect (each pass visits pairs in index order), and
deterministic. A fleet packed so tightly (or a map so small) that no placement exists is left
as the last pass left it: :func:`loiter_conflicts` lists what remains.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from uavworld.arrays import F64

__all__ = ["apart", "loiter_conflicts", "push_from", "start_loiter_centres"]

XY = tuple[float, float]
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
                         radius_m: float,
                         margin_m: float, bounds: tuple[float, float, float, float] | None = None,
                         iterations: int = 200) -> list[XY]:
    """Each vehicle's own loiter centre from its start state (module docstring).

    Args:
        east: start positions east, m (one per vehicle).
        north: start positions north, m.
        yaw: start headings, rad clockwise from north.
        radius_m: the loiter radius, m; > 0 clockwise, < 0 counter-clockwise (its sign picks
            the side of the tangent circle).
        margin_m: the gap kept between two circles, m.
        bounds: ``(x_min, y_min, x_max, y_max)`` the circles are kept inside, or None.
        iterations: at most this many relaxation passes.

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
    need, clear = 2.0 * r + margin_m, r + 0.5 * margin_m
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
