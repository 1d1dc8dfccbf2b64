"""Pure geometry of the Rerun adapter: attitude quaternions, footprint circles, covariance ellipses.

Frames: ``UavObs.yaw_rad`` is the NED heading (from north, clockwise); the ENU heading used
for a pose is ``pi/2 - yaw``, and positive roll (right bank) is a positive rotation about the
body's forward axis in the FLU body frame. Quaternions are [x, y, z, w] (Rerun's ``xyzw``),
from :class:`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from uavworld.arrays import F64

__all__ = ["attitude_quaternion_xyzw", "camera_frame_enu", "covariance_ellipse", "footprint_circle"]



def attitude_quaternion_xyzw(roll_rad: float, pitch_rad: float, yaw_ned_rad: float) -> tuple[float, float, float, float]:
    """Rotation body (FLU: x forward, y left, z up) -> world ENU, as a quaternion [x, y, z, w].

    ``R = Rz(pi/2 - yaw) @ Ry(-pitch) @ Rx(roll)``: the ENU heading is measured from east,
    counter-clockwise, so it is ``pi/2 - yaw`` for the NED yaw (from north, clockwise); nose
    up is a negative rotation about the left axis; right bank (positive roll) lifts the
    left wing, a positive rotation about the forward axis.
    """
    x, y, z, w = Rotation.from_euler("ZYX", [math.pi / 2.0 - yaw_ned_rad, -pitch_rad, roll_rad]).as_quat()
    return (float(x), float(y), float(z), float(w))


def footprint_circle(east: float, north: float, radius_m: float, n: int = 48, z: float = 0.3) -> F64:
    """(n+1, 3) closed circle on the ground around (east, north)."""
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.column_stack([east + radius_m * np.cos(a), north + radius_m * np.sin(a), np.full(n + 1, z)])


def covariance_ellipse(cov2: F64, k_sigma: float = 2.0) -> tuple[F64, tuple[float, float, float, float]]:
    """Half sizes (k-sigma, x/y) and z-rotation quaternion [x, y, z, w] of a 2x2 covariance.

    Non-symmetric or slightly negative input (rounding) is symmetrised and clipped at 0.
    """
    c = np.asarray(cov2, dtype=np.float64)[:2, :2]
    c = 0.5 * (c + c.T)
    w, v = np.linalg.eigh(c)
    w = np.clip(w, 0.0, None)
    ang = math.atan2(v[1, 1], v[0, 1])  # direction of the major axis (largest eigenvalue)
    half = np.array([k_sigma * math.sqrt(w[1]), k_sigma * math.sqrt(w[0])])
    x, y, z, w = Rotation.from_euler("z", ang).as_quat()
    return half, (float(x), float(y), float(z), float(w))


def camera_frame_enu(yaw_rad: float, pitch_rad: float) -> F64:
    """(3, 3) columns: a camera's right, image-down and forward axes in ENU (Rerun's RDF camera).

    ``yaw_rad`` / ``pitch_rad``: the boresight's earth-frame heading (from north, clockwise)
    and elevation (-pi/2 straight down), as ``GIMBAL_DEVICE_ATTITUDE_STATUS`` reports them.
    Forward is the boresight; right is horizontal, to the right of the heading; image-down is
    forward x right, so the top of the image points along the heading (straight down too).
    """
    cy, sy, cp, sp = math.cos(yaw_rad), math.sin(yaw_rad), math.cos(pitch_rad), math.sin(pitch_rad)
    forward = np.array([cp * sy, cp * cy, sp])
    right = np.array([cy, -sy, 0.0])
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward])
