"""Where the planner points each pointable gimbal: the regions of interest of a decision (pure).

[ours] The planner plans for a pointable gimbal as if it looked at the predicted target
(:attr:`gcs_planner.planning.fleet_state.FleetState.reach_m`), so a decision carries the
regions of interest that make it so (``Decision.gimbal_roi``, (N, 3) ENU m, z above the
ground), which the in-process loop (:func:`tools.closed_loop.world_adapters.apply_gimbal_commands`)
and the live link (``MAV_CMD_DO_SET_ROI_LOCATION``) send to the vehicles:

- **tracking**: the estimated target, half a sample time ahead (the middle of the interval the
  decision is flown over: the gimbal holds a fixed location until the next decision), at the
  target's sight point height;
- **searching** (belief search): the aim of the search's negative information
  (:meth:`gcs_planner.planning.search.belief.TargetBelief.in_view`, the richest belief cell
  each camera can see); no aim (ring search, or nothing in view): a row of NaN, the gimbal's
  neutral (straight down).

A row without a pointable camera (nadir, no camera, an obstacle row) is NaN; a fleet with no
pointable camera gets None (nothing to send: every nadir run stays as before).
"""

from __future__ import annotations

import numpy as np

from gcs_planner.planning.fleet_state import FleetState
from uavworld.arrays import F64
from uavworld.visibility import TARGET_HEIGHT_M

__all__ = ["pointable_rows", "search_roi", "tracking_roi"]


def pointable_rows(fleet: FleetState) -> np.ndarray:
    """(N,) True for the rows whose gimbal the planner points (a pointable camera, commanded)."""
    rows: np.ndarray = (fleet.pointable > 0.5) & fleet.has_camera
    return rows


def tracking_roi(fleet: FleetState, est: F64, sample_time_s: float,
                 target_height_m: float = TARGET_HEIGHT_M) -> F64 | None:
    """(N, 3) the estimated target ``est`` ([x, y, vx, vy, ...]) half a step ahead on each pointable row, or None."""
    rows = pointable_rows(fleet)
    if not rows.any():
        return None
    e = np.asarray(est, dtype=np.float64)
    aim = np.array([e[0] + 0.5 * sample_time_s * e[2], e[1] + 0.5 * sample_time_s * e[3], target_height_m])
    out = np.full((fleet.n, 3), np.nan)
    if np.all(np.isfinite(aim)):
        out[rows] = aim
    return out


def search_roi(fleet: FleetState, aims: F64 | None) -> F64 | None:
    """(N, 3) the search's aims (``TargetBelief.last_aims``, NaN: none) on each pointable row, or None."""
    rows = pointable_rows(fleet)
    if not rows.any():
        return None
    out = np.full((fleet.n, 3), np.nan)
    if aims is not None and np.shape(aims) == (fleet.n, 3):
        out[rows] = np.asarray(aims, dtype=np.float64)[rows]
    return out
