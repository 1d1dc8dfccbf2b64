"""Scenario files: a city map plus the simulator's truth (wind, target, UAV starts).

A scenario is one TOML file and part of cotrack's public interface (``docs/scenario-format.md``).
Every command accepts either the name of a built-in scenario (``urban1``, ``urban2``) or a
path to such a file. The file has two kinds of sections:

- the **map** (``name``, ``[origin]``, ``[area]``, ``[timing]``, ``[sensor]``, ``[vehicle]``,
  ``[[buildings]]``), read by both processes through :mod:`uavworld.map`;
- the **truth** (``[wind]``, ``[target]``, ``[[uavs]]``), read only here, by the simulator.
  The ground station never sees these sections: it estimates the wind from the vehicles'
  ``WIND`` messages and the target from their camera reports.

Truth sections (optional keys show their default)::

    [wind]     east_mps = 0, north_mps = 0   # optional steady wind
               estimate_noise_mps = 0.5      # 1-sigma noise of the vehicles' WIND estimate
               estimate_settle_s = 5         # time constant of the estimate's convergence
    [target]   speed_mps = 15, route_seed = 0, start_x, start_y (optional),
               street_margin_m = 10, min_leg_m = 150, max_leg_m = 500,
               behaviour = "steady"          # or "evasive" (sim_vehicle.target), which reads
               speed_min_mps, speed_max_mps, speed_hold_s, stop_probability, stop_s,
               uturn_probability             # (optional; defaults in sim_vehicle.target)
    [[uavs]]   x, y, heading_deg          # one table per UAV (start state)

A broken file raises :class:`ScenarioError` (a :class:`uavworld.map.MapError`) whose message
names the file, the key and what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavworld.map import (
    BUILTIN_SCENARIOS,
    Area,
    CityMap,
    MapError,
    Origin,
    SensorConfig,
    TimingConfig,
    VehicleConfig,
    field_names,
    map_from_tables,
    map_to_toml,
    section_values,
)
from uavworld.scenario_file import TableReader, parse_tables, read_scenario_text, toml_text

__all__ = [
    "BUILTIN_SCENARIOS",
    "Area",
    "CityMap",
    "Origin",
    "Scenario",
    "ScenarioError",
    "SensorConfig",
    "TargetConfig",
    "TimingConfig",
    "UavStart",
    "VehicleConfig",
    "WindConfig",
    "load_scenario",
    "parse_scenario",
    "scenario_to_toml",
]

#: Scenario errors are map errors (one exception type for a broken file, whoever reads it).
ScenarioError = MapError


@dataclass(frozen=True)
class WindConfig:
    """Steady wind (truth) and how well the vehicles' onboard estimate of it tracks it."""

    east_mps: float = 0.0
    north_mps: float = 0.0
    estimate_noise_mps: float = 0.5
    estimate_settle_s: float = 5.0


@dataclass(frozen=True)
class TargetConfig:
    """``[target]``: the ground target's route and speed (truth; ``sim_vehicle.target``).

    Attributes:
        speed_mps: ground speed (the nominal speed of an evasive target), m/s.
        route_seed: seed of the random route, combined with the run's world seed.
        start_x: start east, m (with ``start_y``; None: a random free point).
        start_y: start north, m.
        street_margin_m: clearance the route keeps from every building, m.
        min_leg_m: least distance between consecutive random waypoints, m.
        max_leg_m: largest distance between consecutive random waypoints, m.
        behaviour: ``"steady"`` or ``"evasive"``; the evasive keys below are None for the
            defaults of ``sim_vehicle.target``.
        speed_min_mps: least evasive speed, m/s.
        speed_max_mps: largest evasive speed, m/s.
        speed_hold_s: each evasive speed is held U[0.5, 1.5] x this, s.
        stop_probability: probability that a new evasive speed is a stop.
        stop_s: a stop lasts U[0.5, 1.5] x this, s.
        uturn_probability: probability of a U-turn at a waypoint.
    """

    speed_mps: float = 15.0
    route_seed: int = 0
    start_x: float | None = None
    start_y: float | None = None
    street_margin_m: float = 10.0
    min_leg_m: float = 150.0
    max_leg_m: float = 500.0
    behaviour: str = "steady"
    speed_min_mps: float | None = None
    speed_max_mps: float | None = None
    speed_hold_s: float | None = None
    stop_probability: float | None = None
    stop_s: float | None = None
    uturn_probability: float | None = None


@dataclass(frozen=True)
class UavStart:
    """One ``[[uavs]]`` table: a UAV's start position (local ENU, m) and heading (deg from north)."""

    x: float
    y: float
    heading_deg: float


@dataclass(frozen=True)
class Scenario:
    """A whole scenario: the map both processes know, and the truth only the simulator knows."""

    map: CityMap
    wind: WindConfig
    target: TargetConfig
    uavs: tuple[UavStart, ...]

    # The map's fields, for the simulator's convenience.
    @property
    def name(self) -> str:
        """The map's name."""
        return self.map.name

    @property
    def origin(self) -> Origin:
        """The map's geodetic origin."""
        return self.map.origin

    @property
    def area(self) -> Area:
        """The map's area."""
        return self.map.area

    @property
    def timing(self) -> TimingConfig:
        """The map's timing."""
        return self.map.timing

    @property
    def sensor(self) -> SensorConfig:
        """The camera every vehicle carries."""
        return self.map.sensor

    @property
    def vehicle(self) -> VehicleConfig:
        """The nominal vehicle limits."""
        return self.map.vehicle

    @property
    def buildings(self) -> NDArray[np.float64]:
        """(B, 5) boxes: x_min, y_min, x_max, y_max, height (m)."""
        return self.map.buildings

    @property
    def source(self) -> str:
        """Where the scenario was read from (a path, ``builtin:NAME``, ...)."""
        return self.map.source

    @property
    def n_uavs(self) -> int:
        """Number of ``[[uavs]]`` starts (the default fleet size)."""
        return len(self.uavs)

    @property
    def footprint_radius_m(self) -> float:
        """Camera footprint radius at the nominal altitude, m."""
        return self.map.footprint_radius_m


