"""An in-process stand-in for ``sim-vehicle --lockstep`` behind real ground-station links.

:class:`FakeLockstepSim` replaces each :class:`gcs_planner.link.vehicle_link.VehicleLink`'s ``send`` (and its
requester's): every frame the ground station sends is handled at once, as the simulator's
protocol (:mod:`protocol.lockstep`) says, and every answer is encoded by the vehicle's own
:class:`protocol.mavlink_codec.MavlinkCodec` and fed to the link as a datagram (sequence
numbers, parsing and all). Nothing here depends on the wall clock: the world advances only
when the ground station releases it, so a test waits on events, never races a timer.

Vehicles fly a coordinated turn at the commanded roll (instant roll), 50 Hz physics,
GLOBAL_POSITION_INT + ATTITUDE at 10 Hz and a target fix (CAMERA_TRACKING_GEO_STATUS) at
2 Hz from t = 0.5 s, all sent before the ACK of the horizon they precede.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from protocol.frames import GeoOrigin
from protocol.lockstep import HELD_TEXT, LOCKSTEP_COMMAND, parse_release
from protocol.mavlink_codec import MavlinkCodec, mavlink

PHYSICS_HZ = 50
PARAMS = {"AIRSPEED_CRUISE": 30.0, "ROLL_LIMIT_DEG": 45.0, "CAM_FOV_HALF_DEG": 45.0, "RLL2SRV_TCONST": 0.5,
          "RLL2SRV_RMAX": 60.0, "GUID_TIMEOUT": 3.0, "WP_LOITER_RAD": 150.0}


@dataclass
class FakeVehicle:
    sysid: int
    link: Any
    codec: MavlinkCodec
    #: the vehicle's camera component (100): target fixes come from it
    camera: MavlinkCodec
    east: float
    north: float = 0.0
    yaw: float = 0.0
    roll: float = 0.0
    mode: int = mavlink.PLANE_MODE_LOITER
    released: int = -1  # none yet: the world waits for it
    acked: int = -1
    identified: bool = False
    #: (world ticks, message type) of every frame the ground station sent it
    received: list[tuple[int, str]] = field(default_factory=list)
    setpoints: list[tuple[int, float]] = field(default_factory=list)


class FakeLockstepSim:
    """The simulator's side for ``links`` (vehicle i has sysid i + 1).

    Args:
        links: the ground station's vehicle links (their ``send`` is taken over).
        origin: the scenario's geodetic origin.
        answer: how a release is answered: ``lockstep`` (ACCEPTED), ``denied``, ``unsupported``,
            ``silent`` (no answer) or ``held`` (a lockstep simulator facing a ground station
            that never releases: HELD_TEXT STATUSTEXT with each heartbeat, no telemetry).
        fixes: send target fixes.
    """

    def __init__(self, links: list[Any], origin: GeoOrigin, answer: str = "lockstep", fixes: bool = True) -> None:
        self.origin = origin
        self.answer = answer
        self.fixes = fixes
        self.ticks = 0
        self.drop_acks: set[int] = set()  # vehicles whose ACKs (but the handshake's) are not sent
        self.silenced: set[int] = set()  # vehicles that send nothing (a link outage)
        self.early_fix = False  # a target fix at t = 0, before the first decision
        self.vehicles: list[FakeVehicle] = []
        for i, lk in enumerate(links):
            v = FakeVehicle(i + 1, lk, MavlinkCodec(i + 1, 1), MavlinkCodec(i + 1, 100), east=200.0 * i)
            self.vehicles.append(v)
            lk.send = (lambda msg, v=v: self.receive(v, msg))
            lk.requests._send = lk.send

    @property
    def t_s(self) -> float:
        return self.ticks / PHYSICS_HZ

    # ------------------------------------------------------------------ to the ground station

    def _tx(self, v: FakeVehicle, msg: Any) -> None:
        if v.sysid in self.silenced:
            return
        codec = v.camera if msg.get_type() == "CAMERA_TRACKING_GEO_STATUS" else v.codec
        v.link._on_datagram(codec.encode(msg))

    def _heartbeat(self, v: FakeVehicle) -> None:
        self._tx(v, mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, v.mode,
            mavlink.MAV_STATE_ACTIVE, 3))

    def _ack(self, v: FakeVehicle, command: int, result: int, param2: int = 0) -> None:
        self._tx(v, mavlink.MAVLink_command_ack_message(command, result, 0, param2, 255, 190))

    def _telemetry(self, v: FakeVehicle) -> None:
        t_ms = int(round(self.t_s * 1000))
        lat, lon, alt = self.origin.enu_to_geodetic(v.east, v.north, 100.0)
        vn, ve = 30.0 * math.cos(v.yaw), 30.0 * math.sin(v.yaw)
        self._tx(v, mavlink.MAVLink_global_position_int_message(
            t_ms, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round(float(alt) * 1000)),
            100000, int(round(vn * 100)), int(round(ve * 100)), 0, int(math.degrees(v.yaw) % 360 * 100)))
        self._tx(v, mavlink.MAVLink_attitude_message(t_ms, v.roll, 0.0, v.yaw, 0.0, 0.0,
                                                     9.81 * math.tan(v.roll) / 30.0))

    def fix_message(self, east: float, north: float) -> Any:
        lat, lon, _ = self.origin.enu_to_geodetic(east, north, 0.0)
        return mavlink.MAVLink_camera_tracking_geo_status_message(
            mavlink.CAMERA_TRACKING_STATUS_FLAGS_ACTIVE, int(round(float(lat) * 1e7)),
            int(round(float(lon) * 1e7)), float(self.origin.alt_m), 4.0, 4.0, 5.0, 0.0, 0.0, 1.0, 150.0,
            math.nan, math.nan)

    # ------------------------------------------------------------------ from the ground station

    def receive(self, v: FakeVehicle, msg: Any) -> None:
        mtype = msg.get_type()
        v.received.append((self.ticks, mtype))
        if mtype == "HEARTBEAT":
            if not v.identified or self.answer == "held":
                v.identified = True
                self._heartbeat(v)
            if self.answer == "held":
                self._tx(v, mavlink.MAVLink_statustext_message(
                    mavlink.MAV_SEVERITY_NOTICE, f"{HELD_TEXT} at t=0.00 s; waiting for a release".encode()))
        elif mtype == "PARAM_REQUEST_READ":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            if name in PARAMS:
                self._tx(v, mavlink.MAVLink_param_value_message(
                    name.encode(), PARAMS[name], mavlink.MAV_PARAM_TYPE_REAL32, len(PARAMS), 0))
        elif mtype == "COMMAND_LONG":
            rel = parse_release(msg)
            if msg.command == LOCKSTEP_COMMAND and rel is not None:
                self._on_release(v, rel.ticks)
            elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                v.mode = int(msg.param2)
                self._ack(v, msg.command, mavlink.MAV_RESULT_ACCEPTED)
                self._heartbeat(v)
            else:
                self._ack(v, msg.command, mavlink.MAV_RESULT_ACCEPTED)
        elif mtype == "SET_ATTITUDE_TARGET":
            q = msg.q
            v.roll = math.atan2(2 * (q[0] * q[1] + q[2] * q[3]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
            v.setpoints.append((self.ticks, v.roll))

    def _on_release(self, v: FakeVehicle, ticks: int) -> None:
        if self.answer == "denied":
            self._ack(v, LOCKSTEP_COMMAND, mavlink.MAV_RESULT_DENIED)
            return
        if self.answer == "unsupported":
            self._ack(v, LOCKSTEP_COMMAND, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        if self.answer != "lockstep":
            return
        v.released = max(v.released, ticks)
        if v.released <= self.ticks:  # already reached: acknowledged at once
            v.acked = -1
        horizon = min(x.released for x in self.vehicles if x.identified)
        while self.ticks < horizon:
            self._step()
        for x in self.vehicles:
            if x.identified and 0 <= x.released <= self.ticks and x.acked < x.released:
                if x.sysid in self.silenced or (x.sysid in self.drop_acks and x.released > 0):
                    continue
                if self.ticks == 0 and self.early_fix:  # telemetry and a fix at t = 0
                    self._telemetry(x)
                    self._tx(x, self.fix_message(500.0, 300.0))
                x.acked = x.released
                self._ack(x, LOCKSTEP_COMMAND, mavlink.MAV_RESULT_ACCEPTED, self.ticks)

    def _step(self) -> None:
        dt = 1.0 / PHYSICS_HZ
        self.ticks += 1
        for v in self.vehicles:
            v.yaw += 9.81 * math.tan(v.roll) / 30.0 * dt
            v.east += 30.0 * math.sin(v.yaw) * dt
            v.north += 30.0 * math.cos(v.yaw) * dt
        for v in self.vehicles:
            if not v.identified:
                continue
            if self.ticks % (PHYSICS_HZ // 10) == 0:
                self._telemetry(v)
            if self.fixes and self.ticks % (PHYSICS_HZ // 2) == 0:
                self._tx(v, self.fix_message(500.0 + 5.0 * self.t_s, 300.0))
