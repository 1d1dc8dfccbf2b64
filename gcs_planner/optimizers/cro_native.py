"""Drive CRO's compiled engine (:mod:`gcs_planner.optimizers.cro_engine`) from a :class:`CRO`.

Private to :mod:`gcs_planner.optimizers.cro` (``CRO.solve_native`` calls :func:`solve_compiled`).
The initial population is asked and told through the ordinary ask/tell path (one cost
call); then the engine runs the reactions in nopython mode, calling ``problem.kernel``
directly, in chunks of at most :data:`CHUNK_REACTIONS` reactions when a wall-clock guard is
set (numba code cannot read the clock, so the guard is checked between chunks: a solve can
overrun ``max_time_s`` by one chunk). When the engine stops, its state is copied back into
the CRO (population, buffer, pools, counters, best, history) and, as the Python engine
does after every tell, the next reaction is prepared; so ``result()``, ``population()``,
``energy()`` and even further ask/tell calls behave exactly as after a Python solve with
``max_batch=1``.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from gcs_planner.optimizers import cro_engine as eng

if TYPE_CHECKING:
    from gcs_planner.optimizers.cro import CRO

__all__ = ["CHUNK_REACTIONS", "solve_compiled"]

logger = logging.getLogger(__name__)

#: Reactions per engine call when a wall-clock guard is set: about 1.5 ms at N=3, L=5 and
#: 6 ms at N=10, L=10 (the guard's worst overrun); an engine call costs ~50 us (numba
#: unboxes the Generator), so a 5000-evaluation decision makes about 8 calls.
CHUNK_REACTIONS = 512


def _grow(a: np.ndarray, cap: int) -> np.ndarray:
    out = np.empty((cap,) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


def solve_compiled(opt: "CRO", *, check_energy: bool = False) -> None:
    """Run ``opt`` (fresh, not yet asked) to a stop with the compiled engine.

    Args:
        opt: the CRO; ``opt.problem.kernel`` must be set.
        check_energy: also track, after every reaction, the relative drift of
            ``sum(PE + KE) + buffer``, the smallest KE and the smallest buffer (reported in
            ``info["engine_check"]``); O(population) per reaction, for tests.

    Raises:
        ValueError: the kernel returned a NaN or infinite cost (as ``tell`` would).
    """
    problem = opt.problem
    assert problem.kernel is not None
    kernel, kargs = problem.kernel
    cfg = opt.config
    # Initial population: one ordinary ask/tell (the Python engine's own code), without
    # preparing the first reaction (the engine does that).
    X0 = opt.ask()
    opt._defer_prepare = True
    try:
        opt.tell(X0, problem.fun(X0))
    finally:
        opt._defer_prepare = False
    P = opt.size
    cap = opt._X.shape[0]
    X = opt._X
    minX = opt._minX
    pe = np.empty(cap)
    ke = np.empty(cap)
    mpe = np.empty(cap)
    nh = np.zeros(cap, dtype=np.int64)
    mh = np.zeros(cap, dtype=np.int64)
    pe[:P] = opt._pe
    ke[:P] = opt._ke
    mpe[:P] = opt._mpe
    nh[:P] = opt._nh
    mh[:P] = opt._mh
    pool = np.empty(eng.POOL_CAP)
    npool = np.empty(eng.POOL_CAP)
    up, un = opt._pool[opt._pos :], opt._npool[opt._npos :]
    pool[: len(up)] = up
    npool[: len(un)] = un
    lo = np.array(problem.lower, dtype=np.float64)  # writable copies: one numba signature
    hi = np.array(problem.upper, dtype=np.float64)
    best_x = np.array(opt._best_x, dtype=np.float64)
    hist = np.empty((max(1, opt.remaining_evals), 2))
    fs = np.zeros(eng.N_F)
    fs[eng.F_MOLE_COLL] = cfg.mole_coll
    fs[eng.F_ALPHA] = cfg.alpha
    fs[eng.F_BETA] = opt._beta  # beta * energy_unit
    fs[eng.F_KEL] = cfg.ke_loss_rate
    fs[eng.F_C1] = cfg.c1
    fs[eng.F_SIGMA_ALL] = opt._sigma_all
    fs[eng.F_SIGMA_DEC] = cfg.sigma_dec
    fs[eng.F_TARGET] = -math.inf if opt.budget.target is None else float(opt.budget.target)
    fs[eng.F_BUFFER] = opt._buffer
    fs[eng.F_BEST] = opt._best_f
    fs[eng.F_ENERGY0] = opt._energy0
    fs[eng.F_MIN_KE] = math.inf
    fs[eng.F_MIN_BUFFER] = opt._buffer
    ist = np.zeros(eng.N_I, dtype=np.int64)
    ist[eng.I_P] = P
    ist[eng.I_PLEN] = len(up)
    ist[eng.I_NPLEN] = len(un)
    ist[eng.I_NFEV] = opt.nfev
    ist[eng.I_MAX_EVALS] = opt.budget.max_evals
    guard = opt.budget.max_time_s
    ist[eng.I_MAX_REACT] = CHUNK_REACTIONS if guard is not None else opt.budget.max_evals + 1
    ist[eng.I_PERTURB_ONE] = 1 if cfg.perturb == "one" else 0
    ist[eng.I_REFLECT] = 1 if cfg.bounds == "reflect" else 0
    ist[eng.I_DEC_GAUSS] = 1 if cfg.decomp_mode == "gaussian" else 0
    ist[eng.I_NDEC] = opt._ndec
    ist[eng.I_CHECK] = 1 if check_energy else 0
    ist[eng.I_POP_MIN] = opt._pop_min
    ist[eng.I_POP_MAX] = opt._pop_max
    rng = opt.rng
    while True:
        status = eng.run_reactions(kernel, kargs, rng, X, minX, pe, ke, mpe, nh, mh, pool, npool,
                                   lo, hi, best_x, hist, fs, ist)
        if status == eng.CAPACITY:
            cap = 2 * cap
            X, minX = _grow(X, cap), _grow(minX, cap)
            pe, ke, mpe, nh, mh = (_grow(a, cap) for a in (pe, ke, mpe, nh, mh))
            continue
        if status == eng.CHUNK:
            if guard is not None and time.perf_counter() - opt._t0 >= guard:
                break
            continue
        break
    # --- copy the engine's state back (as if the Python engine had run with max_batch=1)
    P = int(ist[eng.I_P])
    opt._X, opt._minX = X, minX
    opt._pe = pe[:P].tolist()
    opt._ke = ke[:P].tolist()
    opt._mpe = mpe[:P].tolist()
    opt._nh = nh[:P].tolist()
    opt._mh = mh[:P].tolist()
    opt._buffer = float(fs[eng.F_BUFFER])
    opt._pool, opt._pos = pool[: ist[eng.I_PLEN]].tolist(), int(ist[eng.I_POS])
    opt._npool, opt._npos = npool[: ist[eng.I_NPLEN]].tolist(), int(ist[eng.I_NPOS])
    n_new = int(ist[eng.I_N_REACT])
    for k in range(4):
        opt._counts[k] = int(ist[eng.I_COUNTS + k])
        opt._accepted[k] = int(ist[eng.I_ACCEPTED + k])
    opt._dec_buffer_used = int(ist[eng.I_DEC_BUF_USED])
    opt._n_reactions += n_new
    opt._n_batches += n_new
    opt._pop_min, opt._pop_max = int(ist[eng.I_POP_MIN]), int(ist[eng.I_POP_MAX])
    opt.nfev = int(ist[eng.I_NFEV])
    opt.n_tell += n_new
    nhist = int(ist[eng.I_NHIST])
    opt._append_history_block(hist[:nhist].copy())  # an array, not thousands of tuples (GC)
    if float(fs[eng.F_BEST]) < opt._best_f:
        opt._best_f = float(fs[eng.F_BEST])
        opt._best_x = best_x.copy()
    opt._max_batch = 1  # any further ask/tell continues the same sequential process
    opt._native = {
        "engine": "compiled",
        "engine_calls": int(ist[eng.I_NCALL]),
        "engine_check": {
            "energy_max_rel_drift": float(fs[eng.F_MAX_DRIFT]),
            "ke_min": float(fs[eng.F_MIN_KE]),
            "buffer_min": float(fs[eng.F_MIN_BUFFER]),
        } if check_energy else None,
    }
    if status == eng.NONFINITE:
        raise ValueError("tell: costs must be finite (got NaN or inf) [compiled kernel]")
    if status == eng.EXHAUSTED:
        opt._exhausted = True
    elif opt.remaining_evals > 0:
        opt._prepare()  # what the Python engine does at the end of every tell
