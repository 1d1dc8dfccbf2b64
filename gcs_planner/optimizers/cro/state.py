"""CRO's solve state: the molecule container, the energy buffer, the draw pools and the counters.

One :class:`CroState` per solve is shared by CRO's two engines: the Python engine
(:class:`gcs_planner.optimizers.cro.optimizer.CRO`, ask/tell) reads and writes it reaction by reaction,
and the compiled driver (:mod:`gcs_planner.optimizers.cro.native`) loads it into the numba
engine's arrays, runs reactions and stores the result back into it. Neither engine reads the
other's attributes; everything both need is here, with the constants of the solve in
:class:`CroParams`.

Container (Lam & Li 2010, §III): per molecule the structure ``w`` (row of ``X``), ``PE``,
``KE``, ``NumHit``, ``MinHit``, ``MinPE`` and ``MinStruct`` (row of ``minX``); per solve the
central ``buffer``. The per-molecule scalars are Python lists (fast scalar access in the
Python engine's loop); the structures are arrays with spare rows (``ensure_capacity``).

Draws: scalar uniforms and normals come from pools refilled in blocks of :data:`POOL` from the
generator, the leftover kept in front (a numpy call per draw would cost more than the reaction
itself). The compiled engine refills its copy of the pools the same way, which is what makes
the two engines consume the generator identically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_planner.optimizers.cro.config import CROConfig
from uavworld.arrays import F64

__all__ = ["POOL", "CroParams", "CroState"]

#: Uniforms (or normals) drawn per pool refill; ``cro_engine.POOL`` must be equal.
POOL = 2048


@dataclass(frozen=True)
class CroParams:
    """The constants of one solve, derived from :class:`CROConfig` and the dimension.

    Energies are in cost units (Table 1's values times ``energy_unit``).
    """

    mole_coll: float
    alpha: float
    beta: float
    initial_ke: float
    initial_buffer: float
    ke_loss_rate: float
    c1: float
    sigma_all: float  # c1 / sqrt(dim): the all-coordinates neighbourhood step
    sigma_dec: float  # c2 * c1: the decomposition step
    ndec: int  # coordinates changed per decomposition child, ceil(dim / 2)
    reflect: bool
    perturb_one: bool
    dec_gauss: bool

    @classmethod
    def from_config(cls, cfg: CROConfig, dim: int) -> CroParams:
        """The engine's parameters for ``cfg`` on a problem of ``dim`` variables (energies in cost units)."""
        u = float(cfg.energy_unit)
        return cls(
            mole_coll=float(cfg.mole_coll), alpha=float(cfg.alpha), beta=float(cfg.beta) * u,
            initial_ke=float(cfg.initial_ke) * u, initial_buffer=float(cfg.initial_buffer) * u,
            ke_loss_rate=float(cfg.ke_loss_rate), c1=float(cfg.c1), sigma_all=cfg.c1 / math.sqrt(dim),
            sigma_dec=float(cfg.sigma_dec), ndec=(dim + 1) // 2, reflect=cfg.bounds == "reflect",
            perturb_one=cfg.perturb == "one", dec_gauss=cfg.decomp_mode == "gaussian",
        )


@dataclass(eq=False)
class CroState:
    """Everything a CRO solve carries from one reaction to the next (see the module docstring).

    Attributes:
        params: the solve's constants.
        rng: the solve's generator (the pools are refilled from it).
        X, minX: (cap, dim) structures and MinStruct; rows ``0 .. size - 1`` are molecules.
        pe, ke, nh, mh, mpe: PE, KE, NumHit, MinHit and MinPE per molecule.
        buffer: the central energy buffer.
        energy0: total energy right after the initial population (NaN before).
        started: the initial population has been told.
        pool, pos, npool, npos: uniform / normal draw pools and the next unread index.
        counts, accepted: reactions drawn / accepted per kind (on-wall, decomposition,
            inter-molecular, synthesis).
        dec_buffer_used: decompositions that drew on the buffer.
        n_reactions, n_batches: reactions done, and the ask/tell rounds (batches) they took.
        pop_min, pop_max: smallest / largest container size seen.
        exhausted: the next reaction needs more evaluations than are left.
    """

    params: CroParams
    rng: np.random.Generator
    X: F64
    minX: F64
    buffer: float
    pe: list[float] = field(default_factory=list)
    ke: list[float] = field(default_factory=list)
    nh: list[int] = field(default_factory=list)
    mh: list[int] = field(default_factory=list)
    mpe: list[float] = field(default_factory=list)
    energy0: float = math.nan
    started: bool = False
    pool: list[float] = field(default_factory=list)
    pos: int = 0
    npool: list[float] = field(default_factory=list)
    npos: int = 0
    counts: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    accepted: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    dec_buffer_used: int = 0
    n_reactions: int = 0
    n_batches: int = 0
    pop_min: int = 0
    pop_max: int = 0
    exhausted: bool = False

    @classmethod
    def new(cls, cfg: CROConfig, dim: int, rng: np.random.Generator) -> CroState:
        """An empty container with room for ``max(2 pop_size, 8)`` molecules."""
        params = CroParams.from_config(cfg, dim)
        cap = max(2 * cfg.pop_size, 8)
        return cls(params, rng, np.empty((cap, dim)), np.empty((cap, dim)), params.initial_buffer)

    # --- inspection ------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Current number of molecules."""
        return len(self.pe)

    def energy(self) -> float:
        """Total energy ``sum(PE + KE) + buffer`` (constant within one solve)."""
        return math.fsum(self.pe) + math.fsum(self.ke) + self.buffer

    def population(self) -> dict[str, Any]:
        """A copy of the container: structures and every molecule attribute."""
        n = self.size
        return {
            "X": self.X[:n].copy(),
            "PE": np.array(self.pe),
            "KE": np.array(self.ke),
            "NumHit": np.array(self.nh, dtype=np.int64),
            "MinHit": np.array(self.mh, dtype=np.int64),
            "MinPE": np.array(self.mpe),
            "MinStruct": self.minX[:n].copy(),
            "buffer": self.buffer,
        }

    # --- draws -----------------------------------------------------------------------
    def need(self, k: int) -> None:
        """Ensure at least ``k`` uniforms are left in the pool."""
        if self.pos + k > len(self.pool):
            self.pool = self.pool[self.pos :] + self.rng.random(POOL).tolist()
            self.pos = 0

    def need_normal(self, k: int) -> None:
        """Ensure at least ``k`` standard normals are left in the normal pool."""
        if self.npos + k > len(self.npool):
            self.npool = self.npool[self.npos :] + self.rng.standard_normal(POOL).tolist()
            self.npos = 0

    def uniform(self) -> float:
        """One uniform from the pool."""
        self.need(1)
        u = self.pool[self.pos]
        self.pos += 1
        return u

    # --- container -------------------------------------------------------------------
    def start(self, X: F64, f: F64) -> None:
        """The initial population: every molecule with ``InitialKE``, NumHit = MinHit = 0."""
        n = X.shape[0]
        self.ensure_capacity(n)
        self.X[:n] = X
        self.minX[:n] = X
        fl = f.tolist()
        self.pe = list(fl)
        self.ke = [self.params.initial_ke] * n
        self.nh = [0] * n
        self.mh = [0] * n
        self.mpe = list(fl)
        self.started = True
        self.energy0 = self.energy()
        self.pop_min = self.pop_max = n

    def ensure_capacity(self, n: int) -> None:
        """Room for ``n`` molecules (doubling)."""
        cap = self.X.shape[0]
        if n <= cap:
            return
        new = max(n, 2 * cap)
        for name in ("X", "minX"):
            old = getattr(self, name)
            arr = np.empty((new, old.shape[1]))
            arr[:cap] = old
            setattr(self, name, arr)

    def set_molecule(self, i: int, w: F64, pe: float, ke: float) -> None:
        """A fresh molecule in slot ``i``: NumHit = MinHit = 0, MinStruct = w, MinPE = PE."""
        self.X[i] = w
        self.minX[i] = w
        self.pe[i] = pe
        self.ke[i] = ke
        self.nh[i] = 0
        self.mh[i] = 0
        self.mpe[i] = pe

    def add_molecule(self, w: F64, pe: float, ke: float) -> None:
        """A fresh molecule appended to the container (a decomposition's second child)."""
        n = self.size
        self.ensure_capacity(n + 1)
        self.X[n] = w
        self.minX[n] = w
        self.pe.append(pe)
        self.ke.append(ke)
        self.nh.append(0)
        self.mh.append(0)
        self.mpe.append(pe)

    def remove_molecule(self, j: int) -> None:
        """Remove molecule ``j`` by moving the last molecule into its slot (a synthesis)."""
        last = self.size - 1
        floats, ints = (self.pe, self.ke, self.mpe), (self.nh, self.mh)
        if j != last:
            self.X[j] = self.X[last]
            self.minX[j] = self.minX[last]
            for fl in floats:
                fl[j] = fl[last]
            for il in ints:
                il[j] = il[last]
        for lst in (*floats, *ints):
            lst.pop()

    def note_size(self) -> None:
        """Record the container size in ``pop_min`` / ``pop_max``."""
        n = self.size
        if n < self.pop_min:
            self.pop_min = n
        if n > self.pop_max:
            self.pop_max = n
