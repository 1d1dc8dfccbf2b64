"""Sans-IO MAVLink 2 codec: bytes in -> messages out, messages in -> bytes out, with signing.

Wraps pymavlink's generated dialect (``pymavlink.dialects.v20.ardupilotmega`` by default,
any generated v2 dialect module works) as a pure parser/encoder. No sockets, no clocks: the
caller feeds the bytes it received and passes the wall time when it wants signed output. The
simulator's UDP endpoints and the ground station's links both use it.

API::

    from protocol.mavlink_codec import MavlinkCodec, signing_key, mavlink

    codec = MavlinkCodec(system_id=1, component_id=1,           # our identity when encoding
                         own_system_id=1,                        # drop frames targeted elsewhere
                         key=signing_key("my passphrase"))       # optional MAVLink 2 signing
    msgs = codec.parse(datagram)            # list of accepted pymavlink messages
    data = codec.encode(mavlink.MAVLink_heartbeat_message(...), now_unix_s=time.time())
    codec.counters                          # RxCounters: frames_ok, bad_crc, garbage, ...

Parsing rules (each rejected frame increments exactly one counter and is dropped; the
parser never raises on wire data):

- ``garbage``: a run of bytes that does not start a frame (not 0xFE/0xFD) or a v2 frame with
  unknown incompatibility flags. Counted once per run.
- ``truncated``: a frame whose declared length runs past the end of the datagram (with
  ``datagram=True``, the default for UDP). With ``datagram=False`` (a byte stream, e.g. TCP or
  serial) the partial frame is kept for the next call instead.
- ``bad_crc``: the checksum (with the message's CRC_EXTRA) does not match. The parser then
  resynchronises one byte after the bad frame's start, as the reference C parser does.
- ``unknown_msgid``: a message id the dialect does not know (its CRC cannot be checked).
- ``wrong_target``: the message has a ``target_system`` that is neither 0 (broadcast) nor
  ``own_system_id`` (only when ``own_system_id`` is given).
- ``unsigned``: signing is on and the frame is unsigned (and not allowed by
  ``allow_unsigned``, which by default admits only RADIO_STATUS, id 109, as the signing spec
  suggests).
- ``bad_signature``: signing is on and the signature is wrong, or its timestamp breaks the
  spec's rules: not newer than the last one of the same (link id, system, component) stream,
  or a new stream more than one minute (6,000,000 units) behind our own timestamp.

Signing (https://mavlink.io/en/guide/message_signing.html): the 32-byte key is SHA-256 of a
passphrase (what MAVProxy's ``signing setup <passphrase>`` uses) or a raw key given as 64
hex characters, see :func:`signing_key`. Timestamps count 10 microseconds since
2015-01-01 00:00 UTC. Outgoing timestamps are ``max(last + 1, now)`` where ``now`` comes
from the caller's ``now_unix_s`` (the wall clock: signing timestamps must be comparable with
other systems' clocks, so they are deliberately *not* simulation time); a correctly signed
incoming frame with a larger timestamp advances ours (spec: adopt newer timestamps).
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from collections.abc import Callable
from dataclasses import dataclass, fields
from types import ModuleType
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "MavlinkCodec",
    "RxCounters",
    "SIGNING_EPOCH_UNIX_S",
    "mavlink",
    "signing_key",
    "signing_timestamp",
]

#: 2015-01-01T00:00:00Z, the epoch of MAVLink 2 signing timestamps.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new stream may be at most this far (10 us units) behind our timestamp (one minute).
_NEW_STREAM_WINDOW = 6_000_000
_STX_V1 = 0xFE
_STX_V2 = 0xFD
_IFLAG_SIGNED = 0x01
_SIG_LEN = 13
_RADIO_STATUS_ID = 109


def signing_key(secret: str | bytes) -> bytes:
    """The 32-byte signing key for a passphrase or a raw hex key.

    Args:
        secret: 32 raw bytes; or a string of exactly 64 hexadecimal characters (taken as the
            raw key); or any other string, a passphrase hashed with SHA-256 (as MAVProxy does).

    Raises:
        ValueError: for an empty secret or raw bytes that are not 32 long.
    """
    if isinstance(secret, bytes):
        if len(secret) != 32:
            raise ValueError(f"a raw signing key has 32 bytes, got {len(secret)}")
        return secret
    if not secret:
        raise ValueError("empty signing passphrase")
    if len(secret) == 64 and all(c in "0123456789abcdefABCDEF" for c in secret):
        return bytes.fromhex(secret)
    return hashlib.sha256(secret.encode("utf-8")).digest()


def signing_timestamp(unix_s: float) -> int:
    """Unix time (s) -> MAVLink 2 signing timestamp (10 us units since 2015-01-01 UTC)."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


