"""Test problems and helpers for the optimizer tests (tests/unit/gcs_planner/optimizers/test_optimizers_contract.py, test_cro.py)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcs_planner.optimizers import Problem
from uavworld.arrays import F64

DIM = 15
ROLL_MAX = np.deg2rad(45.0)
LOWER = -ROLL_MAX * np.ones(DIM)
UPPER = ROLL_MAX * np.ones(DIM)
SHIFT = np.linspace(-0.5, 0.5, DIM)  # optimum inside the box, off-centre


def sphere(X: F64) -> F64:
    """Shifted sphere, minimum 0 at SHIFT; values O(10) over random points (CRO's energy regime)."""
    return 10.0 * ((X - SHIFT) ** 2).sum(axis=1)


def rastrigin(X: F64) -> F64:
    """Shifted, scaled Rastrigin: many local minima (spacing 1/8 rad), minimum 0 at SHIFT."""
    Z = 8.0 * (X - SHIFT)
    return 0.1 * (10.0 * X.shape[1] + (Z**2 - 10.0 * np.cos(2.0 * np.pi * Z)).sum(axis=1))


class CountingFun:
    """Wraps a cost: counts rows, asserts every row is finite and inside the bounds."""

    def __init__(self, fun: Callable[[F64], F64], lower: F64, upper: F64) -> None:
        self.fun, self.lower, self.upper = fun, lower, upper
        self.rows = 0
        self.calls = 0

    def __call__(self, X: F64) -> F64:
        assert X.ndim == 2 and X.shape[1] == self.lower.size, X.shape
        assert np.all(np.isfinite(X))
        assert np.all(X >= self.lower) and np.all(X <= self.upper), "row outside the bounds"
        self.rows += X.shape[0]
        self.calls += 1
        return self.fun(X)


def counting_problem(fun: Callable[[F64], F64] = sphere, lower: F64 = LOWER, upper: F64 = UPPER) -> tuple[Problem, CountingFun]:
    """A Problem whose cost counts evaluations and checks bounds."""
    c = CountingFun(fun, np.asarray(lower, float), np.asarray(upper, float))
    return Problem(c, lower, upper), c
