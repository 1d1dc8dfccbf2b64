"""Particle swarm optimisation baseline (docs/method.md §4), ask/tell.

Global-best PSO in the Clerc-Kennedy constriction form written with inertia
``w = 0.7298`` and ``c1 = c2 = 1.49618``; velocities clamped to ``v_max = 0.2 * range``;
positions clipped at the bounds with the velocity component zeroed there. Synchronous
update: the whole swarm moves, is evaluated, then personal and global bests are updated.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs_planner.optimizers.base import Optimizer, initial_population
from uavworld.arrays import F64

__all__ = ["PSO", "PSOConfig", "pso_move", "pso_velocity"]


@dataclass(frozen=True)
class PSOConfig:
    """PSO parameters.

    Attributes:
        swarm_size: number of particles.
        w: inertia (the constriction factor chi = 0.7298).
        c1: cognitive coefficient (chi * phi1 = 1.49618).
        c2: social coefficient.
        vmax_frac: velocity clamp as a fraction of each variable's range.
    """

    swarm_size: int = 100
    w: float = 0.7298
    c1: float = 1.49618
    c2: float = 1.49618
    vmax_frac: float = 0.2

    def __post_init__(self) -> None:
        if self.swarm_size < 1:
            raise ValueError("swarm_size must be >= 1")
        if self.vmax_frac <= 0:
            raise ValueError("vmax_frac must be > 0")


def pso_velocity(
    v: F64, x: F64, p_best: F64, g_best: F64, w: float, c1: float, c2: float, r1: F64, r2: F64
) -> F64:
    """``v' = w v + c1 r1 (p_best - x) + c2 r2 (g_best - x)`` (element-wise, no clamping).

    Args:
        v: (n, dim) velocities.
        x: (n, dim) positions.
        p_best: (n, dim) personal bests.
        g_best: (dim,) global best.
        w: inertia weight.
        c1: cognitive coefficient.
        c2: social coefficient.
        r1: (n, dim) draws U[0, 1) of the cognitive term.
        r2: (n, dim) draws U[0, 1) of the social term.
    """
    return w * v + c1 * r1 * (p_best - x) + c2 * r2 * (g_best - x)


def pso_move(x: F64, v: F64, lower: F64, upper: F64, vmax: F64) -> tuple[F64, F64]:
    """Clamp ``v`` to ``[-vmax, vmax]``, move, clip at the bounds and zero ``v`` there.

    Returns:
        (x', v') new positions and velocities.
    """
    v = np.clip(v, -vmax, vmax)
    x_new = x + v
    out = (x_new < lower) | (x_new > upper)
    x_new = np.clip(x_new, lower, upper)
    v = np.where(out, 0.0, v)
    return x_new, v


class PSO(Optimizer):
    """Global-best constriction PSO (see module docstring)."""

    name = "pso"
    config_type = PSOConfig
    _init_rows_field = "swarm_size"
    config: PSOConfig

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._x: F64 | None = None
        self._v: F64 | None = None
        self._pb: F64 | None = None
        self._pf: F64 | None = None
        self._gen = 0
        self._vmax = self.config.vmax_frac * self.problem.span
        self._moved: F64 | None = None
        self._moved_v: F64 | None = None

    def _ask(self) -> F64:
        if self._x is None:
            pop = initial_population(self.problem, self.config.swarm_size, self.rng, self._init)
            return pop[: self.remaining_evals]
        assert self._v is not None and self._pb is not None and self._pf is not None
        cfg, p, n = self.config, self.problem, self._x.shape[0]
        g = self._pb[int(np.argmin(self._pf))]
        r1 = self.rng.random(self._x.shape)
        r2 = self.rng.random(self._x.shape)
        v = pso_velocity(self._v, self._x, self._pb, g, cfg.w, cfg.c1, cfg.c2, r1, r2)
        x, v = pso_move(self._x, v, p.lower, p.upper, self._vmax)
        k = min(n, self.remaining_evals)  # a budget-truncated last step moves the first k only
        self._moved, self._moved_v = x[:k], v[:k]
        return x[:k].copy()

    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        self._gen += 1
        if self._x is None:
            self._x = X.copy()
            self._v = self._vmax * (2.0 * self.rng.random(X.shape) - 1.0)
            self._pb, self._pf = X.copy(), f.copy()
            return
        assert self._v is not None and self._pb is not None and self._pf is not None
        assert self._moved is not None and self._moved_v is not None
        k = X.shape[0]
        self._x[:k] = self._moved
        self._v[:k] = self._moved_v
        better = f < self._pf[:k]
        self._pb[:k][better] = X[better]
        self._pf[:k][better] = f[better]

    def _nit(self) -> int:
        return self._gen

    def _info(self) -> Mapping[str, Any]:
        return {"generations": self._gen, "config": self.config}
