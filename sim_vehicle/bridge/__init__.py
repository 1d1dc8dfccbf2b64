"""``sim-vehicle --autopilot URL``: the simulated world and camera around external autopilots.

The simulator runs the map, the target, occlusion, the truth log and the Rerun truth around
autopilots it does not fly (ArduPilot SITL, ...): it reads each one's simulator truth, acts as
its camera component (``sim_vehicle.payload.camera``) and serves the usual per-UAV UDP
endpoint, routing frames between the autopilot and the ground stations.

- :mod:`sim_vehicle.bridge.router`: routing by target system/component, no loops, raw bytes.
- :mod:`sim_vehicle.bridge.truth`: SIM_STATE / SIMSTATE / GLOBAL_POSITION_INT -> samples -> state.
- :mod:`sim_vehicle.bridge.autopilot`: one autopilot's links, router, camera and truth (sans-IO).
- :mod:`sim_vehicle.bridge.fleet`: the world ticked around the autopilots.
- :mod:`sim_vehicle.bridge.app`: sockets and clocks (the composition root).
"""
