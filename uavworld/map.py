"""City maps: what the simulator and the ground station both know (pure, no I/O but reading the file).

A map is the first part of a cotrack scenario file (TOML, one file, documented in
``docs/scenario-format.md``). Both processes read these sections; the rest of the file
(``[wind]``, ``[target]``, ``[[uavs]]``) is the simulator's truth and is read only by
``sim_vehicle.scenario``. ``gcs-planner --scenario FILE`` therefore works with a file that has
only the map sections, as a user flying a real city has a map, not a target script.

Frame: local ENU in metres (x east, y north, z up, ground at z = 0) anchored at the
geodetic ``[origin]``. Headings are aviation headings: degrees from north, clockwise.

Map sections (every key below is read; optional keys show their default)::

    name = "urban1"                       # optional, defaults to the file stem
    [origin]   lat_deg, lon_deg, alt_m    # geodetic origin of the local frame (WGS84)
    [area]     x_min, y_min, x_max, y_max # flyable/ground area, metres
    [timing]   duration_s = 100, sample_time_s = 1, physics_rate_hz = 50
    [sensor]   fov_half_angle_deg         # required; camera cone half angle
               noise_std_m = 5            # geolocation noise (1 sigma, per axis)
               report_rate_hz = 2         # CAMERA_TRACKING_GEO_STATUS rate while visible
               gimbal = "nadir"           # "nadir" (the paper's) or "pointable"; with
                                          # "pointable" only (uavworld.camera):
               max_tilt_deg = 60          #   largest tilt of the boresight from straight down
               slew_rate_dps = 90         #   largest slew rate of the boresight, deg/s
               max_range_m = 600          #   largest slant range of a recognised target, m
    [vehicle]  airspeed_mps = 30, altitude_m = 200, roll_limit_deg = 45,
               roll_time_constant_s = 0.25, roll_rate_limit_dps = 90,
               min_separation_m = 50      # nominal vehicle limits (the fleet reports its own)
    [[buildings]] x_min, y_min, x_max, y_max, height   # one table per box building

A broken file raises :class:`MapError` whose message names the file, the key and what is
wrong; a key or section the format does not know is an error too (with the nearest known
name), so a typo never leaves a run on a default. The TOML plumbing is
:mod:`uavworld.scenario_file`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from uavworld.scenario_file import (
    BUILTIN_SCENARIOS,
    MapError,
    TableReader,
    parse_tables,
    read_scenario_text,
    toml_text,
)

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

# BUILTIN_SCENARIOS and MapError live in uavworld.scenario_file and are part of this API too.
__all__ = [
    "BUILDING_KEYS",
    "BUILTIN_SCENARIOS",
    "GIMBALS",
    "MAP_SECTIONS",
    "POINTABLE_KEYS",
    "TRUTH_SECTIONS",
    "Area",
    "CityMap",
    "MapError",
    "Origin",
    "SensorConfig",
    "TimingConfig",
    "VehicleConfig",
    "field_names",
    "load_map",
    "map_from_tables",
    "map_tables",
    "map_to_toml",
    "parse_map",
    "section_values",
    "sensor_values",
]

#: The map's sections in file order; ``buildings`` is an array of tables (``[[buildings]]``).
MAP_SECTIONS = ("origin", "area", "timing", "sensor", "vehicle", "buildings")
#: ``[sensor] gimbal`` values.
GIMBALS = ("nadir", "pointable")
#: ``[sensor]`` keys of a pointable gimbal only.
POINTABLE_KEYS = ("max_tilt_deg", "slew_rate_dps", "max_range_m")
#: The truth sections: read by the simulator only (``sim_vehicle.scenario``), which checks
#: their keys; the map loader lets them pass unread.
TRUTH_SECTIONS = ("wind", "target", "uavs")
#: The keys of one ``[[buildings]]`` table, in the column order of :attr:`CityMap.buildings`.
BUILDING_KEYS = ("x_min", "y_min", "x_max", "y_max", "height")


@dataclass(frozen=True)
class Origin:
    """``[origin]``: the geodetic point (WGS84) at the local frame's (0, 0, 0).

    Attributes:
        lat_deg: latitude, degrees (-90..90).
        lon_deg: longitude, degrees (-180..180).
        alt_m: altitude of the ground (z = 0) above mean sea level, m.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Area:
    """``[area]``: the flyable and ground area, an axis-aligned box of the local frame, metres."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    @property
    def width_m(self) -> float:
        """East-west extent, m."""
        return self.x_max - self.x_min

    @property
    def height_m(self) -> float:
        """North-south extent, m."""
        return self.y_max - self.y_min

    @property
    def center(self) -> tuple[float, float]:
        """(x, y) of the area's centre, m."""
        return (0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max))


