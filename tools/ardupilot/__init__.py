"""ArduPlane SITL for cotrack: find it, configure it from a scenario, start, fly and stop fleets.

The piece of ``gcs-planner demo --autopilot arduplane`` (and of the ArduPlane tests and
campaigns) that owns the autopilot processes:

- :mod:`tools.ardupilot.binary`: the ``arduplane`` binary and its default parameter file;
- :mod:`tools.ardupilot.params`: a scenario's vehicle and wind as a parameter overlay;
- :mod:`tools.ardupilot.homes`: homes and hand-over loiter points inside the map;
- :mod:`tools.ardupilot.allocation`: instance numbers, their ports, leases across processes;
- :mod:`tools.ardupilot.instances`: the processes (:class:`SitlInstance`, :class:`SitlFleet`);
- :mod:`tools.ardupilot.link`: a MAVLink TCP connection to one instance;
- :mod:`tools.ardupilot.takeoff`: take-off and hand-over in GUIDED, all vehicles in parallel;
- :mod:`tools.ardupilot.launch`: all of it from a scenario (:func:`plan_launch`);
- ``python -m tools.ardupilot``: the command (:mod:`tools.ardupilot.__main__`).

How ArduPlane SITL behaves and why these choices: ``docs/ardupilot.md``.
"""

from __future__ import annotations

from tools.ardupilot.allocation import InstanceLease, InstancePorts, lease_instance
from tools.ardupilot.binary import ArduPlaneNotFoundError, find_arduplane, find_defaults
from tools.ardupilot.homes import Home, VehiclePlan, plan_vehicles
from tools.ardupilot.instances import SitlFleet, SitlInstance, SitlStartError
from tools.ardupilot.launch import LaunchPlan, plan_launch
from tools.ardupilot.params import PlaneSetup, setup_from_scenario
from tools.ardupilot.takeoff import TakeoffError, TakeoffResult, TakeoffTarget, take_off

__all__ = [
    "ArduPlaneNotFoundError",
    "Home",
    "InstanceLease",
    "InstancePorts",
    "LaunchPlan",
    "PlaneSetup",
    "SitlFleet",
    "SitlInstance",
    "SitlStartError",
    "TakeoffError",
    "TakeoffResult",
    "TakeoffTarget",
    "VehiclePlan",
    "find_arduplane",
    "find_defaults",
    "lease_instance",
    "plan_launch",
    "plan_vehicles",
    "setup_from_scenario",
    "take_off",
]
