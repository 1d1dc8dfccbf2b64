"""Optimizers behind one ask/tell interface: CRO (Lam & Li 2010), GA, PSO, CMA-ES, random search.

Pure numpy (CMA-ES through the ``cma`` package), no I/O. Typical use::

    from gcs_planner.optimizers import Budget, Problem, minimize
    res = minimize(Problem(cost, lo, hi), "cro", Budget(max_evals=5000), rng, init=pop0)
"""

from gcs_planner.optimizers.base import Budget, Optimizer, OptimizeResult, Problem, StopReason
from gcs_planner.optimizers.cmaes import CMAES, CMAESConfig
from gcs_planner.optimizers.cro.optimizer import CRO, CROConfig
from gcs_planner.optimizers.ga import GA, GAConfig
from gcs_planner.optimizers.pso import PSO, PSOConfig
from gcs_planner.optimizers.random import RandomSearch, RandomSearchConfig
from gcs_planner.optimizers.registry import (
    OPTIMIZERS,
    init_rows,
    make_optimizer,
    minimize,
    register,
)

__all__ = [
    "OPTIMIZERS",
    "Budget",
    "CMAES",
    "CMAESConfig",
    "CRO",
    "CROConfig",
    "GA",
    "GAConfig",
    "OptimizeResult",
    "Optimizer",
    "PSO",
    "PSOConfig",
    "Problem",
    "RandomSearch",
    "RandomSearchConfig",
    "StopReason",
    "init_rows",
    "make_optimizer",
    "minimize",
    "register",
]