@dataclass(frozen=True)
class TimingConfig:
    """``[timing]``: the run's clock.

    Attributes:
        duration_s: run length, seconds of sim time.
        sample_time_s: Ts, the planner's decision period and the truth-log period, s.
        physics_rate_hz: the simulator's physics rate (>= 50 Hz).
    """

    duration_s: float = 100.0
    sample_time_s: float = 1.0
    physics_rate_hz: float = 50.0


@dataclass(frozen=True)
class SensorConfig:
    """``[sensor]``: the camera every vehicle carries, on a nadir or a pointable gimbal.

    ``gimbal = "nadir"`` (the default) is the paper's sensor: a cone of half angle
    ``fov_half_angle_deg`` held straight down. ``"pointable"`` is a gimbal the ground station
    points (:mod:`uavworld.camera`): the same cone about the gimbal's actual boresight, tilted
    at most ``max_tilt_deg`` from straight down, slewing at most ``slew_rate_dps``, and a
    target recognised up to ``max_range_m`` of slant range. The three pointable keys are
    refused in a nadir file (the paper's sensor has no such limits), and a nadir map is
    written back without them, so every nadir file reads and writes as before.

    Attributes:
        fov_half_angle_deg: half angle of the camera cone, degrees (0 < angle <= 89).
        noise_std_m: geolocation noise of a detection, 1 sigma per axis, m.
        report_rate_hz: rate of ``CAMERA_TRACKING_GEO_STATUS`` while the target is visible.
        gimbal: ``"nadir"`` or ``"pointable"``.
        max_tilt_deg: pointable only: largest angle of the boresight from straight down, deg.
        slew_rate_dps: pointable only: largest angular rate of the boresight, deg/s.
        max_range_m: pointable only: largest slant range at which the target is recognised, m.
    """

    fov_half_angle_deg: float
    noise_std_m: float = 5.0
    report_rate_hz: float = 2.0
    gimbal: str = "nadir"
    max_tilt_deg: float = 60.0
    slew_rate_dps: float = 90.0
    max_range_m: float = 600.0

    @property
    def pointable(self) -> bool:
        """True for a pointable gimbal."""
        return self.gimbal == "pointable"

    @property
    def half_angle_rad(self) -> float:
        """The cone's half angle, rad."""
        return math.radians(self.fov_half_angle_deg)

    @property
    def max_tilt_rad(self) -> float:
        """Pointable: the largest tilt from straight down, rad."""
        return math.radians(self.max_tilt_deg)

    @property
    def slew_rate_rad_s(self) -> float:
        """Pointable: the largest slew rate, rad/s."""
        return math.radians(self.slew_rate_dps)

    @property
    def tan_fov(self) -> float:
        """Tangent of the half angle: footprint radius per metre of height above the target."""
        return math.tan(math.radians(self.fov_half_angle_deg))


