"""Compiled (numba) CRO engine: the sequential reaction loop in nopython mode.

Private to :mod:`gcs_planner.optimizers.cro.optimizer`. :func:`run_reactions` runs Lam & Li's main loop
one elementary reaction at a time, calls the problem's compiled cost kernel directly for the
one or two candidates of each reaction, and applies the same energy bookkeeping as
:mod:`gcs_planner.optimizers.cro.reactions` (same formulas, same order of floating-point
operations). It is *the same process as the Python engine with* ``max_batch=1`` *and
consumes the generator identically*: the same uniform and normal pools (blocks of
``POOL`` draws, refilled with the leftover kept in front: ``state.CroState.need``), the same direct draws for
decomposition, synthesis and the all-coordinates step, in the same order. So for one seed
the compiled engine and ``CRO(config=CROConfig(max_batch=1, engine="python"))`` return
bit-identical results (``tests/unit/gcs_planner/planning/test_cro_compiled.py``).

Kernel contract: ``kernel`` is a ``numba.cfunc`` with an explicit signature
``void(float64[:, ::1] X, float64[::1] f, *args)`` that writes the cost of row ``r`` of ``X``
into ``f[r]``; ``kargs`` is the tuple of its extra arguments. A cfunc is typed by its
signature (not by its identity), so this engine compiles once per kernel signature and
caches on disk (a jitted dispatcher argument would defeat ``cache=True``).

State lives in arrays owned by the caller (so a solve can be resumed after each chunk of
reactions, when the caller checks the wall clock, or after growing the container):

* ``X``, ``minX`` (cap, dim); ``pe``, ``ke``, ``mpe`` (cap,) float; ``nh``, ``mh`` (cap,) int;
* ``pool``, ``npool``: uniform / normal pools (capacity ``POOL + 16``);
* ``fs``: float scalars, indices ``F_*``; ``ist``: int scalars, indices ``I_*``;
* ``best_x`` (dim,); ``hist`` (k, 2) rows ``(nfev, best)`` after each reaction.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from uavworld.arrays import F64

I64 = NDArray[np.int64]  # the engine's int arrays (molecule hit counts, int scalars)

__all__ = ["POOL", "POOL_CAP", "run_reactions"]

POOL = 2048  # draws per pool refill (must equal state.POOL)
POOL_CAP = POOL + 16  # leftover kept on refill is < 4 draws

# float scalars
F_MOLE_COLL, F_ALPHA, F_BETA, F_KEL = 0, 1, 2, 3
F_C1, F_SIGMA_ALL, F_SIGMA_DEC, F_TARGET = 4, 5, 6, 7
F_BUFFER, F_BEST, F_ENERGY0, F_MAX_DRIFT, F_MIN_KE, F_MIN_BUFFER = 8, 9, 10, 11, 12, 13
N_F = 14
# int scalars
I_P, I_POS, I_PLEN, I_NPOS, I_NPLEN, I_NFEV, I_MAX_EVALS, I_MAX_REACT = 0, 1, 2, 3, 4, 5, 6, 7
I_PERTURB_ONE, I_REFLECT, I_DEC_GAUSS, I_NDEC, I_CHECK = 8, 9, 10, 11, 12
I_COUNTS = 13  # 4 entries: on-wall, decomposition, inter-molecular, synthesis
I_ACCEPTED = 17  # 4 entries
I_DEC_BUF_USED, I_N_REACT, I_POP_MIN, I_POP_MAX, I_NHIST, I_NCALL = 21, 22, 23, 24, 25, 26
N_I = 27

# status codes returned by run_reactions
DONE, CHUNK, CAPACITY, EXHAUSTED, TARGET, NONFINITE = 0, 1, 2, 3, 4, 5

_WALL, _DEC, _INTER, _SYN = 0, 1, 2, 3


@njit(cache=True)
def _bound(v: float, lo: float, hi: float, reflect: bool) -> float:
    """``base.reflect_clip`` on one value (and CRO's one-coordinate step rule: the same)."""
    if v > hi:
        v = 2.0 * hi - v if reflect else hi
    if v < lo:
        v = 2.0 * lo - v if reflect else lo
    if v > hi:
        v = hi
    return v


@njit(cache=True)
def _uniform(rng: np.random.Generator) -> float:
    """One ``rng.random()`` (every uniform of the engine goes through here: one compiled copy)."""
    return rng.random()


@njit(cache=True)
def _normal(rng: np.random.Generator) -> float:
    """One ``rng.standard_normal()``."""
    return rng.standard_normal()


@njit(cache=True)
def _argsort_into(key: F64, order: I64) -> None:
    """``order[:] = np.argsort(key)``, by insertion sort.

    The keys are distinct uniforms, so the order is unique and equal to numpy's.
    """
    n = key.shape[0]
    for a in range(n):
        order[a] = a
    for a in range(1, n):
        cur = order[a]
        kc = key[cur]
        b = a - 1
        while b >= 0 and key[order[b]] > kc:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = cur


@njit(cache=True)
def _refill(rng: np.random.Generator, pool: F64, pos: int, plen: int, normal: bool) -> int:
    """``CroState.need`` / ``need_normal``: refill a draw pool; its new length.

    Keeps ``pool[pos:plen]`` in front and appends ``POOL`` uniforms (or standard normals).
    """
    m = plen - pos
    for k in range(m):
        pool[k] = pool[pos + k]
    for k in range(POOL):  # scalar draws: the same stream as rng.random(POOL), less to compile
        pool[m + k] = _normal(rng) if normal else _uniform(rng)
    return m + POOL


@njit(cache=True)
def run_reactions(kernel: Any, kargs: tuple[Any, ...], rng: np.random.Generator, X: F64, minX: F64, pe: F64,
                  ke: F64, mpe: F64, nh: I64, mh: I64, pool: F64, npool: F64, lo: F64, hi: F64,
                  best_x: F64, hist: F64, fs: F64, ist: I64) -> int:
    """Run reactions until a stop; return the status code.

    Stops: the budget, the target, ``ist[I_MAX_REACT]`` reactions this call, a full container,
    or a reaction that does not fit the budget. See the module docstring for the arguments. On return every scalar is stored back in
    ``fs`` / ``ist`` and the caller may resume (after growing the arrays on ``CAPACITY``).
    """
    dim = X.shape[1]
    cap = X.shape[0]
    mole_coll, alpha, beta, kel = fs[F_MOLE_COLL], fs[F_ALPHA], fs[F_BETA], fs[F_KEL]
    c1, sigma_all, sigma_dec, target = fs[F_C1], fs[F_SIGMA_ALL], fs[F_SIGMA_DEC], fs[F_TARGET]
    buf, best_f, e0 = fs[F_BUFFER], fs[F_BEST], fs[F_ENERGY0]
    max_drift, min_ke, min_buf = fs[F_MAX_DRIFT], fs[F_MIN_KE], fs[F_MIN_BUFFER]
    P, pos, plen, npos, nplen = ist[I_P], ist[I_POS], ist[I_PLEN], ist[I_NPOS], ist[I_NPLEN]
    nfev, max_evals, max_react, ndec = ist[I_NFEV], ist[I_MAX_EVALS], ist[I_MAX_REACT], ist[I_NDEC]
    perturb_one, reflect = ist[I_PERTURB_ONE] != 0, ist[I_REFLECT] != 0
    dec_gauss, check = ist[I_DEC_GAUSS] != 0, ist[I_CHECK] != 0
    dec_buf_used, n_react, nhist = ist[I_DEC_BUF_USED], ist[I_N_REACT], ist[I_NHIST]
    pop_min, pop_max = ist[I_POP_MIN], ist[I_POP_MAX]
    Y1 = np.empty((1, dim))
    Y2 = np.empty((2, dim))
    f1 = np.empty(1)
    f2 = np.empty(2)
    rkey = np.empty((2, dim))
    zdec = np.empty((2, max(ndec, 1)))
    order = np.empty(dim, dtype=np.int64)
    done_here = 0
    status = DONE
    while True:
        if nfev >= max_evals:
            status = DONE
            break
        if best_f <= target:
            status = TARGET
            break
        if done_here >= max_react:
            status = CHUNK
            break
        if P >= cap:
            status = CAPACITY
            break
        room = max_evals - nfev
        j = -1
        # ---- choose the reaction and build its candidates (CRO._prepare / _prepare_single)
        if P == 1 and perturb_one:
            i = 0
            if nh[0] - mh[0] > alpha:
                if room < 2:
                    status = EXHAUSTED
                    break
                kind = _DEC
            else:
                kind = _WALL
                if pos + 1 > plen:
                    plen = _refill(rng, pool, pos, plen, False)
                    pos = 0
                if npos + 1 > nplen:
                    nplen = _refill(rng, npool, npos, nplen, True)
                    npos = 0
                c = int(pool[pos] * dim)
                pos += 1
                v = X[0, c] + c1 * npool[npos]
                npos += 1
                Y1[0, :] = X[0, :]
                Y1[0, c] = _bound(v, lo[c], hi[c], reflect)
        else:
            if pos + 3 > plen:
                plen = _refill(rng, pool, pos, plen, False)
                pos = 0
            b = pool[pos]
            u1 = pool[pos + 1]
            u2 = pool[pos + 2]
            pos += 3
            if P == 1 or b > mole_coll:
                i = int(u1 * P)
                if nh[i] - mh[i] > alpha:
                    kind = _DEC
                    need = 2
                else:
                    kind = _WALL
                    need = 1
            else:
                i = int(u1 * P)
                j = int(u2 * (P - 1))
                if j >= i:
                    j += 1
                if ke[i] <= beta and ke[j] <= beta:
                    kind = _SYN
                    need = 1
                else:
                    kind = _INTER
                    need = 2
            if need > room:
                status = EXHAUSTED
                break
            if kind == _WALL or kind == _INTER:
                n_src = 1 if kind == _WALL else 2
                Y = Y1 if n_src == 1 else Y2
                Y[0, :] = X[i, :]
                if n_src == 2:
                    Y[1, :] = X[j, :]
                if perturb_one:
                    if pos + n_src > plen:
                        plen = _refill(rng, pool, pos, plen, False)
                        pos = 0
                    if npos + n_src > nplen:
                        nplen = _refill(rng, npool, npos, nplen, True)
                        npos = 0
                    for k in range(n_src):
                        src = i if k == 0 else j
                        c = int(pool[pos + k] * dim)
                        v = X[src, c] + c1 * npool[npos + k]
                        Y[k, c] = _bound(v, lo[c], hi[c], reflect)
                    pos += n_src
                    npos += n_src
                else:  # rng.standard_normal((n_src, dim)), row-major
                    for k in range(n_src):
                        for d in range(dim):
                            v = Y[k, d] + sigma_all * _normal(rng)
                            Y[k, d] = _bound(v, lo[d], hi[d], reflect)
        if kind == _DEC:
            # half-total-change (operators.half_total_change) with CRO._decompose's draws:
            # rng.random((2, dim)) -> argsort per row -> first ndec coordinates, then
            # rng.standard_normal((2, ndec)) (or rng.random for "uniform"), all row-major.
            for k in range(2):
                for d in range(dim):
                    rkey[k, d] = _uniform(rng)
            for k in range(2):
                for m in range(ndec):
                    zdec[k, m] = _normal(rng) if dec_gauss else _uniform(rng)
            for k in range(2):
                _argsort_into(rkey[k], order)
                Y2[k, :] = X[i, :]
                for m in range(ndec):
                    c = order[m]
                    if dec_gauss:
                        Y2[k, c] = X[i, c] + sigma_dec * zdec[k, m]
                    else:
                        Y2[k, c] = lo[c] + (hi[c] - lo[c]) * zdec[k, m]
                for d in range(dim):
                    Y2[k, d] = _bound(Y2[k, d], lo[d], hi[d], reflect)
        elif kind == _SYN:
            # uniform crossover (operators.uniform_crossover) with CRO._synthesise's draws
            for d in range(dim):  # rng.random(dim) < 0.5
                v = X[i, d] if _uniform(rng) < 0.5 else X[j, d]
                Y1[0, d] = _bound(v, lo[d], hi[d], reflect)
        # ---- evaluate (the compiled cost, no Python) and the base class's bookkeeping
        two = kind == _DEC or kind == _INTER
        if two:
            kernel(Y2, f2, *kargs)
            p1 = f2[0]
            p2 = f2[1]
            if not (p1 - p1 == 0.0 and p2 - p2 == 0.0):
                status = NONFINITE
                break
            nfev += 2
            if p2 < p1:
                if p2 < best_f:
                    best_f = p2
                    best_x[:] = Y2[1, :]
            elif p1 < best_f:
                best_f = p1
                best_x[:] = Y2[0, :]
        else:
            kernel(Y1, f1, *kargs)
            p1 = f1[0]
            p2 = 0.0
            if not (p1 - p1 == 0.0):
                status = NONFINITE
                break
            nfev += 1
            if p1 < best_f:
                best_f = p1
                best_x[:] = Y1[0, :]
        hist[nhist, 0] = nfev
        hist[nhist, 1] = best_f
        nhist += 1
        # ---- the reaction's energy bookkeeping (CRO._react; the formulas of reactions.py)
        if pos + 4 > plen:
            plen = _refill(rng, pool, pos, plen, False)
            pos = 0
        ok = False
        if kind == _WALL:
            q = kel + (1.0 - kel) * pool[pos]
            pos += 1
            nh[i] += 1
            surplus = pe[i] + ke[i] - p1
            if surplus >= 0.0:
                ok = True
                ke_new = surplus * q
                buf = buf + (surplus - ke_new)
                pe[i] = p1
                ke[i] = ke_new
                X[i, :] = Y1[0, :]
                if p1 < mpe[i]:
                    mpe[i] = p1
                    mh[i] = nh[i]
                    minX[i, :] = Y1[0, :]
        elif kind == _INTER:
            d4 = pool[pos]
            pos += 1
            nh[i] += 1
            nh[j] += 1
            e_inter = pe[i] + ke[i] + pe[j] + ke[j] - p1 - p2
            if e_inter >= 0.0:
                ok = True
                k1 = e_inter * d4
                pe[i] = p1
                ke[i] = k1
                pe[j] = p2
                ke[j] = e_inter - k1
                X[i, :] = Y2[0, :]
                X[j, :] = Y2[1, :]
                if p1 < mpe[i]:
                    mpe[i] = p1
                    mh[i] = nh[i]
                    minX[i, :] = Y2[0, :]
                if p2 < mpe[j]:
                    mpe[j] = p2
                    mh[j] = nh[j]
                    minX[j, :] = Y2[1, :]
        elif kind == _DEC:
            d1 = pool[pos]
            d2 = pool[pos + 1]
            d3 = pool[pos + 2]
            pos += 3
            e_dec = pe[i] + ke[i] - p1 - p2
            new_buf = buf
            used = False
            ok = True
            if e_dec < 0.0:
                share = d1 * d2 * buf
                e_dec = e_dec + share
                if e_dec < 0.0:
                    ok = False
                else:
                    new_buf = buf - share
                    used = True
            if not ok:
                nh[i] += 1
            else:
                if used:
                    dec_buf_used += 1
                ke1 = e_dec * d3
                n = P
                X[i, :] = Y2[0, :]
                minX[i, :] = Y2[0, :]
                X[n, :] = Y2[1, :]
                minX[n, :] = Y2[1, :]
                pe[i] = p1
                ke[i] = ke1
                nh[i] = 0
                mh[i] = 0
                mpe[i] = p1
                pe[n] = p2
                ke[n] = e_dec - ke1
                nh[n] = 0
                mh[n] = 0
                mpe[n] = p2
                P += 1
                buf = new_buf
        else:  # synthesis
            e_syn = pe[i] + ke[i] + pe[j] + ke[j] - p1
            if e_syn >= 0.0:
                ok = True
                X[i, :] = Y1[0, :]
                minX[i, :] = Y1[0, :]
                pe[i] = p1
                ke[i] = e_syn
                nh[i] = 0
                mh[i] = 0
                mpe[i] = p1
                last = P - 1
                if j != last:  # remove j by moving the last molecule into its slot
                    X[j, :] = X[last, :]
                    minX[j, :] = minX[last, :]
                    pe[j] = pe[last]
                    ke[j] = ke[last]
                    nh[j] = nh[last]
                    mh[j] = mh[last]
                    mpe[j] = mpe[last]
                P -= 1
            else:
                nh[i] += 1
                nh[j] += 1
        if kind == _DEC or kind == _SYN:
            if P < pop_min:
                pop_min = P
            if P > pop_max:
                pop_max = P
        ist[I_COUNTS + kind] += 1
        if ok:
            ist[I_ACCEPTED + kind] += 1
        n_react += 1
        done_here += 1
        if check:
            e = buf
            for m in range(P):
                e += pe[m] + ke[m]
                if ke[m] < min_ke:
                    min_ke = ke[m]
            drift = abs(e - e0) / max(1.0, abs(e0))
            if drift > max_drift:
                max_drift = drift
            if buf < min_buf:
                min_buf = buf
    fs[F_BUFFER], fs[F_BEST], fs[F_MAX_DRIFT], fs[F_MIN_KE], fs[F_MIN_BUFFER] = buf, best_f, max_drift, min_ke, min_buf
    ist[I_P], ist[I_POS], ist[I_PLEN], ist[I_NPOS], ist[I_NPLEN], ist[I_NFEV] = P, pos, plen, npos, nplen, nfev
    ist[I_DEC_BUF_USED], ist[I_N_REACT], ist[I_NHIST] = dec_buf_used, n_react, nhist
    ist[I_POP_MIN], ist[I_POP_MAX] = pop_min, pop_max
    ist[I_NCALL] += 1
    return status