def parse_scenario(text: str, source: str = "<memory>", default_name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text (map and truth sections).

    Raises:
        ScenarioError: naming ``source``, the offending key and the problem.
    """
    data = parse_tables(text, source)
    city = map_from_tables(data, source, default_name)
    area, buildings, vehicle = city.area, city.buildings, city.vehicle
    root = TableReader(source, data, "")

    w = root.sub("wind", keys=field_names(WindConfig))
    wind = WindConfig(w.number("east_mps", 0.0), w.number("north_mps", 0.0),
                      estimate_noise_mps=w.number("estimate_noise_mps", 0.5, minimum=0.0),
                      estimate_settle_s=w.number("estimate_settle_s", 5.0, minimum=0.0))
    if math.hypot(wind.east_mps, wind.north_mps) >= vehicle.airspeed_mps:
        raise w.fail("east_mps", "wind speed must be below the airspeed")

    g = root.sub("target", keys=field_names(TargetConfig))
    target = TargetConfig(
        speed_mps=g.number("speed_mps", 15.0, minimum=0.0),
        route_seed=g.integer("route_seed", 0),
        start_x=g.optional_number("start_x"),
        start_y=g.optional_number("start_y"),
        street_margin_m=g.number("street_margin_m", 10.0, minimum=0.0),
        min_leg_m=g.number("min_leg_m", 150.0, minimum=1.0),
        max_leg_m=g.number("max_leg_m", 500.0, minimum=1.0),
        behaviour=g.table.get("behaviour", "steady"),
        **{k: g.optional_number(k) for k in ("speed_min_mps", "speed_max_mps", "speed_hold_s",
                                              "stop_probability", "stop_s", "uturn_probability")},
    )
    if target.behaviour not in ("steady", "evasive"):
        raise g.fail("behaviour", f"must be \"steady\" or \"evasive\", got {target.behaviour!r}")
    for k in ("speed_min_mps", "speed_max_mps", "speed_hold_s", "stop_s", "stop_probability", "uturn_probability"):
        v, lo, hi = getattr(target, k), 0.0, (1.0 if k.endswith("probability") else math.inf)
        if v is not None and not (lo < v if k.endswith("_s") else lo <= v <= hi):
            raise g.fail(k, f"must be {'> 0' if k.endswith('_s') else f'in [0, {hi:g}]'}, got {v:g}")
    if None not in (target.speed_min_mps, target.speed_max_mps) and target.speed_min_mps > target.speed_max_mps:  # type: ignore[operator]
        raise g.fail("speed_max_mps", "must be >= speed_min_mps")
    if target.route_seed < 0:  # numpy seeds must be non-negative
        raise g.fail("route_seed", f"must be >= 0, got {target.route_seed}")
    if target.max_leg_m < target.min_leg_m:
        raise g.fail("max_leg_m", "must be >= min_leg_m")
    if (target.start_x is None) != (target.start_y is None):
        raise g.fail("start_x", "give both start_x and start_y, or neither")
    if target.start_x is not None and target.start_y is not None:
        if not (area.x_min <= target.start_x <= area.x_max and area.y_min <= target.start_y <= area.y_max):
            raise g.fail("start_x", "target start lies outside [area]")
        inside = (
            (buildings[:, 0] <= target.start_x)
            & (target.start_x <= buildings[:, 2])
            & (buildings[:, 1] <= target.start_y)
            & (target.start_y <= buildings[:, 3])
        )
        if inside.any():
            raise g.fail("start_x", f"target start lies inside building {int(np.argmax(inside))}")

    uav_tables = root.array_of_tables("uavs", keys=field_names(UavStart))
    if not uav_tables:
        raise root.fail("uavs", "at least one [[uavs]] table is required")
    uavs = tuple(
        UavStart(u.number("x"), u.number("y"), u.number("heading_deg", 0.0)) for u in uav_tables
    )
    return Scenario(map=city, wind=wind, target=target, uavs=uavs)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a scenario TOML file by path."""
    source, text = read_scenario_text(name_or_path)
    stem = Path(str(name_or_path)).stem
    return parse_scenario(text, source=source, default_name=stem)


def scenario_to_toml(sc: Scenario) -> str:
    """Serialise a scenario back to the public TOML format (round-trips through parse).

    The map sections come first (:func:`uavworld.map.map_to_toml`), then the truth sections.
    ``behaviour`` is written only when it is not the default ``"steady"``.
    """
    target = section_values(sc.target)  # the float fields; route_seed stays an integer
    target.pop("behaviour")
    if sc.target.behaviour != "steady":
        target["behaviour"] = sc.target.behaviour
    truth: dict[str, Any] = {"wind": section_values(sc.wind), "target": target}
    uavs = [section_values(u, floats=True) for u in sc.uavs]
    # Two blank lines set the truth apart from the map (the layout files have always had).
    return map_to_toml(sc.map) + "\n\n" + toml_text(truth, {"uavs": uavs})