@dataclass(frozen=True)
class VehicleConfig:
    """``[vehicle]``: the nominal vehicle limits (each simulated vehicle reports its own values).

    Attributes:
        airspeed_mps: airspeed, m/s.
        altitude_m: flight height above the ground, m.
        roll_limit_deg: roll limit, degrees.
        roll_time_constant_s: time constant of the roll autopilot, s.
        roll_rate_limit_dps: roll rate limit, degrees per second.
        min_separation_m: the safety distance the metrics and Rerun report against, m.
    """

    airspeed_mps: float = 30.0
    altitude_m: float = 200.0
    roll_limit_deg: float = 45.0
    roll_time_constant_s: float = 0.25
    roll_rate_limit_dps: float = 90.0
    min_separation_m: float = 50.0


@dataclass(frozen=True)
class CityMap:
    """What both processes know. ``buildings`` is a (B, 5) array: x_min, y_min, x_max, y_max, height."""

    name: str
    origin: Origin
    area: Area
    timing: TimingConfig
    sensor: SensorConfig
    vehicle: VehicleConfig
    buildings: NDArray[np.float64] = field(repr=False)
    source: str = "<memory>"

    @property
    def footprint_radius_m(self) -> float:
        """Radius of the camera footprint on the ground at the nominal altitude, m."""
        return self.vehicle.altitude_m * self.sensor.tan_fov


def field_names(cls: type[DataclassInstance]) -> tuple[str, ...]:
    """The field names of dataclass ``cls``: the keys of the file section it is read from."""
    return tuple(f.name for f in fields(cls))


def parse_map(text: str, source: str = "<memory>", default_name: str = "scenario") -> CityMap:
    """Parse and validate the map sections of scenario TOML text.

    The truth sections (:data:`TRUTH_SECTIONS`) are left unread; any other section or key
    the format does not know is an error.

    Raises:
        MapError: naming ``source``, the offending key and the problem.
    """
    return map_from_tables(parse_tables(text, source), source, default_name)


def map_from_tables(data: dict[str, Any], source: str, default_name: str) -> CityMap:
    """The :class:`CityMap` of already parsed TOML tables (see :func:`parse_map`).

    Raises:
        MapError: naming ``source``, the offending key and the problem.
    """
    root = TableReader(source, data, "").expect_keys(("name",), MAP_SECTIONS + TRUTH_SECTIONS)
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise root.fail("name", "expected a non-empty string")

    o = root.sub("origin", required=True, keys=field_names(Origin))
    origin = Origin(
        lat_deg=o.number("lat_deg", minimum=-90.0, maximum=90.0),
        lon_deg=o.number("lon_deg", minimum=-180.0, maximum=180.0),
        alt_m=o.number("alt_m", 0.0),
    )
    a = root.sub("area", required=True, keys=field_names(Area))
    area = Area(a.number("x_min"), a.number("y_min"), a.number("x_max"), a.number("y_max"))
    if area.x_max <= area.x_min:
        raise a.fail("x_max", f"must be greater than x_min ({area.x_min:g})")
    if area.y_max <= area.y_min:
        raise a.fail("y_max", f"must be greater than y_min ({area.y_min:g})")

    t = root.sub("timing", keys=field_names(TimingConfig))
    timing = TimingConfig(
        duration_s=t.number("duration_s", 100.0, minimum=0.0, strict_min=True),
        sample_time_s=t.number("sample_time_s", 1.0, minimum=0.0, strict_min=True),
        physics_rate_hz=t.number("physics_rate_hz", 50.0, minimum=50.0),
    )
    s = root.sub("sensor", required=True, keys=field_names(SensorConfig))
    gimbal = s.choice("gimbal", "nadir", GIMBALS)
    if gimbal == "nadir":
        for key in POINTABLE_KEYS:
            if key in s.table:
                raise s.fail(key, 'applies to gimbal = "pointable" only (this [sensor] is nadir)')
    sensor = SensorConfig(
        fov_half_angle_deg=s.number("fov_half_angle_deg", minimum=0.0, maximum=89.0, strict_min=True),
        noise_std_m=s.number("noise_std_m", 5.0, minimum=0.0),
        report_rate_hz=s.number("report_rate_hz", 2.0, minimum=0.0, strict_min=True),
        gimbal=gimbal,
        max_tilt_deg=s.number("max_tilt_deg", 60.0, minimum=0.0, maximum=89.0),
        slew_rate_dps=s.number("slew_rate_dps", 90.0, minimum=0.0, strict_min=True),
        max_range_m=s.number("max_range_m", 600.0, minimum=0.0, strict_min=True),
    )
    v = root.sub("vehicle", keys=field_names(VehicleConfig))
    vehicle = VehicleConfig(
        airspeed_mps=v.number("airspeed_mps", 30.0, minimum=0.0, strict_min=True),
        altitude_m=v.number("altitude_m", 200.0, minimum=0.0, strict_min=True),
        roll_limit_deg=v.number("roll_limit_deg", 45.0, minimum=0.0, maximum=80.0, strict_min=True),
        roll_time_constant_s=v.number("roll_time_constant_s", 0.25, minimum=0.0, strict_min=True),
        roll_rate_limit_dps=v.number("roll_rate_limit_dps", 90.0, minimum=0.0, strict_min=True),
        min_separation_m=v.number("min_separation_m", 50.0, minimum=0.0),
    )
    rows = []
    for b in root.array_of_tables("buildings", keys=BUILDING_KEYS):
        row = [b.number("x_min"), b.number("y_min"), b.number("x_max"), b.number("y_max")]
        height = b.number("height", minimum=0.0, strict_min=True)
        if row[2] <= row[0]:
            raise b.fail("x_max", f"must be greater than x_min ({row[0]:g})")
        if row[3] <= row[1]:
            raise b.fail("y_max", f"must be greater than y_min ({row[1]:g})")
        rows.append(row + [height])
    buildings = np.array(rows, dtype=np.float64).reshape(-1, 5)
    buildings.setflags(write=False)

    return CityMap(name=name, origin=origin, area=area, timing=timing, sensor=sensor,
                   vehicle=vehicle, buildings=buildings, source=source)


