"""The numpy reference evaluator of the horizon cost: the same numbers as the compiled kernel.

:meth:`gcs_planner.planning.cost.HorizonProblem.cost` (what the optimizers call) runs the
compiled kernel of :mod:`gcs_planner.planning.cost_kernel`. The functions here compute the same
terms the plain way, from the exact roll-out (:meth:`HorizonProblem.rollout`, i.e.
:func:`uavworld.dynamics.dubins_step`) and the exact visibility (:func:`uavworld.visibility.visible`),
so the tests can check the kernel against the definitions in :mod:`gcs_planner.planning.cost`
(within rounding) on any plan, obstacle rows, hypotheses, barrier and terminal extension included.
Slow (Python loops over UAV pairs and hypotheses): for tests and reports, never in a decision.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.special import erfc

from gcs_planner.planning.cost import CostConfig, HorizonProblem
from gcs_planner.planning.cost_kernel import BARRIER_SCALE_M
from uavworld.arrays import F64
from uavworld.camera import clamp_tilt, pointing_to, visible_pointed
from uavworld.visibility import visible

__all__ = ["cost_reference", "pair_ac", "terms_reference", "visibility_reference"]


def visibility_reference(problem: HorizonProblem, X: F64, hypothesis: int = 0) -> NDArray[np.bool_]:
    """(n, N, L + E) exact visibility of target hypothesis ``hypothesis`` for the plans X (n, N*L)."""
    return _visibility(problem, problem.rollout(X), problem.target_hyps[hypothesis])


def _visibility(problem: HorizonProblem, P: F64, tgt: F64) -> NDArray[np.bool_]:
    """Exact visibility of the target track ``tgt`` (L + E, 2) from the roll-out ``P`` (n, N, L + E, 3).

    A nadir row: :func:`uavworld.visibility.visible`. A pointable row: its gimbal pointed at
    the predicted target (:func:`uavworld.camera.pointing_to`), held within its tilt limit
    (:func:`uavworld.camera.clamp_tilt`), and the simulator's own cone, range and occlusion
    test about that pointing (:func:`uavworld.camera.visible_pointed`): the definition the
    kernel's reach disc (:func:`uavworld.camera.pointable_reach_m`) stands for.
    """
    fl, tz = problem.fleet, problem.config.target_height_m
    n, N, L = P.shape[:3]
    vis = np.zeros((n, N, L), dtype=bool)
    for i in range(N):
        xyz = np.concatenate([P[:, i, :, :2], np.full((n, L, 1), fl.alt[i])], axis=-1)
        if fl.pointable[i] > 0.5:
            aim = np.concatenate([tgt, np.full((L, 1), tz)], axis=-1)[None, :, :]
            yaw, pitch = clamp_tilt(*pointing_to(xyz, aim), float(fl.max_tilt[i]))
            vis[:, i, :] = visible_pointed(xyz, yaw, pitch, tgt[None, :, :], problem.buildings,
                                           math.atan(float(fl.tan_fov[i])), float(fl.max_range[i]), tz)
        else:
            vis[:, i, :] = visible(xyz, tgt[None, :, :], problem.buildings, float(fl.tan_fov[i]), tz)
    return vis


def pair_ac(config: CostConfig, dist: F64, margin_m: float = 0.0) -> F64:
    """J_AC of a pair at distance ``dist`` (m): the erfc term plus the separation barrier.

    ``margin_m`` (the pair's two separation margins) widens both the erfc centre and the barrier.
    """
    short = np.maximum(config.barrier_m + margin_m - dist, 0.0) / BARRIER_SCALE_M
    ac: F64 = (erfc(config.kappa_per_m * (dist - (config.d_safe_m + margin_m)))
               + config.barrier_weight * short * short)
    return ac


def terms_reference(problem: HorizonProblem, X: F64) -> F64:
    """(n, 4) [J_s, J_AC, J_reg, J_pull] of the plans X (n, N*L), the numpy way (exact visibility)."""
    X = problem.as_population(X)
    cfg, fl = problem.config, problem.fleet
    P = problem.rollout(X)
    n, N, Lt = P.shape[:3]
    L = problem.horizon
    wj = np.where(np.arange(Lt) < L, 1.0, cfg.terminal_weight)
    point = fl.pointable > 0.5
    reach = fl.sensor_reach_m(cfg.target_height_m)
    # the approach radius: the footprint (nadir), the reach or pointable_pull_m within it (pointable)
    pull = np.where(point & (cfg.pointable_pull_m > 0), np.minimum(cfg.pointable_pull_m, reach), reach)[None, :, None]
    sigma = np.where(point & (cfg.pointable_sigma_m > 0), cfg.pointable_sigma_m, cfg.sigma_m)
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    cmd = fl.commanded  # False: an obstacle row
    cam = fl.has_camera  # False: an obstacle row or a row without a camera
    j_s = np.zeros(n)
    j_pull = np.zeros(n)
    for h, q in enumerate(problem.target_weights):
        vis = _visibility(problem, P, problem.target_hyps[h])
        d = P[..., :2] - problem.target_hyps[h][None, None, :, :]
        rho2 = np.sum(d * d, axis=-1)
        j_pull += q * np.sum(np.where(cmd[None, :, None], np.maximum(np.sqrt(rho2) - pull, 0.0) / pull, 0.0)
                             * wj, axis=(1, 2))
        vis = vis & cam[None, :, None]
        reward = np.where(vis, np.exp(-rho2 * inv2s2[None, :, None]), 0.0).sum(axis=1)  # (n, L)
        s = np.where(vis.any(axis=1), -cfg.c_visible * reward, cfg.p_unseen)
        j_s += q * (s * wj).sum(axis=1)
    j_ac = np.zeros(n)
    start = np.stack([fl.east, fl.north], axis=-1)  # (N, 2) now
    S = np.concatenate([np.broadcast_to(start[None, :, None, :], (n, N, 1, 2)), P[:, :, :-1, :2]], axis=2)
    M = 0.5 * (S + P[..., :2])  # (n, N, L + E, 2) chord midpoints of each step
    for a in range(N):
        for b in range(a + 1, N):
            dz = fl.alt[a] - fl.alt[b]
            margin = float(fl.sep_margin[a] + fl.sep_margin[b])
            for Q in (P[..., :2], M) if cfg.sep_midpoints else (P[..., :2],):
                dxy = Q[:, a] - Q[:, b]
                j_ac += (pair_ac(cfg, np.sqrt(np.sum(dxy * dxy, axis=-1) + dz * dz), margin) * wj).sum(axis=1)
    U = np.clip(X.reshape(n, N, L), -fl.roll_limit[None, :, None], fl.roll_limit[None, :, None])
    prev = np.concatenate([np.broadcast_to(fl.roll[None, :, None], (n, N, 1)), U[:, :, :-1]], axis=2)
    du = (U - prev) / fl.roll_limit[None, :, None] * cmd[None, :, None]
    j_reg = np.sum(du * du, axis=(1, 2))
    return np.column_stack([j_s, j_ac, j_reg, j_pull])


def cost_reference(problem: HorizonProblem, X: F64) -> F64:
    """(n,) total cost J of the plans X (n, N*L), the numpy way."""
    return terms_reference(problem, X) @ problem.config.weights
