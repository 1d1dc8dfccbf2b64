"""Who the ground station is on the wire, and which component of a vehicle it talks to.

The ground station speaks as system 255, component 190 (MAV_COMP_ID_MISSIONPLANNER), the
identity MAVLink tools expect of a GCS, and addresses each vehicle's autopilot (component 1).
Its HEARTBEAT (MAV_TYPE_GCS) keeps the vehicle's GCS failsafe quiet; in lockstep it also goes
out with every release (:mod:`gcs_planner.link.lockstep`).
"""

from __future__ import annotations

from typing import Any

from protocol.mavlink_codec import mavlink

__all__ = ["AUTOPILOT_COMPID", "GCS_COMPID", "GCS_HEARTBEAT", "GCS_SYSID", "acknowledges"]

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1

#: The ground station's HEARTBEAT (one message object, encoded anew at each send).
GCS_HEARTBEAT = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                  mavlink.MAV_STATE_ACTIVE, 3)


def acknowledges(msg: Any, command: int) -> bool:
    """True when ``msg`` is the COMMAND_ACK of ``command`` meant for this ground station (or everyone).

    Args:
        msg: a decoded pymavlink message.
        command: the MAV_CMD the acknowledgement must answer.
    """
    return bool(msg.get_type() == "COMMAND_ACK" and msg.command == command
                and getattr(msg, "target_system", GCS_SYSID) in (0, GCS_SYSID))
