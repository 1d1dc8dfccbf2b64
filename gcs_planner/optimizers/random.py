"""Uniform random search in the box: the reference every optimizer must beat (contract tests)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gcs_planner.optimizers.base import Optimizer, initial_population
from uavworld.arrays import F64

__all__ = ["RandomSearch", "RandomSearchConfig"]


@dataclass(frozen=True)
class RandomSearchConfig:
    """Random search settings.

    Attributes:
        batch_size: rows per ask (the first batch is the initial population, ``init`` first).
    """

    batch_size: int = 100

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")


class RandomSearch(Optimizer):
    """Samples uniformly in the bounds; the first batch holds the caller's ``init`` rows."""

    name = "random"
    config_type = RandomSearchConfig
    _init_rows_field = "batch_size"
    config: RandomSearchConfig

    def _ask(self) -> F64:
        k = min(self.config.batch_size, self.remaining_evals)
        if self.n_tell == 0:
            return initial_population(self.problem, self.config.batch_size, self.rng, self._init)[:k]
        p = self.problem
        return p.lower + p.span * self.rng.random((k, p.dim))

    def _tell(self, X: F64, f: F64, fl: list[float]) -> None:
        pass

    def _info(self) -> Mapping[str, Any]:
        return {"batch_size": self.config.batch_size}