def load_map(name_or_path: str | Path) -> CityMap:
    """Load the map of a built-in scenario by name or of a scenario TOML file by path."""
    source, text = read_scenario_text(name_or_path)
    return parse_map(text, source=source, default_name=Path(str(name_or_path)).stem)


def section_values(obj: DataclassInstance, *, floats: bool = False) -> dict[str, Any]:
    """The fields of dataclass ``obj`` as the values of a file section.

    None (an optional key left out) is not written; a string stays a string and an integer
    an integer (unless ``floats``); any other value is written as a float.
    """
    out: dict[str, Any] = {}
    for key, value in asdict(obj).items():
        if value is None:
            continue
        is_int = isinstance(value, int) and not isinstance(value, bool)
        keep = isinstance(value, str) or (is_int and not floats)
        out[key] = value if keep else float(value)
    return out


def sensor_values(sensor: SensorConfig) -> dict[str, Any]:
    """``[sensor]`` as file values: a nadir sensor without the gimbal keys (its file as before)."""
    values = section_values(sensor)
    if not sensor.pointable:
        for key in ("gimbal", *POINTABLE_KEYS):
            values.pop(key, None)
    return values


def map_tables(city: CityMap) -> tuple[dict[str, Any], list[dict[str, float]]]:
    """The map's top-level values and sections, and its ``[[buildings]]`` tables, as plain data."""
    tables: dict[str, Any] = {"name": city.name,
                              "origin": section_values(city.origin, floats=True),
                              "area": section_values(city.area, floats=True),
                              "timing": section_values(city.timing),
                              "sensor": sensor_values(city.sensor),
                              "vehicle": section_values(city.vehicle)}
    buildings = [dict(zip(BUILDING_KEYS, (float(x) for x in row), strict=True)) for row in city.buildings]
    return tables, buildings


def map_to_toml(city: CityMap) -> str:
    """Serialise the map sections alone (a file the ground station can fly; no truth)."""
    tables, buildings = map_tables(city)
    return toml_text(tables, {"buildings": buildings})
