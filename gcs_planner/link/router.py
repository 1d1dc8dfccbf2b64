"""``--out udp:HOST:PORT``: route the whole fleet over one UDP link, like mavlink-router.

Everything the vehicles send to the ground station is forwarded, frame by frame and byte
for byte (signatures intact), to HOST:PORT, where a QGroundControl or MAVProxy listening
(``udpin``) sees every UAV under its own system id. What that tool sends back to us is
parsed (to read ``target_system``, without checking signatures: the vehicle checks them)
and the raw frame is delivered to the vehicle it addresses; ``target_system`` 0 or a
message without a target goes to every vehicle. Replies come back to the ground station's
link socket and are forwarded out like any other vehicle traffic.

The router does not re-sign: with ``--signing-key`` the attached tool must sign with the
same key (MAVProxy: ``signing key <passphrase>``) or the vehicles reject its frames.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable
from typing import Protocol

from protocol.mavlink_codec import MavlinkCodec
from protocol.udp_url import parse_udp_url

__all__ = ["Router"]

log = logging.getLogger(__name__)


class RawSink(Protocol):
    """Where a routed frame goes: a vehicle link (:meth:`gcs_planner.link.vehicle_link.VehicleLink.send_raw`)."""

    def send_raw(self, raw: bytes) -> None: ...


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, router: Router) -> None:
        self.router = router

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.router._from_client(data)

    def error_received(self, exc: Exception) -> None:
        self.router.socket_errors += 1  # nobody listening at the out address yet


class Router:
    """One outgoing UDP route.

    Args:
        url: ``udp:HOST:PORT`` of the listening tool.
        resolve: ``resolve(target_system)`` -> the links to deliver to (0 = all).
    """

    def __init__(self, url: str, resolve: Callable[[int], Iterable[RawSink]]) -> None:
        self.url = url
        self.host, self.port = parse_udp_url(url)
        self._resolve = resolve
        self._codec = MavlinkCodec(255, 190)  # parse only; never encodes
        self._transport: asyncio.DatagramTransport | None = None
        self.to_client = 0
        self.from_client = 0
        self.undeliverable = 0
        self.socket_errors = 0

    def from_vehicle(self, raw: bytes, src_sysid: int) -> None:
        """Forward one raw frame received from a vehicle to the attached tool."""
        if self._transport is None or self._transport.is_closing():
            return
        self._transport.sendto(raw)
        self.to_client += 1

    def _from_client(self, data: bytes) -> None:
        for msg in self._codec.parse(data):
            raw = bytes(msg.get_msgbuf())
            target = int(getattr(msg, "target_system", 0) or 0)
            links = list(self._resolve(target))
            if not links:
                self.undeliverable += 1
                continue
            for link in links:
                link.send_raw(raw)
            self.from_client += 1

    @property
    def rejected_frames(self) -> int:
        """Frames from the tool the codec rejected (bad CRC, garbage, ...)."""
        return self._codec.counters.rejected

    async def run(self) -> None:
        """Open the route's socket and forward in both directions until cancelled."""
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), remote_addr=(self.host, self.port))
        log.info("router: fleet routed to %s", self.url)
        try:
            await asyncio.Future()  # until cancelled
        finally:
            self._transport.close()
