"""Chemical Reaction Optimization (Lam & Li, IEEE TEVC 2010), real-coded, ask/tell.

The planner's main optimizer. The container holds molecules with ``PE`` (cost), ``KE``,
``NumHit``, ``MinStruct``, ``MinPE``, ``MinHit`` and a central ``buffer``
(:class:`~gcs_planner.optimizers.cro.state.CroState`, shared by both engines below). Each
elementary reaction is chosen as in Lam & Li's main loop (docs/method.md §1.3): with
probability ``1 - MoleColl`` (or when one molecule is left) a uni-molecular reaction on a
random molecule (decomposition if ``NumHit - MinHit > alpha``, else on-wall), otherwise an
inter-molecular one on two distinct random molecules (synthesis if both ``KE <= beta``, else
inter-molecular ineffective collision). The energy bookkeeping is in
:mod:`gcs_planner.optimizers.cro.reactions`.

Batching (exact). Evaluation is vectorised, so one ``ask()`` returns the candidates of a
*batch* of consecutive reactions: reactions are drawn one by one, exactly as the
sequential loop draws them, and the batch closes before the first reaction that touches a
molecule already in the batch, and after any decomposition or synthesis (they change the
population, which later draws depend on) or ``max_batch`` reactions. Within a batch the
molecules are disjoint, so each candidate depends only on its molecule's current structure;
``tell()`` then applies the acceptance tests one reaction at a time, in draw order, with
the buffer carried through. The result is the same stochastic process as one reaction per
evaluation round; only the order in which the generator's numbers are consumed differs.
``max_batch=1`` gives one reaction per ``ask()``.

Compiled engine. When the problem carries a compiled cost (``Problem.kernel``, a numba
cfunc; the planner's horizon cost does), :meth:`CRO.solve_native` (called by
:func:`~gcs_planner.optimizers.registry.minimize`) runs the reaction loop in numba nopython
code (:mod:`gcs_planner.optimizers.cro.engine`, driven by
:mod:`gcs_planner.optimizers.cro.native` on the same :class:`CroState`): one reaction at a
time, the cost kernel called directly, the draws consumed exactly as this class does with
``max_batch=1``, so the two engines give bit-identical results for one seed
(``tests/unit/gcs_planner/planning/test_cro_compiled.py``). It removes the Python bookkeeping and cost-call
overhead per reaction (speed: ``python -m tools.bench_planner``). The wall-clock guard is
checked every ``native.CHUNK_REACTIONS`` reactions; a reaction hook or
``CROConfig(engine="python")`` selects this Python engine (the reference).

Operators (RCCRO, Lam, Li & Yu 2012; docs/method.md §1.6) and the documented reading of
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

Energy scale: CRO is *not* invariant to scaling or shifting the cost. KE, InitialKE and beta
are in cost units, and a synthesis hands the merged molecule ``PE1 + PE2 - PE'`` (about one
parent's PE) as kinetic energy, so a large positive cost level keeps molecules random-walking
while a negative one makes syntheses fail; CRO works well when the spread of the cost over
random points is well below InitialKE. ``initial_ke`` and ``pop_size`` are the knobs that
matter.

Energy unit [ours] (``CROConfig.energy_unit`` = u): Table 1's energies are read in units of u
cost units (InitialKE, beta and the initial buffer multiplied by u), exactly CRO on the cost
divided by u (every reaction is homogeneous of degree one in energy; bit-exact for a power of
two, ``tests/unit/gcs_planner/optimizers/test_cro.py``). The generic default is u = 1; the planner uses u = 100
(``gcs_planner.planning.methods.CRO_ENERGY_UNIT``: one energy unit = the penalty of one unseen
step; see "Energy scale" above for why the unit matters). How it was chosen, what the
syntheses do in either unit and how CRO then compares with the other optimizers on the
planner's decisions: docs/results/design-notes.md, "CRO's energy unit".

Departures from the text: the seed says KE is "initialized randomly" but Table 1 gives
``InitialKE = 200``; every molecule starts with ``InitialKE`` as in Lam & Li. The global best
is the best of every evaluated candidate (accepted or not), tracked by the base class.
When only one evaluation is left and the next reaction needs two, the solve stops with
``max_evals`` and ``info["unused_evals"] = 1``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from typing import Any

from gcs_planner.optimizers.base import Optimizer, StopReason, initial_population
from gcs_planner.optimizers.cro.config import CROConfig
from gcs_planner.optimizers.cro.operators import half_total_change, uniform_crossover
from gcs_planner.optimizers.cro.python_engine import REACTIONS, BatchEngine
from gcs_planner.optimizers.cro.state import CroState
from uavworld.arrays import F64

__all__ = ["CRO", "CROConfig", "REACTIONS", "ReactionHook", "half_total_change", "uniform_crossover"]

logger = logging.getLogger(__name__)

ReactionHook = Callable[["CRO", str, bool], None]
"""Called after every reaction as ``hook(cro, reaction_name, accepted)`` (debug/tests)."""


class CRO(Optimizer):
    """Chemical Reaction Optimization with exact energy bookkeeping (see module docstring).

    Attributes:
        state: the solve's :class:`CroState` (container, buffer, draw pools, counters).
        python_engine: the Python engine's :class:`~gcs_planner.optimizers.cro.python_engine.
            BatchEngine` on that state (its ``batch`` is the reactions behind the last ask).
        reaction_hook: optional :data:`ReactionHook` called after every reaction (the
            energy invariant test uses it); None in production (one ``if`` per reaction).
        check_energy: compiled engine only: track the energy invariant (tests).
    """

    name = "cro"
    config_type = CROConfig
    config: CROConfig

    def __init__(self, *args: Any, reaction_hook: ReactionHook | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.reaction_hook = reaction_hook
        self.state = CroState.new(self.config, self.problem.dim, self.rng)
        self.check_energy = False
        self.python_engine = BatchEngine(self.state, self.problem.lower, self.problem.upper,
                                         self.config.max_batch)
        self._defer_prepare = False  # around the initial tell of a compiled solve
        self._native: dict[str, Any] = {"engine": "python"}
        if self.config.engine == "compiled" and self.problem.kernel is None:
            raise ValueError("CROConfig(engine='compiled') needs a Problem with a compiled kernel")

    # --- state inspection (tests, logs) ----------------------------------------------
    @property
    def size(self) -> int:
        """Current number of molecules."""
        return self.state.size

    @property
    def buffer(self) -> float:
        """The central energy buffer."""
        return self.state.buffer

    def energy(self) -> float:
        """Total energy ``sum(PE + KE) + buffer`` (constant within one solve)."""
        return self.state.energy()

    @property
    def initial_energy(self) -> float:
        """Total energy right after initialisation (NaN before)."""
        return self.state.energy0

    def population(self) -> dict[str, Any]:
        """A copy of the container: structures and every molecule attribute."""
        return self.state.population()

    # --- ask/tell ----------------------------------------------------------------------
    def _ask(self) -> F64:
        if not self.state.started:
            pop = initial_population(self.problem, self.config.pop_size, self.rng, self._init)
            return pop[: self.remaining_evals]
        X = self.python_engine.batch_X
        assert X is not None
        return X

    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        if not self.state.started:
            self.state.start(X, f)
        else:
            self.python_engine.react(fl, None if self.reaction_hook is None else self._call_hook)
        if self.remaining_evals > 0 and not self._defer_prepare:
            self._prepare()

    def _call_hook(self, reaction: str, accepted: bool) -> None:
        assert self.reaction_hook is not None
        self.reaction_hook(self, reaction, accepted)

    def _prepare(self) -> None:
        """Draw the next reaction batch (what the Python engine does at the end of every tell)."""
        self.python_engine.prepare(self.budget.max_evals - self.nfev)

    def solve_native(self) -> None:
        """Run the whole solve in the compiled engine when the problem allows it.

        Used when ``problem.kernel`` is set, ``config.engine`` is not ``"python"``, no
        reaction hook is set and the solve has not started; otherwise nothing happens and
        the caller's ask/tell loop runs the Python engine. The initial population is asked
        and told here (this engine's code), then :func:`~gcs_planner.optimizers.cro.native.
        run_compiled` runs the reactions on :attr:`state` (same process as ``max_batch=1``,
        bit-identical for one seed; the wall-clock guard is checked every
        ``CHUNK_REACTIONS`` reactions); further ask/tell calls continue the same process.
        """
        if (self.problem.kernel is None or self.config.engine == "python" or self.state.started
                or self._pending is not None):
            return
        if self.reaction_hook is not None:
            if self.config.engine == "compiled":
                raise ValueError("the compiled CRO engine cannot call a reaction hook")
            return
        from gcs_planner.optimizers.cro.native import run_compiled  # numba: only when used

        X0 = self.ask()
        self._defer_prepare = True  # the engine draws the first reaction itself
        try:
            self.tell(X0, self.problem.fun(X0))
        finally:
            self._defer_prepare = False
        guard = self.budget.max_time_s
        run = run_compiled(self.state, self.problem.kernel, self.problem.lower, self.problem.upper,
                           nfev=self.nfev, max_evals=self.budget.max_evals, target=self.budget.target,
                           best_f=self._best_f, best_x=self._best_x,
                           deadline=None if guard is None else self._t0 + guard,
                           check_energy=self.check_energy)
        self.nfev = run.nfev
        self.n_tell += run.n_reactions
        self._append_history_block(run.history)
        self._best_f, self._best_x = run.best_f, run.best_x
        self.python_engine.max_batch = 1  # any further ask/tell continues the same sequential process
        self._native = run.info
        if run.nonfinite:
            raise ValueError("tell: costs must be finite (got NaN or inf) [compiled kernel]")
        if not self.state.exhausted and self.remaining_evals > 0:
            self._prepare()  # what the Python engine does at the end of every tell

    def _own_stop(self) -> str | None:
        return StopReason.MAX_EVALS if self.state.exhausted else None

    def _nit(self) -> int:
        return self.state.n_reactions

    def _info(self) -> Mapping[str, Any]:
        st = self.state
        e0 = st.energy0
        e = st.energy() if st.started else math.nan
        return {
            "reactions": {REACTIONS[k]: st.counts[k] for k in range(4)},
            "accepted": {REACTIONS[k]: st.accepted[k] for k in range(4)},
            "decomposition_buffer_used": st.dec_buffer_used,
            "n_reactions": st.n_reactions,
            "n_batches": st.n_batches,
            "pop_size_final": st.size,
            "pop_size_min": st.pop_min,
            "pop_size_max": st.pop_max,
            "buffer_final": st.buffer,
            "energy_initial": e0,
            "energy_final": e,
            "energy_rel_drift": abs(e - e0) / max(1.0, abs(e0)),
            "unused_evals": self.remaining_evals if st.exhausted else 0,
            "config": self.config,
            **self._native,
        }

