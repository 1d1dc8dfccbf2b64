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

One command is not forwarded: ``MAV_CMD_DO_SET_ROI_LOCATION`` (``COMMAND_LONG`` or
``COMMAND_INT``, what QGroundControl's "ROI" sends) to a fleet vehicle designates the target
for the ground station (an operator's cue, :mod:`gcs_planner.cue`). ``on_roi(msg)`` takes it
and returns the MAV_RESULT, which the router answers the tool with a ``COMMAND_ACK`` from the
addressed vehicle's system and component (signed with ``key`` when the run signs); the
vehicle never sees it. Only the tool's commands are read so: the ground station's own
commands to its vehicles go over the links, not through here.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable
from typing import Any, Protocol

from protocol.endpoints import EndpointKind, parse_endpoint
from protocol.mavlink_codec import MavlinkCodec, mavlink

__all__ = ["Router"]

log = logging.getLogger(__name__)


def is_roi_command(msg: Any) -> bool:
    """True for a ``COMMAND_LONG`` / ``COMMAND_INT`` of ``MAV_CMD_DO_SET_ROI_LOCATION``."""
    return (msg.get_type() in ("COMMAND_LONG", "COMMAND_INT")
            and int(getattr(msg, "command", -1)) == mavlink.MAV_CMD_DO_SET_ROI_LOCATION)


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
        on_roi: takes a tool's DO_SET_ROI_LOCATION, returns the MAV_RESULT (None: forwarded like the rest).
        key: the run's signing key, for those acknowledgements.
    """

    def __init__(self, url: str, resolve: Callable[[int], Iterable[RawSink]], *,
                 on_roi: Callable[[Any], int] | None = None, key: bytes | None = None) -> None:
        ep = parse_endpoint(url)
        if ep.kind is not EndpointKind.UDPOUT:
            raise ValueError(f"--out routes to a tool listening on UDP: expected udp:HOST:PORT, got {url!r}")
        self.url = ep.url
        self.host, self.port = ep.host, ep.port
        self._resolve = resolve
        self._codec = MavlinkCodec(255, 190)  # parse only; never encodes
        self._transport: asyncio.DatagramTransport | None = None
        self.to_client = 0
        self.from_client = 0
        self.undeliverable = 0
        self.socket_errors = 0
        self.roi_commands = 0  # DO_SET_ROI_LOCATION commands taken as cues (answered, not forwarded)
        self._on_roi = on_roi
        self._key = key
        self._ack_codecs: dict[tuple[int, int], MavlinkCodec] = {}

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
            if self._on_roi is not None and is_roi_command(msg):
                self._answer_roi(msg, target or int(getattr(links[0], "sysid", 0) or 0))
                continue
            for link in links:
                link.send_raw(raw)
            self.from_client += 1

    def _answer_roi(self, msg: Any, sysid: int) -> None:
        """Take a tool's DO_SET_ROI_LOCATION as a cue and acknowledge it as vehicle ``sysid``."""
        assert self._on_roi is not None
        try:
            result = int(self._on_roi(msg))
        except Exception:  # a cue that cannot be taken must not stop the route
            log.exception("router: DO_SET_ROI_LOCATION not taken")
            result = int(mavlink.MAV_RESULT_FAILED)
        self.roi_commands += 1
        comp = int(getattr(msg, "target_component", 0) or 1)
        codec = self._ack_codecs.get((sysid, comp))
        if codec is None:
            codec = self._ack_codecs[(sysid, comp)] = MavlinkCodec(sysid, comp, key=self._key)
        ack = mavlink.MAVLink_command_ack_message(int(msg.command), result, 0, 0, msg.get_srcSystem(),
                                                 msg.get_srcComponent())
        if self._transport is not None and not self._transport.is_closing():
            self._transport.sendto(codec.encode(ack))

    def counters(self) -> dict[str, Any]:
        """The route's counters for the run summary (``extra.routers``)."""
        return {"url": self.url, "to_client": self.to_client, "from_client": self.from_client,
                "undeliverable": self.undeliverable, "roi_commands": self.roi_commands}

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
