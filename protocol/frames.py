"""Frames and units shared by the simulator and the ground station (sans-IO).

- Local frame: ENU metres (x east, y north, z up) anchored at a geodetic origin (WGS84).
- MAVLink uses NED for LOCAL_POSITION_NED and velocities, degE7 for lat/lon, millimetres
  for altitudes in GLOBAL_POSITION_INT, centidegrees for headings.
- Headings/yaw: radians from north, clockwise (NED yaw), as in MAVLink ATTITUDE.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = [
    "GeoOrigin",
    "deg_e7",
    "from_deg_e7",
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


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad) -> MAVLink quaternion [w, x, y, z] (body relative to NED).

    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (intrinsic z-y'-x'', MAVLink's convention), by
    :class:`scipy.spatial.transform.Rotation`.
    """
    w, x, y, z = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(scalar_first=True)
    return float(w), float(x), float(y), float(z)


def quaternion_to_euler(q: ArrayLike) -> tuple[float, float, float]:
    """MAVLink quaternion [w, x, y, z] -> ZYX Euler (roll, pitch, yaw) in rad.

    The quaternion is normalised first (by :class:`~scipy.spatial.transform.Rotation`); callers
    validate finiteness and unit norm.
    """
    yaw, pitch, roll = Rotation.from_quat(np.asarray(q, dtype=np.float64), scalar_first=True).as_euler("ZYX")
    return float(roll), float(pitch), float(yaw)
