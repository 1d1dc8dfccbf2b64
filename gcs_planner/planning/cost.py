"""The receding-horizon cost (paper eqs. 8-12, corrected) and the per-decision problem.

``J = w1 J_s + w2 J_AC + w3 J_reg`` over the horizon steps j = 1..L after the decision
instant k (docs/method.md §2 errata and §6 defaults):

* Eq. 8 corrected, observation term: ``J_s = sum_j s_j`` with
  ``s_j = -C sum_{i in V_j} exp(-rho_ij^2 / (2 sigma^2))`` if the set V_j of UAVs that see the
  predicted target at step j is non-empty, else ``s_j = P`` (once per step, not per UAV;
  the paper's per-UAV case split is dropped). ``rho_ij`` is the horizontal offset of the
  predicted target from UAV i's footprint centre; "sees" is the occlusion-aware camera model
  of :mod:`uavworld.visibility` (in the cone AND a clear line of sight past every building).
* Eq. 9 corrected, anti-collision: ``J_AC = sum_j sum_{a<b} erfc(kappa (||p_a(j)-p_b(j)|| - d))``
  (summed over the horizon, each pair once; the distance is 3-D, equal to the horizontal one
  for a fleet at one altitude).
  [ours] separation, sampled twice per step: each pair distance is also evaluated at the
  midpoint of each step, the chord midpoint between the positions at the start (for the first
  step, the UAV's current position) and the end of the step; the exact arc's sagitta over one
  1 s step is about 1 m (1.2 m at 30 m/s and 45 deg of roll), the chord's error at its middle.
  Two UAVs closing at 60 m/s travel 60 m relative to each other in one step and could cross
  between the step ends unseen by the cost. [ours] barrier: at every evaluated instant (step
  ends and midpoints, horizon and terminal extension, with the step weights w_j) each pair also
  adds ``barrier_weight ((barrier_m - dist) / 10 m)^2`` when dist < barrier_m, inside J_AC (so
  weighted by w_ac). The erfc saturates at 2: UAVs at 10 m cost what UAVs at 40 m cost, about
  two unseen steps, so the optimizer would trade a near-collision for visibility; the barrier
  keeps growing as the distance shrinks (36000 cost units per instant at contact with the
  defaults), which makes the separation a practically hard constraint. ``barrier_weight = 0``
  and ``sep_midpoints = False`` give the erfc term above exactly (the closest pairs measured
  with and without it: docs/results/design-notes.md, "Separation barrier").
* Eq. 11 corrected, smoothness: ``J_reg = sum_i sum_j ((u_i(j) - u_i(j-1)) / phi_max_i)^2``
  with ``u_i(k)`` the roll now applied (a sum of squares; the printed signed sum telescopes).

[ours] approach term (not in the paper, weight ``w_pull``; 0 gives the paper's cost):
``J_pull = sum_j sum_i max(0, rho_ij - R_i) / R_i`` with ``R_i = h_i tan(theta_i)`` the footprint
radius. The paper's cost is flat for a UAV whose footprint cannot reach the predicted target
within the horizon (5 steps of 30 m/s against a 200 m footprint), so such a UAV drifts away and is
never brought back; this term gives it a gradient back towards the target. It is zero for any
UAV whose footprint covers the predicted target, so it never competes with the tracking terms.

[ours] obstacle rows: a UAV row whose camera footprint radius ``h tan(theta)`` is below 1 mm
(:data:`OBSTACLE_REACH2_M2` on its square) is an obstacle the ground station does not command
(a piloted or lost vehicle, see :mod:`gcs_planner.fleet.obstacles`): it enters ``J_AC`` only;
it never sees, and has no ``J_pull`` (which would be ~rho / 0 for it) and no ``J_reg``; its
roll-out ignores its decision variables and holds its current roll (``UavObs.roll_rad``) over
all L + E steps (a straight line for roll 0, a circle otherwise), so the optimizer cannot steer it.

[ours] terminal extension (``terminal_hold_steps`` E, weight ``terminal_weight``): the
observation, anti-collision and approach terms are also summed over E further steps in which
each UAV holds its last planned roll (a circle, or a straight line). The decision variables
stay N x L. With L = 5 s the paper's cost is myopic: a plan that overflies the target at the
end of the horizon looks as good as one that turns to keep it, and the fleet can overshoot
together and lose the target; E = 0 gives the paper's cost (how E = 3 was chosen:
docs/results/design-notes.md, "Terminal extension").

[ours] target hypotheses (``HorizonProblem(..., target_pred=(H, L + E, 2), target_weights=q)``):
J_s and J_pull are the q-weighted means of their values against each of H predicted target
tracks (J_AC and J_reg do not depend on the target); H = 1 is the paper's cost on the predicted
mean. The planner's forecast (:mod:`gcs_planner.tracking.forecast`; its default "streets"
scores the mean and the next left and right turn along the streets) makes a plan also judged
by whether the fleet would keep a target that turns at the next corner.

Decision variables: for N UAVs and L steps, a vector of N*L roll commands in radians,
**row-major N x L** (the CRO molecule layout): ``x[i*L + l]`` is the roll UAV i holds over
``[t_k + l Ts, t_k + (l+1) Ts)``; UAV i's bounds are ``+-roll_limit_i``. The UAV paths are the
exact zero-order-hold Dubins arcs of :func:`uavworld.dynamics.dubins_step`, each vehicle
with its own airspeed, altitude, roll limit and camera cone.

Two evaluators give the same numbers: :meth:`HorizonProblem.cost` (compiled kernel, what the
optimizers call; optional visibility raster) and :func:`gcs_planner.planning.cost_reference.cost_reference`
(numpy, ``dubins_step`` + ``uavworld.visibility.visible``, the exact reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.cost_kernel import LAG_ARCS, OBSTACLE_REACH2_M2, terms_kernel
from gcs_planner.planning.fleet_state import FleetState
from gcs_planner.planning.sensor_reach import los_slope, near_buildings, pull_sigma, raster_cell_m
from uavworld.arrays import F64
from uavworld.dynamics import dubins_step
from uavworld.visibility import TARGET_HEIGHT_M, line_of_sight_clear

__all__ = ["CostConfig", "CostTerms", "HorizonProblem", "near_buildings"]


@dataclass(frozen=True)
class CostConfig:
    """Cost constants and weights (docs/method.md §6, all [ours] because the paper is silent).

    Scale: with these defaults J ranges over about -200..+700 per decision (one unseen step
    costs P = 100), more when UAVs plan to come within ``barrier_m`` of each other. GA, PSO,
    CMA-ES and random search only compare costs, so the scale is irrelevant to them; CRO's
    energies are not, and the planner reads Table 1's energies in units of 100 cost units
    (``gcs_planner.planning.methods.CRO_ENERGY_UNIT``, ``CROConfig.energy_unit``). The cost
    itself is not rescaled.

    Attributes:
        sigma_m: Gaussian width of the centring reward in s_j, metres.
        c_visible: reward C per visible UAV-step.
        p_unseen: penalty P per step with the target unseen by every UAV.
        kappa_per_m: erfc slope kappa of the anti-collision term, 1/m.
        d_safe_m: erfc centre d, metres.
        barrier_m: distance below which the [ours] separation barrier acts, metres. 60 m is
            10 m above the 50 m limit (``vehicle.min_separation_m`` of the built-in maps,
            required at the 50 Hz physics rate): between two samples 0.5 s apart a pair
            closing at 60 m/s can come closer than both samples (a pair sampled at >= 60 m
            passes no closer than 58 m on a straight relative path), and the vehicles do not
            fly the plan exactly (wind estimate, hidden roll lag, a new plan every decision).
            The margin absorbs both; a barrier at the limit itself would act only once the
            limit is breached.
        barrier_weight: weight of the barrier relative to the erfc term (0 disables it).
        sep_midpoints: also evaluate J_AC at each step's chord midpoint (False: step ends
            only, the paper's sampling).
        w_obs, w_ac, w_reg: weights w1, w2, w3.
        w_pull: weight of the [ours] approach term (0: the paper's cost exactly).
        terminal_hold_steps: E, steps of the [ours] terminal extension (0: none).
        terminal_weight: weight of each extension step relative to a horizon step.
        visibility: "exact" (slab test per evaluation) or "raster" (lookup in a per-decision
            line-of-sight raster over each step's footprint disc).
        raster_cell_m: raster cell size, metres.
        pointable_pull_m: [ours] a pointable row's approach radius, m: J_pull counts its
            distance beyond this (at most its reach) in these radii; 0: its reach. 300 m: with
            the reach (565 m at 200 m of altitude) as the approach radius the fleet drifts to
            the edge of the reach, where a camera looks 19 deg above the horizon into the
            street canyons and is occluded most of the time; within 300 m it looks at least 34
            deg down. Measured (CRO, 4 seeds of downtown, 3 of dense, pointable): 97.0 / 97.3 s
            with 200 / 300 m on downtown, 95.0 / 95.3 s (worst 88 / 93 s) on dense, against
            85 s with the reach (docs/results/design-notes.md, "Pointable gimbal").
        pointable_sigma_m: [ours] a pointable row's centring width, m (0: ``sigma_m``). 60 m:
            a narrower reward brings the cameras closer overhead, where they look into the
            canyons most steeply (measured with the 300 m approach radius: dense 98.0 s against
            97.2 with 100 m over seeds 0-5, downtown 97.5 against 97.3 over seeds 0-3; 250 m
            worse, 95.3).
        raster_max_cells: [ours] with a pointable camera in the fleet, the raster's side has at
            most this many cells (the cell grows: 8.8 m for the 565 m reach of the default
            pointable gimbal at 200 m); a nadir fleet keeps ``raster_cell_m``
            (:func:`gcs_planner.planning.sensor_reach.raster_cell_m`).
        target_height_m: height of the target point for line-of-sight tests.
    """

    sigma_m: float = 100.0
    c_visible: float = 10.0
    p_unseen: float = 100.0
    kappa_per_m: float = 0.1
    d_safe_m: float = 60.0
    barrier_m: float = 60.0
    barrier_weight: float = 10.0
    sep_midpoints: bool = True
    w_obs: float = 1.0
    w_ac: float = 100.0
    w_reg: float = 5.0
    w_pull: float = 10.0
    terminal_hold_steps: int = 3
    terminal_weight: float = 1.0
    visibility: Literal["exact", "raster"] = "exact"
    raster_cell_m: float = 5.0
    raster_max_cells: int = 128
    pointable_pull_m: float = 300.0
    pointable_sigma_m: float = 60.0
    target_height_m: float = TARGET_HEIGHT_M

    def __post_init__(self) -> None:
        if self.visibility not in ("exact", "raster"):
            raise ValueError(f"CostConfig.visibility must be 'exact' or 'raster', not {self.visibility!r}")
        if self.terminal_hold_steps < 0 or self.terminal_weight < 0:
            raise ValueError("CostConfig: terminal_hold_steps and terminal_weight must be >= 0")
        if not (self.sigma_m > 0 and self.kappa_per_m > 0 and self.raster_cell_m > 0 and self.raster_max_cells > 0):
            raise ValueError("CostConfig: sigma_m, kappa_per_m, raster_cell_m and raster_max_cells must be > 0")
        if not (math.isfinite(self.barrier_m) and self.barrier_m >= 0
                and math.isfinite(self.barrier_weight) and self.barrier_weight >= 0):
            raise ValueError("CostConfig: barrier_m and barrier_weight must be finite and >= 0, got "
                             f"{self.barrier_m!r}, {self.barrier_weight!r}")

    @property
    def weights(self) -> F64:
        """(4,) [w1, w2, w3, w_pull]."""
        return np.array([self.w_obs, self.w_ac, self.w_reg, self.w_pull])


@dataclass(frozen=True)
class CostTerms:
    """The unweighted terms and the weighted total of one plan."""

    j_s: float
    j_ac: float
    j_reg: float
    j_pull: float
    total: float


class HorizonProblem:
    """One decision's optimisation problem: bounds and a vectorised cost over roll plans.

    Args:
        fleet: UAV states at the decision instant.
        target_pred: (L + E, 2) predicted target ground positions at t_k + j Ts, j = 1..L+E,
            with E = ``config.terminal_hold_steps`` (the horizon L is the rest); or
            (H, L + E, 2) for H target hypotheses, hypothesis 0 the nominal forecast.
        target_weights: (H,) weights of the hypotheses (normalised; default equal). The
            observation and approach terms are their weighted means.
        buildings: (B, 5) known building boxes.
        dt_s: sample time Ts (roll held over each step).
        config: cost constants.
        wind_mps: (east, north) steady wind, m/s, in which every UAV is rolled out (default
            none, the paper's kinematics). The planner passes the ground station's estimate
            (:func:`gcs_planner.planning.rhc.fleet_wind`), never the simulator's truth.
    """

    def __init__(self, fleet: FleetState, target_pred: F64, buildings: F64, dt_s: float,
                 config: CostConfig | None = None, wind_mps: tuple[float, float] = (0.0, 0.0),
                 target_weights: F64 | None = None) -> None:
        self.fleet = fleet
        self.config = config or CostConfig()
        hyps = np.asarray(target_pred, dtype=np.float64)
        hyps = hyps.reshape(-1, 2)[None] if hyps.ndim < 3 else hyps
        if hyps.ndim != 3 or hyps.shape[2] != 2 or hyps.shape[0] < 1:
            raise ValueError(f"target prediction must be (L, 2) or (H, L, 2), got shape {np.shape(target_pred)}")
        if not np.all(np.isfinite(hyps)):
            raise ValueError("target prediction is not finite")
        q = np.ones(hyps.shape[0]) if target_weights is None else np.asarray(target_weights, dtype=np.float64)
        if q.shape != (hyps.shape[0],) or not np.all(np.isfinite(q)) or np.any(q < 0) or q.sum() <= 0:
            raise ValueError(f"target_weights must be {hyps.shape[0]} finite non-negative numbers, not all 0")
        #: (H, L + E, 2) target hypotheses and their (H,) normalised weights.
        self.target_hyps = np.ascontiguousarray(hyps)
        self.target_weights = q / q.sum()
        #: (L + E, 2) the nominal forecast (hypothesis 0).
        self.target_pred = self.target_hyps[0]
        self._tgt_flat = np.ascontiguousarray(self.target_hyps.reshape(-1, 2))
        self.buildings = np.asarray(buildings, dtype=np.float64).reshape(-1, 5)
        self.dt_s = float(dt_s)
        self.wind = (float(wind_mps[0]), float(wind_mps[1]))
        if not all(math.isfinite(w) for w in self.wind):
            raise ValueError(f"wind_mps must be finite, got {wind_mps!r}")
        self.n_uavs = fleet.n
        self.n_steps = self.target_pred.shape[0]
        self.horizon = self.n_steps - self.config.terminal_hold_steps
        if self.horizon < 1:
            raise ValueError(f"target_pred has {self.n_steps} rows; need horizon + {self.config.terminal_hold_steps}")
        self.dim = self.n_uavs * self.horizon
        lim = np.repeat(fleet.roll_limit, self.horizon)
        self.lower = -lim
        self.upper = lim.copy()
        self._build_kernel_inputs()

    # ------------------------------------------------------------------ setup

    def _build_kernel_inputs(self) -> None:
        fl, cfg = self.fleet, self.config
        L = self._tgt_flat.shape[0]  # virtual steps: H hypotheses x (L + E) steps
        reach = fl.sensor_reach_m(cfg.target_height_m)
        r_max = float(reach.max())
        self._raster_cell = raster_cell_m(cfg.raster_cell_m, cfg.raster_max_cells, r_max, bool(np.any(fl.pointable > 0.5)))
        slope = los_slope(fl.alt, reach, fl.has_camera, cfg.target_height_m,
                          self._raster_cell if cfg.visibility == "raster" else 0.0)
        near = [near_buildings(self.buildings, self._tgt_flat[j], r_max, slope=slope, target_height_m=cfg.target_height_m)
                for j in range(L)]
        bmax = max(1, max(len(b) for b in near))
        self._boxes = np.zeros((L, bmax, 5))
        self._nbox = np.zeros(L, dtype=np.int64)
        for j, b in enumerate(near):
            self._boxes[j, : len(b)] = b
            self._nbox[j] = len(b)
        # Rasters: one per distinct (altitude) among the vehicles, only if asked for.
        alt_keys = np.round(fl.alt, 1)
        uniq, inv = np.unique(alt_keys, return_inverse=True)
        # A commanded row's squared reach stays above the obstacle threshold (a pointable camera
        # below the target's sight point reaches 0 m, yet is not an obstacle); a nadir row's is.
        reach2 = np.where(fl.commanded, np.maximum(reach * reach, OBSTACLE_REACH2_M2), reach * reach)
        self._uav = np.column_stack([
            fl.east, fl.north, fl.yaw, fl.airspeed, fl.alt, reach2, fl.roll,
            1.0 / fl.roll_limit, fl.roll_limit, inv.astype(np.float64), fl.roll_lag, fl.turn_gain,
            fl.sep_margin, fl.has_camera.astype(np.float64), *pull_sigma(reach, fl.pointable > 0.5, cfg.pointable_pull_m, cfg.sigma_m, cfg.pointable_sigma_m),
        ]).astype(np.float64)
        if cfg.visibility == "raster":
            self._rasters, self._rorigin = self._build_rasters(uniq, r_max, near)
        else:
            self._rasters = np.ones((1, L, 1, 1), dtype=np.uint8)
            self._rorigin = np.zeros((L, 2))
        self._consts = np.array([
            self.dt_s, cfg.c_visible, cfg.p_unseen, cfg.sigma_m, cfg.kappa_per_m, cfg.d_safe_m,
            cfg.target_height_m, 1.0 if cfg.visibility == "raster" else 0.0, self._raster_cell,
            self.wind[0], self.wind[1], float(self.horizon), cfg.terminal_weight,
            cfg.w_obs, cfg.w_ac, cfg.w_reg, cfg.w_pull,
            float(len(self.target_weights)), *self.target_weights,
            cfg.barrier_m, cfg.barrier_weight, 1.0 if cfg.sep_midpoints else 0.0,
        ])

    def _build_rasters(self, alts: F64, r_max: float, near: list[F64]) -> tuple[NDArray[np.uint8], F64]:
        """Line-of-sight rasters (K, H*(L+E), G, G) over each virtual step's footprint square.

        Built with the reference slab test (``uavworld.visibility.line_of_sight_clear``) on
        the cells inside the footprint disc (plus one cell) that have a nearby building.
        """
        cell = self._raster_cell
        G = int(math.ceil(2.0 * r_max / cell))
        half = 0.5 * G * cell
        L = self._tgt_flat.shape[0]
        rasters = np.ones((len(alts), L, G, G), dtype=np.uint8)
        origin = self._tgt_flat - half
        c = (np.arange(G) + 0.5) * cell - half
        DX, DY = np.meshgrid(c, c, indexing="ij")
        disc = DX * DX + DY * DY <= (r_max + cell) ** 2
        for j in range(L):
            if len(near[j]) == 0:
                continue
            t = self._tgt_flat[j]
            tgt3 = np.array([t[0], t[1], self.config.target_height_m])
            for k, h in enumerate(alts):
                S = np.stack([t[0] + DX[disc], t[1] + DY[disc], np.full(int(disc.sum()), h)], axis=-1)
                r = rasters[k, j]
                r[disc] = line_of_sight_clear(S, tgt3, near[j]).astype(np.uint8)
        return rasters, origin

    def raster_clear(self, step: int, xy: F64, uav_index: int = 0) -> NDArray[np.bool_]:
        """Line-of-sight raster lookup for UAV positions ``xy`` (m, 2) at horizon ``step``.

        ``step`` is a virtual step ``h * (L + E) + j`` (``j`` for the nominal forecast).

        Only meaningful with ``visibility="raster"`` (and inside the footprint square);
        the kernel uses the same cell arithmetic.
        """
        if self.config.visibility != "raster":
            raise ValueError("raster_clear needs CostConfig(visibility='raster')")
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        G = self._rasters.shape[2]
        cell = self._raster_cell
        idx = ((xy - self._rorigin[step]) / cell).astype(np.int64)
        idx = np.clip(idx, 0, G - 1)
        k = int(self._uav[uav_index, 9])
        clear: NDArray[np.bool_] = self._rasters[k, step, idx[:, 0], idx[:, 1]] != 0
        return clear

    def kernel_inputs(self) -> tuple[F64, F64, F64, NDArray[np.int64], NDArray[np.uint8], F64, F64]:
        """The compiled kernel's arguments after the plans and the output.

        ``(uav, tgt, boxes, nbox, rasters, rorigin, consts)``: the per-UAV parameters
        (:data:`gcs_planner.planning.cost_kernel.UAV_FIELDS`), the target hypotheses' steps, the
        buildings near each step, their counts, the visibility rasters and their origins, and the
        cost constants.
        """
        return self._uav, self._tgt_flat, self._boxes, self._nbox, self._rasters, self._rorigin, self._consts

    # ------------------------------------------------------------------ evaluation

    def as_population(self, X: F64) -> F64:
        """X as a C-contiguous (n, N*L) float array (one plan (N*L,) becomes (1, N*L)).

        Raises:
            ValueError: X does not have the problem's dimension.
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"expected candidates of dimension {self.dim}, got shape {X.shape}")
        if not X.flags.c_contiguous:
            X = np.ascontiguousarray(X)
        return X

    def _evaluate(self, X: F64) -> F64:
        X = self.as_population(X)
        out = np.empty((X.shape[0], 5))
        terms_kernel(X, self._uav, self._tgt_flat, self._boxes, self._nbox, self._rasters,
                     self._rorigin, self._consts, out)
        return out

    def terms(self, X: F64) -> F64:
        """(n, 4) unweighted [J_s, J_AC, J_reg, J_pull] of each candidate row of X (n, N*L)."""
        return self._evaluate(X)[:, :4]

    def cost(self, X: F64) -> F64:
        """(n,) total cost J of each candidate row of X (n, N*L). Same code for every optimizer."""
        if not (type(X) is np.ndarray and X.ndim == 2 and X.dtype == np.float64
                and X.shape[1] == self.dim and X.flags.c_contiguous):
            X = self.as_population(X)
        # Hot path (CRO calls this with 1-2 rows thousands of times per decision).
        out = np.empty((X.shape[0], 5))
        terms_kernel(X, self._uav, self._tgt_flat, self._boxes, self._nbox, self._rasters,
                     self._rorigin, self._consts, out)
        return out[:, 4]

    __call__ = cost

    def cost_terms(self, x: F64) -> CostTerms:
        """The separate terms of one plan (for reports)."""
        t = self._evaluate(x)[0]
        return CostTerms(float(t[0]), float(t[1]), float(t[2]), float(t[3]), float(t[4]))

    # ------------------------------------------------------------------ roll-out (numpy)

    def rollout(self, X: F64) -> F64:
        """(n, N, L + E, 3) east, north, yaw after each step, with ``uavworld.dynamics.dubins_step``.

        Steps beyond the horizon L (the terminal extension) hold the last planned roll. A
        vehicle with a roll lag (``FleetState.roll_lag``) flies each step as
        :data:`~gcs_planner.planning.cost_kernel.LAG_ARCS` arcs at the mean of its first-order
        roll response over each (as the compiled kernel, :func:`~gcs_planner.planning.cost_kernel.
        rollout_kernel`); its turn gain enters as the roll whose coordinated-turn rate is the
        gain times the flown roll's, ``atan(gain tan(roll))``.
        """
        X = self.as_population(X)
        fl = self.fleet
        n, N, L, Lt = X.shape[0], self.n_uavs, self.horizon, self.n_steps
        U = np.clip(X.reshape(n, N, L), -fl.roll_limit[None, :, None], fl.roll_limit[None, :, None])
        obst = ~fl.commanded
        if obst.any():  # obstacle rows hold their current roll, whatever x says
            U[:, obst, :] = fl.roll[None, obst, None]
        e = np.broadcast_to(fl.east, (n, N)).copy()
        nn = np.broadcast_to(fl.north, (n, N)).copy()
        psi = np.broadcast_to(fl.yaw, (n, N)).copy()
        out = np.empty((n, N, Lt, 3))
        lagged = bool(np.any(fl.roll_lag > 0))
        h = self.dt_s / LAG_ARCS
        T = np.where(fl.roll_lag > 0, fl.roll_lag, 1.0)
        a = np.where(fl.roll_lag > 0, np.exp(-h / T), 0.0)  # no lag: the arc flies the command
        c = np.where(fl.roll_lag > 0, T / h * (1.0 - a), 0.0)
        p = np.broadcast_to(fl.roll, (n, N)).copy()

        gained = fl.turn_gain != 1.0

        def flown(phi: F64) -> F64:
            if not gained.any():
                return phi  # the paper's model, bit for bit
            eff: F64 = np.where(gained, np.arctan(fl.turn_gain * np.tan(phi)), phi)
            return eff

        for l in range(Lt):
            u = U[:, :, min(l, L - 1)]
            if lagged:
                for _ in range(LAG_ARCS):
                    e, nn, psi = dubins_step(e, nn, psi, flown(u + (p - u) * c), fl.airspeed[None, :], h)
                    p = u + (p - u) * a
                e, nn = e + self.wind[0] * self.dt_s, nn + self.wind[1] * self.dt_s
            else:
                e, nn, psi = dubins_step(e, nn, psi, flown(u), fl.airspeed[None, :], self.dt_s,
                                         self.wind[0], self.wind[1])
            out[:, :, l, 0], out[:, :, l, 1], out[:, :, l, 2] = e, nn, psi
        return out

    def predicted_paths(self, x: F64) -> F64:
        """(N, L, 2) UAV ground positions over the horizon (without the extension) for one plan."""
        return self.rollout(x)[0, :, : self.horizon, :2]
