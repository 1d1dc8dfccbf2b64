"""Which buildings can block a camera's line of sight to a predicted target, and the raster's cell (pure).

The cost (:mod:`gcs_planner.planning.cost`) tests the line of sight from each UAV whose
planning footprint (:meth:`gcs_planner.planning.fleet_state.FleetState.sensor_reach_m`) covers
the predicted target against the buildings near that target. The pointable gimbal's footprint
(about 565 m at 200 m of altitude with the default 20 deg cone and 60 deg tilt) is eight times
the nadir one's area, so "near" is taken by height as well as by distance:

- a line of sight from a camera at height ``a`` and horizontal distance ``d <= R`` down to the
  target's sight point at ``tz`` is at height ``tz + (a - tz) s / d >= tz + (a - tz) s / R``
  where it is ``s`` from the target horizontally. A box of height ``hb`` whose footprint lies
  further than ``(hb - tz) R / (a - tz)`` from the target therefore cannot block it: the
  line of sight passes above it everywhere over its footprint. :func:`los_slope` is the
  largest ``R / (a - tz)`` of the fleet, :func:`near_buildings` keeps the boxes within
  ``min(R_max, (hb - tz) slope) + 1 m`` (the metre a margin against rounding). The filter is
  exact: the boxes it drops cannot change any line-of-sight test the cost makes (so the
  nadir cost keeps its bits), and it makes the compiled test cheaper for both sensors.
- the line-of-sight raster (``CostConfig.visibility = "raster"``) covers the footprint square
  of side ``2 R_max``; with a pointable camera its cell grows so that the side has at most
  ``CostConfig.raster_max_cells`` cells (:func:`raster_cell_m`), a nadir fleet keeps
  ``raster_cell_m`` exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.cost_kernel import OBSTACLE_REACH2_M2
from uavworld.arrays import F64
from uavworld.visibility import TARGET_HEIGHT_M

__all__ = ["BOX_MARGIN_M", "los_slope", "near_buildings", "pull_sigma", "raster_cell_m"]

#: Added to each box's blocking radius, m (a margin against rounding, not needed by the geometry).
BOX_MARGIN_M = 1.0


def los_slope(alt: F64, reach: F64, has_camera: NDArray[np.bool_], target_height_m: float, pad_m: float = 0.0) -> float:
    """The largest ``(R_i + pad) / (a_i - tz)`` over the rows that see (inf if one flies at or below ``tz``).

    ``pad_m`` widens every reach (the raster's cells reach a cell and a half beyond it).
    0 for a fleet without a camera (no line of sight is ever tested).
    """
    cam = np.asarray(has_camera, dtype=bool)
    if not cam.any():
        return 0.0
    dz = np.asarray(alt, dtype=np.float64)[cam] - target_height_m
    if np.any(dz <= 0.0):
        return math.inf
    return float(np.max((np.asarray(reach, dtype=np.float64)[cam] + pad_m) / dz))


def near_buildings(buildings: F64, point: F64, radius_m: float, *, slope: float = math.inf,
                   target_height_m: float = TARGET_HEIGHT_M) -> F64:
    """Rows of ``buildings`` (B, 5) that can block a line of sight to ``point`` (2,) from within ``radius_m``.

    A box is kept if its footprint comes within ``radius_m`` of the point and, with a finite
    ``slope`` (:func:`los_slope`), within ``(height - target_height_m) slope + BOX_MARGIN_M``
    of it (see the module docstring). ``slope = inf``: by distance only. The rows come nearest
    first (stable: equally near boxes in file order).
    """
    if buildings.shape[0] == 0:
        return buildings.reshape(0, 5)
    dx = np.maximum(0.0, np.maximum(buildings[:, 0] - point[0], point[0] - buildings[:, 2]))
    dy = np.maximum(0.0, np.maximum(buildings[:, 1] - point[1], point[1] - buildings[:, 3]))
    r = np.full(buildings.shape[0], float(radius_m))
    if math.isfinite(slope):
        r = np.minimum(r, np.maximum(buildings[:, 4] - target_height_m, 0.0) * slope + BOX_MARGIN_M)
    d2 = dx * dx + dy * dy
    keep = np.flatnonzero(d2 <= r * r)
    # nearest first: a line of sight is lowest near the target, where a blocking box is most
    # likely, and the compiled test stops at the first box that blocks (the answer is the same
    # in any order)
    near: F64 = buildings[keep[np.argsort(d2[keep], kind="stable")]]
    return near


def raster_cell_m(cell_m: float, max_cells: int, r_max: float, pointable: bool) -> float:
    """The raster's cell, m: ``cell_m``, or (a pointable fleet) larger so that ``2 r_max`` spans ``max_cells``."""
    if not pointable:
        return float(cell_m)
    return max(float(cell_m), 2.0 * r_max / max_cells)


def pull_sigma(reach: F64, pointable: NDArray[np.bool_], pull_m: float, sigma_m: float,
               pointable_sigma_m: float) -> tuple[F64, F64]:
    """(N,) squared approach radii and (N,) ``1 / (2 sigma^2)`` of the cost's centring reward.

    A nadir row: its footprint ``reach`` and ``sigma_m`` (the paper's terms, bit for bit). A
    pointable row: ``pull_m`` within its reach (0: the reach) and ``pointable_sigma_m`` (0:
    ``sigma_m``); see :class:`gcs_planner.planning.cost.CostConfig`. A pointable row's squared
    radius is kept above the obstacle threshold (:data:`~gcs_planner.planning.cost_kernel.OBSTACLE_REACH2_M2`).
    """
    point = np.asarray(pointable, dtype=bool)
    pull = np.where(point & (pull_m > 0), np.minimum(pull_m, reach), reach)
    sigma = np.where(point & (pointable_sigma_m > 0), pointable_sigma_m, sigma_m)
    pull2: F64 = np.where(point, np.maximum(pull * pull, OBSTACLE_REACH2_M2), reach * reach)
    inv: F64 = 1.0 / (2.0 * sigma * sigma)
    return pull2, inv
