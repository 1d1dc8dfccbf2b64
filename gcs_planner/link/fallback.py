"""ArduPlane's fallback when the setpoints stop: where to leave the GUIDED point (pure).

A roll setpoint (``SET_ATTITUDE_TARGET``) holds in ArduPlane's GUIDED for 3 s
(:data:`protocol.arduplane.GUIDED_TIMEOUT_S`, ``ArduPlane/mode_guided.cpp``
``ModeGuided::update``: ``last_forced_rpy_ms``); then the plane flies to its GUIDED point and
loiters there. That point is where it was handed over, unless the ground station moves it: an
ACTIVE vehicle is sent, every ``reposition_period_s`` of sim time, a ``MAV_CMD_DO_REPOSITION``
(``COMMAND_INT``, no mode-change flag: accepted only in GUIDED) to the position it is predicted
at ``reposition_lead_s`` ahead along its current plan. If the ground station dies, the plane
holds the last roll for 3 s and then loiters where the plan was taking it, not at an old point.

In ArduPilot's source, a DO_REPOSITION in GUIDED does not cancel the forced roll:
``GCS_MAVLINK_Plane::handle_command_int_do_reposition`` calls ``set_mode(mode_guided)``, which
returns at once when the mode is already GUIDED (``Plane::set_mode``: "don't switch modes if we
are already in the correct mode"), and ``Plane::set_guided_WP`` (next waypoint, altitude target,
loiter direction) does not touch ``guided_state.last_forced_rpy_ms``; with param 3 = 0 the
loiter radius set at the hand-over stays. cotrack's simulator does the same
(``sim_vehicle.vehicle.commands.cmd_do_reposition``).

:func:`fallback_point` integrates the Dubins model (:func:`uavworld.dynamics.dubins_step`, in
the vehicle's filtered wind) from the last reported state, the roll following the plan through
the vehicle's roll response when known; :func:`apart` (:mod:`uavworld.loiters`, the geometry
the simulator's own start loiters use too) moves a point away from the other vehicles' (so
that, should the ground station die, no two loiter circles at one height come within the
margin of each other: the points only matter then, the forced roll flies the plane until the
setpoints stop); :func:`reposition_command` builds the command;
:class:`FallbackStream` schedules them in sim time and counts them and their acknowledgements.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from gcs_planner.fleet.vehicle_track import VehicleTrack
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink
from uavworld.dynamics import dubins_step, roll_autopilot_step
from uavworld.loiters import apart

__all__ = ["FallbackStream", "apart", "fallback_point", "hand_back_fleet", "reposition_command"]

log = logging.getLogger(__name__)


class HandBackLink(Protocol):
    """What :func:`hand_back_fleet` needs of a link (:class:`gcs_planner.link.vehicle_link.VehicleLink`)."""

    sysid: int | None

    @property
    def name(self) -> str:
        """The link's name for the log."""

    def hand_back(self, layer_up_m: float) -> tuple[float, float] | None:
        """DO_REPOSITION where the plan goes, ``layer_up_m`` higher; the point sent (None: none)."""


def hand_back_fleet(links: Iterable[HandBackLink], step_m: float) -> None:
    """At the end of a run: each ACTIVE vehicle, in system-id order, to its own loiter layer ``step_m`` apart.

    Nothing when ``step_m`` <= 0; a link that fails (a closing socket) is logged and skipped.
    """
    if step_m <= 0:
        return
    rank = 0
    for lk in sorted((lk for lk in links if lk.sysid is not None), key=lambda lk: lk.sysid or 0):
        try:
            point = lk.hand_back(rank * step_m)
        except Exception:  # a closing socket must not cost the summary
            log.exception("%s: hand-back failed", lk.name)
            continue
        if point is not None:
            log.info("%s: handed back: loiter at (%.0f, %.0f) m, %.0f m higher", lk.name, *point, rank * step_m)
            rank += 1


