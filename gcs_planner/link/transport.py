"""A vehicle link's transport: MAVLink frames over one UDP socket (asyncio, ``udpout``-like).

The socket is connected towards the vehicle's own endpoint; the ground station *sends first*
(its heartbeat), so a simulator or autopilot that answers every peer which sends to it starts
talking back. Frames are parsed and encoded by the sans-IO
:class:`protocol.mavlink_codec.MavlinkCodec` (signing included). Use as an async context
manager: entering opens the socket, leaving closes it.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from protocol.mavlink_codec import MavlinkCodec
from protocol.udp_url import parse_udp_url

__all__ = ["UdpTransport"]

log = logging.getLogger(__name__)


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, transport: UdpTransport) -> None:
        self.owner = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.owner.on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the vehicle is down: expected during an outage.
        self.owner.socket_errors += 1


class UdpTransport:
    """MAVLink over UDP towards ``url`` (``udp:HOST:PORT``).

    Args:
        url: the vehicle's endpoint.
        codec: parses what arrives, encodes (and signs) what is sent.
        on_message: called with (decoded message, monotonic receive time) for each frame.
        on_frame: called with (raw frame bytes, sent: bool) for every frame (tlog).
        on_vehicle_frame: called with each raw frame received and its source system (router).
    """

    def __init__(self, url: str, codec: MavlinkCodec, on_message: Callable[[Any, float], None], *,
                 on_frame: Callable[[bytes, bool], None] | None = None,
                 on_vehicle_frame: Callable[[bytes, int], None] | None = None) -> None:
        self.url = url
        self.host, self.port = parse_udp_url(url)
        self.codec = codec
        self.socket_errors = 0
        self._on_message = on_message
        self._on_frame = on_frame
        self._on_vehicle_frame = on_vehicle_frame
        self._transport: asyncio.DatagramTransport | None = None

    async def __aenter__(self) -> UdpTransport:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), remote_addr=(self.host, self.port))
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    @property
    def opened(self) -> bool:
        """True once the socket was opened (the transport entered)."""
        return self._transport is not None

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._transport is not None:
            self._transport.close()

    def send(self, msg: Any) -> None:
        """Encode (and sign) ``msg`` and send it."""
        self.send_raw(self.codec.encode(msg, now_unix_s=time.time()))

    def send_raw(self, raw: bytes) -> None:
        """Send one already encoded frame (dropped while the socket is not open)."""
        if self._transport is None or self._transport.is_closing():
            return
        self._transport.sendto(raw)
        if self._on_frame is not None:
            self._on_frame(raw, True)

    def on_datagram(self, data: bytes) -> None:
        """Parse one datagram; each good frame goes to the callbacks (one bad one never stops it)."""
        now = time.monotonic()
        for msg in self.codec.parse(data):
            raw = bytes(msg.get_msgbuf())
            if self._on_frame is not None:
                self._on_frame(raw, False)
            if self._on_vehicle_frame is not None:
                self._on_vehicle_frame(raw, msg.get_srcSystem())
            try:
                self._on_message(msg, now)
            except Exception:  # noqa: BLE001 - one odd message must not kill the link
                log.exception("%s: error handling %s", self.url, msg.get_type())
