"""Camera visibility model: gimbaled nadir cone footprint and building occlusion.

Pure numpy with broadcasting; the same code serves the simulator's camera, the truth
log, and the planner's cost (paper eqs. 4-5 with the errata of ``docs/method.md`` §6:
R_con is the disc of radius h*tan(theta) around the UAV's ground point, not an area).

Buildings are axis-aligned boxes ``[x_min, y_min, x_max, y_max, height]`` standing on
the ground (z in [0, height]); boxes are closed, so a line of sight that touches a wall
or a roof edge counts as blocked (the conservative reading of the slab test).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TARGET_HEIGHT_M",
    "in_footprint",
    "line_of_sight_clear",
    "visible",
]

#: Height of the target point used for line-of-sight tests, so rays do not graze the ground.
TARGET_HEIGHT_M = 0.5
_EPS = 1e-9


def in_footprint(
    uav_xy: ArrayLike, altitude_m: ArrayLike, target_xy: ArrayLike, tan_fov: float
) -> NDArray[np.bool_]:
    """True where the target's horizontal distance to the UAV is <= altitude * tan(fov).

    Args:
        uav_xy: (..., 2) UAV ground points.
        altitude_m: (...) UAV heights above ground.
        target_xy: (..., 2) target ground points (broadcast against ``uav_xy``).
        tan_fov: tangent of the cone half angle.
    """
    d = np.asarray(uav_xy, dtype=np.float64) - np.asarray(target_xy, dtype=np.float64)
    r2 = d[..., 0] ** 2 + d[..., 1] ** 2
    reach = np.asarray(altitude_m, dtype=np.float64) * tan_fov
    return r2 <= reach * reach


def line_of_sight_clear(
    sensor_xyz: ArrayLike, target_xyz: ArrayLike, buildings: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """True where the segment sensor -> target crosses no building (slab method).

    Args:
        sensor_xyz: (..., 3) segment starts (UAV positions).
        target_xyz: (..., 3) segment ends (broadcast against ``sensor_xyz``).
        buildings: (B, 5) boxes x_min, y_min, x_max, y_max, height.

    Returns:
        (...) boolean array. A hit needs t_lo <= t_hi and t_lo < 1 - eps, so a segment
        that merely ends on a wall (a target at the foot of a building) is not blocked.
    """
    s = np.asarray(sensor_xyz, dtype=np.float64)
    t = np.asarray(target_xyz, dtype=np.float64)
    s, t = np.broadcast_arrays(s, t)
    shape = s.shape[:-1]
    if buildings.shape[0] == 0:
        return np.ones(shape, dtype=bool)
    lo = np.stack(
        [buildings[:, 0], buildings[:, 1], np.zeros(buildings.shape[0])], axis=-1
    )  # (B, 3)
    hi = np.stack([buildings[:, 2], buildings[:, 3], buildings[:, 4]], axis=-1)
    S = s[..., None, :]  # (..., 1, 3)
    D = (t - s)[..., None, :]
    parallel = np.abs(D) < _EPS
    outside = (S < lo) | (S > hi)
    miss = np.any(parallel & outside, axis=-1)  # (..., B)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(parallel, 1.0, D)
        t1 = (lo - S) * inv
        t2 = (hi - S) * inv
    tmin = np.where(parallel, -np.inf, np.minimum(t1, t2))
    tmax = np.where(parallel, np.inf, np.maximum(t1, t2))
    t_lo = np.maximum(np.max(tmin, axis=-1), 0.0)
    t_hi = np.minimum(np.min(tmax, axis=-1), 1.0)
    hit = (~miss) & (t_lo <= t_hi) & (t_lo < 1.0 - _EPS)
    clear: NDArray[np.bool_] = ~np.any(hit, axis=-1)
    return clear


def visible(
    uav_xyz: ArrayLike,
    target_xy: ArrayLike,
    buildings: NDArray[np.float64],
    tan_fov: float,
    target_height_m: float = TARGET_HEIGHT_M,
) -> NDArray[np.bool_]:
    """R_vis = R_con ∩ R_in (paper eq. 4): in the footprint and with a clear line of sight.

    Args:
        uav_xyz: (..., 3) UAV positions (z = height above ground).
        target_xy: (..., 2) target ground positions, broadcast against ``uav_xyz``.
        buildings: (B, 5) boxes.
        tan_fov: tangent of the camera cone half angle.
        target_height_m: height of the target's sight point above the ground, m.

    Returns:
        The broadcast shape of the inputs without their last axis: True where visible.
    """
    u = np.asarray(uav_xyz, dtype=np.float64)
    g = np.asarray(target_xy, dtype=np.float64)
    u, g2 = np.broadcast_arrays(u, np.concatenate([g, np.full(g.shape[:-1] + (1,), target_height_m)], axis=-1))
    cone = in_footprint(u[..., :2], u[..., 2], g2[..., :2], tan_fov)
    out = np.zeros(cone.shape, dtype=bool)
    if not cone.any():
        return out
    # Only test occlusion where the footprint test passed (the expensive part). Boolean
    # masking rather than np.nonzero, which refuses 0-d arrays (one UAV, one target).
    out[cone] = line_of_sight_clear(u[cone], g2[cone], buildings)
    return out
