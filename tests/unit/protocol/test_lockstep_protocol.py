"""The lockstep release message round-trips through the wire codec and refuses look-alikes."""

from __future__ import annotations

import math

import pytest

from protocol.lockstep import LOCKSTEP_COMMAND, MAX_TICKS, parse_release, release_message
from protocol.mavlink_codec import MavlinkCodec, mavlink


def _wire(msg):
    tx = MavlinkCodec(system_id=255, component_id=190)
    rx = MavlinkCodec(system_id=1, component_id=1, own_system_id=2)
    out = rx.parse(tx.encode(msg))
    assert len(out) == 1
    return out[0]


@pytest.mark.parametrize("ticks", [0, 1, 50, 5000, 123457, MAX_TICKS - 1])
def test_release_round_trips_exactly(ticks):
    got = parse_release(_wire(release_message(2, ticks, decision=7)))
    assert got is not None and got.ticks == ticks and got.decision == 7


def test_other_commands_are_not_releases():
    plain = mavlink.MAVLink_command_long_message(2, 1, LOCKSTEP_COMMAND, 0, 50.0, 0, 0, 0, 0, 0, 0)
    assert parse_release(_wire(plain)) is None  # a user command without our magic
    arm = mavlink.MAVLink_command_long_message(2, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert parse_release(_wire(arm)) is None
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    assert parse_release(hb) is None


def test_bad_horizons_are_refused():
    with pytest.raises(ValueError):
        release_message(1, -1)
    with pytest.raises(ValueError):
        release_message(1, MAX_TICKS)
    msg = release_message(1, 10)
    msg.param1 = math.nan
    assert parse_release(msg) is None
    msg.param1 = 10.5
    assert parse_release(msg) is None
