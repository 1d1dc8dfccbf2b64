"""The simulated plane's parameter table (pure): names, types, ranges, defaults.

Names follow ArduPlane where ArduPlane has the parameter; simulator-only ones start with
``SIM_`` or ``CAM_``. Values travel as float32 on the wire (PARAM_VALUE, C-cast encoding,
the vehicle advertises MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT); integer parameters are rounded
on set. A set outside the range, of a read-only parameter, or of a non-finite value is
refused: the table keeps the old value (the vehicle echoes it, the usual MAVLink way to say
"refused", and adds a STATUSTEXT).

===================  ======  ==============  ============================================
name                 type    default         meaning (effect on the simulation)
===================  ======  ==============  ============================================
SYSID_THISMAV        INT16   i+1             this vehicle's system id (read-only here)
SYSID_MYGCS          INT16   255             ground station sysid whose heartbeats feed
                                             the GCS failsafe
ROLL_LIMIT_DEG       REAL32  scenario (45)   roll limit, deg -> World.roll_limit[i]
AIRSPEED_CRUISE      REAL32  scenario (30)   airspeed, m/s -> World.airspeed[i]
SIM_ALT_M            REAL32  scenario (200)  constant flight height above ground, m
                                             -> World.altitude[i]
RLL2SRV_TCONST       REAL32  scenario (0.25) roll response time constant, s
RLL2SRV_RMAX         REAL32  scenario (90)   roll rate limit, deg/s
CAM_FOV_HALF_DEG     REAL32  scenario (45)   camera cone half angle, deg -> World.tan_fov[i]
WP_LOITER_RAD        INT16   150             loiter radius, m; negative = counter-clockwise
WP_RADIUS            INT16   90              AUTO waypoint acceptance radius, m
RTL_RADIUS           INT16   0               RTL loiter radius, m (0: use WP_LOITER_RAD)
GUID_TIMEOUT         REAL32  3               GUIDED: hold the last SET_ATTITUDE_TARGET this
                                             long (sim s), then loiter where it is
FS_GCS_ENABL         INT8    0               GCS failsafe: 0 off, 1 heartbeat, 2 as 1
FS_LONG_TIMEOUT      REAL32  5               GCS heartbeat loss time, sim s
FS_LONG_ACTN         INT8    0               0 continue (AUTO keeps its mission, other
                                             modes LOITER), 1 RTL, 2 FBWA glide, 3 LOITER
SIM_SPEEDUP          REAL32  --speedup       sim clock rate / wall clock (read-only); with
                                             --lockstep the pace cap, and 1 at --speedup 0
                                             (as fast as possible: no rate to report)
===================  ======  ==============  ============================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.arduplane import GUIDED_TIMEOUT_S, LOITER_RADIUS_M
from protocol.mavlink_codec import mavlink as ml
from sim_vehicle.scenario import Scenario

__all__ = [
    "MAV_PARAM_TYPE_INT8",
    "MAV_PARAM_TYPE_INT16",
    "MAV_PARAM_TYPE_INT32",
    "MAV_PARAM_TYPE_REAL32",
    "ParamSpec",
    "ParamTable",
    "SetResult",
    "default_param_specs",
]

MAV_PARAM_TYPE_INT8 = ml.MAV_PARAM_TYPE_INT8
MAV_PARAM_TYPE_INT16 = ml.MAV_PARAM_TYPE_INT16
MAV_PARAM_TYPE_INT32 = ml.MAV_PARAM_TYPE_INT32
MAV_PARAM_TYPE_REAL32 = ml.MAV_PARAM_TYPE_REAL32
_INT_TYPES = (MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_INT32)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: ``name`` (<= 16 chars), MAV_PARAM_TYPE, default, inclusive range."""

    name: str
    ptype: int
    default: float
    minimum: float
    maximum: float
    readonly: bool = False
    doc: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"parameter name {self.name!r} must be 1..16 characters")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"{self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")

    @property
    def is_int(self) -> bool:
        """True for an integer MAVLink parameter type (its values are rounded when set)."""
        return self.ptype in _INT_TYPES


@dataclass(frozen=True)
class SetResult:
    """Outcome of :meth:`ParamTable.set`: ``ok``, the stored ``value``, a ``reason`` if refused."""

    ok: bool
    name: str
    value: float
    reason: str = ""


