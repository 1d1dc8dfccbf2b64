"""The obstacle model: vehicles the ground station does not command, as planner inputs (pure).

The planner contract has no obstacle input, so an obstacle goes in as a
:class:`~gcs_planner.contract.UavObs` the optimizer can neither steer nor see with (see
:meth:`ObstacleModel.obstacles`): a piloted vehicle (left GUIDED) as a straight-flying row,
a lost one (link silent, dropped from the plan within 3 s) predicted from what was last
known with ArduPlane's GUIDED fallback (:func:`gcs_planner.fleet.vehicle_prediction.lost_path`: hold the
last setpoint GUID_TIMEOUT s, then loiter radius WP_LOITER_RAD where it then is), for
``lost_forget_s`` (60 s of sim time) after it was last heard or until it is back. Each
vehicle is predicted in its own filtered wind estimate (:mod:`gcs_planner.fleet.wind`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

from gcs_planner.contract import UavObs
from gcs_planner.fleet.known_fleet import KnownFleet
from protocol.arduplane import MODE_GUIDED
from uavworld.angles import wrap_pi
from uavworld.dynamics import GRAVITY_MPS2, dubins_step

__all__ = ["LOST_POINT_SYSID_BASE", "OBSTACLE_POINT_AIRSPEED_MPS", "OBSTACLE_ROLL_LIMIT_RAD",
           "OBSTACLE_TAN_FOV", "ObstacleConfig", "ObstacleModel"]

#: Roll limit given to a piloted vehicle in the plan (rad): it is predicted flying straight.
OBSTACLE_ROLL_LIMIT_RAD = 1e-4
#: Its camera cone (tan of the half angle): a zero-size footprint, so it never "sees".
OBSTACLE_TAN_FOV = 1e-9
#: Airspeed of a lost vehicle's obstacle points (m/s): quasi-stationary (dubins_step divides by it).
OBSTACLE_POINT_AIRSPEED_MPS = 1e-3
#: System ids of a lost vehicle's obstacle points start here (never a real MAVLink system id).
LOST_POINT_SYSID_BASE = 1000


@dataclass(frozen=True)
class ObstacleConfig:
    """Which vehicles the ground station does not command become obstacles, and how.

    Attributes:
        pilot_obstacles: a piloted vehicle (left GUIDED) is an obstacle row.
        lost_obstacles: a lost vehicle (silent link) is predicted and avoided.
        lost_forget_s: sim seconds after it was last heard that a lost vehicle is forgotten.
        lost_horizon_s: how far ahead of a decision a lost vehicle's predicted path is covered
            (the planner's horizon plus terminal extension, (5 + 3) x Ts = 8 s by default).
        lost_spacing_s: the spacing in time of the obstacle points used when no single row fits.
        lost_fit_tol_m: how close one constant-roll row must follow that path to stand for it.
    """

    pilot_obstacles: bool = True
    lost_obstacles: bool = True
    lost_forget_s: float = 60.0
    lost_horizon_s: float = 8.0
    lost_spacing_s: float = 2.0
    lost_fit_tol_m: float = 10.0


class ObstacleModel:
    """Obstacle rows for a decision, from the fleet's tracks and which vehicles are piloted or lost.

    Args:
        cfg: the obstacle settings.
        fleet: what the ground station knows of each vehicle.
        sample_time_s: the planner's sample time Ts.
    """

    def __init__(self, cfg: ObstacleConfig, fleet: KnownFleet, sample_time_s: float) -> None:
        self.cfg = cfg
        self.fleet = fleet
        self.sample_time_s = sample_time_s

    def obstacles(self, t_plan: float, piloted: Collection[int], lost: Collection[int]) -> list[UavObs]:
        """Vehicles the ground station does not command, as obstacles for the anti-collision term.

        The planner contract has no obstacle input, so an obstacle goes in as a
        :class:`UavObs` the optimizer can neither steer nor see with: roll limit
        :data:`OBSTACLE_ROLL_LIMIT_RAD`, current roll 0 and a footprint of zero size
        (``tan_fov`` :data:`OBSTACLE_TAN_FOV`), which the cost reads as an obstacle row
        (``J_AC`` only, no observation / approach / smoothness terms, see
        :mod:`gcs_planner.planning.cost`). Its plan is never sent (it is not ACTIVE).

        - A **piloted** vehicle (left GUIDED): one row, the straight line from its reported
          state predicted to the decision instant.
        - A **lost** vehicle (silent link, last seen in GUIDED): ArduPlane's GUIDED fallback,
          predicted by :meth:`KnownFleet.lost_path` (holds the last setpoint for GUID_TIMEOUT,
          then loiters radius WP_LOITER_RAD around where it was then) at ``t_plan + j Ts``,
          j = 0..``lost_horizon_s``/Ts. When one row flying a constant roll (the cost holds
          an obstacle row's current roll, so a roll != 0 is a circle) follows that path within
          ``lost_fit_tol_m`` at every step (a steady hold or a steady loiter:
          :meth:`_circling_row`), that row, time-matched, with the vehicle's airspeed.
          Otherwise (the hold ending, the spiral out from the loiter centre) quasi-stationary
          points (airspeed :data:`OBSTACLE_POINT_AIRSPEED_MPS`) at its predicted positions at
          ``t_plan + k lost_spacing_s``, ``0 <= k lost_spacing_s <= lost_horizon_s`` (in still
          air: the vehicle's wind is in the prediction, a point must not drift): the
          others keep clear of the whole stretch it flies within the horizon, for the whole
          horizon (conservative; 5 rows by default). Rows get system ids
          ``LOST_POINT_SYSID_BASE + 100 * sysid + k`` (observers see them in the decision).
          Forgotten ``lost_forget_s`` of sim time after it was last heard; when it is heard
          again it leaves LOST, is brought up again and planned as a normal vehicle. A
          vehicle lost while not in GUIDED (e.g. piloted) is not predicted (its fallback is
          unknown) and left out.
        """
        out: list[UavObs] = []
        if self.cfg.pilot_obstacles:
            pilots = sorted(piloted)
            out += [dataclasses.replace(u, roll_rad=0.0, roll_limit_rad=OBSTACLE_ROLL_LIMIT_RAD,
                                        tan_fov=OBSTACLE_TAN_FOV)
                    for u in self.fleet.predict(t_plan, pilots)]
        if self.cfg.lost_obstacles:
            out += self._lost_obstacles(t_plan, lost)
        return out

    def _lost_obstacles(self, t_plan: float, lost: Collection[int]) -> list[UavObs]:
        cfg = self.cfg
        out: list[UavObs] = []
        for sysid in lost:
            tr = self.fleet.tracks.get(sysid)
            t0 = self.fleet.last_heard_sim_s(sysid)
            if tr is None or t0 is None or tr.custom_mode != MODE_GUIDED:
                continue  # never seen, or not in GUIDED when lost: its fallback is unknown
            if t_plan - t0 > cfg.lost_forget_s:
                continue
            span = cfg.lost_forget_s + cfg.lost_horizon_s
            n_steps = max(1, int(round(cfg.lost_horizon_s / self.sample_time_s)))
            path = self.fleet.lost_positions(sysid, t_plan + self.sample_time_s * np.arange(n_steps + 1), span)
            if path is None:
                continue
            row = self._circling_row(sysid, path, float(tr.airspeed_mps), tr.alt_m,  # type: ignore[arg-type]
                                     self.fleet.wind_of(sysid))
            if row is not None:
                out.append(row)
                continue
            n_pts = int(math.floor(cfg.lost_horizon_s / cfg.lost_spacing_s + 1e-9)) + 1
            times = t_plan + cfg.lost_spacing_s * np.arange(n_pts)
            pts = self.fleet.lost_positions(sysid, times, span)
            assert pts is not None
            for k, (e, n, yaw, _roll) in enumerate(pts):
                out.append(UavObs(
                    sysid=LOST_POINT_SYSID_BASE + 100 * sysid + k, east=float(e), north=float(n),
                    alt_m=tr.alt_m, yaw_rad=float(wrap_pi(yaw)), roll_rad=0.0,
                    airspeed_mps=OBSTACLE_POINT_AIRSPEED_MPS, roll_limit_rad=OBSTACLE_ROLL_LIMIT_RAD,
                    tan_fov=OBSTACLE_TAN_FOV, wind_east_mps=0.0, wind_north_mps=0.0))
                # still air on purpose: a point is a predicted position (the wind is already in
                # lost_positions); in the cost's wind it would drift at the wind speed
        return out

    def _circling_row(self, sysid: int, path: np.ndarray, airspeed: float, alt_m: float,
                      wind: tuple[float, float] = (0.0, 0.0)) -> UavObs | None:
        """One obstacle row flying a constant roll that follows ``path`` within ``lost_fit_tol_m``.

        ``path`` is the predicted (east, north, yaw, roll) at ``t_plan + j Ts``, j = 0..L+E. The
        roll is the one of the mean turn rate over the horizon; the row is rolled out with
        :func:`uavworld.dynamics.dubins_step` (the planner's own model) in ``wind`` (the
        vehicle's filtered estimate, which the row then carries) and accepted only if
        every step is within the tolerance (a steady loiter circle or a steady hold; not the
        spiral out from the loiter centre, nor a hold that ends within the horizon).
        """
        Ts = self.sample_time_s
        n = len(path) - 1
        rate = (path[-1, 2] - path[0, 2]) / (n * Ts)
        roll = math.atan(airspeed * rate / GRAVITY_MPS2)
        e, nn, yaw = float(path[0, 0]), float(path[0, 1]), float(path[0, 2])
        for j in range(1, n + 1):
            ee, en, ey = dubins_step(e, nn, yaw, roll, airspeed, Ts, wind[0], wind[1])
            e, nn, yaw = float(ee), float(en), float(ey)
            if math.hypot(e - path[j, 0], nn - path[j, 1]) > self.cfg.lost_fit_tol_m:
                return None
        y0 = float(wrap_pi(path[0, 2]))
        return UavObs(sysid=LOST_POINT_SYSID_BASE + 100 * sysid, east=float(path[0, 0]), north=float(path[0, 1]),
                      alt_m=alt_m, yaw_rad=y0, roll_rad=roll, airspeed_mps=airspeed,
                      roll_limit_rad=max(abs(roll), OBSTACLE_ROLL_LIMIT_RAD), tan_fov=OBSTACLE_TAN_FOV,
                      wind_east_mps=wind[0], wind_north_mps=wind[1])
