"""An operator's cue: where the target is, give or take a radius (pure; no clock, no I/O).

Real tracking starts with someone designating the target. The ground station takes that
designation three ways, with one meaning: a prior for the search's belief, a position (metres
east / north of the map's origin, or latitude / longitude) and a radius (default
:data:`DEFAULT_CUE_RADIUS_M`):

- ``gcs-planner --cue X,Y[,R]`` (:func:`parse_cue_arg`);
- the MQTT command ``{"cmd": "cue", "x": X, "y": Y[, "radius_m": R]}`` or with ``"lat"`` /
  ``"lon"`` (:func:`protocol.mqtt_topics.parse_command`);
- ``MAV_CMD_DO_SET_ROI_LOCATION`` (``COMMAND_LONG``: latitude and longitude in degrees in
  param 5 / 6; ``COMMAND_INT``: degE7 in x / y, a global frame) sent to a fleet vehicle by a tool
  attached through the ground station's router (``--out``; QGroundControl's "ROI"), read by
  :func:`roi_position`; the router answers it (:mod:`gcs_planner.link.router`).

:meth:`CueDesk.check` refuses a cue that is not finite, whose radius is not in
(0, :data:`MAX_CUE_RADIUS_M`], that lies outside the map's area or inside a building's footprint
(:class:`CueError`, with the reason); a refused cue changes nothing. What the planner does with
an accepted one is :meth:`gcs_planner.planning.search.searcher.Searcher.cue`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol.frames import GeoOrigin, from_deg_e7
from protocol.gimbal import LOCATION_FRAMES
from protocol.mavlink_codec import mavlink
from uavworld.map import CityMap

__all__ = ["DEFAULT_CUE_RADIUS_M", "MAX_CUE_RADIUS_M", "Cue", "CueDesk", "CueError", "CueIntake",
           "parse_cue_arg", "roi_position"]

log = logging.getLogger(__name__)

#: The radius of a cue that gives none, metres (the issue's default).
DEFAULT_CUE_RADIUS_M = 150.0
#: The largest radius a cue may have, metres (a larger one says nothing the map does not).
MAX_CUE_RADIUS_M = 5000.0


class CueError(ValueError):
    """A cue that is refused; the message says why (it goes to the operator as it is)."""


@dataclass(frozen=True)
class Cue:
    """An accepted cue: map frame (m east / north of the map origin), radius (m), where it came from.

    ``received_mono`` is ``time.monotonic()`` when it was accepted: the target was there then. A
    cue handed to the planner later (``--cue`` waits for the first decision, a few seconds of
    start-up that are 15 s of sim time at speed-up 4) is dated back by that age
    (:class:`gcs_planner.decision_loop.DecisionLoop`), so the search spreads it over the time
    the target drove on since.
    """

    x_m: float
    y_m: float
    radius_m: float
    source: str
    received_mono: float = field(default_factory=time.monotonic, compare=False)

    def as_dict(self) -> dict[str, Any]:
        """The cue as the summary and the replies write it."""
        return {"x_m": round(self.x_m, 2), "y_m": round(self.y_m, 2), "radius_m": round(self.radius_m, 2),
                "source": self.source}


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CueError(f"cue {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise CueError(f"cue {name} must be finite, got {v!r}")
    return v


def parse_cue_arg(text: str) -> tuple[float, float, float]:
    """``X,Y[,R]`` (metres east, north of the map origin; radius, default 150 m) -> (x, y, r).

    Raises:
        CueError: not two or three comma-separated numbers.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) not in (2, 3) or not all(parts):
        raise CueError(f"--cue {text!r}: expected X,Y or X,Y,R (metres east, north of the map origin; radius)")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise CueError(f"--cue {text!r}: expected numbers, as X,Y or X,Y,R") from None
    x, y = values[0], values[1]
    r = values[2] if len(values) == 3 else DEFAULT_CUE_RADIUS_M
    return x, y, r


class CueDesk:
    """Checks cues against the map and converts latitude / longitude to its frame.

    Args:
        city: the map (area and buildings).
        origin: the map's geodetic origin.
    """

    def __init__(self, city: CityMap, origin: GeoOrigin) -> None:
        self.city = city
        self.origin = origin
        self._boxes = np.asarray(city.buildings, dtype=np.float64).reshape(-1, 5)

    def check(self, x: Any, y: Any, radius_m: Any, source: str) -> Cue:
        """The cue at map (``x``, ``y``) within ``radius_m`` (None: the default), if acceptable.

        Raises:
            CueError: not finite, a radius out of range, outside the map, inside a building.
        """
        xf, yf = _number(x, "x"), _number(y, "y")
        r = DEFAULT_CUE_RADIUS_M if radius_m is None else _number(radius_m, "radius")
        if not 0.0 < r <= MAX_CUE_RADIUS_M:
            raise CueError(f"cue radius must be in (0, {MAX_CUE_RADIUS_M:.0f}] m, got {r:g} m")
        a = self.city.area
        if not (a.x_min <= xf <= a.x_max and a.y_min <= yf <= a.y_max):
            raise CueError(f"cue ({xf:.1f}, {yf:.1f}) m is outside the map ({a.x_min:g}..{a.x_max:g} m "
                           f"east, {a.y_min:g}..{a.y_max:g} m north of its origin)")
        b = self._boxes
        inside = np.flatnonzero((b[:, 0] <= xf) & (xf <= b[:, 2]) & (b[:, 1] <= yf) & (yf <= b[:, 3]))
        if inside.size:
            x0, y0, x1, y1, h = b[int(inside[0])]
            raise CueError(f"cue ({xf:.1f}, {yf:.1f}) m is inside a building ({x0:g}..{x1:g} m east, "
                           f"{y0:g}..{y1:g} m north, {h:g} m high): a ground target is on free ground")
        return Cue(xf, yf, r, source)

    def check_latlon(self, lat_deg: Any, lon_deg: Any, radius_m: Any, source: str) -> Cue:
        """:meth:`check` of a latitude / longitude (degrees), converted to the map's frame.

        Raises:
            CueError: as :meth:`check`, or a latitude / longitude out of range.
        """
        lat, lon = _number(lat_deg, "latitude"), _number(lon_deg, "longitude")
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise CueError(f"cue latitude / longitude ({lat:g}, {lon:g}) out of range")
        e, n, _ = self.origin.geodetic_to_enu(lat, lon, self.origin.alt_m)
        return self.check(float(e), float(n), radius_m, source)


