"""LGVF standoff tracking baseline (Frew, Lawrence & Morris, JGCD 2008), no optimizer.

Each UAV follows the Lyapunov guidance vector field around the estimated target
(docs/method.md §3). With ``r`` the position relative to the target (ENU, x east, y north),
``r = ||r||`` and standoff radius ``r_d``, the counter-clockwise field is::

    xd = -v0 / (r (r^2 + r_d^2)) * [x (r^2 - r_d^2) + 2 r r_d y]
    yd = -v0 / (r (r^2 + r_d^2)) * [y (r^2 - r_d^2) - 2 r r_d x]

(magnitude exactly v0; clockwise flips the sign of the 2 r r_d terms). Moving target: with
the unit field direction g and the estimated target velocity v_T, the field speed s >= 0 is
chosen so that ||s g + v_T|| = v0, and the desired course is that of ``s g + v_T``. The
Dubins vehicle is steered by ``psi_dot_c = k_psi wrap(psi_d - psi) + psi_dot_ff`` (the feed-forward
is a finite difference of psi_d along the motion), ``roll = atan(v psi_dot_c / g)``, clipped.

Variants (``LgvfConfig.variant``):

* ``"fixed"`` (default, the primary baseline): constant airspeed, no phase coordination,
  as the seed's fixed-speed UAVs fly.
* ``"phase"`` (secondary, labelled): phase separation 2 pi / N by speed control,
  ``v_i = r_i (v0 / r_d + k_theta e_i)``, ``e_i = wrap(theta_ahead - theta_i - 2 pi / N)``,
  clipped to ``[0.8, 1.2] v0``. Our vehicles fly at a constant airspeed and the planner
  contract carries roll commands only, so this variant returns the speeds in
  ``Decision.airspeed_cmd``; it works only where the caller can apply them (in-process
  experiments that set ``World.airspeed``), not over the live MAVLink link.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from gcs_planner.contract import Decision, TargetFix, UavObs
from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.gimbal import search_roi, tracking_roi
from gcs_planner.planning.search.belief import map_reach_m
from gcs_planner.planning.search.searcher import SearchConfig, Searcher, search_mode
from gcs_planner.tracking.estimator import TargetEstimator
from uavworld.angles import wrap_pi
from uavworld.arrays import F64
from uavworld.dynamics import GRAVITY_MPS2, dubins_step
from uavworld.map import CityMap

__all__ = [
    "LgvfConfig",
    "LgvfPlanner",
    "lgvf_desired_velocity",
    "lgvf_field",
    "lgvf_roll",
    "phase_speeds",
    "standoff_radius",
]


@dataclass(frozen=True)
class LgvfConfig:
    """LGVF settings ([ours] values from docs/method.md §3).

    Attributes:
        standoff_m: r_d, standoff radius in metres; ``None`` (default): it follows the camera,
            see :func:`standoff_radius` (150 m on urban1/urban2: 0.75 of the 200 m footprint).
        standoff_fraction: r_d as a fraction of the map's footprint radius (``standoff_m=None``).
        pointable_standoff_fraction: [ours] on a map with a pointable gimbal, r_d as a fraction
            of the pointed gimbal's reach instead (``standoff_m=None``, see :func:`standoff_radius`).
        turn_margin: r_d is at least this multiple of the minimum turn radius v^2 / (g tan phi_max).
        k_psi: heading gain, 1/s.
        clockwise: orbit direction (False: counter-clockwise, as the field above).
        variant: "fixed" (primary baseline) or "phase" (needs airspeed commands).
        k_theta: phase gain, 1/s (variant "phase").
        speed_bounds: (min, max) airspeed as fractions of the nominal airspeed ("phase").
        ff_dt_s: time step of the feed-forward finite difference.
    """

    standoff_m: float | None = None
    standoff_fraction: float = 0.75
    pointable_standoff_fraction: float = 0.25
    turn_margin: float = 1.1
    k_psi: float = 1.0
    clockwise: bool = False
    variant: Literal["fixed", "phase"] = "fixed"
    k_theta: float = 0.1
    speed_bounds: tuple[float, float] = (0.8, 1.2)
    ff_dt_s: float = 0.1

    def __post_init__(self) -> None:
        if self.variant not in ("fixed", "phase"):
            raise ValueError(f"LgvfConfig.variant must be 'fixed' or 'phase', not {self.variant!r}")
        if self.standoff_m is not None and not self.standoff_m > 0:
            raise ValueError("LgvfConfig: standoff_m must be > 0 (or None: follow the footprint)")
        if not (0.0 < self.standoff_fraction <= 1.0 and 0.0 < self.pointable_standoff_fraction <= 1.0
                and self.turn_margin >= 1.0):
            raise ValueError("LgvfConfig: standoff_fraction and pointable_standoff_fraction must be in (0, 1], "
                             "turn_margin >= 1")
        if not (self.k_psi > 0 and self.ff_dt_s > 0):
            raise ValueError("LgvfConfig: k_psi and ff_dt_s must be > 0")


def standoff_radius(cfg: LgvfConfig, scenario: CityMap) -> float:
    """The standoff radius r_d the planner flies on ``scenario`` (metres).

    A fixed r_d is unfair to LGVF wherever it exceeds the camera footprint (150 m outside a
    140 m footprint loses the target by construction), so by default ([ours]) it follows the
    map's footprint radius R = altitude x tan(half angle):
    ``r_d = max(standoff_fraction R, turn_margin v^2 / (g tan phi_max))``, rounded to 0.1 m,
    with the nominal airspeed v and roll limit phi_max of the map's ``[vehicle]``. The default
    fraction 0.75 keeps the target inside the footprint with a quarter of R to spare for
    estimate errors and gives the seed setup's 150 m on the 200 m footprint. The turn-radius
    floor (1.1 x 91.7 m at 30 m/s and 45 deg) binds only below a 135 m footprint, where a
    circle of 0.75 R is tighter than the vehicle turns with margin; the orbit then sits at
    101 m, still inside a 120 m footprint. An explicit ``standoff_m`` is used as it is.

    [ours] With a pointable gimbal (``[sensor] gimbal = "pointable"``), which every method
    points at the estimated target (:mod:`gcs_planner.planning.gimbal`), the target is seen
    anywhere within the pointed reach R_p (:func:`gcs_planner.planning.search.belief.map_reach_m`,
    565 m at 200 m with the default gimbal), so the orbit need not sit over the target: R is
    R_p and the fraction ``pointable_standoff_fraction`` (0.25: 141 m, close to the nadir
    baseline's 150 m orbit and its steep view into the street canyons, 35 deg from the
    vertical; a wider orbit looks more obliquely and is occluded more).
    """
    if cfg.standoff_m is not None:
        return float(cfg.standoff_m)
    v = scenario.vehicle
    turn = v.airspeed_mps ** 2 / (GRAVITY_MPS2 * math.tan(math.radians(v.roll_limit_deg)))
    if scenario.sensor.pointable:
        return round(max(cfg.pointable_standoff_fraction * map_reach_m(scenario), cfg.turn_margin * turn), 1)
    return round(max(cfg.standoff_fraction * scenario.footprint_radius_m, cfg.turn_margin * turn), 1)


def lgvf_field(rel: F64, standoff_m: float, v0: F64 | float, clockwise: bool = False) -> F64:
    """Desired velocity relative to a stationary target (..., 2) ENU, magnitude v0.

    Args:
        rel: (..., 2) UAV position minus target position (east, north), metres.
        standoff_m: r_d.
        v0: speed(s), broadcast against rel[..., 0].
        clockwise: flip the circulation.
    """
    rel = np.asarray(rel, dtype=np.float64)
    x, y = rel[..., 0], rel[..., 1]
    r = np.maximum(np.hypot(x, y), 1e-9)
    rd = standoff_m
    sgn = -1.0 if clockwise else 1.0
    k = -np.asarray(v0, dtype=np.float64) / (r * (r * r + rd * rd))
    xd = k * (x * (r * r - rd * rd) + sgn * 2.0 * r * rd * y)
    yd = k * (y * (r * r - rd * rd) - sgn * 2.0 * r * rd * x)
    return np.stack([xd, yd], axis=-1)


def lgvf_desired_velocity(rel: F64, target_vel: F64, standoff_m: float, v0: F64 | float,
                          clockwise: bool = False) -> F64:
    """Inertial desired velocity s g + v_T with ||.|| = v0 (moving-target correction).

    Requires v0 > ||v_T||; otherwise the field speed saturates at 0 (the UAV drifts with
    the target's velocity direction at its own speed).
    """
    v0a = np.asarray(v0, dtype=np.float64)
    f = lgvf_field(rel, standoff_m, v0a, clockwise)
    g = f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-12)
    vt = np.broadcast_to(np.asarray(target_vel, dtype=np.float64), g.shape)
    gv = np.sum(g * vt, axis=-1)
    disc = gv * gv - np.sum(vt * vt, axis=-1) + v0a * v0a
    s = np.maximum(-gv + np.sqrt(np.maximum(disc, 0.0)), 0.0)
    course: F64 = s[..., None] * g + vt
    return course


def _course(v_enu: F64) -> F64:
    """NED yaw (rad from north, clockwise) of an ENU velocity."""
    return np.arctan2(v_enu[..., 0], v_enu[..., 1])


def lgvf_roll(east: F64, north: F64, yaw: F64, airspeed: F64, roll_limit: F64,
              target_xy: F64, target_vel: F64, cfg: LgvfConfig) -> F64:
    """Roll command (N,) that steers each UAV onto the LGVF course.

    ``psi_dot_c = k_psi wrap(psi_d - psi) + psi_dot_ff``, with the feed-forward the rate of
    change of psi_d along the UAV's and the target's motion over ``cfg.ff_dt_s``; then
    ``roll = atan(v psi_dot_c / g)`` clipped to the roll limit.
    """
    if cfg.standoff_m is None:
        raise ValueError("lgvf_roll needs a resolved standoff_m (see standoff_radius)")
    rd = cfg.standoff_m
    pos = np.column_stack([east, north])
    rel = pos - np.asarray(target_xy)[None, :]
    vd = lgvf_desired_velocity(rel, target_vel, rd, airspeed, cfg.clockwise)
    psi_d = _course(vd)
    h = cfg.ff_dt_s
    vel = np.column_stack([airspeed * np.sin(yaw), airspeed * np.cos(yaw)])
    rel2 = rel + (vel - np.asarray(target_vel)[None, :]) * h
    psi_d2 = _course(lgvf_desired_velocity(rel2, target_vel, rd, airspeed, cfg.clockwise))
    ff = wrap_pi(psi_d2 - psi_d) / h
    rate = cfg.k_psi * wrap_pi(psi_d - yaw) + ff
    roll = np.arctan(airspeed * rate / GRAVITY_MPS2)
    return np.clip(roll, -roll_limit, roll_limit)


def phase_speeds(rel: F64, v0: float, standoff_m: float, k_theta: float,
                 bounds: tuple[float, float], clockwise: bool = False) -> F64:
    """Phase-coordination airspeeds (N,): ``v_i = r_i (v0/r_d + k_theta e_i)``, clipped.

    ``theta_i`` is UAV i's phase about the target; each UAV tracks the one ahead of it in
    the direction of circulation, aiming for a gap of 2 pi / N.
    """
    rel = np.asarray(rel, dtype=np.float64)
    n = rel.shape[0]
    if n < 2:
        return np.full(n, v0)
    theta = np.arctan2(rel[:, 1], rel[:, 0])
    if clockwise:
        theta = -theta
    order = np.argsort(theta)
    ahead = np.empty(n, dtype=int)
    ahead[order] = np.roll(order, -1)
    # The gap to the UAV ahead is taken in [0, 2 pi) and not wrapped again: with a wrap
    # (docs/method.md's e = wrap(theta_ahead - theta_i - 2 pi/N)) the leader of a bunched
    # fleet, whose gap exceeds pi + 2 pi/N, would be told to slow down instead of to open up.
    gap = (theta[ahead] - theta) % (2.0 * np.pi)
    e = gap - 2.0 * np.pi / n
    r = np.hypot(rel[:, 0], rel[:, 1])
    v = r * (v0 / standoff_m + k_theta * e)
    speeds: F64 = np.clip(v, bounds[0] * v0, bounds[1] * v0)
    return speeds


class LgvfPlanner:
    """The LGVF baseline behind the planner contract (no optimizer, no randomness).

    The horizon plan is the LGVF controller rolled out over L steps against the predicted
    target (for displays and the cost report); only the first roll is meant to be applied.

    Args:
        scenario: the map (standoff radius from its footprint; buildings for the cost report).
        config: LGVF settings.
        estimator: the target estimator (same as the RHC planners use).
        horizon_steps, sample_time_s: horizon of the reported plan.
        cost_config: cost used to report the J terms of the LGVF plan in ``info``.
    """

    method = "lgvf"

    def __init__(self, scenario: CityMap, config: LgvfConfig | None = None, *,
                 estimator: TargetEstimator | None = None, horizon_steps: int = 5,
                 sample_time_s: float = 1.0, cost_config: CostConfig | None = None,
                 search: SearchConfig | None = None) -> None:
        cfg = config or LgvfConfig()
        #: The config flown: ``standoff_m`` resolved on this map (:func:`standoff_radius`).
        self.standoff_m = standoff_radius(cfg, scenario)
        self.config = dataclasses.replace(cfg, standoff_m=self.standoff_m)
        self.estimator = estimator or TargetEstimator()
        self.buildings = np.asarray(scenario.buildings, dtype=np.float64)
        self.L = int(horizon_steps)
        self.Ts = float(sample_time_s)
        self.cost_config = dataclasses.replace(cost_config or CostConfig(), terminal_hold_steps=0)
        self.nominal_airspeed = scenario.vehicle.airspeed_mps
        self.city_map = scenario
        self.search_config = search or SearchConfig()
        self.searcher = Searcher(scenario, self.search_config, self.estimator.config.nominal_speed_mps, self.Ts)

    def decide(self, t_s: float, uavs: Sequence[UavObs], fixes: Sequence[TargetFix]) -> Decision:
        """Fuse fixes, then steer every UAV onto its LGVF course (see module docstring)."""
        t0 = time.perf_counter()
        cfg, L, Ts = self.config, self.L, self.Ts
        self.estimator.update(fixes, t_s)
        fleet = FleetState.from_obs(uavs) if len(uavs) else None
        mode = search_mode(self.estimator, self.search_config, t_s)
        if fleet is None or mode is not None:
            # no usable estimate: the same search as the RHC planners (gcs_planner.planning.search.searcher)
            n = 0 if fleet is None else fleet.n
            info: dict[str, object] = {"no_target_estimate": True} if mode == "prior" else {}
            if fleet is None:
                roll = np.zeros(n)
            else:
                assert mode is not None  # a fleet is here: the branch was taken for the search
                roll, sinfo = self.searcher.search(t_s, fleet, mode, self.estimator)
                info.update(sinfo)
            plan = np.repeat(roll[:, None], L, axis=1)
            if mode == "lost":
                xs, Ps = self.estimator.horizon(L, Ts)
                tp, tc, x, P = xs[:, :2].copy(), Ps[:, :2, :2].copy(), self.estimator.x, self.estimator.P
            else:
                tp, tc, x, P = np.full((L, 2), np.nan), np.full((L, 2, 2), np.nan), np.full(6, np.nan), np.full((6, 6), np.nan)
            b = self.searcher.belief
            roi = None if fleet is None else search_roi(fleet, None if b is None else b.last_aims)
            return Decision(t_s, () if fleet is None else fleet.sysids, roll, plan,
                            np.zeros((n, L, 2)), tp, tc, x, P, cost=math.nan, nfev=0,
                            solve_s=time.perf_counter() - t0, info=info, gimbal_roi=roi)
        self.searcher.stop()
        xs, Ps = self.estimator.horizon(L, Ts)
        est = self.estimator.x
        # Target at the start of each step: the estimate now, then the forecast.
        tgt = np.vstack([est[None, :], xs[:-1]])
        e, nn, psi = fleet.east.copy(), fleet.north.copy(), fleet.yaw.copy()
        v = fleet.airspeed.copy()
        airspeed_cmd = None
        if cfg.variant == "phase":
            rel0 = np.column_stack([e, nn]) - est[None, :2]
            airspeed_cmd = phase_speeds(rel0, self.nominal_airspeed, self.standoff_m, cfg.k_theta,
                                        cfg.speed_bounds, cfg.clockwise)
            v = airspeed_cmd.copy()
        plan = np.empty((fleet.n, L))
        paths = np.empty((fleet.n, L, 2))
        for j in range(L):
            plan[:, j] = lgvf_roll(e, nn, psi, v, fleet.roll_limit, tgt[j, :2], tgt[j, 2:4], cfg)
            e, nn, psi = dubins_step(e, nn, psi, plan[:, j], v, Ts)
            paths[:, j, 0], paths[:, j, 1] = e, nn
        info = {"method": "lgvf", "variant": cfg.variant, "standoff_m": self.standoff_m}
        try:
            problem = HorizonProblem(fleet, xs[:, :2], self.buildings, Ts, self.cost_config)
            terms = problem.cost_terms(plan.reshape(-1))
            info.update({"J": terms.total, "J_s": terms.j_s, "J_AC": terms.j_ac, "J_reg": terms.j_reg, "J_pull": terms.j_pull})
        except ValueError:
            pass
        return Decision(
            t_s=t_s, sysids=fleet.sysids, roll_cmd=plan[:, 0].copy(), plan=plan, predicted_paths=paths,
            target_pred=xs[:, :2].copy(), target_cov=Ps[:, :2, :2].copy(), target_est=est,
            target_est_cov=self.estimator.P, cost=math.nan, nfev=0,
            solve_s=time.perf_counter() - t0, info=info, airspeed_cmd=airspeed_cmd,
            gimbal_roi=tracking_roi(fleet, est, Ts, self.cost_config.target_height_m),
        )
