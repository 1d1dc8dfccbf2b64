"""Optimizer registry and the one driver loop, :func:`minimize`.

Optimizers register by name in :data:`OPTIMIZERS`; a planner config names one
(``"cro"``, ``"ga"``, ``"pso"``, ``"cmaes"``, ``"random"``) and builds it with
:func:`make_optimizer`. The receding-horizon loop can drive ask/tell itself (to interleave or
cut off a solve) or call :func:`minimize`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gcs_planner.optimizers.base import Budget, Optimizer, OptimizeResult, Problem
from gcs_planner.optimizers.cmaes import CMAES
from gcs_planner.optimizers.cro.optimizer import CRO
from gcs_planner.optimizers.ga import GA
from gcs_planner.optimizers.pso import PSO
from gcs_planner.optimizers.random import RandomSearch
from uavworld.arrays import F64

__all__ = ["OPTIMIZERS", "init_rows", "make_optimizer", "minimize", "register"]

OPTIMIZERS: dict[str, type[Optimizer]] = {}


def register(name: str, cls: type[Optimizer]) -> None:
    """Add an optimizer class under ``name`` (overwriting is an error)."""
    if name in OPTIMIZERS and OPTIMIZERS[name] is not cls:
        raise ValueError(f"optimizer {name!r} already registered")
    OPTIMIZERS[name] = cls


def init_rows(name: str, config: object | None = None) -> int:
    """Initial population size of optimizer ``name`` with ``config``: the most ``init`` rows it takes.

    A caller building one shared initial population for several methods samples
    ``max(init_rows(m, cfg_m))`` rows once and passes each method its first ``init_rows`` rows.
    """
    return OPTIMIZERS[name].init_rows(config)


def make_optimizer(
    name: str,
    problem: Problem,
    rng: np.random.Generator,
    *,
    budget: Budget,
    init: F64 | None = None,
    config: Any | None = None,
) -> Optimizer:
    """Build the optimizer registered as ``name``.

    Args:
        name: registry key, e.g. ``"cro"``.
        problem: the problem.
        rng: the optimizer's generator.
        budget: stopping criteria.
        init: (m, dim) initial rows (shared initial population / warm start), m <= pop size.
        config: that optimizer's config dataclass (e.g. ``CROConfig``), None for defaults.

    Raises:
        KeyError: unknown name. TypeError: config of the wrong type.
    """
    try:
        cls = OPTIMIZERS[name]
    except KeyError:
        raise KeyError(f"unknown optimizer {name!r}; known: {sorted(OPTIMIZERS)}") from None
    return cls(problem, rng, budget=budget, init=init, config=config)


def minimize(
    problem: Problem,
    method: str | Optimizer,
    budget: Budget,
    rng: np.random.Generator | None = None,
    *,
    init: F64 | None = None,
    config: Any | None = None,
) -> OptimizeResult:
    """Run ask/tell until the optimizer stops and return its result.

    Args:
        problem: the problem.
        method: registry name, or an already built optimizer (then ``rng``, ``init`` and
            ``config`` must be None; its own budget is used and ``budget`` must be the same).
        budget: stopping criteria.
        rng: the optimizer's generator (required with a name).
        init: initial rows, see :func:`make_optimizer`.
        config: optimizer config.
    """
    if isinstance(method, Optimizer):
        if rng is not None or init is not None or config is not None:
            raise ValueError("pass rng/init/config to the optimizer's constructor, not minimize()")
        if method.budget != budget or method.problem is not problem:
            raise ValueError("problem/budget differ from the optimizer's own")
        opt = method
    else:
        if rng is None:
            raise TypeError("minimize() needs an explicit numpy Generator")
        opt = make_optimizer(method, problem, rng, budget=budget, init=init, config=config)
    opt.solve_native()  # compiled engines (CRO with problem.kernel); no-op otherwise
    fun = opt.problem.fun
    ask, tell = opt.ask, opt.tell
    while opt.stop_reason is None:
        try:
            X = ask()
        except RuntimeError:
            if opt.stop_reason is None:
                raise
            break  # defensive: ask() treats the time/target stops as advisory, so no race left
        tell(X, fun(X))
    return opt.result()


register("cro", CRO)
register("ga", GA)
register("pso", PSO)
register("cmaes", CMAES)
register("random", RandomSearch)