def roi_position(msg: Any) -> tuple[float, float]:
    """(latitude, longitude) in degrees of a DO_SET_ROI_LOCATION (``COMMAND_LONG`` or ``COMMAND_INT``).

    Raises:
        CueError: a ``COMMAND_INT`` in a frame that is not global (its ``mav_result`` is
            ``MAV_RESULT_UNSUPPORTED``), or a position that is not finite.
    """
    if msg.get_type() == "COMMAND_INT":
        if int(msg.frame) not in LOCATION_FRAMES:
            err = CueError(f"DO_SET_ROI_LOCATION in frame {int(msg.frame)}: only global frames (lat/lon) are taken")
            err.mav_result = mavlink.MAV_RESULT_UNSUPPORTED  # type: ignore[attr-defined]
            raise err
        return from_deg_e7(int(msg.x)), from_deg_e7(int(msg.y))
    lat, lon = float(msg.param5), float(msg.param6)
    if not (math.isfinite(lat) and math.isfinite(lon)):
        raise CueError(f"DO_SET_ROI_LOCATION position ({lat!r}, {lon!r}) is not finite")
    return lat, lon


class CueIntake:
    """The ground station's cues: each offer checked (:class:`CueDesk`), recorded, delivered or refused.

    Args:
        desk: the map's checks.
        now: the sim time now (None: no clock yet), for the record.
        deliver: ``deliver(cue)`` hands an accepted cue to the planner loop.
        announce: ``announce(t_s, text)`` tells the observers (Rerun, MQTT events).

    Attributes:
        log: every cue offered, accepted (its position) or refused (``refused``: why), in order.
        refused: how many were refused.
    """

    def __init__(self, desk: CueDesk, *, now: Callable[[], float | None], deliver: Callable[[Cue], None],
                 announce: Callable[[float | None, str], None]) -> None:
        self.desk = desk
        self._now = now
        self._deliver = deliver
        self._announce = announce
        self.log: list[dict[str, Any]] = []
        self.refused = 0

    def _refuse(self, source: str, exc: CueError) -> dict[str, Any]:
        self.refused += 1
        self.log.append({"t_s": self._now(), "source": source, "refused": str(exc)})
        log.warning("cue from %s refused: %s", source, exc)
        return {"ok": False, "error": str(exc)}

    def offer(self, source: str, *, x: Any = None, y: Any = None, lat: Any = None, lon: Any = None,
              radius_m: Any = None) -> dict[str, Any]:
        """A cue at map ``x``, ``y`` or at ``lat``, ``lon``; the reply's result (``ok`` False: refused, unchanged)."""
        try:
            c = (self.desk.check(x, y, radius_m, source) if lat is None and lon is None
                 else self.desk.check_latlon(lat, lon, radius_m, source))
        except CueError as exc:
            return self._refuse(source, exc)
        t = self._now()
        self._deliver(c)
        self.log.append({"t_s": t, **c.as_dict()})
        log.warning("cue (%.0f, %.0f) m, radius %.0f m from %s accepted", c.x_m, c.y_m, c.radius_m, source)
        self._announce(t, f"({c.x_m:.0f}, {c.y_m:.0f}) m, radius {c.radius_m:.0f} m from {source}")
        return {"cue": c.as_dict(), "applied_from": "next decision"}

    def on_roi(self, msg: Any) -> int:
        """A DO_SET_ROI_LOCATION from a tool on the router (:func:`roi_position`) as a cue; the MAV_RESULT to answer."""
        source = f"MAVLink DO_SET_ROI_LOCATION from {msg.get_srcSystem()}/{msg.get_srcComponent()}"
        try:
            lat, lon = roi_position(msg)
        except CueError as exc:
            self._refuse(source, exc)
            return int(getattr(exc, "mav_result", mavlink.MAV_RESULT_DENIED))
        ok = self.offer(source, lat=lat, lon=lon).get("ok", True)
        return int(mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED)
