"""One summary row per vehicle link: its counters and what its vehicle reported at bring-up (pure reads).

:func:`vehicle_row` reads a :class:`~gcs_planner.link.vehicle_link.VehicleLink` and its track
into a :class:`gcs_planner.summary.VehicleSummary` (the app calls it at exit, also on Ctrl-C).
"""

from __future__ import annotations

import math
from typing import Any

from gcs_planner.fleet.vehicle_track import VehicleTrack
from gcs_planner.link.tcp_transport import TcpTransport
from gcs_planner.link.vehicle_link import VehicleLink
from gcs_planner.summary import VehicleSummary

__all__ = ["transport_row", "vehicle_row"]


def transport_row(lk: VehicleLink) -> dict[str, Any]:
    """The transport's kind and counters (TCP: connections made, closed, failed)."""
    t = lk.transport
    row: dict[str, Any] = {"kind": lk.endpoint.kind.value, "socket_errors": t.socket_errors, "unsent": t.unsent}
    if isinstance(t, TcpTransport):
        row.update(connects=t.connects, disconnects=t.disconnects, connect_failures=t.connect_failures)
    return row


def vehicle_row(lk: VehicleLink, tr: VehicleTrack | None, lockstep: bool,
                roll_model: dict[str, Any] | None = None) -> VehicleSummary:
    """The summary entry of one link (``tr``: its vehicle's track, None if never identified).

    ``roll_model`` is the vehicle's identified roll response
    (:meth:`gcs_planner.fleet.roll_tracker.VehicleRollTracker.as_dict`), None when not identified.
    """
    return VehicleSummary(
        url=lk.url, sysid=lk.sysid, state=lk.state.value, autopilot=lk.autopilot,
        type=lk.mav_type, setpoints_sent=lk.setpoints_sent, frames_rx=lk.frames_rx,
        frames_tx=lk.codec.frames_out, rejected=lk.codec.counters.as_dict(),
        max_setpoint_gap_ms=1000.0 * lk.max_setpoint_gap_s,
        max_setpoint_gap_sim_ms=1000.0 * lk.max_setpoint_gap_sim_s,
        airspeed_mps=tr.airspeed_mps if tr else None,
        roll_limit_deg=math.degrees(tr.roll_limit_rad) if tr and tr.roll_limit_rad else None,
        fov_half_deg=math.degrees(math.atan(tr.tan_fov)) if tr and tr.tan_fov else None,
        wind=tr.wind.as_dict() if tr else None,
        link_quality=lk.quality.as_dict(), duplicates_dropped=lk.duplicates_dropped,
        lockstep=lk.lockstep.status.value if lockstep else None,
        ack_timeouts=lk.lockstep.ack_timeouts, held_notices=lk.lockstep.held_notices,
        camera=lk.camera.as_dict() if lk.camera is not None else None,
        bringup_error=lk.bringup_error, fallback=lk.fallback.as_dict(), transport=transport_row(lk),
        roll_model=roll_model,
    )
