"""The layout of a cotrack Rerun recording, shared by the simulator and the ground station.

Both processes log into one application id and one recording id (see
:mod:`protocol.rerun_sinks` for the sink specs and :mod:`protocol.rerun_merge` for how the
parts become one ``.rrd``); this
module names the timeline and the entity paths both use, as :mod:`protocol.mqtt_topics`
does for MQTT, and logs the static scene (the map) that either side may write.

Truth entities (written by ``sim_vehicle.rerun_truth`` only):

- ``/world/target/truth``: Points3D, the true target position.
- ``/world/target/truth_trail``: LineStrips3D, the true target's recent path.
- ``/world/truth/uav/<sysid>``: Points3D, each UAV's true position.
- ``/metrics/visibility/truth``: Scalars 0/1, some UAV's camera sees the true target.
- ``/metrics/separation/truth_min``: Scalars, smallest true inter-UAV distance, metres.
- ``/events/sim``: TextLog.

The ground station's entities are listed in ``gcs_planner.adapters.rerun_entities``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uavworld.map import CityMap

__all__ = [
    "AREA",
    "BUILDINGS",
    "EVENTS",
    "SEP_TRUTH_MIN",
    "SIM_TIME",
    "TARGET_TRUTH",
    "TARGET_TRUTH_TRAIL",
    "TRUTH_BORESIGHT",
    "TRUTH_UAV",
    "VIS_TRUTH",
    "WORLD",
    "log_map_static",
    "text_log_level",
]

SIM_TIME = "sim_time"
WORLD = "/world"
BUILDINGS = "/world/buildings"
AREA = "/world/area"
TARGET_TRUTH = "/world/target/truth"
TARGET_TRUTH_TRAIL = "/world/target/truth_trail"
TRUTH_UAV = "/world/truth/uav"
TRUTH_BORESIGHT = "/world/truth/boresight"
VIS_TRUTH = "/metrics/visibility/truth"
SEP_TRUTH_MIN = "/metrics/separation/truth_min"
EVENTS = "/events"

_LEVELS = ("CRITICAL", "ERROR", "WARN", "INFO", "DEBUG", "TRACE")


def text_log_level(level: str) -> str:
    """Normalise a level name (``warning`` -> ``WARN``); unknown names become ``INFO``."""
    lv = level.upper()
    lv = {"WARNING": "WARN", "FATAL": "CRITICAL"}.get(lv, lv)
    return lv if lv in _LEVELS else "INFO"


def log_map_static(rec: Any, city: CityMap) -> None:
    """Log the static scene: ENU view coordinates, buildings as boxes, the area outline.

    Args:
        rec: a ``rr.RecordingStream``.
        city: the run's map.
    """
    import rerun as rr

    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    b = np.asarray(city.buildings, dtype=np.float64).reshape(-1, 5)
    if len(b):
        mins = np.column_stack([b[:, 0], b[:, 1], np.zeros(len(b))])
        sizes = np.column_stack([b[:, 2] - b[:, 0], b[:, 3] - b[:, 1], b[:, 4]])
        rec.log(BUILDINGS, rr.Boxes3D(mins=mins, sizes=sizes, colors=[150, 150, 165, 255],
                                      fill_mode=rr.components.FillMode.Solid), static=True)
    a = city.area
    outline = np.array([[a.x_min, a.y_min, 0.0], [a.x_max, a.y_min, 0.0], [a.x_max, a.y_max, 0.0],
                        [a.x_min, a.y_max, 0.0], [a.x_min, a.y_min, 0.0]])
    rec.log(AREA, rr.LineStrips3D([outline], colors=[90, 90, 90], radii=1.0,
                                  labels=[city.name]), static=True)
