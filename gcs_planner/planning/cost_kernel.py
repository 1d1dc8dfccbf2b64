"""Compiled (numba) kernel of the horizon cost: roll-out + visibility + the three cost terms.

Used by :mod:`gcs_planner.planning.cost` (and, through :mod:`gcs_planner.planning.cost_cfunc`, by
compiled optimizers). One call scores a whole population of roll plans, and its per-call
overhead is a few microseconds, which matters because CRO scores one or two candidates per
reaction.

The weighted total is also compiled as a ``numba.cfunc`` (:data:`horizon_cost_cfunc`), which
compiled optimizers call through a function pointer (CRO's engine). It lives in this file on
purpose: numba (0.68) keys a cache entry on the SHA-256 of the *source file* of the decorated
function, and a cfunc compiles ``terms_kernel`` into itself, so a cfunc in another file would be
served from its cache after an edit of this one
(``tests/unit/gcs_planner/planning/test_cost_cache.py``; the story in
docs/results/design-notes.md, "numba's cache"). Module-level constants imported from elsewhere
(``GRAVITY_MPS2``, ``STRAIGHT_ROLL_RAD``) are frozen into the cache likewise; a change to them
needs a change here (or a cleared ``__pycache__``).

Two pieces mirror code in ``uavworld`` because numba cannot compile those numpy broadcasting
functions: the exact Dubins arc step (``uavworld.dynamics.dubins_step``) and the slab
line-of-sight test (``uavworld.visibility.line_of_sight_clear``, closed boxes, same epsilon).
``tests/unit/gcs_planner/planning/test_cost.py`` checks both against the originals.
"""

from __future__ import annotations

import math

import numpy as np
from numba import cfunc, njit, types

# OBSTACLE_REACH2_M2 lives with the fleet arrays, which the ground station's event loop imports without numba
from gcs_planner.planning.fleet_state import OBSTACLE_REACH2_M2
from uavworld.dynamics import GRAVITY_MPS2, STRAIGHT_ROLL_RAD

__all__ = ["BARRIER_SCALE_M", "HORIZON_COST_SIGNATURE", "LAG_ARCS", "OBSTACLE_REACH2_M2", "UAV_FIELDS",
           "arc_kernel", "horizon_cost_cfunc", "los_clear_kernel", "pair_ac_kernel", "rollout_kernel",
           "terms_kernel"]

#: Column layout of the per-UAV parameter array passed to the kernels. The last six (the
#: vehicle's identified roll lag, turn gain and separation margin, whether it has a camera, its
#: approach radius squared and its centring reward's 1 / (2 sigma^2),
#: :class:`gcs_planner.planning.fleet_state.FleetState` and :class:`gcs_planner.planning.cost.CostConfig`)
#: may be left off: a 10-column array flies the paper's model (no lag, gain 1, no margin, a
#: camera on every row, the footprint as the approach radius, ``sigma_m``). ``reach2`` is
#: the square of the planning footprint's radius: ``(h tan theta)^2`` for a nadir camera, the
#: pointable gimbal's reach (:func:`uavworld.camera.pointable_reach_m`) squared for a camera
#: the planner assumes pointed at the predicted target.
UAV_FIELDS = ("east", "north", "yaw", "airspeed", "alt", "reach2", "roll_prev", "inv_phimax",
              "roll_limit", "raster_index", "roll_lag", "turn_gain", "sep_margin", "camera", "pull2", "inv2s2")

#: Arcs per step of a vehicle with a roll lag: the flown roll (a first-order response) is held
#: over each arc at its exact mean over the arc (see :func:`rollout_kernel`).
LAG_ARCS = 4

#: Length scale of the separation barrier: a shortfall of this much below ``barrier_m`` costs
#: ``barrier_weight`` (times w_ac), the penalty grows with its square. See gcs_planner.planning.cost.
BARRIER_SCALE_M = 10.0

_EPS = 1e-9
_G = GRAVITY_MPS2
_STRAIGHT = STRAIGHT_ROLL_RAD


