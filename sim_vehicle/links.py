"""Each vehicle's impaired radio link (``--link``): which vehicles, which settings, which generators.

The last ``--link`` spec naming a vehicle decides its link (later specs override earlier ones
for the vehicles they name; a clean spec such as ``2:loss=0`` restores a perfect link). Two
generators per vehicle are spawned from the world's ``link`` stream in system-id order
(vehicle i: child 2i for vehicle -> ground, 2i+1 for ground -> vehicle), for every vehicle
whether impaired or not, so one vehicle's fates do not depend on the others' settings and
``--seed`` fixes the fate of every frame. The channels themselves are
``sim_vehicle.impairments``; the fleet (``sim_vehicle.fleet``) feeds them.

Fates are drawn per frame in submission order, so a lockstep run is repeatable under
impairments only when the ground station sends the same frames at the same hold points: a
retry timed by the wall clock (e.g. a command re-sent after a wall-clock timeout while its
first copy waits in a delayed uplink of a held clock) shifts every later fate of that link.
That is why, in lockstep, the links are clean until the world's first tick (the bring-up
hold at t = 0, :meth:`sim_vehicle.fleet.SimFleet._bringup_hold`): the ground station's bring-up,
with its wall-clock retries, happens then, and every frame after it is sent at a hold point.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_vehicle.impairments import ImpairedChannel, LinkImpairment, LinkSpec, LinkSpecError

__all__ = ["FleetLinks", "check_link_specs", "impairment_for"]


def impairment_for(specs: tuple[LinkSpec, ...], sysid: int) -> LinkImpairment | None:
    """The impairment of vehicle ``sysid`` (None: a perfect link)."""
    imp = None
    for spec in specs:
        if spec.applies_to(sysid):
            imp = spec.impairment
    return None if imp is None or imp.is_clean else imp


def check_link_specs(specs: tuple[LinkSpec, ...], count: int) -> None:
    """Raise :class:`LinkSpecError` when a spec names a vehicle the fleet does not have."""
    for spec in specs:
        extra = sorted(s for s in (spec.sysids or ()) if s > count)
        if extra:
            raise LinkSpecError(f"--link: there is no vehicle {extra[0]} (the fleet has {count})")


class FleetLinks:
    """The impaired channels of a fleet: ``down[i]`` / ``up[i]`` (None for a perfect link)."""

    def __init__(self, specs: tuple[LinkSpec, ...], count: int, link_rng: np.random.Generator) -> None:
        gens = link_rng.spawn(2 * count)
        self.down: list[ImpairedChannel[bytes] | None] = [None] * count
        self.up: list[ImpairedChannel[Any] | None] = [None] * count
        for i in range(count):
            imp = impairment_for(specs, i + 1)
            if imp is not None:
                self.down[i] = ImpairedChannel(imp, gens[2 * i])
                self.up[i] = ImpairedChannel(imp, gens[2 * i + 1])

    @property
    def any(self) -> bool:
        return any(ch is not None for ch in self.down)

    def counters(self, index: int) -> dict[str, int]:
        """``link_dropped``, ``link_duplicated``, ``link_delayed`` of both directions."""
        chans = [ch for ch in (self.down[index], self.up[index]) if ch is not None]
        return {"link_dropped": sum(c.dropped for c in chans),
                "link_duplicated": sum(c.duplicated for c in chans),
                "link_delayed": sum(c.delayed for c in chans)}
