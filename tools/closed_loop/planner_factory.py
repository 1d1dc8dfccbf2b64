"""Which planner a run flies: the ``module:function`` factory reference and its loader.

A run names its planner by reference (``RunSpec.planner_factory``), not by object, so the spec
stays picklable and a campaign can fly a planner from outside cotrack
(``--planner-factory mypkg.planners:make``). The factory is called as
``factory(method, city_map, rng, config) -> Planner`` with the map alone (never the scenario's
truth), the run's planner generator and the config built by
:func:`tools.closed_loop.planner_config.build_config` (``None``: the factory's defaults).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np

from gcs_planner.contract import Planner
from uavworld.map import CityMap

__all__ = ["DEFAULT_PLANNER_FACTORY", "PlannerFactory", "load_factory"]

#: ``module:function`` of the planner factory ``f(method, city_map, rng, config) -> Planner``.
DEFAULT_PLANNER_FACTORY = "gcs_planner.planning.methods:make_planner"

#: ``factory(method, city_map, rng, config) -> Planner``.
PlannerFactory = Callable[[str, CityMap, np.random.Generator, Any], Planner]


def load_factory(ref: str) -> PlannerFactory:
    """Import the factory ``ref`` (``module:function``).

    Raises:
        ValueError: ``ref`` is not ``module:function``, the module cannot be imported, or it
            has no callable of that name.
    """
    mod_name, sep, attr = ref.partition(":")
    if not sep or not mod_name or not attr:
        raise ValueError(f"planner factory must be 'module:function', got {ref!r}")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ValueError(f"cannot import planner factory module {mod_name!r}: {exc}") from exc
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ValueError(f"{mod_name!r} has no callable {attr!r}")
    return fn  # type: ignore[no-any-return]
