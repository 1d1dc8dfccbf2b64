"""Drive CRO's compiled engine (:mod:`gcs_planner.optimizers.cro.engine`) on a :class:`CroState`.

Private to :mod:`gcs_planner.optimizers.cro.optimizer` (``CRO.solve_native`` calls :func:`run_compiled`
after the initial population has been told through the ordinary ask/tell path). The driver
loads the state (container, buffer, draw pools, counters) into the engine's arrays, runs the
reactions in nopython mode, calling ``problem.kernel`` directly, in chunks of at most
:data:`CHUNK_REACTIONS` reactions when a wall-clock deadline is set (numba code cannot read the
clock, so the deadline is checked between chunks: a solve can overrun ``max_time_s`` by one
chunk), and stores the engine's state back into the same :class:`CroState`, exactly as the
Python engine would have left it after the same reactions with ``max_batch=1``. What belongs
to the optimizer rather than to CRO's state (evaluation count, best point, history) comes back
in a :class:`CompiledRun` for the caller to apply; this module never touches the optimizer.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.optimizers.cro import engine as eng
from gcs_planner.optimizers.cro.state import POOL, CroState
from uavworld.arrays import F64

__all__ = ["CHUNK_REACTIONS", "CompiledRun", "run_compiled"]

logger = logging.getLogger(__name__)

#: Reactions per engine call when a wall-clock guard is set: a chunk is the guard's worst
#: overrun, and each engine call has a fixed cost (numba unboxes the Generator), so a chunk is
#: a few milliseconds of reactions (timings: docs/results/design-notes.md).
CHUNK_REACTIONS = 512

assert POOL == eng.POOL, "the two engines must refill their draw pools in the same blocks"


@dataclass(frozen=True)
class CompiledRun:
    """What a compiled run hands back besides the updated :class:`CroState`.

    Attributes:
        nfev: evaluations done in total (the caller's count before, plus this run's).
        n_reactions: reactions done by this run (one evaluation round each).
        history: (k, 2) rows ``(nfev, best cost so far)``, one per reaction.
        best_f, best_x: the best cost evaluated (this run or before) and its point.
        nonfinite: the kernel returned NaN or inf (the run stopped there).
        info: engine diagnostics for ``OptimizeResult.info``.
    """

    nfev: int
    n_reactions: int
    history: F64
    best_f: float
    best_x: F64
    nonfinite: bool
    info: dict[str, Any]


def _grow(a: np.ndarray, cap: int) -> np.ndarray:
    out = np.empty((cap,) + a.shape[1:], dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


def run_compiled(state: CroState, kernel: tuple[Any, tuple[Any, ...]], lower: F64, upper: F64, *,
                 nfev: int, max_evals: int, target: float | None, best_f: float, best_x: F64,
                 deadline: float | None = None, check_energy: bool = False) -> CompiledRun:
    """Run reactions on ``state`` (started) with the compiled engine until a stop.

    Args:
        state: the solve's state after the initial population; updated in place.
        kernel: ``Problem.kernel``, the compiled cost ``(cfunc, args)``.
        lower: (dim,) lower bounds.
        upper: (dim,) upper bounds.
        nfev: evaluations done so far.
        max_evals: the evaluation budget.
        target: stop once the best cost is at or below it (None: no target).
        best_f: the best cost evaluated so far.
        best_x: (dim,) its point.
        deadline: ``time.perf_counter()`` value after which no further chunk is started.
        check_energy: also track, after every reaction, the relative drift of
            ``sum(PE + KE) + buffer``, the smallest KE and the smallest buffer (reported in
            ``info["engine_check"]``); O(population) per reaction, for tests.
    """
    cfunc, kargs = kernel
    prm = state.params
    P = state.size
    cap = state.X.shape[0]
    X, minX = state.X, state.minX
    pe, ke, mpe = np.empty(cap), np.empty(cap), np.empty(cap)
    nh, mh = np.zeros(cap, dtype=np.int64), np.zeros(cap, dtype=np.int64)
    pe[:P], ke[:P], mpe[:P] = state.pe, state.ke, state.mpe
    nh[:P], mh[:P] = state.nh, state.mh
    pool, npool = np.empty(eng.POOL_CAP), np.empty(eng.POOL_CAP)
    up, un = state.pool[state.pos :], state.npool[state.npos :]
    pool[: len(up)] = up
    npool[: len(un)] = un
    lo = np.array(lower, dtype=np.float64)  # writable copies: one numba signature
    hi = np.array(upper, dtype=np.float64)
    bx = np.array(best_x, dtype=np.float64)
    hist = np.empty((max(1, max_evals - nfev), 2))
    fs = np.zeros(eng.N_F)
    fs[eng.F_MOLE_COLL] = prm.mole_coll
    fs[eng.F_ALPHA] = prm.alpha
    fs[eng.F_BETA] = prm.beta  # beta * energy_unit
    fs[eng.F_KEL] = prm.ke_loss_rate
    fs[eng.F_C1] = prm.c1
    fs[eng.F_SIGMA_ALL] = prm.sigma_all
    fs[eng.F_SIGMA_DEC] = prm.sigma_dec
    fs[eng.F_TARGET] = -math.inf if target is None else float(target)
    fs[eng.F_BUFFER] = state.buffer
    fs[eng.F_BEST] = best_f
    fs[eng.F_ENERGY0] = state.energy0
    fs[eng.F_MIN_KE] = math.inf
    fs[eng.F_MIN_BUFFER] = state.buffer
    ist = np.zeros(eng.N_I, dtype=np.int64)
    ist[eng.I_P] = P
    ist[eng.I_PLEN] = len(up)
    ist[eng.I_NPLEN] = len(un)
    ist[eng.I_NFEV] = nfev
    ist[eng.I_MAX_EVALS] = max_evals
    ist[eng.I_MAX_REACT] = CHUNK_REACTIONS if deadline is not None else max_evals + 1
    ist[eng.I_PERTURB_ONE] = 1 if prm.perturb_one else 0
    ist[eng.I_REFLECT] = 1 if prm.reflect else 0
    ist[eng.I_DEC_GAUSS] = 1 if prm.dec_gauss else 0
    ist[eng.I_NDEC] = prm.ndec
    ist[eng.I_CHECK] = 1 if check_energy else 0
    ist[eng.I_POP_MIN] = state.pop_min
    ist[eng.I_POP_MAX] = state.pop_max
    while True:
        status = eng.run_reactions(cfunc, kargs, state.rng, X, minX, pe, ke, mpe, nh, mh, pool, npool,
                                   lo, hi, bx, hist, fs, ist)
        if status == eng.CAPACITY:
            cap = 2 * cap
            X, minX = _grow(X, cap), _grow(minX, cap)
            pe, ke, mpe, nh, mh = (_grow(a, cap) for a in (pe, ke, mpe, nh, mh))
            continue
        if status == eng.CHUNK:
            if deadline is not None and time.perf_counter() >= deadline:
                break
            continue
        break
    # --- store the engine's state back (as the Python engine leaves it with max_batch=1)
    P = int(ist[eng.I_P])
    state.X, state.minX = X, minX
    state.pe = pe[:P].tolist()
    state.ke = ke[:P].tolist()
    state.mpe = mpe[:P].tolist()
    state.nh = nh[:P].tolist()
    state.mh = mh[:P].tolist()
    state.buffer = float(fs[eng.F_BUFFER])
    state.pool, state.pos = pool[: ist[eng.I_PLEN]].tolist(), int(ist[eng.I_POS])
    state.npool, state.npos = npool[: ist[eng.I_NPLEN]].tolist(), int(ist[eng.I_NPOS])
    n_new = int(ist[eng.I_N_REACT])
    for k in range(4):
        state.counts[k] = int(ist[eng.I_COUNTS + k])
        state.accepted[k] = int(ist[eng.I_ACCEPTED + k])
    state.dec_buffer_used = int(ist[eng.I_DEC_BUF_USED])
    state.n_reactions += n_new
    state.n_batches += n_new
    state.pop_min, state.pop_max = int(ist[eng.I_POP_MIN]), int(ist[eng.I_POP_MAX])
    if status == eng.EXHAUSTED:
        state.exhausted = True
    improved = float(fs[eng.F_BEST]) < best_f
    info = {
        "engine": "compiled",
        "engine_calls": int(ist[eng.I_NCALL]),
        "engine_check": {
            "energy_max_rel_drift": float(fs[eng.F_MAX_DRIFT]),
            "ke_min": float(fs[eng.F_MIN_KE]),
            "buffer_min": float(fs[eng.F_MIN_BUFFER]),
        } if check_energy else None,
    }
    return CompiledRun(
        nfev=int(ist[eng.I_NFEV]), n_reactions=n_new,
        history=hist[: int(ist[eng.I_NHIST])].copy(),  # an array, not thousands of tuples (GC)
        best_f=float(fs[eng.F_BEST]) if improved else best_f,
        best_x=bx.copy() if improved else np.array(best_x, dtype=np.float64),
        nonfinite=status == eng.NONFINITE, info=info,
    )
