"""Problem, budget, result and the ask/tell optimizer base shared by every optimizer.

This is the optimizer layer of the planner's pure core (no I/O, no global RNG). A
:class:`Problem` knows only the bounds and a vectorised cost ``fun(X) -> f``; an
:class:`Optimizer` knows only arrays and speaks ask/tell; a :class:`Budget` decides when to
stop. :func:`gcs_planner.optimizers.registry.minimize` drives any optimizer on a problem.

Contract that every subclass keeps (tested in ``tests/unit/gcs_planner/optimizers/test_optimizers_contract.py``):

* ``ask()`` returns a ``(k, dim)`` array, ``1 <= k <= remaining budget``, every row inside
  ``[lower, upper]``; the next call must be ``tell(X, f)`` with that array and its costs.
* the number of evaluated rows never exceeds ``Budget.max_evals``;
* all randomness comes from the ``numpy.random.Generator`` given at construction;
* the best point is the lowest cost of *every* row ever told (tracked here, not in the
  subclasses), so ``result().fun`` is the best cost evaluated.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from uavworld.arrays import F64

__all__ = [
    "Budget",
    "OptimizeResult",
    "Optimizer",
    "Problem",
    "StopReason",
    "initial_population",
    "reflect_clip",
]

logger = logging.getLogger(__name__)


class StopReason:
    """String constants used in ``stop_reason`` (plain ``str`` so they log and compare easily)."""

    MAX_EVALS = "max_evals"
    MAX_TIME = "max_time"
    TARGET = "target"
    CONVERGED = "converged"  # optimizer-specific (e.g. CMA-ES termination criteria)


@dataclass(frozen=True)
class Problem:
    """A box-bounded minimisation problem with a vectorised cost.

    Attributes:
        fun: cost over a population, ``fun(X: (n, dim)) -> (n,)`` (minimised). Called only
            with rows inside the bounds.
        lower: (dim,) lower bounds.
        upper: (dim,) upper bounds, ``upper > lower`` element-wise.
        name: optional label for logs.
        kernel: optional compiled form of the same cost, ``(cfunc, args)``: a ``numba.cfunc``
            with an explicit signature ``void(float64[:, ::1] X, float64[::1] f, *arg types)``
            that writes ``fun(X)`` into ``f``, and the tuple of its extra arguments
            (C-contiguous, writable arrays). Optimizers with a compiled engine (CRO) call it
            from nopython code instead of ``fun``; it must give exactly ``fun``'s values.
    """

    fun: Callable[[F64], F64]
    lower: F64
    upper: F64
    name: str = ""
    kernel: tuple[Any, tuple[Any, ...]] | None = None

    def __post_init__(self) -> None:
        lo = np.array(self.lower, dtype=np.float64).reshape(-1)
        hi = np.array(self.upper, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape or lo.size == 0:
            raise ValueError(f"lower/upper must have the same non-empty shape, got {lo.shape}, {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("bounds must be finite")
        if not np.all(hi > lo):
            raise ValueError("upper must be strictly greater than lower")
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        if not callable(self.fun):
            raise TypeError("fun must be callable")
        if self.kernel is not None:
            if not (isinstance(self.kernel, tuple) and len(self.kernel) == 2 and isinstance(self.kernel[1], tuple)):
                raise TypeError("kernel must be a (numba cfunc, args tuple) pair or None")
            if not hasattr(self.kernel[0], "address"):
                raise TypeError("kernel[0] must be a numba cfunc (compiled with an explicit signature)")

    @property
    def dim(self) -> int:
        """Number of decision variables."""
        return int(self.lower.size)

    @property
    def span(self) -> F64:
        """``upper - lower`` (dim,)."""
        return self.upper - self.lower


@dataclass(frozen=True)
class Budget:
    """When a solve stops.

    Attributes:
        max_evals: cost evaluations (rows of X) per solve; the initial population counts.
            Never exceeded, not by one evaluation.
        max_time_s: optional wall-clock guard in seconds (``time.perf_counter`` from the
            optimizer's construction). Checked between ask/tell rounds, so a solve may run
            over by one round (CRO's compiled engine: by one chunk of reactions).
        target: optional cost; the solve stops as soon as a cost ``<= target`` was seen.
    """

    max_evals: int = 5000
    max_time_s: float | None = None
    target: float | None = None

    def __post_init__(self) -> None:
        if int(self.max_evals) != self.max_evals or self.max_evals < 1:
            raise ValueError(f"max_evals must be a positive integer, got {self.max_evals!r}")
        if self.max_time_s is not None and not (self.max_time_s > 0):
            raise ValueError(f"max_time_s must be > 0 or None, got {self.max_time_s!r}")
        if self.target is not None and math.isnan(self.target):
            raise ValueError("target must not be NaN")


@dataclass(frozen=True)
class OptimizeResult:
    """Immutable outcome of one solve (scipy-like names).

    Attributes:
        x: (dim,) best point evaluated.
        fun: its cost.
        nfev: cost evaluations spent (rows of X told).
        nit: iterations of the algorithm (CRO: elementary reactions; GA/PSO/CMA-ES:
            generations including the initial one; random search: batches).
        success: True when the solve ended by one of the budget's criteria or the
            optimizer's own convergence test, with a finite best cost.
        message: human-readable summary.
        stop_reason: one of :class:`StopReason`'s values.
        history: (k, 2) rows ``(nfev, best-so-far)`` after each tell, for convergence plots.
        info: optimizer-specific details (CRO reaction counts, final population size, ...).
        elapsed_s: wall time from construction to ``result()``, seconds.
    """

    x: F64
    fun: float
    nfev: int
    nit: int
    success: bool
    message: str
    stop_reason: str
    history: F64
    info: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    elapsed_s: float = float("nan")


def reflect_clip(X: F64, lower: F64, upper: F64, *, reflect: bool = True) -> F64:
    """Bring rows back into the box, in place: reflect at the violated bound, then clip.

    Reflection maps ``x > ub`` to ``2 ub - x`` and ``x < lb`` to ``2 lb - x`` (one
    reflection; anything still outside, i.e. a step larger than the range, is clipped).
    With ``reflect=False`` it only clips (the public CRO codes' "saturation").

    Args:
        X: (n, dim) candidates; modified in place and returned.
        lower: (dim,) lower bounds.
        upper: (dim,) upper bounds.
        reflect: reflect before clipping.

    Returns:
        X, inside ``[lower, upper]``.
    """
    if reflect:
        np.copyto(X, 2.0 * upper - X, where=X > upper)
        np.copyto(X, 2.0 * lower - X, where=X < lower)
    np.clip(X, lower, upper, out=X)
    return X


def initial_population(
    problem: Problem, size: int, rng: np.random.Generator, init: F64 | None
) -> F64:
    """The initial population: the caller's rows first, the rest uniform in the bounds.

    For a fair comparison the caller samples one shared population from a shared seed and
    passes it to every method; for a warm start it puts the previous plan (shifted one
    step) in a row. Rows are clipped into the bounds.

    Args:
        problem: the problem (bounds, dim).
        size: population size wanted.
        rng: generator for the uniform fill (used only when ``init`` has fewer rows).
        init: (m, dim) or (dim,) rows, ``m <= size``, or None.

    Returns:
        (size, dim) array.

    Raises:
        ValueError: wrong shape, non-finite values, or more rows than ``size``.
    """
    dim = problem.dim
    pop = np.empty((size, dim), dtype=np.float64)
    m = 0
    if init is not None:
        rows = np.array(init, dtype=np.float64)
        if rows.ndim == 1:
            rows = rows.reshape(1, -1)
        if rows.ndim != 2 or rows.shape[1] != dim:
            raise ValueError(f"init must have shape (m, {dim}), got {np.shape(init)}")
        if not np.all(np.isfinite(rows)):
            raise ValueError("init contains non-finite values")
        m = rows.shape[0]
        if m > size:
            raise ValueError(f"init has {m} rows but the population size is {size}")
        pop[:m] = np.clip(rows, problem.lower, problem.upper)
    if m < size:
        pop[m:] = problem.lower + problem.span * rng.random((size - m, dim))
    return pop


class Optimizer(ABC):
    """Ask/tell base: budget accounting, best-so-far, history, stop reasons.

    Subclasses implement :meth:`_ask` (must respect :attr:`remaining_evals`) and
    :meth:`_tell`, and may override :meth:`_own_stop`, :meth:`_info` and :meth:`_nit`.

    Args:
        problem: the problem.
        rng: the optimizer's generator (all its draws come from it).
        budget: stopping criteria.
        init: initial rows (see :func:`initial_population`).
        config: the subclass's frozen config dataclass, or None for its defaults.
    """

    name: ClassVar[str] = "optimizer"
    config_type: ClassVar[type] = object

    def __init__(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        budget: Budget,
        init: F64 | None = None,
        config: object | None = None,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        if config is None:
            config = self.config_type()
        elif not isinstance(config, self.config_type):
            raise TypeError(
                f"{type(self).__name__} needs a {self.config_type.__name__}, got {type(config).__name__}"
            )
        self.problem = problem
        self.rng = rng
        self.budget = budget
        self.config = config
        self._init = init
        self.nfev = 0
        self.n_tell = 0
        self._best_x = np.full(problem.dim, np.nan)
        self._best_f = math.inf
        self._history: list[tuple[int, float]] = []  # rows since the last block
        self._history_blocks: list[F64] = []  # (k, 2) arrays (compiled engines), before _history
        self._pending: F64 | None = None
        self._max_evals = int(budget.max_evals)
        self._max_time_s = budget.max_time_s
        self._target = budget.target
        self._dim = problem.dim
        self._t0 = time.perf_counter()

    # --- public ask/tell -------------------------------------------------------------
    # ask/tell run thousands of times per CRO solve (one or two rows each), so they use
    # cached budget fields and Python-level checks rather than numpy calls.
    @property
    def remaining_evals(self) -> int:
        """Evaluations left in the budget."""
        return self._max_evals - self.nfev

    def ask(self) -> F64:
        """Candidates to evaluate next, ``(k, dim)``, inside the bounds.

        Raises:
            RuntimeError: the previous ask was not told, the budget is spent, or the
                optimizer cannot continue (its own stop reason). Time and target stops
                are advisory: asking past them is allowed (the driver checks
                :attr:`stop_reason`).
        """
        if self._pending is not None:
            raise RuntimeError("ask() called twice without tell()")
        if self.nfev >= self._max_evals:
            raise RuntimeError("optimizer has stopped (max_evals)")
        own = self._own_stop()
        if own is not None:
            raise RuntimeError(f"optimizer has stopped ({own})")
        X = self._ask()
        k = X.shape[0]
        if not (1 <= k <= self._max_evals - self.nfev) or X.shape[1] != self._dim:
            raise AssertionError(f"{type(self).__name__}._ask returned shape {X.shape}")
        self._pending = X
        return X

    def tell(self, X: F64, f: NDArray[np.float64]) -> None:
        """Report the costs of the last ``ask()``.

        Args:
            X: the array returned by ``ask()`` (CMA-ES's repaired points included).
            f: (k,) costs; must be finite (NaN or inf raise, since CRO's energy
                bookkeeping cannot hold an infinite potential energy).

        Raises:
            RuntimeError: no pending ask. ValueError: wrong shape or non-finite costs.
        """
        pending = self._pending
        if pending is None:
            raise RuntimeError("tell() without a pending ask()")
        f = np.asarray(f, dtype=np.float64)
        if f.ndim != 1:
            f = f.reshape(-1)
        fl = f.tolist()
        n = len(fl)
        if X.shape != pending.shape or n != X.shape[0]:
            raise ValueError(f"tell: X {X.shape} / f {f.shape} do not match ask() {pending.shape}")
        total = sum(fl)
        if total - total != 0.0 and not np.all(np.isfinite(f)):  # NaN or inf somewhere
            raise ValueError("tell: costs must be finite (got NaN or inf)")
        self._pending = None
        self.nfev += n
        self.n_tell += 1
        fmin = fl[0] if n == 1 else min(fl)
        if fmin < self._best_f:
            self._best_f = fmin
            self._best_x = X[0 if n == 1 else fl.index(fmin)].copy()
        self._history.append((self.nfev, self._best_f))
        self._tell(X, f, fl)

    @property
    def stop_reason(self) -> str | None:
        """Why the solve stopped, or None while it may continue."""
        if self.nfev >= self._max_evals:
            return StopReason.MAX_EVALS
        if self._target is not None and self._best_f <= self._target:
            return StopReason.TARGET
        if self._max_time_s is not None and time.perf_counter() - self._t0 >= self._max_time_s:
            return StopReason.MAX_TIME
        if self._pending is None:
            return self._own_stop()
        return None

    @property
    def best(self) -> tuple[F64, float]:
        """(x, f) of the best row told so far (x is NaN before the first tell)."""
        return self._best_x.copy(), self._best_f

    def result(self) -> OptimizeResult:
        """The immutable result of the solve so far."""
        reason = self.stop_reason
        finite = math.isfinite(self._best_f)
        success = reason is not None and finite
        msg = (
            f"{self.name}: stopped ({reason}) after {self.nfev} evaluations, best {self._best_f:.6g}"
            if reason is not None
            else f"{self.name}: still running after {self.nfev} evaluations"
        )
        hist = np.array(self._history, dtype=np.float64).reshape(-1, 2)
        if self._history_blocks:
            hist = np.concatenate(self._history_blocks + [hist])
        return OptimizeResult(
            x=self._best_x.copy(),
            fun=self._best_f,
            nfev=self.nfev,
            nit=self._nit(),
            success=success,
            message=msg,
            stop_reason=reason or "",
            history=hist,
            info=MappingProxyType(dict(self._info())),
            elapsed_s=time.perf_counter() - self._t0,
        )

    @classmethod
    def init_rows(cls, config: object | None = None) -> int:
        """How many ``init`` rows this optimizer accepts with ``config`` (its initial population size)."""
        cfg = cls.config_type() if config is None else config
        return int(getattr(cfg, cls._init_rows_field))

    _init_rows_field: ClassVar[str] = "pop_size"

    def solve_native(self) -> None:
        """Advance the solve without the caller's cost calls, if this optimizer can.

        Optimizers with a compiled engine (CRO when ``problem.kernel`` is set) run their
        loop to a stop here and leave the state as ask/tell would have; the default does
        nothing. :func:`~gcs_planner.optimizers.registry.minimize` calls it before its
        ask/tell loop.
        """
        return None

    def _append_history_block(self, block: F64) -> None:
        """Append (k, 2) ``(nfev, best)`` rows at once (a compiled engine's history, no tuples)."""
        if self._history:
            self._history_blocks.append(np.array(self._history, dtype=np.float64).reshape(-1, 2))
            self._history = []
        self._history_blocks.append(np.asarray(block, dtype=np.float64).reshape(-1, 2))

    # --- subclass hooks --------------------------------------------------------------
    @abstractmethod
    def _ask(self) -> F64:
        """Return 1..remaining_evals candidate rows inside the bounds."""

    @abstractmethod
    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        """Take in the costs of the rows returned by the last ``_ask`` (``fl`` = ``f.tolist()``)."""

    def _own_stop(self) -> str | None:
        """Optimizer-specific stop (e.g. cannot fit its next step into the budget)."""
        return None

    def _nit(self) -> int:
        return self.n_tell

    def _info(self) -> Mapping[str, Any]:
        return {}
