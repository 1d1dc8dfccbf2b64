"""Target hypotheses along the street network: where a ground vehicle can turn next.

[ours] The "turns" forecast (:func:`gcs_planner.tracking.forecast.target_hypotheses`) bends the track at a
constant rate, through blocks if need be. A ground target drives on free ground, so its next
turns are at the openings of the street it is on. :class:`StreetMap` holds the map's free
ground (a :class:`FreeGrid`, such as the search's belief grid,
:class:`gcs_planner.planning.search.belief.TargetBelief`: cells of ``cell_m`` off buildings grown
by ``street_margin_m``) and :meth:`StreetMap.hypotheses` forecasts, from the estimate's
position p and velocity v (speed s), for the S steps of ``dt``:

- **left / right**: straight along v to the first *opening* on that side (a point from which the
  cells 1, 2 and 3 cells to that side are all free: a side street, an open square, or the
  end of the street ahead with a way out on that side), then along the perpendicular, at speed
  s, for the rest of the window, held where that street ends in turn; none if there is no
  opening before the travel ``s S dt`` runs out or the street ahead ends (a non-free cell on the
  straight line), and none if that side is open within one cell already (an intersection or
  an open square: the constant-rate turn of "turns" is the better model there).

Marching is done in steps of half a cell; a target slower than 1 m/s gets no street hypothesis
(the estimator's mean forecast covers a stopped target). Pure numpy, no I/O.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from uavworld.arrays import F64

__all__ = ["FreeGrid", "StreetMap"]

_MIN_SPEED_MPS = 1.0
_SIDE_CELLS = (1.0, 2.0, 3.0)


class FreeGrid(Protocol):
    """A grid of the map's free ground.

    ``support`` (nx, ny) is True on free cells, centred at ``xs`` (nx,) and ``ys`` (ny,),
    metres, cells of ``cell_m``.
    """

    support: NDArray[np.bool_]
    xs: F64
    ys: F64
    cell_m: float


class StreetMap:
    """The free-ground grid of a map, for street hypotheses (see the module docstring).

    Args:
        belief: a free-ground grid of the map (the search's belief grid).
    """

    def __init__(self, belief: FreeGrid) -> None:
        self.free = belief.support
        self.cell_m = belief.cell_m
        self.x0, self.y0 = float(belief.xs[0]), float(belief.ys[0])
        self.dx = float(belief.xs[1] - belief.xs[0])
        self.dy = float(belief.ys[1] - belief.ys[0])
        self.nx, self.ny = self.free.shape

    def is_free(self, pts: F64) -> NDArray[np.bool_]:
        """(K,) True where the points (K, 2) fall on a free cell (False outside the grid)."""
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        i = np.floor((p[:, 0] - self.x0) / self.dx + 0.5).astype(np.int64)
        j = np.floor((p[:, 1] - self.y0) / self.dy + 0.5).astype(np.int64)
        ok = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        out = np.zeros(p.shape[0], dtype=bool)
        out[ok] = self.free[i[ok], j[ok]]
        return out

    def hypotheses(self, p0: F64, v0: F64, steps: int, dt_s: float) -> dict[int, F64]:
        """(S, 2) tracks by side (+1 left, -1 right): the turn at that side's next opening.

        A side that is open already within one cell (the target is at an intersection or in an
        open square, where it can turn any way and at any rate) gets no street track: the caller
        uses its constant-rate turn there.
        """
        p = np.asarray(p0, dtype=np.float64).reshape(2)
        v = np.asarray(v0, dtype=np.float64).reshape(2)
        s = float(np.hypot(*v))
        if not (s >= _MIN_SPEED_MPS and np.all(np.isfinite(p))):
            return {}
        u = v / s
        left = np.array([-u[1], u[0]])
        travel = s * steps * dt_s
        ds = 0.5 * self.cell_m
        d = np.arange(0.0, travel + ds, ds)
        line = p + d[:, None] * u
        free = self.is_free(line)
        blocked = np.flatnonzero(~free[1:])  # the estimate itself may sit in the margin
        d_end = float(d[blocked[0]]) if blocked.size else math.inf
        t = np.asarray(dt_s * np.arange(1, steps + 1), dtype=np.float64)
        out: dict[int, F64] = {}
        for sign, n in ((1, left), (-1, -left)):
            side = np.all([self.is_free(line + k * self.cell_m * n) for k in _SIDE_CELLS], axis=0)
            k = np.flatnonzero(side & (d <= min(d_end, travel)))
            if k.size and d[k[0]] >= self.cell_m:
                out[sign] = self._turn_track(p, u, n, float(d[k[0]]), s, t)
        return out

    def _turn_track(self, p: F64, u: F64, n: F64, d_turn: float, s: float, t: F64) -> F64:
        """Positions at times ``t``: along u for ``d_turn`` metres, then along n at speed s.

        Held where the side street ends (the first non-free cell on it).
        """
        run = s * t
        b = np.maximum(run - d_turn, 0.0)
        ds = 0.5 * self.cell_m
        probe = np.arange(ds, float(b[-1]) + ds, ds)
        corner = p + d_turn * u
        blocked = np.flatnonzero(~self.is_free(corner + probe[:, None] * n))
        if blocked.size:
            b = np.minimum(b, max(float(probe[blocked[0]]) - ds, 0.0))
        track: F64 = corner + np.minimum(run, d_turn)[:, None] * u - d_turn * u + b[:, None] * n
        return track
