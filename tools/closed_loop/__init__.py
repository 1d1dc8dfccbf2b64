"""The in-process closed loop: the simulator's world and a planner in one process, no sockets.

The library every campaign runs on (``tools.experiment``, ``tools.benchmark``,
``tools.late_start``, ``tools.ablation_cro``, the speed benchmarks), one concept per module:

- :mod:`~tools.closed_loop.run_spec`: what a run is (:class:`RunSpec`, :class:`RunResult`,
  the summary columns, the seed split, the scenario text a spec carries);
- :mod:`~tools.closed_loop.world_adapters`: the world as the planner sees it and the planner's
  commands back (what the MAVLink links do live);
- :mod:`~tools.closed_loop.loop`: the stepping loop (:func:`step_sample`,
  :func:`run_closed_loop`, :func:`run_one`) and its truth-row convention;
- :mod:`~tools.closed_loop.planner_factory`: which planner a run flies (``module:function``);
- :mod:`~tools.closed_loop.planner_config`: ``--set`` overrides of the planner's config;
- :mod:`~tools.closed_loop.convergence`: the convergence study's per-decision re-solves;
- :mod:`~tools.closed_loop.csv_rows`: result rows as CSV text, in the campaigns' number format.
"""

from __future__ import annotations

from tools.closed_loop.convergence import (
    lead_rows,
    make_convergence_hook,
    plans_by_sysid,
    shared_initial_rows,
)
from tools.closed_loop.csv_rows import format_cell, rows_to_csv
from tools.closed_loop.loop import DecisionHook, run_closed_loop, run_one, sample_ticks, step_sample
from tools.closed_loop.planner_config import apply_overrides, build_config
from tools.closed_loop.planner_factory import DEFAULT_PLANNER_FACTORY, PlannerFactory, load_factory
from tools.closed_loop.run_spec import (
    SUMMARY_COLUMNS,
    RunResult,
    RunSpec,
    read_scenario_text,
    seed_streams,
)
from tools.closed_loop.world_adapters import (
    WindReports,
    apply_airspeed_commands,
    apply_gimbal_commands,
    apply_roll_commands,
    camera_fixes,
    detection_to_fix,
    oracle_fixes,
    uav_observations,
)

__all__ = [
    "DEFAULT_PLANNER_FACTORY",
    "SUMMARY_COLUMNS",
    "DecisionHook",
    "PlannerFactory",
    "RunResult",
    "RunSpec",
    "WindReports",
    "apply_airspeed_commands",
    "apply_gimbal_commands",
    "apply_overrides",
    "apply_roll_commands",
    "build_config",
    "camera_fixes",
    "detection_to_fix",
    "format_cell",
    "lead_rows",
    "load_factory",
    "make_convergence_hook",
    "oracle_fixes",
    "plans_by_sysid",
    "read_scenario_text",
    "rows_to_csv",
    "run_closed_loop",
    "run_one",
    "sample_ticks",
    "seed_streams",
    "shared_initial_rows",
    "step_sample",
    "uav_observations",
]
