"""Where each ArduPlane starts: its SITL home and the point it is handed over loitering at.

A cotrack scenario gives each UAV a start state in the map's local frame (``[[uavs]] x, y,
heading_deg``: east/north metres of ``[origin]``, heading clockwise from north). A SITL plane
cannot start in the air (ArduPilot has no air start): it starts on the ground at ``--home``,
and TAKEOFF mode climbs on the home heading to a loiter ``TKOFF_DIST`` ahead of home
(``ArduPlane/mode_takeoff.cpp``) with radius ``WP_LOITER_RAD``. So:

- the **loiter point** is the start point, pulled inside the area when the loiter circle
  (radius plus :data:`EDGE_MARGIN_M`) would cross the area's edge;
- the **home** is ``TKOFF_DIST`` behind the loiter point, against the start heading, with the
  start heading as its yaw: the climb runs from there to the loiter point and circles it, inside
  the map, and the GUIDED hand-over (:mod:`tools.ardupilot.takeoff`) loiters at the same point;
- the home's altitude is the map origin's (the map's ground is z = 0).

The start states come from :class:`sim_vehicle.world.World`, so a fleet larger than the
scenario's list gets the simulator's own extra starts. Geodetic conversions are
:class:`protocol.frames.GeoOrigin` (pymap3d, WGS84).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.frames import GeoOrigin
from sim_vehicle.scenario import Scenario
from sim_vehicle.world import World
from tools.ardupilot.params import PlaneSetup

__all__ = ["EDGE_MARGIN_M", "Home", "VehiclePlan", "plan_vehicles"]

#: Metres kept between the nominal loiter circle and the area's edge: ArduPlane loiters on a
#: somewhat wider circle than asked (``docs/ardupilot.md``).
EDGE_MARGIN_M = 50.0


@dataclass(frozen=True)
class Home:
    """A SITL ``--home``: geodetic position of the plane on the ground and its yaw.

    Args:
        lat_deg: latitude, degrees (WGS84).
        lon_deg: longitude, degrees.
        alt_m: ground altitude, m (as the map origin's).
        heading_deg: yaw, degrees clockwise from north.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_deg: float

    def arg(self) -> str:
        """The ``--home LAT,LON,ALT,YAW`` argument (1e-8 degrees: about a millimetre)."""
        return f"{self.lat_deg:.8f},{self.lon_deg:.8f},{self.alt_m:.2f},{self.heading_deg:.2f}"


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle's start: its system id, home, and the loiter point it is handed over at.

    Positions ``*_x_m``/``*_y_m`` are metres east/north of the map origin.
    """

    sysid: int
    start_x_m: float
    start_y_m: float
    heading_deg: float
    loiter_x_m: float
    loiter_y_m: float
    loiter_lat_deg: float
    loiter_lon_deg: float
    home_x_m: float
    home_y_m: float
    home: Home


def _inside(value: float, lo: float, hi: float, keep: float, what: str) -> float:
    if hi - lo < 2 * keep:
        raise ValueError(f"the area's {what} extent {hi - lo:g} m is too small for a loiter circle of "
                         f"{keep:g} m radius (loiter radius + {EDGE_MARGIN_M:g} m)")
    return min(max(value, lo + keep), hi - keep)


def plan_vehicles(scenario: Scenario, count: int, setup: PlaneSetup) -> tuple[VehiclePlan, ...]:
    """Homes and loiter points of ``count`` vehicles (system ids 1..count).

    Args:
        scenario: the scenario (its origin, area and ``[[uavs]]`` starts).
        count: fleet size; beyond the scenario's list, the simulator's extra starts.
        setup: the run's :class:`~tools.ardupilot.params.PlaneSetup` (loiter radius, take-off
            distance).

    Raises:
        ValueError: ``count`` < 1, or an area too small for the loiter circle.
    """
    if count < 1:
        raise ValueError(f"a fleet needs at least one vehicle, got {count}")
    world = World(scenario, n_uavs=count)
    area = scenario.area
    keep = setup.loiter_radius_m + EDGE_MARGIN_M
    origin = GeoOrigin(scenario.origin.lat_deg, scenario.origin.lon_deg, scenario.origin.alt_m)
    plans = []
    for i in range(count):
        x, y = float(world.east[i]), float(world.north[i])
        heading = math.degrees(float(world.yaw[i])) % 360.0
        lx = _inside(x, area.x_min, area.x_max, keep, "east-west")
        ly = _inside(y, area.y_min, area.y_max, keep, "north-south")
        h = math.radians(heading)
        hx = lx - setup.takeoff_dist_m * math.sin(h)
        hy = ly - setup.takeoff_dist_m * math.cos(h)
        lat, lon, _ = origin.enu_to_geodetic(np.array([lx, hx]), np.array([ly, hy]), np.zeros(2))
        plans.append(VehiclePlan(
            sysid=i + 1, start_x_m=x, start_y_m=y, heading_deg=heading,
            loiter_x_m=lx, loiter_y_m=ly, loiter_lat_deg=float(lat[0]), loiter_lon_deg=float(lon[0]),
            home_x_m=hx, home_y_m=hy,
            home=Home(float(lat[1]), float(lon[1]), scenario.origin.alt_m, heading)))
    return tuple(plans)
