"""MAVLink FTP of a simulated vehicle: every request answered, whatever the session, broadcast too.

MAVProxy picks a fresh session id per operation and may run several at once, and it can ask
before it knows the vehicle's system id (target_system 0); an unanswered request ends in
"FTP: request timed out" after ten retries. Frames go through real codecs, as on the wire.
"""

from __future__ import annotations

import pytest

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import MavlinkCodec
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.scenario import load_scenario
from sim_vehicle.vehicle.ftp import HEADER, ftp_payload
from sim_vehicle.vehicle.plane import Vehicle
from sim_vehicle.vehicle.telemetry import fleet_snapshot
from sim_vehicle.world import World
from uavworld.guidance import FleetNav


class Link:
    """One vehicle (sysid 1) and a ground station ``src`` (sysid, compid) on real codecs."""

    def __init__(self) -> None:
        sc = load_scenario("urban1")
        world = World(sc, seed=0, n_uavs=1)
        origin = GeoOrigin(sc.origin.lat_deg, sc.origin.lon_deg, sc.origin.alt_m)
        self.vehicle = Vehicle(0, world, FleetNav(1), origin, lambda: fleet_snapshot(world, origin, None))
        self.rx = MavlinkCodec(1, 1, own_system_id=1)
        self.gcs = {src: MavlinkCodec(*src) for src in ((255, 190), (250, 191))}
        self.back = MavlinkCodec(255, 190)
        self.tx = MavlinkCodec(1, 1)

    def request(self, seq: int, session: int, opcode: int, data: bytes = b"", *, target: int = 1,
                src: tuple[int, int] = (255, 190)) -> list:
        msg = ml.MAVLink_file_transfer_protocol_message(0, target, 1, list(ftp_payload(seq, session, opcode, data)))
        out = []
        for m in self.rx.parse(self.gcs[src].encode(msg)):
            out += self.vehicle.handle(m, 0.0)
        return [r for o in out for r in self.back.parse(self.tx.encode(o))]


def reply(msgs: list, src: tuple[int, int] = (255, 190)) -> tuple[int, int, int, int, int, bytes]:
    """(seq, session, opcode, req_opcode, size, data) of the one FTP reply, addressed to ``src``."""
    assert len(msgs) == 1 and msgs[0].get_type() == "FILE_TRANSFER_PROTOCOL"
    m = msgs[0]
    assert (m.target_system, m.target_component) == src
    p = bytes(m.payload)
    seq, session, opcode, size, req, _b, _pad, _off = HEADER.unpack_from(p)
    return seq, session, opcode, req, size, p[HEADER.size:HEADER.size + size]


ACK, NAK = ml.MAV_FTP_OPCODE_ACK, ml.MAV_FTP_OPCODE_NAK


def test_a_broadcast_request_is_answered() -> None:
    link = Link()
    seq, session, opcode, req, size, data = reply(
        link.request(0, 42, ml.MAV_FTP_OPCODE_OPENFILERO, b"@PARAM/param.pck?withdefaults=1", target=0))
    assert (seq, session, opcode, req) == (1, 42, NAK, ml.MAV_FTP_OPCODE_OPENFILERO)
    assert (size, data) == (1, bytes([ml.MAV_FTP_ERR_FILENOTFOUND]))  # no files: clients fall back


def test_a_second_session_and_a_second_client_are_answered_each_on_their_own() -> None:
    link = Link()
    first = reply(link.request(0, 200, ml.MAV_FTP_OPCODE_LISTDIRECTORY, b"/"))
    second = reply(link.request(0, 201, ml.MAV_FTP_OPCODE_OPENFILERO, b"foo.txt"))  # while 200 lists
    third = reply(link.request(5, 17, ml.MAV_FTP_OPCODE_LISTDIRECTORY, b"/", src=(250, 191)), src=(250, 191))
    again = reply(link.request(1, 200, ml.MAV_FTP_OPCODE_LISTDIRECTORY, b"/"))
    assert first[:4] == (1, 200, NAK, ml.MAV_FTP_OPCODE_LISTDIRECTORY) and first[5] == bytes([ml.MAV_FTP_ERR_EOF])
    assert second[:4] == (1, 201, NAK, ml.MAV_FTP_OPCODE_OPENFILERO)
    assert third[:2] == (6, 17) and third[5] == bytes([ml.MAV_FTP_ERR_EOF])
    assert again[:2] == (2, 200)


