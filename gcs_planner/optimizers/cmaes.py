"""CMA-ES through the ``cma`` package (pinned 4.5.0) as an outside reference, ask/tell.

Same contract as the other optimizers: the initial population (``init`` rows first, the
rest uniform, ``init_size`` rows, counted in the budget) is evaluated first, and CMA-ES
starts from its best row with ``sigma0 = sigma0_frac * range`` (variables are scaled to
[0, 1] by cma's ``scaling_of_variables`` so one sigma fits every coordinate). Bounds go
through ``cma.BoundTransform`` (every asked point is feasible); a final clip only guards
against round-off, and cma is told its own points with the costs of the (identical)
clipped ones. If cma's own termination criteria fire before the budget is spent it is
restarted from the best point so far (``info["restarts"]``).

Randomness: pycma's ``seed`` option reseeds the *global* ``np.random`` and its sampler
draws from ``np.random.randn`` by default. Here cma's normal draws come from the
optimizer's Generator through cma's ``randn`` option and ``seed`` is disabled (NaN), so
cma neither reseeds nor reads the global stream (checked for 4.5.0, restarts and
BoundTransform included: ``tests/unit/gcs_planner/optimizers/test_optimizers_contract.py`` asserts the global
state is untouched and the result independent of it). ``isolate_global_rng=True`` adds a
second guard: every call into cma then runs with a private legacy ``np.random`` state
(seeded from the Generator) swapped in and the caller's state restored afterwards; it is
off by default because ``get_state``/``set_state`` cost time on every call
(docs/results/design-notes.md).
Output is silenced (``verbose=-9``) and no data files are written (``verb_log=0``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.optimizers.base import Optimizer, StopReason, initial_population
from uavworld.arrays import F64

__all__ = ["CMAES", "CMAESConfig"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CMAESConfig:
    """CMA-ES parameters.

    Attributes:
        init_size: rows of the initial population evaluated before CMA-ES starts.
        popsize: lambda; None for cma's default ``4 + 3 ln(dim)``.
        sigma0_frac: initial step size as a fraction of each variable's range.
        restart: restart from the best point when cma's own stop criteria fire.
        isolate_global_rng: swap a private global ``np.random`` state in around every cma call.
    """

    init_size: int = 100
    popsize: int | None = None
    sigma0_frac: float = 0.3
    restart: bool = True
    isolate_global_rng: bool = False

    def __post_init__(self) -> None:
        if self.init_size < 1:
            raise ValueError("init_size must be >= 1")
        if self.popsize is not None and self.popsize < 2:
            raise ValueError("popsize must be >= 2 or None")
        if not self.sigma0_frac > 0:
            raise ValueError("sigma0_frac must be > 0")


class CMAES(Optimizer):
    """CMA-ES (pycma) behind the common ask/tell interface (see module docstring)."""

    name = "cmaes"
    config_type = CMAESConfig
    _init_rows_field = "init_size"
    config: CMAESConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        seed = int(self.rng.integers(0, 2**32 - 1))
        self._np_state = np.random.RandomState(seed).get_state()
        self._es: Any = None
        self._started = False
        self._asked: list[Any] | None = None
        self._gen = 0
        self._restarts = 0
        self._converged = False
        self._last_stop: dict[str, Any] = {}

    @contextmanager
    def _private_global_rng(self) -> Iterator[None]:
        """Run a block with cma's private ``np.random`` state; restore the caller's after."""
        if not self.config.isolate_global_rng:
            yield
            return
        saved = np.random.get_state()
        np.random.set_state(self._np_state)
        try:
            yield
        finally:
            self._np_state = np.random.get_state()
            np.random.set_state(saved)

    def _randn(self, *shape: int) -> F64:
        return self.rng.standard_normal(shape)

    def _new_es(self, x0: F64) -> None:
        # cma is imported when a CMA-ES run starts: it imports matplotlib and scipy.stats (~0.9 s),
        # which every other method (and the ground station's start-up) does without.
        import cma

        p = self.problem
        span = p.span
        opts = {
            "bounds": [list(p.lower / span), list(p.upper / span)],
            "BoundaryHandler": cma.BoundTransform,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "verb_time": False,
            "randn": self._randn,
            "seed": math.nan,
            "maxfevals": math.inf,
        }
        if self.config.popsize is not None:
            opts["popsize"] = self.config.popsize
        # Optimise y = x / span so one sigma (sigma0_frac) suits every coordinate.
        with self._private_global_rng():
            self._es = cma.CMAEvolutionStrategy(list(x0 / span), self.config.sigma0_frac, opts)

    def _ask(self) -> F64:
        if not self._started:
            pop = initial_population(self.problem, self.config.init_size, self.rng, self._init)
            return pop[: self.remaining_evals]
        with self._private_global_rng():
            sols = self._es.ask()
        self._asked = sols
        Y = np.array(sols, dtype=np.float64) * self.problem.span
        np.clip(Y, self.problem.lower, self.problem.upper, out=Y)
        return Y[: self.remaining_evals]

    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        if not self._started:
            self._started = True
            self._gen += 1
            self._new_es(X[int(np.argmin(f))])
            return
        sols, self._asked = self._asked, None
        assert sols is not None
        self._gen += 1
        if len(fl) < len(sols):
            return  # budget-truncated last generation: cma needs the full population
        with self._private_global_rng():
            self._es.tell(sols, fl)
            stop = dict(self._es.stop())
        if stop:
            self._last_stop = stop
            if self.config.restart and self.remaining_evals > 0:
                self._restarts += 1
                logger.debug("cma stopped (%s); restart %d from the best point", stop, self._restarts)
                self._new_es(self._best_x)
            else:
                self._converged = True

    def _own_stop(self) -> str | None:
        return StopReason.CONVERGED if self._converged else None

    def _nit(self) -> int:
        return self._gen

    def _info(self) -> Mapping[str, Any]:
        return {
            "generations": self._gen,
            "restarts": self._restarts,
            "cma_stop": dict(self._last_stop),
            "popsize": None if self._es is None else self._es.popsize,
            "config": self.config,
        }
