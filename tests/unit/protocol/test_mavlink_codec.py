"""protocol.mavlink_codec: parsing, rejection counters, signing (sans-IO, no sockets)."""

from __future__ import annotations

import hashlib
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.mavlink_codec import (
    SIGNING_EPOCH_UNIX_S,
    MavlinkCodec,
    mavlink,
    signing_key,
    signing_timestamp,
)

NOW = 1_800_000_000.0  # a fixed wall time (2027) for signing timestamps


def heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)


def command(target: int) -> mavlink.MAVLink_command_long_message:
    return mavlink.MAVLink_command_long_message(target, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)


def test_roundtrip_keeps_fields_header_and_counts() -> None:
    gcs = MavlinkCodec(255, 190)
    veh = MavlinkCodec(1, 1, own_system_id=1)
    data = gcs.encode(command(1)) + gcs.encode(heartbeat())
    msgs = veh.parse(data)
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG", "HEARTBEAT"]
    assert msgs[0].command == 400 and msgs[0].param1 == 1
    assert msgs[0].get_srcSystem() == 255 and msgs[0].get_srcComponent() == 190
    assert [m.get_seq() for m in msgs] == [0, 1]
    assert data[0] == 0xFD  # MAVLink 2
    assert veh.counters.frames_ok == 2 and veh.counters.rejected == 0


def test_garbage_truncated_and_bad_crc_are_counted_and_parsing_resyncs() -> None:
    gcs = MavlinkCodec(255, 190)
    veh = MavlinkCodec(1, 1, own_system_id=1)
    good = gcs.encode(heartbeat())
    bad = bytearray(gcs.encode(heartbeat()))
    bad[-1] ^= 0xFF  # break the CRC
    msgs = veh.parse(b"\x00\x11junk" + bytes(bad) + good)
    assert len(msgs) == 1 and msgs[0].get_type() == "HEARTBEAT"
    c = veh.counters
    assert c.garbage == 1 and c.bad_crc == 1 and c.frames_ok == 1
    assert veh.parse(good[:-3]) == []
    assert veh.counters.truncated == 1


def test_stream_mode_keeps_partial_frames_between_calls() -> None:
    gcs = MavlinkCodec(255, 190)
    veh = MavlinkCodec(1, 1)
    data = gcs.encode(heartbeat()) + gcs.encode(command(1))
    out = []
    for k in range(0, len(data), 5):
        out += veh.parse(data[k:k + 5], datagram=False)
    assert [m.get_type() for m in out] == ["HEARTBEAT", "COMMAND_LONG"]
    assert veh.counters.truncated == 0


def test_unknown_message_id_is_counted() -> None:
    payload = b"\x01\x02\x03"
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, 0xEA5F, 0x00)  # id 59999
    frame = hdr + payload + b"\x00\x00"
    veh = MavlinkCodec(1, 1)
    assert veh.parse(frame) == []
    assert veh.counters.unknown_msgid == 1


def test_other_target_system_dropped_broadcast_accepted() -> None:
    gcs = MavlinkCodec(255, 190)
    veh = MavlinkCodec(1, 1, own_system_id=1)
    assert veh.parse(gcs.encode(command(2))) == []
    assert veh.counters.wrong_target == 1
    assert len(veh.parse(gcs.encode(command(0)))) == 1


def test_signing_key_forms() -> None:
    assert signing_key("secret") == hashlib.sha256(b"secret").digest()
    raw = bytes(range(32))
    assert signing_key(raw.hex()) == raw
    assert signing_key(raw) == raw
    with pytest.raises(ValueError):
        signing_key(b"short")
    with pytest.raises(ValueError):
        signing_key("")
    assert signing_timestamp(SIGNING_EPOCH_UNIX_S + 1.0) == 100_000


def test_signed_link_accepts_good_and_rejects_unsigned_wrong_key_and_replay() -> None:
    key = signing_key("pw")
    gcs = MavlinkCodec(255, 190, key=key)
    veh = MavlinkCodec(1, 1, own_system_id=1, key=key)
    frame = gcs.encode(command(1), NOW)
    assert frame[2] & 0x01 and len(frame) == 12 + frame[1] + 13
    assert len(veh.parse(frame)) == 1
    assert veh.parse(frame) == []  # replay: timestamp not newer
    assert veh.counters.bad_signature == 1
    assert veh.parse(MavlinkCodec(255, 190).encode(command(1))) == []
    assert veh.counters.unsigned == 1
    assert veh.parse(MavlinkCodec(254, 190, key=signing_key("other")).encode(command(1), NOW)) == []
    assert veh.counters.bad_signature == 2
    # a corrupted signature byte on an otherwise fresh frame
    f2 = bytearray(gcs.encode(command(1), NOW))
    f2[-1] ^= 1
    assert veh.parse(bytes(f2)) == []
    assert veh.counters.bad_signature == 3
    assert len(veh.parse(gcs.encode(command(1), NOW))) == 1  # the stream continues


def test_signing_timestamps_increase_and_new_stale_streams_are_rejected() -> None:
    key = signing_key("pw")
    veh = MavlinkCodec(1, 1, key=key)
    veh.encode(heartbeat(), NOW)
    ts0 = veh.timestamp
    veh.encode(heartbeat(), NOW)  # same wall time: still strictly increasing
    assert veh.timestamp == ts0 + 1
    stale = MavlinkCodec(200, 1, key=key).encode(heartbeat(), NOW - 120.0)  # 2 min behind
    assert veh.parse(stale) == []
    assert veh.counters.bad_signature == 1
    recent = MavlinkCodec(201, 1, key=key).encode(heartbeat(), NOW - 30.0)  # within 1 min
    assert len(veh.parse(recent)) == 1
    ahead = MavlinkCodec(202, 1, key=key).encode(heartbeat(), NOW + 100.0)
    assert len(veh.parse(ahead)) == 1
    assert veh.timestamp >= signing_timestamp(NOW + 100.0)  # adopted the newer timestamp


def test_unsigned_radio_status_is_allowed_by_default_policy() -> None:
    veh = MavlinkCodec(1, 1, key=signing_key("pw"))
    radio = mavlink.MAVLink_radio_status_message(100, 90, 50, 10, 5, 0, 0)
    assert len(veh.parse(MavlinkCodec(51, 68).encode(radio))) == 1


def test_interoperates_with_pymavlink_signing() -> None:
    """Frames we sign verify in pymavlink's own parser, and the reverse."""
    key = signing_key("pw")
    theirs = mavlink.MAVLink(None, 255, 190)
    theirs.signing.secret_key = key
    theirs.signing.sign_outgoing = True
    theirs.signing.timestamp = signing_timestamp(NOW)
    ours = MavlinkCodec(1, 1, key=key)
    frame = heartbeat().pack(theirs)
    assert len(ours.parse(frame)) == 1
    reply = ours.encode(heartbeat(), NOW + 1)
    theirs.signing.allow_unsigned_callback = lambda mav, mid: False
    m = theirs.decode(bytearray(reply))
    assert m.get_type() == "HEARTBEAT" and m._signed


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    veh = MavlinkCodec(1, 1, own_system_id=1, key=signing_key("k"))
    veh.parse(data)
    veh.parse(b"\xfd" + data)
    assert veh.counters.frames_ok == 0