def test_reset_terminate_and_none() -> None:
    link = Link()
    assert reply(link.request(3, 9, ml.MAV_FTP_OPCODE_RESETSESSION))[:5] == (4, 9, ACK, ml.MAV_FTP_OPCODE_RESETSESSION, 0)
    assert reply(link.request(4, 9, ml.MAV_FTP_OPCODE_NONE))[2] == ACK
    term = reply(link.request(5, 9, ml.MAV_FTP_OPCODE_TERMINATESESSION))
    assert term[2:4] == (NAK, ml.MAV_FTP_OPCODE_TERMINATESESSION) and term[5] == bytes([ml.MAV_FTP_ERR_INVALIDSESSION])


@pytest.mark.parametrize(("opcode", "data", "err"), [
    (ml.MAV_FTP_OPCODE_READFILE, b"", ml.MAV_FTP_ERR_INVALIDSESSION),
    (ml.MAV_FTP_OPCODE_BURSTREADFILE, b"", ml.MAV_FTP_ERR_INVALIDSESSION),
    (ml.MAV_FTP_OPCODE_WRITEFILE, b"xyz", ml.MAV_FTP_ERR_INVALIDSESSION),
    (16, b"/", ml.MAV_FTP_ERR_EOF),  # MAVProxy's ListDirectoryWithTime: an empty root too
    (ml.MAV_FTP_OPCODE_LISTDIRECTORY, b"/APM/LOGS", ml.MAV_FTP_ERR_FILENOTFOUND),
    (ml.MAV_FTP_OPCODE_CALCFILECRC, b"/x", ml.MAV_FTP_ERR_FILENOTFOUND),
    (ml.MAV_FTP_OPCODE_CREATEFILE, b"/x", ml.MAV_FTP_ERR_FILEPROTECTED),
    (ml.MAV_FTP_OPCODE_CREATEDIRECTORY, b"/d", ml.MAV_FTP_ERR_FILEPROTECTED),
    (ml.MAV_FTP_OPCODE_REMOVEDIRECTORY, b"/", ml.MAV_FTP_ERR_FILEPROTECTED),
    (ml.MAV_FTP_OPCODE_REMOVEFILE, b"/x", ml.MAV_FTP_ERR_FILENOTFOUND),
    (99, b"", ml.MAV_FTP_ERR_UNKNOWNCOMMAND),
])
def test_every_other_request_gets_its_nak(opcode: int, data: bytes, err: int) -> None:
    seq, session, op, req, size, payload = reply(Link().request(10, 3, opcode, data))
    assert (seq, session, op, req, size, payload) == (11, 3, NAK, opcode, 1, bytes([err]))


def test_a_retransmitted_request_gets_the_same_reply_and_replies_are_not_requests() -> None:
    link = Link()
    a = link.request(7, 4, ml.MAV_FTP_OPCODE_OPENFILERO, b"a")
    b = link.request(7, 4, ml.MAV_FTP_OPCODE_OPENFILERO, b"a")
    assert bytes(a[0].payload) == bytes(b[0].payload)
    v = link.vehicle
    assert (v.ftp.requests, v.ftp.retransmissions, v.counters.ftp_nak) == (1, 1, 1)
    assert link.request(8, 4, ACK) == [] and link.request(8, 4, NAK) == []
    assert link.request(9, 4, ml.MAV_FTP_OPCODE_OPENFILERO, b"a", target=2) == []  # not for us
