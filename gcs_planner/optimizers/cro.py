"""Chemical Reaction Optimization (Lam & Li, IEEE TEVC 2010), real-coded, ask/tell.

The planner's main optimizer. The container holds molecules with ``PE`` (cost), ``KE``,
``NumHit``, ``MinStruct``, ``MinPE``, ``MinHit`` and a central ``buffer``. Each elementary
reaction is chosen as in Lam & Li's main loop (``../shared/reference/algorithms.md`` 1.3):
with probability ``1 - MoleColl`` (or when one molecule is left) a uni-molecular reaction
on a random molecule (decomposition if ``NumHit - MinHit > alpha``, else on-wall), otherwise
an inter-molecular one on two distinct random molecules (synthesis if both ``KE <= beta``,
else inter-molecular ineffective collision). The energy bookkeeping is in
:mod:`gcs_planner.optimizers.cro_reactions`.

Batching (exact). Evaluation is vectorised, so one ``ask()`` returns the candidates of a
*batch* of consecutive reactions: reactions are drawn one by one, exactly as the
sequential loop draws them, and the batch closes before the first reaction that touches a
molecule already in the batch, and after any decomposition or synthesis (they change the
population, which later draws depend on) or ``max_batch`` reactions. Within a batch the
molecules are disjoint, so each candidate depends only on its molecule's current structure;
``tell()`` then applies the acceptance tests one reaction at a time, in draw order, with
the buffer carried through. The result is the same stochastic process as one reaction per
evaluation round (same distribution, the same invariants after every reaction); only the
order in which the generator's numbers are consumed differs. ``max_batch=1`` gives one
reaction per ``ask()``.

Compiled engine. When the problem carries a compiled cost (``Problem.kernel``, a numba
cfunc; the planner's horizon cost does), :meth:`CRO.solve_native` (called by
:func:`~gcs_planner.optimizers.registry.minimize`) runs the whole reaction loop in numba
nopython code (:mod:`gcs_planner.optimizers.cro_engine`, driven by
:mod:`gcs_planner.optimizers.cro_native`): one reaction at a time, the cost kernel called
directly for its one or two candidates, with the draws consumed exactly as this class does
with ``max_batch=1``, so the two engines give bit-identical results for one seed
(``tests/unit/test_cro_compiled.py``). It removes the ~7 us of Python bookkeeping and the
~5 us cost-call overhead per reaction (urban1, N=3, L=5, 5000 evaluations: 48 -> 13 ms CPU
median per decision, measured with ``python -m tools.bench_planner``). The wall-clock guard
is checked every ``cro_native.CHUNK_REACTIONS`` reactions; a reaction hook or
``CROConfig(engine="python")`` selects this Python engine (the reference).

Operators (RCCRO, Lam, Li & Yu 2012; algorithms.md 1.6) and the documented reading of
Table 1's unexplained ``c1``, ``c2`` [ours]:

* neighbourhood ``N(w)`` (on-wall and each molecule of an inter-molecular collision): a
  Gaussian step of standard deviation ``c1`` (0.15 rad) on *one* random coordinate
  (``perturb="one"``, RCCRO), or on every coordinate with ``c1 / sqrt(dim)`` (``"all"``,
  same expected squared step length);
* decomposition: each child is a copy of ``w`` with ``ceil(dim / 2)`` random coordinates
  (independently per child) given a Gaussian step of ``c2 * c1`` (0.375 rad)
  (``decomp_mode="gaussian"``), or new uniform values in the bounds (``"uniform"``,
  the tutorial's half-total-change);
* synthesis: uniform crossover ("probabilistic select"), each coordinate from either
  parent with probability 1/2;
* bounds: reflect at the violated bound then clip (``bounds="reflect"``) or clip only.

Energy scale (measured on a shifted sphere and Rastrigin scaled by 1..1e4, and on urban1
planner decisions): CRO is *not* invariant to scaling or
shifting the cost. KE, InitialKE and beta are in cost units, and a synthesis hands the
merged molecule ``PE1 + PE2 - PE'`` (about one parent's PE) as kinetic energy, so a large
positive cost level keeps molecules random-walking while a negative one makes syntheses
fail. With Table 1 and 5000 evaluations CRO works well when the spread of the cost over
random points is well below InitialKE (it first random-walks, loses KE to the buffer,
then syntheses shrink the population and the survivors search locally); at spreads of
O(10^2-10^3) it is barely better than random search. ``initial_ke`` and ``pop_size`` are
the knobs that matter (ablations).

Energy unit [ours] (``CROConfig.energy_unit`` = u): Table 1's energies are read in units of u
cost units (InitialKE, beta and the initial buffer multiplied by u), exactly CRO on the cost
divided by u (every reaction is homogeneous of degree one in energy; bit-exact for a power of
two, ``tests/unit/test_cro.py``). The generic default is u = 1; the planner uses u = 100
(``gcs_planner.planner.CRO_ENERGY_UNIT``: one energy unit = the penalty of one unseen step).
Ablation on the planner's own decisions (``python -m tools.ablation_cro --scenario
urban1,urban2 --seeds 0-2 --at 10,25,40,55,70,85 --reps 3``: 36 decisions x 3 reps, 5000
evaluations, same problem and initial population for every variant; gap 0 = best of all
methods, 1 = random search; share of decisions where the variant ends below GA):

=====================  ==========  ============  =========  ==========
variant                gap mean    gap median    rank       < GA
=====================  ==========  ============  =========  ==========
CRO Table 1, u = 1     0.63        0.69          11.6/19    10 %
u = 10                 0.36        0.17          7.7
u = 100 (planner)      0.25        0.06          5.8        65 %
u = 1000               0.26        0.06          5.8        64 %
InitialKE 2 / 20       0.46/0.58   0.39/0.66
no synthesis (beta<0)  0.88        0.96
alpha 50               0.76        0.89
perturb "all"          0.79        0.97
c1 0.05 / 0.3          0.70/0.73   0.86/0.91
c2 1 / 5               0.63        0.69          (decomposition never fires: NumHit - MinHit <= 500)
no warm-start row      1.08        0.92
GA / PSO / CMA-ES      0.23/0.09/0.06  0.11/0.002/0.000
=====================  ==========  ============  =========  ==========

With u = 1 the cost levels are O(-200..+700) and the spread that matters near the optimum
is O(10) (random search ends a median 12 cost units above the best): InitialKE = 200 keeps
every molecule random-walking, and the synthesised molecule's KE ``PE1 + PE2 - PE'`` is
about one (negative) parent PE, so 82 % of the syntheses fail (~360 wasted evaluations per
solve) and ~23 molecules are still left at the end. With u = 100 syntheses succeed (99 per
solve), the population collapses to one molecule after ~1000-2500 evaluations and it then searches
locally from the best structures; the warm start matters (dropping it: gap 0.37). What is
left: CRO's best cost is still flat over the first ~1000 evaluations (the random-walk phase
InitialKE >> cost spread implies) and it ends behind PSO and CMA-ES (below PSO at 18 %,
below CMA-ES at 7 % of the decisions); c1 = 0.05/0.3, perturb "all" and alpha = 50 at
u = 100 do not close that gap (mean gap 0.28/0.31, 0.45, 0.37).

The table above re-solves decisions of closed loops flown with u = 1. On decisions of loops
flown with u = 100 (better plans, so a better warm-start row) the ranking holds but CRO falls
further behind: seeds 0-2, mean/median gap u = 1 0.83/1.00 (it ends exactly at the
initial population's best in 63 % of the decisions, u = 100 in 31 %), u = 10 0.61/0.71,
u = 100 0.48/0.35 (below GA in 33 %), u = 1000 0.48/0.35, GA 0.15/0.09, PSO 0.05/0.006,
CMA-ES 0.05/0.000; seeds 3-5: u = 1 0.81, u = 100 0.41/0.22, GA 0.19/0.09. The cost's level
matters too, not only its scale: CRO on (J - 1000)/100 (levels about -10 energy units)
fails its syntheses again (gap 0.87), on (J + 1000)/100 it matches u = 100 (0.48). Why CRO
loses: with InitialKE well above the cost differences that matter, every molecule (the
warm-start one included) random-walks away from its start, and the best cost only moves
once the KE has drained to the buffer and syntheses have merged the population (median
gap at 2500 evaluations still 1.0 for every variant on these decisions), whereas GA
(elitism), PSO (global best) and CMA-ES (started at the best row) exploit the initial best
at once. Closed loop (10 seeds x 100 s, ``tools.experiment --variant cro-u1=cro:energy_unit=1``):
mean visibility urban1 99.7 s (u = 100) vs 99.1 s (u = 1), urban2 99.8 vs 97.0 s.

Departures from the text: the seed says KE is "initialized randomly" but Table 1 gives
``InitialKE = 200``; every molecule starts with ``InitialKE`` as in Lam & Li. The global best
is the best of every evaluated candidate (accepted or not), tracked by the base class.
When only one evaluation is left and the next reaction needs two, the solve stops with
``max_evals`` and ``info["unused_evals"] = 1``.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Callable, Mapping

import numpy as np

from gcs_planner.optimizers.base import F64, Optimizer, StopReason, initial_population, reflect_clip
from gcs_planner.optimizers.cro_config import CROConfig
from gcs_planner.optimizers.cro_operators import half_total_change, uniform_crossover
from gcs_planner.optimizers.cro_reactions import (
    decomposition,
    inter_ineffective,
    on_wall_ineffective,
    synthesis,
)

__all__ = ["CRO", "CROConfig", "REACTIONS", "ReactionHook", "half_total_change", "uniform_crossover"]

logger = logging.getLogger(__name__)

# Reaction kinds (small ints in the hot loop; names in info and the hook).
_WALL, _DEC, _INTER, _SYN = 0, 1, 2, 3
REACTIONS = ("on_wall", "decomposition", "inter_molecular", "synthesis")

ReactionHook = Callable[["CRO", str, bool], None]
"""Called after every reaction as ``hook(cro, reaction_name, accepted)`` (debug/tests)."""

_POOL = 2048  # uniforms drawn per refill of the scalar draw pool


def _bound(v: float, lo: float, hi: float, reflect: bool) -> float:
    """``base.reflect_clip`` on one Python float (the compiled engine's ``_bound`` twin)."""
    if v > hi:
        v = 2.0 * hi - v if reflect else hi
    if v < lo:
        v = 2.0 * lo - v if reflect else lo
    if v > hi:
        v = hi
    return v


class CRO(Optimizer):
    """Chemical Reaction Optimization with exact energy bookkeeping (see module docstring).

    Attributes:
        reaction_hook: optional :data:`ReactionHook` called after every reaction (the
            energy invariant test uses it); None in production (one ``if`` per reaction).
    """

    name = "cro"
    config_type = CROConfig
    config: CROConfig

    def __init__(self, *args: Any, reaction_hook: ReactionHook | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.reaction_hook = reaction_hook
        dim = self.problem.dim
        cap = max(2 * self.config.pop_size, 8)
        self._X = np.empty((cap, dim))  # structures w
        self._minX = np.empty((cap, dim))  # MinStruct
        # Per-molecule scalars as Python lists: fast scalar access in the reaction loop.
        self._pe: list[float] = []
        self._ke: list[float] = []
        self._nh: list[int] = []
        self._mh: list[int] = []
        self._mpe: list[float] = []
        self._buffer = float(self.config.initial_buffer) * self.config.energy_unit
        self._energy0 = math.nan
        self._started = False
        self._pool: list[float] = []
        self._pos = 0
        self._npool: list[float] = []
        self._npos = 0
        self._step_c: list[int] = []
        self._step_v: list[float] = []
        self._lo = self.problem.lower.tolist()
        self._hi = self.problem.upper.tolist()
        self._carry: tuple[float, float, float] | None = None
        self._batch: list[tuple[int, int, int, int]] = []  # (kind, i, j, first row)
        self._batch_X: F64 | None = None
        self._exhausted = False
        self._n_reactions = 0
        self._n_batches = 0
        self._counts = [0, 0, 0, 0]
        self._accepted = [0, 0, 0, 0]
        self._dec_buffer_used = 0
        self._pop_min = self._pop_max = 0
        self._reflect = self.config.bounds == "reflect"
        self._perturb_one = self.config.perturb == "one"
        self._mole_coll = float(self.config.mole_coll)
        self._alpha = float(self.config.alpha)
        self._beta = float(self.config.beta) * self.config.energy_unit
        self._max_batch = int(self.config.max_batch)
        self._sigma_all = self.config.c1 / math.sqrt(dim)
        self._ndec = (dim + 1) // 2
        self._defer_prepare = False  # set by the compiled driver around the initial tell
        self._native: dict[str, Any] = {"engine": "python"}
        self.check_energy = False  # compiled engine: track the energy invariant (tests)
        if self.config.engine == "compiled" and self.problem.kernel is None:
            raise ValueError("CROConfig(engine='compiled') needs a Problem with a compiled kernel")

    # --- state inspection (tests, logs) ----------------------------------------------
    @property
    def size(self) -> int:
        """Current number of molecules."""
        return len(self._pe)

    @property
    def buffer(self) -> float:
        """The central energy buffer."""
        return self._buffer

    def energy(self) -> float:
        """Total energy ``sum(PE + KE) + buffer`` (constant within one solve)."""
        return math.fsum(self._pe) + math.fsum(self._ke) + self._buffer

    @property
    def initial_energy(self) -> float:
        """Total energy right after initialisation (NaN before)."""
        return self._energy0

    def population(self) -> dict[str, Any]:
        """A copy of the container: structures and every molecule attribute."""
        n = self.size
        return {
            "X": self._X[:n].copy(),
            "PE": np.array(self._pe),
            "KE": np.array(self._ke),
            "NumHit": np.array(self._nh, dtype=np.int64),
            "MinHit": np.array(self._mh, dtype=np.int64),
            "MinPE": np.array(self._mpe),
            "MinStruct": self._minX[:n].copy(),
            "buffer": self._buffer,
        }

    # --- draws -------------------------------------------------------------------------
    # Scalar draws come from pools refilled in blocks from the generator (a numpy call per
    # draw would cost more than the reaction itself). Deterministic for a given generator.
    def _need(self, k: int) -> None:
        """Ensure at least ``k`` uniforms are left in the pool."""
        if self._pos + k > len(self._pool):
            self._pool = self._pool[self._pos :] + self.rng.random(_POOL).tolist()
            self._pos = 0

    def _need_normal(self, k: int) -> None:
        """Ensure at least ``k`` standard normals are left in the normal pool."""
        if self._npos + k > len(self._npool):
            self._npool = self._npool[self._npos :] + self.rng.standard_normal(_POOL).tolist()
            self._npos = 0

    def _u(self) -> float:
        self._need(1)
        u = self._pool[self._pos]
        self._pos += 1
        return u

    # --- ask/tell ----------------------------------------------------------------------
    def _ask(self) -> F64:
        if not self._started:
            pop = initial_population(self.problem, self.config.pop_size, self.rng, self._init)
            return pop[: self.remaining_evals]
        assert self._batch_X is not None
        return self._batch_X

    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        if not self._started:
            self._start(X, f)
        else:
            self._react(fl)
        if self.remaining_evals > 0 and not self._defer_prepare:
            self._prepare()

    def solve_native(self) -> None:
        """Run the whole solve in the compiled engine when the problem allows it.

        Used when ``problem.kernel`` is set, ``config.engine`` is not ``"python"``, no
        reaction hook is set and the solve has not started; otherwise nothing happens and
        the caller's ask/tell loop runs the Python engine. See
        :mod:`gcs_planner.optimizers.cro_native` (same process as ``max_batch=1``,
        bit-identical for one seed; the wall-clock guard is checked every
        ``CHUNK_REACTIONS`` reactions).
        """
        if (self.problem.kernel is None or self.config.engine == "python" or self._started
                or self._pending is not None):
            return
        if self.reaction_hook is not None:
            if self.config.engine == "compiled":
                raise ValueError("the compiled CRO engine cannot call a reaction hook")
            return
        from gcs_planner.optimizers.cro_native import solve_compiled

        solve_compiled(self, check_energy=self.check_energy)

    def _own_stop(self) -> str | None:
        return StopReason.MAX_EVALS if self._exhausted else None

    def _nit(self) -> int:
        return self._n_reactions

    def _info(self) -> Mapping[str, Any]:
        e0 = self._energy0
        e = self.energy() if self._started else math.nan
        return {
            "reactions": {REACTIONS[k]: self._counts[k] for k in range(4)},
            "accepted": {REACTIONS[k]: self._accepted[k] for k in range(4)},
            "decomposition_buffer_used": self._dec_buffer_used,
            "n_reactions": self._n_reactions,
            "n_batches": self._n_batches,
            "pop_size_final": self.size,
            "pop_size_min": self._pop_min,
            "pop_size_max": self._pop_max,
            "buffer_final": self._buffer,
            "energy_initial": e0,
            "energy_final": e,
            "energy_rel_drift": abs(e - e0) / max(1.0, abs(e0)),
            "unused_evals": self.remaining_evals if self._exhausted else 0,
            "config": self.config,
            **self._native,
        }

    def _start(self, X: F64, f: F64) -> None:
        n = X.shape[0]
        self._ensure_capacity(n)
        self._X[:n] = X
        self._minX[:n] = X
        fl = f.tolist()
        ke0 = float(self.config.initial_ke) * self.config.energy_unit
        self._pe = list(fl)
        self._ke = [ke0] * n
        self._nh = [0] * n
        self._mh = [0] * n
        self._mpe = list(fl)
        self._started = True
        self._energy0 = self.energy()
        self._pop_min = self._pop_max = n

    def _ensure_capacity(self, n: int) -> None:
        cap = self._X.shape[0]
        if n <= cap:
            return
        new = max(n, 2 * cap)
        for name in ("_X", "_minX"):
            old = getattr(self, name)
            arr = np.empty((new, old.shape[1]))
            arr[:cap] = old
            setattr(self, name, arr)

    def _prepare(self) -> None:
        """Draw the next batch of reactions and build their candidates (module docstring)."""
        P = len(self._pe)
        if P == 1 and self._carry is None and self._perturb_one:
            self._prepare_single()
            return
        mole_coll, alpha, beta = self._mole_coll, self._alpha, self._beta
        nh, mh, ke = self._nh, self._mh, self._ke
        room = self.budget.max_evals - self.nfev
        max_batch = self._max_batch
        touched: set[int] = set()
        batch: list[tuple[int, int, int, int]] = []
        src: list[int] = []  # molecules whose structure gets the neighbourhood step
        special = -1
        rows = 0
        self._need(3 * max_batch)  # the loop below then reads the pool without checks
        pool, pos = self._pool, self._pos
        carry, self._carry = self._carry, None
        while True:
            if carry is not None:
                b, u1, u2 = carry
                carry = None
            else:
                b, u1, u2 = pool[pos], pool[pos + 1], pool[pos + 2]
                pos += 3
            if P == 1 or b > mole_coll:
                i = int(u1 * P)
                j = -1
                if i in touched:
                    self._carry = (b, u1, u2)
                    break
                if nh[i] - mh[i] > alpha:
                    kind, need = _DEC, 2
                else:
                    kind, need = _WALL, 1
            else:
                i = int(u1 * P)
                j = int(u2 * (P - 1))
                if j >= i:
                    j += 1
                if i in touched or j in touched:
                    self._carry = (b, u1, u2)
                    break
                if ke[i] <= beta and ke[j] <= beta:
                    kind, need = _SYN, 1
                else:
                    kind, need = _INTER, 2
            if rows + need > room:
                self._carry = (b, u1, u2)
                break
            if kind == _WALL:
                batch.append((kind, i, j, len(src)))
                src.append(i)
            elif kind == _INTER:
                batch.append((kind, i, j, len(src)))
                src.append(i)
                src.append(j)
            else:
                batch.append((kind, i, j, -1))
                special = kind
            rows += need
            touched.add(i)
            if j >= 0:
                touched.add(j)
            if special >= 0 or len(batch) >= max_batch:
                break
        self._pos = pos
        if not batch:
            self._exhausted = True
            self._batch = []
            self._batch_X = None
            return
        n_src = len(src)
        if n_src == 1:
            i0 = src[0]
            Xb = self._X[i0 : i0 + 1].copy()
        elif n_src:
            Xb = self._X[src]  # fancy indexing copies
        else:
            Xb = np.empty((0, self._X.shape[1]))
        if n_src and self._perturb_one:
            self._step_one(Xb, src)
        elif n_src:
            Xb += self._sigma_all * self.rng.standard_normal(Xb.shape)
            reflect_clip(Xb, self.problem.lower, self.problem.upper, reflect=self._reflect)
        if special >= 0:
            kind, i, j, _ = batch[-1]
            batch[-1] = (kind, i, j, n_src)
            if kind == _DEC:
                extra = self._decompose(self._X[i])
            else:
                extra = self._synthesise(self._X[i], self._X[j])
            reflect_clip(extra, self.problem.lower, self.problem.upper, reflect=self._reflect)
            Xb = np.concatenate((Xb, extra)) if n_src else extra
        self._batch = batch
        self._batch_X = Xb

    def _prepare_single(self) -> None:
        """Fast path of :meth:`_prepare` for a one-molecule container (common late in a solve).

        Same process: with one molecule every reaction is uni-molecular on it (decomposition
        if ``NumHit - MinHit > alpha``, else on-wall) and a second reaction would always
        touch the same molecule, so a batch is exactly one reaction and the selection draws
        are not needed.
        """
        if self._nh[0] - self._mh[0] > self._alpha:
            if self.budget.max_evals - self.nfev < 2:
                self._exhausted = True
                self._batch = []
                self._batch_X = None
                return
            self._batch = [(_DEC, 0, -1, 0)]
            extra = self._decompose(self._X[0])
            self._batch_X = reflect_clip(extra, self.problem.lower, self.problem.upper, reflect=self._reflect)
            return
        if self._pos + 1 > len(self._pool):
            self._need(1)
        if self._npos + 1 > len(self._npool):
            self._need_normal(1)
        X = self._X
        c = int(self._pool[self._pos] * X.shape[1])
        self._pos += 1
        v = X.item(0, c) + self.config.c1 * self._npool[self._npos]
        self._npos += 1
        v = _bound(v, self._lo[c], self._hi[c], self._reflect)
        Xb = X[0:1].copy()
        Xb[0, c] = v
        self._step_c, self._step_v = [c], [v]
        self._batch = [(_WALL, 0, -1, 0)]
        self._batch_X = Xb

    def _step_one(self, Y: F64, src: list[int]) -> None:
        """RCCRO neighbourhood on ``Y``'s rows (copies of molecules ``src``), in place.

        One random coordinate per row gets ``+ c1 * N(0, 1)``, then the reflect/clip rule,
        done with Python floats (cheaper than numpy for the few rows of a batch). The
        changed coordinate and value of each row are kept in ``_step_c`` / ``_step_v`` so an
        accepted move is applied to the molecule with one scalar write.
        """
        n = len(src)
        if self._pos + n > len(self._pool):
            self._need(n)
        if self._npos + n > len(self._npool):
            self._need_normal(n)
        pool, pos, npool, npos = self._pool, self._pos, self._npool, self._npos
        dim = self._X.shape[1]
        c1 = self.config.c1
        lo_l, hi_l = self._lo, self._hi
        reflect = self._reflect
        X = self._X
        cs: list[int] = []
        vs: list[float] = []
        for k in range(n):
            c = int(pool[pos + k] * dim)
            v = _bound(X.item(src[k], c) + c1 * npool[npos + k], lo_l[c], hi_l[c], reflect)
            Y[k, c] = v
            cs.append(c)
            vs.append(v)
        self._step_c, self._step_v = cs, vs
        self._pos = pos + n
        self._npos = npos + n

    def _decompose(self, w: F64) -> F64:
        """Two children of ``w`` by :func:`half_total_change` (draws from the generator)."""
        dim = w.size
        idx = np.argsort(self.rng.random((2, dim)), axis=1)[:, : self._ndec]
        if self.config.decomp_mode == "gaussian":
            new = w[idx] + self.config.sigma_dec * self.rng.standard_normal(idx.shape)
        else:
            new = self.problem.lower[idx] + self.problem.span[idx] * self.rng.random(idx.shape)
        return half_total_change(w, idx, new)

    def _synthesise(self, w1: F64, w2: F64) -> F64:
        """One child of ``w1``, ``w2`` by :func:`uniform_crossover`."""
        return uniform_crossover(w1, w2, self.rng.random(w1.size) < 0.5).reshape(1, -1)

    def _react(self, fl: list[float]) -> None:
        """Apply the batch's reactions in draw order (exact sequential bookkeeping).

        The molecules of a batch are distinct, so each accepted move is written to its
        molecule at once (one scalar write in the one-coordinate mode, else a row copy).
        """
        Xb = self._batch_X
        assert Xb is not None
        batch = self._batch
        pe, ke, nh, mh, mpe = self._pe, self._ke, self._nh, self._mh, self._mpe
        X, mX = self._X, self._minX
        buf = self._buffer
        kel = self.config.ke_loss_rate
        hook = self.reaction_hook
        one = self._perturb_one
        cs, vs = self._step_c, self._step_v
        if self._pos + len(batch) + 3 > len(self._pool):
            self._need(len(batch) + 3)  # one draw per reaction, three for a decomposition
        pool, pos = self._pool, self._pos
        counts, accepted = self._counts, self._accepted
        for kind, i, j, r in batch:
            counts[kind] += 1
            if kind == _WALL:
                q = kel + (1.0 - kel) * pool[pos]
                pos += 1
                pn = fl[r]
                nh[i] += 1
                ok, ke_new, buf = on_wall_ineffective(pe[i], ke[i], pn, buf, q)
                if ok:
                    accepted[_WALL] += 1
                    pe[i] = pn
                    ke[i] = ke_new
                    if one:
                        X[i, cs[r]] = vs[r]
                    else:
                        X[i] = Xb[r]
                    if pn < mpe[i]:
                        mpe[i] = pn
                        mh[i] = nh[i]
                        mX[i] = Xb[r]
            elif kind == _INTER:
                d4 = pool[pos]
                pos += 1
                p1, p2 = fl[r], fl[r + 1]
                nh[i] += 1
                nh[j] += 1
                ok, k1, k2 = inter_ineffective(pe[i], ke[i], pe[j], ke[j], p1, p2, d4)
                if ok:
                    accepted[_INTER] += 1
                    pe[i], ke[i], pe[j], ke[j] = p1, k1, p2, k2
                    if one:
                        X[i, cs[r]] = vs[r]
                        X[j, cs[r + 1]] = vs[r + 1]
                    else:
                        X[i] = Xb[r]
                        X[j] = Xb[r + 1]
                    if p1 < mpe[i]:
                        mpe[i] = p1
                        mh[i] = nh[i]
                        mX[i] = Xb[r]
                    if p2 < mpe[j]:
                        mpe[j] = p2
                        mh[j] = nh[j]
                        mX[j] = Xb[r + 1]
            else:
                # Decomposition / synthesis close the batch (they change the population).
                self._pos = pos
                if kind == _DEC:
                    ok, buf = self._apply_decomposition(i, Xb, fl, r, buf)
                else:
                    ok = self._apply_synthesis(i, j, Xb, fl, r)
                pos = self._pos
                if ok:
                    accepted[kind] += 1
                n = len(pe)
                if n < self._pop_min:
                    self._pop_min = n
                if n > self._pop_max:
                    self._pop_max = n
            self._n_reactions += 1
            if hook is not None:
                self._buffer = buf
                self._pos = pos
                hook(self, REACTIONS[kind], ok)
        self._pos = pos
        self._buffer = buf
        self._n_batches += 1
        self._batch = []
        self._batch_X = None

    def _apply_decomposition(self, i: int, Xb: F64, fl: list[float], r: int, buf: float) -> tuple[bool, float]:
        d1, d2, d3 = self._u(), self._u(), self._u()
        p1, p2 = fl[r], fl[r + 1]
        out = decomposition(self._pe[i], self._ke[i], p1, p2, buf, d1, d2, d3)
        if not out.success:
            self._nh[i] += 1
            return False, buf
        if out.used_buffer:
            self._dec_buffer_used += 1
        n = len(self._pe)
        self._ensure_capacity(n + 1)
        self._set_molecule(i, Xb[r], p1, out.ke1)
        self._X[n] = Xb[r + 1]
        self._minX[n] = Xb[r + 1]
        self._pe.append(p2)
        self._ke.append(out.ke2)
        self._nh.append(0)
        self._mh.append(0)
        self._mpe.append(p2)
        return True, out.buffer

    def _apply_synthesis(self, i: int, j: int, Xb: F64, fl: list[float], r: int) -> bool:
        pn = fl[r]
        out = synthesis(self._pe[i], self._ke[i], self._pe[j], self._ke[j], pn)
        if not out.accepted:
            self._nh[i] += 1
            self._nh[j] += 1
            return False
        self._set_molecule(i, Xb[r], pn, out.ke)
        last = len(self._pe) - 1
        if j != last:  # remove j by moving the last molecule into its slot
            self._X[j] = self._X[last]
            self._minX[j] = self._minX[last]
            for lst in (self._pe, self._ke, self._nh, self._mh, self._mpe):
                lst[j] = lst[last]  # type: ignore[index]
        for lst in (self._pe, self._ke, self._nh, self._mh, self._mpe):
            lst.pop()
        return True

    def _set_molecule(self, i: int, w: F64, pe: float, ke: float) -> None:
        """A fresh molecule in slot ``i``: NumHit = MinHit = 0, MinStruct = w, MinPE = PE."""
        self._X[i] = w
        self._minX[i] = w
        self._pe[i] = pe
        self._ke[i] = ke
        self._nh[i] = 0
        self._mh[i] = 0
        self._mpe[i] = pe
