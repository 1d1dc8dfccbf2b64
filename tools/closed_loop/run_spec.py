"""What one closed-loop run is: its spec, its result, its seeds and its scenario text.

A :class:`RunSpec` is everything a run needs and nothing else, picklable, so it can travel to a
worker process or a Dask worker that shares no files with the driver: the scenario's TOML text
(not a path), the method, the seed, the options. A :class:`RunResult` is what comes back: one
``summary.csv`` row (:data:`SUMMARY_COLUMNS` first), the truth log's text and the per-decision
rows.

Seeding (:func:`seed_streams`): one ``np.random.SeedSequence(seed)`` is spawned into a world
stream and a planner stream (:mod:`uavworld.seeding`). The world stream yields the integer world
seed (``World(scenario, seed=...)``: target route and detection noise); the planner gets
``default_rng(planner_stream)``. So the same seed gives the same run, and every method sees the
same world for the same seed, in-process or live (``tools.demo`` splits seeds the same way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from sim_vehicle.scenario import BUILTIN_SCENARIOS, Scenario, load_scenario, parse_scenario
from tools.closed_loop.acquisition import TARGET_ORIGINS
from tools.closed_loop.planner_factory import DEFAULT_PLANNER_FACTORY
from uavworld.seeding import planner_rng, world_seed_for

__all__ = ["SUMMARY_COLUMNS", "RunResult", "RunSpec", "read_scenario_text", "seed_streams"]

#: Leading columns of ``summary.csv`` (the contract the reports read); extra columns follow.
SUMMARY_COLUMNS = (
    "scenario",
    "method",
    "seed",
    "visible_s",
    "min_sep_m",
    "max_sep_m",
    "decision_ms_p50",
    "decision_ms_p95",
    "nfev_per_decision",
)


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, picklable (it travels to worker processes and Dask workers).

    Attributes:
        scenario_toml: the scenario file's text (so remote workers need no shared files).
        scenario_name: label used in output names (the scenario's ``name``).
        method: planner method name passed to the factory (cro, ga, pso, cmaes, lgvf, ...).
        seed: run seed (see the module docstring).
        duration_s: sim duration; ``None`` = the scenario's ``timing.duration_s``.
        planner_factory: ``module:function`` building the planner
            (:mod:`tools.closed_loop.planner_factory`).
        config: planner configuration overrides as ``((dotted.key, value), ...)``; the
            factory-side translation is done by :mod:`tools.closed_loop.planner_config`.
        convergence_at: decision instants (s) at which the convergence study re-solves the
            planner's problem with every optimizer (empty = off).
        convergence_methods: optimizers compared in the convergence study.
        convergence_reps: independent optimizer seeds per optimizer in that study.
        time_guard: keep the planner's per-solve wall-clock guard (default off: solves stop
            on their evaluation budget only, so results do not depend on machine load).
        planner_method: for a variant (``--variant LABEL=BASE:...``), the factory's method;
            ``method`` is then the label used in outputs.
        roll_lag_s: hidden first-order lag of the vehicles' roll response, seconds (0: the
            planner's model exactly); ``World(..., roll_lag_s=...)``.
        turn_gain: hidden turn gain of the vehicles (1: the paper's coordinated turn; ArduPlane
            SITL's airframe turns at ~0.7); ``World(..., turn_gain=...)``.
        oracle_fixes: a DIAGNOSTIC, never a result: the planner gets a noise-free fix of the true
            target at every report instant, seen or not
            (:func:`tools.closed_loop.world_adapters.oracle_fixes`), so it always knows where the
            target is and how fast it moves, but not where it will go. What such a planner still
            loses is lost to geometry, the horizon and occlusion, not to estimation or search.
        identify: run the ground station's online roll identification and separation margins
            (:class:`gcs_planner.fleet.roll_tracker.RollTracker`) in the loop.
        identify_config: ``((field, value), ...)`` overrides of its ``RollTrackConfig``.
        join_at_s: the ground station joins at this sim time; the fleet loiters on its own
            until then (:mod:`tools.closed_loop.acquisition`; 0: it starts with the world).
        target_origin: "scenario" (the file's target start) or "uniform" (drawn on the drivable
            ground, independently of the fleet's starts; adds the acquisition figures).
        acquisition: add the acquisition figures (time to first fix, re-acquisitions) to the
            summary (always with ``join_at_s`` > 0 or a "uniform" target start).
    """

    scenario_toml: str
    scenario_name: str
    method: str
    seed: int
    duration_s: float | None = None
    planner_factory: str = DEFAULT_PLANNER_FACTORY
    config: tuple[tuple[str, Any], ...] = ()
    convergence_at: tuple[float, ...] = ()
    convergence_methods: tuple[str, ...] = ("cro", "ga", "pso", "cmaes")
    convergence_reps: int = 1
    time_guard: bool = False
    planner_method: str | None = None
    roll_lag_s: float = 0.0
    turn_gain: float = 1.0
    oracle_fixes: bool = False
    identify: bool = False
    identify_config: tuple[tuple[str, float], ...] = ()
    join_at_s: float = 0.0
    target_origin: str = "scenario"
    acquisition: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.roll_lag_s) and self.roll_lag_s >= 0.0):
            raise ValueError(f"roll_lag_s must be a finite number >= 0, got {self.roll_lag_s!r}")
        if not (math.isfinite(self.join_at_s) and self.join_at_s >= 0.0):
            raise ValueError(f"join_at_s must be a finite number >= 0, got {self.join_at_s!r}")
        if self.target_origin not in TARGET_ORIGINS:
            raise ValueError(f"target_origin must be 'scenario' or 'uniform', got {self.target_origin!r}")
        if not (math.isfinite(self.turn_gain) and 0.0 < self.turn_gain <= 2.0):
            raise ValueError(f"turn_gain must be in (0, 2], got {self.turn_gain!r}")

    @property
    def base_method(self) -> str:
        """The planner method built by the factory (``method`` is the label of a variant)."""
        return self.planner_method or self.method

    @property
    def run_name(self) -> str:
        """``<scenario>_<method>_seed<k>``: the stem of the run's output files."""
        return f"{self.scenario_name}_{self.method}_seed{self.seed}"

    def scenario(self) -> Scenario:
        """The scenario parsed from :attr:`scenario_toml` (truth sections included: the world's)."""
        return parse_scenario(self.scenario_toml, source=f"<{self.scenario_name}>",
                              default_name=self.scenario_name)


