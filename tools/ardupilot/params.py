"""The per-run parameter overlay: a scenario's vehicle and wind as ArduPlane SITL parameters.

ArduPlane SITL reads ``--defaults A,B``: each file's ``NAME VALUE`` lines are defaults, later
files over earlier ones, all of them under anything stored in ``eeprom.bin`` (which ``--wipe``
clears). cotrack passes the ``plane`` model's file first (:mod:`tools.ardupilot.binary`) and
this overlay after it, so the overlay sets what a scenario says and nothing else:

- ``AIRSPEED_CRUISE``: the scenario's ``[vehicle] airspeed_mps``.
- ``AIRSPEED_MAX``: cruise + :data:`AIRSPEED_MAX_MARGIN_MPS`. ArduPlane keeps cruise between
  ``AIRSPEED_MIN`` and ``AIRSPEED_MAX``, and TECS needs headroom above cruise to hold it in a
  banked turn and in the climb.
- ``ROLL_LIMIT_DEG``: ``[vehicle] roll_limit_deg``.
- ``TKOFF_ALT``: ``[vehicle] altitude_m``, at most :data:`TKOFF_ALT_MAX_M` (``TKOFF_ALT``'s range
  in ``ArduPlane/mode_takeoff.cpp``); a higher scenario altitude is reached afterwards by the
  GUIDED re-positioning (:mod:`tools.ardupilot.takeoff`).
- ``TKOFF_DIST``: :data:`TAKEOFF_DIST_M`, stated rather than assumed: TAKEOFF mode loiters that
  far ahead of home on the home heading (``mode_takeoff.cpp``), and :mod:`tools.ardupilot.homes`
  puts that point on the vehicle's start point.
- ``WP_LOITER_RAD``: :attr:`PlaneSetup.loiter_radius_m`, at least
  :data:`protocol.arduplane.LOITER_RADIUS_M` (150 m), more in wind. ArduPlane's default of 80 m
  is less than the SITL plane can fly at 30 m/s and 45 degrees of bank, and a circle it cannot
  hold downwind is blown outwards (``docs/ardupilot.md``).
- ``SIM_WIND_SPD``, ``SIM_WIND_DIR``: the scenario's ``[wind]``. Its ``east_mps``/``north_mps``
  are the air mass's velocity (``sim_vehicle.world`` adds them to the ground velocity), while
  ``SIM_WIND_DIR`` is where the wind comes FROM, degrees clockwise from north
  (``libraries/SITL/SIM_Aircraft.cpp`` ``Aircraft::update_wind`` builds the vector from it and
  negates it).
- ``LOG_BITMASK``: 0, no dataflash logs (``plane.parm``'s 65535 fills the instance directory with
  them, ``docs/ardupilot.md``).
- ``FS_GCS_ENABL``: 0, or 1 with ``gcs_failsafe``; ArduPlane's GCS failsafe then counts
  heartbeats from system 255 in sim time (``ArduPlane/events.cpp``).
- A pointable scenario only (``[sensor] gimbal = "pointable"``; :attr:`PlaneSetup.mount_max_tilt_deg`):
  ArduPilot's own mount as the camera's gimbal, so its gimbal manager (component 1) takes the
  ground station's pointing commands and reports ``GIMBAL_DEVICE_ATTITUDE_STATUS``, which the
  bridge turns the world's camera toward (``sim_vehicle.bridge``): ``MNT1_TYPE`` 1 (servo),
  tilt and pan on ``SERVO9`` / ``SERVO10`` (functions 7 and 6), pitch limits -90 .. -90 + the
  scenario's ``max_tilt_deg`` and any yaw (``MNT1_PITCH_MIN/MAX``, ``MNT1_YAW_MIN/MAX``), straight
  down at start (``MNT1_DEFLT_MODE`` 0, retract, ``MNT1_RETRACT_Y`` and ``MNT1_NEUTRAL_Y`` -90).
  Seen on ArduPlane SITL 4.7.0-dev with these: flags ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME
  (+ RETRACT at start, + YAW_LOCK after an earth-frame command), ``gimbal_device_id`` 1,
  ``GIMBAL_MANAGER_INFORMATION`` with these pitch limits; a pitch beyond them is clamped there
  and ACCEPTED (cotrack's simulated manager DENIES it), ``DO_SET_ROI_NONE`` after an angle
  command leaves the angles. A nadir scenario's overlay has none of these.

ArduPilot's SITL wind is weaker near the ground (``SIM_WIND_T`` 0: the speed scales with the
square root of the height up to ``SIM_WIND_T_ALT``, 60 m, ``libraries/AP_HAL_SITL/SITL_State.cpp``);
above that, where cotrack flies, it is the scenario's wind. The overlay leaves that profile as
it is, so the ground roll sees no wind.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from protocol.arduplane import LOITER_RADIUS_M
from sim_vehicle.scenario import Scenario
from uavworld.dynamics import GRAVITY_MPS2

__all__ = [
    "AIRSPEED_MAX_MARGIN_MPS",
    "TAKEOFF_DIST_M",
    "TKOFF_ALT_MAX_M",
    "TURN_RATE_RATIO",
    "PlaneSetup",
    "format_parameters",
    "setup_from_scenario",
    "wind_from",
    "write_parameter_file",
]

#: m/s of ``AIRSPEED_MAX`` above the cruise airspeed.
AIRSPEED_MAX_MARGIN_MPS = 5.0
#: The largest ``TKOFF_ALT`` ArduPlane accepts, m.
TKOFF_ALT_MAX_M = 200.0
#: ``TKOFF_DIST``: how far ahead of home TAKEOFF mode loiters, m (ArduPlane's default).
TAKEOFF_DIST_M = 200.0
#: The SITL plane turns at this fraction of the coordinated rate g tan(roll) / V (V its reported
#: airspeed), measured in ``docs/ardupilot.md``; it sizes the smallest circle it can loiter on.
TURN_RATE_RATIO = 0.70


def wind_from(east_mps: float, north_mps: float) -> tuple[float, float]:
    """(speed m/s, direction it comes FROM in degrees [0, 360), clockwise from north).

    Args:
        east_mps: the air mass's velocity east, m/s.
        north_mps: the air mass's velocity north, m/s.
    """
    speed = math.hypot(east_mps, north_mps)
    if speed == 0.0:
        return 0.0, 0.0
    return speed, math.degrees(math.atan2(-east_mps, -north_mps)) % 360.0


@dataclass(frozen=True)
class PlaneSetup:
    """What a run asks of every ArduPlane: the scenario's vehicle and wind, and the options.

    Args:
        airspeed_mps: cruise airspeed, m/s.
        roll_limit_deg: bank limit, degrees (0, 90).
        altitude_m: flight altitude above the ground (the home), m.
        wind_east_mps: the air mass's velocity east, m/s.
        wind_north_mps: the air mass's velocity north, m/s.
        gcs_failsafe: set ``FS_GCS_ENABL`` 1 (ArduPlane's GCS heartbeat failsafe).
        mount_max_tilt_deg: a pointable camera's largest tilt from straight down: ArduPilot's
            mount is configured as its gimbal (module docstring); None (nadir): no mount.
    """

    airspeed_mps: float
    roll_limit_deg: float
    altitude_m: float
    wind_east_mps: float = 0.0
    wind_north_mps: float = 0.0
    gcs_failsafe: bool = False
    mount_max_tilt_deg: float | None = None

    def __post_init__(self) -> None:
        for name in ("airspeed_mps", "roll_limit_deg", "altitude_m", "wind_east_mps", "wind_north_mps"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if self.airspeed_mps <= 0:
            raise ValueError(f"airspeed_mps must be > 0, got {self.airspeed_mps:g}")
        if not 0 < self.roll_limit_deg < 90:
            raise ValueError(f"roll_limit_deg must be in (0, 90), got {self.roll_limit_deg:g}")
        if self.altitude_m <= 0:
            raise ValueError(f"altitude_m must be > 0, got {self.altitude_m:g}")
        tilt = self.mount_max_tilt_deg
        if tilt is not None and not (math.isfinite(tilt) and 0.0 <= tilt < 90.0):
            raise ValueError(f"mount_max_tilt_deg must be in [0, 90), got {tilt!r}")
        if self.wind_speed_mps >= self.airspeed_mps:
            raise ValueError(f"wind {self.wind_speed_mps:g} m/s must be below the airspeed {self.airspeed_mps:g} m/s")

    @property
    def airspeed_max_mps(self) -> float:
        """``AIRSPEED_MAX``, m/s."""
        return self.airspeed_mps + AIRSPEED_MAX_MARGIN_MPS

    @property
    def takeoff_alt_m(self) -> float:
        """``TKOFF_ALT``: the altitude TAKEOFF mode climbs to, m."""
        return min(self.altitude_m, TKOFF_ALT_MAX_M)

    @property
    def takeoff_dist_m(self) -> float:
        """``TKOFF_DIST``, m."""
        return TAKEOFF_DIST_M

    @property
    def loiter_radius_m(self) -> float:
        """``WP_LOITER_RAD`` and the GUIDED loiter radius, m.

        At least :data:`~protocol.arduplane.LOITER_RADIUS_M`, and a circle the plane can hold
        over the ground at the bank limit where it is fastest, downwind: ground speed
        V + W (airspeed plus wind), radius (V + W)^2 / (g tan(roll)) / :data:`TURN_RATE_RATIO`.
        On a tighter circle it is blown outwards on the downwind side.
        """
        ground_speed = self.airspeed_mps + self.wind_speed_mps
        at_full_bank = ground_speed ** 2 / (GRAVITY_MPS2 * math.tan(math.radians(self.roll_limit_deg)))
        return max(LOITER_RADIUS_M, math.ceil(at_full_bank / TURN_RATE_RATIO))

    @property
    def wind_speed_mps(self) -> float:
        """``SIM_WIND_SPD``, m/s."""
        return wind_from(self.wind_east_mps, self.wind_north_mps)[0]

    @property
    def wind_from_deg(self) -> float:
        """``SIM_WIND_DIR``: where the wind comes from, degrees clockwise from north."""
        return wind_from(self.wind_east_mps, self.wind_north_mps)[1]

    def parameters(self) -> dict[str, float]:
        """The overlay, parameter name -> value, in the order of the module's table."""
        return {
            "AIRSPEED_CRUISE": self.airspeed_mps,
            "AIRSPEED_MAX": self.airspeed_max_mps,
            "ROLL_LIMIT_DEG": self.roll_limit_deg,
            "TKOFF_ALT": self.takeoff_alt_m,
            "TKOFF_DIST": self.takeoff_dist_m,
            "WP_LOITER_RAD": self.loiter_radius_m,
            "SIM_WIND_SPD": round(self.wind_speed_mps, 3),
            "SIM_WIND_DIR": round(self.wind_from_deg, 2),
            "LOG_BITMASK": 0,
            "FS_GCS_ENABL": 1 if self.gcs_failsafe else 0,
            **self.mount_parameters(),
        }

    def mount_parameters(self) -> dict[str, float]:
        """ArduPilot's mount as the pointable camera's gimbal (module docstring); {} without one."""
        if self.mount_max_tilt_deg is None:
            return {}
        return {"MNT1_TYPE": 1, "MNT1_DEFLT_MODE": 0, "MNT1_RETRACT_Y": -90, "MNT1_NEUTRAL_Y": -90,
                "MNT1_PITCH_MIN": -90, "MNT1_PITCH_MAX": round(-90.0 + self.mount_max_tilt_deg, 3),
                "MNT1_YAW_MIN": -180, "MNT1_YAW_MAX": 180, "SERVO9_FUNCTION": 7, "SERVO10_FUNCTION": 6}


def setup_from_scenario(scenario: Scenario, *, gcs_failsafe: bool = False) -> PlaneSetup:
    """The :class:`PlaneSetup` of a scenario (``[vehicle]``, ``[wind]``, a pointable ``[sensor]``'s tilt).

    Args:
        scenario: a scenario from :func:`sim_vehicle.scenario.load_scenario`.
        gcs_failsafe: set ``FS_GCS_ENABL`` 1.
    """
    v, w, s = scenario.vehicle, scenario.wind, scenario.sensor
    return PlaneSetup(airspeed_mps=v.airspeed_mps, roll_limit_deg=v.roll_limit_deg,
                      altitude_m=v.altitude_m, wind_east_mps=w.east_mps, wind_north_mps=w.north_mps,
                      gcs_failsafe=gcs_failsafe, mount_max_tilt_deg=s.max_tilt_deg if s.pointable else None)


def _format_value(value: float) -> str:
    value = float(value)
    if value.is_integer():
        return str(int(value))
    return f"{value:.6f}".rstrip("0").rstrip(".")


def format_parameters(params: dict[str, float]) -> str:
    """``NAME VALUE`` lines, ArduPilot's defaults-file format."""
    return "".join(f"{name} {_format_value(value)}\n" for name, value in params.items())


def write_parameter_file(params: dict[str, float], path: str | os.PathLike[str]) -> Path:
    """Write ``params`` as an ArduPilot defaults file at ``path``; returns the path."""
    path = Path(path)
    path.write_text("# cotrack's per-run overlay (tools.ardupilot.params)\n" + format_parameters(params),
                    encoding="utf-8")
    return path
