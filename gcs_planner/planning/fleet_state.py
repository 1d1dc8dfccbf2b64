"""The UAVs at a decision instant as arrays: what the cost, the search and LGVF plan from (pure).

:class:`FleetState` turns the planner contract's per-UAV :class:`~gcs_planner.contract.UavObs`
into (N,) arrays in the given order (ENU m, rad, m/s), checked once. A row whose camera
footprint is under 1 mm (:func:`is_obstacle`) is an obstacle the ground station does not
command (a piloted or lost vehicle, :mod:`gcs_planner.fleet.obstacles`): the cost counts it in
the anti-collision term only, and no plan of it is ever sent.

[ours] Each row's camera is the paper's nadir cone or a pointable gimbal (``pointable``,
:mod:`uavworld.camera`); the planner assumes a pointable gimbal looks at the predicted target
(the region of interest the ground station commands), so the camera's planning footprint is
the disc :attr:`FleetState.reach_m`: ``h tan(theta)`` for a nadir camera,
:func:`uavworld.camera.pointable_reach_m` for a pointable one. A row without a camera
(``camera`` 0) is flown like the others but never sees (:attr:`FleetState.has_camera`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_planner.contract import UavObs
from gcs_planner.planning.cost_kernel import OBSTACLE_REACH2_M2
from uavworld.arrays import F64
from uavworld.camera import pointable_reach_m
from uavworld.visibility import TARGET_HEIGHT_M

__all__ = ["FleetState", "is_obstacle"]


def is_obstacle(uav: UavObs) -> bool:
    """True for an obstacle row (footprint under 1 mm): in J_AC only, never commanded."""
    return (uav.alt_m * uav.tan_fov) ** 2 < OBSTACLE_REACH2_M2


def _unset() -> F64:
    return np.zeros(0)


@dataclass(frozen=True)
class FleetState:
    """The UAVs at the decision instant as arrays of shape (N,) (ENU m, rad, m/s).

    ``roll_lag`` (s), ``turn_gain`` and ``sep_margin`` (m) are each vehicle's identified roll
    response and separation margin (:class:`~gcs_planner.contract.UavObs`); left empty they are
    the paper's model: no lag, gain 1, no margin. ``pointable`` (1: a pointable gimbal, 0:
    nadir), ``max_tilt`` (rad), ``max_range`` (m) and ``camera`` (1: has a camera) are each
    vehicle's sensor; left empty: the paper's nadir camera on every row.
    """

    sysids: tuple[int, ...]
    east: F64
    north: F64
    yaw: F64
    roll: F64
    airspeed: F64
    alt: F64
    roll_limit: F64
    tan_fov: F64
    roll_lag: F64 = field(default_factory=_unset)
    turn_gain: F64 = field(default_factory=_unset)
    sep_margin: F64 = field(default_factory=_unset)
    pointable: F64 = field(default_factory=_unset)
    max_tilt: F64 = field(default_factory=_unset)
    max_range: F64 = field(default_factory=_unset)
    camera: F64 = field(default_factory=_unset)

    def __post_init__(self) -> None:
        n = len(self.sysids)
        for name, default in (("roll_lag", 0.0), ("turn_gain", 1.0), ("sep_margin", 0.0), ("pointable", 0.0),
                              ("max_tilt", 0.0), ("max_range", math.inf), ("camera", 1.0)):
            if np.asarray(getattr(self, name)).size == 0:
                object.__setattr__(self, name, np.full(n, default))

    @classmethod
    def from_obs(cls, uavs: Sequence[UavObs]) -> FleetState:
        """Build from the planner contract's per-UAV observations (in the given order)."""
        def arr(name: str) -> F64:
            return np.array([float(getattr(u, name)) for u in uavs], dtype=np.float64)

        fs = cls(
            sysids=tuple(int(u.sysid) for u in uavs),
            east=arr("east"), north=arr("north"), yaw=arr("yaw_rad"), roll=arr("roll_rad"),
            airspeed=arr("airspeed_mps"), alt=arr("alt_m"), roll_limit=arr("roll_limit_rad"),
            tan_fov=arr("tan_fov"), roll_lag=arr("roll_lag_s"), turn_gain=arr("turn_gain"),
            sep_margin=arr("sep_margin_m"), pointable=arr("pointable"), max_tilt=arr("max_tilt_rad"),
            max_range=arr("max_range_m"), camera=arr("has_camera"),
        )
        fs.validate()
        return fs

    def validate(self) -> None:
        """Raise ValueError on non-finite or non-physical values."""
        for name in ("east", "north", "yaw", "roll", "airspeed", "alt", "roll_limit", "tan_fov", "roll_lag",
                     "turn_gain", "sep_margin"):
            a = getattr(self, name)
            if a.shape != (len(self.sysids),) or not np.all(np.isfinite(a)):
                raise ValueError(f"FleetState.{name}: expected {len(self.sysids)} finite values")
        for name in ("pointable", "max_tilt", "max_range", "camera"):
            a = getattr(self, name)
            if a.shape != (len(self.sysids),) or np.any(np.isnan(a)):
                raise ValueError(f"FleetState.{name}: expected {len(self.sysids)} values")
        if not (np.all(np.isin(self.pointable, (0.0, 1.0))) and np.all(np.isin(self.camera, (0.0, 1.0)))):
            raise ValueError("FleetState: pointable and camera must be 0 or 1")
        if np.any(~np.isfinite(self.max_tilt)) or np.any(self.max_tilt < 0) or np.any(self.max_tilt >= 0.5 * math.pi):
            raise ValueError("FleetState: max_tilt must be in [0, pi/2) rad")
        if np.any(self.max_range <= 0):
            raise ValueError("FleetState: max_range must be > 0 (inf: no limit)")
        if np.any(self.airspeed <= 0) or np.any(self.roll_limit <= 0) or np.any(self.tan_fov <= 0):
            raise ValueError("FleetState: airspeed, roll_limit and tan_fov must be > 0")
        if np.any(self.roll_lag < 0) or np.any(self.turn_gain <= 0) or np.any(self.sep_margin < 0):
            raise ValueError("FleetState: roll_lag and sep_margin must be >= 0, turn_gain > 0")

    @property
    def n(self) -> int:
        """Number of UAV rows N."""
        return len(self.sysids)

    @property
    def reach_m(self) -> F64:
        """(N,) planning footprint radius, m: :meth:`sensor_reach_m` for the default target height."""
        return self.sensor_reach_m(TARGET_HEIGHT_M)

    def sensor_reach_m(self, target_height_m: float) -> F64:
        """(N,) horizontal radius within which each camera sees the target (occlusion aside), m.

        ``h tan(theta)`` (the nadir footprint) on a nadir row; on a pointable row, whose gimbal
        the planner assumes pointed at the target, :func:`uavworld.camera.pointable_reach_m`
        of its height above the target's sight point (``target_height_m``).
        """
        nadir = self.alt * self.tan_fov
        point = self.pointable > 0.5
        if not point.any():
            return nadir  # the paper's footprint, bit for bit
        reach = nadir.copy()
        for i in np.flatnonzero(point):
            reach[i] = float(pointable_reach_m(self.alt[i] - target_height_m, math.atan(float(self.tan_fov[i])),
                                               float(self.max_tilt[i]), float(self.max_range[i])))
        return reach

    @property
    def commanded(self) -> NDArray[np.bool_]:
        """(N,) False for an obstacle row (footprint under 1 mm, :data:`OBSTACLE_REACH2_M2`)."""
        cmd: NDArray[np.bool_] = (self.alt * self.tan_fov) ** 2 >= OBSTACLE_REACH2_M2
        return cmd

    @property
    def has_camera(self) -> NDArray[np.bool_]:
        """(N,) True for a row whose camera can see: commanded (not an obstacle) and with a camera."""
        cam: NDArray[np.bool_] = self.commanded & (self.camera > 0.5)
        return cam
