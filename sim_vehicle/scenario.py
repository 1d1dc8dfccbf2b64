"""Scenario files: the shared world (area, buildings, target, UAV starts) as typed config.

A scenario is a TOML file and part of cotrack's public interface. Every command
(`sim-vehicle`, `gcs-planner`, `tools.experiment`, ...) accepts either the name of a
built-in scenario (``urban1``, ``urban2``) or a path to such a file.

Frame: local ENU in metres (x east, y north, z up, ground at z = 0) anchored at the
geodetic ``[origin]``. Headings are aviation headings: degrees from north, clockwise.

Format (every table and key below is read; optional keys show their default)::

    name = "urban1"                       # optional, defaults to the file stem
    [origin]   lat_deg, lon_deg, alt_m    # geodetic origin of the local frame (WGS84)
    [area]     x_min, y_min, x_max, y_max # flyable/ground area, metres
    [timing]   duration_s = 100, sample_time_s = 1, physics_rate_hz = 50
    [sensor]   fov_half_angle_deg         # required; gimbaled nadir cone half angle
               noise_std_m = 5            # geolocation noise (1 sigma, per axis)
               report_rate_hz = 2         # CAMERA_TRACKING_GEO_STATUS rate while visible
    [vehicle]  airspeed_mps = 30, altitude_m = 200, roll_limit_deg = 45,
               roll_time_constant_s = 0.25, roll_rate_limit_dps = 90,
               min_separation_m = 50
    [wind]     east_mps = 0, north_mps = 0   # optional steady wind
    [target]   speed_mps = 15, route_seed = 0, start_x, start_y (optional),
               street_margin_m = 10, min_leg_m = 150, max_leg_m = 500
    [[uavs]]   x, y, heading_deg          # one table per UAV (start state)
    [[buildings]] x_min, y_min, x_max, y_max, height   # one table per box building

A broken file raises :class:`ScenarioError` whose message names the file, the key and
what is wrong.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BUILTIN_SCENARIOS",
    "Area",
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
    "scenario_to_toml",
]

BUILTIN_SCENARIOS = ("urban1", "urban2")


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names file, key and problem."""


@dataclass(frozen=True)
class Origin:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Area:
    x_min: float
    y_min: float
    x_max: float
    y_max: float

    @property
    def width_m(self) -> float:
        return self.x_max - self.x_min

    @property
    def height_m(self) -> float:
        return self.y_max - self.y_min

    @property
    def center(self) -> tuple[float, float]:
        return (0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max))


@dataclass(frozen=True)
class TimingConfig:
    duration_s: float = 100.0
    sample_time_s: float = 1.0
    physics_rate_hz: float = 50.0


@dataclass(frozen=True)
class SensorConfig:
    fov_half_angle_deg: float
    noise_std_m: float = 5.0
    report_rate_hz: float = 2.0

    @property
    def tan_fov(self) -> float:
        return math.tan(math.radians(self.fov_half_angle_deg))


@dataclass(frozen=True)
class VehicleConfig:
    airspeed_mps: float = 30.0
    altitude_m: float = 200.0
    roll_limit_deg: float = 45.0
    roll_time_constant_s: float = 0.25
    roll_rate_limit_dps: float = 90.0
    min_separation_m: float = 50.0


@dataclass(frozen=True)
class WindConfig:
    east_mps: float = 0.0
    north_mps: float = 0.0


@dataclass(frozen=True)
class TargetConfig:
    speed_mps: float = 15.0
    route_seed: int = 0
    start_x: float | None = None
    start_y: float | None = None
    street_margin_m: float = 10.0
    min_leg_m: float = 150.0
    max_leg_m: float = 500.0


@dataclass(frozen=True)
class UavStart:
    x: float
    y: float
    heading_deg: float


@dataclass(frozen=True)
class Scenario:
    """A whole scenario. ``buildings`` is a (B, 5) array: x_min, y_min, x_max, y_max, height."""

    name: str
    origin: Origin
    area: Area
    timing: TimingConfig
    sensor: SensorConfig
    vehicle: VehicleConfig
    wind: WindConfig
    target: TargetConfig
    uavs: tuple[UavStart, ...]
    buildings: NDArray[np.float64] = field(repr=False)
    source: str = "<memory>"

    @property
    def n_uavs(self) -> int:
        return len(self.uavs)

    @property
    def footprint_radius_m(self) -> float:
        return self.vehicle.altitude_m * self.sensor.tan_fov


# ----------------------------------------------------------------------------- loading


