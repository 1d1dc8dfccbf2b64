"""The state of one simulated ArduPlane-like vehicle and what its mode makes it fly (pure).

:class:`VehicleState` holds what a vehicle knows about itself (mode, armed, home, loiter and
guided centres, parameters, mission, stream schedule, counters) and turns it into its row of
the fleet's :class:`~uavworld.guidance.FleetNav` (:meth:`VehicleState.apply_nav`) and into
the world's per-vehicle arrays (:meth:`VehicleState.apply_param`). The MAVLink message
handlers (``sim_vehicle.vehicle.plane``, ``sim_vehicle.vehicle.commands``) and builders
(``sim_vehicle.vehicle.messages``) act on it; it imports none of them.

What each mode flies: MANUAL/STABILIZE/FBWA/FBWB/CRUISE wings level, or bank by the roll
stick (full stick = the roll limit, dropped after ``RC_TIMEOUT_S`` of sim time without
input); CIRCLE holds roll_limit/3 (as ArduPlane); LOITER circles where it was entered (at the
start: the fleet's own loiters, kept apart, :meth:`sim_vehicle.world.World.own_loiter_centres`); RTL
circles home (RTL_RADIUS or WP_LOITER_RAD); GUIDED holds the last roll setpoint for
GUID_TIMEOUT s, then loiters where it is (or at a commanded point); AUTO follows
:class:`~sim_vehicle.vehicle.auto.AutoExecutor`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from protocol.frames import GeoOrigin
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.vehicle import telemetry as tm
from sim_vehicle.vehicle.auto import AutoExecutor
from sim_vehicle.vehicle.mission import GLOBAL_FRAMES, LOCAL_FRAMES, MissionItem, MissionProtocol
from sim_vehicle.vehicle.modes import LEVEL_MODES, Mode, base_mode_flags
from sim_vehicle.vehicle.params import ParamTable, default_param_specs
from sim_vehicle.world import World
from uavworld.guidance import FleetNav

__all__ = ["RC_TIMEOUT_S", "VehicleCounters", "VehicleState", "statustext"]

RC_TIMEOUT_S = 1.0  # stick input older than this (sim s) is dropped: wings level
_DEFAULT_LOITER_RADIUS_M = 150.0  # when WP_LOITER_RAD is 0


def statustext(severity: int, text: str) -> Any:
    """STATUSTEXT with ``text`` cut to the message's 50 characters."""
    return ml.MAVLink_statustext_message(severity, text[:50].encode("ascii", "replace"))