@dataclass
class RxCounters:
    """What the parser accepted and rejected (see the module docstring for each reason)."""

    frames_ok: int = 0
    bytes_in: int = 0
    garbage: int = 0
    truncated: int = 0
    bad_crc: int = 0
    unknown_msgid: int = 0
    wrong_target: int = 0
    unsigned: int = 0
    bad_signature: int = 0

    @property
    def rejected(self) -> int:
        """Total frames/runs dropped for any reason."""
        return (self.garbage + self.truncated + self.bad_crc + self.unknown_msgid
                + self.wrong_target + self.unsigned + self.bad_signature)

    def as_dict(self) -> dict[str, int]:
        """Every counter by field name (the ``stats`` line's ``key=value`` pairs)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _default_allow_unsigned(msg_id: int) -> bool:
    return msg_id == _RADIO_STATUS_ID


class MavlinkCodec:
    """One MAVLink 2 link's parser and encoder state (sequence number, signing streams).

    Args:
        system_id: source system id written into encoded frames.
        component_id: source component id written into encoded frames.
        own_system_id: if given, frames whose ``target_system`` is another non-zero id are
            dropped and counted as ``wrong_target``.
        key: 32-byte signing key (see :func:`signing_key`); None disables signing.
        link_id: signing link id of our outgoing frames (0..255).
        allow_unsigned: with signing on, ``allow_unsigned(msg_id) -> bool`` decides which
            unsigned frames are still accepted; default: RADIO_STATUS only.
        dialect: a pymavlink generated MAVLink 2 dialect module (default ardupilotmega).
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        *,
        own_system_id: int | None = None,
        key: bytes | None = None,
        link_id: int = 0,
        allow_unsigned: Callable[[int], bool] = _default_allow_unsigned,
        dialect: ModuleType = mavlink,
    ) -> None:
        if not 0 <= link_id <= 255:
            raise ValueError("link_id must be 0..255")
        if key is not None and len(key) != 32:
            raise ValueError("signing key must be 32 bytes")
        self.dialect = dialect
        self.own_system_id = own_system_id
        self.counters = RxCounters()
        self._allow_unsigned = allow_unsigned
        self._key = key
        self._link_id = link_id
        # Separate pymavlink objects: the decoder never checks signatures itself (we do,
        # with spec-correct ordering), the encoder signs with pymavlink's sign_packet.
        self._dec = dialect.MAVLink(None, 0, 0)
        self._enc = dialect.MAVLink(None, system_id, component_id)
        self._tx_ts = 0
        self._streams: dict[tuple[int, int, int], int] = {}
        self._pending = bytearray()
        self.frames_out = 0
        if key is not None:
            self._enc.signing.secret_key = key
            self._enc.signing.link_id = link_id
            self._enc.signing.sign_outgoing = True

    # ------------------------------------------------------------------ properties

    @property
    def signing(self) -> bool:
        """True when outgoing frames are signed and incoming frames must be."""
        return self._key is not None

    @property
    def timestamp(self) -> int:
        """The last signing timestamp used or adopted (10 us units since 2015)."""
        return self._tx_ts

    @property
    def system_id(self) -> int:
        """The MAVLink system id this codec sends as."""
        return int(self._enc.srcSystem)

    # ------------------------------------------------------------------ encoding

    def encode(self, msg: Any, now_unix_s: float | None = None) -> bytes:
        """Serialise one pymavlink message object as a MAVLink 2 frame.

        Args:
            msg: a ``dialect.MAVLink_<name>_message`` instance.
            now_unix_s: wall-clock time for the signing timestamp (ignored when unsigned);
                None keeps counting up from the last timestamp.
        """
        if self._key is not None:
            ts = self._tx_ts + 1
            if now_unix_s is not None:
                ts = max(ts, signing_timestamp(now_unix_s))
            self._tx_ts = ts
            self._enc.signing.timestamp = ts
        buf: bytes = msg.pack(self._enc)
        self._enc.seq = (self._enc.seq + 1) & 0xFF
        self.frames_out += 1
        return buf

    # ------------------------------------------------------------------ parsing

    def parse(self, data: bytes | bytearray | memoryview, *, datagram: bool = True) -> list[Any]:
        """Parse received bytes; return the accepted messages in order.

        Args:
            data: the received bytes (one UDP datagram, or the next chunk of a stream).
            datagram: True when ``data`` is a whole datagram (an incomplete frame at its end
                is counted as truncated); False to keep it for the next call (streams).
        """
        c = self.counters
        c.bytes_in += len(data)
        if self._pending:
            buf = bytes(self._pending) + bytes(data)
            self._pending.clear()
        else:
            buf = bytes(data)
        out: list[Any] = []
        n = len(buf)
        i = 0
        in_garbage = False
        while i < n:
            stx = buf[i]
            if stx != _STX_V2 and stx != _STX_V1:
                if not in_garbage:
                    c.garbage += 1
                    in_garbage = True
                i += 1
                continue
            in_garbage = False
            if stx == _STX_V2:
                if n - i < 3:
                    frame_len = 12
                else:
                    plen = buf[i + 1]
                    iflags = buf[i + 2]
                    if iflags & ~_IFLAG_SIGNED:
                        c.garbage += 1
                        in_garbage = True
                        i += 1
                        continue
                    frame_len = 12 + plen + (_SIG_LEN if iflags & _IFLAG_SIGNED else 0)
            else:
                frame_len = (buf[i + 1] + 8) if n - i >= 2 else 8
            if i + frame_len > n:
                if datagram:
                    c.truncated += 1
                else:
                    self._pending.extend(buf[i:])
                break
            frame = bytearray(buf[i:i + frame_len])
            if self._accept(frame, stx, out):
                i += frame_len
            else:  # resynchronise inside the bad frame without counting its bytes again
                i += 1
                in_garbage = True
        return out

    def _accept(self, frame: bytearray, stx: int, out: list[Any]) -> bool:
        """Decode one length-delimited frame; False means resynchronise (bad CRC/header)."""
        c = self.counters
        try:
            msg = self._dec.decode(frame)
        except self.dialect.MAVError as exc:
            if "CRC" in exc.message:
                c.bad_crc += 1
            else:
                c.garbage += 1
            return False
        except Exception:  # noqa: BLE001 - malformed payloads must never escape the parser
            c.garbage += 1
            return False
        if isinstance(msg, self.dialect.MAVLink_unknown):
            c.unknown_msgid += 1
            return True
        if self._key is not None:
            signed = stx == _STX_V2 and (frame[2] & _IFLAG_SIGNED)
            if not signed:
                if not self._allow_unsigned(msg.get_msgId()):
                    c.unsigned += 1
                    return True
            elif not self._check_signature(frame, msg.get_srcSystem(), msg.get_srcComponent()):
                c.bad_signature += 1
                return True
        if self.own_system_id is not None:
            tgt = getattr(msg, "target_system", 0)
            if tgt and tgt != self.own_system_id:
                c.wrong_target += 1
                return True
        c.frames_ok += 1
        out.append(msg)
        return True

    def _check_signature(self, frame: bytearray, src_sys: int, src_comp: int) -> bool:
        assert self._key is not None
        link_id = frame[-13]
        tlow, thigh = struct.unpack_from("<IH", frame, len(frame) - 12)
        ts = tlow | (thigh << 32)
        expect = hashlib.sha256(self._key + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(expect, bytes(frame[-6:])):
            return False
        stream = (link_id, src_sys, src_comp)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return False
        elif ts + _NEW_STREAM_WINDOW < self._tx_ts:
            return False
        self._streams[stream] = ts
        if ts > self._tx_ts:
            self._tx_ts = ts
        return True

