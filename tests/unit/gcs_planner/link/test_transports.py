"""The three transports over loopback: TCP client (reconnect, backoff, split frames), UDP bound, UDP out.

Real sockets on 127.0.0.1 (free ports), asyncio; every wait is on an event or a condition,
bounded by a generous timeout.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket

import pytest

from gcs_planner.link.tcp_transport import TcpTransport, open_transport
from gcs_planner.link.transport import UdpInTransport, UdpTransport
from protocol.endpoints import parse_endpoint
from protocol.mavlink_codec import MavlinkCodec, mavlink

HB = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15,
                                       mavlink.MAV_STATE_ACTIVE, 3)


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def until(cond, timeout_s: float = 10.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not cond():
            await asyncio.sleep(0.01)


def test_open_transport_picks_the_class_of_the_address():
    codec = MavlinkCodec(255, 190)
    for url, cls in [("tcp:127.0.0.1:5762", TcpTransport), ("udpin:0.0.0.0:14550", UdpInTransport),
                     ("udp:127.0.0.1:14560", UdpTransport), ("udpout:127.0.0.1:14560", UdpTransport)]:
        t = open_transport(url, codec, lambda m, t: None)
        assert type(t) is cls and t.url == parse_endpoint(url).url
    with pytest.raises(ValueError, match="expected an address like"):
        open_transport("serial:/dev/ttyUSB0:57600", codec, lambda m, t: None)


async def test_tcp_waits_for_the_server_reconnects_when_it_closes_and_joins_split_frames():
    port = _free_port()
    got: list[str] = []
    frames: list[tuple[bytes, bool]] = []
    t = TcpTransport(f"tcp:127.0.0.1:{port}", MavlinkCodec(255, 190), lambda m, now: got.append(m.get_type()),
                     on_frame=lambda raw, sent: frames.append((raw, sent)))
    vehicle = MavlinkCodec(1, 1)
    received: list[bytes] = []
    conns: list[asyncio.StreamWriter] = []

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        conns.append(writer)
        raw = vehicle.encode(HB)
        writer.write(raw[:5])  # a frame split over two reads
        await writer.drain()
        await asyncio.sleep(0.05)
        writer.write(raw[5:] + vehicle.encode(HB))
        await writer.drain()
        with contextlib.suppress(ConnectionError):
            received.append(await reader.read(1000))

    async with t:
        t.send(HB)  # not connected yet: dropped and counted
        assert t.unsent == 1
        await until(lambda: t.connect_failures >= 2)  # nobody listens yet: it keeps trying
        server = await asyncio.start_server(serve, "127.0.0.1", port)
        try:
            await until(lambda: len(got) == 2)
            assert t.connects == 1 and got == ["HEARTBEAT", "HEARTBEAT"]
            t.send(HB)
            await until(lambda: bool(received))
            assert MavlinkCodec(1, 1).parse(received[0])[0].get_type() == "HEARTBEAT"
            conns[0].close()  # the autopilot restarts: the server drops us
            await until(lambda: t.connects == 2 and len(got) == 4)
            assert t.disconnects == 1
            assert [s for _, s in frames].count(False) == 4 and [s for _, s in frames].count(True) == 1
        finally:
            server.close()
            await server.wait_closed()
    assert not t.connected.is_set()


async def test_udpin_answers_the_peer_that_sent_last():
    port = _free_port(socket.SOCK_DGRAM)
    got: list[int] = []
    t = UdpInTransport(f"udpin:127.0.0.1:{port}", MavlinkCodec(255, 190), lambda m, now: got.append(m.get_srcSystem()))
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.setblocking(False)
    try:
        async with t:
            t.send(HB)  # nobody has sent yet: nowhere to send
            assert t.unsent == 1
            peer.sendto(MavlinkCodec(7, 1).encode(HB), ("127.0.0.1", port))
            await until(lambda: got == [7])
            assert t.peer == peer.getsockname()
            t.send(HB)
            loop = asyncio.get_running_loop()
            data = await asyncio.wait_for(loop.sock_recv(peer, 1000), 5.0)
            assert MavlinkCodec(7, 1).parse(data)[0].get_srcSystem() == 255
    finally:
        peer.close()


async def test_udpin_on_a_taken_port_names_the_address():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        t = UdpInTransport(f"udpin:127.0.0.1:{port}", MavlinkCodec(255, 190), lambda m, now: None)
        with pytest.raises(OSError, match=f"udpin:127.0.0.1:{port}: cannot bind"):
            await t.open()