@dataclass
class VehicleCounters:
    """Rejected / ignored input seen by the vehicle logic (wire errors live in RxCounters)."""

    setpoints_ok: int = 0
    setpoints_rejected: int = 0  # NaN/inf/non-unit quaternion
    setpoints_ignored: int = 0  # not in GUIDED, or roll not selected by type_mask
    params_rejected: int = 0
    commands: int = 0
    commands_unsupported: int = 0
    other_component: int = 0
    ftp_nak: int = 0

    def as_dict(self) -> dict[str, int]:
        """Every counter by field name (the ``stats`` line's ``key=value`` pairs)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class VehicleState:
    """State of fleet member ``index`` (system id ``index + 1``); see :class:`sim_vehicle.vehicle.plane.Vehicle`."""

    def __init__(
        self,
        index: int,
        world: World,
        nav: FleetNav,
        origin: GeoOrigin,
        snapshot: Callable[[], tm.FleetSnapshot],
        *,
        boot_unix_s: float = 0.0,
        speedup: float = 1.0,
        param_overrides: dict[str, float] | None = None,
        rx_counters: Any = None,
        legacy_camera_report: bool = True,
    ) -> None:
        self.index = index
        #: Transitional: the autopilot (component 1) also sends the camera's
        #: CAMERA_TRACKING_GEO_STATUS, as before the camera became component 100
        #: (``SimConfig.legacy_camera_report``). Off, component 1 knows no message 276, as ArduPlane.
        self.legacy_camera_report = legacy_camera_report
        self.sysid = index + 1
        self.world = world
        self.nav = nav
        self.origin = origin
        self._snapshot = snapshot
        self.boot_unix_s = boot_unix_s
        self.rx_counters = rx_counters
        self.counters = VehicleCounters()
        self.params = ParamTable(default_param_specs(world.scenario, self.sysid, speedup))
        for name, value in (param_overrides or {}).items():
            if name in ("SYSID_THISMAV", "SIM_SPEEDUP"):
                raise ValueError(f"--param {name}: set by the fleet layout / --speedup, not a parameter")
            res = self.params.set(name, value, force=True)
            if not res.ok:
                raise ValueError(f"--param {name}={value}: {res.reason}")
            self.apply_param(name, res.value)
        self.armed = True
        self.mode = Mode.LOITER
        self.home = (float(world.east[index]), float(world.north[index]))
        # The start loiter: a circle kept apart from the fleet's others (World.own_loiter_centres).
        self.loiter_center = world.own_loiter_centres(self.loiter_radius())[index]
        self.guided_center = self.home
        self.att_t = -math.inf  # sim time of the last accepted roll setpoint
        self.att_roll = 0.0
        self.att_active = False
        self.stick = 0.0
        self.stick_t = -math.inf
        self.failsafe = False
        self.mission = MissionProtocol()
        self.auto = AutoExecutor(self.mission, self.item_position)
        self.camera_interval_s = 1.0 / world.scenario.sensor.report_rate_hz
        golden = (index * 0.6180339887) % 1.0  # spread the fleet's streams over each interval
        self.schedule = tm.StreamSchedule(dict(tm.DEFAULT_RATES_HZ), phase=golden)
        self.camera_next_s = golden * self.camera_interval_s

    # ---------------------------------------------------------------- state

    def position(self) -> tuple[float, float]:
        """The vehicle's local (east, north) position now, metres."""
        i = self.index
        return float(self.world.east[i]), float(self.world.north[i])

    def enu_of(self, lat: float, lon: float) -> tuple[float, float]:
        """Local (east, north) of a geodetic point, metres."""
        e, n, _ = self.origin.geodetic_to_enu(lat, lon, self.origin.alt_m)
        return float(e), float(n)

    def base_mode(self) -> int:
        """HEARTBEAT ``base_mode`` flags of the current mode and arming state."""
        return base_mode_flags(self.mode, self.armed)

    def snapshot(self) -> tm.FleetSnapshot:
        """The fleet's state in MAVLink units now."""
        return self._snapshot()

    def loiter_radius(self) -> float:
        """Loiter radius, m: WP_LOITER_RAD (negative: counter-clockwise), ArduPlane's default when 0."""
        r = self.params["WP_LOITER_RAD"]
        return r if r != 0 else _DEFAULT_LOITER_RADIUS_M

    # ---------------------------------------------------------------- modes

    def set_mode(self, mode: int, t_s: float) -> bool:
        """Switch to ArduPlane mode number ``mode``; False if not simulated."""
        try:
            new = Mode(int(mode))
        except ValueError:
            return False
        pos = self.position()
        if new == Mode.LOITER:
            self.loiter_center = pos
        elif new == Mode.GUIDED:
            self.guided_center = pos
            self.att_t = -math.inf
            self.att_active = False
        self.mode = new
        if new == Mode.AUTO:
            self.auto_start(self.mission.current)
        self.apply_nav(t_s)
        return True

    def apply_nav(self, t_s: float) -> None:
        """Write this vehicle's navigation target for its mode into the fleet's nav table."""
        i, nav, m = self.index, self.nav, self.mode
        if m in LEVEL_MODES:
            if t_s - self.stick_t <= RC_TIMEOUT_S:  # roll stick: fraction of the roll limit
                nav.fixed_roll(i, self.stick * float(self.world.roll_limit[i]))
            else:
                nav.level(i)
        elif m == Mode.CIRCLE:
            sign = -1.0 if self.params["WP_LOITER_RAD"] < 0 else 1.0
            nav.fixed_roll(i, sign * float(self.world.roll_limit[i]) / 3.0)
        elif m == Mode.LOITER:
            nav.loiter(i, *self.loiter_center, self.loiter_radius())
        elif m == Mode.RTL:
            r = self.params["RTL_RADIUS"]
            nav.loiter(i, *self.home, r if r != 0 else self.loiter_radius())
        elif m == Mode.GUIDED:
            if t_s - self.att_t <= self.params["GUID_TIMEOUT"]:
                nav.fixed_roll(i, self.att_roll)
            else:
                nav.loiter(i, *self.guided_center, self.loiter_radius())
        elif m == Mode.AUTO:
            kind, x, y, r = self.auto.target(self.loiter_radius())
            if kind == "goto":
                nav.goto(i, x, y)
            else:
                nav.loiter(i, x, y, r)

    def apply_param(self, name: str, value: float) -> None:
        """Carry a stored parameter value into the world (or the vehicle's own state)."""
        i, w = self.index, self.world
        if name == "ROLL_LIMIT_DEG":
            w.roll_limit[i] = math.radians(value)
            w.set_roll_command(i, float(w.roll_cmd[i]))
        elif name == "AIRSPEED_CRUISE":
            w.airspeed[i] = value
        elif name == "SIM_ALT_M":
            w.altitude[i] = value
        elif name == "RLL2SRV_TCONST":
            w.roll_tau[i] = value
        elif name == "RLL2SRV_RMAX":
            w.roll_rate_limit[i] = math.radians(value)
        elif name == "CAM_FOV_HALF_DEG":
            w.tan_fov[i] = math.tan(math.radians(value))
        elif name == "FS_GCS_ENABL" and value == 0 and self.failsafe:
            self.failsafe = False

    # ---------------------------------------------------------------- AUTO

    def item_position(self, it: MissionItem) -> tuple[float, float] | None:
        """Local ENU position of a mission item, None for unsupported frames."""
        if it.frame in GLOBAL_FRAMES:
            if it.x == 0 and it.y == 0:
                return self.position()
            return self.enu_of(it.x * 1e-7, it.y * 1e-7)
        if it.frame == ml.MAV_FRAME_LOCAL_ENU:
            return it.x * 1e-4, it.y * 1e-4
        if it.frame in LOCAL_FRAMES:  # NED flavours: x north, y east
            return it.y * 1e-4, it.x * 1e-4
        return None

    def auto_start(self, seq: int) -> None:
        """Start (or restart) the mission at item ``seq`` from here."""
        self.auto.start(self.position(), seq)
        self.loiter_center = self.position()
