"""An in-process simulated fleet over fake transports (no sockets): for SimFleet-level unit tests."""

from __future__ import annotations

import time

from sim_vehicle.config import SimConfig
from sim_vehicle.fleet import SimFleet

__all__ = ["PEER", "FakeTransport", "wired_fleet"]

#: The one ground-station address every vehicle knows.
PEER = ("127.0.0.1", 9)


class FakeTransport:
    """Collects what a vehicle's socket would send."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append(data)


def wired_fleet(cfg: SimConfig) -> tuple[SimFleet, list[FakeTransport]]:
    """A started SimFleet whose vehicles each have a fake transport and know :data:`PEER`."""
    fleet = SimFleet(cfg, boot_unix_s=1.8e9)
    trs = []
    for i in range(cfg.count):
        trs.append(FakeTransport())
        fleet.transports[i] = trs[-1]
        fleet.peers[i][PEER] = time.monotonic()
    fleet.start()
    return fleet, trs
