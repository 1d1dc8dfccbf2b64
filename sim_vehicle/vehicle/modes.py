"""ArduPlane flight modes the simulator flies, and the HEARTBEAT base_mode flags they imply.

Mode numbers are ArduPlane's ``custom_mode`` values, taken from pymavlink's ardupilotmega
dialect (``PLANE_MODE_*``); the member names are the ones ground stations show (MAVProxy's
``FBWA`` for ``PLANE_MODE_FLY_BY_WIRE_A`` ...). Pure: no state.
"""

from __future__ import annotations

from enum import IntEnum

from protocol.mavlink_codec import mavlink as ml

__all__ = ["LEVEL_MODES", "MODE_NAMES", "NAV_MODES", "Mode", "base_mode_flags"]


class Mode(IntEnum):
    """ArduPlane custom mode numbers (the subset simulated)."""

    MANUAL = ml.PLANE_MODE_MANUAL
    CIRCLE = ml.PLANE_MODE_CIRCLE
    STABILIZE = ml.PLANE_MODE_STABILIZE
    FBWA = ml.PLANE_MODE_FLY_BY_WIRE_A
    FBWB = ml.PLANE_MODE_FLY_BY_WIRE_B
    CRUISE = ml.PLANE_MODE_CRUISE
    AUTO = ml.PLANE_MODE_AUTO
    RTL = ml.PLANE_MODE_RTL
    LOITER = ml.PLANE_MODE_LOITER
    GUIDED = ml.PLANE_MODE_GUIDED


MODE_NAMES = {m.value: m.name for m in Mode}
#: Modes that fly wings level, or bank by the roll stick.
LEVEL_MODES = frozenset({Mode.MANUAL, Mode.STABILIZE, Mode.FBWA, Mode.FBWB, Mode.CRUISE})
#: Modes that navigate on their own (loiter, waypoints, setpoints).
NAV_MODES = frozenset({Mode.AUTO, Mode.RTL, Mode.LOITER, Mode.GUIDED, Mode.CIRCLE})


def base_mode_flags(mode: Mode, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` as ArduPlane sets it: custom mode on, stabilize/guided by mode."""
    if mode == Mode.MANUAL:
        flags = ml.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif mode in LEVEL_MODES:
        flags = ml.MAV_MODE_FLAG_STABILIZE_ENABLED | ml.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        flags = (ml.MAV_MODE_FLAG_GUIDED_ENABLED | ml.MAV_MODE_FLAG_STABILIZE_ENABLED
                 | ml.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
    flags |= ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= ml.MAV_MODE_FLAG_SAFETY_ARMED
    return int(flags)
