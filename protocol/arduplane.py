"""ArduPlane's interface facts both processes rely on (sans-IO): its GUIDED mode, its fallback.

One home for what the simulator imitates and the ground station assumes of an ArduPlane when
the vehicle cannot be asked:

- :data:`MODE_GUIDED`: ArduPlane's custom mode number for GUIDED (pymavlink's
  ``PLANE_MODE_GUIDED``, 15);
- :data:`GUIDED_TIMEOUT_S`: how long ArduPlane holds a roll demanded by ``SET_ATTITUDE_TARGET``
  in GUIDED (3 s in ArduPlane's ``mode_guided.cpp``, not a parameter there; cotrack's simulator
  exposes it as ``GUID_TIMEOUT``) before it flies its GUIDED waypoint again, i.e. loiters where
  it is;
- :data:`LOITER_RADIUS_M`: the loiter radius the simulator's ``WP_LOITER_RAD`` defaults to, and
  what the ground station predicts a lost vehicle with when it could not read that parameter.
"""

from __future__ import annotations

from protocol.mavlink_codec import mavlink

__all__ = ["GUIDED_TIMEOUT_S", "LOITER_RADIUS_M", "MODE_GUIDED"]

#: ArduPlane's custom mode number of GUIDED.
MODE_GUIDED: int = mavlink.PLANE_MODE_GUIDED
#: Seconds a GUIDED roll setpoint is held without a new one.
GUIDED_TIMEOUT_S = 3.0
#: Loiter radius, metres (> 0: clockwise).
LOITER_RADIUS_M = 150.0
