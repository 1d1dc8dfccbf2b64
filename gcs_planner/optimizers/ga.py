"""Real-coded genetic algorithm baseline (docs/method.md §4), ask/tell.

Standard generational real-coded GA [ours, as the seed gives no details]: binary tournament
selection, simulated binary crossover (SBX, Deb & Agrawal 1995; ``p_c = 0.9``,
``eta_c = 15``), bounded polynomial mutation (Deb's NSGA-II form; ``p_m = 1/n``,
``eta_m = 20``), elitism of 2 (the two best of the old population survive, the other
``pop_size - 2`` places are children), reflect-then-clip at the bounds.

The operators are pure functions with their random draws as arguments.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from gcs_planner.optimizers.base import Optimizer, initial_population, reflect_clip
from uavworld.arrays import F64

NDArrayInt = NDArray[np.intp]
NDArrayBool = NDArray[np.bool_]

__all__ = ["GA", "GAConfig", "binary_tournament", "polynomial_mutation", "sbx_crossover"]


@dataclass(frozen=True)
class GAConfig:
    """GA parameters.

    Attributes:
        pop_size: population size.
        p_crossover: probability that a parent pair is crossed (else copied).
        eta_c: SBX distribution index.
        p_mutation: per-variable mutation probability; None means ``1 / dim``.
        eta_m: polynomial-mutation distribution index.
        elitism: number of best individuals copied into the next generation.
        bounds: ``"reflect"`` (then clip) or ``"clip"`` after crossover.
    """

    pop_size: int = 100
    p_crossover: float = 0.9
    eta_c: float = 15.0
    p_mutation: float | None = None
    eta_m: float = 20.0
    elitism: int = 2
    bounds: Literal["reflect", "clip"] = "reflect"

    def __post_init__(self) -> None:
        if self.pop_size < 2:
            raise ValueError("pop_size must be >= 2")
        if not 0 <= self.elitism < self.pop_size:
            raise ValueError("elitism must be in [0, pop_size)")
        if not 0.0 <= self.p_crossover <= 1.0:
            raise ValueError("p_crossover must be in [0, 1]")
        if self.p_mutation is not None and not 0.0 <= self.p_mutation <= 1.0:
            raise ValueError("p_mutation must be in [0, 1] or None")
        if self.eta_c < 0 or self.eta_m < 0:
            raise ValueError("eta_c and eta_m must be >= 0")
        if self.bounds not in ("reflect", "clip"):
            raise ValueError(f"bounds must be 'reflect' or 'clip', got {self.bounds!r}")


def binary_tournament(f: F64, a: NDArrayInt, b: NDArrayInt) -> NDArrayInt:
    """Winners of tournaments between individuals ``a[k]`` and ``b[k]`` (lower cost wins, ties to ``a``).

    Args:
        f: (n,) costs.
        a: (m,) indices drawn by the caller (the first of each pair).
        b: (m,) indices drawn by the caller (the second of each pair).

    Returns:
        (m,) winning indices.
    """
    return np.where(f[b] < f[a], b, a)


def sbx_crossover(p1: F64, p2: F64, u: F64, cross: NDArrayBool, eta: float) -> tuple[F64, F64]:
    """Simulated binary crossover (unbounded form; the caller repairs the bounds).

    Per variable where ``cross`` is True: ``beta = (2u)^(1/(eta+1))`` if ``u <= 0.5`` else
    ``(1 / (2(1-u)))^(1/(eta+1))``; ``c1 = ((1+beta) p1 + (1-beta) p2) / 2``,
    ``c2 = ((1-beta) p1 + (1+beta) p2) / 2``. Elsewhere the children copy the parents.

    Args:
        p1: (m, dim) first parents.
        p2: (m, dim) second parents.
        u: (m, dim) draws U[0, 1).
        cross: (m, dim) which variables are crossed (pair crossed with p_c, and each
            variable with probability 1/2, as in Deb's reference code).
        eta: distribution index eta_c.
    """
    e = 1.0 / (eta + 1.0)
    lo_half = u <= 0.5
    beta = np.where(lo_half, (2.0 * u) ** e, (1.0 / (2.0 * (1.0 - np.where(lo_half, 0.0, u)))) ** e)
    c1 = 0.5 * ((1.0 + beta) * p1 + (1.0 - beta) * p2)
    c2 = 0.5 * ((1.0 - beta) * p1 + (1.0 + beta) * p2)
    return np.where(cross, c1, p1), np.where(cross, c2, p2)


def polynomial_mutation(
    x: F64, lower: F64, upper: F64, u: F64, mutate: NDArrayBool, eta: float
) -> F64:
    """Bounded polynomial mutation (Deb's NSGA-II form); stays inside the bounds.

    With ``d1 = (x - lb)/(ub - lb)``, ``d2 = (ub - x)/(ub - lb)``, ``p = 1/(eta+1)``:
    if ``u < 0.5``: ``dq = (2u + (1-2u)(1-d1)^(eta+1))^p - 1``, else
    ``dq = 1 - (2(1-u) + 2(u-0.5)(1-d2)^(eta+1))^p``; ``x' = x + dq (ub - lb)``.

    Args:
        x: (m, dim) individuals inside the bounds.
        lower: (dim,) lower bounds.
        upper: (dim,) upper bounds.
        u: (m, dim) draws U[0, 1).
        mutate: (m, dim) which variables mutate (probability p_m each).
        eta: distribution index eta_m.

    Returns:
        New (m, dim) array.
    """
    y = x.copy()
    rows, cols = np.nonzero(mutate)  # only ~1/n of the entries mutate: compute just those
    if rows.size == 0:
        return y
    lo, hi = lower[cols], upper[cols]
    span = hi - lo
    xv, uv = x[rows, cols], u[rows, cols]
    d1 = (xv - lo) / span
    d2 = (hi - xv) / span
    p = 1.0 / (eta + 1.0)
    val_l = 2.0 * uv + (1.0 - 2.0 * uv) * (1.0 - d1) ** (eta + 1.0)
    val_r = 2.0 * (1.0 - uv) + 2.0 * (uv - 0.5) * (1.0 - d2) ** (eta + 1.0)
    dq = np.where(uv < 0.5, val_l**p - 1.0, 1.0 - val_r**p)
    y[rows, cols] = np.clip(xv + dq * span, lo, hi)
    return y


class GA(Optimizer):
    """Generational real-coded GA (see module docstring)."""

    name = "ga"
    config_type = GAConfig
    config: GAConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pop: F64 | None = None
        self._f: F64 | None = None
        self._gen = 0
        cfg = self.config
        self._pm = cfg.p_mutation if cfg.p_mutation is not None else 1.0 / self.problem.dim

    def _ask(self) -> F64:
        if self._pop is None:
            pop = initial_population(self.problem, self.config.pop_size, self.rng, self._init)
            return pop[: self.remaining_evals]
        return self._offspring(min(self.config.pop_size - self.config.elitism, self.remaining_evals))

    def _offspring(self, n: int) -> F64:
        """``n`` children: tournaments, SBX on pairs, polynomial mutation, bound repair."""
        assert self._pop is not None and self._f is not None
        cfg, rng, p = self.config, self.rng, self.problem
        m = len(self._f)
        pairs = (n + 1) // 2
        idx = rng.integers(0, m, size=(4, pairs))
        par1 = binary_tournament(self._f, idx[0], idx[1])
        par2 = binary_tournament(self._f, idx[2], idx[3])
        dim = p.dim
        cross = (rng.random((pairs, 1)) < cfg.p_crossover) & (rng.random((pairs, dim)) < 0.5)
        c1, c2 = sbx_crossover(self._pop[par1], self._pop[par2], rng.random((pairs, dim)), cross, cfg.eta_c)
        kids = np.concatenate((c1, c2))[:n]
        reflect_clip(kids, p.lower, p.upper, reflect=cfg.bounds == "reflect")
        mutate = rng.random((n, dim)) < self._pm
        return polynomial_mutation(kids, p.lower, p.upper, rng.random((n, dim)), mutate, cfg.eta_m)

    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        self._gen += 1
        if self._pop is None:
            self._pop, self._f = X.copy(), f.copy()
            return
        assert self._f is not None
        order = np.argsort(self._f, kind="stable")
        k = self.config.elitism
        fill = self.config.pop_size - k - X.shape[0]  # > 0 only for a budget-truncated generation
        keep = order[: k + max(fill, 0)]
        self._pop = np.concatenate((self._pop[keep], X))
        self._f = np.concatenate((self._f[keep], f))

    def _nit(self) -> int:
        return self._gen

    def _info(self) -> Mapping[str, Any]:
        return {"generations": self._gen, "p_mutation": self._pm, "config": self.config}