def fallback_point(tr: VehicleTrack, t_s: float, lead_s: float,
                   roll_at: Callable[[float], float | None], step_s: float = 0.05) -> tuple[float, float] | None:
    """(east, north) where the vehicle is predicted at sim time ``t_s + lead_s`` along its plan.

    From the last reported position (its time), the roll ``roll_at(t)`` (None: the last one
    held) through the roll response (RLL2SRV_TCONST / RLL2SRV_RMAX when read, else at once).
    None when the vehicle's state or parameters are not known.
    """
    if not tr.params_known or not tr.state_known or tr.airspeed_mps is None or tr.roll_limit_rad is None:
        return None
    t0 = float(tr.pos_t_s)  # type: ignore[arg-type]
    yaw = tr.yaw_rad + tr.yaw_rate * (t0 - float(tr.att_t_s))  # type: ignore[arg-type]
    e, n, roll = tr.east, tr.north, tr.roll_rad
    span = max(0.0, t_s + lead_s - t0)
    k = max(1, int(math.ceil(span / step_s)))
    dt = span / k
    we, wn = tr.wind.en
    lim = float(tr.roll_limit_rad)
    cmd = roll
    for i in range(k):
        c = roll_at(t0 + i * dt)
        cmd = cmd if c is None else max(-lim, min(lim, c))
        if tr.roll_tau_s is not None and tr.roll_rate_rps is not None:
            roll = float(roll_autopilot_step(roll, cmd, dt, tr.roll_tau_s, tr.roll_rate_rps, lim))
        else:
            roll = cmd
        ee, nn, yy = dubins_step(e, n, yaw, roll, float(tr.airspeed_mps), dt, we, wn)
        e, n, yaw = float(ee), float(nn), float(yy)
    return e, n


def reposition_command(sysid: int, compid: int, origin: GeoOrigin, east: float, north: float,
                       up_m: float) -> Any:
    """MAV_CMD_DO_REPOSITION as COMMAND_INT to ``(sysid, compid)``: loiter at (east, north, up).

    Frame MAV_FRAME_GLOBAL (altitude AMSL: the map origin's altitude + ``up_m``); param 1 = -1
    (default speed), param 2 = 0 (no mode change: only accepted in GUIDED), param 3 = 0 (the
    loiter radius unchanged), param 4 = 0 (clockwise).
    """
    lat, lon, alt = origin.enu_to_geodetic(east, north, up_m)
    return mavlink.MAVLink_command_int_message(
        sysid, compid, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
        -1.0, 0.0, 0.0, 0.0, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), float(alt))


@dataclass
class FallbackStream:
    """When the next DO_REPOSITION is due (sim time), and what was sent and acknowledged.

    Attributes:
        sent_count: DO_REPOSITION commands sent.
        acks: COMMAND_ACK results received for them, by MAV_RESULT name.
        last_point: the last fallback point sent (east, north), None before one.
        last_t_s: the sim time it was sent.
        moved_apart: points moved away from another vehicle's (:func:`apart`).
    """

    sent_count: int = 0
    moved_apart: int = 0
    acks: dict[str, int] = field(default_factory=dict)
    last_point: tuple[float, float] | None = None
    last_t_s: float | None = None

    def due(self, now_s: float, period_s: float) -> bool:
        """True when a reposition is due at sim time ``now_s`` (first one at once; a clock that went back restarts)."""
        return self.last_t_s is None or now_s >= self.last_t_s + period_s or now_s < self.last_t_s - 1.0

    def place(self, sysid: int, point: tuple[float, float], up_m: float,
              points: dict[int, tuple[float, float, float]], radius_m: float, margin_m: float) -> tuple[float, float]:
        """``point`` kept :func:`apart` from the other vehicles' ``points`` (counted), recorded there as this one's."""
        others = [p for s, p in sorted(points.items()) if s != sysid]
        kept = apart(point, up_m, others, radius_m, margin_m)
        if kept != point:
            self.moved_apart += 1
        points[sysid] = (kept[0], kept[1], up_m)
        return kept

    def sent(self, now_s: float, point: tuple[float, float]) -> None:
        """Record a reposition sent at sim time ``now_s`` to ``point``."""
        self.sent_count += 1
        self.last_point = point
        self.last_t_s = now_s

    def restart(self) -> None:
        """The vehicle was engaged again: the next reposition is due at once."""
        self.last_t_s = None

    def on_ack(self, result: int) -> None:
        """A COMMAND_ACK of MAV_CMD_DO_REPOSITION."""
        name = mavlink.enums["MAV_RESULT"][result].name if result in mavlink.enums["MAV_RESULT"] else str(result)
        self.acks[name] = self.acks.get(name, 0) + 1

    def as_dict(self) -> dict[str, object]:
        """The summary's ``fallback`` entry."""
        return {"repositions_sent": self.sent_count, "moved_apart": self.moved_apart, "acks": dict(self.acks),
                "last_point_m": list(self.last_point) if self.last_point is not None else None,
                "last_t_s": self.last_t_s}
