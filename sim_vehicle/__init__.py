"""cotrack fixed-wing SITL simulator: shared world, Dubins fleet, camera, MAVLink endpoints."""