@njit(cache=True)
def los_clear_kernel(sx: float, sy: float, sz: float, tx: float, ty: float, tz: float,
                     boxes: np.ndarray, nbox: int, k: float = -1.0) -> bool:
    """Slab test of the segment S->T against the first ``nbox`` rows of ``boxes`` (B, 5).

    A box outside the segment's bounding box is skipped before the slab arithmetic (it cannot
    be hit, and the slab test says so too: the result is the same, the test cheaper). With
    ``k >= 0`` (the segment's horizontal length over its height above T, ``d / (sz - tz)``, S
    above T) a box is also skipped when its footprint is farther than ``(height - tz) k + 1 m``
    from T: the segment is above the box's height everywhere over that footprint (at horizontal
    distance s from T the segment is at ``tz + s / k``), so it cannot be hit either.
    """
    dx = tx - sx
    dy = ty - sy
    dz = tz - sz
    for b in range(nbox):
        lo0 = boxes[b, 0]
        lo1 = boxes[b, 1]
        hi0 = boxes[b, 2]
        hi1 = boxes[b, 3]
        hi2 = boxes[b, 4]
        if k >= 0.0:
            ex = max(0.0, max(lo0 - tx, tx - hi0))
            ey = max(0.0, max(lo1 - ty, ty - hi1))
            r = max(hi2 - tz, 0.0) * k + 1.0
            if ex * ex + ey * ey > r * r:
                continue  # the segment passes above this box
        # the segment's bounding box misses the closed box: no hit (the slab test's answer too)
        if max(sx, tx) < lo0 or min(sx, tx) > hi0 or max(sy, ty) < lo1 or min(sy, ty) > hi1:
            continue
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
def arc_kernel(e: float, n: float, psi: float, s0: float, c0: float, phi: float, v: float, gain: float,
               h: float) -> tuple[float, float, float, float, float]:
    """One exact ZOH arc of ``h`` s at roll ``phi``: (east, north, yaw, sin yaw, cos yaw) after it.

    The heading turns at ``gain * g tan(phi) / v`` (gain 1: the paper's model; the product by
    1.0 is exact, so gain 1 gives the paper's bits); no wind (the caller adds it).
    """
    if abs(phi) >= _STRAIGHT:
        rate = _G * math.tan(phi) / v * gain
        psi1 = psi + rate * h
        r = v / rate
        s1 = math.sin(psi1)
        c1 = math.cos(psi1)
        n += r * (s1 - s0)
        e += r * (c0 - c1)
        return e, n, psi1, s1, c1
    n += v * h * c0
    e += v * h * s0
    return e, n, psi, s0, c0


@njit(cache=True)
def rollout_kernel(x: np.ndarray, uav: np.ndarray, L: int, L_tot: int, dt: float, wind_e: float,
                   wind_n: float, out: np.ndarray) -> None:
    """Positions after each step: out[i, l] = (east, north, yaw) after applying roll x[i*L+l].

    Exact ZOH arc per step (paper eqs. 2-3 corrected, as ``dubins_step``; the yaw is left
    unwrapped, which changes nothing downstream and saves a modulo per step); the roll is clipped
    to the vehicle's limit, as the autopilot clamps commands. Steps l >= L (the terminal
    extension, up to L_tot) hold the last planned roll.

    [ours] A vehicle with a roll lag T > 0 (column ``roll_lag``) flies the commanded roll
    through a first-order response ``phi' = (u - phi) / T`` from its roll now (``roll_prev``):
    each step is split into :data:`LAG_ARCS` arcs of ``h = dt / LAG_ARCS``, each flown at the
    exact mean of the response over it, ``u + (p - u) (T / h) (1 - exp(-h / T))`` from the
    roll ``p`` at the arc's start (which then becomes ``u + (p - u) exp(-h / T)``, exactly);
    the wind is added once per step. The heading rate is ``turn_gain * g tan(phi) / v``. A
    10-column ``uav`` (no such columns), T = 0 and gain 1 give the paper's roll-out bit for bit.
    """
    N = uav.shape[0]
    ext = uav.shape[1] > 12
    for i in range(N):
        e = uav[i, 0]
        n = uav[i, 1]
        psi = uav[i, 2]
        v = uav[i, 3]
        lim = uav[i, 8]
        lag = uav[i, 10] if ext else 0.0
        gain = uav[i, 11] if ext else 1.0
        s0 = math.sin(psi)
        c0 = math.cos(psi)
        p = uav[i, 6]
        h = dt / LAG_ARCS
        a = 0.0
        c = 0.0
        if lag > 0.0:
            a = math.exp(-h / lag)
            c = lag / h * (1.0 - a)
        for l in range(L_tot):
            phi = x[i * L + min(l, L - 1)]
            if phi > lim:
                phi = lim
            elif phi < -lim:
                phi = -lim
            if lag > 0.0:
                for _ in range(LAG_ARCS):
                    e, n, psi, s0, c0 = arc_kernel(e, n, psi, s0, c0, phi + (p - phi) * c, v, gain, h)
                    p = phi + (p - phi) * a
            else:
                e, n, psi, s0, c0 = arc_kernel(e, n, psi, s0, c0, phi, v, gain, dt)
            e += wind_e * dt
            n += wind_n * dt
            out[i, l, 0] = e
            out[i, l, 1] = n
            out[i, l, 2] = psi


