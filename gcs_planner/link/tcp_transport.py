"""MAVLink over a TCP client connection (``tcp:HOST:PORT``, ArduPilot SITL's serial ports), asyncio.

A SITL serial port is a TCP server (5760 + 10 N and up). The connection is made in a task of
its own started when the transport is entered, and made again whenever it fails or the server
closes it (an autopilot that is not up yet, or was restarted): after 0.2 s, doubling up to 5 s,
back to 0.2 s once a connection has delivered bytes. Every connect, close and failure is counted
(:attr:`TcpTransport.connects`, ``disconnects``, ``connect_failures``) and logged (a failure once
per outage, not at every retry). While not connected, frames to send are dropped and counted
(``unsent``); a partial frame of a closed connection is discarded
(:meth:`protocol.mavlink_codec.MavlinkCodec.reset_stream`).

A SITL serial port serves one client at a time; a second client's ``connect()`` succeeds but
receives nothing until the first leaves (``docs/ardupilot.md``): the link's silence watch then
reports the vehicle as never heard, as it would any silent vehicle.

:func:`open_transport` picks the transport for any address kind (UDP ones from
:mod:`gcs_planner.link.transport`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Callable
from typing import Any

from gcs_planner.link.transport import MessageHook, Transport, UdpInTransport, UdpTransport
from protocol.endpoints import Endpoint, EndpointKind, parse_endpoint
from protocol.mavlink_codec import MavlinkCodec

__all__ = ["BACKOFF_MAX_S", "BACKOFF_MIN_S", "TcpTransport", "open_transport"]

log = logging.getLogger(__name__)

#: First and largest wait between connection attempts, wall seconds.
BACKOFF_MIN_S = 0.2
BACKOFF_MAX_S = 5.0
_READ_CHUNK = 65536


class TcpTransport(Transport):
    """MAVLink over a TCP client connection to ``tcp:HOST:PORT``, reconnecting (see the module doc)."""

    datagram = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._task: asyncio.Task[None] | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._closed = False
        self.connects = 0
        self.disconnects = 0
        self.connect_failures = 0
        #: set while a connection is up (tests and callers may wait on it)
        self.connected = asyncio.Event()

    async def open(self) -> None:
        """Start connecting (in the background: an autopilot that is not up yet is waited for)."""
        self._closed = False
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"tcp[{self.url}]")

    @property
    def opened(self) -> bool:
        """True once the transport was entered (connected or trying to)."""
        return self._task is not None

    def close(self) -> None:
        """Stop connecting and close the connection (idempotent)."""
        self._closed = True
        if self._task is not None and not self._task.done():
            self._task.cancel()
        self._drop_writer()

    def _drop_writer(self) -> None:
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
            self._writer = None
        self.connected.clear()

    def _write(self, raw: bytes) -> bool:
        w = self._writer
        if w is None or w.is_closing():
            return False
        w.write(raw)
        return True

    async def _run(self) -> None:
        backoff = BACKOFF_MIN_S
        failing = False
        while not self._closed:
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError as exc:
                self.connect_failures += 1
                if not failing:
                    log.warning("%s: cannot connect (%s): retrying every %.1f-%.0f s",
                                self.url, exc.strerror or exc, BACKOFF_MIN_S, BACKOFF_MAX_S)
                    failing = True
                await asyncio.sleep(backoff)
                backoff = min(BACKOFF_MAX_S, 2 * backoff)
                continue
            failing = False
            sock = writer.get_extra_info("socket")
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.codec.reset_stream()
            self._writer = writer
            self.connects += 1
            self.connected.set()
            log.info("%s: connected (connection %d)", self.url, self.connects)
            got_bytes = False
            try:
                while True:
                    data = await reader.read(_READ_CHUNK)
                    if not data:
                        break
                    got_bytes = True
                    self.on_datagram(data)
            except OSError as exc:
                self.socket_errors += 1
                log.warning("%s: connection error: %s", self.url, exc)
            finally:
                self._drop_writer()
            if self._closed:
                return
            self.disconnects += 1
            log.warning("%s: connection closed by the vehicle (%d so far): reconnecting", self.url,
                        self.disconnects)
            backoff = BACKOFF_MIN_S if got_bytes else min(BACKOFF_MAX_S, 2 * backoff)
            await asyncio.sleep(backoff)


def open_transport(endpoint: Endpoint | str, codec: MavlinkCodec, on_message: MessageHook, *,
                   on_frame: Callable[[bytes, bool], None] | None = None,
                   on_vehicle_frame: Callable[[bytes, int], None] | None = None) -> Transport:
    """The transport for ``endpoint``'s kind (not opened yet: enter it).

    Raises:
        ValueError: an address :func:`protocol.endpoints.parse_endpoint` refuses.
    """
    ep = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
    cls: type[Transport] = {EndpointKind.UDPOUT: UdpTransport, EndpointKind.UDPIN: UdpInTransport,
                            EndpointKind.TCP: TcpTransport}[ep.kind]
    return cls(ep, codec, on_message, on_frame=on_frame, on_vehicle_frame=on_vehicle_frame)
