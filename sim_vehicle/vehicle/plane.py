"""One simulated ArduPlane-like vehicle's MAVLink behaviour (sans-IO).

A :class:`Vehicle` receives decoded messages (``handle(msg, t_s)``) and the sim time, and
returns the messages to send; ``nav_update(t_s)`` runs its mode logic at the nav rate
(timeouts, GCS failsafe, mission progress) and sets its row of the fleet's
:class:`~uavworld.guidance.FleetNav`; ``telemetry(t_s)`` returns the streams due now. It
never touches sockets or clocks: the fleet (``sim_vehicle.fleet``) encodes and sends.

Identity: system id ``index + 1``, component 1 (MAV_COMP_ID_AUTOPILOT1), HEARTBEAT at 1 Hz
with MAV_TYPE_FIXED_WING and MAV_AUTOPILOT_ARDUPILOTMEGA, ArduPlane mode numbers and
base_mode flags. It starts armed and airborne in LOITER around its start point.

Modes (``sim_vehicle.vehicle.modes``): MANUAL 0, CIRCLE 1, STABILIZE 2, FBWA 5, FBWB 6, CRUISE 7,
AUTO 10, RTL 11, LOITER 12, GUIDED 15. MANUAL/STABILIZE/FBWA/FBWB/CRUISE fly wings level, or
bank by the roll stick (RC_CHANNELS_OVERRIDE channel 1 or MANUAL_CONTROL y, full stick = the
roll limit, dropped after 1 s sim without input); CIRCLE holds roll_limit/3 (as ArduPlane);
LOITER circles where it was entered; RTL circles home (RTL_RADIUS or WP_LOITER_RAD); AUTO
flies the mission (item 0 = home, as ArduPilot; NAV_WAYPOINT, NAV_LOITER_UNLIM/TURNS/TIME,
NAV_RETURN_TO_LAUNCH, others skipped) and loiters at the last waypoint when done; GUIDED
takes SET_ATTITUDE_TARGET roll setpoints and, when none arrived for GUID_TIMEOUT s, loiters
where it is (also its behaviour before the first setpoint, or at a DO_REPOSITION /
SET_POSITION_TARGET_GLOBAL_INT / guided MISSION_ITEM point).

Layout: the state and what each mode flies live in ``sim_vehicle.vehicle.state`` (imported
by everything else), the command handlers in ``sim_vehicle.vehicle.commands``, the state-based
message builders in ``sim_vehicle.vehicle.messages``; this module dispatches the messages.

The model has constant altitude and airspeed (parameters SIM_ALT_M, AIRSPEED_CRUISE):
altitude in mission items and setpoints, pitch, yaw and thrust are ignored; disarming does
not make the plane descend (only the heartbeat's armed flag changes).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from protocol.frames import quaternion_to_euler
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.payload.camera import tracking_geo_status
from sim_vehicle.vehicle import telemetry as tm
from sim_vehicle.vehicle.commands import COMMANDS
from sim_vehicle.vehicle.ftp import FtpServer
from sim_vehicle.vehicle.gimbal_manager import GimbalManager
from sim_vehicle.vehicle.messages import BUILDABLE, build_vehicle_message
from sim_vehicle.vehicle.mission import GLOBAL_FRAMES, MissionItem
from sim_vehicle.vehicle.modes import MODE_NAMES, Mode
from sim_vehicle.vehicle.state import VehicleCounters, VehicleState, statustext
from sim_vehicle.world import Detection

__all__ = ["MODE_NAMES", "Mode", "Vehicle", "VehicleCounters"]

log = logging.getLogger(__name__)

QUAT_NORM_TOL = 1e-3
_SEV_CRITICAL = ml.MAV_SEVERITY_CRITICAL
_SEV_WARNING = ml.MAV_SEVERITY_WARNING
_SEV_INFO = ml.MAV_SEVERITY_INFO
#: ArduPilot acknowledges SET_MODE with a COMMAND_ACK whose ``command`` is SET_MODE's message id.
_SET_MODE_ACK = ml.MAVLINK_MSG_ID_SET_MODE
#: FS_LONG_ACTN values (ArduPlane): 0 continue (loiter, or keep flying AUTO), 1 RTL, 2 FBWA, 3 loiter.
_FS_RTL, _FS_FBWA, _FS_LOITER = 1, 2, 3


class Vehicle(VehicleState):
    """MAVLink behaviour of fleet member ``index`` (system id ``index + 1``).

    Args:
        index: 0-based fleet index into ``world`` and ``nav``.
        world: the shared world (this vehicle writes its parameters' effects into it).
        nav: the fleet's navigation targets (this vehicle owns row ``index``).
        origin: geodetic origin of the local frame.
        snapshot: returns the fleet's :class:`~sim_vehicle.vehicle.telemetry.FleetSnapshot` now.
        boot_unix_s: Unix time of sim time 0 (SYSTEM_TIME = boot_unix_s + sim time).
        speedup: the sim speed-up (SIM_SPEEDUP parameter, read-only).
        param_overrides: start-up parameter values (not SYSID_THISMAV / SIM_SPEEDUP).
        rx_counters: wire-level counters to report in SYS_STATUS (errors_comm etc.).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._last_reject_text_t = -math.inf
        self._gcs_hb_t: float | None = None
        self.ftp = FtpServer(self.sysid)
        #: The gimbal manager (gimbal protocol v2) this autopilot is, for its camera's gimbal.
        self.gimbal = GimbalManager(self.world, self.index, self.origin, phase=self.schedule.phase)
        self._handlers: dict[str, Callable[[Any, float], list[Any]]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_set_position_target_global_int,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "TIMESYNC": self._on_timesync,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "MISSION_ITEM_INT": self._on_mission,
            "MISSION_ITEM": self._on_mission,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "MANUAL_CONTROL": self._on_manual_control,
            "GIMBAL_MANAGER_SET_ATTITUDE": self.gimbal.on_message,
            "GIMBAL_MANAGER_SET_PITCHYAW": self.gimbal.on_message,
        }
        for kind in ("MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT",
                     "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ACK"):
            self._handlers[kind] = self._on_mission
        self.apply_nav(0.0)

    # ================================================================ entry points

    def boot_messages(self) -> list[Any]:
        """STATUSTEXTs announced at start-up."""
        return [statustext(_SEV_INFO, "ArduPlane V4.5.0 (cotrack sim)"),
                statustext(_SEV_INFO, f"sysid {self.sysid}: airborne, LOITER")]

    def handle(self, msg: Any, t_s: float) -> list[Any]:
        """Handle one accepted message (already filtered for our system id)."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return []
        tc = getattr(msg, "target_component", 0)
        if tc not in (0, ml.MAV_COMP_ID_AUTOPILOT1) and msg.get_type() != "HEARTBEAT":
            self.counters.other_component += 1
            return []
        return handler(msg, t_s)

    def nav_update(self, t_s: float) -> list[Any]:
        """Mode logic at the nav rate; returns STATUSTEXTs / mission events to send."""
        out: list[Any] = []
        out += self._check_failsafe(t_s)
        if self.mode == Mode.GUIDED:
            active = t_s - self.att_t <= self.params["GUID_TIMEOUT"]
            if self.att_active and not active:
                self.guided_center = self.position()
                out.append(statustext(_SEV_WARNING, "GUIDED: setpoint timeout, loitering"))
            self.att_active = active
        if self.mode == Mode.AUTO:
            res = self.auto.step(t_s, self.position(), self.params["WP_RADIUS"], self.loiter_radius(),
                                 float(self.world.airspeed[self.index]))
            if res.rtl:
                self.set_mode(Mode.RTL, t_s)
            out += res.messages
        out += self.mission.poll(t_s)
        if self.mission.changed:
            self.mission.changed = False
            if self.mode == Mode.AUTO:
                self.auto_start(self.mission.current)
            out.append(self.mission.current_msg())
        self.apply_nav(t_s)
        return out

    def telemetry(self, t_s: float) -> list[Any]:
        """The streamed messages due at ``t_s``."""
        due = self.schedule.due(t_s)
        out = [m for mid in due if (m := self.build_message(mid, t_s)) is not None] if due else []
        if t_s + 1e-9 >= self.gimbal.schedule.min_due:
            out += self.gimbal.telemetry(t_s)
        return out

    def camera_due(self, t_s: float) -> bool:
        """True when the autopilot's (legacy) CAMERA_TRACKING_GEO_STATUS is due (advances the schedule).

        Never with ``legacy_camera_report`` off: the camera component (100) reports alone then.
        """
        if not self.legacy_camera_report or self.camera_interval_s <= 0 or t_s + 1e-9 < self.camera_next_s:
            return False
        self.camera_next_s += self.camera_interval_s
        if self.camera_next_s <= t_s:
            self.camera_next_s = t_s + self.camera_interval_s
        return True

    def camera_report(self, det: Detection) -> Any:
        """CAMERA_TRACKING_GEO_STATUS (276) for one detection, from the autopilot (component 1).

        The transitional copy of the camera component's report (``SimConfig.legacy_camera_report``):
        ``camera_device_id`` 1, a camera attached to the autopilot in MAVLink's terms.
        """
        return tracking_geo_status(det, self.origin, camera_device_id=1)

    @property
    def buildable(self) -> frozenset[int]:
        """Message ids this vehicle can build (stream or send on request)."""
        return BUILDABLE

    def build_message(self, mid: int, t_s: float) -> Any | None:
        """Build message ``mid`` for now; None if this vehicle does not produce it."""
        return build_vehicle_message(self, mid, t_s)

    # ================================================================ failsafe

    def _check_failsafe(self, t_s: float) -> list[Any]:
        if self.params["FS_GCS_ENABL"] == 0 or self._gcs_hb_t is None or self.failsafe:
            return []
        timeout = self.params["FS_LONG_TIMEOUT"]
        if t_s - self._gcs_hb_t <= timeout:
            return []
        self.failsafe = True
        action = int(self.params["FS_LONG_ACTN"])
        if action == _FS_RTL:
            target = Mode.RTL
        elif action == _FS_FBWA:
            target = Mode.FBWA
        elif action == _FS_LOITER or self.mode != Mode.AUTO:
            target = Mode.LOITER
        else:
            target = Mode.AUTO
        if target != self.mode:
            self.set_mode(target, t_s)
        gcs = int(self.params["SYSID_MYGCS"])
        return [statustext(_SEV_CRITICAL, f"GCS failsafe on: no HB {gcs} {timeout:g}s, {self.mode.name}")]

    def _on_heartbeat(self, msg: Any, t_s: float) -> list[Any]:
        if msg.get_srcSystem() != int(self.params["SYSID_MYGCS"]):
            return []
        self._gcs_hb_t = t_s
        if self.failsafe:
            self.failsafe = False
            return [statustext(_SEV_CRITICAL, "GCS failsafe off")]
        return []

    # ================================================================ commands

    def _on_command(self, msg: Any, t_s: float) -> list[Any]:
        self.counters.commands += 1
        vehicle_handler = COMMANDS.get(int(msg.command))
        handler: Callable[[Any, Any, float], tuple[int, list[Any]]] | None = (
            (lambda _v, m, t: self.gimbal.command(m, t)) if self.gimbal.handles(msg) else vehicle_handler)
        extra: list[Any]
        if handler is None:
            self.counters.commands_unsupported += 1
            result, extra = ml.MAV_RESULT_UNSUPPORTED, []
        else:
            try:
                result, extra = handler(self, msg, t_s)
            except (ValueError, OverflowError) as exc:  # NaN/inf parameters
                log.info("sysid %d: command %d failed: %s", self.sysid, msg.command, exc)
                result, extra = ml.MAV_RESULT_FAILED, []
        ack = ml.MAVLink_command_ack_message(int(msg.command), result, 0, 0,
                                             msg.get_srcSystem(), msg.get_srcComponent())
        return [ack, *extra]

    def _on_set_mode(self, msg: Any, t_s: float) -> list[Any]:
        ok = bool(msg.base_mode & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self.set_mode(int(msg.custom_mode), t_s)
        result = ml.MAV_RESULT_ACCEPTED if ok else ml.MAV_RESULT_FAILED
        return [ml.MAVLink_command_ack_message(_SET_MODE_ACK, result, 0, 0,
                                               msg.get_srcSystem(), msg.get_srcComponent())]

    # ================================================================ parameters

    def _param_value(self, k: int) -> Any:
        spec = self.params.spec(k)
        return ml.MAVLink_param_value_message(spec.name.encode("ascii"), self.params.value(k),
                                              spec.ptype, len(self.params), k)

    def _on_param_request_list(self, msg: Any, t_s: float) -> list[Any]:
        return [self._param_value(k) for k in range(len(self.params))]

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return str(raw).rstrip("\x00").strip()

    def _on_param_request_read(self, msg: Any, t_s: float) -> list[Any]:
        if msg.param_index >= 0:
            k: int | None = int(msg.param_index) if msg.param_index < len(self.params) else None
        else:
            k = self.params.index_of(self._param_name(msg.param_id))
        if k is None:
            self.counters.params_rejected += 1
            return []
        return [self._param_value(k)]

    def _on_param_set(self, msg: Any, t_s: float) -> list[Any]:
        name = self._param_name(msg.param_id)
        res = self.params.set(name, float(msg.param_value))
        k = self.params.index_of(name)
        if k is None:
            self.counters.params_rejected += 1
            return [statustext(_SEV_WARNING, f"Unknown parameter {name}")]
        out = []
        if res.ok:
            self.apply_param(name, res.value)
            self.apply_nav(t_s)
        else:
            self.counters.params_rejected += 1
            out.append(statustext(_SEV_WARNING, f"{name}: {res.reason}"))
        return [self._param_value(k), *out]

    # ================================================================ guided setpoints

    def _on_set_attitude_target(self, msg: Any, t_s: float) -> list[Any]:
        mask = int(msg.type_mask)
        # ArduPlane: attitude-ignore bit (128) clear -> all axes from q; set -> roll from q
        # only if the roll-rate ignore bit (1) is clear (roll-only = 198). See docs/interop.md §3.
        use_roll = (not mask & ml.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                    or not mask & ml.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE)
        if not use_roll or self.mode != Mode.GUIDED:
            self.counters.setpoints_ignored += 1
            return []
        q = [float(v) for v in msg.q]
        norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else math.nan
        if not math.isfinite(norm) or abs(norm - 1.0) > QUAT_NORM_TOL:
            self.counters.setpoints_rejected += 1
            if t_s - self._last_reject_text_t >= 1.0:
                self._last_reject_text_t = t_s
                return [statustext(_SEV_WARNING, "Bad attitude setpoint rejected (q)")]
            return []
        roll, _, _ = quaternion_to_euler(q)
        lim = float(self.world.roll_limit[self.index])
        roll = min(lim, max(-lim, roll))
        self.counters.setpoints_ok += 1
        self.att_roll = roll
        self.att_t = t_s
        self.att_active = True
        self.nav.fixed_roll(self.index, roll)
        self.world.set_roll_command(self.index, roll)
        return []

    def _on_set_position_target_global_int(self, msg: Any, t_s: float) -> list[Any]:
        xy_ignore = ml.POSITION_TARGET_TYPEMASK_X_IGNORE | ml.POSITION_TARGET_TYPEMASK_Y_IGNORE
        if self.mode != Mode.GUIDED or msg.type_mask & xy_ignore == xy_ignore:
            return []
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if abs(lat) > 90 or abs(lon) > 180:
            return []
        self.guided_center = self.enu_of(lat, lon)
        self.att_t = -math.inf
        self.apply_nav(t_s)
        return []

    # ================================================================ stick input

    def _stick_input(self, fraction: float, t_s: float) -> list[Any]:
        self.stick = min(1.0, max(-1.0, fraction))
        self.stick_t = t_s
        self.apply_nav(t_s)
        return []

    def _on_rc_override(self, msg: Any, t_s: float) -> list[Any]:
        """Channel 1 (roll) PWM 1000..2000 -> roll in MANUAL/STABILIZE/FBWA/FBWB/CRUISE."""
        pwm = int(msg.chan1_raw)
        if not 800 <= pwm <= 2200:  # 0 / 65535: channel released or unused
            return []
        return self._stick_input((pwm - 1500) / 500.0, t_s)

    def _on_manual_control(self, msg: Any, t_s: float) -> list[Any]:
        """MANUAL_CONTROL y (-1000..1000, roll axis) -> roll, as RC channel 1."""
        if msg.target not in (0, self.sysid) or not -1000 <= msg.y <= 1000:
            return []
        return self._stick_input(msg.y / 1000.0, t_s)

    # ================================================================ streams & misc

    def _on_request_data_stream(self, msg: Any, t_s: float) -> list[Any]:
        ids = tm.STREAM_GROUPS.get(int(msg.req_stream_id), ())
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for mid in ids:
            self.schedule.set_rate(mid, hz, t_s)
        return []

    def _on_timesync(self, msg: Any, t_s: float) -> list[Any]:
        if msg.tc1 != 0:
            return []
        return [ml.MAVLink_timesync_message(int(t_s * 1e9), int(msg.ts1))]

    def _on_ftp(self, msg: Any, t_s: float) -> list[Any]:
        """MAVFTP (``sim_vehicle.vehicle.ftp``): an empty read-only file system, every request answered."""
        naks = self.ftp.naks
        out = self.ftp.handle(msg)
        self.counters.ftp_nak += self.ftp.naks - naks
        return out

    def _on_mission(self, msg: Any, t_s: float) -> list[Any]:
        if msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and msg.current == 2:
            return self._guided_waypoint(msg, t_s)
        return self.mission.handle(msg, t_s)

    def _guided_waypoint(self, msg: Any, t_s: float) -> list[Any]:
        """ArduPilot 'fly here': MISSION_ITEM(_INT) with current=2 -> GUIDED loiter there."""
        item = MissionItem(0, int(msg.frame), int(msg.command), 2, 0, 0, 0, 0, 0,
                           *self._item_xy_int(msg), float(msg.z))
        pos = self.item_position(item)
        if pos is None:
            return [ml.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                   ml.MAV_MISSION_UNSUPPORTED_FRAME,
                                                   getattr(msg, "mission_type", 0))]
        self.set_mode(Mode.GUIDED, t_s)
        self.guided_center = pos
        self.apply_nav(t_s)
        return [ml.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                               ml.MAV_MISSION_ACCEPTED,
                                               getattr(msg, "mission_type", 0))]

    @staticmethod
    def _item_xy_int(msg: Any) -> tuple[int, int]:
        if msg.get_type() == "MISSION_ITEM":
            scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
            return int(round(msg.x * scale)), int(round(msg.y * scale))
        return int(msg.x), int(msg.y)