def _resolve(name_or_path: str | Path) -> tuple[str, str]:
    """Return (source label, TOML text) for a built-in name or a file path."""
    text_name = str(name_or_path)
    if text_name in BUILTIN_SCENARIOS:
        res = resources.files("sim_vehicle") / "scenarios" / f"{text_name}.toml"
        return f"builtin:{text_name}", res.read_text(encoding="utf-8")
    path = Path(name_or_path)
    if not path.exists():
        raise ScenarioError(
            f"{path}: no such scenario file (built-ins are: {', '.join(BUILTIN_SCENARIOS)})"
        )
    try:
        return str(path), path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read scenario file: {exc}") from exc


class _Reader:
    """Typed access to one TOML table with errors that name file and key."""

    def __init__(self, source: str, table: dict[str, Any], prefix: str) -> None:
        self.source = source
        self.table = table
        self.prefix = prefix

    def _key(self, key: str) -> str:
        return f"{self.prefix}{key}" if self.prefix else key

    def fail(self, key: str, what: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: key '{self._key(key)}': {what}")

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        strict_min: bool = False,
    ) -> float:
        if key not in self.table:
            if default is None:
                raise self.fail(key, "missing (required)")
            return float(default)
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value}")
        if minimum is not None:
            if strict_min and value <= minimum:
                raise self.fail(key, f"must be > {minimum:g}, got {value:g}")
            if not strict_min and value < minimum:
                raise self.fail(key, f"must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be <= {maximum:g}, got {value:g}")
        return value

    def optional_number(self, key: str) -> float | None:
        if key not in self.table:
            return None
        return self.number(key)

    def integer(self, key: str, default: int) -> int:
        if key not in self.table:
            return default
        value = self.table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {value!r}")
        return value

    def sub(self, key: str, *, required: bool = False) -> _Reader:
        if key not in self.table:
            if required:
                raise self.fail(key, "missing table (required)")
            return _Reader(self.source, {}, self._key(key) + ".")
        value = self.table[key]
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a table, got {type(value).__name__}")
        return _Reader(self.source, value, self._key(key) + ".")

    def array_of_tables(self, key: str) -> list[_Reader]:
        value = self.table.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, "expected an array of tables ([[...]])")
        return [_Reader(self.source, v, f"{self._key(key)}[{i}].") for i, v in enumerate(value)]


