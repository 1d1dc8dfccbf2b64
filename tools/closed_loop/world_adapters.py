"""The in-process stand-ins for the MAVLink links: the world as the planner sees it, and back.

The live system joins the simulator's world and the ground station's planner by MAVLink over
UDP; in-process, these functions do the links' work on the same objects, so a planner gets the
same inputs either way (up to the wire's float32 rounding):

- world -> planner: :func:`uav_observations` (each vehicle's state, as ATTITUDE and
  LOCAL_POSITION_NED report it, with the ground station's filtered wind, :class:`WindReports`),
  :func:`camera_fixes` / :func:`detection_to_fix` (the cameras' CAMERA_TRACKING_GEO_STATUS), and
  the DIAGNOSTIC :func:`oracle_fixes`;
- planner -> world: :func:`apply_roll_commands` (the first roll of each UAV's plan, as
  SET_ATTITUDE_TARGET carries it), :func:`apply_airspeed_commands` and
  :func:`apply_gimbal_commands` (each pointable gimbal's region of interest, as
  MAV_CMD_DO_SET_ROI_LOCATION carries it).

Never the world's truth: the planner gets reported states, the vehicles' own wind estimates and
camera fixes, not the true wind or the target's state (except through :func:`oracle_fixes`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.fleet.wind import WindFilter
from sim_vehicle.wind_estimate import WIND_RATE_HZ
from sim_vehicle.world import Detection, World

__all__ = [
    "WindReports",
    "apply_airspeed_commands",
    "apply_gimbal_commands",
    "apply_roll_commands",
    "camera_fixes",
    "detection_to_fix",
    "oracle_fixes",
    "uav_observations",
]


def detection_to_fix(det: Detection) -> TargetFix:
    """A world detection as the ground station receives it (same ENU frame, sysid = index + 1)."""
    return TargetFix(
        sysid=det.uav_index + 1,
        t_s=det.t_s,
        position=np.asarray(det.position, dtype=np.float64).copy(),
        velocity=np.asarray(det.velocity, dtype=np.float64).copy(),
        h_acc_m=float(det.h_acc_m),
        vel_acc_mps=float(det.vel_acc_mps),
    )


def camera_fixes(world: World) -> list[TargetFix]:
    """The fixes the cameras report now (what the live endpoints send)."""
    return [detection_to_fix(d) for d in world.detections()]


def oracle_fixes(world: World) -> list[TargetFix]:
    """DIAGNOSTIC only (``RunSpec.oracle_fixes``): one noise-free fix of the true target now.

    Given whether or not any camera sees the target, with a nominal 1 m / 0.5 m/s accuracy.
    """
    xy, v = world.target_state()
    return [TargetFix(sysid=1, t_s=world.t_s, position=np.asarray(xy, dtype=float).copy(),
                      velocity=np.asarray(v, dtype=float).copy(), h_acc_m=1.0, vel_acc_mps=0.5)]


class WindReports:
    """The ground station's view of the wind, in-process, as the live one builds it.

    Each vehicle's onboard estimate (``world.wind_estimate``) is "reported" at the simulator's
    ``WIND`` rate (:data:`sim_vehicle.wind_estimate.WIND_RATE_HZ`, sim time) and fused by the
    ground station's own per-vehicle :class:`gcs_planner.fleet.wind.WindFilter`, so the planner
    gets the same filtered wind in-process as over MAVLink (up to the wire's float32 rounding).
    Call :meth:`on_tick` after every physics tick.

    Args:
        n: number of vehicles (one filter each, named ``uav1`` ...).
    """

    def __init__(self, n: int) -> None:
        self.filters = [WindFilter(name=f"uav{i + 1}") for i in range(n)]
        self._period = 1.0 / WIND_RATE_HZ
        self._next_s = 0.0

    def on_tick(self, world: World) -> None:
        """Feed every filter the vehicles' estimates if a WIND report is due at ``world.t_s``."""
        if world.t_s + 1e-9 < self._next_s:
            return
        for i, f in enumerate(self.filters):
            speed, direction = world.wind_estimate.speed_direction(i)
            f.update(world.t_s, direction, speed)
        while self._next_s <= world.t_s + 1e-9:
            self._next_s += self._period

    def en(self) -> np.ndarray:
        """(N, 2) filtered (east, north) winds, m/s."""
        return np.array([f.en for f in self.filters], dtype=np.float64).reshape(-1, 2)


def uav_observations(world: World, wind: WindReports | None = None) -> list[UavObs]:
    """The fleet as the ground station sees it (actual roll, as ATTITUDE reports it).

    Args:
        world: the simulated world.
        wind: the ground station's filtered view of each vehicle's WIND reports; without one,
            each vehicle's raw onboard estimate (``world.wind_estimate``). Never the world's
            true wind.
    """
    wind_en = wind.en() if wind is not None else world.wind_estimate.estimates()
    s = world.scenario.map.sensor  # the camera as the map describes it (the ground station has the map)
    gimbal: dict[str, Any] = ({"pointable": True, "max_tilt_rad": s.max_tilt_rad, "max_range_m": s.max_range_m}
                              if s.pointable else {})
    return [
        UavObs(
            sysid=i + 1,
            east=float(world.east[i]),
            north=float(world.north[i]),
            alt_m=float(world.altitude[i]),
            yaw_rad=float(world.yaw[i]),
            roll_rad=float(world.roll[i]),
            airspeed_mps=float(world.airspeed[i]),
            roll_limit_rad=float(world.roll_limit[i]),
            tan_fov=float(world.tan_fov[i]),
            wind_east_mps=float(wind_en[i, 0]),
            wind_north_mps=float(wind_en[i, 1]),
            **gimbal,
        )
        for i in range(world.n)
    ]


def apply_gimbal_commands(world: World, decision: Decision) -> int:
    """Point each pointable gimbal at the decision's region of interest; returns how many were set.

    ``decision.gimbal_roi`` (:mod:`gcs_planner.planning.gimbal`): a finite row is a region of
    interest (:meth:`sim_vehicle.world.World.set_gimbal_roi`), a row of NaN the gimbal's
    neutral (straight down). Nothing is sent for a nadir world or a decision without one, so a
    nadir run is unchanged.

    Raises:
        ValueError: for a region of interest of the wrong shape or partly NaN.
    """
    roi = decision.gimbal_roi
    if roi is None or not world.pointable:
        return 0
    roi = np.asarray(roi, dtype=np.float64)
    if roi.shape != (len(decision.sysids), 3):
        raise ValueError(f"gimbal_roi has shape {roi.shape}, expected ({len(decision.sysids)}, 3)")
    for sysid, row in zip(decision.sysids, roi, strict=True):
        finite = np.isfinite(row)
        if finite.any() and not finite.all():
            raise ValueError(f"gimbal_roi of UAV {sysid} at t={world.t_s} is partly not finite: {row}")
        world.set_gimbal_roi(int(sysid) - 1, (float(row[0]), float(row[1]), float(row[2])) if finite.all() else None)
    return len(decision.sysids)


def apply_roll_commands(world: World, decision: Decision, method: str = "planner") -> None:
    """Apply the first roll command of each UAV's plan (``decision.roll_cmd``) to ``world``.

    A UAV the decision leaves out gets a zero roll command (wings level).

    Raises:
        ValueError: for a non-finite roll (a planner bug must not fly silently).
    """
    cmd = np.zeros(world.n)
    for sysid, roll in zip(decision.sysids, np.asarray(decision.roll_cmd, dtype=float), strict=True):
        if not math.isfinite(roll):
            raise ValueError(f"planner {method!r} returned a non-finite roll at t={world.t_s}")
        cmd[int(sysid) - 1] = roll
    world.set_roll_commands(cmd)


def apply_airspeed_commands(world: World, decision: Decision, method: str = "planner") -> bool:
    """Apply the decision's airspeed commands, if it has any; returns whether it had.

    Only LGVF's "phase" variant sets ``airspeed_cmd``. The speeds go to the world's per-vehicle
    airspeed, as the endpoints' AIRSPEED parameter would take them; the live MAVLink link does
    not send them.

    Raises:
        ValueError: for a speed that is not a finite positive number.
    """
    speeds = getattr(decision, "airspeed_cmd", None)
    if speeds is None:
        return False
    for sysid, v in zip(decision.sysids, np.asarray(speeds, dtype=float), strict=True):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"planner {method!r} returned airspeed {v} at t={world.t_s}")
        world.airspeed[int(sysid) - 1] = v
    return True
