"""Planner configuration overrides from the command line (``--set cro.c1=0.3``, ``--max-evals``).

The planner factory's module may expose ``default_config(method, city_map)`` returning a
(nested) frozen dataclass; what a ``KEY=VALUE`` override means (and its grammar) is
:mod:`gcs_planner.planning.config_overrides`, which ``gcs-planner --set`` uses too.

With no overrides and the wall-clock guard kept, the factory receives ``config=None`` (its own
defaults).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Sequence
from typing import Any

from gcs_planner.planning.config_overrides import apply_overrides
from uavworld.map import CityMap

__all__ = ["apply_overrides", "build_config"]


def build_config(
    factory_ref: str, method: str, city_map: CityMap, overrides: Sequence[tuple[str, Any]],
    *, time_guard: bool = True,
) -> Any:
    """The ``config`` argument for the planner factory: ``None`` or the overridden default.

    Args:
        factory_ref: ``module:function`` of the factory; its module's ``default_config`` is used.
        method: the run's method (method-scoped keys for other methods are skipped).
        city_map: the map the planner is given (``Scenario.map``; never the scenario's truth).
        overrides: ``(key, value)`` pairs.
        time_guard: keep the planner's wall-clock guard per solve. When False and the config
            has a ``max_time_s`` field, it is set to None *before* the overrides (so
            ``--set max_time_s=...`` still wins): solves then stop on evaluations only, and a
            run is the same on any machine, under any load and with any worker count.
    """
    module = importlib.import_module(factory_ref.partition(":")[0])
    default = getattr(module, "default_config", None)
    if default is None:
        if overrides:
            raise ValueError(f"{factory_ref}: module has no default_config(method, scenario); cannot apply --set")
        return None
    cfg = default(method, city_map)
    if (not time_guard and dataclasses.is_dataclass(cfg) and not isinstance(cfg, type)
            and "max_time_s" in {f.name for f in dataclasses.fields(cfg)}):
        cfg = dataclasses.replace(cfg, max_time_s=None)
    elif not overrides:
        return None
    return apply_overrides(cfg, overrides, method)
