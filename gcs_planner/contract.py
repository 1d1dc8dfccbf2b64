"""The planner contract shared by the live ground station and the in-process experiments.

A planner is pure: it receives what the ground station knows at a decision instant
(each UAV's reported state and parameters, the camera fixes received since the last
decision) and returns roll commands. It never touches sockets, clocks or global RNG;
its generator is passed in at construction.

Frames: local ENU metres of the scenario; yaw in radians from north, clockwise; a
positive roll banks right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from uavworld.arrays import F64

__all__ = ["Decision", "Planner", "TargetFix", "UavObs"]


@dataclass(frozen=True)
class UavObs:
    """One UAV as the ground station sees it at a decision instant.

    Attributes:
        sysid: MAVLink system id (1-based); stable identity across decisions.
        east, north: position, metres (local ENU).
        alt_m: height above ground, metres.
        yaw_rad: heading, rad from north clockwise.
        roll_rad: current roll (the roll "u_i(k)" now applied, for the smoothness term).
        airspeed_mps, roll_limit_rad, tan_fov: the vehicle's parameters as read from it.
        wind_east_mps, wind_north_mps: the wind the ground station believes this vehicle flies
            in (from the vehicle's own ``WIND`` estimate, filtered; 0 until one arrives).
        roll_lag_s: time constant of the first-order response through which the vehicle flies
            a roll command, seconds, as the ground station identified it
            (:mod:`gcs_planner.fleet.roll_tracker`); 0: the command is flown at once (the
            paper's model).
        turn_gain: the vehicle's heading rate over the coordinated-turn rate
            ``g tan(roll) / v`` (1: the paper's model).
        sep_margin_m: this vehicle's separation margin, metres, added to the cost's separation
            distances of every pair it is in (the prediction error the ground station measured
            for it; 0: none).
        pointable: [ours] the camera is on a pointable gimbal (``[sensor] gimbal = "pointable"``,
            :mod:`uavworld.camera`); False: the paper's nadir cone. The planner assumes a
            pointable gimbal looks at the predicted target (the region of interest the ground
            station commands, ``Decision.gimbal_roi``): it sees the target within
            :func:`uavworld.camera.pointable_reach_m` of its ground point, line of sight permitting.
        max_tilt_rad: pointable only: largest tilt of the boresight from straight down, rad.
        max_range_m: pointable only: largest slant range at which the target is recognised, m.
        has_camera: False for a vehicle without a camera (none answered at bring-up): it is
            flown (anti-collision, smoothness, the approach term) but never counts as seeing
            the target nor as searching.
    """

    sysid: int
    east: float
    north: float
    alt_m: float
    yaw_rad: float
    roll_rad: float
    airspeed_mps: float
    roll_limit_rad: float
    tan_fov: float
    wind_east_mps: float = 0.0
    wind_north_mps: float = 0.0
    roll_lag_s: float = 0.0
    turn_gain: float = 1.0
    sep_margin_m: float = 0.0
    pointable: bool = False
    max_tilt_rad: float = 0.0
    max_range_m: float = math.inf
    has_camera: bool = True


@dataclass(frozen=True)
class TargetFix:
    """A geolocated target detection (from CAMERA_TRACKING_GEO_STATUS), local ENU.

    ``h_acc_m`` is the 1-sigma horizontal accuracy used as measurement noise.
    """

    sysid: int
    t_s: float
    position: F64
    velocity: F64 | None
    h_acc_m: float
    vel_acc_mps: float | None = None


@dataclass(frozen=True)
class Decision:
    """What one planning step produced.

    Attributes:
        t_s: decision time (sim time).
        sysids: the UAVs planned for, in the order of the arrays below.
        roll_cmd: (N,) first roll command of each UAV's plan, radians (what is applied).
        plan: (N, L) planned roll sequence, radians.
        predicted_paths: (N, L, 2) predicted UAV positions over the horizon (ENU m).
        target_pred: (L, 2) predicted target positions over the horizon.
        target_cov: (L, 2, 2) predicted target position covariances.
        target_est: (6,) filtered target state [x, y, vx, vy, ax, ay] at t_s.
        target_est_cov: (6, 6) its covariance.
        cost: cost of the chosen plan (nan for planners without a cost).
        nfev: cost evaluations spent on this decision.
        solve_s: wall time spent deciding, seconds (measured by the caller's clock source).
        info: optimizer-specific diagnostics (reaction counts, convergence history, ...).
        airspeed_cmd: optional (N,) airspeed commands, m/s; None means "keep the airspeed".
            Only the LGVF-phase baseline sets it; the live MAVLink link does not apply it.
        gimbal_roi: [ours] optional (N, 3) regions of interest, ENU m (z above ground), one per
            UAV of ``sysids``: where each pointable gimbal is to look (the estimated target
            while tracking, the search's aim while searching); a row of NaN: no region of
            interest (the gimbal's neutral, straight down). None: no gimbal to point (a nadir
            fleet), nothing is sent.
    """

    t_s: float
    sysids: tuple[int, ...]
    roll_cmd: F64
    plan: F64
    predicted_paths: F64
    target_pred: F64
    target_cov: F64
    target_est: F64
    target_est_cov: F64
    cost: float
    nfev: int
    solve_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    airspeed_cmd: F64 | None = None
    gimbal_roi: F64 | None = None


class Planner(Protocol):
    """Receding-horizon planner: one call per sample time."""

    method: str

    def decide(self, t_s: float, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> Decision:
        """Fuse ``fixes`` into the target estimate and plan for ``uavs`` (any subset/order)."""
        ...
