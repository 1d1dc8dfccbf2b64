"""The planner factory every front end uses: method names, their default configs, the planner.

``gcs-planner --method``, the worker (:mod:`gcs_planner.planner_worker`) and the tools build a
planner with :func:`make_planner` from :func:`default_config` (what ``--set`` overrides apply
to). The RHC methods (``cro|ga|pso|cmaes|random``) are :class:`gcs_planner.planning.rhc.RhcPlanner`
solved by that optimizer; ``lgvf`` is the guidance-field baseline
(:class:`gcs_planner.planning.lgvf.LgvfPlanner`), which needs no optimizer.

The planners (and numba behind them) are imported when a planner or a config is built, not
with this module, so the CLI can check ``--method`` against :data:`METHODS` without loading them.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from uavworld.map import CityMap

if TYPE_CHECKING:
    from gcs_planner.planning.lgvf import LgvfPlanner
    from gcs_planner.planning.rhc import PlannerConfig, RhcPlanner

__all__ = ["CRO_ENERGY_UNIT", "METHODS", "default_config", "make_planner"]

#: Methods the factory knows; "lgvf" needs no optimizer.
METHODS = ("cro", "ga", "pso", "cmaes", "lgvf", "random")

#: [ours] CRO's energy unit for the planner's cost (``CROConfig.energy_unit``): Table 1's
#: energies (InitialKE 200, beta 10, buffer 0) are read in units of 100 cost units, i.e. one
#: unit of energy = the penalty P = 100 of one step with the target unseen (``CostConfig``).
#: The paper gives neither the cost's constants nor its scale, and CRO is the only one of the
#: optimizers whose behaviour depends on that scale (GA, PSO, CMA-ES and random search compare
#: costs only), so this changes CRO alone. Chosen with ``python -m tools.ablation_cro`` (the same
#: decisions re-solved with every unit; docs/results/design-notes.md, "CRO's energy unit").
#: ``--set cro.energy_unit=1`` gives Table 1 in raw cost units.
CRO_ENERGY_UNIT = 100.0


def default_config(method: str, city_map: CityMap) -> PlannerConfig:
    """The default config for ``method`` on ``city_map`` (what ``--set`` overrides apply to).

    The sample time comes from the map; the target's speed is not known to the ground
    station (the estimator's ``nominal_speed_mps`` is its own setting, default 15 m/s, that only
    bounds the predicted speed at 1.5x); the optimizer field holds that optimizer's default
    config so its fields can be overridden by name. CRO's default is Table 1 with
    ``energy_unit = CRO_ENERGY_UNIT`` (see that constant).
    """
    from gcs_planner.optimizers import OPTIMIZERS, CROConfig
    from gcs_planner.planning.rhc import PlannerConfig
    from gcs_planner.tracking.estimator import EstimatorConfig

    ts = city_map.timing.sample_time_s
    opt_cfg: object | None = None
    cfg_type = OPTIMIZERS[method].config_type if method in OPTIMIZERS else object
    if cfg_type is not object:
        opt_cfg = cfg_type()
        if isinstance(opt_cfg, CROConfig):
            opt_cfg = dataclasses.replace(opt_cfg, energy_unit=CRO_ENERGY_UNIT)
    return PlannerConfig(
        sample_time_s=ts,
        max_time_s=0.8 * ts,
        estimator=EstimatorConfig(sample_time_s=ts),
        optimizer=opt_cfg,
    )


def make_planner(method: str, city_map: CityMap, rng: np.random.Generator,
                 config: PlannerConfig | None = None) -> RhcPlanner | LgvfPlanner:
    """Build the planner for ``method`` (``cro|ga|pso|cmaes|random`` RHC, or ``lgvf``).

    Args:
        method: planner method.
        city_map: the map (buildings, sample time); never the simulator's scenario truth
            (the wind comes in ``UavObs``, the target only through the camera fixes).
        rng: the planner's seeded generator.
        config: settings; None gives :func:`default_config`.

    Raises:
        KeyError: an unknown method.
    """
    from gcs_planner.optimizers import OPTIMIZERS
    from gcs_planner.planning.lgvf import LgvfPlanner
    from gcs_planner.planning.rhc import RhcPlanner
    from gcs_planner.tracking.estimator import TargetEstimator

    cfg = config if config is not None else default_config(method, city_map)
    if method == "lgvf":
        return LgvfPlanner(city_map, cfg.lgvf, estimator=TargetEstimator(cfg.estimator),
                           horizon_steps=cfg.horizon_steps, sample_time_s=cfg.sample_time_s, search=cfg.search,
                           cost_config=dataclasses.replace(cfg.cost, terminal_hold_steps=0))
    if method not in OPTIMIZERS:
        raise KeyError(f"unknown planner method {method!r}; known: {sorted(set(OPTIMIZERS) | {'lgvf'})}")
    return RhcPlanner(method, city_map, rng, cfg)