def parse_scenario(text: str, source: str = "<memory>", default_name: str = "scenario") -> Scenario:
    """Parse and validate scenario TOML text.

    Raises:
        ScenarioError: naming ``source``, the offending key and the problem.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from exc
    root = _Reader(source, data, "")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise root.fail("name", "expected a non-empty string")

    o = root.sub("origin", required=True)
    origin = Origin(
        lat_deg=o.number("lat_deg", minimum=-90.0, maximum=90.0),
        lon_deg=o.number("lon_deg", minimum=-180.0, maximum=180.0),
        alt_m=o.number("alt_m", 0.0),
    )
    a = root.sub("area", required=True)
    area = Area(a.number("x_min"), a.number("y_min"), a.number("x_max"), a.number("y_max"))
    if area.x_max <= area.x_min:
        raise a.fail("x_max", f"must be greater than x_min ({area.x_min:g})")
    if area.y_max <= area.y_min:
        raise a.fail("y_max", f"must be greater than y_min ({area.y_min:g})")

    t = root.sub("timing")
    timing = TimingConfig(
        duration_s=t.number("duration_s", 100.0, minimum=0.0, strict_min=True),
        sample_time_s=t.number("sample_time_s", 1.0, minimum=0.0, strict_min=True),
        physics_rate_hz=t.number("physics_rate_hz", 50.0, minimum=50.0),
    )
    s = root.sub("sensor", required=True)
    sensor = SensorConfig(
        fov_half_angle_deg=s.number("fov_half_angle_deg", minimum=0.0, maximum=89.0, strict_min=True),
        noise_std_m=s.number("noise_std_m", 5.0, minimum=0.0),
        report_rate_hz=s.number("report_rate_hz", 2.0, minimum=0.0, strict_min=True),
    )
    v = root.sub("vehicle")
    vehicle = VehicleConfig(
        airspeed_mps=v.number("airspeed_mps", 30.0, minimum=0.0, strict_min=True),
        altitude_m=v.number("altitude_m", 200.0, minimum=0.0, strict_min=True),
        roll_limit_deg=v.number("roll_limit_deg", 45.0, minimum=0.0, maximum=80.0, strict_min=True),
        roll_time_constant_s=v.number("roll_time_constant_s", 0.25, minimum=0.0, strict_min=True),
        roll_rate_limit_dps=v.number("roll_rate_limit_dps", 90.0, minimum=0.0, strict_min=True),
        min_separation_m=v.number("min_separation_m", 50.0, minimum=0.0),
    )
    w = root.sub("wind")
    wind = WindConfig(w.number("east_mps", 0.0), w.number("north_mps", 0.0))
    if math.hypot(wind.east_mps, wind.north_mps) >= vehicle.airspeed_mps:
        raise w.fail("east_mps", "wind speed must be below the airspeed")

    g = root.sub("target")
    target = TargetConfig(
        speed_mps=g.number("speed_mps", 15.0, minimum=0.0),
        route_seed=g.integer("route_seed", 0),
        start_x=g.optional_number("start_x"),
        start_y=g.optional_number("start_y"),
        street_margin_m=g.number("street_margin_m", 10.0, minimum=0.0),
        min_leg_m=g.number("min_leg_m", 150.0, minimum=1.0),
        max_leg_m=g.number("max_leg_m", 500.0, minimum=1.0),
    )
    if target.route_seed < 0:  # numpy seeds must be non-negative
        raise g.fail("route_seed", f"must be >= 0, got {target.route_seed}")
    if target.max_leg_m < target.min_leg_m:
        raise g.fail("max_leg_m", "must be >= min_leg_m")
    if (target.start_x is None) != (target.start_y is None):
        raise g.fail("start_x", "give both start_x and start_y, or neither")
    if target.start_x is not None and target.start_y is not None:
        if not (area.x_min <= target.start_x <= area.x_max and area.y_min <= target.start_y <= area.y_max):
            raise g.fail("start_x", "target start lies outside [area]")

    uav_tables = root.array_of_tables("uavs")
    if not uav_tables:
        raise root.fail("uavs", "at least one [[uavs]] table is required")
    uavs = tuple(
        UavStart(u.number("x"), u.number("y"), u.number("heading_deg", 0.0)) for u in uav_tables
    )

    rows = []
    for b in root.array_of_tables("buildings"):
        row = [b.number("x_min"), b.number("y_min"), b.number("x_max"), b.number("y_max")]
        height = b.number("height", minimum=0.0, strict_min=True)
        if row[2] <= row[0]:
            raise b.fail("x_max", f"must be greater than x_min ({row[0]:g})")
        if row[3] <= row[1]:
            raise b.fail("y_max", f"must be greater than y_min ({row[1]:g})")
        rows.append(row + [height])
    buildings = np.array(rows, dtype=np.float64).reshape(-1, 5)
    buildings.setflags(write=False)

    if target.start_x is not None and target.start_y is not None:
        inside = (
            (buildings[:, 0] <= target.start_x)
            & (target.start_x <= buildings[:, 2])
            & (buildings[:, 1] <= target.start_y)
            & (target.start_y <= buildings[:, 3])
        )
        if inside.any():
            raise g.fail("start_x", f"target start lies inside building {int(np.argmax(inside))}")

    return Scenario(
        name=name,
        origin=origin,
        area=area,
        timing=timing,
        sensor=sensor,
        vehicle=vehicle,
        wind=wind,
        target=target,
        uavs=uavs,
        buildings=buildings,
        source=source,
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a scenario TOML file by path."""
    source, text = _resolve(name_or_path)
    stem = Path(str(name_or_path)).stem
    return parse_scenario(text, source=source, default_name=stem)


def scenario_to_toml(sc: Scenario) -> str:
    """Serialise a scenario back to the public TOML format (round-trips through parse)."""

    def fmt(x: float) -> str:
        return repr(float(x))

    lines = [f"name = {json.dumps(sc.name)}", ""]  # JSON escapes are valid TOML basic-string escapes
    lines += ["[origin]", f"lat_deg = {fmt(sc.origin.lat_deg)}", f"lon_deg = {fmt(sc.origin.lon_deg)}",
              f"alt_m = {fmt(sc.origin.alt_m)}", ""]
    lines += ["[area]", f"x_min = {fmt(sc.area.x_min)}", f"y_min = {fmt(sc.area.y_min)}",
              f"x_max = {fmt(sc.area.x_max)}", f"y_max = {fmt(sc.area.y_max)}", ""]
    for title, obj in (("timing", sc.timing), ("sensor", sc.sensor), ("vehicle", sc.vehicle),
                       ("wind", sc.wind), ("target", sc.target)):
        lines.append(f"[{title}]")
        for key, value in vars(obj).items():
            if value is None:
                continue
            lines.append(f"{key} = {value}" if isinstance(value, int) and not isinstance(value, bool)
                         else f"{key} = {fmt(value)}")
        lines.append("")
    for u in sc.uavs:
        lines += ["[[uavs]]", f"x = {fmt(u.x)}", f"y = {fmt(u.y)}", f"heading_deg = {fmt(u.heading_deg)}", ""]
    for b in sc.buildings:
        lines += ["[[buildings]]", f"x_min = {fmt(b[0])}", f"y_min = {fmt(b[1])}", f"x_max = {fmt(b[2])}",
                  f"y_max = {fmt(b[3])}", f"height = {fmt(b[4])}", ""]
    return "\n".join(lines)
