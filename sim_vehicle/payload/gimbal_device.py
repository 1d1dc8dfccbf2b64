"""A vehicle's gimbal device as its own MAVLink component, 154 (sans-IO): identity, attitude, requests.

The gimbal protocol v2 splits a gimbal into a *manager*, which takes the commands (here the
autopilot, component 1: :mod:`sim_vehicle.vehicle.gimbal_manager`, as ArduPilot has it), and
a *device*, which reports where it looks. This is the device (``docs/interop.md``, gimbal):

- identity: the vehicle's system id, component ``MAV_COMP_ID_GIMBAL`` (154), ``HEARTBEAT``
  with ``MAV_TYPE_GIMBAL`` / ``MAV_AUTOPILOT_INVALID``;
- ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (285): the camera's actual earth-frame pointing
  (:func:`protocol.gimbal.device_attitude_status`; flags ``GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME``,
  roll and pitch lock, yaw lock unless the yaw follows the vehicle, ``NEUTRAL`` while neutral),
  broadcast with ``gimbal_device_id`` 0 as a MAVLink gimbal device sends it;
- ``GIMBAL_DEVICE_INFORMATION`` (283): its limits and capabilities, on request;
- commands addressed to it (``target_component`` 154), as ``COMMAND_LONG`` or ``COMMAND_INT``,
  answered by one ``COMMAND_ACK`` then the message asked for: ``MAV_CMD_REQUEST_MESSAGE`` of
  283, 285, ``HEARTBEAT`` or ``MESSAGE_INTERVAL``; ``MAV_CMD_SET_MESSAGE_INTERVAL`` /
  ``MAV_CMD_GET_MESSAGE_INTERVAL`` of 285 (the heartbeat's rate is fixed: DENIED). Broadcast
  (component 0) it answers only requests of its own two messages; anything else addressed to
  it is UNSUPPORTED (pointing commands go to the manager, component 1).

Default rates (sim time): a pointable gimbal sends ``HEARTBEAT`` at 1 Hz and
``GIMBAL_DEVICE_ATTITUDE_STATUS`` at :data:`ATTITUDE_RATE_HZ`. A nadir camera's gimbal is fixed:
it streams nothing unless asked (so a nadir run's traffic is what it was) and answers every
request with its fixed pointing, straight down.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from protocol import gimbal as gp
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.payload.gimbal import ANGLES, NEUTRAL, GimbalBank
from uavworld.camera import NADIR_PITCH

__all__ = ["ATTITUDE_RATE_HZ", "GimbalDevice", "Streams", "attitude_flags"]

#: GIMBAL_DEVICE_ATTITUDE_STATUS default rate of a pointable gimbal, Hz (sim time).
ATTITUDE_RATE_HZ = 10.0
MSG_HEARTBEAT = ml.MAVLINK_MSG_ID_HEARTBEAT
MSG_ATTITUDE = ml.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS
MSG_INFORMATION = ml.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION
MSG_MESSAGE_INTERVAL = ml.MAVLINK_MSG_ID_MESSAGE_INTERVAL
_ACCEPTED, _DENIED, _UNSUPPORTED = ml.MAV_RESULT_ACCEPTED, ml.MAV_RESULT_DENIED, ml.MAV_RESULT_UNSUPPORTED
_LOCKS: int = ml.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | ml.GIMBAL_DEVICE_FLAGS_PITCH_LOCK | ml.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
_NEUTRAL: int = ml.GIMBAL_DEVICE_FLAGS_NEUTRAL | ml.GIMBAL_DEVICE_FLAGS_YAW_LOCK
_YAW_LOCK: int = ml.GIMBAL_DEVICE_FLAGS_YAW_LOCK


class Streams:
    """Send intervals (sim s) of a component's streamed messages and when each is next due.

    The payload's own small schedule (the autopilot's :class:`sim_vehicle.vehicle.telemetry.StreamSchedule`
    lives above the payload): ``defaults`` message id -> Hz (0 or absent: not streamed), the
    first send ``phase`` of an interval after t = 0.
    """

    def __init__(self, defaults: dict[int, float], phase: float = 0.0) -> None:
        self.defaults = dict(defaults)
        self.phase = phase % 1.0
        self.interval: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self.min_due = math.inf
        for mid, hz in self.defaults.items():
            self.set_interval(mid, 1.0 / hz if hz > 0 else None, 0.0)

    def set_interval(self, mid: int, interval_s: float | None, t_s: float) -> None:
        """Stream ``mid`` every ``interval_s`` s from ``t_s`` on (phase applied); None or <= 0: stop."""
        if interval_s is None or not interval_s > 0 or not math.isfinite(interval_s):
            self.interval.pop(mid, None)
            self.next_due.pop(mid, None)
        else:
            self.interval[mid] = interval_s
            self.next_due[mid] = t_s + self.phase * interval_s
        self.min_due = min(self.next_due.values(), default=math.inf)

    def reset(self, mid: int, t_s: float) -> None:
        """Back to the default rate of ``mid``."""
        hz = self.defaults.get(mid, 0.0)
        self.set_interval(mid, 1.0 / hz if hz > 0 else None, t_s)

    def interval_us(self, mid: int) -> int:
        """Current interval in microseconds, -1 if not streamed."""
        iv = self.interval.get(mid)
        return -1 if iv is None else int(round(iv * 1e6))

    def due(self, t_s: float) -> list[int]:
        """Message ids due at ``t_s`` (each advanced by its interval; no bursts after a gap)."""
        if t_s + 1e-9 < self.min_due:
            return []
        out = []
        for mid, nxt in self.next_due.items():
            if t_s + 1e-9 >= nxt:
                out.append(mid)
                nxt += self.interval[mid]
                self.next_due[mid] = nxt if nxt > t_s else t_s + self.interval[mid]
        self.min_due = min(self.next_due.values(), default=math.inf)
        return out


def attitude_flags(bank: GimbalBank | None, index: int) -> int:
    """GIMBAL_DEVICE_FLAGS of gimbal ``index`` now (the quaternion is earth-frame in every mode)."""
    if bank is None or bank.mode[index] == NEUTRAL:
        return _LOCKS | _NEUTRAL
    if bank.mode[index] == ANGLES and bank.yaw_vehicle_frame[index]:
        return _LOCKS
    return _LOCKS | _YAW_LOCK


class GimbalDevice:
    """The gimbal device component of system ``sysid`` (see the module docstring).

    Args:
        sysid: the vehicle's system id (the device shares it).
        index: the vehicle's index in ``bank``.
        bank: the world's gimbals (:attr:`sim_vehicle.world.World.gimbals`); None for a nadir camera.
        limits: the gimbal's limits (:func:`protocol.gimbal.limits_for`).
        vehicle_yaw: returns the vehicle's (heading, heading rate) now, rad and rad/s.
        phase: fraction (0..1) of each interval before its first send, so a fleet's gimbals
            do not all speak in the same tick.
    """

    def __init__(self, sysid: int, index: int, bank: GimbalBank | None, limits: gp.GimbalLimits,
                 vehicle_yaw: Callable[[], tuple[float, float]], *, phase: float = 0.0) -> None:
        self.sysid = sysid
        self.index = index
        self.bank = bank
        self.limits = limits
        self._vehicle_yaw = vehicle_yaw
        rates = {MSG_HEARTBEAT: 1.0, MSG_ATTITUDE: ATTITUDE_RATE_HZ} if bank is not None else {}
        self.schedule = Streams(rates, phase)
        self.commands = 0
        self.commands_unsupported = 0

    # ---------------------------------------------------------------- messages

    def pointing(self) -> tuple[float, float]:
        """The camera's actual earth-frame (yaw, pitch), rad."""
        if self.bank is None:
            return 0.0, NADIR_PITCH
        return float(self.bank.yaw[self.index]), float(self.bank.pitch[self.index])

    def attitude(self, t_s: float) -> Any:
        """GIMBAL_DEVICE_ATTITUDE_STATUS now."""
        yaw, pitch = self.pointing()
        if self.bank is None:
            pitch_rate = yaw_rate = 0.0
        else:
            pitch_rate, yaw_rate = float(self.bank.pitch_speed[self.index]), float(self.bank.yaw_speed[self.index])
        vy, vyr = self._vehicle_yaw()
        return gp.device_attitude_status(t_s, yaw, pitch, flags=attitude_flags(self.bank, self.index),
                                         pitch_rate=pitch_rate, yaw_rate=yaw_rate, vehicle_yaw=vy,
                                         vehicle_yaw_rate=vyr)

    def information(self, t_s: float) -> Any:
        """GIMBAL_DEVICE_INFORMATION (uid: the system id)."""
        return gp.device_information(t_s, self.limits, uid=self.sysid)

    def build(self, mid: int, t_s: float) -> Any | None:
        """Message ``mid`` of this component now; None if it has none such."""
        if mid == MSG_HEARTBEAT:
            return gp.device_heartbeat()
        if mid == MSG_ATTITUDE:
            return self.attitude(t_s)
        if mid == MSG_INFORMATION:
            return self.information(t_s)
        return None

    def telemetry(self, t_s: float) -> list[Any]:
        """The streamed messages due at ``t_s`` (advances the schedule)."""
        return [m for mid in self.schedule.due(t_s) if (m := self.build(mid, t_s)) is not None]

    # ---------------------------------------------------------------- commands

    def handle(self, msg: Any, t_s: float) -> list[Any]:
        """The replies to ``msg`` (a ``COMMAND_ACK`` and what was asked for); [] if not ours."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            return []
        tc = getattr(msg, "target_component", 0)
        if getattr(msg, "target_system", 0) not in (0, self.sysid) or tc not in (0, gp.GIMBAL_COMPID):
            return []
        answer = self._command(msg, t_s)
        if answer is None:
            if tc == 0:
                return []  # a broadcast command for the other components
            self.commands_unsupported += 1
            answer = (_UNSUPPORTED, [])
        self.commands += 1
        result, extra = answer
        ack = ml.MAVLink_command_ack_message(int(msg.command), result, 0, 0, msg.get_srcSystem(),
                                             msg.get_srcComponent())
        return [ack, *extra]

    def _command(self, msg: Any, t_s: float) -> tuple[int, list[Any]] | None:
        cmd, broadcast = int(msg.command), getattr(msg, "target_component", 0) == 0
        p1 = float(msg.param1)
        mid = int(p1) if math.isfinite(p1) else -1
        if cmd == ml.MAV_CMD_REQUEST_MESSAGE:
            if broadcast and mid not in (MSG_ATTITUDE, MSG_INFORMATION):
                return None
            if mid == MSG_MESSAGE_INTERVAL:
                return _ACCEPTED, [self.message_interval(int(msg.param2))]
            reply = self.build(mid, t_s)
            return None if reply is None else (_ACCEPTED, [reply])
        if cmd == ml.MAV_CMD_SET_MESSAGE_INTERVAL and not broadcast:
            if mid == MSG_HEARTBEAT:
                return _DENIED, []
            if mid != MSG_ATTITUDE:
                return None
            interval_us = float(msg.param2)
            if not math.isfinite(interval_us):
                return _DENIED, []
            if interval_us == 0:
                self.schedule.reset(mid, t_s)
            else:
                self.schedule.set_interval(mid, interval_us * 1e-6 if interval_us > 0 else None, t_s)
            return _ACCEPTED, []
        if cmd == ml.MAV_CMD_GET_MESSAGE_INTERVAL and not broadcast:
            return _ACCEPTED, [self.message_interval(mid)]
        return None

    def message_interval(self, mid: int) -> Any:
        """MESSAGE_INTERVAL for ``mid``: its interval in us, -1 not streamed, 0 not available."""
        us = self.schedule.interval_us(mid) if mid in (MSG_HEARTBEAT, MSG_ATTITUDE) else 0
        return ml.MAVLink_message_interval_message(mid, us)
