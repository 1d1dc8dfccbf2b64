"""A scenario's sensor switched for a campaign: the nadir map as it is, or the same city with a pointable gimbal.

``--sensor`` of ``tools.benchmark`` and ``tools.bench_planner`` (issue 17): ``"nadir"`` leaves the
scenario text untouched (every result as before, bit for bit); ``"pointable"`` rewrites its
``[sensor]`` to ``gimbal = "pointable"`` with ``fov_half_angle_deg = 20`` and the gimbal's
default limits (:mod:`uavworld.camera`: 60 deg tilt, 90 deg/s, 600 m), the other keys (noise,
report rate) kept. 20 deg is the half angle of the pointable camera's defaults: the nadir maps'
45 deg cone is a wide-angle stand-in for a footprint, not a camera one would point. A scenario
already pointable is left as it is. The rewritten text is validated (parsed as a scenario).
"""

from __future__ import annotations

from typing import Any

from sim_vehicle.scenario import parse_scenario
from uavworld.map import POINTABLE_KEYS
from uavworld.scenario_file import parse_tables, toml_text

__all__ = ["POINTABLE_HALF_ANGLE_DEG", "SENSORS", "with_sensor"]

#: The sensors a campaign can switch a scenario to.
SENSORS = ("nadir", "pointable")
#: The camera half angle of the pointable variant, degrees.
POINTABLE_HALF_ANGLE_DEG = 20.0


def with_sensor(text: str, sensor: str, source: str = "<scenario>") -> str:
    """The scenario TOML ``text`` with ``sensor`` (see the module docstring).

    Raises:
        ValueError: an unknown sensor, or a text that is not a valid scenario.
    """
    if sensor not in SENSORS:
        raise ValueError(f"sensor must be one of {', '.join(SENSORS)}, not {sensor!r}")
    if sensor == "nadir":
        return text
    data = parse_tables(text, source)
    s = dict(data.get("sensor", {}))
    if s.get("gimbal") == "pointable":
        return text
    for key in POINTABLE_KEYS:
        s.pop(key, None)
    s["gimbal"] = "pointable"
    s["fov_half_angle_deg"] = POINTABLE_HALF_ANGLE_DEG
    tables: dict[str, Any] = {}
    arrays: dict[str, list[dict[str, Any]]] = {}
    for key, value in data.items():
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            arrays[key] = value
        else:
            tables[key] = s if key == "sensor" else value
    out = toml_text(tables, arrays)
    parse_scenario(out, source)  # raises on anything the rewrite broke
    return out
