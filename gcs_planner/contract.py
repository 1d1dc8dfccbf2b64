"""The planner contract shared by the live ground station and the in-process experiments.

A planner is pure: it receives what the ground station knows at a decision instant
(each UAV's reported state and parameters, the camera fixes received since the last
decision) and returns roll commands. It never touches sockets, clocks or global RNG;
its generator is passed in at construction.

Frames: local ENU metres of the scenario; yaw in radians from north, clockwise; a
positive roll banks right.
"""

from __future__ import annotations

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


class Planner(Protocol):
    """Receding-horizon planner: one call per sample time."""

    method: str

    def decide(self, t_s: float, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> Decision:
        """Fuse ``fixes`` into the target estimate and plan for ``uavs`` (any subset/order)."""
        ...
