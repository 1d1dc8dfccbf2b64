"""CRO configuration: the seed's Table 1 as defaults, plus the documented [ours] choices.

Table 1 -> Lam & Li names (docs/method.md §2): KELossRate 0.2,
MoleColl 0.3, initial buffer 0, InitialKE 200, PopSize 100, alpha 500 (decomposition when
NumHit - MinHit > alpha), B = beta 10 (synthesis when both KE <= beta). ``c1`` and ``c2``
are not defined by the paper; our reading: c1 = 0.15 rad is the standard deviation of the
on-wall / inter-molecular Gaussian step, c2 = 2.5 the ratio of the decomposition step to
it (sigma_dec = 0.375 rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["CROConfig"]


@dataclass(frozen=True)
class CROConfig:
    """CRO parameters; defaults are the seed's Table 1 (mapped in docs/method.md §2).

    Attributes:
        pop_size: initial PopSize (the population varies during the run).
        ke_loss_rate: KELossRate; on-wall ``q ~ U[ke_loss_rate, 1]``.
        mole_coll: MoleColl, probability of an inter-molecular reaction.
        initial_ke: InitialKE, every molecule's KE at start (cost units).
        initial_buffer: the buffer at start.
        energy_unit: [ours] the cost units in one unit of CRO energy: ``initial_ke``,
            ``initial_buffer`` and ``beta`` are multiplied by it, which is exactly CRO on the
            cost divided by ``energy_unit`` (every reaction's bookkeeping is homogeneous of
            degree one in energy). Only CRO reads it.
        alpha: decomposition threshold, ``NumHit - MinHit > alpha``.
        beta: synthesis threshold (Table 1's "B"), both ``KE <= beta``.
        c1: [ours] sigma of the on-wall / inter-molecular Gaussian step, in decision units
            (rad for roll plans).
        c2: [ours] ratio of the decomposition step to ``c1`` (``sigma_dec = c2 * c1``).
        perturb: ``"one"`` coordinate per step (RCCRO) or ``"all"`` coordinates.
        decomp_mode: ``"gaussian"`` (step ``c2 * c1``) or ``"uniform"`` new values for the
            changed half of the coordinates.
        bounds: ``"reflect"`` (then clip) or ``"clip"``.
        max_batch: most reactions per ``ask()`` (1 = strictly one reaction per round).
            Python engine only; the compiled engine is sequential.
        engine: ``"auto"`` (the compiled engine when the problem carries a compiled
            ``kernel`` and no reaction hook is set, else Python), ``"python"`` (the
            reference ask/tell engine) or ``"compiled"`` (error without a kernel). The
            compiled engine is the same process as the Python one with ``max_batch=1`` and
            gives bit-identical results for one seed (same reactions, same draws).
    """

    pop_size: int = 100
    ke_loss_rate: float = 0.2
    mole_coll: float = 0.3
    initial_ke: float = 200.0
    initial_buffer: float = 0.0
    energy_unit: float = 1.0
    alpha: float = 500.0
    beta: float = 10.0
    c1: float = 0.15
    c2: float = 2.5
    perturb: Literal["one", "all"] = "one"
    decomp_mode: Literal["gaussian", "uniform"] = "gaussian"
    bounds: Literal["reflect", "clip"] = "reflect"
    max_batch: int = 64
    engine: Literal["auto", "python", "compiled"] = "auto"

    def __post_init__(self) -> None:
        if self.pop_size < 1:
            raise ValueError("pop_size must be >= 1")
        if not 0.0 <= self.ke_loss_rate <= 1.0:
            raise ValueError("ke_loss_rate must be in [0, 1]")
        if not 0.0 <= self.mole_coll <= 1.0:
            raise ValueError("mole_coll must be in [0, 1]")
        if self.initial_ke < 0 or self.initial_buffer < 0:
            raise ValueError("initial_ke and initial_buffer must be >= 0")
        if not (self.energy_unit > 0 and self.energy_unit < float("inf")):
            raise ValueError("energy_unit must be a finite number > 0")
        if self.c1 <= 0 or self.c2 <= 0:
            raise ValueError("c1 and c2 must be > 0")
        if self.perturb not in ("one", "all"):
            raise ValueError(f"perturb must be 'one' or 'all', got {self.perturb!r}")
        if self.decomp_mode not in ("gaussian", "uniform"):
            raise ValueError(f"decomp_mode must be 'gaussian' or 'uniform', got {self.decomp_mode!r}")
        if self.bounds not in ("reflect", "clip"):
            raise ValueError(f"bounds must be 'reflect' or 'clip', got {self.bounds!r}")
        if self.max_batch < 1:
            raise ValueError("max_batch must be >= 1")
        if self.engine not in ("auto", "python", "compiled"):
            raise ValueError(f"engine must be 'auto', 'python' or 'compiled', got {self.engine!r}")

    @property
    def sigma_dec(self) -> float:
        """Decomposition step, ``c2 * c1``."""
        return self.c2 * self.c1
