"""A geolocated target report, as the world makes it and the cameras send it (pure data).

Its own module so the payload (:mod:`sim_vehicle.payload`) speaks for the world's detections
without importing the world, which steps the payload's gimbals; :mod:`sim_vehicle.world`
re-exports it.
"""

from __future__ import annotations

from dataclasses import dataclass

from uavworld.arrays import F64

__all__ = ["Detection"]


@dataclass(frozen=True)
class Detection:
    """A geolocated target report from one UAV's camera (local ENU frame).

    ``position`` and ``velocity`` carry the simulated measurement noise; ``h_acc_m`` and
    ``vel_acc_mps`` are the 1-sigma accuracies the camera claims; ``distance_m`` is the
    slant range camera -> target.
    """

    uav_index: int
    t_s: float
    position: F64
    velocity: F64
    h_acc_m: float
    vel_acc_mps: float
    distance_m: float
