"""A vehicle link's transport: MAVLink frames over UDP (sending first or bound) or TCP (asyncio).

One interface for the three address kinds of :func:`protocol.endpoints.parse_endpoint`
(:func:`gcs_planner.link.tcp_transport.open_transport` picks the class):

- ``udp:HOST:PORT`` (:class:`UdpTransport`): a socket connected towards the vehicle's endpoint;
  the ground station *sends first* (its heartbeat), so a simulator or autopilot that answers
  every peer which sends to it starts talking back;
- ``udpin:HOST:PORT`` (:class:`UdpInTransport`): bound to HOST:PORT; the vehicle (ArduPilot's
  ``udpclient:``, MAVProxy's ``--out``) sends first, and what the ground station sends goes to
  the peer that sent last; until one has, frames to send are dropped and counted (``unsent``);
- ``tcp:HOST:PORT`` (:class:`gcs_planner.link.tcp_transport.TcpTransport`): a TCP client of
  ArduPilot SITL's serial ports, reconnecting with backoff.

Frames are parsed and encoded by the sans-IO :class:`protocol.mavlink_codec.MavlinkCodec`
(signing included). Every transport is an async context manager: entering opens the socket
(or starts connecting), leaving closes it. The hooks are the same for all: ``on_message``
(decoded message, monotonic receive time), ``on_frame`` (raw frame, sent?) for the telemetry
log and ``on_vehicle_frame`` (raw frame, source system) for the router.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from protocol.endpoints import Endpoint, parse_endpoint
from protocol.mavlink_codec import MavlinkCodec

__all__ = ["MessageHook", "Transport", "UdpInTransport", "UdpTransport"]

log = logging.getLogger(__name__)

#: ``on_message(decoded message, monotonic receive time)``.
MessageHook = Callable[[Any, float], None]


class Transport:
    """What every transport shares: the codec, the hooks, the counters (not opened by itself).

    Args:
        endpoint: the parsed address (or its text).
        codec: parses what arrives, encodes (and signs) what is sent.
        on_message: called with (decoded message, monotonic receive time) for each frame.
        on_frame: called with (raw frame bytes, sent: bool) for every frame (tlog).
        on_vehicle_frame: called with each raw frame received and its source system (router).
    """

    #: False for a byte stream (TCP): a frame split over two reads is kept for the next one.
    datagram = True

    def __init__(self, endpoint: Endpoint | str, codec: MavlinkCodec, on_message: MessageHook, *,
                 on_frame: Callable[[bytes, bool], None] | None = None,
                 on_vehicle_frame: Callable[[bytes, int], None] | None = None) -> None:
        self.endpoint = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self.url = self.endpoint.url
        self.host, self.port = self.endpoint.host, self.endpoint.port
        self.codec = codec
        self.socket_errors = 0
        #: frames that could not be sent (no peer yet, not connected)
        self.unsent = 0
        self._on_message = on_message
        self._on_frame = on_frame
        self._on_vehicle_frame = on_vehicle_frame

    async def __aenter__(self) -> Transport:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    async def open(self) -> None:
        """Open the socket (or start connecting)."""
        raise NotImplementedError

    @property
    def opened(self) -> bool:
        """True once the transport was opened (entered)."""
        raise NotImplementedError

    def close(self) -> None:
        """Close the socket (idempotent)."""
        raise NotImplementedError

    def _write(self, raw: bytes) -> bool:
        """Put one frame on the wire; False when it could not be sent now."""
        raise NotImplementedError

    def send(self, msg: Any) -> None:
        """Encode (and sign) ``msg`` and send it."""
        self.send_raw(self.codec.encode(msg, now_unix_s=time.time()))

    def send_raw(self, raw: bytes) -> None:
        """Send one already encoded frame (dropped and counted in ``unsent`` when it cannot go now)."""
        if not self._write(raw):
            self.unsent += 1
            return
        if self._on_frame is not None:
            self._on_frame(raw, True)

    def on_datagram(self, data: bytes) -> None:
        """Parse received bytes; each good frame goes to the callbacks (one bad one never stops it)."""
        now = time.monotonic()
        for msg in self.codec.parse(data, datagram=self.datagram):
            raw = bytes(msg.get_msgbuf())
            if self._on_frame is not None:
                self._on_frame(raw, False)
            if self._on_vehicle_frame is not None:
                self._on_vehicle_frame(raw, msg.get_srcSystem())
            try:
                self._on_message(msg, now)
            except Exception:  # noqa: BLE001 - one odd message must not kill the link
                log.exception("%s: error handling %s", self.url, msg.get_type())


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, transport: _UdpBase) -> None:
        self.owner = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.owner.peer = addr
        self.owner.on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the vehicle is down: expected during an outage.
        self.owner.socket_errors += 1


class _UdpBase(Transport):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._transport: asyncio.DatagramTransport | None = None
        #: the address the last datagram came from
        self.peer: tuple[str, int] | None = None

    @property
    def opened(self) -> bool:
        """True once the socket was opened (the transport entered)."""
        return self._transport is not None

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._transport is not None:
            self._transport.close()


class UdpTransport(_UdpBase):
    """MAVLink over UDP towards ``udp:HOST:PORT`` (the ground station sends first)."""

    async def open(self) -> None:
        """Open a socket connected to the vehicle's endpoint."""
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), remote_addr=(self.host, self.port))

    def _write(self, raw: bytes) -> bool:
        if self._transport is None or self._transport.is_closing():
            return False
        self._transport.sendto(raw)
        return True


class UdpInTransport(_UdpBase):
    """MAVLink over UDP bound to ``udpin:HOST:PORT``: the vehicle sends first, the last sender is answered."""

    async def open(self) -> None:
        """Bind HOST:PORT (an address in use is an OSError naming it)."""
        loop = asyncio.get_running_loop()
        try:
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Proto(self), local_addr=(self.host, self.port))
        except OSError as exc:
            raise OSError(exc.errno, f"{self.url}: cannot bind {self.host}:{self.port}: {exc.strerror}") from exc
        log.info("%s: listening, waiting for the vehicle to send first", self.url)

    def _write(self, raw: bytes) -> bool:
        if self._transport is None or self._transport.is_closing() or self.peer is None:
            return False
        self._transport.sendto(raw, self.peer)
        return True
