"""MAVLink FTP server of one vehicle with an empty, read-only file system (pure).

The simulated autopilot has no files (no ``@PARAM/param.pck``, no logs), so every request is
answered at once, as the MAVLink FTP protocol (https://mavlink.io/en/services/ftp.html)
prescribes, and a client falls back to the plain protocols (MAVProxy then downloads the
parameters with PARAM_REQUEST_LIST). Every request gets exactly one ACK or NAK, whatever
its session id and whatever other session a client (or another client) has in progress;
``target_system`` 0 (broadcast) is answered like our own id.

Replies (payload header: seq, session, opcode, size, req_opcode, burst_complete, padding,
offset; then data): ``seq`` = request seq + 1, the request's session, ``req_opcode`` = the
request's opcode; a NAK carries one data byte, the MAV_FTP_ERR code.

=====================================  ==============================================
request                                reply
=====================================  ==============================================
None                                   ACK (the spec: ignored, always ACKed)
ResetSessions                          ACK (no session is ever open)
TerminateSession, ReadFile,            NAK InvalidSession (no session is ever open)
BurstReadFile, WriteFile
ListDirectory (and MAVProxy's          NAK EOF for the root ("", "/", "."): an empty
ListDirectoryWithTime, 16)             directory; NAK FileNotFound for any other path
OpenFileRO, OpenFileWO, CalcFileCRC32, NAK FileNotFound
RemoveFile, TruncateFile, Rename
CreateFile, CreateDirectory            NAK FileProtected (read-only file system)
RemoveDirectory                        NAK FileProtected for the root, else FileNotFound
anything else                          NAK UnknownCommand
=====================================  ==============================================

A retransmitted request (same client, seq, session and opcode as the client's last one) gets
the very same reply again, as the protocol's loss recovery expects. An ACK or NAK sent to us
is not a request and is ignored.
"""

from __future__ import annotations

import struct
from collections import OrderedDict
from typing import Any

from protocol.mavlink_codec import mavlink as ml

__all__ = ["FtpServer", "HEADER", "PAYLOAD_LEN", "ftp_payload"]

#: seq (uint16), session, opcode, size, req_opcode, burst_complete, padding (uint8), offset (uint32)
HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251  # FILE_TRANSFER_PROTOCOL.payload
MAX_DATA = PAYLOAD_LEN - HEADER.size  # 239
#: MAVProxy's ListDirectoryWithTime extension (not in the dialect's MAV_FTP_OPCODE).
OPCODE_LIST_DIRECTORY_WITH_TIME = 16
_MAX_CLIENTS = 16  # retransmission caches kept (least recently heard dropped first)

_ROOT = ("", "/", ".")
_NO_SESSION = frozenset({ml.MAV_FTP_OPCODE_TERMINATESESSION, ml.MAV_FTP_OPCODE_READFILE,
                         ml.MAV_FTP_OPCODE_BURSTREADFILE, ml.MAV_FTP_OPCODE_WRITEFILE})
_NOT_FOUND = frozenset({ml.MAV_FTP_OPCODE_OPENFILERO, ml.MAV_FTP_OPCODE_OPENFILEWO,
                        ml.MAV_FTP_OPCODE_CALCFILECRC, ml.MAV_FTP_OPCODE_REMOVEFILE,
                        ml.MAV_FTP_OPCODE_TRUNCATEFILE, ml.MAV_FTP_OPCODE_RENAME})
_PROTECTED = frozenset({ml.MAV_FTP_OPCODE_CREATEFILE, ml.MAV_FTP_OPCODE_CREATEDIRECTORY})
_LIST = frozenset({ml.MAV_FTP_OPCODE_LISTDIRECTORY, OPCODE_LIST_DIRECTORY_WITH_TIME})


def ftp_payload(seq: int, session: int, opcode: int, data: bytes = b"", *, req_opcode: int = 0,
                offset: int = 0, size: int | None = None) -> bytes:
    """A 251-byte FILE_TRANSFER_PROTOCOL payload (header + data, zero padded)."""
    data = bytes(data[:MAX_DATA])
    head = HEADER.pack(seq & 0xFFFF, session & 0xFF, opcode, len(data) if size is None else size,
                       req_opcode, 0, 0, offset)
    return (head + data).ljust(PAYLOAD_LEN, b"\x00")


def _path(data: bytes) -> str:
    return data.split(b"\x00", 1)[0].decode("ascii", "replace").strip()


class FtpServer:
    """Answers FILE_TRANSFER_PROTOCOL requests addressed to system ``sysid``."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.requests = 0
        self.naks = 0
        self.retransmissions = 0
        self._last: OrderedDict[tuple[int, int], tuple[tuple[int, int, int], bytes]] = OrderedDict()

    def handle(self, msg: Any) -> list[Any]:
        """Replies to one FILE_TRANSFER_PROTOCOL message (none for ACKs/NAKs or other targets)."""
        if msg.target_system not in (0, self.sysid):
            return []
        p = bytes(msg.payload).ljust(PAYLOAD_LEN, b"\x00")
        seq, session, opcode, size, _req, _burst, _pad, offset = HEADER.unpack_from(p)
        if opcode in (ml.MAV_FTP_OPCODE_ACK, ml.MAV_FTP_OPCODE_NAK):
            return []
        client = (msg.get_srcSystem(), msg.get_srcComponent())
        key = (seq, session, opcode)
        last = self._last.get(client)
        if last is not None and last[0] == key:
            self.retransmissions += 1
            reply = last[1]
        else:
            self.requests += 1
            reply = self._answer(seq, session, opcode, p[HEADER.size:HEADER.size + min(size, MAX_DATA)])
            if reply[3] == ml.MAV_FTP_OPCODE_NAK:
                self.naks += 1
        self._last[client] = (key, reply)
        self._last.move_to_end(client)
        while len(self._last) > _MAX_CLIENTS:
            self._last.popitem(last=False)
        return [ml.MAVLink_file_transfer_protocol_message(0, client[0], client[1], list(reply))]

    @staticmethod
    def _answer(seq: int, session: int, opcode: int, data: bytes) -> bytes:
        def ack() -> bytes:
            return ftp_payload(seq + 1, session, ml.MAV_FTP_OPCODE_ACK, req_opcode=opcode)

        def nak(err: int) -> bytes:
            return ftp_payload(seq + 1, session, ml.MAV_FTP_OPCODE_NAK, bytes([err]), req_opcode=opcode)

        if opcode in (ml.MAV_FTP_OPCODE_NONE, ml.MAV_FTP_OPCODE_RESETSESSION):
            return ack()
        if opcode in _NO_SESSION:
            return nak(ml.MAV_FTP_ERR_INVALIDSESSION)
        if opcode in _LIST:
            return nak(ml.MAV_FTP_ERR_EOF if _path(data) in _ROOT else ml.MAV_FTP_ERR_FILENOTFOUND)
        if opcode in _NOT_FOUND:
            return nak(ml.MAV_FTP_ERR_FILENOTFOUND)
        if opcode in _PROTECTED:
            return nak(ml.MAV_FTP_ERR_FILEPROTECTED)
        if opcode == ml.MAV_FTP_OPCODE_REMOVEDIRECTORY:
            return nak(ml.MAV_FTP_ERR_FILEPROTECTED if _path(data) in _ROOT else ml.MAV_FTP_ERR_FILENOTFOUND)
        return nak(ml.MAV_FTP_ERR_UNKNOWNCOMMAND)
