"""Frames and units shared by the simulator and the ground station (sans-IO).

- Local frame: ENU metres (x east, y north, z up) anchored at a geodetic origin (WGS84).
- MAVLink uses NED for LOCAL_POSITION_NED and velocities, degE7 for lat/lon, millimetres
  for altitudes in GLOBAL_POSITION_INT, centidegrees for headings.
- Headings/yaw: radians from north, clockwise (NED yaw), as in MAVLink ATTITUDE.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "GeoOrigin",
    "deg_e7",
    "from_deg_e7",
    "wrap_pi",
    "euler_to_quaternion",
    "quaternion_to_euler",
]


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the local ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def enu_to_geodetic(
        self, east: ArrayLike, north: ArrayLike, up: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """ENU metres -> (lat_deg, lon_deg, alt_m AMSL/ellipsoid as the origin's)."""
        lat, lon, alt = pymap3d.enu2geodetic(
            np.asarray(east, dtype=float), np.asarray(north, dtype=float), np.asarray(up, dtype=float),
            self.lat_deg, self.lon_deg, self.alt_m,
        )
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)

    def geodetic_to_enu(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(lat_deg, lon_deg, alt_m) -> ENU metres relative to the origin."""
        e, n, u = pymap3d.geodetic2enu(
            np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float), np.asarray(alt_m, dtype=float),
            self.lat_deg, self.lon_deg, self.alt_m,
        )
        return np.asarray(e), np.asarray(n), np.asarray(u)


def deg_e7(deg: float) -> int:
    """Degrees -> MAVLink degE7 integer."""
    return int(round(deg * 1e7))


def from_deg_e7(value: int) -> float:
    """MAVLink degE7 integer -> degrees."""
    return value * 1e-7


def wrap_pi(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap an angle (rad) to [-pi, pi)."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> MAVLink quaternion [w, x, y, z] (body relative to NED)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: ArrayLike) -> tuple[float, float, float]:
    """MAVLink quaternion [w, x, y, z] -> ZYX Euler (roll, pitch, yaw) in rad.

    The quaternion is normalised first; callers validate finiteness and unit norm.
    """
    w, x, y, z = (float(v) for v in np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw
