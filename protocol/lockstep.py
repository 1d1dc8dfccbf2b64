"""cotrack's lockstep release over MAVLink: the ground station paces the simulator's clock.

With ``sim-vehicle --lockstep`` the simulated world's clock advances only as far as the ground
station has released it. The release is a ``COMMAND_LONG`` with ``command = MAV_CMD_USER_1``
(31010, a user command of the common dialect that ArduPilot and PX4 answer UNSUPPORTED):

=========  =====================================================================
field      meaning
=========  =====================================================================
param1     release horizon: the number of physics ticks (1/physics_rate_hz s) the
           world may have run in total; a float32 holds every integer below 2**24
           exactly (93 h at 50 Hz), so the horizon is exact
param2     decision index the release follows (for the logs; not used to pace)
param3     :data:`LOCKSTEP_MAGIC`, so a stray MAV_CMD_USER_1 of another tool is not
           taken for a release
param4-7   0
=========  =====================================================================

The ground station sends the release on every vehicle's link, after the setpoints of the span
it releases (frames on one UDP socket arrive in order, so each vehicle has its setpoints before
its release). The world advances to the smallest horizon over the vehicles whose links are up;
a vehicle in a simulated outage does not hold the fleet.

Answers (``COMMAND_ACK``): a lockstep simulator ACCEPTED; a simulator not in lockstep DENIED
with ``result_param2 = 0`` (its clock runs freely: start it with ``--lockstep``); any other
MAVLink vehicle UNSUPPORTED. ``gcs-planner --lockstep`` stops at bring-up with a clear error on
anything but ACCEPTED. A lockstep simulator whose clock is held keeps sending HEARTBEAT (wall
clock, 1 Hz) and, every :data:`HELD_NOTICE_S` wall seconds, a STATUSTEXT starting with
:data:`HELD_TEXT`, so a ground station that does not speak lockstep can say why nothing moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

__all__ = [
    "HELD_NOTICE_S",
    "HELD_TEXT",
    "LOCKSTEP_COMMAND",
    "LOCKSTEP_MAGIC",
    "MAX_TICKS",
    "Release",
    "parse_release",
    "release_message",
]

LOCKSTEP_COMMAND = mavlink.MAV_CMD_USER_1
#: param3 of a cotrack release (the ASCII of "CTLS" read as a small float would not survive
#: float32; any exact float32 integer will do).
LOCKSTEP_MAGIC = 4242.0
#: Largest horizon a float32 param carries exactly.
MAX_TICKS = 2**24
#: Text a held lockstep simulator sends while it waits for a release.
HELD_TEXT = "lockstep: sim clock held"
#: Wall seconds between two held notices.
HELD_NOTICE_S = 2.0


@dataclass(frozen=True)
class Release:
    """A parsed lockstep release.

    Attributes:
        ticks: the horizon: the world may run up to this many physics ticks since t = 0.
        decision: index of the decision the release follows (for the logs; not used to pace).
    """

    ticks: int
    decision: int


def release_message(target_system: int, ticks: int, decision: int = 0) -> Any:
    """The COMMAND_LONG that releases the world up to ``ticks`` physics ticks."""
    if not 0 <= ticks < MAX_TICKS:
        raise ValueError(f"lockstep horizon must be in [0, {MAX_TICKS}) ticks, got {ticks}")
    return mavlink.MAVLink_command_long_message(
        target_system, 1, LOCKSTEP_COMMAND, 0, float(ticks), float(decision), LOCKSTEP_MAGIC,
        0.0, 0.0, 0.0, 0.0)


def parse_release(msg: Any) -> Release | None:
    """The release a COMMAND_LONG carries, or None when it is not a (valid) cotrack release."""
    if msg.get_type() != "COMMAND_LONG" or msg.command != LOCKSTEP_COMMAND:
        return None
    if msg.param3 != LOCKSTEP_MAGIC:
        return None
    ticks, decision = msg.param1, msg.param2
    if not (math.isfinite(ticks) and math.isfinite(decision)) or ticks < 0 or ticks >= MAX_TICKS:
        return None
    if ticks != int(ticks):
        return None
    return Release(int(ticks), int(decision))
