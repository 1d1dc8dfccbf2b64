"""AUTO mode: fly the stored mission, then loiter (pure; used by ``sim_vehicle.vehicle.plane``).

As in ArduPilot, mission item 0 is home and is never flown; AUTO starts at the current
item (at least 1). Supported navigation commands: NAV_WAYPOINT (16; reached inside
WP_RADIUS, or once passed while within 4 * WP_RADIUS), NAV_LOITER_UNLIM (17, forever),
NAV_LOITER_TURNS (18, param1 turns, timed as turns * 2 pi r / v after arrival),
NAV_LOITER_TIME (19, param1 s after arrival), NAV_RETURN_TO_LAUNCH (20, hands over to RTL).
NAV_TAKEOFF and DO_* items are skipped (the plane is already airborne; altitude is fixed).
Loiter radius: the item's param3 if set (negative = counter-clockwise), else WP_LOITER_RAD.
After the last item the plane loiters at the last waypoint ("Mission complete, loitering").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.vehicle.mission import MissionItem, MissionProtocol

__all__ = ["AutoExecutor", "AutoStep"]

XY = tuple[float, float]
_SKIP = frozenset({ml.MAV_CMD_NAV_TAKEOFF, ml.MAV_CMD_NAV_VTOL_TAKEOFF, ml.MAV_CMD_NAV_VTOL_LAND})
_WAYPOINT = ml.MAV_CMD_NAV_WAYPOINT
_LOITER_UNLIM = ml.MAV_CMD_NAV_LOITER_UNLIM
_LOITER_TIME = ml.MAV_CMD_NAV_LOITER_TIME
_RTL = ml.MAV_CMD_NAV_RETURN_TO_LAUNCH
_NAV_FIRST, _NAV_LAST = ml.MAV_CMD_NAV_WAYPOINT, ml.MAV_CMD_NAV_LAST  # the NAV_* command range


@dataclass(frozen=True)
class AutoStep:
    """Result of one AUTO update: messages to send, and whether to switch to RTL."""

    messages: list[Any]
    rtl: bool = False


class AutoExecutor:
    """Mission progress state for one vehicle.

    Args:
        mission: the vehicle's mission store (items, current index).
        item_position: local ENU position of an item (None if its frame is unsupported).
    """

    def __init__(self, mission: MissionProtocol, item_position: Callable[[MissionItem], XY | None]) -> None:
        self.mission = mission
        self._pos_of = item_position
        self.seq = 0
        self.done = True
        self.loiter_center: XY = (0.0, 0.0)
        self._arrived_t: float | None = None
        self._prev: XY | None = None

    def start(self, here: XY, seq: int) -> None:
        """Enter AUTO at (local ENU, m) position ``here``, flying from mission item ``seq`` (at least 1)."""
        self.seq = max(1, seq)
        self._arrived_t = None
        self._prev = here
        self.loiter_center = here
        self.done = len(self.mission.mission) <= self.seq

    def item(self) -> MissionItem | None:
        """The mission item being flown (None when the mission is done or empty)."""
        items = self.mission.mission
        return items[self.seq] if not self.done and 0 < self.seq < len(items) else None

    def _advance(self, reached: bool) -> list[Any]:
        out: list[Any] = []
        if reached:
            out.append(ml.MAVLink_mission_item_reached_message(self.seq))
        self.seq += 1
        self._arrived_t = None
        if self.seq >= len(self.mission.mission):
            self.done = True
            out.append(ml.MAVLink_statustext_message(ml.MAV_SEVERITY_INFO, b"Mission complete, loitering"))
        else:
            self.mission.current = self.seq
            out.append(self.mission.current_msg())
        return out

    def step(self, t_s: float, here: XY, wp_radius: float, loiter_radius: float, airspeed: float) -> AutoStep:
        """Advance through reached / skipped items; called at the nav rate."""
        out: list[Any] = []
        for _ in range(len(self.mission.mission) + 1):
            it = self.item()
            if it is None:
                self.done = True
                return AutoStep(out)
            if it.command == _RTL:
                out += self._advance(True)
                return AutoStep(out, rtl=True)
            pos = self._pos_of(it)
            if it.command in _SKIP or not _NAV_FIRST <= it.command <= _NAV_LAST or pos is None:
                self.seq += 1
                if self.seq >= len(self.mission.mission):
                    self.done = True
                continue
            d = math.hypot(pos[0] - here[0], pos[1] - here[1])
            if it.command == _WAYPOINT:
                prev = self._prev or here
                passed = (here[0] - pos[0]) * (pos[0] - prev[0]) + (here[1] - pos[1]) * (pos[1] - prev[1]) > 0
                if d <= wp_radius or (passed and d < 4 * wp_radius):
                    self._prev = self.loiter_center = pos
                    out += self._advance(True)
                    continue
                return AutoStep(out)
            radius = abs(it.param3) if it.param3 else abs(loiter_radius)
            if self._arrived_t is None and d <= radius * 1.2:
                self._arrived_t = t_s
            if it.command == _LOITER_UNLIM or self._arrived_t is None:
                return AutoStep(out)
            turn_s = 2 * math.pi * radius / max(airspeed, 1.0)
            hold = it.param1 if it.command == _LOITER_TIME else it.param1 * turn_s
            if t_s - self._arrived_t < hold:
                return AutoStep(out)
            self._prev = self.loiter_center = pos
            out += self._advance(True)
        return AutoStep(out)

    def target(self, loiter_radius: float) -> tuple[str, float, float, float]:
        """('goto', x, y, 0) toward a waypoint or ('loiter', x, y, radius)."""
        it = self.item()
        if it is None:
            return ("loiter", *self.loiter_center, loiter_radius)
        pos = self._pos_of(it) or self.loiter_center
        if it.command == _WAYPOINT:
            return ("goto", pos[0], pos[1], 0.0)
        return ("loiter", pos[0], pos[1], it.param3 if it.param3 else loiter_radius)
