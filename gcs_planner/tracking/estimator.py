"""Target state estimation: constant-acceleration Kalman filter (and an IMM option).

Pure core: numpy + filterpy, no I/O, no clocks. The ground station feeds it the geolocated
fixes (:class:`gcs_planner.contract.TargetFix`) of every UAV that sees the target; at each
decision instant the planner asks for the filtered state and the predicted target
positions/covariances over the planning horizon.

State (the paper's order, interleaved by axis): ``[x, y, vx, vy, ax, ay]`` in local ENU
metres, m/s, m/s^2. Models and pitfalls follow docs/method.md §5:

* ``F`` is the constant-acceleration transition over the (variable) interval ``dt``;
  ``H = [I, 0, 0]`` is built by hand (``filterpy.common.kinematic_kf`` builds a wrong H).
* Process noise is the discrete Wiener-process acceleration model
  (``Q_discrete_white_noise(dim=3, block_size=2, order_by_dim=False)``, the interleaved
  ordering), variance ``sigma_a^2``.
* ``R = h_acc^2 I`` from each fix's reported 1-sigma accuracy; several fixes at one
  instant are fused by sequential updates (CA) or by their information-weighted mean
  (IMM; identical for a linear filter, and it keeps the IMM mode update to one per instant).
* No fix: predict only, so the covariance grows.
* [ours] safeguards against constant-acceleration divergence during occlusions: the speed of
  the mean is clipped to ``max_speed_factor`` times the nominal target speed, and after
  ``gap_zero_acc_steps`` sample times without a fix the mean acceleration is set to zero.

The paper assumes the true target state is known while visible ("oracle"); a live ground
station has no truth, so that mode is not offered here.

IMM option (``model="imm"``): ``filterpy.kalman.IMMEstimator`` over two 6-state models,
a near-constant-velocity model (CV embedded in the 6-state form: acceleration rows zero,
tiny acceleration noise) and a manoeuvre model (constant acceleration, high noise).
``tools/bench/estimator.py`` measures both against the simulator's true route.

Default: the IMM with the fixes' velocity fused, the variant with the lowest position and
forecast errors against the true route and the best closed-loop visibility (the comparison:
docs/results/design-notes.md, "Target estimator"). ``model="ca"`` remains the paper's
single-model filter.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import IMMEstimator, KalmanFilter
from filterpy.kalman import predict as kf_predict

from gcs_planner.contract import TargetFix
from uavworld.arrays import F64

__all__ = [
    "EstimatorConfig",
    "TargetEstimator",
    "ca_transition",
    "ca_process_noise",
    "cv_transition",
]

_log = logging.getLogger(__name__)
#: Measurement matrix of a position fix on the interleaved state (built by hand, see module doc).
H_POS = np.hstack([np.eye(2), np.zeros((2, 4))])
#: Measurement matrix of a velocity report.
H_VEL = np.hstack([np.zeros((2, 2)), np.eye(2), np.zeros((2, 2))])


def ca_transition(dt: float) -> F64:
    """Constant-acceleration transition F(dt) on [x, y, vx, vy, ax, ay] (docs/method.md §5)."""
    eye = np.eye(2)
    zero = np.zeros((2, 2))
    return np.block([
        [eye, dt * eye, 0.5 * dt * dt * eye],
        [zero, eye, dt * eye],
        [zero, zero, eye],
    ])


def cv_transition(dt: float) -> F64:
    """Constant-velocity transition embedded in the 6-state form (acceleration rows zero)."""
    eye = np.eye(2)
    zero = np.zeros((2, 2))
    return np.block([
        [eye, dt * eye, zero],
        [zero, eye, zero],
        [zero, zero, zero],
    ])


def ca_process_noise(dt: float, sigma_a: float) -> F64:
    """Discrete Wiener-process acceleration noise for the interleaved 6-state (both axes)."""
    q: F64 = Q_discrete_white_noise(
        dim=3, dt=dt, var=sigma_a * sigma_a, block_size=2, order_by_dim=False
    )
    return q


def cv_process_noise(dt: float, sigma_a: float, sigma_acc_floor: float = 1e-3) -> F64:
    """CV (white-acceleration, 2nd order) noise on position/velocity, a tiny floor on acceleration."""
    q2 = Q_discrete_white_noise(dim=2, dt=dt, var=sigma_a * sigma_a, block_size=2, order_by_dim=False)
    q = np.zeros((6, 6))
    q[:4, :4] = q2
    q[4:, 4:] = np.eye(2) * sigma_acc_floor**2
    return q


@dataclass(frozen=True)
class EstimatorConfig:
    """Target estimator settings ([ours] values from docs/method.md §5 unless noted).

    Attributes:
        model: "imm" (CV + manoeuvre, default, see the module docstring) or "ca" (the paper's
            single constant-acceleration KF).
        sigma_a_mps2: process noise std of the CA model, m/s^2 (docs/method.md §5 proposes 1.5;
            the default is 0.5, see docs/results/design-notes.md).
        imm_cv_sigma_a_mps2: CV-mode acceleration noise std, m/s^2 (IMM only).
        imm_man_sigma_a_mps2: manoeuvre-mode (CA) noise std, m/s^2 (IMM only).
        imm_p_stay: IMM Markov probability of staying in a mode per update.
        init_pos_std_m: initial position std if a fix gives no accuracy (fallback).
        init_vel_std_mps, init_acc_std_mps2: initial velocity / acceleration std.
        nominal_speed_mps: the ground station's assumed typical target speed (a setting, never
            the simulator's truth; ``--set estimator.nominal_speed_mps=V``).
        max_speed_factor: clip the mean speed to this times the nominal speed.
        gap_zero_acc_steps: after this many sample times without a fix, zero the mean acceleration.
        sample_time_s: the planner's sample time (for counting the gap in steps).
        use_fix_velocity: also fuse the velocity a fix reports (H = [0, I, 0]); the camera
            message CAMERA_TRACKING_GEO_STATUS carries it, so the live GCS has it too.
        min_h_acc_m: floor on the reported accuracy (guards against 0 or NaN claims).
    """

    model: Literal["ca", "imm"] = "imm"
    sigma_a_mps2: float = 0.5
    imm_cv_sigma_a_mps2: float = 0.3
    imm_man_sigma_a_mps2: float = 4.0
    imm_p_stay: float = 0.95
    init_pos_std_m: float = 10.0
    init_vel_std_mps: float = 15.0
    init_acc_std_mps2: float = 3.0
    nominal_speed_mps: float = 15.0
    max_speed_factor: float = 1.5
    gap_zero_acc_steps: int = 3
    sample_time_s: float = 1.0
    use_fix_velocity: bool = True
    min_h_acc_m: float = 0.5

    def __post_init__(self) -> None:
        if self.model not in ("ca", "imm"):
            raise ValueError(f"unknown estimator model {self.model!r} (use 'ca' or 'imm')")
        for name in ("sigma_a_mps2", "nominal_speed_mps", "max_speed_factor", "sample_time_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"EstimatorConfig.{name} must be > 0")
        if not 0.0 < self.imm_p_stay < 1.0:
            raise ValueError("EstimatorConfig.imm_p_stay must be in (0, 1)")


class TargetEstimator:
    """Fuses fixes from every UAV, predicts through gaps, and forecasts over the horizon.

    Usage per decision: ``est.update(fixes, t_s)`` then ``est.horizon(L, Ts)``.

    Args:
        config: estimator settings.
    """

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.t_s: float | None = None
        self.t_last_fix_s: float | None = None
        self.n_fixes = 0
        self.n_rejected = 0
        self.n_late = 0
        self._kf: KalmanFilter | None = None
        self._imm: IMMEstimator | None = None

    # ------------------------------------------------------------------ state access

    @property
    def initialised(self) -> bool:
        """True once a first fix has been fused."""
        return self.t_s is not None

    @property
    def x(self) -> F64:
        """(6,) current state estimate."""
        self._require()
        src = self._imm if self._imm is not None else self._kf
        return np.asarray(src.x, dtype=np.float64).reshape(6).copy()  # type: ignore[union-attr]

    @property
    def P(self) -> F64:
        """(6, 6) current state covariance."""
        self._require()
        src = self._imm if self._imm is not None else self._kf
        return np.asarray(src.P, dtype=np.float64).copy()  # type: ignore[union-attr]

    @property
    def mode_probabilities(self) -> F64 | None:
        """IMM mode probabilities [cv, manoeuvre], or None for the plain KF."""
        return None if self._imm is None else np.asarray(self._imm.mu, dtype=np.float64).copy()

    def gap_steps(self, t_s: float) -> float:
        """Sample times elapsed at ``t_s`` since the last fused fix (inf before any fix)."""
        if self.t_last_fix_s is None:
            return math.inf
        return (t_s - self.t_last_fix_s) / self.config.sample_time_s

    def _require(self) -> None:
        if not self.initialised:
            raise RuntimeError("target estimator has no fix yet")

    # ------------------------------------------------------------------ filter plumbing

    def _filters(self) -> list[KalmanFilter]:
        if self._imm is not None:
            return list(self._imm.filters)
        assert self._kf is not None
        return [self._kf]

    def _make_kf(self, x0: F64, P0: F64) -> KalmanFilter:
        kf = KalmanFilter(dim_x=6, dim_z=2)
        kf.x = x0.reshape(6, 1).copy()
        kf.P = P0.copy()
        kf.H = H_POS.copy()
        kf.F = ca_transition(self.config.sample_time_s)
        kf.Q = ca_process_noise(self.config.sample_time_s, self.config.sigma_a_mps2)
        return kf

    def _initialise(self, fix: TargetFix, pos: F64, vel: F64 | None, h_acc: float) -> None:
        cfg = self.config
        x0 = np.zeros(6)
        x0[:2] = pos
        vel_std = cfg.init_vel_std_mps
        if vel is not None:
            x0[2:4] = vel
            vel_std = max(fix.vel_acc_mps or 1.0, 0.5) * 3.0
        P0 = np.diag([h_acc**2] * 2 + [vel_std**2] * 2 + [cfg.init_acc_std_mps2**2] * 2)
        if cfg.model == "ca":
            self._kf = self._make_kf(x0, P0)
        else:
            cv = self._make_kf(x0, P0)
            man = self._make_kf(x0, P0)
            p = cfg.imm_p_stay
            M = np.array([[p, 1.0 - p], [1.0 - p, p]])
            self._imm = IMMEstimator([cv, man], np.array([0.5, 0.5]), M)
        self.t_s = fix.t_s
        self.t_last_fix_s = fix.t_s

    def _set_models(self, dt: float) -> None:
        cfg = self.config
        if self._imm is not None:
            cv, man = self._imm.filters
            cv.F = cv_transition(dt)
            cv.Q = cv_process_noise(dt, cfg.imm_cv_sigma_a_mps2)
            man.F = ca_transition(dt)
            man.Q = ca_process_noise(dt, cfg.imm_man_sigma_a_mps2)
        else:
            assert self._kf is not None
            self._kf.F = ca_transition(dt)
            self._kf.Q = ca_process_noise(dt, cfg.sigma_a_mps2)

    def _apply_safeguards(self, t_s: float) -> None:
        """[ours] speed clip and post-gap acceleration reset on the filter mean."""
        cfg = self.config
        zero_acc = self.gap_steps(t_s) >= cfg.gap_zero_acc_steps
        vmax = cfg.max_speed_factor * cfg.nominal_speed_mps
        for f in self._filters() + ([self._imm] if self._imm is not None else []):
            x = f.x.reshape(6)
            if zero_acc:
                x[4:6] = 0.0
            sp = math.hypot(x[2], x[3])
            if sp > vmax:
                x[2:4] *= vmax / sp
            f.x = x.reshape(f.x.shape)

    def predict_to(self, t_s: float) -> None:
        """Propagate the estimate to ``t_s`` (no measurement); no-op if not later."""
        if not self.initialised:
            return
        assert self.t_s is not None
        dt = t_s - self.t_s
        if dt <= 1e-9:
            return
        self._set_models(dt)
        if self._imm is not None:
            self._imm.predict()
        else:
            assert self._kf is not None
            self._kf.predict()
        self.t_s = t_s
        self._apply_safeguards(t_s)

    # ------------------------------------------------------------------ measurements

    def _valid(self, fix: TargetFix) -> tuple[F64, F64 | None, float] | None:
        pos = np.asarray(fix.position, dtype=np.float64).reshape(-1)
        if pos.shape[0] < 2 or not np.all(np.isfinite(pos[:2])) or not math.isfinite(fix.t_s):
            return None
        h_acc = fix.h_acc_m if (fix.h_acc_m is not None and math.isfinite(fix.h_acc_m)) else self.config.init_pos_std_m
        h_acc = max(float(h_acc), self.config.min_h_acc_m)
        vel = None
        if fix.velocity is not None:
            v = np.asarray(fix.velocity, dtype=np.float64).reshape(-1)
            if v.shape[0] >= 2 and np.all(np.isfinite(v[:2])):
                vel = v[:2].copy()
        return pos[:2].copy(), vel, h_acc

    def update(self, fixes: Sequence[TargetFix], t_s: float) -> int:
        """Fuse ``fixes`` in time order, then predict the estimate to ``t_s``.

        Fixes at the same instant (several UAVs) are fused together. A fix older than the
        filter's time is fused at the filter's time (counted in ``n_late``); a malformed fix
        (non-finite values) is rejected and counted in ``n_rejected``.

        Returns:
            The number of fixes fused.
        """
        good: list[tuple[float, F64, F64 | None, float, TargetFix]] = []
        for f in fixes:
            v = self._valid(f)
            if v is None:
                self.n_rejected += 1
                _log.warning("rejected malformed target fix from sysid %s", f.sysid)
                continue
            good.append((float(f.t_s), v[0], v[1], v[2], f))
        good.sort(key=lambda g: g[0])
        used = 0
        i = 0
        while i < len(good):
            t_fix = good[i][0]
            group = [g for g in good[i:] if abs(g[0] - t_fix) < 1e-6]
            i += len(group)
            if not self.initialised:
                _, pos, vel, h_acc, fix = group[0]
                self._initialise(fix, pos, vel, h_acc)
                used += 1
                group = group[1:]
                if not group:
                    continue
            assert self.t_s is not None
            if t_fix < self.t_s - 1e-9:
                self.n_late += len(group)
            self.predict_to(max(t_fix, self.t_s))
            self._fuse(group)
            used += len(group)
            self.t_last_fix_s = max(self.t_last_fix_s or t_fix, t_fix)
        self.n_fixes += used
        if self.initialised:
            self.predict_to(t_s)
        return used

    def _fuse(self, group: list[tuple[float, F64, F64 | None, float, TargetFix]]) -> None:
        cfg = self.config
        if self._kf is not None:
            # Sequential updates, R from h_acc. z must be a column: filterpy does not
            # reshape z when H is passed explicitly (the result would silently be (6, 2)).
            for _, pos, vel, h_acc, fix in group:
                self._kf.update(pos.reshape(2, 1), R=np.eye(2) * h_acc**2, H=H_POS)
                if cfg.use_fix_velocity and vel is not None:
                    va = max(fix.vel_acc_mps or 1.0, 0.1)
                    self._kf.update(vel.reshape(2, 1), R=np.eye(2) * va**2, H=H_VEL)
            return
        assert self._imm is not None
        # Information-weighted fusion of the simultaneous fixes (same as sequential for a
        # linear KF) so the IMM mode probabilities are updated once per instant.
        w = np.array([1.0 / g[3] ** 2 for g in group])
        z = np.sum([wi * g[1] for wi, g in zip(w, group)], axis=0) / w.sum()
        r = 1.0 / w.sum()
        for f in self._imm.filters:
            f.R = np.eye(2) * r
            f.H = H_POS.copy()
        self._imm.update(z.reshape(2, 1))
        if cfg.use_fix_velocity:
            vels = [(g[2], max(g[4].vel_acc_mps or 1.0, 0.1)) for g in group if g[2] is not None]
            if vels:
                wv = np.array([1.0 / a**2 for _, a in vels])
                zv = np.sum([wi * v for wi, (v, _) in zip(wv, vels)], axis=0) / wv.sum()
                for f in self._imm.filters:
                    f.R = np.eye(2) / wv.sum()
                    f.H = H_VEL.copy()
                self._imm.update(zv.reshape(2, 1))
                for f in self._imm.filters:
                    f.H = H_POS.copy()

    # ------------------------------------------------------------------ horizon forecast

    def horizon(self, steps: int, dt_s: float) -> tuple[F64, F64]:
        """Predicted states and covariances x̂_{k+j|k}, P_{k+j|k} for j = 1..steps.

        Uses ``x̂_{k+j|k} = F x̂_{k+j-1|k}`` and ``P_{k+j|k} = F P F^T + Q`` (docs/method.md §5),
        with the speed clip applied to every predicted mean and the acceleration of the mean
        zeroed if the target is in a gap of ``gap_zero_acc_steps`` or more. The IMM forecasts
        each mode with its own model and mixes with the current mode probabilities.

        Returns:
            (steps, 6) means and (steps, 6, 6) covariances.
        """
        self._require()
        assert self.t_s is not None
        cfg = self.config
        vmax = cfg.max_speed_factor * cfg.nominal_speed_mps
        zero_acc = self.gap_steps(self.t_s) >= cfg.gap_zero_acc_steps

        def roll(x: F64, P: F64, F: F64, Q: F64) -> tuple[F64, F64]:
            xs = np.empty((steps, 6))
            Ps = np.empty((steps, 6, 6))
            x = x.copy()
            if zero_acc:
                x[4:6] = 0.0
            for j in range(steps):
                x, P = kf_predict(x, P, F, Q)
                sp = math.hypot(x[2], x[3])
                if sp > vmax:
                    x = x.copy()
                    x[2:4] *= vmax / sp
                xs[j], Ps[j] = x, P
            return xs, Ps

        if self._imm is None:
            return roll(self.x, self.P, ca_transition(dt_s), ca_process_noise(dt_s, cfg.sigma_a_mps2))
        mu = np.asarray(self._imm.mu, dtype=np.float64)
        cv, man = self._imm.filters
        parts = [
            roll(np.asarray(cv.x).reshape(6), np.asarray(cv.P), cv_transition(dt_s),
                 cv_process_noise(dt_s, cfg.imm_cv_sigma_a_mps2)),
            roll(np.asarray(man.x).reshape(6), np.asarray(man.P), ca_transition(dt_s),
                 ca_process_noise(dt_s, cfg.imm_man_sigma_a_mps2)),
        ]
        xm = mu[0] * parts[0][0] + mu[1] * parts[1][0]
        Pm = np.zeros((steps, 6, 6))
        for w, (xi, Pi) in zip(mu, parts):
            d = xi - xm
            Pm += w * (Pi + d[:, :, None] * d[:, None, :])
        return xm, Pm
