"""The autopilot's gimbal manager (component 1, as ArduPilot has it): pointing commands, status (sans-IO).

MAVLink's gimbal protocol v2 (``docs/interop.md``, gimbal): ground stations command the
*manager*, which drives the *device* (component 154, :mod:`sim_vehicle.payload.gimbal_device`);
here the manager turns a command into the world's gimbal command
(:class:`sim_vehicle.payload.gimbal.GimbalBank`), which the world steps at the physics rate
within the slew rate and tilt limit.

Commands (``COMMAND_LONG`` or ``COMMAND_INT``; each answered by one ``COMMAND_ACK``):

- ``MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW`` (1000): pitch / yaw angles (deg; NaN: that axis at its
  rate, deg/s), yaw from north with ``GIMBAL_MANAGER_FLAGS_YAW_LOCK`` or ``YAW_IN_EARTH_FRAME``,
  from the heading otherwise; ``NEUTRAL`` / ``RETRACT`` flags: straight down;
- ``MAV_CMD_DO_SET_ROI_LOCATION`` (195): look at a location, tracked as the aircraft moves;
  ``MAV_CMD_DO_SET_ROI_NONE`` (197): straight down;
- ``MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE`` (1001): who is in primary / secondary control (reported
  in ``GIMBAL_MANAGER_STATUS``; not enforced: every ground station may point the gimbal);
- ArduPilot's mount commands, which MAVProxy's ``gimbal`` module sends: ``MAV_CMD_DO_MOUNT_CONTROL``
  (205) and ``MAV_CMD_DO_MOUNT_CONFIGURE`` (204) (:func:`protocol.gimbal.parse_mount_control`);
- ``MAV_CMD_REQUEST_MESSAGE`` / ``SET_MESSAGE_INTERVAL`` / ``GET_MESSAGE_INTERVAL`` of
  ``GIMBAL_MANAGER_INFORMATION`` (280) and ``GIMBAL_MANAGER_STATUS`` (281).

Messages: ``GIMBAL_MANAGER_SET_ATTITUDE`` (282: MAVSDK's streamed angles, MAVProxy's ``gimbal
rate``) and ``GIMBAL_MANAGER_SET_PITCHYAW`` (287) point it with no reply; a refused one is counted
(``gimbal_rejected``) and logged.

Results: ACCEPTED, and the gimbal turns toward the new pointing within its slew rate;
DENIED with no change for invalid parameters (NaN or infinite where a value is needed, a pitch
outside ``-90 .. -90 + max_tilt`` deg, a location off the globe or more than
:data:`protocol.gimbal.ROI_MAX_DISTANCE_M` from the vehicle, a non-global frame, another gimbal
device than 154, a mount mode it cannot do). A **nadir** camera's gimbal is fixed (limits
-90..-90 deg, yaw 0): ROI_NONE, neutral, and angles within those limits are ACCEPTED (nothing
moves), every other pointing DENIED (a supported command whose values this gimbal cannot
take: ``MAV_RESULT_DENIED`` by its definition; UNSUPPORTED means an unknown command).

Default rates (sim time): ``GIMBAL_MANAGER_STATUS`` 1 Hz for a pointable gimbal, not streamed
for a nadir one (its traffic stays what it was); ``GIMBAL_MANAGER_INFORMATION`` on request.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from protocol import gimbal as gp
from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.payload.gimbal import ANGLES, NEUTRAL
from sim_vehicle.vehicle.telemetry import StreamSchedule
from sim_vehicle.world import World

__all__ = ["MANAGER_STATUS_RATE_HZ", "GimbalManager"]

log = logging.getLogger(__name__)

#: GIMBAL_MANAGER_STATUS default rate of a pointable gimbal, Hz (sim time).
MANAGER_STATUS_RATE_HZ = 1.0
MSG_INFORMATION = ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION
MSG_STATUS = ml.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS
MESSAGES = frozenset({MSG_INFORMATION, MSG_STATUS})
_ACCEPTED, _DENIED = ml.MAV_RESULT_ACCEPTED, ml.MAV_RESULT_DENIED
_INTERVAL_COMMANDS = (ml.MAV_CMD_REQUEST_MESSAGE, ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAV_CMD_GET_MESSAGE_INTERVAL)
_LOCKS: int = ml.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | ml.GIMBAL_MANAGER_FLAGS_PITCH_LOCK
_EARTH_YAW: int = ml.GIMBAL_MANAGER_FLAGS_YAW_LOCK | ml.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
_NEUTRAL: int = ml.GIMBAL_MANAGER_FLAGS_NEUTRAL
_VEHICLE_YAW: int = ml.GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME


class GimbalManager:
    """Vehicle ``index``'s gimbal manager (see the module docstring).

    Args:
        world: the shared world (its gimbals, :attr:`World.gimbals`; None for a nadir camera).
        index: the vehicle's fleet index.
        origin: the geodetic origin of the local frame (locations to ENU).
        phase: fraction (0..1) of the status interval before its first send.
    """

    def __init__(self, world: World, index: int, origin: GeoOrigin, *, phase: float = 0.0) -> None:
        self.world = world
        self.index = index
        self.origin = origin
        self.limits = gp.limits_for(world.pointable, world.scenario.sensor.max_tilt_rad)
        self.primary: tuple[int, int] = (0, 0)
        self.secondary: tuple[int, int] = (0, 0)
        self.schedule = StreamSchedule({MSG_STATUS: MANAGER_STATUS_RATE_HZ} if world.pointable else {}, phase)
        self.commands = 0
        self.refused = 0
        self.messages_rejected = 0
        self._commands = {
            ml.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: gp.parse_pitchyaw,
            ml.MAV_CMD_DO_SET_ROI_LOCATION: gp.parse_roi_location,
            ml.MAV_CMD_DO_SET_ROI_NONE: gp.parse_roi_none,
            ml.MAV_CMD_DO_MOUNT_CONTROL: gp.parse_mount_control,
            ml.MAV_CMD_DO_MOUNT_CONFIGURE: gp.parse_mount_configure,
        }

    # ---------------------------------------------------------------- messages

    def flags(self) -> int:
        """GIMBAL_MANAGER_FLAGS in use now."""
        g = self.world.gimbals
        mode = NEUTRAL if g is None else int(g.mode[self.index])
        if mode == NEUTRAL:
            return _LOCKS | _EARTH_YAW | _NEUTRAL
        if mode == ANGLES and g is not None and g.yaw_vehicle_frame[self.index]:
            return _LOCKS | _VEHICLE_YAW
        return _LOCKS | _EARTH_YAW

    def build(self, mid: int, t_s: float) -> Any | None:
        """GIMBAL_MANAGER_INFORMATION or GIMBAL_MANAGER_STATUS now; None for another id."""
        if mid == MSG_INFORMATION:
            return gp.manager_information(t_s, self.limits)
        if mid == MSG_STATUS:
            return gp.manager_status(t_s, self.flags(), self.primary, self.secondary)
        return None

    def telemetry(self, t_s: float) -> list[Any]:
        """The manager's streamed messages due at ``t_s`` (advances the schedule)."""
        due = self.schedule.due(t_s)
        return [m for mid in due if (m := self.build(mid, t_s)) is not None]

    def stats(self, tx_frames: int, channel: Any) -> dict[str, int]:
        """The ``stats`` line's gimbal keys: the device's frames sent and their link fates, commands, refusals."""
        return {"gimbal_tx_frames": tx_frames, "gimbal_commands": self.commands, "gimbal_refused": self.refused,
                "gimbal_rejected": self.messages_rejected,
                "gimbal_link_dropped": 0 if channel is None else channel.dropped,
                "gimbal_link_duplicated": 0 if channel is None else channel.duplicated,
                "gimbal_link_delayed": 0 if channel is None else channel.delayed}

    # ---------------------------------------------------------------- commands

    def handles(self, msg: Any) -> bool:
        """True for a command this manager answers (its own, or a request about its messages)."""
        cmd = int(msg.command)
        if cmd in self._commands or cmd == ml.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            return True
        p1 = float(msg.param1)
        return cmd in _INTERVAL_COMMANDS and math.isfinite(p1) and int(p1) in MESSAGES

    def command(self, msg: Any, t_s: float) -> tuple[int, list[Any]]:
        """(MAV_RESULT, messages to send after the ACK) for a command :meth:`handles`."""
        self.commands += 1
        cmd = int(msg.command)
        try:
            if cmd in _INTERVAL_COMMANDS:
                return self._interval(msg, t_s)
            if cmd == ml.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
                requester = (msg.get_srcSystem(), msg.get_srcComponent())
                self.primary, self.secondary = gp.parse_configure(msg, requester, (self.primary, self.secondary))
                return _ACCEPTED, [self.build(MSG_STATUS, t_s)]
            req = self._commands[cmd](msg)
            if req is not None:
                self.apply(req)
        except gp.GimbalRequestError as exc:
            self.refused += 1
            log.info("sysid %d: gimbal command %d refused: %s", self.index + 1, cmd, exc.reason)
            return exc.result, []
        return _ACCEPTED, []

    def on_message(self, msg: Any, t_s: float) -> list[Any]:
        """GIMBAL_MANAGER_SET_ATTITUDE / SET_PITCHYAW: point the gimbal (no reply; refusals counted)."""
        try:
            if msg.get_type() == "GIMBAL_MANAGER_SET_ATTITUDE":
                req = gp.parse_set_attitude(msg)
            else:
                req = gp.parse_set_pitchyaw(msg)
            if req is not None:
                self.apply(req)
        except gp.GimbalRequestError as exc:
            self.messages_rejected += 1
            log.info("sysid %d: %s refused: %s", self.index + 1, msg.get_type(), exc.reason)
        return []

    def apply(self, req: gp.PointAngles | gp.PointLocation | gp.Neutral) -> None:
        """Give the world's gimbal the request (raises :class:`protocol.gimbal.GimbalRequestError`, no change)."""
        g = self.world.gimbals
        if isinstance(req, gp.Neutral):
            if g is not None:
                g.set_neutral(self.index)
            return
        if isinstance(req, gp.PointLocation):
            if g is None:
                raise gp.GimbalRequestError("a fixed (nadir) gimbal cannot point at a location")
            enu = self.location_enu(req)
            g.set_roi(self.index, enu)
            log.debug("sysid %d: gimbal region of interest (%.1f, %.1f, %.1f) m ENU (altitude %s)",
                     self.index + 1, *enu, req.alt_ref)
            return
        gp.check_limits(req, self.limits)
        if g is None:
            return  # within a fixed gimbal's limits: straight down already
        try:
            g.set_pointing(self.index, req.pitch, req.yaw, req.pitch_rate, req.yaw_rate,
                           vehicle_frame=not req.yaw_earth)
        except ValueError as exc:
            raise gp.GimbalRequestError(str(exc)) from exc

    def location_enu(self, req: gp.PointLocation) -> tuple[float, float, float]:
        """The location in the local ENU frame (z above the ground), refused beyond reach.

        Heights follow the simulator's flat world (``sim_vehicle.vehicle.telemetry``): its
        ground lies at the origin's altitude, so z is the altitude above mean sea level less
        the origin's, or the altitude above home or terrain as given.
        """
        up = req.alt_m - self.origin.alt_m if req.amsl else req.alt_m
        e, n, _ = self.origin.geodetic_to_enu(req.lat_deg, req.lon_deg, self.origin.alt_m + up)
        east, north = float(e), float(n)
        w = self.world
        d = math.hypot(east - float(w.east[self.index]), north - float(w.north[self.index]))
        if not (np.isfinite([east, north, up]).all() and d <= gp.ROI_MAX_DISTANCE_M):
            raise gp.GimbalRequestError(f"location {d:.0f} m away: beyond {gp.ROI_MAX_DISTANCE_M:.0f} m")
        return east, north, up

    def _interval(self, msg: Any, t_s: float) -> tuple[int, list[Any]]:
        cmd, mid = int(msg.command), int(msg.param1)
        if cmd == ml.MAV_CMD_REQUEST_MESSAGE:
            return _ACCEPTED, [self.build(mid, t_s)]
        if cmd == ml.MAV_CMD_GET_MESSAGE_INTERVAL:
            return _ACCEPTED, [ml.MAVLink_message_interval_message(mid, self.schedule.interval_us(mid))]
        interval_us = float(msg.param2)
        if not math.isfinite(interval_us):
            raise gp.GimbalRequestError(f"interval {interval_us} is not finite")
        if interval_us == 0:
            self.schedule.reset(mid, t_s)
        else:
            self.schedule.set_interval(mid, interval_us * 1e-6 if interval_us > 0 else None, t_s)
        return _ACCEPTED, []

