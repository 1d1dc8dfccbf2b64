"""Where the ground target can drive: the free-ground occupancy grid of a map and its components.

[ours], ``docs/method.md`` §6. The grid has 10 m cells (:data:`CELL_M`). A cell is free if
its centre lies ``street_margin_m`` inside the area and outside every building inflated by
``street_margin_m`` plus a further 0.75 cell (so that a grid edge between two free cells
clears the inflated boxes). Moves are 8-connected without corner cutting, which joins
exactly the 4-connected components of the free cells; :meth:`FreeGround.astar` searches
them. The target's route (:mod:`sim_vehicle.target`) stays on the component of its start,
and the scenario generator (``tools.scenario_gen``) places starts with the same grid.

**Narrow streets** (:func:`free_ground`, what the route and the generator use): on the 10 m
grid a street is drivable only when it is about ``2 street_margin_m + 15`` m wide (the two
pads of 0.75 cell and a cell centre between them). When that grid splits a map's free ground
(its largest component holds less than :data:`CONNECTED_SHARE` of the free cells, or there is
none), the map gets the fine grid instead: cells of :data:`FINE_CELL_M` = 2.5 m padded by a
quarter cell, on which every street at least ``2 street_margin_m + 5`` m wide is drivable (its
free band, 5 m, holds a cell centre 0.625 m clear of both inflated walls in every cross
section, so the cells along it are 4-connected; an edge between two free cells of a grid finer
than the buildings, moved without corner cutting, clears the inflated boxes). Every map whose
10 m grid is connected (every built-in and generated map before the narrow-street family)
keeps the 10 m grid, so its routes are unchanged.
"""

from __future__ import annotations

import heapq
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from sim_vehicle.scenario import Area
from uavworld.arrays import F64
from uavworld.visibility import line_of_sight_clear

__all__ = ["CELL_M", "CONNECTED_SHARE", "FINE_CELL_M", "SEGMENT_Z_M", "FreeGround", "free_ground"]

#: Side of a grid cell, metres.
CELL_M = 10.0
#: Side of a cell of the fine grid (maps whose 10 m grid is split), metres.
FINE_CELL_M = 2.5
#: Pads of the two grids, in cells (see the module docstring).
_PAD_CELLS = {CELL_M: 0.75, FINE_CELL_M: 0.25}
#: Least share of the free cells in the largest component for the 10 m grid to be kept.
CONNECTED_SHARE = 0.9
#: Height (m) at which ground segments are tested against the (inflated) boxes.
SEGMENT_Z_M = 0.5
_STEPS = ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0), (1, 1, math.sqrt(2)),
          (1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (-1, -1, math.sqrt(2)))


