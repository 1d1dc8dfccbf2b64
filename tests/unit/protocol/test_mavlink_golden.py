"""protocol.mavlink_codec and protocol.lockstep against the golden frames made by pymavlink.

The frames (``tests/fixtures/mavlink/frames.json``) were encoded by pymavlink's own encoder
from fixed field values, so these tests do not compare the codec with itself: cotrack's parser
must read every golden frame to exactly its fields, header and signature, reject and count every
malformed one, and the file itself must still be what pymavlink makes (an upgrade that changes a
byte fails here, with the frames that changed). The builders are checked against the same
frames in ``tests/unit/sim_vehicle/vehicle/test_golden_frames.py`` and
``tests/unit/gcs_planner/link/test_golden_frames.py``.
"""

from __future__ import annotations

import pytest

from gcs_planner.link.vehicle_link import VehicleLink
from protocol.lockstep import Release, parse_release, release_message
from protocol.mavlink_codec import MavlinkCodec, RxCounters, signing_key, signing_timestamp
from sim_vehicle.fleet import SimConfig, SimFleet
from sim_vehicle.scenario import load_scenario
from sim_vehicle.vehicle.messages import BUILDABLE
from tests.fixtures.mavlink import generate
from tests.helpers.determinism import assert_identical
from tests.helpers.golden import (
    FIXTURE,
    GoldenFrame,
    document,
    encode_as,
    frame,
    frames,
    message_fields,
    receiver,
    rejected,
    signing,
)

REGENERATE = "MAVLINK20=1 python -m tests.fixtures.mavlink.generate"


def test_the_fixture_file_is_what_pymavlink_makes_now() -> None:
    now = generate.build_document()
    stored = document()
    hint = (f"{FIXTURE.name} was made with pymavlink {stored['pymavlink']}, this is {now['pymavlink']}: read "
            f"the differences, then regenerate ({REGENERATE}) and commit the file with the reason")
    by_name = lambda doc: {e["name"]: e for e in doc["frames"] + doc["rejected"]}  # noqa: E731
    try:
        assert_identical({k: e["hex"] for k, e in by_name(stored).items()},
                         {k: e["hex"] for k, e in by_name(now).items()}, what="pymavlink's bytes now")
        assert_identical({k: v for k, v in stored.items() if k != "pymavlink"},
                         {k: v for k, v in now.items() if k != "pymavlink"}, what="the generated document")
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{hint}") from None
    assert FIXTURE.read_text(encoding="utf-8") == generate.render(stored), f"not the generator's layout: {REGENERATE}"


def test_the_signing_key_is_cotracks_key_of_the_passphrase() -> None:
    s = document()["signing"]
    key, now = signing()
    assert key == signing_key(s["passphrase"]) and key.hex() == s["key_hex"]
    assert signing_timestamp(now) == s["timestamp"]


def _reader(gf: GoldenFrame) -> MavlinkCodec:
    """The codec that receives ``gf``: the ground station's for a vehicle's frame, else the vehicle's."""
    key = signing()[0] if gf.signed else None
    if gf.src[0] != 255:
        return MavlinkCodec(255, 190, key=key)
    sysid = gf.target_system or 1
    return MavlinkCodec(sysid, 1, own_system_id=sysid, key=key)


@pytest.mark.parametrize("name", sorted(frames()))
def test_the_codec_reads_every_golden_frame_to_its_fields(name: str) -> None:
    gf = frame(name)
    assert gf.data[0] == 0xFD and len(gf.data) == 12 + gf.data[1] + (13 if gf.signed else 0)  # MAVLink 2
    codec = _reader(gf)
    msgs = codec.parse(gf.data)
    assert codec.counters == RxCounters(frames_ok=1, bytes_in=len(gf.data))
    assert len(msgs) == 1
    m = msgs[0]
    header = (m.get_type(), m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq())
    assert header == (gf.message, gf.msgid, *gf.src, gf.seq)
    assert_identical(gf.fields, message_fields(m), what=f"{name} decoded")
    assert bytes(m.get_msgbuf()) == gf.data  # what the tlog and the router pass on: the whole frame
    if gf.signed:
        assert gf.data[-13] == gf.link_id and int.from_bytes(gf.data[-12:-6], "little") == gf.timestamp
        assert codec.timestamp == gf.timestamp  # the verified, newer incoming timestamp is adopted


@pytest.mark.parametrize("bad", rejected(), ids=lambda r: r.name)
def test_malformed_and_foreign_frames_are_rejected_and_counted(bad) -> None:
    codec = receiver(bad.receiver)
    msgs = codec.parse(bad.data)
    assert len(msgs) == bad.accepted, bad.how
    expected = RxCounters(bytes_in=len(bad.data), **bad.counters)
    assert codec.counters == expected, f"{bad.name} ({bad.how}): {codec.counters} != {expected}"


def test_release_message_builds_the_golden_release_and_parse_release_reads_it() -> None:
    gf = frame("lockstep_release")
    assert encode_as(MavlinkCodec(255, 190), release_message(1, 50, 1), gf) == gf.data
    (msg,) = MavlinkCodec(1, 1, own_system_id=1).parse(gf.data)
    assert parse_release(msg) == Release(ticks=50, decision=1)
    (other,) = MavlinkCodec(1, 1, own_system_id=1).parse(frame("command_long_set_message_interval").data)
    assert parse_release(other) is None  # a COMMAND_LONG, but not a release


# ---------------------------------------------------------------------- inventory


def _frames_where(role: str, package: str) -> set[str]:
    return {gf.message for gf in frames().values() if package in getattr(gf, role)}


def test_every_message_the_vehicle_builds_or_handles_has_a_golden_frame() -> None:
    from protocol.mavlink_codec import mavlink

    built = _frames_where("built_by", "sim_vehicle")
    names = {getattr(mavlink, f"MAVLink_{m.lower()}_message").id: m for m in built}
    assert BUILDABLE <= set(names), f"no golden frame for message ids {sorted(BUILDABLE - set(names))}"
    fleet = SimFleet(SimConfig(scenario=load_scenario("urban1"), count=1), boot_unix_s=0.0)
    handled = set(fleet.vehicles[0]._handlers)  # the dispatch table of sim_vehicle.vehicle.plane.Vehicle
    parsed = _frames_where("parsed_by", "sim_vehicle")
    assert handled <= parsed, f"the vehicle handles {sorted(handled - parsed)} without a golden frame"


def test_every_message_the_ground_station_sends_or_reads_has_a_golden_frame() -> None:
    # VehicleLink._on_message dispatches on these types (and hands each to the Requester).
    reads = {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "SYSTEM_TIME", "WIND", "CAMERA_TRACKING_GEO_STATUS",
             "COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE"}
    assert reads <= _frames_where("parsed_by", "gcs_planner")
    sends = {"HEARTBEAT", "SET_ATTITUDE_TARGET", "COMMAND_LONG", "PARAM_REQUEST_READ"}
    assert sends == _frames_where("built_by", "gcs_planner")
    assert VehicleLink  # the link whose frames these are (tests/unit/gcs_planner/link/test_golden_frames.py)
