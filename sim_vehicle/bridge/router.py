"""MAVLink routing between one autopilot, its camera component and ground stations (sans-IO).

The rules of a companion computer's router (ArduPilot's own ``GCS_MAVLink/MAVLink_routing.cpp``
follows the same): every link a frame arrives on teaches the router that the frame's source
(system, component) is reachable there; a frame then goes

- with no target, or ``target_system`` 0 (broadcast): to every other link;
- to ``(S, 0)``: to every other link where system S was heard;
- to ``(S, C)``: to every other link where exactly (S, C) was heard;
- never back to the link it came from, and nowhere if no other link matches (counted
  ``unroutable``: e.g. a reply to a ground station that has left).

Links are :data:`AUTOPILOT`, :data:`CAMERA` (the local camera component) and one per ground
station address (a UDP peer, or a ``--out`` address). A frame from a ground-station link whose
source is a vehicle-side component (heard on the autopilot's link, or the camera) is a loop
(a reflector, or a second router echoing us): it is dropped and counted ``loops_dropped``, and
so is a frame from the autopilot claiming to be our camera. Frames are forwarded as the raw
bytes that arrived, signed or not: the router reads the header and the target fields, never
re-encodes (sequence numbers and signatures reach the far end unchanged).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["AUTOPILOT", "CAMERA", "LinkId", "RouteCounters", "Router", "targets_of"]

AUTOPILOT = "autopilot"
CAMERA = "camera"
#: :data:`AUTOPILOT`, :data:`CAMERA`, or a ground station's (host, port).
LinkId = str | tuple[str, int]


def targets_of(msg: Any) -> tuple[int, int]:
    """(target_system, target_component) of a message; 0 where it has no such field."""
    return int(getattr(msg, "target_system", 0) or 0), int(getattr(msg, "target_component", 0) or 0)


@dataclass
class RouteCounters:
    """What the router did (the ``stats`` line's ``route_*`` keys)."""

    forwarded: int = 0
    unroutable: int = 0
    loops_dropped: int = 0

    def as_dict(self) -> dict[str, int]:
        """Every counter, prefixed ``route_``."""
        return {f"route_{f.name}": getattr(self, f.name) for f in fields(self)}


class Router:
    """The route table of one autopilot's endpoint and the routing decision (module docstring)."""

    def __init__(self) -> None:
        self._routes: dict[tuple[int, int], set[LinkId]] = {}
        self.counters = RouteCounters()

    def _vehicle_side(self, src: tuple[int, int]) -> bool:
        links = self._routes.get(src, ())
        return AUTOPILOT in links or CAMERA in links

    def forget(self, link: LinkId) -> None:
        """A ground station's link went away: no route leads there any more."""
        for key in list(self._routes):
            self._routes[key].discard(link)
            if not self._routes[key]:
                del self._routes[key]

    def heard(self, link: LinkId) -> list[tuple[int, int]]:
        """The (system, component) pairs heard on ``link``."""
        return sorted(k for k, v in self._routes.items() if link in v)

    def route(self, msg: Any, src_link: LinkId, links: Iterable[LinkId]) -> list[LinkId] | None:
        """Where a frame that arrived on ``src_link`` goes, among ``links``; None if dropped as a loop.

        Learns the frame's source on ``src_link`` (unless it is a loop).
        """
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if src_link not in (AUTOPILOT, CAMERA):
            if self._vehicle_side(src):
                self.counters.loops_dropped += 1
                return None
        elif src_link == AUTOPILOT and CAMERA in self._routes.get(src, ()):
            self.counters.loops_dropped += 1
            return None
        self._routes.setdefault(src, set()).add(src_link)
        ts, tc = targets_of(msg)
        others = [link for link in links if link != src_link]
        if ts == 0:
            dests = others
        else:
            reach: set[LinkId] = set()
            for (s, c), where in self._routes.items():
                if s == ts and (tc == 0 or c == tc):
                    reach |= where
            dests = [link for link in others if link in reach]
        if dests:
            self.counters.forwarded += 1
        else:
            self.counters.unroutable += 1
        return dests
