"""Seed splitting: one run seed, independent generators for every consumer (pure).

A run seed ``K`` is split once with :class:`numpy.random.SeedSequence` into two children:
child 0 seeds the simulated world (target route, detection noise, wind estimate noise, link
impairments), child 1 the ground station's planner. The in-process experiments
(``tools.closed_loop``), the demo launcher (``tools.demo``) and the ground station
(``gcs_planner.planner_worker``) all use these functions, so the same seed gives the same
world and the same planner draws in every mode.
"""

from __future__ import annotations

import numpy as np

__all__ = ["WORLD_STREAMS", "planner_rng", "run_seed_children", "world_seed_for", "world_streams"]

#: Named streams spawned from a world seed, in spawn order (do not reorder: it changes runs).
WORLD_STREAMS = ("route", "detect", "spare", "wind", "link")


def run_seed_children(seed: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """(world, planner) children of ``SeedSequence(seed)``."""
    world_ss, planner_ss = np.random.SeedSequence(int(seed)).spawn(2)
    return world_ss, planner_ss


def world_seed_for(seed: int) -> int:
    """The simulator's integer world seed for run seed ``seed`` (``sim-vehicle --seed``)."""
    world_ss, _ = run_seed_children(seed)
    return int(world_ss.generate_state(1, dtype=np.uint32)[0])


def planner_rng(seed: int) -> np.random.Generator:
    """The ground station planner's generator for run seed ``seed``."""
    return np.random.default_rng(run_seed_children(seed)[1])


def world_streams(world_seed: int | np.random.SeedSequence) -> dict[str, np.random.Generator]:
    """Independent generators for the world's random sources (:data:`WORLD_STREAMS`).

    The first three children are those the simulator always used (``route``, ``detect``,
    ``spare``); later names are spawned after them, so adding a stream keeps old runs.
    """
    ss = world_seed if isinstance(world_seed, np.random.SeedSequence) else np.random.SeedSequence(world_seed)
    children = ss.spawn(len(WORLD_STREAMS))
    return {name: np.random.default_rng(c) for name, c in zip(WORLD_STREAMS, children, strict=True)}