@njit(cache=True)
def pair_ac_kernel(q: float, kappa: float, d_safe: float, far2: float, bar_m: float, bar_w: float) -> float:
    """J_AC of one pair at one instant, from its squared distance q (m^2).

    ``erfc(kappa (dist - d_safe)) + bar_w ((bar_m - dist) / BARRIER_SCALE_M)^2`` (the barrier
    only when dist < bar_m); 0 when q >= far2 (both parts below 3e-17 there).
    """
    if q >= far2:
        return 0.0
    dist = math.sqrt(q)
    c = math.erfc(kappa * (dist - d_safe))
    if dist < bar_m:
        s = (bar_m - dist) / BARRIER_SCALE_M
        c += bar_w * s * s
    return c


@njit(cache=True)
def terms_kernel(X: np.ndarray, uav: np.ndarray, tgt: np.ndarray, boxes: np.ndarray,
                 nbox: np.ndarray, rasters: np.ndarray, rorigin: np.ndarray,
                 consts: np.ndarray, out: np.ndarray) -> None:
    """Score every row of X (n, N*L): out[k] = (J_s, J_AC, J_reg, J_pull, J weighted total).

    J_AC sums :func:`pair_ac_kernel` over the pairs (obstacle rows included) at each step end
    and, with sep_midpoints, at each step's chord midpoint, weighted like the steps; a pair's
    erfc centre d and barrier distance are widened by the sum of the two vehicles'
    ``sep_margin`` columns (when ``uav`` has them). The roll-out is :func:`rollout_kernel`.

    consts: [dt, C, P, sigma, kappa, d, tz, use_raster, cell, wind_e, wind_n, L, w_term,
    w1, w2, w3, w_pull, H, q_0 .. q_{H-1}, barrier_m, barrier_weight, sep_midpoints] (H target
    hypotheses, weights q_h summing to 1; the last three at 18 + H, 19 + H, 20 + H). A consts
    array that stops after q_{H-1} (the layout before the barrier) scores the old J_AC: no
    barrier, no midpoints.
    X rows hold N*L rolls; each hypothesis has L_tot >= L rows: steps j >= L are the terminal
    extension (last roll held), whose s_j, erfc and approach terms are weighted by w_term.
    tgt: (H * L_tot, 2) predicted target, hypothesis h in rows h*L_tot .. (h+1)*L_tot - 1 (row
    h*L_tot + j is a "virtual step"); s_j and the approach term are the q-weighted means over
    the hypotheses, J_AC and J_reg do not depend on the target. boxes: (H*L_tot, B, 5)
    buildings near each virtual step; nbox: (H*L_tot,) counts; rasters: (K, H*L_tot, G, G)
    uint8 line-of-sight-clear cells; rorigin: (H*L_tot, 2) raster corners.
    """
    n = X.shape[0]
    N = uav.shape[0]
    H = int(consts[17])
    L_tot = tgt.shape[0] // H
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
    bar_m = 0.0
    bar_w = 0.0
    sep_mid = False
    if consts.shape[0] >= 21 + H:
        bar_m = consts[18 + H]
        bar_w = consts[19 + H]
        sep_mid = consts[20 + H] > 0.5
        if bar_w > 0.0 and bar_m * bar_m > far2:
            far2 = bar_m * bar_m
    # [ours] per-pair thresholds: the erfc centre and the barrier distance widened by both
    # vehicles' separation margins (column sep_margin); with no margins every pair gets the
    # scalars above, bit for bit.
    pd = np.full((N, N), d_safe)
    pb = np.full((N, N), bar_m)
    pf = np.full((N, N), far2)
    if uav.shape[1] > 12:
        for a in range(N):
            for b in range(a + 1, N):
                m = uav[a, 12] + uav[b, 12]
                if m != 0.0:
                    pd[a, b] = d_safe + m
                    pb[a, b] = bar_m + m
                    f2 = (d_safe + m + 6.0 / kappa) ** 2
                    if bar_w > 0.0 and (bar_m + m) * (bar_m + m) > f2:
                        f2 = (bar_m + m) * (bar_m + m)
                    pf[a, b] = f2
    pos = np.empty((N, L_tot, 3))
    # Obstacle rows (reach2 below OBSTACLE_REACH2_M2) ignore their decision variables and
    # hold their current roll (roll_prev) over the whole horizon: rolled out from a copy.
    n_obst = 0
    for i in range(N):
        if uav[i, 5] < OBSTACLE_REACH2_M2:
            n_obst += 1
    # [ours] a row without a camera (column camera 0) is flown and pulled like the others
    # but never sees; without the column every row has one.
    cam = np.ones(N, dtype=np.bool_)
    if uav.shape[1] > 13:
        for i in range(N):
            cam[i] = uav[i, 13] > 0.5
    # [ours] per-row approach radius (squared) and centring width (as 1 / (2 sigma^2)):
    # columns pull2 and inv2s2; without them the footprint and the constant sigma (the
    # nadir camera's, which the planner sets the columns to, bit for bit).
    pull2 = np.empty(N)
    iw = np.empty(N)
    for i in range(N):
        pull2[i] = uav[i, 14] if uav.shape[1] > 15 else uav[i, 5]
        iw[i] = uav[i, 15] if uav.shape[1] > 15 else inv2s2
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
            for h in range(H):
                vj = h * L_tot + j
                wq = wj * consts[18 + h]
                txj = tgt[vj, 0]
                tyj = tgt[vj, 1]
                acc = 0.0
                seen = False
                for i in range(N):
                    if uav[i, 5] < OBSTACLE_REACH2_M2:
                        continue  # an obstacle row (no camera): anti-collision only
                    ddx = pos[i, j, 0] - txj
                    ddy = pos[i, j, 1] - tyj
                    d2 = ddx * ddx + ddy * ddy
                    if d2 > pull2[i]:
                        # [ours] approach term: distance beyond the approach radius (the
                        # footprint; a pointable row's pull_radius), in those radii.
                        reach = math.sqrt(pull2[i])
                        jpull += wq * (math.sqrt(d2) - reach) / reach
                    if d2 > uav[i, 5]:
                        continue
                    if not cam[i]:
                        continue  # no camera: it cannot see the target it is over
                    if use_raster:
                        ix = int((pos[i, j, 0] - rorigin[vj, 0]) / cell)
                        iy = int((pos[i, j, 1] - rorigin[vj, 1]) / cell)
                        ix = min(max(ix, 0), G - 1)
                        iy = min(max(iy, 0), G - 1)
                        clear = rasters[int(uav[i, 9]), vj, ix, iy] != 0
                    else:
                        # [ours] boxes the line of sight passes above are skipped (same answers)
                        above = uav[i, 4] - tz
                        kk = math.sqrt(d2) / above if above > 0.0 else -1.0
                        clear = los_clear_kernel(pos[i, j, 0], pos[i, j, 1], uav[i, 4], txj, tyj, tz,
                                                 boxes[vj], nbox[vj], kk)
                    if clear:
                        seen = True
                        acc += math.exp(-d2 * iw[i])
                js += wq * (-C * acc if seen else P)
            # J_AC at the end of step j and (sep_mid) at the chord midpoint of step j, whose
            # start is the end of step j - 1 or, for j = 0, the current position.
            for a in range(N):
                for b in range(a + 1, N):
                    ex = pos[a, j, 0] - pos[b, j, 0]
                    ey = pos[a, j, 1] - pos[b, j, 1]
                    ez = uav[a, 4] - uav[b, 4]
                    ez2 = ez * ez
                    jac += wj * pair_ac_kernel(ex * ex + ey * ey + ez2, kappa, pd[a, b], pf[a, b], pb[a, b], bar_w)
                    if sep_mid:
                        if j == 0:
                            sx = uav[a, 0] - uav[b, 0]
                            sy = uav[a, 1] - uav[b, 1]
                        else:
                            sx = pos[a, j - 1, 0] - pos[b, j - 1, 0]
                            sy = pos[a, j - 1, 1] - pos[b, j - 1, 1]
                        mx = 0.5 * (sx + ex)
                        my = 0.5 * (sy + ey)
                        jac += wj * pair_ac_kernel(mx * mx + my * my + ez2, kappa, pd[a, b], pf[a, b], pb[a, b],
                                                   bar_w)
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


_f8 = types.float64
#: Signature of :data:`horizon_cost_cfunc` (what a compiled optimizer is compiled against).
HORIZON_COST_SIGNATURE = types.void(
    _f8[:, ::1],  # X (n, N*L)
    _f8[::1],  # f (n,) out
    _f8[:, ::1],  # uav (N, 10 .. 16)
    _f8[:, ::1],  # target hypotheses (H * L_tot, 2)
    _f8[:, :, ::1],  # boxes (H * L_tot, B, 5)
    types.int64[::1],  # nbox (H * L_tot,)
    types.uint8[:, :, :, ::1],  # rasters (K, H * L_tot, G, G)
    _f8[:, ::1],  # raster origins (H * L_tot, 2)
    _f8[::1],  # consts
)


@cfunc(HORIZON_COST_SIGNATURE, cache=True)
def horizon_cost_cfunc(X, f, uav, tgt, boxes, nbox, rasters, rorigin, consts):  # type: ignore
    """f[r] = J(X[r]) (the weighted total of ``terms_kernel``)."""
    n = X.shape[0]
    out = np.empty((n, 5))
    terms_kernel(X, uav, tgt, boxes, nbox, rasters, rorigin, consts, out)
    for r in range(n):
        f[r] = out[r, 4]