class ParamTable:
    """Ordered parameters with values; index order is the PARAM_VALUE ``param_index``."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self._specs = list(specs)
        self._index = {s.name: k for k, s in enumerate(self._specs)}
        if len(self._index) != len(self._specs):
            raise ValueError("duplicate parameter names")
        self._values = [float(s.default) for s in self._specs]

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    @property
    def names(self) -> list[str]:
        """Every parameter name, in index order."""
        return [s.name for s in self._specs]

    def index_of(self, name: str) -> int | None:
        """The ``param_index`` of ``name`` (None: no such parameter)."""
        return self._index.get(name)

    def spec(self, index: int) -> ParamSpec:
        """The spec of the parameter at ``index``."""
        return self._specs[index]

    def value(self, index: int) -> float:
        """The current value of the parameter at ``index``."""
        return self._values[index]

    def set(self, name: str, value: float, *, force: bool = False) -> SetResult:
        """Set ``name`` to ``value`` (rounded for integer types) if allowed.

        Args:
            name: the parameter's name.
            value: the new value (checked against the spec's range).
            force: bypass the read-only flag (used for start-up values, never over MAVLink).
        """
        k = self._index.get(name)
        if k is None:
            return SetResult(False, name, math.nan, "unknown parameter")
        spec = self._specs[k]
        old = self._values[k]
        v = float(value)
        if not math.isfinite(v):
            return SetResult(False, name, old, "value is not finite")
        if spec.readonly and not force:
            return SetResult(False, name, old, "read-only")
        if spec.is_int:
            v = float(round(v))
        if not spec.minimum <= v <= spec.maximum:
            return SetResult(False, name, old, f"out of range [{spec.minimum:g}, {spec.maximum:g}]")
        self._values[k] = v
        return SetResult(True, name, v)


def default_param_specs(scenario: Scenario, sysid: int, speedup: float) -> list[ParamSpec]:
    """The parameter set of vehicle ``sysid`` for ``scenario`` (defaults from the file)."""
    v = scenario.vehicle
    r32, i8, i16 = MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16
    return [
        ParamSpec("SYSID_THISMAV", i16, sysid, 1, 254, readonly=True, doc="this vehicle's system id"),
        ParamSpec("SYSID_MYGCS", i16, 255, 1, 255, doc="GCS system id for the failsafe"),
        ParamSpec("ROLL_LIMIT_DEG", r32, v.roll_limit_deg, 5.0, 80.0, doc="roll limit, deg"),
        ParamSpec("AIRSPEED_CRUISE", r32, v.airspeed_mps, 5.0, 100.0, doc="airspeed, m/s"),
        ParamSpec("SIM_ALT_M", r32, v.altitude_m, 10.0, 5000.0, doc="flight height above ground, m"),
        ParamSpec("RLL2SRV_TCONST", r32, v.roll_time_constant_s, 0.05, 5.0, doc="roll time constant, s"),
        ParamSpec("RLL2SRV_RMAX", r32, v.roll_rate_limit_dps, 1.0, 720.0, doc="roll rate limit, deg/s"),
        ParamSpec("CAM_FOV_HALF_DEG", r32, scenario.sensor.fov_half_angle_deg, 1.0, 89.0,
                  doc="camera cone half angle, deg"),
        ParamSpec("WP_LOITER_RAD", i16, LOITER_RADIUS_M, -32767, 32767, doc="loiter radius, m (<0: CCW)"),
        ParamSpec("WP_RADIUS", i16, 90, 1, 32767, doc="waypoint acceptance radius, m"),
        ParamSpec("RTL_RADIUS", i16, 0, -32767, 32767, doc="RTL loiter radius, m (0: WP_LOITER_RAD)"),
        ParamSpec("GUID_TIMEOUT", r32, GUIDED_TIMEOUT_S, 0.1, 120.0, doc="GUIDED attitude hold time, s"),
        ParamSpec("FS_GCS_ENABL", i8, 0, 0, 2, doc="GCS failsafe enable"),
        ParamSpec("FS_LONG_TIMEOUT", r32, 5.0, 0.5, 300.0, doc="GCS loss timeout, s"),
        ParamSpec("FS_LONG_ACTN", i8, 0, 0, 3, doc="0 continue/LOITER, 1 RTL, 2 FBWA, 3 LOITER"),
        ParamSpec("SIM_SPEEDUP", r32, speedup, 0.0, 1e6, readonly=True, doc="sim speed-up"),
    ]