class FreeGround:
    """Free-ground occupancy grid of a map and its connected components (see module docstring).

    Args:
        area: the map's area.
        buildings: (B, 5) boxes.
        street_margin_m: clearance the target keeps from walls and the area edge.
        cell_m: side of a cell, :data:`CELL_M` or :data:`FINE_CELL_M`.
    """

    def __init__(self, area: Area, buildings: F64, street_margin_m: float, cell_m: float = CELL_M) -> None:
        if cell_m not in _PAD_CELLS:
            raise ValueError(f"FreeGround: cell_m must be one of {sorted(_PAD_CELLS)}, not {cell_m!r}")
        self.area = area
        self.cell_m = float(cell_m)
        m = street_margin_m
        b = np.asarray(buildings, dtype=np.float64).reshape(-1, 5)
        self.buildings = b
        self.inflated = np.column_stack(
            [b[:, 0] - m, b[:, 1] - m, b[:, 2] + m, b[:, 3] + m, np.full(len(b), 10.0)]
        ).reshape(-1, 5)
        self.edge = max(m, 1.0)
        self.nx = max(2, int(math.floor(area.width_m / cell_m)))
        self.ny = max(2, int(math.floor(area.height_m / cell_m)))
        self.xs = area.x_min + (np.arange(self.nx) + 0.5) * (area.width_m / self.nx)
        self.ys = area.y_min + (np.arange(self.ny) + 0.5) * (area.height_m / self.ny)
        X, Y = np.meshgrid(self.xs, self.ys, indexing="ij")
        free = (X >= area.x_min + self.edge) & (X <= area.x_max - self.edge)
        free &= (Y >= area.y_min + self.edge) & (Y <= area.y_max - self.edge)
        pad = _PAD_CELLS[cell_m] * cell_m
        #: Clearance of a free cell's centre from the inflated boxes, m.
        self.pad_m = pad
        for x0, y0, x1, y1, _h in self.inflated:
            free &= ~((X >= x0 - pad) & (X <= x1 + pad) & (Y >= y0 - pad) & (Y <= y1 + pad))
        self.free = free
        #: Component label per cell (0 = not free); 4-connectivity (see module docstring).
        if cell_m == CELL_M:
            self.labels, self.n_components = _label_components(free)
        else:  # the same scan-order labels, compiled (a fine grid has 16 times the cells)
            labels, n = ndimage.label(free)
            self.labels, self.n_components = labels.astype(np.intp), int(n)
        self.sizes = np.bincount(self.labels.ravel(), minlength=self.n_components + 1)
        self.sizes[0] = 0

    @property
    def street_extra_m(self) -> float:
        """Streets narrower than ``2 street_margin_m`` plus this are not (all) drivable on this grid."""
        return 1.5 * CELL_M if self.cell_m == CELL_M else 5.0

    @property
    def connected_share(self) -> float:
        """Share of the free cells in the largest component (0 without free ground)."""
        return float(self.sizes[self.largest_component] / self.n_free) if self.n_free else 0.0

    @property
    def n_free(self) -> int:
        """Number of free cells."""
        return int(self.free.sum())

    @property
    def largest_component(self) -> int:
        """Label of the largest component (0 if there is no free ground)."""
        return int(np.argmax(self.sizes)) if self.n_free else 0

    def centre(self, cell: tuple[int, int]) -> F64:
        """(2,) local position (m) of the centre of ``cell`` = (i, j)."""
        return np.array([self.xs[cell[0]], self.ys[cell[1]]])

    def cell(self, p: F64) -> tuple[int, int]:
        """The (i, j) grid cell holding point ``p`` (2,), clamped to the grid."""
        a = self.area
        i = int(np.clip((p[0] - a.x_min) / (a.width_m / self.nx), 0, self.nx - 1))
        j = int(np.clip((p[1] - a.y_min) / (a.height_m / self.ny), 0, self.ny - 1))
        return i, j

    def entry_cell(self, p: F64) -> tuple[int, int]:
        """``p``'s own cell if free, else the nearest free cell ``p`` reaches in a straight line.

        ``p`` (a start given in the scenario) may lie inside the street margin, where the
        plain nearest free cell can be on the far side of a building corner.
        """
        c = self.cell(p)
        if self.free[c]:
            return c
        ii, jj = np.nonzero(self.free)
        if ii.size == 0:
            raise ValueError("no free ground")
        d = (self.xs[ii] - p[0]) ** 2 + (self.ys[jj] - p[1]) ** 2
        order = np.argsort(d, kind="stable")[:2000]
        ends = np.column_stack([self.xs[ii[order]], self.ys[jj[order]], np.full(order.size, SEGMENT_Z_M)])
        clear = line_of_sight_clear(np.array([p[0], p[1], SEGMENT_Z_M]), ends, self.buildings)
        k = int(order[int(np.argmax(clear))]) if clear.any() else int(order[0])
        return int(ii[k]), int(jj[k])

    def component_cells(self, label: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(i indices, j indices) of the cells of component ``label``, in scan order."""
        ii, jj = np.nonzero(self.labels == label)
        return ii, jj

    def astar(self, a: tuple[int, int], b: tuple[int, int]) -> list[tuple[int, int]] | None:
        """8-connected grid A* without corner cutting; None if ``b`` is not reachable."""
        free = self.free
        nx, ny = self.nx, self.ny
        g = {a: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        openq = [(math.dist(a, b), 0.0, a)]
        closed: set[tuple[int, int]] = set()
        while openq:
            _, gc, cur = heapq.heappop(openq)
            if cur == b:
                path = [cur]
                while cur in parent:
                    cur = parent[cur]
                    path.append(cur)
                return path[::-1]
            if cur in closed:
                continue
            closed.add(cur)
            ci, cj = cur
            for di, dj, c in _STEPS:
                ni, nj = ci + di, cj + dj
                if not (0 <= ni < nx and 0 <= nj < ny) or not free[ni, nj]:
                    continue
                if di and dj and not (free[ci + di, cj] and free[ci, cj + dj]):
                    continue  # no corner cutting
                ng = gc + c
                nb = (ni, nj)
                if ng < g.get(nb, math.inf):
                    g[nb] = ng
                    parent[nb] = cur
                    heapq.heappush(openq, (ng + math.dist(nb, b), ng, nb))
        return None


def free_ground(area: Area, buildings: F64, street_margin_m: float) -> FreeGround:
    """The map's free ground: the 10 m grid, or the fine one where that splits it (module docstring)."""
    coarse = FreeGround(area, buildings, street_margin_m, CELL_M)
    if coarse.connected_share >= CONNECTED_SHARE:
        return coarse
    return FreeGround(area, buildings, street_margin_m, FINE_CELL_M)


def _label_components(free: NDArray[np.bool_]) -> tuple[NDArray[np.intp], int]:
    """4-connected component labels of ``free`` (1, 2, ... in scan order; 0 = not free)."""
    nx, ny = free.shape
    labels = np.zeros((nx, ny), dtype=np.intp)
    flat = free.ravel()
    lab = labels.ravel()  # a view: filling it fills ``labels``
    n = 0
    for seed in np.flatnonzero(flat):
        if lab[seed]:
            continue
        n += 1
        lab[seed] = n
        queue = deque([int(seed)])
        while queue:
            k = queue.popleft()
            i, j = divmod(k, ny)
            for nb, ok in ((k - ny, i > 0), (k + ny, i < nx - 1), (k - 1, j > 0), (k + 1, j < ny - 1)):
                if ok and flat[nb] and not lab[nb]:
                    lab[nb] = n
                    queue.append(nb)
    return labels, n