@dataclass(frozen=True)
class RunResult:
    """What a run returns to the campaign driver (plain data, picklable).

    Attributes:
        spec: the run's spec.
        summary: one ``summary.csv`` row (:data:`SUMMARY_COLUMNS` first, extras after).
        truth_csv: the run's truth log, exactly the ``sim-vehicle --truth-log`` format.
        decisions: one dict per decision (``t, cost, nfev, solve_ms, ...``).
        convergence: convergence-study rows (``t, optimizer, rep, nfev, best_cost``).
    """

    spec: RunSpec
    summary: dict[str, Any]
    truth_csv: str
    decisions: list[dict[str, Any]] = field(default_factory=list)
    convergence: list[dict[str, Any]] = field(default_factory=list)


def seed_streams(seed: int) -> tuple[int, np.random.Generator]:
    """Split a run seed into (integer world seed, planner generator) via one SeedSequence."""
    return world_seed_for(seed), planner_rng(seed)


def read_scenario_text(name_or_path: str) -> tuple[str, str]:
    """(scenario name, TOML text) of a built-in name or a file path, validated by loading it.

    Raises:
        ValueError: (``ScenarioError``) for a missing or malformed scenario.
    """
    sc = load_scenario(name_or_path)
    if name_or_path in BUILTIN_SCENARIOS:
        text = (resources.files("uavworld") / "scenarios" / f"{name_or_path}.toml").read_text(encoding="utf-8")
    else:
        text = Path(name_or_path).read_text(encoding="utf-8")
    return sc.name, text
