"""Compiled (numba) kernel of the horizon cost: roll-out + visibility + the three cost terms.

Private to :mod:`gcs_planner.cost`. One call scores a whole population of roll plans, and
its per-call overhead is a few microseconds, which matters because CRO scores one or two
candidates per reaction.

Two pieces mirror code in ``sim_vehicle`` because numba cannot compile those numpy
broadcasting functions: the exact Dubins arc step (``sim_vehicle.dynamics.dubins_step``)
and the slab line-of-sight test (``sim_vehicle.visibility.line_of_sight_clear``, closed boxes,
same epsilon). ``tests/unit/test_cost.py`` checks both against the originals.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_vehicle.dynamics import GRAVITY_MPS2, STRAIGHT_ROLL_RAD

__all__ = ["OBSTACLE_REACH2_M2", "UAV_FIELDS", "terms_kernel", "rollout_kernel", "los_clear_kernel"]

#: Column layout of the per-UAV parameter array passed to the kernels.
UAV_FIELDS = ("east", "north", "yaw", "airspeed", "alt", "reach2", "roll_prev", "inv_phimax",
              "roll_limit", "raster_index")

#: A row whose squared footprint radius is below this (a footprint under 1 mm) is an
#: obstacle the ground station cannot command (a piloted or lost vehicle): it enters the
#: anti-collision term only, never J_s (it cannot see), J_pull or J_reg. See gcs_planner.cost.
OBSTACLE_REACH2_M2 = 1e-6

_EPS = 1e-9
_G = GRAVITY_MPS2
_STRAIGHT = STRAIGHT_ROLL_RAD


@njit(cache=True)
def los_clear_kernel(sx: float, sy: float, sz: float, tx: float, ty: float, tz: float,
                     boxes: np.ndarray, nbox: int) -> bool:
    """Slab test of the segment S->T against the first ``nbox`` rows of ``boxes`` (B, 5)."""
    dx = tx - sx
    dy = ty - sy
    dz = tz - sz
    for b in range(nbox):
        lo0 = boxes[b, 0]
        lo1 = boxes[b, 1]
        hi0 = boxes[b, 2]
        hi1 = boxes[b, 3]
        hi2 = boxes[b, 4]
        t_lo = -math.inf
        t_hi = math.inf
        miss = False
        # axis x
        if abs(dx) < _EPS:
            if sx < lo0 or sx > hi0:
                miss = True
        else:
            t1 = (lo0 - sx) / dx
            t2 = (hi0 - sx) / dx
            t_lo = max(t_lo, min(t1, t2))
            t_hi = min(t_hi, max(t1, t2))
        if abs(dy) < _EPS:
            if sy < lo1 or sy > hi1:
                miss = True
        else:
            t1 = (lo1 - sy) / dy
            t2 = (hi1 - sy) / dy
            t_lo = max(t_lo, min(t1, t2))
            t_hi = min(t_hi, max(t1, t2))
        if abs(dz) < _EPS:
            if sz < 0.0 or sz > hi2:
                miss = True
        else:
            t1 = (0.0 - sz) / dz
            t2 = (hi2 - sz) / dz
            t_lo = max(t_lo, min(t1, t2))
            t_hi = min(t_hi, max(t1, t2))
        if miss:
            continue
        t_lo = max(t_lo, 0.0)
        t_hi = min(t_hi, 1.0)
        if t_lo <= t_hi and t_lo < 1.0 - _EPS:
            return False
    return True


@njit(cache=True)
def rollout_kernel(x: np.ndarray, uav: np.ndarray, L: int, L_tot: int, dt: float, wind_e: float,
                   wind_n: float, out: np.ndarray) -> None:
    """Positions after each step: out[i, l] = (east, north, yaw) after applying roll x[i*L+l].

    Exact ZOH arc per step (paper eqs. 2-3 corrected, as ``dubins_step``; the yaw is left
    unwrapped, which changes nothing downstream and saves a modulo per step); the roll is clipped
    to the vehicle's limit, as the autopilot clamps commands. Steps l >= L (the terminal
    extension, up to L_tot) hold the last planned roll.
    """
    N = uav.shape[0]
    for i in range(N):
        e = uav[i, 0]
        n = uav[i, 1]
        psi = uav[i, 2]
        v = uav[i, 3]
        lim = uav[i, 8]
        s0 = math.sin(psi)
        c0 = math.cos(psi)
        for l in range(L_tot):
            phi = x[i * L + min(l, L - 1)]
            if phi > lim:
                phi = lim
            elif phi < -lim:
                phi = -lim
            if abs(phi) >= _STRAIGHT:
                rate = _G * math.tan(phi) / v
                psi1 = psi + rate * dt
                r = v / rate
                s1 = math.sin(psi1)
                c1 = math.cos(psi1)
                n += r * (s1 - s0)
                e += r * (c0 - c1)
                psi = psi1
                s0 = s1
                c0 = c1
            else:
                n += v * dt * c0
                e += v * dt * s0
            e += wind_e * dt
            n += wind_n * dt
            out[i, l, 0] = e
            out[i, l, 1] = n
            out[i, l, 2] = psi


@njit(cache=True)
def terms_kernel(X: np.ndarray, uav: np.ndarray, tgt: np.ndarray, boxes: np.ndarray,
                 nbox: np.ndarray, rasters: np.ndarray, rorigin: np.ndarray,
                 consts: np.ndarray, out: np.ndarray) -> None:
    """Score every row of X (n, N*L): out[k] = (J_s, J_AC, J_reg, J_pull, J weighted total).

    consts: [dt, C, P, sigma, kappa, d, tz, use_raster, cell, wind_e, wind_n, L, w_term,
    w1, w2, w3, w_pull].
    X rows hold N*L rolls; tgt has L_tot >= L rows: steps j >= L are the terminal extension
    (last roll held), whose s_j, erfc and approach terms are weighted by w_term.
    tgt: (L_tot, 2) predicted target; boxes: (L, B, 5) buildings near step j; nbox: (L,) counts;
    rasters: (K, L, G, G) uint8 line-of-sight-clear cells; rorigin: (L, 2) raster corner.
    """
    n = X.shape[0]
    N = uav.shape[0]
    L_tot = tgt.shape[0]
    L = int(consts[11])
    w_term = consts[12]
    dt = consts[0]
    C = consts[1]
    P = consts[2]
    inv2s2 = 1.0 / (2.0 * consts[3] * consts[3])
    kappa = consts[4]
    d_safe = consts[5]
    tz = consts[6]
    use_raster = consts[7] > 0.5
    cell = consts[8]
    wind_e = consts[9]
    wind_n = consts[10]
    G = rasters.shape[2]
    # erfc(kappa (dist - d)) < 3e-17 beyond this distance: skip the sqrt and the erfc.
    far2 = (d_safe + 6.0 / kappa) ** 2
    pos = np.empty((N, L_tot, 3))
    # Obstacle rows (reach2 below OBSTACLE_REACH2_M2) ignore their decision variables and
    # hold their current roll (roll_prev) over the whole horizon: rolled out from a copy.
    n_obst = 0
    for i in range(N):
        if uav[i, 5] < OBSTACLE_REACH2_M2:
            n_obst += 1
    xb = np.empty(N * L)
    for k in range(n):
        x = X[k]
        if n_obst > 0:
            for i in range(N):
                fixed = uav[i, 5] < OBSTACLE_REACH2_M2
                for l in range(L):
                    xb[i * L + l] = uav[i, 6] if fixed else x[i * L + l]
            rollout_kernel(xb, uav, L, L_tot, dt, wind_e, wind_n, pos)
        else:
            rollout_kernel(x, uav, L, L_tot, dt, wind_e, wind_n, pos)
        js = 0.0
        jac = 0.0
        jpull = 0.0
        for j in range(L_tot):
            wj = 1.0 if j < L else w_term
            txj = tgt[j, 0]
            tyj = tgt[j, 1]
            acc = 0.0
            seen = False
            for i in range(N):
                if uav[i, 5] < OBSTACLE_REACH2_M2:
                    continue  # an obstacle row (no camera): anti-collision only
                ddx = pos[i, j, 0] - txj
                ddy = pos[i, j, 1] - tyj
                d2 = ddx * ddx + ddy * ddy
                if d2 > uav[i, 5]:
                    # [ours] approach term: distance beyond the footprint, in footprint radii.
                    reach = math.sqrt(uav[i, 5])
                    jpull += wj * (math.sqrt(d2) - reach) / reach
                    continue
                if use_raster:
                    ix = int((pos[i, j, 0] - rorigin[j, 0]) / cell)
                    iy = int((pos[i, j, 1] - rorigin[j, 1]) / cell)
                    ix = min(max(ix, 0), G - 1)
                    iy = min(max(iy, 0), G - 1)
                    clear = rasters[int(uav[i, 9]), j, ix, iy] != 0
                else:
                    clear = los_clear_kernel(pos[i, j, 0], pos[i, j, 1], uav[i, 4], txj, tyj, tz,
                                             boxes[j], nbox[j])
                if clear:
                    seen = True
                    acc += math.exp(-d2 * inv2s2)
            js += wj * (-C * acc if seen else P)
            for a in range(N):
                for b in range(a + 1, N):
                    ex = pos[a, j, 0] - pos[b, j, 0]
                    ey = pos[a, j, 1] - pos[b, j, 1]
                    ez = uav[a, 4] - uav[b, 4]
                    q = ex * ex + ey * ey + ez * ez
                    if q < far2:
                        jac += wj * math.erfc(kappa * (math.sqrt(q) - d_safe))
        jreg = 0.0
        for i in range(N):
            if uav[i, 5] < OBSTACLE_REACH2_M2:
                continue  # obstacle rows are never commanded: no smoothness cost
            prev = uav[i, 6]
            lim = uav[i, 8]
            for l in range(L):
                u = x[i * L + l]
                if u > lim:
                    u = lim
                elif u < -lim:
                    u = -lim
                du = (u - prev) * uav[i, 7]
                jreg += du * du
                prev = u
        out[k, 0] = js
        out[k, 1] = jac
        out[k, 2] = jreg
        out[k, 3] = jpull
        out[k, 4] = consts[13] * js + consts[14] * jac + consts[15] * jreg + consts[16] * jpull
